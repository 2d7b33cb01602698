# Fidelity (issue 40): the feature term of Eq. 7 weighted 20 (1 in the paper). An overlay.
model:
  feature_weight: 20
