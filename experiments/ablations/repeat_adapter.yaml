# Ablation (paper Table 2): FastSpeech 2 length regulator (repeat each phoneme embedding) instead of interpolated keyframes.
# An overlay: only the keys this ablation changes. `phonemenet experiment run` layers it on the
# scale's config (experiments/scales/), so it runs at every scale; by hand: base: [CONFIG, this file].
model:
  adapter: {mode: repeat}
