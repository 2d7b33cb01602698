#!/usr/bin/env bash
# The test command: setup -> configure -> build -> ctest (output on failure).
#   scripts/test.sh [--no-setup] [--preset ci|dev|release] [--label unit|integration] [--no-format]
# Exits non-zero on any failure.
set -euo pipefail
cd "$(dirname "$0")/.."

preset=ci
setup=1
format=1
label=""
while [ $# -gt 0 ]; do
  case "$1" in
    --no-setup) setup=0 ;;
    --no-format) format=0 ;;
    --preset) preset="$2"; shift ;;
    --label) label="$2"; shift ;;
    -h|--help) sed -n 2,4p "$0"; exit 0 ;;
    *) echo "test.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
  shift
done

if [ "$setup" = 1 ]; then
  scripts/setup.sh
fi
if [ "$format" = 1 ]; then
  scripts/format.sh --check
fi

# ccache hits across fresh clones (CI) when the base dir is the clone and cwd is not hashed.
export CCACHE_BASEDIR="$PWD"
export CCACHE_NOHASHDIR=1
export CCACHE_DIR="${CCACHE_DIR:-$HOME/.cache/ccache}"

start=$(date +%s)
cmake --preset "$preset"
cmake --build --preset "$preset"
echo "test.sh: configure+build took $(( $(date +%s) - start )) s"
ctest_args=(--preset "$preset")
if [ -n "$label" ]; then ctest_args+=(-L "$label"); fi
ctest "${ctest_args[@]}"
echo "test.sh: all tests passed ($(( $(date +%s) - start )) s total)"
