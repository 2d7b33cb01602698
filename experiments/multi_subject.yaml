# PhonemeNet, multi-subject (paper Table 1 and §3.7): COMOCAP-style ARKit captures expanded to
# vertex deltas on the ICT-FaceKit rig; codebook 256, modulation chunk 10, 100 / 200 epochs,
# stage-2 learning rate 1e-6 (Adam 0.9/0.999, eps 1e-8, no weight decay, warm-up + cosine, clipping,
# batch 1). Stage 1 follows CodeTalker's VOCASET recipe (AdamW 1e-4, StepLR 20 / 0.5) with d = 384.
#   phonemenet train --config experiments/multi_subject.yaml --stage vqvae --set data.root=DIR
#   phonemenet train --config experiments/multi_subject.yaml --stage phonemenet --set data.root=DIR
# The paper's frozen, TTS-pretrained FastSpeech 2 encoder (model.text_encoder.weights) is made here
# first, from the repository root (docs/pretraining.md; a GPU: add --set run.device=cuda):
#   phonemenet pretrain encoder --config experiments/pretrain_encoder.yaml --scale paper --out results/pretrain/paper
# To train the encoder from scratch instead: --set model.text_encoder.weights=""
data:
  root: data/comocap
  format: arkit
  rig: ../shared/ict-facekit      # download: see README (ICT-FaceKit, MIT licence)
  fps: 30
  max_frames: 150
model:
  mode: multi
  text_encoder:
    weights: results/pretrain/paper/encoder.safetensors   # pretrain encoder --scale paper; frozen (paper)
  adapter: {mode: interpolate}
  vqvae: {hidden: 384, layers: 6, heads: 8, mlp: 1536, face_quan_num: 16, n_embed: 256, beta: 0.25}
  aligner: {d_model: 1024, layers: 6, heads: 4, ffn: 2048, dropout: 0.1, period: 30}
  modulation: {global: true, local: true, chunk: 10}
  use_vq_prior: true
  kl_weight: 0.001
train:
  vqvae:
    epochs: 100
    optimizer: adamw
    lr: 1.0e-4
    weight_decay: 0.01
    schedule: step
    step_size: 20
    step_gamma: 0.5
    batch_size: 1
    val_every: 10
    checkpoint_every: 10
  phonemenet:
    epochs: 200
    optimizer: adam
    lr: 1.0e-6
    betas: [0.9, 0.999]
    eps: 1.0e-8
    weight_decay: 0.0
    schedule: cosine
    warmup_steps: 1000
    clip: 1.0
    batch_size: 1
    val_every: 10
    checkpoint_every: 20
run:
  dir: runs/multi_subject
  seed: 0
  threads: 0
  device: cpu
