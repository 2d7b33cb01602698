# Fidelity (issue 40): the rig's lip vertices counted 10 times in Eq. 7's motion term (quickstart/small:
# 3; the paper: 1). An overlay.
train:
  phonemenet: {lip_weight: 10}
