#!/usr/bin/python3
"""Reference outputs of torchaudio's wav2vec 2.0 for phonemenet's Wav2Vec2 parity test.

Needs Debian's python3-torch and python3-torchaudio (0.13); run once, the output is checked in:
  /usr/bin/python3 tests/reference/make_wav2vec2_fixture.py tests/data/wav2vec2/small_parity.safetensors

Writes one safetensors file holding
- `model.<Hugging Face key>`: seeded random weights of a SMALL torchaudio model (same layout as
  wav2vec2-base: "group" norm on the first conv layer, post-LN encoder, weight-normed positional conv
  with an even kernel), converted to Hugging Face names by scripts/convert_wav2vec2.py's mapping;
- `input.wave` [2, 1600]: two random utterances, normalised per utterance as the reference processors do;
- `expected.features` [2, T', 32]: torchaudio's CNN output; `expected.hidden` [2, T', 32]: torchaudio's
  full forward in eval mode (no re-timing);
- `expected.retimed.<frames>`: the baselines' path (CNN → linear interpolation with aligned corners
  → feature projection → transformer) for one downsampling and one upsampling frame count;
and metadata `config` (the small sizes) and `base_layout` (every key and shape of torchaudio's
`wav2vec2_base()` after conversion, for the full-size layout check).

With --full OUT, it instead writes the full-size wav2vec2_base() parity file (random weights, ~380 MB,
not checked in; 1 s of audio): `model.*`, `input.wave` [1, 16000], `expected.hidden` [1, 49, 768]. Then
  PHONEMENET_W2V_FULL=OUT build/release/bin/unit_modules --gtest_filter='Wav2Vec2.FullBase*'
prints the max abs error of phonemenet's encoder against torchaudio's.
"""
import argparse
import json
import os
import sys

import torch
import torchaudio

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "scripts"))
from convert_wav2vec2 import convert, encode_safetensors  # noqa: E402

SMALL = dict(extractor_mode="group_norm", extractor_conv_layer_config=[(32, 10, 5), (32, 3, 2), (32, 2, 2)],
             extractor_conv_bias=False, encoder_embed_dim=32, encoder_projection_dropout=0.1,
             encoder_pos_conv_kernel=16, encoder_pos_conv_groups=4, encoder_num_layers=2, encoder_num_heads=4,
             encoder_attention_dropout=0.1, encoder_ff_interm_features=64, encoder_ff_interm_dropout=0.1,
             encoder_dropout=0.1, encoder_layer_norm_first=False, encoder_layer_drop=0.1, aux_num_out=None)


def perturb(model, generator):
    """Moves every parameter away from its structured initial value (LayerNorm 1/0, zero biases)."""
    with torch.no_grad():
        for _, p in model.named_parameters():
            scale = float(p.std()) if p.numel() > 1 and float(p.std()) > 0 else 0.0
            p.add_(torch.randn(p.shape, generator=generator) * (0.3 * scale if scale > 0 else 0.1))


def normalised_wave(batch, samples, generator):
    w = torch.randn(batch, samples, generator=generator) * 0.3
    w = w + 0.5 * torch.sin(torch.arange(samples) / 7.0)  # some structure on top of noise
    return (w - w.mean(1, keepdim=True)) / torch.sqrt(w.var(1, keepdim=True, unbiased=False) + 1e-7)


def retimed(model, wave, frames):
    features, _ = model.feature_extractor(wave, None)  # [B, T', C]
    x = torch.nn.functional.interpolate(features.transpose(1, 2), size=frames, mode="linear",
                                        align_corners=True).transpose(1, 2)
    return model.encoder(x, None)


def converted_weights(model):
    weights, _ = convert(model.state_dict())
    return weights


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("output")
    ap.add_argument("--full", action="store_true", help="full-size wav2vec2_base() parity file (large)")
    args = ap.parse_args()
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1234)
    tensors = {}
    metadata = {"format": "phonemenet.wav2vec2_fixture", "torch": torch.__version__,
                "torchaudio": torchaudio.__version__}
    if args.full:
        model = torchaudio.models.wav2vec2_base()
        perturb(model, g)
        model.eval()
        wave = normalised_wave(1, 16000, g)
        with torch.no_grad():
            hidden, _ = model(wave)
        for k, v in converted_weights(model).items():
            tensors["model." + k] = v
        tensors["input.wave"] = wave
        tensors["expected.hidden"] = hidden
    else:
        model = torchaudio.models.wav2vec2_model(**SMALL)
        perturb(model, g)
        model.eval()
        wave = normalised_wave(2, 1600, g)
        with torch.no_grad():
            features, _ = model.feature_extractor(wave, None)
            hidden, _ = model(wave)
            tensors["expected.features"] = features
            tensors["expected.hidden"] = hidden
            for frames in (31, 113):
                tensors["expected.retimed.%d" % frames] = retimed(model, wave, frames)
        for k, v in converted_weights(model).items():
            tensors["model." + k] = v
        tensors["input.wave"] = wave
        metadata["config"] = json.dumps(SMALL, sort_keys=True)
        base = converted_weights(torchaudio.models.wav2vec2_base())
        metadata["base_layout"] = json.dumps([[k, list(v.shape)] for k, v in base.items()])
    data = encode_safetensors(tensors, metadata)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "wb") as f:
        f.write(data)
    print(json.dumps({"output": args.output, "bytes": len(data), "tensors": len(tensors),
                      "hidden": list(tensors["expected.hidden"].shape)}))


if __name__ == "__main__":
    main()
