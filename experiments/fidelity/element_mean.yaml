# Fidelity (issue 40): Eq. 7's squared norms as element means (CodeTalker's reduction) instead of
# per-frame sums (the motion term sums V*3 coordinates, the feature term F*code_dim). An overlay.
model:
  reduction: element_mean
