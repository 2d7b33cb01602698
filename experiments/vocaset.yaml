# PhonemeNet on VOCASET as FaceFormer and CodeTalker preprocess it (datasets/README.md, `vocaset`):
# DIR/vertices_npy/<subject>_<sentence>.npy, DIR/wav/, DIR/templates/ (from templates.pkl), and your
# transcripts in DIR/transcripts/<subject>_<sentence>.txt (aligned from the audio: data.alignments: auto)
# or TextGrids in DIR/textgrids/. The full FLAME mesh (5,023 vertices), no rig, no face mask; each
# subject's offsets are from its own template. Stage 1 has CodeTalker's VOCASET stage-1 sizes, so a
# converted CodeTalker checkpoint can be the frozen stage 1 (docs/baselines.md):
#   /usr/bin/python3 scripts/convert_vocaset_templates.py DIR/templates.pkl
#   phonemenet data prepare --config experiments/vocaset.yaml --set data.root=DIR
#   /usr/bin/python3 scripts/convert_codetalker.py vocaset_stage1.pth.tar stage1.safetensors --heads 8
#   phonemenet train --config experiments/vocaset.yaml --stage phonemenet --set data.root=DIR \
#       --set model.vqvae.weights=stage1.safetensors
# (or train stage 1 here: --stage vqvae, with model.vqvae.weights left empty).
data:
  root: data/vocaset
  format: vocaset
  source_fps: 60                  # VOCASET; BIWI: 25
  fps: 30
  max_frames: 150
  alignments: auto
model:
  mode: multi
  text_encoder:
    weights: ""
  adapter: {mode: interpolate}
  vqvae: {hidden: 1024, layers: 6, heads: 8, mlp: 1536, face_quan_num: 16, n_embed: 256, beta: 0.25,
          codetalker_compat: true, weights: ""}
  aligner: {d_model: 1024, layers: 6, heads: 4, ffn: 2048, dropout: 0.1, period: 30}
  modulation: {global: true, local: true, chunk: 10}
  use_vq_prior: true
  kl_weight: 0.001
train:
  vqvae:
    epochs: 200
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
  dir: runs/vocaset
  seed: 0
  threads: 0
  device: cpu
