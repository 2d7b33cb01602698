#!/usr/bin/python3
"""Convert a wav2vec 2.0 checkpoint (Hugging Face or torchaudio) into a safetensors file with the
Hugging Face Wav2Vec2Model key names that phonemenet's Wav2Vec2 (modules/wav2vec2.h) loads 1:1.

Usage (Debian: apt install python3-torch):
  /usr/bin/python3 scripts/convert_wav2vec2.py pytorch_model.bin wav2vec2.safetensors
  /usr/bin/python3 scripts/convert_wav2vec2.py model.safetensors wav2vec2.safetensors
  /usr/bin/python3 scripts/convert_wav2vec2.py wav2vec2_base_state_dict.pt wav2vec2.safetensors

Accepted layouts (detected from the key names, never guessed from the file name):
- Hugging Face `Wav2Vec2Model` keys (feature_extractor.*, feature_projection.*, encoder.*,
  masked_spec_embed), with or without the `wav2vec2.` prefix of Wav2Vec2ForCTC / ForPreTraining /
  ForSequenceClassification (their heads: lm_head.*, quantizer.*, project_q.*, project_hid.*,
  projector.*, classifier.* are dropped and listed). The positional convolution may be stored as
  weight_g / weight_v or as torch parametrizations (parametrizations.weight.original0 / original1).
- torchaudio `Wav2Vec2Model` state dicts (torchaudio.models.wav2vec2_base() and friends:
  encoder.feature_projection.*, encoder.transformer.*; an `aux.*` CTC head is dropped). torchaudio has
  no SpecAugment embedding, so `masked_spec_embed` is written as zeros (noted in the metadata and on
  stderr); it only matters when SpecAugment is on while training.
Only the "group"-norm feature extractor with the post-LN encoder (wav2vec2-base, base-960h) is
supported: a "layer"-norm (large-lv60) checkpoint, a fairseq checkpoint or anything else is refused
with its keys listed. Exit code 0 on success (a JSON summary on stdout), 1 with "error: ..." on stderr.

A torch checkpoint is loaded without running code (scripts/safe_pickle.py: a restricted unpickler, never
torch.load; only tensors and plain data): a file whose pickle names any other function is refused with
that name, and so are TorchScript archives and zip archives another reader could see differently. --trust
loads it unrestricted, which runs whatever the file says. A .safetensors file holds no code and is read as
it is. The output is written by scripts/safe_output.py (a temporary file renamed into place; a FIFO or
device is written into; a folder is refused).
"""
import argparse
import collections
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import safe_pickle  # noqa: E402
from convert_speechbrain_fastspeech2 import ConversionError, load_checkpoint, write_converted  # noqa: E402

HF_HEADS = ("lm_head.", "quantizer.", "project_q.", "project_hid.", "projector.", "classifier.")
HF_PREFIX = "wav2vec2."
LAYER_KEYS = (
    "attention.q_proj.weight", "attention.q_proj.bias", "attention.k_proj.weight", "attention.k_proj.bias",
    "attention.v_proj.weight", "attention.v_proj.bias", "attention.out_proj.weight", "attention.out_proj.bias",
    "layer_norm.weight", "layer_norm.bias", "feed_forward.intermediate_dense.weight",
    "feed_forward.intermediate_dense.bias", "feed_forward.output_dense.weight", "feed_forward.output_dense.bias",
    "final_layer_norm.weight", "final_layer_norm.bias")
FIXED_KEYS = (
    "feature_extractor.conv_layers.0.layer_norm.weight", "feature_extractor.conv_layers.0.layer_norm.bias",
    "feature_projection.layer_norm.weight", "feature_projection.layer_norm.bias",
    "feature_projection.projection.weight", "feature_projection.projection.bias",
    "encoder.pos_conv_embed.conv.weight_g", "encoder.pos_conv_embed.conv.weight_v",
    "encoder.pos_conv_embed.conv.bias", "encoder.layer_norm.weight", "encoder.layer_norm.bias",
    "masked_spec_embed")
