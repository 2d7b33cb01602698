#!/usr/bin/env bash
# Builds every libFuzzer target (clang, ASan + UBSan) and runs each to a number of executions,
# seeded with the hand-written fixtures in tests/data. Prints one line per target:
#   target  executions  seconds  exec/s  result
# and exits non-zero when any target crashed (the crash input is kept in build/fuzz/crashes/).
#
#   scripts/fuzz_all.sh                 # 1,000,000 executions per target
#   scripts/fuzz_all.sh 100000 npy wav  # fewer executions, some targets
#   FUZZ_MAX_LEN=65536 scripts/fuzz_all.sh  # longer inputs (default 4096 bytes; slower per execution)
#   FUZZ_LOCK=/tmp/build.lock scripts/fuzz_all.sh  # build under flock (the runs themselves do not hold it)
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-1000000}"
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(llf_csv beat_json textgrid npy safetensors mesh wav glb livelink)

if [ ! -f build/fuzz/build.ninja ]; then
  CC=clang CXX=clang++ cmake -S . -B build/fuzz -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DPHONEMENET_BUILD_FUZZERS=ON >/dev/null
fi
# FUZZ_LOCK=FILE: hold flock(FILE) while building (machines where builds take turns).
${FUZZ_LOCK:+flock "$FUZZ_LOCK"} cmake --build build/fuzz --target "${targets[@]/#/fuzz_}"

# Seeds written at fuzz time (build/fuzz/seeds): the .glb files of tests/data/glb as fuzz_glb's
# "JSON, 0 byte, BIN" inputs (mutations of those keep a valid container), and Live Link packets.
make_seeds() {
  mkdir -p build/fuzz/seeds/glb build/fuzz/seeds/livelink
  python3 - <<'PY'
import glob, os, struct
for path in glob.glob("tests/data/glb/*.glb"):
    b = open(path, "rb").read()
    jlen = struct.unpack_from("<I", b, 12)[0]
    j = b[20:20 + jlen]
    rest = b[20 + jlen:]
    bin_bytes = rest[8:8 + struct.unpack_from("<I", rest, 0)[0]] if len(rest) >= 8 else b""
    name = os.path.basename(path)[:-4]
    open("build/fuzz/seeds/glb/%s.json+bin" % name, "wb").write(j.rstrip(b" ") + b"\0" + bin_bytes)

def packet(device, subject, frame):
    out = bytes([6])
    for s in (device, subject):
        out += struct.pack(">I", len(s)) + s
    out += struct.pack(">ifii", frame, 0.25, 60, 1) + bytes([61])
    return out + b"".join(struct.pack(">f", (k % 7) / 7.0) for k in range(61))
a, b = packet(b"phonemenet", b"S01", 7), packet(b"dev\xc3\xa9", b"a longer subject name", 8)
open("build/fuzz/seeds/livelink/packet", "wb").write(a)
open("build/fuzz/seeds/livelink/capture", "wb").write(a + b)
PY
}

seeds_for() {
  case "$1" in
    llf_csv) echo tests/data/llf tests/data/corpus/llf_real/subjects/R01 tests/data/corpus/llf/subjects/A01 ;;
    beat_json) echo tests/data/corpus/beat/subjects/2_scott ;;
    textgrid) echo tests/data/textgrid ;;
    mesh) echo tests/data/mesh ;;
    glb) echo tests/data/glb build/fuzz/seeds/glb ;;
    livelink) echo build/fuzz/seeds/livelink ;;
    *) echo "" ;;
  esac
}
make_seeds

status=0
mkdir -p build/fuzz/crashes
printf '%-18s %12s %9s %9s  %s\n' target executions seconds exec/s result
for t in "${targets[@]}"; do
  work="build/fuzz/corpus/$t"
  mkdir -p "$work"
  log="build/fuzz/$t.log"
  t0=$(date +%s.%N)
  rc=0
  # shellcheck disable=SC2046
  "build/fuzz/bin/fuzz_$t" -runs="$runs" -max_len="${FUZZ_MAX_LEN:-4096}" -artifact_prefix="build/fuzz/crashes/${t}_" \
    -print_final_stats=1 "$work" $(seeds_for "$t") >"$log" 2>&1 || rc=$?
  t1=$(date +%s.%N)
  execs="$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo '?')"
  secs="$(echo "$t1 - $t0" | bc)"
  rate="$( [ "$execs" != '?' ] && echo "$execs / $secs" | bc || echo '?')"
  result="ok (0 crashes)"
  if [ $rc -ne 0 ]; then
    result="CRASH (exit $rc, see $log)"
    status=1
  fi
  printf '%-18s %12s %9.1f %9s  %s\n' "$t" "$execs" "$secs" "$rate" "$result"
done
exit $status
