# Scale `tiny` of experiments/table2.yaml: every method and seed at toy sizes and one epoch, so that
# CI runs the whole experiment path (calibration, training, per-seed evaluation, table, figures) in
# about a minute. Its numbers mean nothing.
base: small.yaml
data:
  max_frames: 60
model:
  text_encoder: {d_model: 16, layers: 1, heads: 2, ffn: 32}
  vqvae: {hidden: 32, layers: 1, heads: 2, mlp: 64, face_quan_num: 4, n_embed: 32}
  aligner: {d_model: 32, layers: 1, heads: 2, ffn: 64}
  modulation: {latent_dim: 4, mlp_hidden: 16, local_layers: 1, local_heads: 2, local_ffn: 32}
  frontend: {channels: 16, conv_layers: 1}
  faceformer: {d_model: 16, heads: 2}
  codetalker: {d_model: 32, layers: 1, heads: 2}
train:
  vqvae: {epochs: 1, warmup_steps: 2, val_every: 1}
  phonemenet: {epochs: 1, warmup_steps: 2, val_every: 1}
  faceformer: {epochs: 1, warmup_steps: 2, val_every: 1}
  codetalker: {epochs: 1, warmup_steps: 2, val_every: 1}