SAFETENSORS_DTYPES = {"F32": "<f4", "F64": "<f8", "F16": "<f2", "I64": "<i8", "I32": "<i4"}


def keys_text(keys):
    keys = list(keys)
    return "%d keys: %s" % (len(keys), ", ".join(keys))


def read_safetensors(path):
    """A minimal reader (header + raw little endian bytes); BF16 is widened to float32."""
    import numpy as np
    import torch
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 8:
        raise ConversionError("too short for a safetensors file")
    n = int.from_bytes(data[:8], "little")
    if n <= 0 or 8 + n > len(data):
        raise ConversionError("bad safetensors header length %d" % n)
    try:
        header = json.loads(data[8:8 + n].decode("utf-8"))
    except ValueError as e:
        raise ConversionError("safetensors header is not JSON: %s" % e)
    out = collections.OrderedDict()
    base = 8 + n
    if not isinstance(header, dict):
        raise ConversionError("safetensors header is not a JSON object")
    for name, info in header.items():
        if name == "__metadata__":
            continue
        try:
            begin, end = info["data_offsets"]
            if not (0 <= begin <= end <= len(data) - base):
                raise ValueError("data_offsets [%s, %s] outside the %d data bytes" % (begin, end, len(data) - base))
            raw = data[base + begin:base + end]
            if info["dtype"] == "BF16":
                u = np.frombuffer(raw, dtype="<u2").astype(np.uint32) << 16
                arr = u.view(np.float32)
            elif info["dtype"] in SAFETENSORS_DTYPES:
                arr = np.frombuffer(raw, dtype=SAFETENSORS_DTYPES[info["dtype"]])
            else:
                raise ConversionError("%s: unsupported dtype %s" % (name, info["dtype"]))
            out[name] = torch.from_numpy(arr.copy()).reshape(info["shape"])
        except (KeyError, TypeError, ValueError, RuntimeError) as e:
            raise ConversionError("%s: damaged safetensors entry (%s: %s)" % (name, type(e).__name__, e))
    return out


def load_state(path, trust=False):
    """The tensor mapping of a .safetensors file or a torch checkpoint (plain or {'state_dict'/'model'})."""
    with open(path, "rb") as f:
        head = f.read(16)
    if path.endswith(".safetensors") or (len(head) >= 9 and head[8:9] == b"{"):
        return read_safetensors(path)
    import torch
    obj = load_checkpoint(path, trust)
    for key in ("state_dict", "model"):
        if isinstance(obj, dict) and key in obj and isinstance(obj[key], dict):
            obj = obj[key]
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise ConversionError("no state dict of tensors found (top level is %s)" % type(obj).__name__)
    return collections.OrderedDict(obj)


def torchaudio_name(name):
    """torchaudio key → Hugging Face key, or None when it is not part of the torchaudio layout."""
    if name.startswith("feature_extractor.conv_layers."):
        return name
    if name.startswith("encoder.feature_projection."):
        return name[len("encoder."):]
    if name.startswith("encoder.transformer."):
        return "encoder." + name[len("encoder.transformer."):]
    return None


def hf_name(name):
    if name.startswith(HF_PREFIX):
        name = name[len(HF_PREFIX):]
    name = name.replace("pos_conv_embed.conv.parametrizations.weight.original0", "pos_conv_embed.conv.weight_g")
    name = name.replace("pos_conv_embed.conv.parametrizations.weight.original1", "pos_conv_embed.conv.weight_v")
    return name


