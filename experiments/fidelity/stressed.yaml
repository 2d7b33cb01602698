# Fidelity (issue 40): stressed ARPAbet input symbols (the espnet table: AA0 AA1 AA2 ...) instead of the
# stress-free SpeechBrain table; the corpus and phoneme_mean use stress. An overlay.
model:
  text_encoder: {symbols: espnet}
