# Fidelity (issue 40): the stress-free SpeechBrain symbol table (the paper's pretrained FastSpeech 2)
# instead of quickstart/small's stressed ARPAbet (the espnet table: AA0 AA1 AA2 ...); the corpus
# renders the jaw by stress. An overlay (see experiments/ablations/wo_mlp.yaml).
model:
  text_encoder: {symbols: speechbrain}
