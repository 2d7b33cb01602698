#!/usr/bin/env bash
# The main job: a synthetic multi-subject corpus (ICT-FaceKit rig when available, else the built-in
# procedural head), the quickstart model trained in two stages, evaluation against the baselines, a
# demo sentence synthesised for two subjects, and MP4 + contact-sheet renders. Prints where
# everything is and how long each step took.
#
#   scripts/demo.sh            # reuses build/ci (from scripts/test.sh), else build/release
#   scripts/demo.sh --fresh    # redo every step (otherwise finished steps are reused)
#   scripts/demo.sh --no-setup # do not call scripts/setup.sh (Debian packages) first
#
# On a fresh machine it first installs the Debian packages (scripts/setup.sh, idempotent: a second
# call installs nothing) and builds the CLI, so it is the first command to run.
#
# Rig: $PHONEMENET_ICT_DIR, else ../shared/ict-facekit, when it holds generic_neutral_mesh.obj
# (scripts/get_ict_facekit.sh downloads it); otherwise `procedural`. Outputs go to demo/ (git-ignored
# data/ and runs/ hold the corpus and the run).
set -euo pipefail
cd "$(dirname "$0")/.."
fresh=0
setup=1
for arg in "$@"; do
  case "$arg" in
    --fresh) fresh=1 ;;
    --no-setup) setup=0 ;;
    -h|--help) sed -n 2,15p "$0"; exit 0 ;;
    *) echo "demo.sh: unknown argument '$arg' (--fresh, --no-setup)" >&2; exit 2 ;;
  esac
done
if [ "$setup" = 1 ]; then
  scripts/setup.sh
fi

# One build tree for both commands: the demo builds what it runs (the CLI and the viewer page it
# advertises at the end) into build/ci, the tree scripts/test.sh builds, with the same ccache settings,
# so whichever runs second builds only what is missing. An existing build/release is reused as before.
export CCACHE_BASEDIR="$PWD"
export CCACHE_NOHASHDIR=1
export CCACHE_DIR="${CCACHE_DIR:-$HOME/.cache/ccache}"
if [ ! -x build/ci/bin/phonemenet ] && [ -x build/release/bin/phonemenet ]; then
  tree=release
else
  tree=ci
fi
if [ ! -f "build/$tree/CMakeCache.txt" ]; then
  cmake --preset "$tree" >/dev/null
fi
targets=(phonemenet_exe)
if grep -q '^PHONEMENET_VIEWER_BUILT:INTERNAL=ON' "build/$tree/CMakeCache.txt"; then
  targets+=(phonemenet_viewer)
fi
# Incremental: nothing is rebuilt when both are up to date.
cmake --build --preset "$tree" --target "${targets[@]}"
bin="build/$tree/bin/phonemenet"
viewer_page="build/$tree/share/phonemenet/viewer/index.html"

ict="${PHONEMENET_ICT_DIR:-../shared/ict-facekit}"
if [ -f "$ict/generic_neutral_mesh.obj" ]; then
  rig="$(cd "$ict" && pwd)"
  tag=ict
else
  rig=procedural
  tag=procedural
fi
corpus="data/demo_$tag"
run="runs/demo_$tag"
out="demo/$tag"
mkdir -p "$out"
text="Bob paid me a visit. Move the map over a bit."
cfg=(--config experiments/quickstart.yaml --set "data.root=$corpus" --set "data.rig=$rig"
     --set "run.dir=$run")

timings=()
# step NAME DONE_FILE COMMAND...: runs COMMAND unless DONE_FILE exists (and --fresh was not given).
step() {
  local name="$1" done_file="$2"
  shift 2
  if [ "$fresh" = 0 ] && [ -e "$done_file" ]; then
    echo "== $name: done before ($done_file), reused"
    timings+=("$(printf '%-28s reused' "$name")")
    return 0
  fi
  echo "== $name"
  local t0 t1 rc=0
  t0=$(date +%s.%N)
  "$@" || rc=$?
  t1=$(date +%s.%N)
  timings+=("$(printf '%-28s %7.1f s%s' "$name" "$(echo "$t1 - $t0" | bc)" "$([ $rc = 0 ] || echo "  (failed: exit $rc)")")")
  return $rc
}
# JSON-printing steps write to a temporary file first, so a failed step is not taken as done.
to_file() {
  local file="$1"
  shift
  "$@" >"$file.tmp" && mv "$file.tmp" "$file"
}
do_train() {  # do_train STAGE MARKER
  "$bin" train "${cfg[@]}" --stage "$1" && touch "$2"
}

