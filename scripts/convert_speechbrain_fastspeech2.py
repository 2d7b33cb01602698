#!/usr/bin/python3
"""Convert a SpeechBrain FastSpeech 2 checkpoint (model.ckpt) into a safetensors file that
phonemenet's TextEncoder loads by name (modules/text_encoder.h, modules/weights.h).

Usage (Debian: apt install python3-torch):
  /usr/bin/python3 scripts/convert_speechbrain_fastspeech2.py model.ckpt text_encoder.safetensors

model.ckpt is the state dict SpeechBrain's checkpointer saves (torch.save(model.state_dict())), e.g. from
speechbrain/tts-fastspeech2-ljspeech. Kept: the token embedding (encPreNet.*), the encoder (encoder.*) and
the duration predictor (durPred.*). Dropped: decoder, variance predictors other than duration, postnet, mel
linear and the positional table `sinusoidal_positional_embed_encoder.pe` (phonemenet recomputes it; this
script checks that the stored table equals the formula). Key names are kept unchanged: phonemenet uses
SpeechBrain's.

The output is written by hand (8-byte little endian header size, JSON header, raw bytes); the
safetensors package is not needed. Exit code 0 on success, 1 with "error: ..." on stderr.

The checkpoint is loaded without running code (scripts/safe_pickle.py: a restricted unpickler, never
torch.load; only tensors and plain data): a file whose pickle names any other function is refused with
that name, and so are TorchScript archives and zip archives another reader could see differently.
--trust loads it unrestricted, which runs whatever the file says. The output is written by
scripts/safe_output.py (a temporary file renamed into place; a FIFO or device is written into; a folder
is refused).
"""
import argparse
import collections
import json
import math
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import safe_output  # noqa: E402
import safe_pickle  # noqa: E402

KEEP_PREFIXES = ("encPreNet.", "encoder.", "durPred.")
PE_KEY = "sinusoidal_positional_embed_encoder.pe"
LAYER_KEYS = (
    "self_att.att.in_proj_weight", "self_att.att.in_proj_bias", "self_att.att.out_proj.weight",
    "self_att.att.out_proj.bias", "pos_ffn.0.conv.weight", "pos_ffn.0.conv.bias", "pos_ffn.2.conv.weight",
    "pos_ffn.2.conv.bias", "norm1.norm.weight", "norm1.norm.bias", "norm2.norm.weight", "norm2.norm.bias")
FIXED_KEYS = (
    "encPreNet.token_embedding.Embedding.weight", "encoder.norm.norm.weight", "encoder.norm.norm.bias",
    "durPred.conv1.conv.weight", "durPred.conv1.conv.bias", "durPred.conv2.conv.weight", "durPred.conv2.conv.bias",
    "durPred.ln1.norm.weight", "durPred.ln1.norm.bias", "durPred.ln2.norm.weight", "durPred.ln2.norm.bias",
    "durPred.linear.w.weight", "durPred.linear.w.bias")
DTYPES = {"float32": ("F32", "<f4"), "float64": ("F64", "<f8"), "float16": ("F16", "<f2"),
          "int64": ("I64", "<i8"), "int32": ("I32", "<i4")}


class ConversionError(Exception):
    pass


def load_checkpoint(path, trust=False):
    """The checkpoint, without running code unless trust (scripts/safe_pickle.py); errors as ConversionError."""
    try:
        return safe_pickle.load_torch(path, trust=trust)
    except safe_pickle.LoadError as e:
        raise ConversionError(str(e))


def find_state_dict(obj):
    """The tensor mapping inside a loaded checkpoint (plain state dict or {'model': sd})."""
    import torch
    if isinstance(obj, dict) and obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
        return obj
    if isinstance(obj, dict):
        for key in ("model", "state_dict", "generator"):
            if key in obj and isinstance(obj[key], dict):
                return find_state_dict(obj[key])
    raise ConversionError("no state dict of tensors found (top level is %s)" % type(obj).__name__)


def expected_pe(length, channels):
    import torch
    position = torch.arange(0, length, dtype=torch.float32).unsqueeze(1)
    freq = torch.exp(torch.arange(0, channels, 2, dtype=torch.float32) * (-math.log(10000.0) / channels))
    pe = torch.zeros(length, channels)
    pe[:, 0::2] = torch.sin(position * freq)
    pe[:, 1::2] = torch.cos(position * freq)
    return pe


