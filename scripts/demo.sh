#!/usr/bin/env bash
# The main job, as far as it exists today: text -> phones and durations, a synthetic
# multi-subject corpus in real formats, inspection, and a prepared (chunked, split,
# cached) dataset. Text-to-animation synthesis arrives with the model issues.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x build/release/bin/phonemenet ]; then
  cmake --preset release >/dev/null
  cmake --build --preset release --target phonemenet_exe
fi
bin=build/release/bin/phonemenet
"$bin" --version
echo "== g2p: text -> ARPAbet phones with stress and 30 fps frame durations"
"$bin" g2p "The quick brown fox, 42 times."
echo "== data synth: a small synthetic COMOCAP-style corpus (4 subjects x 12 sentences)"
"$bin" data synth --out data/quickstart --kind multi --subjects 4 --sentences 12 --seed 0
echo "== data inspect"
"$bin" data inspect data/quickstart/subjects/S01/sent_0001.csv data/quickstart/subjects/S01/sent_0001.TextGrid procedural
echo "== data prepare (chunks, sentence-disjoint splits, cache)"
"$bin" data prepare --config experiments/quickstart.yaml
echo "demo: text-to-animation synthesis (train/synthesize) is not yet available; see the open issues."
