#!/usr/bin/env bash
# Data-parallel scaling of stage 2 at the quickstart sizes (docs/distributed.md "Scaling measured here"):
# 1 process x 1 thread, 1 process x 2 threads, 2 processes x 1 thread (--nproc 2), batch 1 per process.
# Usage: scripts/bench_distributed.sh [WORK_DIR]   (env: PHONEMENET_BIN, STEPS=50, REPS=2)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
B=${PHONEMENET_BIN:-$ROOT/build/release/bin/phonemenet}
CFG=$ROOT/experiments/quickstart.yaml
D=${1:-/tmp/phonemenet_bench_distributed}
C=$D/corpus
STEPS=${STEPS:-50}
REPS=${REPS:-2}
mkdir -p "$D"
[ -d "$C" ] || "$B" -q data synth --out "$C" --kind multi --subjects 4 --sentences 12 --seed 1 >/dev/null
if [ ! -f "$D/stage1/vqvae/checkpoints/last.pt" ]; then
  "$B" -q --threads 2 train --config "$CFG" --stage vqvae --set data.root="$C" --set run.dir="$D/stage1" \
    --set train.vqvae.max_steps=10 >/dev/null
fi
run() {  # name threads nproc rep
  local dir=$D/run_$1_$4 extra=()
  rm -rf "$dir"
  [ "$3" -gt 1 ] && extra=(--nproc "$3")
  "$B" -q --threads "$2" train --config "$CFG" --stage phonemenet --set data.root="$C" --set run.dir="$dir" \
    --set model.vqvae_run="$D/stage1/vqvae" --set train.phonemenet.max_steps="$STEPS" \
    --set train.phonemenet.log_every=10 --set train.phonemenet.val_every=1000 --set train.phonemenet.epochs=1000 \
    "${extra[@]}" >"$dir.json" 2>"$dir.err"
  /usr/bin/python3 - "$dir/phonemenet/metrics.jsonl" "$1" "$3" <<'PY'
import json, sys
steps = [j for j in map(json.loads, filter(str.strip, open(sys.argv[1]))) if j["kind"] == "step"]
rates = [j["samples_per_s"] for j in steps[1:]]  # 10-step windows after the first (warm-up)
sps = sum(rates) / len(rates)
print(f"{sys.argv[2]:>12}: {sps / int(sys.argv[3]):6.2f} steps/s {sps:6.2f} samples/s")
PY
}
uptime
for rep in $(seq "$REPS"); do
  run 1proc_1thr 1 1 "$rep"
  run 1proc_2thr 2 1 "$rep"
  run 2proc_1thr 1 2 "$rep"
done
uptime
