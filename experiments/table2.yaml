# The paper's Table 2 as one experiment: PhonemeNet, its five ablations, the audio-driven FaceFormer
# and CodeTalker, and the zero / per-phoneme-mean baselines (always scored), on one corpus, with seeds.
#
#   phonemenet experiment run experiments/table2.yaml --out results/table2 --scale small --seeds 3
#   phonemenet experiment run experiments/table2.yaml --out results/t2_ict --set data.rig=../shared/ict-facekit
#   phonemenet experiment run experiments/table2.yaml --out results/mine --scale paper \
#       --set data.root=data/comocap --set data.rig=RIG --set run.device=cuda
#
# Stage 1 (the VQ-VAE) is trained once per seed and shared by every method of that seed, as in the
# paper. Each method is a stage plus an overlay config of overrides (experiments/ablations/), layered
# on the scale's config, so every ablation runs at every scale. Without --set data.root the corpus
# below is generated into OUT/corpus (on data.rig: the procedural head unless set).
#
# Keys: corpus.synth {kind, subjects, sentences, seed, rate: 30|60, held_out, audio, take_variation
# (>= 0: each take draws its style around its subject's, `data synth --take-variation`; 0 = none)};
# scales.NAME {config, corpus, evaluate, figures, sets: {METHOD: [key=value]}}; evaluate {samples,
# diversity_pairs, plot_sequences, phoneme_mean_unstressed (also the per-phoneme mean with stress
# ignored)}; figures {enabled, phone, panel, video}; reference; methods.NAME {stage, config, diagnose}.
corpus:
  synth: {kind: multi, subjects: 4, sentences: 40, seed: 0, rate: 60, held_out: 0.2}
scales:
  tiny:                      # CI: toy sizes, one epoch, a small corpus
    config: scales/tiny.yaml
    corpus: {synth: {subjects: 2, sentences: 10, held_out: 0.4}}
    evaluate: {samples: 2, diversity_pairs: 1, plot_sequences: 1}
    figures: {panel: 128}
  small:                     # the whole table in about an hour on 2 CPU cores (docs/results.md)
    config: scales/small.yaml
  paper:                     # the paper's Table 1 sizes (GPU / cluster)
    config: scales/paper.yaml
evaluate: {samples: 10, diversity_pairs: 5, plot_sequences: 3}
figures: {phone: SH, panel: 256, video: true}   # Figures 7 and 8 from seed 0 (experiment_figures.h)
reference: PhonemeNet        # the paired comparisons are made against this method
methods:
  PhonemeNet: {stage: phonemenet, diagnose: true}   # diagnose: also PhonemeNet/teacher_forced and /vq_recon
  wo_modulation: {stage: phonemenet, config: ablations/wo_modulation.yaml}
  wo_mlp: {stage: phonemenet, config: ablations/wo_mlp.yaml}
  wo_transformer: {stage: phonemenet, config: ablations/wo_transformer.yaml}
  repeat_adapter: {stage: phonemenet, config: ablations/repeat_adapter.yaml}
  no_vq_prior: {stage: phonemenet, config: ablations/no_vq_prior.yaml}
  FaceFormer: {stage: faceformer}
  CodeTalker: {stage: codetalker}
