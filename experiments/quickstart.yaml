# Quickstart: the synthetic multi-subject corpus, small enough to train both stages on 2 CPU cores
# in minutes:
#   phonemenet data synth --out data/quickstart --kind multi --subjects 4 --sentences 40
#   phonemenet train --config experiments/quickstart.yaml --stage vqvae
#   phonemenet train --config experiments/quickstart.yaml --stage phonemenet
#   phonemenet plot runs/quickstart
# (add --set data.root=DIR --set run.dir=DIR to use other folders; both stages share run.dir).
data:
  root: data/quickstart
  format: arkit
  rig: procedural
  fps: 30
  max_frames: 150
  split_file: auto   # ROOT/splits.yaml (the generator's held-out sentences) when present, else ratios
  split_ratios: [0.75, 0.125, 0.125]   # without splits.yaml (40 sentences: 30 train, 5 val, 5 test)
model:
  mode: multi                  # subject modulation on (4 synthetic speakers)
  # Stressed ARPAbet (AA0 AA1 AA2 ...; the paper's SpeechBrain table drops the digits): the corpus
  # opens the jaw by stress. And an alignment band of +-2 frames (the paper: the diagonal), so a frame
  # sees the phones it anticipates. With these and train.phonemenet.lip_weight 3 the demo's model
  # beats the per-phoneme mean on MVE and LVE beyond the paired interval on both seeds measured
  # (docs/results.md, "Fidelity").
  text_encoder: {d_model: 64, layers: 2, heads: 2, ffn: 128, dropout: 0.1, symbols: espnet}
  adapter: {mode: interpolate}
  # 8 codes of 16 dims per frame from a 256-code book: with 4 codes of 16 from 64 (hidden 64) the
  # reconstruction smoothed away the 3-5 frame lip closures of b/m/p (docs/training.md).
  vqvae: {hidden: 128, layers: 2, heads: 4, mlp: 256, face_quan_num: 8, n_embed: 256, dropout: 0.1}
  aligner: {d_model: 96, layers: 2, heads: 4, ffn: 192, dropout: 0.1, band: 2}
  modulation: {latent_dim: 8, mlp_hidden: 64, chunk: 10, local_layers: 1, local_heads: 2, local_ffn: 96}
train:
  vqvae:
    # 48 epochs with the lips counted 10 times (the paper: 1): at 24 epochs and weight 1 the code
    # space itself closed only 86 % of the demo's P/B/M spans (its lips stopped 1.3-2.9 mm apart
    # where the ground truth's meet at 0.5 mm), and so capped the model's closure; 48 epochs alone
    # did not fix it (71 %). 48 and 10: reconstruction closure 100 %, LVE 5.09 -> 1.68 mm², MVE
    # 0.303 -> 0.215 mm, and the demo's model LVE 5.94 -> 4.30 mm² (docs/results.md, "Fidelity").
    epochs: 48
    lip_weight: 10
    optimizer: adamw
    lr: 1.0e-3
    weight_decay: 0.01
    schedule: cosine
    warmup_steps: 20
    min_lr: 1.0e-4
    clip: 1.0
    batch_size: 1
    val_every: 3
    log_every: 10
  phonemenet:
    epochs: 12
    optimizer: adam
    lr: 5.0e-4
    schedule: cosine
    warmup_steps: 50
    min_lr: 1.0e-5
    clip: 1.0
    batch_size: 1
    val_every: 3
    log_every: 10
    # Train on what autoregressive inference feeds back (prefix decodes of the model's own codes)
    # instead of the ground truth: on this corpus it cut the generated LVE from 25.9 to 9.6 mm²
    # (docs/training.md; `evaluate --diagnose` shows the teacher-forced and VQ-VAE bounds).
    feedback: prefix
    scheduled_sampling: 1.0
    # The lips count 3 times in the motion term (the paper: 1): LVE 6.84 -> 5.94 mm² on the demo
    # (seed 0; 7.54 -> 6.05 on seed 1), where 9,555 coordinates otherwise drown a 2 mm lip miss.
    lip_weight: 3
run:
  dir: runs/quickstart
  seed: 0
  threads: 2
  device: cpu
