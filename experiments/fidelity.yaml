# Fidelity (issue 40): each place where this implementation departs from the paper, or where the
# paper is silent, as one overlay against the current default (`PhonemeNet`: quickstart/small's
# prefix feed, stressed symbols, alignment band 2 and lip weight 3; the paper's choices are the
# overlays), with the same corpus, seeds, stage 1 (shared per seed: no overlay here changes the
# VQ-VAE) and statistics as experiments/table2.yaml (its keys are documented there). Every row
# changes one thing.
#
#   phonemenet experiment run experiments/fidelity.yaml --scale small --seeds 3 --out results/fidelity
#   phonemenet experiment run experiments/fidelity.yaml --scale small --seeds 2 --out results/fidelity_ict \
#       --set data.rig=../shared/ict-facekit
#
# docs/results.md ("Fidelity") has the measured rows and the choices made from them.
corpus:
  synth: {kind: multi, subjects: 4, sentences: 40, seed: 0, rate: 60, held_out: 0.2}
scales:
  tiny:                      # CI: toy sizes, one epoch; its numbers mean nothing
    config: scales/tiny.yaml
    corpus: {synth: {subjects: 2, sentences: 10, held_out: 0.4}}
    evaluate: {samples: 2, diversity_pairs: 1, plot_sequences: 1}
    figures: {panel: 128}
  small:
    config: scales/small.yaml
evaluate: {samples: 10, diversity_pairs: 5, plot_sequences: 3, phoneme_mean_unstressed: true}
figures: {phone: SH, panel: 256, video: false}
reference: PhonemeNet
methods:
  PhonemeNet: {stage: phonemenet, diagnose: true}   # the default; /teacher_forced, /train_fed, /vq_recon
  teacher_forcing: {stage: phonemenet, config: fidelity/teacher_forcing.yaml, diagnose: true}
  unstressed: {stage: phonemenet, config: fidelity/unstressed.yaml}
  diagonal: {stage: phonemenet, config: fidelity/diagonal.yaml}
  element_mean: {stage: phonemenet, config: fidelity/element_mean.yaml}
  feature_weight_20: {stage: phonemenet, config: fidelity/feature_weight_20.yaml}
  lip_weight_1: {stage: phonemenet, config: fidelity/lip_weight_1.yaml}
  lip_weight_10: {stage: phonemenet, config: fidelity/lip_weight_10.yaml}
  posterior_motion: {stage: phonemenet, config: fidelity/posterior_motion.yaml}
  local_kl_sum: {stage: phonemenet, config: fidelity/local_kl_sum.yaml}
