#!/usr/bin/env bash
# Quick start: install what is missing, build the tools and mdreg._core (not the tests: test.sh
# builds those), and run the main job on the embedded default (a synthetic Kinect-like scene): make
# a pair, build a catalogue of rotated samples, evaluate it. Prints each step's time at the end.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
BUILD=${MDREG_BUILD_DIR:-$ROOT/build}
OUT=${MDREG_QUICKSTART_OUT:-$ROOT/out/quickstart}
TIMES=$(mktemp)
trap 'rm -f "$TIMES"' EXIT
STEP_TIMES=$TIMES
# shellcheck source=tools/steps.sh
. "$ROOT/tools/steps.sh"
started=$step_start
MDREG_SETUP_TIMES=$TIMES "$ROOT/tools/setup.sh"
step_start=$(date +%s%3N)
BIN=$BUILD/bin
mkdir -p "$OUT"
CAT=$OUT/catalogue.h5
if [ ! -f "$CAT" ]; then
  # A catalogue an interrupted run left half-built: removed with its parts directory (<id>.parts).
  if [ -f "$CAT.new" ]; then "$BIN/mdreg-dataset" remove --catalogue "$CAT.new"; fi
  "$BIN/mdreg-dataset" synth --out "$OUT/synth" --seed 1 --depth-range 0.8:3
  "$BIN/mdreg-dataset" ingest --catalogue "$CAT.new" --scene synth --a "$OUT/synth/A.pcd" --b "$OUT/synth/B.pcd" \
    --meta "$OUT/synth/meta.json"
  "$BIN/mdreg-dataset" rotate --catalogue "$CAT.new" --max-rotation 60 --rotation-res 5
  mv "$CAT.new" "$CAT" # the parts directory is named by the catalogue's id, not its file name
fi
"$BIN/mdreg-dataset" verify --catalogue "$CAT"
step_done "catalogue"
if [ -x "$BIN/mdreg-eval" ]; then
  "$BIN/mdreg-eval" --catalogue "$CAT" --out "$OUT/results" --threads "$(nproc)" --quiet
  step_done "evaluation"
  echo
  echo "results: $OUT/results (results.csv, summary.csv, results.h5, config.toml)"
fi
echo "catalogue: $CAT"
step_line total "$started"
echo "time per step (s):"
while IFS=$'\t' read -r name seconds; do printf '  %-34s %7s\n' "$name" "$seconds"; done <"$TIMES"
