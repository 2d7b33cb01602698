# Scale `n40` of experiments/learning_curve.yaml: the `small` sizes on 40 training sentences per
# subject, at the curve's fixed step budget (about 5,460 stage-1 and 2,730 stage-2 steps: 2 and 1
# epochs of the 640-sentence corpus; batch 1, about 171 chunks per epoch here: 32 and 16 epochs).
base: ../scales/small.yaml
train:
  vqvae: {epochs: 32, val_every: 8}
  phonemenet: {epochs: 16, val_every: 4}
