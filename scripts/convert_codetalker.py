#!/usr/bin/python3
"""Convert a CodeTalker stage-1 checkpoint (model.pth.tar) into a safetensors file that phonemenet's
VqVae (modules/vqvae.h, codetalker_compat: true) loads by name with load_named_tensors().

Usage (Debian: apt install python3-torch):
  /usr/bin/python3 scripts/convert_codetalker.py model.pth.tar vqvae.safetensors

The checkpoint is CodeTalker's {'state_dict': ...} (a plain state dict works too); a DataParallel
`module.` prefix is stripped. Kept: encoder.*, decoder.*, quantize.* under their CodeTalker names.
Dropped: the positional buffers `*_pos_embedding.pe` (phonemenet recomputes the positional term).
CodeTalker's `Transformer` keeps its blocks in an nn.Sequential named `net`
(`encoder.encoder_transformer.net.N.fn.*`); phonemenet names them `blocks`, and the converter maps one
to the other (a file that already uses `blocks` passes unchanged).

The JSON summary on stdout gives every size model.vqvae needs (`model_vqvae`: vertices, hidden, layers,
heads, mlp, face_quan_num, code_dim, n_embed, code_projection, output_bias, codetalker_compat, weights),
and the same as a YAML block on stderr. The number of attention heads is not stored in the weights:
it is `--heads` (default 8, the value of CodeTalker's VOCASET and BIWI stage-1 configs, n_head: 8).
A size that cannot be read from the weights (no transformer blocks, encoder and decoder of different
depth, no feed-forward layer) is an error. phonemenet then reports every missing, unexpected or
mis-shaped key when it loads the file (model.vqvae.weights: FILE). Exit 0 on success, 1 with "error: ...".

The checkpoint is loaded without running code (scripts/safe_pickle.py: a restricted unpickler, never
torch.load; only tensors and plain data such as the optimizer state): a file whose pickle names any other
function is refused with that name, and so are TorchScript archives and zip archives another reader could
see differently. --trust loads it unrestricted, which runs whatever the file says. The output is written by
scripts/safe_output.py (a temporary file renamed into place; a FIFO or device is written into; a folder
is refused).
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

KEEP_PREFIXES = ("encoder.", "decoder.", "quantize.")
DROP_SUFFIX = "_pos_embedding.pe"


def state_dict_of(obj):
    import torch
    if isinstance(obj, dict) and "state_dict" in obj and isinstance(obj["state_dict"], dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict) or not obj or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise ConversionError("no state dict of tensors found (expected {'state_dict': ...})")
    return obj


BLOCK = re.compile(r"^(encoder\.encoder_transformer|decoder\.decoder_transformer)\.(net|blocks)\.(\d+)\.")


def select(state, heads):
    kept = collections.OrderedDict()
    dropped = []
    renamed = 0
    for name, t in state.items():
        key = name[len("module."):] if name.startswith("module.") else name
        if key.endswith(DROP_SUFFIX) or not key.startswith(KEEP_PREFIXES):
            dropped.append(key)
            continue
        m = BLOCK.match(key)
        if m and m.group(2) == "net":  # CodeTalker's nn.Sequential -> phonemenet's `blocks`
            key = "%s.blocks.%s.%s" % (m.group(1), m.group(3), key[m.end():])
            renamed += 1
        kept[key] = t.float() if t.is_floating_point() else t
    for need in ("encoder.vertice_mapping.0.weight", "quantize.embedding.weight", "decoder.vertice_map_reverse.weight"):
        if need not in kept:
            raise ConversionError("missing key %s: not a CodeTalker stage-1 state dict" % need)
    in_dim = kept["encoder.vertice_mapping.0.weight"].shape[1]
    if in_dim % 3:
        raise ConversionError("encoder.vertice_mapping.0.weight has %d inputs, not a multiple of 3" % in_dim)

    def depth(prefix):
        idx = {int(m.group(3)) for k in kept for m in [BLOCK.match(k)] if m and m.group(1) == prefix}
        if not idx:
            return 0
        if idx != set(range(max(idx) + 1)) or len(idx) % 2:
            raise ConversionError("%s has blocks %s: expected pairs 0..2L-1 (attention, feed-forward)"
                                  % (prefix, sorted(idx)))
        return len(idx) // 2

    layers = depth("encoder.encoder_transformer")
    if layers == 0:
        raise ConversionError("no encoder.encoder_transformer.net.N keys: cannot infer model.vqvae.layers")
    dec_layers = depth("decoder.decoder_transformer")
    if dec_layers != layers:
        raise ConversionError("the encoder has %d transformer layers and the decoder %d: phonemenet's VqVae "
                              "uses one model.vqvae.layers for both" % (layers, dec_layers))
    ffn = "encoder.encoder_transformer.blocks.1.fn.fn.l1.weight"
    if ffn not in kept:
        raise ConversionError("no %s (CodeTalker: net.1.fn.fn.l1.weight): cannot infer model.vqvae.mlp" % ffn)
    n_embed, code_dim = kept["quantize.embedding.weight"].shape
    hidden = kept["encoder.vertice_mapping.0.weight"].shape[0]
    if heads < 1 or hidden % heads:
        raise ConversionError("--heads %d does not divide the hidden size %d" % (heads, hidden))
    post = "encoder.encoder_linear_embedding_post.net.weight" in kept
    width = kept["encoder.encoder_linear_embedding_post.net.weight"].shape[0] if post else hidden
    if width % code_dim:
        raise ConversionError("the code width %d is not a multiple of the code size %d" % (width, code_dim))
    sizes = collections.OrderedDict([
        ("vertices", in_dim // 3), ("hidden", int(hidden)), ("layers", layers), ("heads", heads),
        ("mlp", int(kept[ffn].shape[0])), ("face_quan_num", int(width // code_dim)), ("code_dim", int(code_dim)),
        ("n_embed", int(n_embed)), ("code_projection", post),
        ("output_bias", "decoder.vertice_map_reverse.bias" in kept), ("codetalker_compat", True)])
    summary = dict(sizes, heads_source="--heads (not stored in the weights)", renamed_keys=renamed,
                   dropped=dropped)
    return kept, sizes, summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", help="CodeTalker stage-1 model.pth.tar")
    ap.add_argument("output", help="output .safetensors")
    ap.add_argument("--heads", type=int, default=8,
                    help="attention heads of the stage-1 transformer (not in the weights; CodeTalker's "
                         "VOCASET and BIWI configs: 8)")
    ap.add_argument("--trust", action="store_true", help=safe_pickle.TRUST_HELP)
    args = ap.parse_args(argv)

    def convert():
        kept, sizes, summary = select(state_dict_of(load_checkpoint(args.checkpoint, args.trust)), args.heads)
        metadata = {"format": "phonemenet.vqvae", "source": "codetalker.stage1",
                    "source_file": os.path.basename(args.checkpoint)}
        return kept, metadata, (sizes, summary, len(kept))

    done = write_converted(args.checkpoint, args.output, convert)
    if done is None:
        return 1
    sizes, summary, tensors = done
    model_vqvae = dict(sizes, weights=args.output)
    print("model:\n  vqvae:", file=sys.stderr)
    for k, v in model_vqvae.items():
        print("    %s: %s" % (k, json.dumps(v)), file=sys.stderr)
    print(json.dumps(dict(summary, model_vqvae=model_vqvae, output=args.output, tensors=tensors)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
