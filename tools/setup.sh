#!/usr/bin/env bash
# Shared set-up for quickstart.sh and test.sh: installs what is missing (Debian 12 packages, the
# Python venv), configures and builds. Idempotent, and fast when nothing changed.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${MDREG_BUILD_DIR:-$ROOT/build}
JOBS=${MDREG_JOBS:-$(nproc)}

APT_PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libpcl-dev libopencv-dev libopencv-contrib-dev libopenni2-dev libfreenect-dev libfreenect-bin
  libhdf5-dev libeigen3-dev pybind11-dev libgtest-dev nlohmann-json3-dev libcli11-dev
  libtomlplusplus-dev libtbb-dev libssl-dev python3-dev python3-venv
  chromium  # the report render test (headless)
)

log() { printf '[setup] %s\n' "$*" >&2; }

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

# Python: a venv in .venv with the package's requirements; reinstalled only when they change.
VENV=$ROOT/.venv
if [ ! -x "$VENV/bin/python" ]; then
  log "creating $VENV"
  python3 -m venv "$VENV"
fi
REQ=$ROOT/python/requirements.txt
if [ -f "$REQ" ]; then
  stamp=$(cat "$REQ" "$ROOT/python/pyproject.toml" 2>/dev/null | sha256sum | cut -d' ' -f1)
  if [ "$(cat "$VENV/.mdreg-req" 2>/dev/null)" != "$stamp" ]; then
    log "installing Python requirements into $VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
    "$VENV/bin/python" -m pip install -q -r "$REQ"
    if [ -f "$ROOT/python/pyproject.toml" ]; then
      "$VENV/bin/python" -m pip install -q --no-deps -e "$ROOT/python"
    fi
    echo "$stamp" >"$VENV/.mdreg-req"
  fi
fi

# C++: configure once (Release, Ninja), then incremental builds.
mkdir -p "$BUILD"
if [ ! -f "$BUILD/build.ninja" ]; then
  log "configuring $BUILD"
  cmake -S "$ROOT" -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DPython_EXECUTABLE="$VENV/bin/python" -DPYTHON_EXECUTABLE="$VENV/bin/python" >"$BUILD/setup-configure.log" 2>&1 \
    || { cat "$BUILD/setup-configure.log" >&2; exit 1; }
fi
log "building ($JOBS jobs)"
cmake --build "$BUILD" -j "$JOBS" >"$BUILD/setup-build.log" 2>&1 || { tail -50 "$BUILD/setup-build.log" >&2; exit 1; }
log "built: $BUILD/bin"
