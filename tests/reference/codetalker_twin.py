#!/usr/bin/python3
"""Reference twin of phonemenet's VQ-VAE (CodeTalker stage 1 layout), aligner (FaceFormer-style
decoder on torch.nn.TransformerDecoderLayer) and stochastic modulation, written from the public
description (shared/reference/codetalker_faceformer.md §1-3, paper §3.4-3.5) with torch 1.13.
Used by tests/unit/modules/test_models.cpp. Every sequence runs alone (B = 1), in eval mode.

    codetalker_twin.py vqvae --weights W --inputs I --out O --heads H --fqn F [--compat]
        inputs: deltas [1, T, V*3]; outputs: z_e [1, T*F, d], indices [1, T*F], recon [1, T, V*3]
    codetalker_twin.py aligner --weights W --inputs I --out O --heads H --period P
        inputs: prev [1, T, M], memory [1, T, C]; outputs: feat [1, T, out]
    codetalker_twin.py modulation --weights W --inputs I --out O --heads H --chunk K
        inputs: hidden [1, T, C], subject [1]; latent = mean; outputs: hidden, kl_global, kl_local
    codetalker_twin.py make-ckpt --out model.pth.tar --inputs I --expected O --vertices V --hidden H
                                 --layers L --heads N --mlp M --fqn F --n-embed E [--compat] [--prefix]
        random weights under CodeTalker's stage-1 key names (with the `pe` buffers), saved as
        {'state_dict': ...} like CodeTalker (optionally with a DataParallel `module.` prefix); O gets
        the twin's indices and recon for I's deltas.
Exit code 77 when torch or numpy cannot be imported.
"""
import argparse
import collections
import json
import math
import os
import sys

try:
    import numpy as np
    import torch
    import torch.nn as nn
    import torch.nn.functional as F
except ImportError as e:  # the C++ test skips on exit code 77
    print("codetalker_twin: %s" % e)
    sys.exit(77)

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from fastspeech2_twin import read_st, write_st  # noqa: E402  (same folder)


def sinusoids(length, channels):
    pos = torch.arange(length, dtype=torch.float32).unsqueeze(1)
    div = torch.exp(torch.arange(0, channels, 2, dtype=torch.float32) * (-math.log(10000.0) / channels))
    pe = torch.zeros(length, channels)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


# ---------------------------------------------------------------- VQ-VAE
def linear(w, name, x):
    return F.linear(x, w[name + ".weight"], w.get(name + ".bias"))


def conv_block(w, name, x, neg):
    """x [1, T, C] -> Conv1d k5 replicate -> LeakyReLU -> InstanceNorm (no affine)."""
    xt = F.pad(x.transpose(1, 2), (2, 2), mode="replicate")
    y = F.leaky_relu(F.conv1d(xt, w[name + ".weight"], w[name + ".bias"]), neg)
    return F.instance_norm(y, eps=1e-5).transpose(1, 2)


def ct_transformer(w, name, x, heads, compat):
    c = x.shape[-1]
    d = c // heads
    scale = c ** -0.5 if compat else d ** -0.5
    # CodeTalker keeps its blocks in an nn.Sequential named `net`; phonemenet names them `blocks`.
    seq = "net" if (name + ".net.0.fn.norm.weight") in w else "blocks"
    i = 0
    while (name + ".%s.%d.fn.norm.weight" % (seq, i)) in w:
        p = name + ".%s.%d.fn." % (seq, i)
        h = F.layer_norm(x, (c,), w[p + "norm.weight"], w[p + "norm.bias"], 1e-5)
        qkv = F.linear(h, w[p + "fn.to_qkv.weight"])  # b n (qkv h d)
        b, n, _ = qkv.shape
        q, k, v = qkv.view(b, n, 3, heads, d).permute(2, 0, 3, 1, 4)
        att = torch.softmax(torch.einsum("bhid,bhjd->bhij", q, k) * scale, -1)
        o = torch.einsum("bhij,bhjd->bhid", att, v).permute(0, 2, 1, 3).reshape(b, n, c)
        x = x + linear(w, p + "fn.to_out", o)
        p = name + ".%s.%d.fn." % (seq, i + 1)
        h = F.layer_norm(x, (c,), w[p + "norm.weight"], w[p + "norm.bias"], 1e-5)
        x = x + linear(w, p + "fn.l2", F.gelu(linear(w, p + "fn.l1", h), approximate="tanh"))
        i += 2
    return x