"$bin" --version
echo "rig: $rig"
step "g2p" "$out/g2p.json" to_file "$out/g2p.json" "$bin" g2p "$text" --json
step "data synth ($tag)" "$corpus/corpus.yaml" \
  "$bin" data synth --out "$corpus" --kind multi --subjects 4 --sentences 40 --seed 0 --rig "$rig"
step "data prepare" "$out/prepare.json" to_file "$out/prepare.json" "$bin" data prepare "${cfg[@]}"
# Ground truth of the corpus: two subjects saying the same sentence, side by side (one-to-many).
step "render corpus take" "$out/corpus_S01_vs_S02.mp4" \
  "$bin" render "$corpus/subjects/S01/sent_0001.csv" "$corpus/subjects/S02/sent_0001.csv" \
  --rig "$rig" --label "S01 (data)" --label "S02 (data)" --out "$out/corpus_S01_vs_S02.mp4"

step "train stage 1 (VQ-VAE)" "$run/stage1.done" do_train vqvae "$run/stage1.done"
step "train stage 2 (PhonemeNet)" "$run/stage2.done" do_train phonemenet "$run/stage2.done"
step "evaluate" "$out/eval/view/view.json" "$bin" evaluate "${cfg[@]}" --run "$run" --diagnose --out "$out/eval"
for subject in S01 S02; do
  step "synthesize $subject" "$out/$subject/video.mp4" \
    "$bin" synthesize --run "$run" --text "$text" --subject "$subject" --out "$out/$subject" \
    --formats npy,csv,wav,glb,mp4
done
if [ -e "$out/S01/vertices.npy" ] && [ -e "$out/S02/vertices.npy" ]; then
  step "render S01 vs S02" "$out/synth_S01_vs_S02.mp4" \
    "$bin" render "$out/S01" "$out/S02" --label "S01" --label "S02" --out "$out/synth_S01_vs_S02.mp4"
fi

echo
echo "demo: step times"
printf '  %s\n' "${timings[@]}"
# What the list below names must be there, and the view commands it prints must open: each is run
# here (--print-session: the panels, no server) so the demo never advertises a command that fails.
missing=0
for f in "$corpus/corpus.yaml" "$out/corpus_S01_vs_S02.mp4" "$out/corpus_S01_vs_S02_sheet.png" \
         "$run/phonemenet/checkpoints/best.pt" "$out/eval/table.md" "$out/S01/video.mp4" "$out/S02/video.mp4" \
         "$out/synth_S01_vs_S02.mp4"; do
  if [ ! -s "$f" ]; then
    echo "demo: missing output $f" >&2
    missing=1
  fi
done
if [ -f "$viewer_page" ]; then
  for d in "$out" "$out/eval"; do
    if ! "$bin" -q view "$d" --print-session >/dev/null; then
      echo "demo: \`$bin view $d\` fails (above)" >&2
      missing=1
    fi
  done
fi
echo "demo: outputs"
echo "  corpus            $corpus  (Live Link Face CSV, TextGrid, WAV per take)"
echo "  corpus render     $out/corpus_S01_vs_S02.mp4 and $out/corpus_S01_vs_S02_sheet.png"
echo "  run               $run"
echo "  evaluation        $out/eval  (table.md, table.csv, results.json, plots)"
echo "  synthesis         $out/S01 $out/S02  (deltas/vertices .npy, arkit.csv, speech.wav, animation.glb, video.mp4, contact_sheet.png)"
echo "  side by side      $out/synth_S01_vs_S02.mp4"
if [ -f "$viewer_page" ]; then
  echo "  in the browser    $bin view $out          (S01 and S02, with the speech; docs/viewer.md)"
  echo "                    $bin view $out/eval     (GT and every method on a test utterance, with metrics)"
else
  echo "  in the browser    the page was not bundled in build/$tree (node or npm missing, or PHONEMENET_VIEWER=OFF; docs/viewer.md)"
fi
exit "$missing"
