# Fidelity (issue 40): the paper's teacher forcing instead of the prefix feedback of quickstart/small.
# An overlay (see experiments/ablations/wo_mlp.yaml): only the keys this variant changes.
train:
  phonemenet: {feedback: truth, scheduled_sampling: 0.0}
