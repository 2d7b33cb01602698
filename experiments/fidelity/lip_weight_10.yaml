# Fidelity (issue 40): the rig's lip vertices counted 10 times in Eq. 7's motion term (1 in the paper).
# An overlay.
train:
  phonemenet: {lip_weight: 10}
