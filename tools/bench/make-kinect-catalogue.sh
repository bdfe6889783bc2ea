#!/usr/bin/env bash
# The main accuracy fixture: every Kinect frame in $MDREG_DATA with a synthesized B (exact ground
# truth), the real grabber pairs 1-2 and 2-3 (estimated ground truth), rotated 0..60 by 5, verified.
# Usage: tools/bench/make-kinect-catalogue.sh OUT.h5 [--rotations LIST] [--seed N]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BIN=${MDREG_BIN:-$ROOT/build/bin}
DATA=${MDREG_DATA:-$ROOT/../shared/data}
OUT=${1:?usage: $0 OUT.h5 [--rotations LIST] [--seed N]}
shift
ROT=(--max-rotation 60 --rotation-res 5)
SEED=1
while [ $# -gt 0 ]; do
  case $1 in
    --rotations) ROT=(--rotations "$2"); shift 2 ;;
    --seed) SEED=$2; shift 2 ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
G=$DATA/kinect/grabber_sequences/pcd
GK=525,525,320,240  # the grabber sequences' own intrinsics (their XML)
TMP=$OUT.building
rm -f "$TMP"
DS=$BIN/mdreg-dataset
$DS ingest --catalogue "$TMP" --scene milk --a "$DATA/kinect/milk_cartoon_all_small_clorox.pcd" --synthesize-b kinect --seed "$SEED"
i=1
for f in "$G"/*.pcd; do
  $DS ingest --catalogue "$TMP" --scene "grabber$i" --a "$f" --synthesize-b kinect --seed "$SEED" --intrinsics $GK
  i=$((i + 1))
done
for f in "$DATA"/mosd/*.pcd; do
  $DS ingest --catalogue "$TMP" --scene "mosd-$(basename "$f" .pcd)" --a "$f" --synthesize-b kinect --seed "$SEED"
done
$DS ingest --catalogue "$TMP" --scene pair12 --intrinsics $GK --a "$G/frame_20121214T142255.814212.pcd" \
  --b "$G/frame_20121214T142256.068683.pcd"
$DS ingest --catalogue "$TMP" --scene pair23 --intrinsics $GK --a "$G/frame_20121214T142256.068683.pcd" \
  --b "$G/frame_20121214T142256.332395.pcd"
$DS rotate --catalogue "$TMP" "${ROT[@]}" --quiet
$DS verify --catalogue "$TMP"
mv "$TMP" "$OUT"
echo "catalogue: $OUT"