def select(state):
    """(kept OrderedDict, summary dict). Raises ConversionError on incomplete checkpoints."""
    names = list(state.keys())
    if names and all(n.startswith("module.") for n in names):
        state = collections.OrderedDict((n[len("module."):], t) for n, t in state.items())
    kept = collections.OrderedDict((n, t) for n, t in state.items() if n.startswith(KEEP_PREFIXES))
    layer_ids = sorted({int(m.group(1)) for n in kept for m in [re.match(r"encoder\.layers\.(\d+)\.", n)] if m})
    if not layer_ids:
        raise ConversionError("no encoder.layers.* keys: is this a SpeechBrain FastSpeech 2 checkpoint?")
    if layer_ids != list(range(len(layer_ids))):
        raise ConversionError("encoder layers are not numbered 0..n-1: %s" % layer_ids)
    required = list(FIXED_KEYS) + ["encoder.layers.%d.%s" % (i, k) for i in layer_ids for k in LAYER_KEYS]
    missing = [k for k in required if k not in kept]
    if missing:
        raise ConversionError("%d required keys missing: %s" % (len(missing), ", ".join(missing)))
    extra = [k for k in kept if k not in set(required)]
    if extra:
        raise ConversionError("%d unexpected encoder keys (not the SpeechBrain layout?): %s" %
                              (len(extra), ", ".join(extra)))
    emb = kept["encPreNet.token_embedding.Embedding.weight"]
    ffn0 = kept["encoder.layers.0.pos_ffn.0.conv.weight"]
    ffn2 = kept["encoder.layers.0.pos_ffn.2.conv.weight"]
    summary = {
        "vocab_size": int(emb.shape[0]), "d_model": int(emb.shape[1]), "layers": len(layer_ids),
        "ffn": int(ffn0.shape[0]), "kernels": [int(ffn0.shape[2]), int(ffn2.shape[2])],
        "duration_kernel": int(kept["durPred.conv1.conv.weight"].shape[2]),
        "dropped": len(state) - len(kept),
    }
    if PE_KEY in state:
        pe = state[PE_KEY].reshape(-1, state[PE_KEY].shape[-1]).float()
        diff = float((pe - expected_pe(pe.shape[0], pe.shape[1])).abs().max())
        summary["pe_max_abs_diff"] = diff
        if diff > 1e-4:
            raise ConversionError("%s differs from the sinusoidal formula by %g; phonemenet would not reproduce "
                                  "this model" % (PE_KEY, diff))
    return kept, summary


def encode_safetensors(tensors, metadata):
    header = collections.OrderedDict()
    if metadata:
        header["__metadata__"] = {k: str(v) for k, v in metadata.items()}
    blobs = []
    offset = 0
    for name, t in tensors.items():
        t = t.detach().cpu().contiguous()
        key = str(t.dtype).replace("torch.", "")
        if key not in DTYPES:
            raise ConversionError("%s: unsupported dtype %s" % (name, t.dtype))
        code, np_dtype = DTYPES[key]
        data = t.numpy().astype(np_dtype, copy=False).tobytes()
        header[name] = {"dtype": code, "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)
    return len(text).to_bytes(8, "little") + text + b"".join(blobs)


def write_converted(checkpoint, output, convert):
    """Every converter's main step: checks `output` first (safe_output.check_output), runs
    convert() -> (tensors, metadata, summary), writes the safetensors file by safe_output's rules
    and returns the summary. A ConversionError (named after `checkpoint`), an OutputError or an
    OSError prints its one error line and returns None: nothing is written then."""
    try:
        safe_output.check_output(output)
        tensors, metadata, summary = convert()
        safe_output.write_output(output, encode_safetensors(tensors, metadata))
        return summary
    except ConversionError as e:
        print("error: %s: %s" % (checkpoint, e), file=sys.stderr)
    except safe_output.OutputError as e:
        print("error: %s" % e, file=sys.stderr)
    except OSError as e:
        print("error: %s: %s" % (e.filename or checkpoint, e.strerror or e), file=sys.stderr)
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", help="SpeechBrain FastSpeech 2 model.ckpt")
    ap.add_argument("output", help="output .safetensors")
    ap.add_argument("--trust", action="store_true", help=safe_pickle.TRUST_HELP)
    args = ap.parse_args(argv)

    def convert():
        kept, summary = select(find_state_dict(load_checkpoint(args.checkpoint, args.trust)))
        metadata = {"format": "phonemenet.text_encoder", "source": "speechbrain.fastspeech2",
                    "source_file": os.path.basename(args.checkpoint), "symbols": "speechbrain"}
        metadata.update({k: json.dumps(v) for k, v in summary.items()
                         if k in ("vocab_size", "d_model", "layers", "ffn", "kernels", "duration_kernel")})
        return kept, metadata, dict(summary, output=args.output, tensors=len(kept))

    summary = write_converted(args.checkpoint, args.output, convert)
    if summary is None:
        return 1
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