def position(x, compat):
    t, c = x.shape[1], x.shape[2]
    pe = sinusoids(1, c) if compat else sinusoids(t, c)
    return x + pe.unsqueeze(0)


def vq_forward(w, deltas, heads, fqn, compat, neg=0.2):
    t = deltas.shape[1]
    h = F.leaky_relu(linear(w, "encoder.vertice_mapping.0", deltas), neg)
    h = conv_block(w, "encoder.squasher.0.0", h, neg)
    h = position(linear(w, "encoder.encoder_linear_embedding.net", h), compat)
    h = ct_transformer(w, "encoder.encoder_transformer", h, heads, compat)
    if "encoder.encoder_linear_embedding_post.net.weight" in w:
        h = linear(w, "encoder.encoder_linear_embedding_post.net", h)
    e = w["quantize.embedding.weight"]
    d = e.shape[1]
    z = h.reshape(1, t * fqn, d)
    flat = z.reshape(-1, d)
    dist = (flat ** 2).sum(1, keepdim=True) + (e ** 2).sum(1) - 2 * flat @ e.t()
    idx = dist.argmin(1)
    zq = e[idx].view(1, t, fqn * d)
    if "decoder.decoder_linear_embedding_pre.net.weight" in w:
        zq = linear(w, "decoder.decoder_linear_embedding_pre.net", zq)
    y = conv_block(w, "decoder.expander.0.0", zq, neg)
    y = position(linear(w, "decoder.decoder_linear_embedding.net", y), compat)
    y = ct_transformer(w, "decoder.decoder_transformer", y, heads, compat)
    recon = linear(w, "decoder.vertice_map_reverse", y)
    return z, idx.view(1, -1), recon


# ---------------------------------------------------------------- aligner (FaceFormer parts)
def alibi_slopes(n):
    def p2(n):
        start = 2 ** (-2 ** -(math.log2(n) - 3))
        return [start * start ** i for i in range(n)]
    if math.log2(n).is_integer():
        return p2(n)
    closest = 2 ** math.floor(math.log2(n))
    return p2(closest) + p2(2 * closest)[0::2][:n - closest]


