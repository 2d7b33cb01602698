# CodeTalker stage 2 (audio-driven baseline of Table 2) on the SAME frozen stage-1 VQ-VAE as PhonemeNet
# (model.vqvae_run), retrained from scratch on the quickstart corpus with the log-mel front end.
#   phonemenet train --config experiments/quickstart.yaml --stage vqvae          # once, shared with PhonemeNet
#   phonemenet train --config experiments/baselines/codetalker.yaml --stage codetalker
# Reference sizes: model.codetalker.preset: vocaset (d 1024, 6 layers, period 30) | biwi (12 layers, 25).
base: ../quickstart.yaml
model:
  vqvae_run: runs/quickstart/vqvae
  frontend: {kind: logmel, n_mels: 80, hop: 160, channels: 64, conv_layers: 2, kernel: 3, dropout: 0.1}
  codetalker:
    d_model: 96            # quickstart size (preset vocaset: 1024 / 6 layers)
    layers: 2
    heads: 4
    dropout: 0.1
    period: 30
    motion_weight: 1.0     # reference LOSS.motion_weight
    reg_weight: 1.0        # reference LOSS.reg_weight (feature regularisation)
train:
  codetalker:
    epochs: 15
    optimizer: adam
    lr: 1.0e-3
    schedule: cosine
    warmup_steps: 20
    min_lr: 1.0e-4
    clip: 1.0
    batch_size: 1
    val_every: 5
    log_every: 10
run:
  dir: runs/codetalker
