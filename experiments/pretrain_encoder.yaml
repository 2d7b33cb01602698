# Pretraining the phoneme encoder PhonemeNet freezes (paper §3.2–3.3): FastSpeech 2 trained as a TTS
# model on speech that flite makes here, from the synthetic corpus' sentence material, in several voices.
# Not an experiment config: `phonemenet pretrain encoder` reads it (train/pretrain_encoder.h).
#
#   phonemenet pretrain encoder --config experiments/pretrain_encoder.yaml --scale small \
#       --out results/pretrain/small          # the encoder of experiments/encoder/pretrained_frozen.yaml
#   phonemenet pretrain encoder --config experiments/pretrain_encoder.yaml --scale paper \
#       --out results/pretrain/paper --set run.device=cuda
#
# It writes DIR/encoder.safetensors (load it with model.text_encoder.weights; the encoder sizes below must
# equal the PhonemeNet config's model.text_encoder sizes), DIR/probe.json, DIR/figures/{loss,mel}.png.
# docs/pretraining.md has the measured runs. Resume an interrupted run with --resume.
pretrain:
  voices: [kal16, awb, rms, slt]   # flite voices (kal 8 kHz diphone, kal16, awb, rms, slt)
  sentences: 2000                  # distinct texts; every voice speaks every one
  sentence_source: builtin         # builtin | corpus (the synthetic corpus' material) | a file
  held_out: 0.1                    # half validation (held-out loss, probe fit), half test (probe score, mel figure)
  sentence_seed: 0
  stretch: 1.0                     # flite duration_stretch
  probe_sentences: 0               # 0 = every held-out sentence
model:
  # The encoder PhonemeNet takes: these sizes and symbols are experiments/quickstart.yaml's (= scales/small.yaml's).
  text_encoder: {d_model: 64, layers: 2, heads: 2, ffn: 128, dropout: 0.1, symbols: espnet}
  decoder: {layers: 2}
  variance: {kernel: 3, dropout: 0.5}
  n_mels: 80
train:
  encoder:                         # the Trainer's keys (as train.vqvae of an experiment config)
    epochs: 20
    optimizer: adam
    lr: 2.0e-3
    schedule: cosine
    warmup_steps: 100
    min_lr: 1.0e-4
    clip: 1.0
    batch_size: 16
    val_every: 1
    log_every: 20
run:
  seed: 0
  threads: 2
  device: cpu
scales:
  tiny:                            # CI: toy sizes (= scales/tiny.yaml's encoder), a few sentences
    pretrain: {voices: [kal16, slt], sentences: 12, held_out: 0.34}
    model:
      text_encoder: {d_model: 16, layers: 1, heads: 2, ffn: 32}
      decoder: {layers: 1}
      n_mels: 20
    train: {encoder: {epochs: 2, batch_size: 4, warmup_steps: 2, log_every: 2}}
  small: {}                        # the sizes above: measured on 2 CPU cores in docs/pretraining.md
  paper:                           # SpeechBrain's LJSpeech FastSpeech 2 sizes (= scales/paper.yaml's encoder)
    pretrain: {sentences: 6000}
    model:
      text_encoder: {d_model: 384, layers: 4, heads: 2, ffn: 1024, dropout: 0.2, symbols: speechbrain}
      decoder: {layers: 4}
    train: {encoder: {epochs: 60, lr: 1.0e-3, warmup_steps: 4000, batch_size: 32}}
