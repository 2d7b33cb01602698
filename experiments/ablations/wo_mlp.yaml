# Ablation (paper Table 2): Global modulation branch (the MLPs) off; the local transformer branch stays.
base: ../multi_subject.yaml
model:
  modulation: {global: false}
run:
  dir: runs/ablations/wo_mlp