def biased_mask(heads, t, period):
    """FaceFormer's construction: periodic steps, flipped, shifted into a lower triangle."""
    max_len = ((t + period - 1) // period) * period
    slopes = torch.tensor(alibi_slopes(heads))
    bias = torch.arange(0, max_len, period).unsqueeze(1).repeat(1, period).view(-1) // period
    bias = -torch.flip(bias, dims=[0])
    alibi = torch.zeros(max_len, max_len)
    for i in range(max_len):
        alibi[i, :i + 1] = bias[-(i + 1):]
    alibi = slopes.unsqueeze(1).unsqueeze(1) * alibi.unsqueeze(0)
    mask = (torch.triu(torch.ones(max_len, max_len)) == 1).transpose(0, 1)
    mask = mask.float().masked_fill(mask == 0, float("-inf")).masked_fill(mask == 1, 0.0)
    return (mask.unsqueeze(0) + alibi)[:, :t, :t]


def sub_state(w, prefix):
    return collections.OrderedDict((k[len(prefix):], v) for k, v in w.items() if k.startswith(prefix))


def aligner_forward(w, prev, memory, heads, period):
    t = prev.shape[1]
    dmodel = w["vertice_map.weight"].shape[0]
    x = linear(w, "vertice_map", prev) + sinusoids(period, dmodel).repeat(t // period + 1, 1)[:t].unsqueeze(0)
    mem = linear(w, "memory_map", memory)
    tgt_mask = biased_mask(heads, t, period)
    mem_mask = torch.eye(t) == 0
    i = 0
    while ("layers.%d.linear1.weight" % i) in w:
        sd = sub_state(w, "layers.%d." % i)
        layer = nn.TransformerDecoderLayer(dmodel, heads, sd["linear1.weight"].shape[0], dropout=0.1, batch_first=True)
        layer.load_state_dict(sd)
        layer.eval()
        x = layer(x, mem, tgt_mask=tgt_mask, memory_mask=mem_mask)
        i += 1
    return F.linear(x, w["feat_map.weight"])


# ---------------------------------------------------------------- modulation (latent = mean)
def mlp(w, name, x):
    return linear(w, name + ".2", torch.relu(linear(w, name + ".0", x)))


def encoder_stack(w, name, x, heads):
    i = 0
    while ("%s.layers.%d.linear1.weight" % (name, i)) in w:
        sd = sub_state(w, "%s.layers.%d." % (name, i))
        c = sd["linear1.weight"].shape[1]
        layer = nn.TransformerEncoderLayer(c, heads, sd["linear1.weight"].shape[0], dropout=0.1, batch_first=True)
        layer.load_state_dict(sd)
        layer.eval()
        x = layer(x)
        i += 1
    return x


def kl(mu, lv):
    return -0.5 * (1 + lv - mu ** 2 - lv.exp()).sum(-1)


def modulation_forward(w, hidden, subject, heads, chunk):
    t = hidden.shape[1]
    f = w["subject_embedding.weight"][subject]  # [1, C]
    h = hidden
    klg = torch.zeros(())
    kll = torch.zeros(())
    if "global_encoder.0.weight" in w:
        mu, lv = mlp(w, "global_encoder", hidden.mean(1) + f).chunk(2, -1)
        klg = kl(mu, lv).mean()
        s, b = mlp(w, "global_decoder", mu).chunk(2, -1)
        h = h * (1 + s.unsqueeze(1)) + b.unsqueeze(1)
    if "local_stats.weight" in w:
        means = torch.stack([hidden[0, a:a + chunk].mean(0) for a in range(0, t, chunk)]).unsqueeze(0)
        enc = encoder_stack(w, "local_encoder", means + f.unsqueeze(1), heads)
        mu, lv = linear(w, "local_stats", enc).chunk(2, -1)
        kll = kl(mu, lv).mean()
        dec = encoder_stack(w, "local_decoder", linear(w, "local_in", mu), heads)
        s, b = linear(w, "local_out", dec).chunk(2, -1)
        s = s.repeat_interleave(chunk, 1)[:, :t]
        b = b.repeat_interleave(chunk, 1)[:, :t]
        h = h * (1 + s) + b
    return h, klg, kll


# ---------------------------------------------------------------- fake CodeTalker checkpoint
def ct_block_keys(prefix, layers, c, mlp_hidden, gen):
    """CodeTalker's real names: Transformer.net = nn.Sequential(Residual(PreNorm(attention)),
    Residual(PreNorm(feed-forward)), ...), so keys read PREFIX.net.N.fn.norm.weight, PREFIX.net.N.fn.fn.*."""
    out = collections.OrderedDict()
    for i in range(layers):
        p = "%s.net.%d.fn." % (prefix, 2 * i)
        out[p + "norm.weight"] = 1 + 0.1 * torch.randn(c, generator=gen)
        out[p + "norm.bias"] = 0.1 * torch.randn(c, generator=gen)
        out[p + "fn.to_qkv.weight"] = torch.randn(3 * c, c, generator=gen) / math.sqrt(c)
        out[p + "fn.to_out.weight"] = torch.randn(c, c, generator=gen) / math.sqrt(c)
        out[p + "fn.to_out.bias"] = 0.1 * torch.randn(c, generator=gen)
        p = "%s.net.%d.fn." % (prefix, 2 * i + 1)
        out[p + "norm.weight"] = 1 + 0.1 * torch.randn(c, generator=gen)
        out[p + "norm.bias"] = 0.1 * torch.randn(c, generator=gen)
        out[p + "fn.l1.weight"] = torch.randn(mlp_hidden, c, generator=gen) / math.sqrt(c)
        out[p + "fn.l1.bias"] = 0.1 * torch.randn(mlp_hidden, generator=gen)
        out[p + "fn.l2.weight"] = torch.randn(c, mlp_hidden, generator=gen) / math.sqrt(mlp_hidden)
        out[p + "fn.l2.bias"] = 0.1 * torch.randn(c, generator=gen)
    return out


def make_ckpt(a):
    gen = torch.Generator().manual_seed(7)
    v3, c, fqn = 3 * a.vertices, a.hidden, a.fqn
    d = c // fqn
    w = collections.OrderedDict()
    def lin(name, i, o, bias=True):
        w[name + ".weight"] = torch.randn(o, i, generator=gen) / math.sqrt(i)
        if bias:
            w[name + ".bias"] = 0.1 * torch.randn(o, generator=gen)
    lin("encoder.vertice_mapping.0", v3, c)
    w["encoder.squasher.0.0.weight"] = torch.randn(c, c, 5, generator=gen) / math.sqrt(5 * c)
    w["encoder.squasher.0.0.bias"] = 0.1 * torch.randn(c, generator=gen)
    w.update(ct_block_keys("encoder.encoder_transformer", a.layers, c, a.mlp, gen))
    w["encoder.encoder_pos_embedding.pe"] = sinusoids(5000, c).unsqueeze(1)  # CodeTalker's buffer [5000, 1, C]
    lin("encoder.encoder_linear_embedding.net", c, c)
    w["decoder.expander.0.0.weight"] = torch.randn(c, c, 5, generator=gen) / math.sqrt(5 * c)
    w["decoder.expander.0.0.bias"] = 0.1 * torch.randn(c, generator=gen)
    w.update(ct_block_keys("decoder.decoder_transformer", a.layers, c, a.mlp, gen))
    w["decoder.decoder_pos_embedding.pe"] = sinusoids(5000, c).unsqueeze(1)
    lin("decoder.decoder_linear_embedding.net", c, c)
    lin("decoder.vertice_map_reverse", c, v3)
    w["quantize.embedding.weight"] = torch.randn(a.n_embed, d, generator=gen)
    sd = collections.OrderedDict((("module." if a.prefix else "") + k, t) for k, t in w.items())
    torch.save({"state_dict": sd}, a.out)
    inputs = read_st(a.inputs)
    with torch.no_grad():
        _, idx, recon = vq_forward(w, inputs["deltas"], a.heads, fqn, a.compat)
    write_st(a.expected, {"indices": idx, "recon": recon})


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("command", choices=["vqvae", "aligner", "modulation", "make-ckpt"])
    ap.add_argument("--weights")
    ap.add_argument("--inputs")
    ap.add_argument("--out")
    ap.add_argument("--expected")
    ap.add_argument("--heads", type=int, default=4)
    ap.add_argument("--fqn", type=int, default=16)
    ap.add_argument("--period", type=int, default=30)
    ap.add_argument("--chunk", type=int, default=10)
    ap.add_argument("--compat", action="store_true")
    ap.add_argument("--prefix", action="store_true")
    ap.add_argument("--vertices", type=int, default=10)
    ap.add_argument("--hidden", type=int, default=32)
    ap.add_argument("--layers", type=int, default=1)
    ap.add_argument("--mlp", type=int, default=48)
    ap.add_argument("--n-embed", type=int, default=16)
    a = ap.parse_args()
    torch.set_grad_enabled(False)
    if a.command == "make-ckpt":
        make_ckpt(a)
        return
    w = read_st(a.weights)
    i = read_st(a.inputs)
    if a.command == "vqvae":
        z, idx, recon = vq_forward(w, i["deltas"], a.heads, a.fqn, a.compat)
        write_st(a.out, {"z_e": z, "indices": idx, "recon": recon})
    elif a.command == "aligner":
        write_st(a.out, {"feat": aligner_forward(w, i["prev"], i["memory"], a.heads, a.period)})
    else:
        h, klg, kll = modulation_forward(w, i["hidden"], i["subject"], a.heads, a.chunk)
        write_st(a.out, {"hidden": h, "kl_global": klg.reshape(1), "kl_local": kll.reshape(1)})


if __name__ == "__main__":
    main()
