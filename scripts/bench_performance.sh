#!/usr/bin/env bash
# Every number of docs/performance.md's result table, in one run (about 6 minutes on 2 cores).
# Usage: scripts/bench_performance.sh [OUT_DIR] [TRAINED_RUN]
#   env: PHONEMENET_BIN (default build/release/bin/phonemenet), BENCH_DIR (the build's bin/ with
#   bench_rig and bench_dataset; skipped when absent), THREADS (2)
# Writes one JSON file per command into OUT_DIR and prints a summary table. TRAINED_RUN (e.g.
# runs/demo_ict from scripts/demo.sh) adds the fast mode's deviation on trained weights.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
B=${PHONEMENET_BIN:-$ROOT/build/release/bin/phonemenet}
OUT=${1:-/tmp/phonemenet_bench}
RUN=${2:-}
T=${THREADS:-2}
BIN_DIR=${BENCH_DIR:-$(dirname "$B")}
SINGLE=$ROOT/experiments/single_subject.yaml
MULTI=$ROOT/experiments/multi_subject.yaml
mkdir -p "$OUT"
pn() { "$B" -q --threads "$T" "$@"; }
echo "bench: ceiling, training steps (fused / stock optimizer, retained / system malloc) ..." >&2
pn bench ceiling >"$OUT/ceiling.json"
pn bench train --config "$SINGLE" --set model.text_encoder.weights= --stage both --repeats 6 >"$OUT/train.json"
pn bench train --config "$SINGLE" --set model.text_encoder.weights= --stage both --repeats 6 --optimizer stock >"$OUT/train_stock_optimizer.json"
PHONEMENET_MALLOC=system pn bench train --config "$SINGLE" --set model.text_encoder.weights= --stage both --repeats 6 >"$OUT/train_system_malloc.json"
echo "bench: inference at the paper sizes ..." >&2
pn bench inference --config "$SINGLE" --modes exact,fast --repeats 3 >"$OUT/inference.json"
for cs in "30 2" "0 2"; do
  set -- $cs
  pn bench inference --config "$SINGLE" --modes fast --chunk "$1" --sweeps "$2" --repeats 3 >"$OUT/fast_c$1_s$2.json"
done
for k in 1 10; do
  pn bench inference --config "$MULTI" --modes exact,fast --samples "$k" --repeats 1 >"$OUT/multi_k$k.json"
done
if [ -n "$RUN" ]; then
  echo "bench: fast-mode deviation on the trained run $RUN ..." >&2
  for cs in "50 2" "30 2" "30 6" "10 3" "0 10"; do
    set -- $cs
    pn bench inference --run "$RUN" --frames 150 --modes exact,fast --chunk "$1" --sweeps "$2" --repeats 2 \
      >"$OUT/trained_c$1_s$2.json"
  done
  for k in 1 10; do
    pn bench inference --run "$RUN" --frames 150 --modes exact,fast --samples "$k" --repeats 3 >"$OUT/trained_k$k.json"
  done
fi
if [ -x "$BIN_DIR/bench_rig" ] && [ -x "$BIN_DIR/bench_dataset" ]; then
  echo "bench: weights -> deltas, cache -> batches ..." >&2
  "$BIN_DIR/bench_rig" --benchmark_format=json >"$OUT/bench_rig.json"
  "$BIN_DIR/bench_dataset" --benchmark_format=json >"$OUT/bench_dataset.json"
fi
/usr/bin/python3 - "$OUT" <<'PY'
import glob, json, os, sys
out = sys.argv[1]
def load(name):
    p = os.path.join(out, name)
    return json.load(open(p)) if os.path.exists(p) else None
c = load("ceiling.json")
print(f"ceiling: sgemm {c['gemm_gflops']:.0f} GFLOP/s, sgemv {c['gemv_bandwidth_gbs']:.1f} GB/s, {c['threads']} threads")
for name in ("train", "train_stock_optimizer", "train_system_malloc"):
    j = load(name + ".json")
    for s in ("stage1", "stage2"):
        r = j[s]
        print(f"{name:22s} {s}: min {r['min_s']:.3f} s  median {r['median_s']:.3f} s  "
              f"({r['gflop']:.1f} GFLOP, {r['achieved_gflops']:.0f} GFLOP/s)")
for name in sorted(glob.glob(os.path.join(out, "*.json"))):
    base = os.path.basename(name)[:-5]
    if not (base.startswith("inference") or base.startswith("fast_") or base.startswith("multi_")
            or base.startswith("trained_")):
        continue
    j = json.load(open(name))
    for mode, r in j["modes"].items():
        dev = r.get("deviation_from_exact", {}).get("mean_vertex_error_pct")
        extra = f"  deviation {dev:.2f} %" if dev is not None else ""
        extra += f"  chunk {r['chunk']} sweeps {r['sweeps']}" if mode == "fast" else ""
        print(f"{base:22s} {mode:6s} K={j['samples']}: {r['min_s']:.3f} s (floor {r.get('floor_s', float('nan')):.3f}){extra}")
for name in ("bench_rig", "bench_dataset"):
    j = load(name + ".json")
    if not j:
        continue
    for b in j["benchmarks"]:
        keys = {k: b[k] for k in ("GFLOP/s", "items_per_second", "frames/s", "padding_%") if k in b}
        print(f"{b['name']:34s} {b['real_time']:.2f} {b['time_unit']} " +
              " ".join(f"{k}={v:.4g}" for k, v in keys.items()))
PY
