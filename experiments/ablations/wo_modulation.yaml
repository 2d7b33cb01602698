# Ablation (paper Table 2): No subject modulation at all (single-subject PhonemeNet on the multi-subject data).
base: ../multi_subject.yaml
model:
  mode: single
run:
  dir: runs/ablations/wo_modulation
