# Ablation (paper Table 2): Local modulation branch (the chunk transformers) off; the global MLP branch stays.
base: ../multi_subject.yaml
model:
  modulation: {local: false}
run:
  dir: runs/ablations/wo_transformer
