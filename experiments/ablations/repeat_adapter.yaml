# Ablation (paper Table 2): FastSpeech 2 length regulator (repeat each phoneme embedding) instead of interpolated keyframes.
base: ../multi_subject.yaml
model:
  adapter: {mode: repeat}
run:
  dir: runs/ablations/repeat_adapter
