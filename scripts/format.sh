#!/usr/bin/env bash
# clang-format (14) over our C++ sources. `--check` fails on any difference.
set -euo pipefail
cd "$(dirname "$0")/.."
fmt="$(command -v clang-format-14 || command -v clang-format || true)"
if [ -z "$fmt" ]; then
  echo "format.sh: clang-format not found (apt-get install clang-format)" >&2
  exit 1
fi
mapfile -t files < <(git ls-files --cached --others --exclude-standard -- '*.h' '*.cpp' | grep -v '^tests/downstream/build')
[ ${#files[@]} -eq 0 ] && exit 0
if [ "${1:-}" = "--check" ]; then
  "$fmt" --dry-run -Werror "${files[@]}"
  echo "format.sh: ${#files[@]} files formatted correctly"
else
  "$fmt" -i "${files[@]}"
fi
