#!/usr/bin/env bash
# The main job: text -> facial animation. Until the synthesis issue lands this builds
# the CLI and says what is not yet available.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x build/release/bin/phonemenet ]; then
  cmake --preset release >/dev/null
  cmake --build --preset release --target phonemenet_exe
fi
bin=build/release/bin/phonemenet
"$bin" --version
echo "demo: text-to-animation synthesis is not yet available (see the open issues); the CLI is:"
"$bin" --help
