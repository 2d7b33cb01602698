#!/usr/bin/python3
"""Convert a CodeTalker stage-1 checkpoint (model.pth.tar) into a safetensors file that phonemenet's
VqVae (modules/vqvae.h, codetalker_compat: true) loads by name with load_named_tensors().

Usage (Debian: apt install python3-torch):
  /usr/bin/python3 scripts/convert_codetalker.py model.pth.tar vqvae.safetensors

The checkpoint is CodeTalker's {'state_dict': ...} (a plain state dict works too); a DataParallel
`module.` prefix is stripped. Kept: encoder.*, decoder.*, quantize.* under their CodeTalker names.
Dropped: the positional buffers `*_pos_embedding.pe` (phonemenet recomputes the positional term).
The JSON summary on stdout gives the sizes to put under model.vqvae (vertices, hidden, layers,
face_quan_num, code_dim, n_embed, code_projection, output_bias); phonemenet then reports every
missing, unexpected or mis-shaped key when it loads the file. Exit 0 on success, 1 with "error: ...".
"""
import argparse
import collections
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from convert_speechbrain_fastspeech2 import ConversionError, encode_safetensors  # noqa: E402

KEEP_PREFIXES = ("encoder.", "decoder.", "quantize.")
DROP_SUFFIX = "_pos_embedding.pe"


def state_dict_of(obj):
    import torch
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise ConversionError("no state dict of tensors found (expected {'state_dict': ...})")
    return obj


def select(state):
    kept = collections.OrderedDict()
    dropped = []
    for name, t in state.items():
        key = name[len("module."):] if name.startswith("module.") else name
        if key.endswith(DROP_SUFFIX) or not key.startswith(KEEP_PREFIXES):
            dropped.append(key)
            continue
        kept[key] = t.float() if t.is_floating_point() else t
    for need in ("encoder.vertice_mapping.0.weight", "quantize.embedding.weight", "decoder.vertice_map_reverse.weight"):
        if need not in kept:
            raise ConversionError("missing key %s: not a CodeTalker stage-1 state dict" % need)
    in_dim = kept["encoder.vertice_mapping.0.weight"].shape[1]
    if in_dim % 3:
        raise ConversionError("encoder.vertice_mapping.0.weight has %d inputs, not a multiple of 3" % in_dim)
    blocks = [int(m.group(1)) for k in kept for m in [re.match(r"encoder\.encoder_transformer\.blocks\.(\d+)\.", k)] if m]
    n_embed, code_dim = kept["quantize.embedding.weight"].shape
    hidden = kept["encoder.vertice_mapping.0.weight"].shape[0]
    post = "encoder.encoder_linear_embedding_post.net.weight" in kept
    width = kept["encoder.encoder_linear_embedding_post.net.weight"].shape[0] if post else hidden
    summary = {"vertices": in_dim // 3, "hidden": hidden, "layers": (max(blocks) + 2) // 2 if blocks else 0,
               "face_quan_num": width // code_dim, "code_dim": int(code_dim), "n_embed": int(n_embed),
               "code_projection": post, "output_bias": "decoder.vertice_map_reverse.bias" in kept,
               "mlp": kept["encoder.encoder_transformer.blocks.1.fn.fn.l1.weight"].shape[0]
               if "encoder.encoder_transformer.blocks.1.fn.fn.l1.weight" in kept else 0,
               "dropped": dropped}
    return kept, summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", help="CodeTalker stage-1 model.pth.tar")
    ap.add_argument("output", help="output .safetensors")
    args = ap.parse_args(argv)
    try:
        import torch
        try:
            obj = torch.load(args.checkpoint, map_location="cpu")
        except Exception as e:  # noqa: BLE001 - any unreadable file is reported the same way
            raise ConversionError("not a torch checkpoint: %s" % e)
        kept, summary = select(state_dict_of(obj))
        metadata = {"format": "phonemenet.vqvae", "source": "codetalker.stage1",
                    "source_file": os.path.basename(args.checkpoint)}
        data = encode_safetensors(kept, metadata)
        tmp = args.output + ".tmp"
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, args.output)
    except ConversionError as e:
        print("error: %s: %s" % (args.checkpoint, e), file=sys.stderr)
        return 1
    print(json.dumps(dict(summary, output=args.output, tensors=len(kept))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
