# Fidelity (issue 40): every coordinate alike in Eq. 7's motion term (the paper) instead of
# quickstart/small's lip weight 3. An overlay.
train:
  phonemenet: {lip_weight: 1}