def convert(state):
    """Returns (tensors in Hugging Face names, summary). Raises ConversionError for other layouts."""
    import torch
    names = list(state)
    if any(k.startswith("encoder.transformer.") for k in names):
        layout = "torchaudio"
    elif any(hf_name(k).startswith("feature_extractor.conv_layers.") for k in names) and any(
            hf_name(k).startswith("feature_projection.") for k in names):
        layout = "huggingface"
    else:
        raise ConversionError("unknown layout (neither Hugging Face Wav2Vec2Model nor torchaudio "
                              "Wav2Vec2Model); " + keys_text(names))
    out = collections.OrderedDict()
    dropped, unknown, notes = [], [], []
    for k in names:
        if layout == "torchaudio":
            if k.startswith("aux."):
                dropped.append(k)
                continue
            new = torchaudio_name(k)
        else:
            stripped = k[len(HF_PREFIX):] if k.startswith(HF_PREFIX) else k
            if stripped.startswith(HF_HEADS) or k.startswith(HF_HEADS):
                dropped.append(k)
                continue
            new = hf_name(k)
        if new is None:
            unknown.append(k)
            continue
        out[new] = state[k].detach().to(torch.float32) if state[k].is_floating_point() else state[k]
    if unknown:
        raise ConversionError("%s layout with keys it does not have: %s" % (layout, ", ".join(unknown)))
    if "feature_extractor.conv_layers.1.layer_norm.weight" in out:
        raise ConversionError("a \"layer\"-norm feature extractor (wav2vec2-large-lv60 style) is not supported; "
                              + keys_text(names))
    if layout == "torchaudio" and "masked_spec_embed" not in out:
        hidden = out["feature_projection.projection.weight"].shape[0] if (
            "feature_projection.projection.weight" in out) else 0
        out["masked_spec_embed"] = torch.zeros(hidden)
        notes.append("masked_spec_embed: absent in torchaudio checkpoints, written as zeros")

    conv = sorted({int(m.group(1)) for m in (re.match(r"feature_extractor\.conv_layers\.(\d+)\.conv\.weight$", k)
                                              for k in out) if m})
    layers = sorted({int(m.group(1)) for m in (re.match(r"encoder\.layers\.(\d+)\.", k) for k in out) if m})
    expected = list(FIXED_KEYS)
    expected += ["feature_extractor.conv_layers.%d.conv.weight" % i for i in range(len(conv))]
    expected += ["encoder.layers.%d.%s" % (i, s) for i in range(len(layers)) for s in LAYER_KEYS]
    missing = [k for k in expected if k not in out]
    if not conv or not layers or conv != list(range(len(conv))) or layers != list(range(len(layers))) or missing:
        raise ConversionError("%s layout is incomplete: missing %s; %s" %
                              (layout, ", ".join(missing) or "numbered layers", keys_text(names)))
    conv_bias = "feature_extractor.conv_layers.0.conv.bias" in out
    v = out["encoder.pos_conv_embed.conv.weight_v"]
    hidden = int(out["feature_projection.projection.weight"].shape[0])
    summary = collections.OrderedDict(
        layout=layout,
        conv_layers=[[int(out["feature_extractor.conv_layers.%d.conv.weight" % i].shape[0]),
                      int(out["feature_extractor.conv_layers.%d.conv.weight" % i].shape[2])] for i in conv],
        conv_bias=conv_bias, hidden=hidden, layers=len(layers),
        ffn_dim=int(out["encoder.layers.0.feed_forward.intermediate_dense.weight"].shape[0]),
        pos_conv_kernel=int(v.shape[2]), pos_conv_groups=int(hidden // v.shape[1]),
        dropped=dropped, notes=notes)
    return out, summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", help="pytorch_model.bin, model.safetensors or a torchaudio state dict")
    ap.add_argument("output", help="output .safetensors")
    ap.add_argument("--trust", action="store_true", help=safe_pickle.TRUST_HELP)
    args = ap.parse_args(argv)

    def convert_file():
        out, summary = convert(load_state(args.checkpoint, args.trust))
        metadata = {"format": "phonemenet.wav2vec2", "source": summary["layout"],
                    "source_file": os.path.basename(args.checkpoint),
                    "notes": "; ".join(summary["notes"])}
        return out, metadata, (summary, len(out))

    done = write_converted(args.checkpoint, args.output, convert_file)
    if done is None:
        return 1
    summary, tensors = done
    for note in summary["notes"]:
        print("warning: %s" % note, file=sys.stderr)
    summary["conv_layers_note"] = "[channels, kernel] per layer; strides are not stored in weights (base: 5,2,2,2,2,2,2)"
    print(json.dumps(dict(summary, output=args.output, tensors=tensors)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
