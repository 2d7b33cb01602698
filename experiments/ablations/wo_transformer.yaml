# Ablation (paper Table 2): Local modulation branch (the chunk transformers) off; the global MLP branch stays.
# An overlay: only the keys this ablation changes. `phonemenet experiment run` layers it on the
# scale's config (experiments/scales/), so it runs at every scale; by hand: base: [CONFIG, this file].
model:
  modulation: {local: false}
