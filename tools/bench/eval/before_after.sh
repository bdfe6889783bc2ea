#!/usr/bin/env bash
# Speed of two mdreg-eval builds on the same machine, interleaved so that load drifts hit both:
# wall, user time and peak RSS per run, per-stage medians (stages.py), and whether the two builds
# and the two thread counts give bit-identical results (compare_results.py; exit 1 if not).
#   tools/bench/eval/before_after.sh BEFORE_BIN_DIR [AFTER_BIN_DIR] [--out DIR] [--catalogues quick,sweep,neg,far]
# Catalogues (built in DIR on first use with AFTER's mdreg-dataset, seed 1):
#   quick  tools/bench/peers --quick's: milk, grabber-1, mosd-learn0, grabber pair 1-2 x 0..60 by 15
#   sweep  milk and grabber-1 rotated 0..90 by 15;  neg  the same at -90..-15
#   far    a synthetic 3-5 m room (synth --seed 2), rotated 0..90 by 30
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
BEFORE=${1:?usage: $0 BEFORE_BIN_DIR [AFTER_BIN_DIR] [--out DIR] [--catalogues LIST]}
shift
AFTER=$ROOT/build/bin
if [ $# -gt 0 ] && [ "${1#--}" = "$1" ]; then AFTER=$1; shift; fi
OUT=$ROOT/out/bench-before-after
CATS=quick,sweep,neg,far
while [ $# -gt 0 ]; do
  case $1 in
    --out) OUT=$2; shift 2 ;;
    --catalogues) CATS=$2; shift 2 ;;
    *) echo "usage: $0 BEFORE_BIN_DIR [AFTER_BIN_DIR] [--out DIR] [--catalogues LIST]" >&2; exit 2 ;;
  esac
done
PY=${PYTHON:-$ROOT/.venv/bin/python}
DS=$AFTER/mdreg-dataset
DATA=${MDREG_DATA:-$ROOT/../shared/data}
MILK=$DATA/kinect/milk_cartoon_all_small_clorox.pcd
G=$DATA/kinect/grabber_sequences/pcd
G1=$(ls "$G"/*.pcd | head -1)
mkdir -p "$OUT"
cd "$OUT"
build() {  # name: the catalogue, once
  local c=$1.h5
  [ -f "$c" ] && return
  local tmp=$c.building
  rm -f "$tmp"
  case $1 in
    quick)
      "$DS" ingest --catalogue "$tmp" --scene milk --a "$MILK" --synthesize-b kinect --seed 1 2>/dev/null
      "$DS" ingest --catalogue "$tmp" --scene grabber-1 --a "$G1" --synthesize-b kinect --seed 1 --intrinsics 525,525,320,240 2>/dev/null
      "$DS" ingest --catalogue "$tmp" --scene mosd-learn0 --a "$DATA/mosd/learn0.pcd" --synthesize-b kinect --seed 1 2>/dev/null
      local g2
      g2=$(ls "$G"/*.pcd | sed -n 2p)
      "$DS" ingest --catalogue "$tmp" --scene grabber-pair-1-2 --a "$G1" --b "$g2" --intrinsics 525,525,320,240 2>/dev/null
      "$DS" rotate --catalogue "$tmp" --rotations 0,15,30,45,60 --quiet 2>/dev/null ;;
    sweep | neg)
      "$DS" ingest --catalogue "$tmp" --scene milk --a "$MILK" --synthesize-b kinect --seed 1 2>/dev/null
      "$DS" ingest --catalogue "$tmp" --scene grabber1 --a "$G1" --synthesize-b kinect --seed 1 --intrinsics 525,525,320,240 2>/dev/null
      if [ "$1" = sweep ]; then rot=0,15,30,45,60,75,90; else rot=-90,-75,-60,-45,-30,-15; fi
      "$DS" rotate --catalogue "$tmp" --rotations "$rot" --quiet 2>/dev/null ;;
    far)
      "$DS" synth --out far --seed 2 --depth-range 3:5 2>/dev/null
      "$DS" ingest --catalogue "$tmp" --scene room --a far/A.pcd --b far/B.pcd --meta far/meta.json 2>/dev/null
      "$DS" rotate --catalogue "$tmp" --rotations 0,30,60,90 --quiet 2>/dev/null ;;
    *) echo "unknown catalogue $1 (quick, sweep, neg, far)" >&2; exit 2 ;;
  esac
  mv "$tmp" "$c"
}
status=0
echo "before: $BEFORE/mdreg-eval; after: $AFTER/mdreg-eval; $(nproc) cores; $(uptime)"
for cat in ${CATS//,/ }; do
  build "$cat"
  for t in 1 2; do
    for which in before after; do
      bin=$BEFORE/mdreg-eval
      [ $which = after ] && bin=$AFTER/mdreg-eval
      rm -rf "$cat-$which-t$t"
      /usr/bin/time -f "$cat, $t thread(s), $which: %e s wall, %U s user, peak RSS %M KB" \
        "$bin" --catalogue "$cat.h5" --threads $t --out "$cat-$which-t$t" --quiet >/dev/null 2>"$cat-$which-t$t.err"
      tail -1 "$cat-$which-t$t.err"
    done
  done
  "$PY" "$ROOT/tools/bench/eval/compare_results.py" "$cat-before-t1" "$cat-after-t1" | tail -1 || status=1
  "$PY" "$ROOT/tools/bench/eval/compare_results.py" "$cat-after-t1" "$cat-after-t2" | tail -1 || status=1
  "$PY" "$ROOT/tools/bench/eval/stages.py" "$cat-before-t1" "$cat-after-t1" "$cat-before-t2" "$cat-after-t2"
done
echo "$(uptime)"
exit $status
