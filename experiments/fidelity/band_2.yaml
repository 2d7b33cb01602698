# Fidelity (issue 40): a banded alignment mask (frame t sees the phone features of frames t-2 .. t+2)
# instead of the paper's diagonal: look-ahead for anticipatory closures. An overlay.
model:
  aligner: {band: 2}
