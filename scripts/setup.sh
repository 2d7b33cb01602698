#!/usr/bin/env bash
# Installs every Debian package PhonemeNet needs. Idempotent and non-interactive:
# packages already installed are left alone; sudo is used only when not root.
# This is the single source of truth for the package list (docker/Dockerfile calls it).
set -euo pipefail

PACKAGES=(
  # build tools
  build-essential cmake ninja-build ccache git pkg-config clang-format
  # core libraries
  libtorch-dev libopenmesh-dev libyaml-cpp-dev libspdlog-dev libfmt-dev
  nlohmann-json3-dev libcli11-dev flite1-dev libsndfile1-dev libsamplerate0-dev
  # sound output (stream --play); optional at build time
  libasound2-dev
  # phonemenet view: its HTTP server, the page bundled with node/npm, and the browser tests
  libcpp-httplib-dev nodejs chromium
  # c10d's ProcessGroupGloo.hpp includes the Gloo headers (data-parallel training, docs/distributed.md)
  libgloo-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # fast BLAS: Debian's libtorch uses whatever libblas.so.3 is selected
  libopenblas0-openmp
  # rendering (phonemenet render, --formats mp4) and PNG
  libosmesa6-dev ffmpeg zlib1g-dev
  # the reference BLAS, kept so the BLAS check can be tested (never selected by default)
  libblas3
  # reference twins and converters (/usr/bin/python3)
  python3 python3-torch python3-numpy python3-matplotlib
  # wav2vec 2.0 parity reference (tests/reference/make_wav2vec2_fixture.py, scripts/convert_wav2vec2.py)
  python3-torchaudio
)

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  SUDO="sudo"
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#PACKAGES[@]} packages already installed"
else
  echo "setup: installing ${#missing[@]} package(s): ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
  echo "setup: installed ${missing[*]}"
fi

# npm: part of nodejs where it comes from NodeSource, a package of its own in Debian's archive.
if ! command -v npm >/dev/null 2>&1; then
  echo "setup: installing npm (the viewer page is bundled with it at build time)"
  $SUDO apt-get install -y -qq --no-install-recommends npm
fi

# Make sure the OpenMP OpenBLAS is the selected libblas.so.3 (reference BLAS is ~50x slower).
arch_dir="/usr/lib/$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)"
alt="${arch_dir}/openblas-openmp/libblas.so.3"
if [ -e "$alt" ]; then
  current="$(update-alternatives --query "libblas.so.3-$(basename "$arch_dir")" 2>/dev/null | awk '/^Value:/{print $2}')"
  if [ "$current" != "$alt" ]; then
    $SUDO update-alternatives --set "libblas.so.3-$(basename "$arch_dir")" "$alt"
    echo "setup: selected $alt as libblas.so.3"
  fi
  alt_l="${arch_dir}/openblas-openmp/liblapack.so.3"
  current_l="$(update-alternatives --query "liblapack.so.3-$(basename "$arch_dir")" 2>/dev/null | awk '/^Value:/{print $2}')"
  if [ -e "$alt_l" ] && [ "$current_l" != "$alt_l" ]; then
    $SUDO update-alternatives --set "liblapack.so.3-$(basename "$arch_dir")" "$alt_l"
    echo "setup: selected $alt_l as liblapack.so.3"
  fi
fi
