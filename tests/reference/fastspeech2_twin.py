#!/usr/bin/python3
"""Reference twin of phonemenet's TextEncoder, DurationPredictor and DurationAdapter, written
from the public description (shared/reference/text_frontend.md §1.2, paper §3.3), in Python
with torch 1.13 functional ops. Used by tests/unit/modules/test_text_encoder.cpp.

    fastspeech2_twin.py forward --weights W.safetensors --inputs I.safetensors --out O.safetensors [--heads 2]
        inputs:  tokens [B, S] int64, lengths [B] int64, adapter_phones [S2, C] f32, adapter_durations [S2] i64
        outputs: hidden [B, S, C], log_durations [B, S] (0 at padding),
                 adapt_interpolate / adapt_interpolate_center / adapt_repeat [sum d, C]
    fastspeech2_twin.py make-ckpt --out model.ckpt --expected E.safetensors [--layers 2 --d 16 --ffn 32 --vocab 42]
                                  [--convert scripts/convert_speechbrain_fastspeech2.py --converted C.safetensors]
        a fake SpeechBrain FastSpeech 2 state dict (encoder, duration predictor, embedding, PE buffer
        and decoder/pitch/energy/postnet keys), saved like SpeechBrain saves it (an OrderedDict);
        E holds the tensors a correct conversion keeps; --convert then runs the converter's main() on it.
Exit code 77 when torch or numpy cannot be imported.

Every sequence runs alone (B = 1), which is SpeechBrain's exact path.
"""
import argparse
import collections
import json
import math
import sys

try:
    import numpy as np
    import torch
    import torch.nn.functional as F
except ImportError as e:  # the C++ test skips on exit code 77
    print("fastspeech2_twin: %s" % e)
    sys.exit(77)

CODES = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "I32": np.int32, "BOOL": np.bool_,
         "U8": np.uint8, "F16": np.float16}


def read_st(path):
    with open(path, "rb") as f:
        raw = f.read()
    n = int.from_bytes(raw[:8], "little")
    header = json.loads(raw[8:8 + n].decode("utf-8"))
    base = 8 + n
    out = collections.OrderedDict()
    for name, info in header.items():
        if name == "__metadata__":
            continue
        b, e = info["data_offsets"]
        arr = np.frombuffer(raw[base + b:base + e], dtype=CODES[info["dtype"]]).reshape(info["shape"])
        out[name] = torch.from_numpy(arr.copy())
    return out


def write_st(path, tensors):
    names = {torch.float32: "F32", torch.int64: "I64", torch.float64: "F64"}
    header, blobs, off = {}, [], 0
    for name, t in tensors.items():
        t = t.detach().contiguous()
        data = t.numpy().tobytes()
        header[name] = {"dtype": names[t.dtype], "shape": list(t.shape), "data_offsets": [off, off + len(data)]}
        blobs.append(data)
        off += len(data)
    text = json.dumps(header).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(len(text).to_bytes(8, "little") + text + b"".join(blobs))


# ---------------------------------------------------------------- encoder + duration predictor
def positional_table(length, channels):
    """sin at even channels, cos at odd ones; angle = pos * 10000^(-2i/C)."""
    table = torch.empty(length, channels)
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    inv = torch.exp(torch.arange(0, channels, 2, dtype=torch.float32) * (-math.log(10000.0) / channels))
    table[:, 0::2] = torch.sin(pos * inv)
    table[:, 1::2] = torch.cos(pos * inv)
    return table


def conv_same(x, weight, bias):
    """x [L, Cin] -> [L, Cout]; reflect padding (k-1)/2 on both ends."""
    pad = (weight.shape[2] - 1) // 2
    y = x.t().unsqueeze(0)
    if pad:
        y = F.pad(y, (pad, pad), mode="reflect")
    return F.conv1d(y, weight, bias)[0].t()


