#!/usr/bin/env bash
# Trains the Table 2 family (full PhonemeNet + ablations) on one corpus and evaluates them into one
# table (once `phonemenet evaluate` exists).
#
#   scripts/run_ablations.sh CORPUS OUT [--set key=value ...]
#
# Stage 1 (the VQ-VAE) is trained once, in OUT/full/vqvae, and every variant's stage 2 reuses it
# (model.vqvae_run). Extra arguments go to every `phonemenet train` call (e.g. shorter runs:
# `--set train.phonemenet.epochs=5`). A stage whose run finished (metrics.jsonl ends with an `end`
# line) is skipped; an interrupted one is resumed. Environment:
#   PHONEMENET_BIN   the executable (default build/release/bin/phonemenet)
#   BASE             the full-model config (default experiments/multi_subject.yaml)
#   ABLATIONS        space-separated variant names (default: all of experiments/ablations/)
set -euo pipefail
if [ $# -lt 2 ]; then
  echo "usage: $0 CORPUS OUT [--set key=value ...]" >&2
  exit 2
fi
CORPUS=$1
OUT=$2
shift 2
HERE="$(cd "$(dirname "$0")/.." && pwd)"
BIN=${PHONEMENET_BIN:-$HERE/build/release/bin/phonemenet}
BASE=${BASE:-$HERE/experiments/multi_subject.yaml}
ABLATIONS=${ABLATIONS:-"wo_modulation wo_mlp wo_transformer repeat_adapter no_vq_prior"}
mkdir -p "$OUT"

finished() { [ -f "$1/metrics.jsonl" ] && tail -n 1 "$1/metrics.jsonl" | grep -q '"kind":"end"'; }

train() {  # train CONFIG STAGE RUN_DIR [extra...]
  local cfg=$1 stage=$2 dir=$3
  shift 3
  if finished "$dir/$stage"; then
    echo "run_ablations: $dir/$stage is finished, skipping" >&2
    return
  fi
  local resume=()
  [ -f "$dir/$stage/checkpoints/last.pt" ] && resume=(--resume)
  "$BIN" train --config "$cfg" --stage "$stage" --set "data.root=$CORPUS" --set "run.dir=$dir" \
    --set "data.cache_dir=$OUT/cache" "${resume[@]}" "$@" >"$dir.$stage.json"
}

mkdir -p "$OUT/full"
train "$BASE" vqvae "$OUT/full" "$@"
train "$BASE" phonemenet "$OUT/full" "$@"
runs=("$OUT/full")
for a in $ABLATIONS; do
  cfg="$HERE/experiments/ablations/$a.yaml"
  mkdir -p "$OUT/$a"
  train "$cfg" phonemenet "$OUT/$a" --set "model.vqvae_run=$OUT/full/vqvae" "$@"
  runs+=("$OUT/$a")
done

"$BIN" plot "${runs[@]}" --out "$OUT/loss_curves.png" >/dev/null

run_args=()
for r in "${runs[@]}"; do run_args+=(--run "$r"); done
# The evaluation config: the base experiment on this corpus.
printf 'base: %s\ndata:\n  root: %s\n  cache_dir: %s\n' "$(realpath "$BASE")" "$(realpath "$CORPUS")" \
  "$(realpath "$OUT")/cache" >"$OUT/eval_config.yaml"
if "$BIN" evaluate --config "$OUT/eval_config.yaml" "${run_args[@]}" --out "$OUT/eval" \
    >"$OUT/eval.json" 2>"$OUT/eval.log"; then
  echo "run_ablations: table in $OUT/eval (summary $OUT/eval.json)" >&2
else
  echo "run_ablations: evaluation failed or not available yet (see $OUT/eval.log); runs are in $OUT" >&2
fi
echo "run_ablations: loss curves $OUT/loss_curves.png" >&2
