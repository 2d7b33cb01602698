#!/usr/bin/env bash
# The paper's Table 2 family (PhonemeNet, its five ablations, FaceFormer, CodeTalker, zero and
# phoneme-mean) on one corpus, with seeds: a thin wrapper of `phonemenet experiment run`
# (experiments/table2.yaml; docs/results.md shows its output).
#
#   scripts/run_ablations.sh CORPUS OUT [--scale tiny|small|paper] [--seeds N] [--set key=value ...]
#
# CORPUS is your corpus folder (data.root), or "synth" for the spec's generated corpus. Stage 1 is
# trained once per seed and shared; finished runs are skipped and interrupted ones resumed when the
# same command is run again. Environment: PHONEMENET_BIN (default build/release/bin/phonemenet),
# SPEC (default experiments/table2.yaml). The default scale is `small`.
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: $0 CORPUS|synth OUT [--scale S] [--seeds N] [--set key=value ...]" >&2
  exit 2
fi
CORPUS=$1
OUT=$2
shift 2
HERE="$(cd "$(dirname "$0")/.." && pwd)"
BIN=${PHONEMENET_BIN:-$HERE/build/release/bin/phonemenet}
SPEC=${SPEC:-$HERE/experiments/table2.yaml}
root=()
[ "$CORPUS" != synth ] && root=(--set "data.root=$CORPUS")
exec "$BIN" experiment run "$SPEC" --out "$OUT" "${root[@]}" "$@"
