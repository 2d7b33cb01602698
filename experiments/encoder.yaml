# Does the TTS-pretrained phoneme encoder help? The experiment the paper implies (§3.2–3.3, §4.2): the
# same PhonemeNet with its FastSpeech 2 encoder pretrained on speech and frozen (the paper's setting),
# trained from scratch with the rest (every other config here), and random and frozen. Same corpus,
# seeds and statistics as experiments/table2.yaml (its keys are documented there).
#
# The pretrained encoder is made first, at the scale's sizes (from the repository root):
#   phonemenet pretrain encoder --config experiments/pretrain_encoder.yaml --scale small --out results/pretrain/small
#   phonemenet experiment run experiments/encoder.yaml --scale small --seeds 3 --out results/encoder
# (tiny and paper likewise: results/pretrain/tiny, results/pretrain/paper). docs/pretraining.md has the
# measured table.
corpus:
  synth: {kind: multi, subjects: 4, sentences: 40, seed: 0, rate: 60, held_out: 0.2}
scales:
  tiny:
    config: scales/tiny.yaml
    corpus: {synth: {subjects: 2, sentences: 10, held_out: 0.4}}
    evaluate: {samples: 2, diversity_pairs: 1, plot_sequences: 1}
    figures: {panel: 128}
    sets: {pretrained_frozen: [model.text_encoder.weights=results/pretrain/tiny/encoder.safetensors]}
  small:
    config: scales/small.yaml
    sets: {pretrained_frozen: [model.text_encoder.weights=results/pretrain/small/encoder.safetensors]}
  paper:
    config: scales/paper.yaml
    sets: {pretrained_frozen: [model.text_encoder.weights=results/pretrain/paper/encoder.safetensors]}
evaluate: {samples: 10, diversity_pairs: 5, plot_sequences: 3}
figures: {phone: SH, panel: 256, video: false}
reference: pretrained_frozen
methods:
  pretrained_frozen: {stage: phonemenet, config: encoder/pretrained_frozen.yaml}
  scratch: {stage: phonemenet, config: encoder/scratch.yaml}
  random_frozen: {stage: phonemenet, config: encoder/random_frozen.yaml}
