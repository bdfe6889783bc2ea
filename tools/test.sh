#!/usr/bin/env bash
# All tests: the same set-up as quickstart.sh if needed, then every C++ test (ctest) and every
# Python test (pytest). Test data: $MDREG_DATA, default ../shared/data beside the repository.
set -uo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${MDREG_BUILD_DIR:-$ROOT/build}
"$ROOT/tools/setup.sh" || exit 1
export MDREG_DATA=${MDREG_DATA:-$ROOT/../shared/data}
export MDREG_BIN=$BUILD/bin
status=0
echo "== C++ tests (ctest)"
(cd "$BUILD" && ctest --output-on-failure -j "${MDREG_TEST_JOBS:-2}" --timeout 900) || status=1
if [ -d "$ROOT/tests/python" ] && ls "$ROOT"/tests/python/test_*.py >/dev/null 2>&1; then
  echo "== Python tests (pytest)"
  "$ROOT/.venv/bin/python" -m pytest -q "$ROOT/tests" -p no:cacheprovider
  rc=$?
  # pytest exits 5 when it collected nothing: that is a failure of this script's promise.
  [ $rc = 0 ] || status=1
fi
exit $status
