#!/usr/bin/env bash
# Shared set-up for quickstart.sh and test.sh: installs what is missing (Debian 12 packages, the
# Python venv), configures and builds. Idempotent, and fast when nothing changed.
#   tools/setup.sh           the tools, the in-tree plugin and mdreg._core (CMake target mdreg-tools)
#   tools/setup.sh --tests   everything, the tests too (tools/test.sh)
# With MDREG_SETUP_TIMES=FILE it appends "step seconds" lines to FILE (quickstart.sh prints them).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${MDREG_BUILD_DIR:-$ROOT/build}
JOBS=${MDREG_JOBS:-$(nproc)}
TESTS=0
case "${1:-}" in
  "") ;;
  --tests) TESTS=1 ;;
  *) echo "usage: tools/setup.sh [--tests]" >&2; exit 2 ;;
esac

APT_PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libpcl-dev libopencv-dev libopencv-contrib-dev libopenni2-dev libfreenect-dev libfreenect-bin
  libhdf5-dev libeigen3-dev pybind11-dev libgtest-dev nlohmann-json3-dev libcli11-dev
  libtomlplusplus-dev libtbb-dev libssl-dev libpng-dev python3-dev python3-venv
)
# What only the tests need: GoogleTest, the report render test's browser (headless),
# tools/format.sh's C++ formatter (the house format, checked by tools/test.sh) and GNU time (the
# hostile-input tests' peak memory of a command alone).
[ $TESTS = 0 ] || APT_PACKAGES+=(libgtest-dev chromium clang-format time)

log() { printf '[setup] %s\n' "$*" >&2; }
STEP_TIMES=${MDREG_SETUP_TIMES:-}
# shellcheck source=tools/steps.sh
. "$ROOT/tools/steps.sh"

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  log "installing ${#missing[@]} Debian package(s): ${missing[*]}"
  SUDO=""
  [ "$(id -u)" = 0 ] || SUDO=sudo
  $SUDO apt-get update -q >/dev/null
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null
fi
step_done "Debian packages"

# Python: a venv in .venv with the package's requirements and its build backend
# (build-system.requires of python/pyproject.toml); reinstalled only when they change.
VENV=$ROOT/.venv
if [ ! -x "$VENV/bin/python" ]; then
  log "creating $VENV"
  python3 -m venv "$VENV"
fi
REQ=$ROOT/python/requirements.txt
PYPROJECT=$ROOT/python/pyproject.toml
stamp=$(cat "$REQ" "$PYPROJECT" | sha256sum | cut -d' ' -f1)
if [ "$(cat "$VENV/.mdreg-req" 2>/dev/null)" != "$stamp" ]; then
  log "installing Python requirements into $VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
  "$VENV/bin/python" -m pip install -q -r "$REQ"
  mapfile -t build_requires < <("$VENV/bin/python" -c \
    'import sys, tomllib; print("\n".join(tomllib.load(open(sys.argv[1], "rb"))["build-system"]["requires"]))' "$PYPROJECT")
  "$VENV/bin/python" -m pip install -q "${build_requires[@]}"
  echo "$stamp" >"$VENV/.mdreg-req"
fi
step_done "Python venv"

# Build and install with the user's path, `pip install ./python`: scikit-build-core configures and
# builds the top-level CMake project in $BUILD and installs the package with its _core into .venv
# (not editable, so .venv holds what a user's install gives; tests/python/test_install.py checks).
# Beyond a user's install this also builds the tools (and with --tests the tests) in $BUILD, and writes _core into
# python/mdreg/ as well, for the tests, which import the source tree. Once $BUILD is configured,
# ninja rebuilds what changed and pip runs again only when the package (python/ or _core) changed.
package_stamp() {
  (cd "$ROOT/python" && find pyproject.toml README.md mdreg -type f ! -name '*.pyc' -print0 | sort -z | xargs -0 sha256sum) |
    sha256sum | cut -d' ' -f1
}
mkdir -p "$BUILD"
# The tests are configured (and need GoogleTest) once a --tests run asked for them; a build tree
# that has them keeps them, and the tools-only run builds the target mdreg-tools of the same tree.
TARGETS=mdreg-tools BUILD_TESTS=OFF
grep -q '^MDREG_BUILD_TESTS:BOOL=ON' "$BUILD/CMakeCache.txt" 2>/dev/null && BUILD_TESTS=ON
if [ $TESTS = 1 ]; then
  TARGETS=all
  if [ -f "$BUILD/build.ninja" ] && [ $BUILD_TESTS = OFF ]; then
    log "configuring the tests in $BUILD"
    cmake "$BUILD" -DMDREG_BUILD_TESTS=ON >"$BUILD/setup-configure.log" 2>&1 ||
      { tail -50 "$BUILD/setup-configure.log" >&2; exit 1; }
  fi
  BUILD_TESTS=ON
fi
if [ -f "$BUILD/build.ninja" ]; then
  log "building $TARGETS ($JOBS jobs)"
  cmake --build "$BUILD" -j "$JOBS" --target "$TARGETS" >"$BUILD/setup-build.log" 2>&1 ||
    { tail -50 "$BUILD/setup-build.log" >&2; exit 1; }
fi
if [ ! -f "$BUILD/build.ninja" ] || [ "$(cat "$VENV/.mdreg-pkg" 2>/dev/null)" != "$(package_stamp)" ]; then
  log "pip install ./python into $VENV (builds $BUILD, $JOBS jobs; log: $BUILD/setup-install.log)"
  CMAKE_BUILD_PARALLEL_LEVEL=$JOBS "$VENV/bin/python" -m pip install -v --no-deps --no-build-isolation \
    -C build-dir="$BUILD" -C build.targets="$TARGETS" -C cmake.define.MDREG_BUILD_TESTS=$BUILD_TESTS \
    -C cmake.define.MDREG_BUILD_CAPTURE=ON -C cmake.define.MDREG_PYTHON_INPLACE=ON \
    "$ROOT/python" >"$BUILD/setup-install.log" 2>&1 || { tail -50 "$BUILD/setup-install.log" >&2; exit 1; }
  package_stamp >"$VENV/.mdreg-pkg"
fi
step_done "build ($TARGETS)"
log "built: $BUILD/bin; installed: mdreg $("$VENV/bin/python" -I -c 'import mdreg; print(mdreg.__version__)') in $VENV"
