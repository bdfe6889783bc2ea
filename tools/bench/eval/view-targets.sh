#!/usr/bin/env bash
# Issue 11's targets: view samples of the shared frames (milk, grabber1-3, B synthesized, exact
# ground truth): yaw and pitch -30..30 by 10 x tz -0.2, 0, 0.2 (147 poses) plus 20 seeded random
# poses up to 30 deg and 0.2 m, per scene (668 samples); the default configuration.
# Usage: tools/bench/eval/view-targets.sh [OUT_DIR]   (writes OUT_DIR/views.h5 and OUT_DIR/eval/)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
BIN=${MDREG_BIN:-$ROOT/build/bin}
D=${MDREG_DATA:-$ROOT/../shared/data}
OUT=${1:-$ROOT/out/bench-view-targets}
G=$D/kinect/grabber_sequences/pcd
DS=$BIN/mdreg-dataset
mkdir -p "$OUT"
CAT=$OUT/views.h5
rm -f "$CAT"
$DS ingest --catalogue "$CAT" --scene milk --a "$D/kinect/milk_cartoon_all_small_clorox.pcd" --synthesize-b kinect --seed 1
i=1
for f in "$G"/*.pcd; do
  $DS ingest --catalogue "$CAT" --scene "grabber$i" --a "$f" --synthesize-b kinect --seed 1 --intrinsics 525,525,320,240
  i=$((i + 1))
done
$DS view --catalogue "$CAT" --yaw -30:30:10 --pitch -30:30:10 --tz -0.2,0,0.2 --quiet
$DS view --catalogue "$CAT" --random 20 --max-angle 30 --max-translation 0.2 --seed 1 --quiet
$DS verify --catalogue "$CAT"
/usr/bin/time -v "$BIN/mdreg-eval" --catalogue "$CAT" --out "$OUT/eval" --threads 2 --kind view --quiet 2>"$OUT/eval.time"
grep -E "Elapsed|Maximum resident" "$OUT/eval.time"
