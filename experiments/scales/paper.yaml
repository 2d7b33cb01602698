# Scale `paper` of experiments/table2.yaml: the sizes and schedules of the paper's Table 1
# (multi_subject.yaml) and the baselines at their reference VOCASET sizes, for a GPU or a cluster
# (add --set run.device=cuda). At 0.8 s a stage-2 step this is days on a laptop CPU.
base: ../multi_subject.yaml
model:
  frontend: {kind: logmel, n_mels: 80, hop: 160, channels: 128, conv_layers: 2, kernel: 3, dropout: 0.1}
  faceformer: {preset: vocaset, teacher_forcing: false}
  codetalker: {preset: vocaset}
train:
  faceformer: {epochs: 100, optimizer: adam, lr: 1.0e-4, batch_size: 1, val_every: 10}
  codetalker: {epochs: 100, optimizer: adam, lr: 1.0e-4, batch_size: 1, val_every: 10}
