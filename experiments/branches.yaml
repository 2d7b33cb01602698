# Do the modulation branches matter when a subject's style varies from take to take? (issue 40,
# item 6; the paper's Table 2 ablations). The corpus of experiments/table2.yaml gives each synthetic
# subject one fixed style, so either branch alone carries the subject; here every take draws its own
# energy, jaw, spread, smile and brows around its subject's style (`data synth --take-variation`,
# datasets/synthetic/README.md). The claim to test: w/o MLP and w/o transformer are worse on MVE and
# LVE, with higher diversity.
#
#   phonemenet experiment run experiments/branches.yaml --scale small --seeds 3 --out results/branches
corpus:
  synth: {kind: multi, subjects: 4, sentences: 40, seed: 0, rate: 60, held_out: 0.2, take_variation: 0.5}
scales:
  tiny:
    config: scales/tiny.yaml
    corpus: {synth: {subjects: 2, sentences: 10, held_out: 0.4, take_variation: 0.5}}
    evaluate: {samples: 2, diversity_pairs: 1, plot_sequences: 1}
    figures: {panel: 128}
  small:
    config: scales/small.yaml
evaluate: {samples: 10, diversity_pairs: 5, plot_sequences: 3}
figures: {phone: SH, panel: 256, video: false}
reference: PhonemeNet
methods:
  PhonemeNet: {stage: phonemenet}
  wo_modulation: {stage: phonemenet, config: ablations/wo_modulation.yaml}
  wo_mlp: {stage: phonemenet, config: ablations/wo_mlp.yaml}
  wo_transformer: {stage: phonemenet, config: ablations/wo_transformer.yaml}
