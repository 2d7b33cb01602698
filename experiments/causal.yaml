# What the causal motion decoder costs in quality: the paper's (non-causal) VQ-VAE decoder against the
# causal one `phonemenet stream` needs to hand out frames as they are made (docs/performance.md,
# "Streaming"). Same corpus, sizes, seeds and stage-2 recipe; only model.vqvae.causal differs, so the
# runner trains the causal method its own stage 1 (seed_S/causal/vqvae) next to the shared one.
#
#   phonemenet experiment run experiments/causal.yaml --out results/causal_small --scale small --seeds 3
#   phonemenet experiment run experiments/causal.yaml --out results/causal_qs --scale quickstart --seeds 3
#
# Both methods are diagnosed: their /vq_recon rows are stage 1's reconstruction of the test motion,
# i.e. the decoders compared on their own, and /teacher_forced the aligner given the true codes' context.
corpus:
  synth: {kind: multi, subjects: 4, sentences: 40, seed: 0, rate: 60, held_out: 0.2}
scales:
  tiny:                      # CI: toy sizes, one epoch
    config: scales/tiny.yaml
    corpus: {synth: {subjects: 2, sentences: 10, held_out: 0.4}}
    evaluate: {samples: 2, diversity_pairs: 1, plot_sequences: 1}
    figures: {panel: 128}
  quickstart:                # the demo recipe (experiments/quickstart.yaml; stage 1 for 12 epochs
                             # when docs/results.md's causal rows were measured, 24 since)
    config: quickstart.yaml
  small:                     # table2's small scale (stage 1 for 24 epochs)
    config: scales/small.yaml
  paper:
    config: scales/paper.yaml
evaluate: {samples: 10, diversity_pairs: 5, plot_sequences: 3}
figures: {phone: SH, panel: 256, video: false}
reference: paper_decoder
methods:
  paper_decoder: {stage: phonemenet, diagnose: true}
  causal: {stage: phonemenet, config: causal/causal.yaml, diagnose: true}
