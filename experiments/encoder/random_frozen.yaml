# Method `random_frozen` of experiments/encoder.yaml: the encoder at its random initialisation, frozen
# (what the aligner gets from phoneme identity and position alone, with no learnt embedding).
model:
  text_encoder: {weights: "", frozen: true}