def encode_one(w, tokens, heads):
    emb = w["encPreNet.token_embedding.Embedding.weight"]
    C = emb.shape[1]
    x = emb[tokens] + positional_table(len(tokens), C)
    i = 0
    while "encoder.layers.%d.norm1.norm.weight" % i in w:
        p = "encoder.layers.%d." % i
        h = F.layer_norm(x, (C,), w[p + "norm1.norm.weight"], w[p + "norm1.norm.bias"], eps=1e-6)
        a, _ = F.multi_head_attention_forward(
            h[:, None], h[:, None], h[:, None], C, heads, w[p + "self_att.att.in_proj_weight"],
            w[p + "self_att.att.in_proj_bias"], None, None, False, 0.0, w[p + "self_att.att.out_proj.weight"],
            w[p + "self_att.att.out_proj.bias"], training=False, need_weights=False)
        x = x + a[:, 0]
        h = F.layer_norm(x, (C,), w[p + "norm2.norm.weight"], w[p + "norm2.norm.bias"], eps=1e-6)
        h = torch.relu(conv_same(h, w[p + "pos_ffn.0.conv.weight"], w[p + "pos_ffn.0.conv.bias"]))
        x = x + conv_same(h, w[p + "pos_ffn.2.conv.weight"], w[p + "pos_ffn.2.conv.bias"])
        i += 1
    return F.layer_norm(x, (C,), w["encoder.norm.norm.weight"], w["encoder.norm.norm.bias"], eps=1e-6)


def durations_one(w, h):
    C = h.shape[1]
    for a, b in (("conv1", "ln1"), ("conv2", "ln2")):
        h = torch.relu(conv_same(h, w["durPred.%s.conv.weight" % a], w["durPred.%s.conv.bias" % a]))
        h = F.layer_norm(h, (C,), w["durPred.%s.norm.weight" % b], w["durPred.%s.norm.bias" % b], eps=1e-5)
    return (h @ w["durPred.linear.w.weight"].t() + w["durPred.linear.w.bias"])[:, 0]


# ---------------------------------------------------------------- duration adapter
def adapt(h, durations, mode):
    """Frame-by-frame from the definitions; zero-length phones are removed first."""
    d = [int(v) for v in durations]
    assert all(v >= 0 for v in d)
    keep = [s for s in range(len(d)) if d[s] > 0]
    starts, acc = {}, 0
    for s in range(len(d)):
        starts[s] = acc
        acc += d[s]
    frames = []
    for t in range(acc):
        if mode == "repeat":
            s = [s for s in keep if starts[s] <= t < starts[s] + d[s]][0]
            frames.append(h[s])
        elif mode == "interpolate":
            j = [j for j, s in enumerate(keep) if starts[s] <= t < starts[s] + d[s]][0]
            s = keep[j]
            if j == len(keep) - 1:
                frames.append(h[s])
            else:
                alpha = (t - starts[s]) / d[s]
                frames.append((1 - alpha) * h[s] + alpha * h[keep[j + 1]])
        else:
            centres = [starts[s] + (d[s] - 1) / 2.0 for s in keep]
            if t <= centres[0]:
                frames.append(h[keep[0]])
            elif t >= centres[-1]:
                frames.append(h[keep[-1]])
            else:
                j = max(j for j in range(len(keep)) if centres[j] <= t)
                alpha = (t - centres[j]) / (centres[j + 1] - centres[j])
                frames.append((1 - alpha) * h[keep[j]] + alpha * h[keep[j + 1]])
    if not frames:
        return torch.zeros(0, h.shape[1])
    return torch.stack(frames)


# ---------------------------------------------------------------- commands
def cmd_forward(args):
    w = read_st(args.weights)
    inp = read_st(args.inputs)
    tokens, lengths = inp["tokens"], inp["lengths"]
    B, S = tokens.shape
    C = w["encPreNet.token_embedding.Embedding.weight"].shape[1]
    hidden = torch.zeros(B, S, C)
    logd = torch.zeros(B, S)
    with torch.no_grad():
        for b in range(B):
            L = int(lengths[b])
            h = encode_one(w, tokens[b, :L], args.heads)
            hidden[b, :L] = h
            logd[b, :L] = durations_one(w, h)
        out = collections.OrderedDict(hidden=hidden, log_durations=logd)
        if "adapter_phones" in inp:
            for mode in ("interpolate", "interpolate_center", "repeat"):
                out["adapt_" + mode] = adapt(inp["adapter_phones"], inp["adapter_durations"], mode)
    write_st(args.out, out)


