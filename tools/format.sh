#!/usr/bin/env bash
# The house format: clang-format (.clang-format) for C and C++, ruff (.ruff.toml) for Python.
#   tools/format.sh           apply it to every tracked source file
#   tools/format.sh --check   change nothing; list what differs and exit 1 (tools/test.sh runs this)
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
CHECK=0
case "${1:-}" in
  --check) CHECK=1 ;;
  "") ;;
  *) echo "usage: $0 [--check]" >&2; exit 2 ;;
esac
CLANG_FORMAT=${CLANG_FORMAT:-clang-format}
RUFF=${RUFF:-$ROOT/.venv/bin/ruff}
command -v "$CLANG_FORMAT" >/dev/null || { echo "format: $CLANG_FORMAT not found (tools/setup.sh installs it)" >&2; exit 2; }
[ -x "$RUFF" ] || { echo "format: $RUFF not found (tools/setup.sh installs it)" >&2; exit 2; }
mapfile -t cxx < <(git ls-files '*.c' '*.cc' '*.cpp' '*.h' '*.hpp')
status=0
if [ $CHECK = 1 ]; then
  "$CLANG_FORMAT" --dry-run --Werror "${cxx[@]}" || { echo "format: C++ differs from .clang-format; run tools/format.sh" >&2; status=1; }
  "$RUFF" format --check . || { echo "format: Python differs from .ruff.toml; run tools/format.sh" >&2; status=1; }
  "$RUFF" check . || status=1
else
  "$CLANG_FORMAT" -i "${cxx[@]}"
  "$RUFF" format .
  "$RUFF" check .
fi
exit $status
