# Ablation (paper Table 2): No subject modulation at all (single-subject PhonemeNet on the multi-subject data).
# An overlay: only the keys this ablation changes. `phonemenet experiment run` layers it on the
# scale's config (experiments/scales/), so it runs at every scale; by hand: base: [CONFIG, this file].
model:
  mode: single