def cmd_make_ckpt(args):
    g = torch.Generator().manual_seed(args.seed)
    d, ffn, V, k = args.d, args.ffn, args.vocab, args.kernel

    def r(*shape):
        return torch.randn(*shape, generator=g) * 0.1

    sd = collections.OrderedDict()
    sd["sinusoidal_positional_embed_encoder.pe"] = positional_table(50, d).unsqueeze(0)
    sd["encPreNet.token_embedding.Embedding.weight"] = r(V, d)
    for part in ("encoder", "decoder"):
        for i in range(args.layers):
            p = "%s.layers.%d." % (part, i)
            sd[p + "self_att.att.in_proj_weight"] = r(3 * d, d)
            sd[p + "self_att.att.in_proj_bias"] = r(3 * d)
            sd[p + "self_att.att.out_proj.weight"] = r(d, d)
            sd[p + "self_att.att.out_proj.bias"] = r(d)
            sd[p + "pos_ffn.0.conv.weight"] = r(ffn, d, k)
            sd[p + "pos_ffn.0.conv.bias"] = r(ffn)
            sd[p + "pos_ffn.2.conv.weight"] = r(d, ffn, 1)
            sd[p + "pos_ffn.2.conv.bias"] = r(d)
            for n in ("norm1", "norm2"):
                sd[p + n + ".norm.weight"] = 1 + r(d)
                sd[p + n + ".norm.bias"] = r(d)
        sd[part + ".norm.norm.weight"] = 1 + r(d)
        sd[part + ".norm.norm.bias"] = r(d)
    for pred in ("durPred", "pitchPred", "energyPred"):
        for c in ("conv1", "conv2"):
            sd["%s.%s.conv.weight" % (pred, c)] = r(d, d, 3)
            sd["%s.%s.conv.bias" % (pred, c)] = r(d)
        for n in ("ln1", "ln2"):
            sd["%s.%s.norm.weight" % (pred, n)] = 1 + r(d)
            sd["%s.%s.norm.bias" % (pred, n)] = r(d)
        sd[pred + ".linear.w.weight"] = r(1, d)
        sd[pred + ".linear.w.bias"] = r(1)
    sd["pitchEmbed.conv.weight"] = r(d, 1, 3)
    sd["energyEmbed.conv.weight"] = r(d, 1, 3)
    sd["linear.w.weight"] = r(80, d)
    sd["postnet.convs_intermedite.0.conv.weight"] = r(8, 80, 5)
    torch.save(sd, args.out)
    write_st(args.expected, collections.OrderedDict(
        (n, t) for n, t in sd.items() if n.split(".")[0] in ("encPreNet", "encoder", "durPred")))
    if args.convert:  # run the converter in this process (saves a second torch start-up)
        import importlib.util
        spec = importlib.util.spec_from_file_location("converter", args.convert)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module.main([args.out, args.converted])
    return 0


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("forward")
    f.add_argument("--weights", required=True)
    f.add_argument("--inputs", required=True)
    f.add_argument("--out", required=True)
    f.add_argument("--heads", type=int, default=2)
    m = sub.add_parser("make-ckpt")
    m.add_argument("--out", required=True)
    m.add_argument("--expected", required=True)
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--layers", type=int, default=2)
    m.add_argument("--d", type=int, default=16)
    m.add_argument("--ffn", type=int, default=32)
    m.add_argument("--vocab", type=int, default=42)
    m.add_argument("--kernel", type=int, default=9)
    m.add_argument("--convert", help="converter script to run on the checkpoint afterwards")
    m.add_argument("--converted", help="output of --convert")
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.cmd == "forward":
        cmd_forward(args)
        return 0
    return cmd_make_ckpt(args)


if __name__ == "__main__":
    sys.exit(main())
