# Ablation (paper Table 2): No discrete motion prior: the aligner regresses vertex deltas directly (no stage 1 needed).
base: ../multi_subject.yaml
model:
  use_vq_prior: false
run:
  dir: runs/ablations/no_vq_prior
