# Scale `small` of experiments/table2.yaml: the whole table (PhonemeNet, its five ablations, FaceFormer,
# CodeTalker, 3 seeds) trains and evaluates in about an hour on 2 CPU cores (docs/results.md has the
# measured times). The PhonemeNet sizes and both stages' training are the quickstart's (stage 1: 48
# epochs with the lips weighted 10 times; stage 2: 12 epochs; docs/results.md, "Fidelity" and "Why
# stage 1 lost"). (Stage 2 at 20 epochs had its best validation at epoch 9 and cost 5 min a run.)
base: ../quickstart.yaml
model:
  # The audio front end of both baselines (log-mel; no pretrained wav2vec 2.0 weights here).
  frontend: {kind: logmel, n_mels: 80, hop: 160, channels: 64, conv_layers: 2, kernel: 3, dropout: 0.1}
  faceformer: {d_model: 64, layers: 1, heads: 4, period: 30, teacher_forcing: true}
  codetalker: {d_model: 96, layers: 2, heads: 4, dropout: 0.1, period: 30, motion_weight: 1.0, reg_weight: 1.0}
train:
  faceformer:
    epochs: 15
    optimizer: adam
    lr: 1.0e-3
    schedule: cosine
    warmup_steps: 20
    min_lr: 1.0e-4
    clip: 1.0
    val_every: 5
  codetalker:
    epochs: 15
    optimizer: adam
    lr: 1.0e-3
    schedule: cosine
    warmup_steps: 20
    min_lr: 1.0e-4
    clip: 1.0
    val_every: 5
run:
  threads: 2
