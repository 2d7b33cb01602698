#!/usr/bin/env bash
# Bad inputs and faults against the built CLI (README: "What is checked"): every case must end in
# one clear error or a reported repair, never a wrong answer with exit 0. Needs the procedural demo
# (PHONEMENET_ICT_DIR=/none scripts/demo.sh). Prints one line per case; exits 1 if any case fails.
#   scripts/check_reliability.sh [WORK_DIR]   (default /tmp/phonemenet_reliability)
set -u
cd "$(dirname "$0")/.."
B=build/release/bin/phonemenet
[ -x build/ci/bin/phonemenet ] && B=build/ci/bin/phonemenet
C="${1:-/tmp/phonemenet_reliability}/run.$$"  # a fresh folder each time; nothing is deleted
mkdir -p "$C"
run="runs/demo_procedural/phonemenet"
cfg=(--config experiments/quickstart.yaml --set data.root=data/demo_procedural --set run.dir=runs/demo_procedural)
pass=0; fail=0
check() {  # check NAME EXPECTED_RC PATTERN -- CMD...
  local name="$1" want="$2" pat="$3"; shift 4
  local out rc
  out=$("$@" 2>&1 >/dev/null); rc=$?
  if [ "$rc" = "$want" ] && grep -q -- "$pat" <<<"$out"; then pass=$((pass+1)); echo "ok   $name (exit $rc)";
  else fail=$((fail+1)); echo "FAIL $name: exit $rc, wanted $want /$pat/: $(head -c 300 <<<"$out")"; fi
}
check "temperature nan" 2 "got nan" -- $B synthesize --run $run --text "Bob." --temperature nan --out $C/t1
check "temperature inf" 2 "got inf" -- $B synthesize --run $run --text "Bob." --temperature inf --out $C/t2
# corrupt checkpoint: one flipped bit inside a weight (a run copy)
cp -r runs/demo_procedural $C/run_bits
/usr/bin/python3 - $C/run_bits/phonemenet/checkpoints/best.pt <<'PY'
import sys
p=sys.argv[1]; b=bytearray(open(p,'rb').read()); i=len(b)//2; b[i]^=0x10; open(p,'wb').write(b)
PY
check "flipped bit: synthesize" 1 "checksum mismatch" -- $B synthesize --run $C/run_bits/phonemenet --text "Bob." --out $C/t3
check "flipped bit: evaluate" 1 "checksum mismatch" -- $B evaluate "${cfg[@]}" --run $C/run_bits --out $C/e1
check "text empty" 1 "--text is empty" -- $B synthesize --run $run --text "" --out $C/t4
check "text-file is a folder" 1 "is a folder" -- $B synthesize --run $run --text-file $C --out $C/t5
check "config is a folder" 1 "is a folder" -- $B model summary --config $C
check "threads 999" 2 "got 999" -- $B --threads 999 g2p "Bob."
check "bench bad mode" 1 "turbo" -- $B bench inference --config experiments/quickstart.yaml --modes exact,turbo
long=$(printf 'Bob paid me a visit. %.0s' $(seq 1 500))
check "10 kB text" 1 "characters, more than" -- $B synthesize --run $run --text "$long" --out $C/t6
mkdir -p $C/notours && echo x > $C/notours/thesis.tex
check "out folder with other files" 1 "which is not part of an export" -- $B synthesize --run $run --text "Bob." --out $C/notours
# a synthesize over an earlier export replaces it whole
$B -q synthesize --run $run --text "Bob paid me a visit." --out $C/re --formats npy,mp4 >/dev/null 2>&1
$B -q synthesize --run $run --text "Bob." --out $C/re --formats npy >/dev/null 2>&1
if [ ! -e $C/re/video.mp4 ] && [ -e $C/re/deltas.npy ]; then pass=$((pass+1)); echo "ok   re-export replaces the old one whole (no stale video.mp4)"; else fail=$((fail+1)); echo "FAIL re-export left a stale video.mp4"; fi
# incomplete corpus
cp -r data/demo_procedural $C/corpus_inc && sed -i 's/^complete: true/complete: false/' $C/corpus_inc/corpus.yaml
check "complete: false" 1 "complete: false" -- $B data prepare --config experiments/quickstart.yaml --set data.root=$C/corpus_inc --set run.dir=$C/run_inc
# cache content
cp -r data/demo_procedural $C/corpus_c
$B -q data prepare --config experiments/quickstart.yaml --set data.root=$C/corpus_c --set run.dir=$C/run_c >/dev/null 2>&1
/usr/bin/python3 - $C/run_c/cache/corpus.pncache <<'PY'
import sys, struct
p=sys.argv[1]; b=bytearray(open(p,'rb').read()); b[-8:-4]=struct.pack('<f', float('nan')); open(p,'wb').write(b)
PY
check "NaN in the cache" 0 "failed its content check and was rebuilt" -- $B data prepare --config experiments/quickstart.yaml --set data.root=$C/corpus_c --set run.dir=$C/run_c
# headerless and UTF-16 LLF CSV
f=data/demo_procedural/subjects/S01/sent_0001.csv
tail -n +2 $f > $C/headless.csv
check "CSV without header" 1 "no header row" -- $B data inspect $C/headless.csv
/usr/bin/python3 -c "import sys; open('$C/utf16.csv','wb').write(open('$f','rb').read().decode().encode('utf-16'))"
check "UTF-16 CSV reads" 0 "" -- $B data inspect $C/utf16.csv
# two writers, and SIGINT
tiny=(--set data.root=data/demo_procedural --set train.vqvae.epochs=1000 --set run.threads=1)
$B -q train --config experiments/quickstart.yaml --stage vqvae "${tiny[@]}" --set run.dir=$C/run_lock >/dev/null 2>$C/first.err &
first=$!
sleep 6
check "second writer refused" 1 "in use by pid $first" -- $B train --config experiments/quickstart.yaml --stage vqvae "${tiny[@]}" --set run.dir=$C/run_lock --resume
kill -INT $first; wait $first; rc=$?
if [ "$rc" = 130 ] && grep -q "interrupted; " $C/first.err; then pass=$((pass+1)); echo "ok   SIGINT exits 130 with the resume command"; else fail=$((fail+1)); echo "FAIL SIGINT: exit $rc $(tail -c 300 $C/first.err)"; fi
mv $C/run_lock $C/run_moved
$B -q train --config experiments/quickstart.yaml --stage vqvae "${tiny[@]}" --set train.vqvae.max_steps=3 --set run.dir=$C/run_moved --resume >/dev/null 2>$C/moved.err; rc=$?
if [ "$rc" = 0 ]; then pass=$((pass+1)); echo "ok   a moved run resumes"; else fail=$((fail+1)); echo "FAIL moved run: exit $rc $(tail -c 300 $C/moved.err)"; fi
echo "campaign: $pass ok, $fail failed"
[ "$fail" = 0 ]
