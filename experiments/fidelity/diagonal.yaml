# Fidelity (issue 40): the paper's diagonal alignment mask (a frame sees its own phone feature only)
# instead of quickstart/small's band of +-2 frames (look-ahead for the anticipatory closures). An overlay.
model:
  aligner: {band: 0}
