# Quickstart: the synthetic multi-subject corpus written by
#   phonemenet data synth --out data/quickstart --kind multi --subjects 4 --sentences 12
data:
  root: data/quickstart
  format: arkit
  rig: procedural
  fps: 30
  max_frames: 150
  split_file: auto   # ROOT/splits.yaml (the generator's held-out sentences) when present, else ratios
run:
  dir: runs/quickstart
  seed: 0
  threads: 2
  device: cpu
