# Scale `n160` of experiments/learning_curve.yaml: the `small` sizes on 160 training sentences per
# subject, at the curve's fixed step budget (about 5,460 stage-1 and 2,730 stage-2 steps: 2 and 1
# epochs of the 640-sentence corpus; batch 1, about 683 chunks per epoch here: 8 and 4 epochs).
base: ../scales/small.yaml
train:
  vqvae: {epochs: 8, val_every: 2}
  phonemenet: {epochs: 4, val_every: 1}
