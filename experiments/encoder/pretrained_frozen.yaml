# Method `pretrained_frozen` of experiments/encoder.yaml: the paper's setting, the TTS-pretrained
# FastSpeech 2 encoder, frozen. The weights file comes from the spec's scale (scales.<scale>.sets), made
# by `phonemenet pretrain encoder --scale <scale>` (experiments/pretrain_encoder.yaml).
model:
  text_encoder: {frozen: true}
