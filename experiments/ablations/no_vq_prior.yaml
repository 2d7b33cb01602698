# Ablation (paper Table 2): No discrete motion prior: the aligner regresses vertex deltas directly (no stage 1 needed).
# An overlay: only the keys this ablation changes. `phonemenet experiment run` layers it on the
# scale's config (experiments/scales/), so it runs at every scale; by hand: base: [CONFIG, this file].
model:
  use_vq_prior: false
