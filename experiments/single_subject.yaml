# PhonemeNet, single subject (paper Table 1 and §3.7): mesh sequences of one subject (|V| = 7,474 in
# the paper), codebook 128, no modulation, 1k / 4k epochs, stage-2 learning rate 1e-5 (Adam
# 0.9/0.999, eps 1e-8, no weight decay, warm-up + cosine, clipping, batch 1).
# The paper's frozen, TTS-pretrained FastSpeech 2 encoder (model.text_encoder.weights) is made here
# first, from the repository root (docs/pretraining.md; a GPU: add --set run.device=cuda):
#   phonemenet pretrain encoder --config experiments/pretrain_encoder.yaml --scale paper --out results/pretrain/paper
# To train the encoder from scratch instead: --set model.text_encoder.weights=""
data:
  root: data/single_subject
  format: meshes                  # DIR/neutral.obj, DIR/<utt>/*.obj or DIR/<utt>.npy, DIR/<utt>.TextGrid
  rig: procedural                 # set to the subject's rig folder/manifest (vertex count and mask)
  fps: 30
  max_frames: 150
model:
  mode: single
  text_encoder:
    weights: results/pretrain/paper/encoder.safetensors   # pretrain encoder --scale paper; frozen (paper)
  adapter: {mode: interpolate}
  vqvae: {hidden: 384, layers: 6, heads: 8, mlp: 1536, face_quan_num: 16, n_embed: 128, beta: 0.25}
  aligner: {d_model: 1024, layers: 6, heads: 4, ffn: 2048, dropout: 0.1, period: 30}
  use_vq_prior: true
train:
  vqvae:
    epochs: 1000
    optimizer: adamw
    lr: 1.0e-4
    weight_decay: 0.01
    schedule: step
    step_size: 20
    step_gamma: 0.5
    batch_size: 1
    val_every: 50
    checkpoint_every: 100
  phonemenet:
    epochs: 4000
    optimizer: adam
    lr: 1.0e-5
    betas: [0.9, 0.999]
    eps: 1.0e-8
    weight_decay: 0.0
    schedule: cosine
    warmup_steps: 500
    clip: 1.0
    batch_size: 1
    val_every: 50
    checkpoint_every: 200
run:
  dir: runs/single_subject
  seed: 0
  threads: 0
  device: cpu
