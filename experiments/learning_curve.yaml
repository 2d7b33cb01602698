# A learning curve (issue 40): does the discrete motion prior close its gap to direct regression as
# data grows, as the paper's COMOCAP setting suggests? 40, 160 and 640 training sentences (4
# subjects; held_out 0.2 of the sentences are validation and test) at one fixed step budget, so
# only the data changes: rows PhonemeNet (with its VQ bound, PhonemeNet/vq_recon), no_vq_prior and
# phoneme_mean (always scored). Each scale is its own experiment folder:
#
#   for n in 40 160 640; do
#     phonemenet experiment run experiments/learning_curve.yaml --scale n$n --seeds 1 --out results/learning/n$n
#   done
#   scripts/plot_learning_curve.py results/learning/n40 results/learning/n160 results/learning/n640 \
#       --out docs/figures/learning_curve.png
corpus:
  synth: {kind: multi, subjects: 4, sentences: 50, seed: 0, rate: 60, held_out: 0.2, audio: false}
scales:
  tiny:                      # CI: toy sizes, one epoch; its numbers mean nothing
    config: scales/tiny.yaml
    corpus: {synth: {subjects: 2, sentences: 10, held_out: 0.4}}
    evaluate: {samples: 2, diversity_pairs: 1, plot_sequences: 1}
    figures: {panel: 128}
  n40:
    config: learning/n40.yaml
    corpus: {synth: {sentences: 50}}
  n160:
    config: learning/n160.yaml
    corpus: {synth: {sentences: 200}}
  n640:
    config: learning/n640.yaml
    corpus: {synth: {sentences: 800}}
evaluate: {samples: 2, diversity_pairs: 1, plot_sequences: 3}
figures: {phone: SH, panel: 256, video: false}
reference: PhonemeNet
methods:
  PhonemeNet: {stage: phonemenet, diagnose: true}
  no_vq_prior: {stage: phonemenet, config: ablations/no_vq_prior.yaml}
