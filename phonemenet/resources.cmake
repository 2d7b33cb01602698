# Data files embedded into the library (paths relative to the repository root).
# Read them with phonemenet::resource("path"). One line per file; keep sorted by area.
set(PHONEMENET_RESOURCES
  phonemenet/core/resources.h  # self-test entry
  phonemenet/text/symbols/espnet.txt
  phonemenet/text/symbols/ipa_to_arpabet.tsv
  phonemenet/text/symbols/speechbrain.txt
  datasets/rigs/ict_facekit_regions.txt  # ICT-FaceKit vertex regions (scripts/derive_ict_regions.py)
  datasets/synthetic/pretrain_sentences.txt  # pretrain encoder: its default sentence source
  datasets/synthetic/sentences.txt  # synthetic corpus: sentence list, templates, word lists
  datasets/synthetic/visemes.tsv    # synthetic corpus: phone -> ARKit viseme targets
  scripts/plot_experiment.py  # `phonemenet experiment run` figures (/usr/bin/python3 + matplotlib)
  scripts/plot_probe.py  # `phonemenet pretrain encoder` figures/probe.png
  scripts/plot_runs.py  # `phonemenet plot` (run with /usr/bin/python3 + matplotlib)
)
