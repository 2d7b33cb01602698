#!/usr/bin/env bash
# Fetches the public ICT-FaceKit face model (MIT licence, USC ICT Vision and Graphics Lab) and
# installs the files PhonemeNet's rig loader reads (datasets/rig.h): generic_neutral_mesh.obj, the
# 53 ARKit-named expression OBJs, vertex_indices.json, the material and the licence.
#
#   scripts/get_ict_facekit.sh [DEST]     # default DEST: ../shared/ict-facekit (beside the repo)
#
# Then it writes experiments/ict_facekit.local.yaml (quickstart on the ICT rig; git-ignored data
# corpus data/quickstart_ict) and prints how to use the rig. Needs git and internet access;
# re-running it with an existing, complete DEST does nothing but the config.
set -euo pipefail
cd "$(dirname "$0")/.."
repo_url="${ICT_FACEKIT_URL:-https://github.com/ICT-VGL/ICT-FaceKit.git}"
dest="${1:-../shared/ict-facekit}"

complete() {  # the neutral plus 53 expression meshes
  [ -f "$1/generic_neutral_mesh.obj" ] || return 1
  local n
  n=$(find "$1" -maxdepth 1 -name '*.obj' ! -name 'generic_neutral_mesh.obj' | wc -l)
  [ "$n" -ge 53 ]
}

if complete "$dest"; then
  echo "get_ict_facekit: $dest already has the rig"
else
  command -v git >/dev/null || { echo "get_ict_facekit: git is needed (apt-get install -y git)" >&2; exit 1; }
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  echo "get_ict_facekit: cloning $repo_url"
  git clone --depth 1 "$repo_url" "$tmp/ict" >&2
  neutral="$(find "$tmp/ict" -name generic_neutral_mesh.obj -print -quit)"
  if [ -z "$neutral" ]; then
    echo "get_ict_facekit: generic_neutral_mesh.obj not found in the clone (has the upstream layout changed?)" >&2
    exit 1
  fi
  src="$(dirname "$neutral")"
  mkdir -p "$dest"
  # The neutral and the expression meshes (ARKit names with _L/_R), not the identity/PCA files.
  cp "$neutral" "$dest/"
  count=0
  for f in "$src"/*.obj; do
    name="$(basename "$f" .obj)"
    case "$name" in
      generic_neutral_mesh) ;;
      brow*|cheek*|eye*|jaw*|mouth*|nose*|tongue*) cp "$f" "$dest/"; count=$((count + 1)) ;;
    esac
  done
  for extra in vertex_indices.json ICTFaceModelMaterial.mtl; do
    found="$(find "$tmp/ict" -name "$extra" -print -quit)"
    [ -n "$found" ] && cp "$found" "$dest/"
  done
  [ -f "$tmp/ict/LICENSE" ] && cp "$tmp/ict/LICENSE" "$dest/LICENSE"
  echo "get_ict_facekit: installed the neutral and $count expression meshes into $dest"
  if ! complete "$dest"; then
    echo "get_ict_facekit: expected 53 expression meshes in $dest, found $count" >&2
    exit 1
  fi
fi

dest_abs="$(cd "$dest" && pwd)"
config=experiments/ict_facekit.local.yaml
cat >"$config" <<YAML
# Written by scripts/get_ict_facekit.sh: the quickstart experiment on the ICT-FaceKit rig.
# Corpus: phonemenet data synth --out data/quickstart_ict --kind multi --subjects 4 --sentences 40 --rig $dest_abs
base: quickstart.yaml
data:
  root: data/quickstart_ict
  rig: $dest_abs
  split_file: data/quickstart_ict/splits.yaml
run:
  dir: runs/quickstart_ict
YAML
echo "get_ict_facekit: wrote $config"
echo "Use it:"
echo "  export PHONEMENET_ICT_DIR=$dest_abs          # scripts/demo.sh picks the ICT rig up"
echo "  build/release/bin/phonemenet data inspect $dest_abs"
echo "  build/release/bin/phonemenet data synth --out data/quickstart_ict --kind multi --subjects 4 --sentences 40 --rig $dest_abs"
echo "  build/release/bin/phonemenet train --config $config --stage vqvae"
