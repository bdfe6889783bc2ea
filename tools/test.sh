#!/usr/bin/env bash
# All tests: the same set-up as quickstart.sh if needed, then every C++ test (ctest) and every
# Python test (pytest). Test data: $MDREG_DATA, default ../shared/data beside the repository.
set -uo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${MDREG_BUILD_DIR:-$ROOT/build}
"$ROOT/tools/setup.sh" --tests || exit 1
export MDREG_DATA=${MDREG_DATA:-$ROOT/../shared/data}
export MDREG_BIN=$BUILD/bin
status=0
echo "== Format (tools/format.sh --check: .clang-format, .ruff.toml)"
"$ROOT/tools/format.sh" --check || status=1
echo "== C++ tests (ctest)"
(cd "$BUILD" && ctest --output-on-failure -j "${MDREG_TEST_JOBS:-2}" --timeout 900) || status=1
# A pytest run per suite: tests/python and tests/bench each have their own conftest and share module
# names; tests/docs runs the README's tour as written.
for suite in python bench docs; do
  dir=$ROOT/tests/$suite
  ls "$dir"/test_*.py >/dev/null 2>&1 || continue
  echo "== Python tests: tests/$suite (pytest)"
  (cd "$dir" && "$ROOT/.venv/bin/python" -m pytest -q -p no:cacheprovider .)
  rc=$?
  # pytest exits 5 when it collected nothing: a failure of this script's promise too.
  [ $rc = 0 ] || status=1
done
exit $status
