# FaceFormer (audio-driven baseline of Table 2), retrained from scratch on the quickstart corpus with
# the log-mel front end (no pretrained wav2vec 2.0 weights here). The corpus ships <utt>.wav per take.
#   phonemenet data synth --out data/quickstart --kind multi --subjects 4 --sentences 40
#   phonemenet train --config experiments/baselines/faceformer.yaml --stage faceformer
#   phonemenet evaluate --config experiments/quickstart.yaml --run runs/faceformer --run runs/codetalker \
#       --run runs/quickstart --out eval/baselines
#   phonemenet synthesize --run runs/faceformer --audio SPEECH.wav --out out/ff
# Reference sizes: model.faceformer.preset: vocaset (d 64, period 30) | biwi (d 128, period 25).
base: ../quickstart.yaml
model:
  frontend: {kind: logmel, n_mels: 80, hop: 160, channels: 64, conv_layers: 2, kernel: 3, dropout: 0.1}
  faceformer:
    preset: vocaset        # d_model 64, 1 layer, 4 heads, ffn 2·d, period 30
    teacher_forcing: true  # false: the reference's autoregressive training (slower)
train:
  faceformer:
    epochs: 15
    optimizer: adam
    lr: 1.0e-3
    schedule: cosine
    warmup_steps: 20
    min_lr: 1.0e-4
    clip: 1.0
    batch_size: 1          # as the reference
    val_every: 5
    log_every: 10
run:
  dir: runs/faceformer
