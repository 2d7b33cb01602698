# Method `scratch` of experiments/encoder.yaml: the encoder trained from random weights together with the
# aligner (what every config here did before `pretrain encoder`).
model:
  text_encoder: {weights: "", frozen: false}
