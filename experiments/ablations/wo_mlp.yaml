# Ablation (paper Table 2): Global modulation branch (the MLPs) off; the local transformer branch stays.
# An overlay: only the keys this ablation changes. `phonemenet experiment run` layers it on the
# scale's config (experiments/scales/), so it runs at every scale; by hand: base: [CONFIG, this file].
model:
  modulation: {global: false}
