#!/usr/bin/env bash
# Benchmark of mdreg-dataset: ingest of one real pair (with the residual-motion ICP) plus 13
# rotations, wall time and peak memory of each step, stored size per sample.
# Usage: tools/bench/dataset/run.sh [--threads N] [--repeat R]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
BIN=${MDREG_BIN:-$ROOT/build/bin}
DATA=${MDREG_DATA:-$ROOT/../shared/data}
THREADS=2
REPEAT=3
while [ $# -gt 0 ]; do
  case $1 in
    --threads) THREADS=$2; shift 2 ;;
    --repeat) REPEAT=$2; shift 2 ;;
    *) echo "usage: $0 [--threads N] [--repeat R]" >&2; exit 2 ;;
  esac
done
G=$DATA/kinect/grabber_sequences/pcd
TMP=$(mktemp -d /tmp/mdreg-bench-dataset.XXXXXX)
trap 'rm -rf "$TMP"' EXIT
measure() {  # label, command...: prints wall seconds and peak RSS (MB)
  local label=$1; shift
  python3 - "$label" "$@" <<'PY'
import resource, subprocess, sys, time
t0 = time.monotonic()
subprocess.run(sys.argv[2:], check=True, stderr=subprocess.DEVNULL)
print(sys.argv[1], "%.3f" % (time.monotonic() - t0), "%.0f" % (resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024))
PY
}
echo "mdreg-dataset benchmark: $(nproc) cores, threads $THREADS, $REPEAT repeats, $(date -u +%Y-%m-%dT%H:%MZ)"
for i in $(seq 1 "$REPEAT"); do
  # The catalogue with its parts directory (rm -f left one <catalogue_id>.parts per run).
  [ ! -e "$TMP/c.h5" ] || "$BIN/mdreg-dataset" remove --catalogue "$TMP/c.h5" >/dev/null
  measure ingest "$BIN/mdreg-dataset" ingest --catalogue "$TMP/c.h5" --scene pair12 --intrinsics 525,525,320,240 \
    --a "$G/frame_20121214T142255.814212.pcd" --b "$G/frame_20121214T142256.068683.pcd"
  measure rotate13 "$BIN/mdreg-dataset" rotate --catalogue "$TMP/c.h5" --max-rotation 60 --rotation-res 5 \
    --threads "$THREADS" --quiet
done | awk '
  { t[$1] += $2; n[$1]++; if ($3 > m[$1]) m[$1] = $3; print "  run: " $1 " " $2 " s, peak " $3 " MB" }
  END { tot = 0; for (k in t) { printf "%-9s mean %.3f s  peak RSS %d MB\n", k, t[k] / n[k], m[k]; tot += t[k] / n[k] }
        printf "ingest + 13 rotations: %.3f s wall (mean of runs)\n", tot }'
# The index and the parts it names (info's "bytes"; not the orphan the last edit left, which the
# next writer removes).
size=$("$BIN/mdreg-dataset" info --catalogue "$TMP/c.h5" --json | python3 -c 'import json, sys; print(json.load(sys.stdin)["bytes"])')
awk -v s="$size" 'BEGIN { printf "catalogue: %d bytes for 1 scene (A, B) + 13 samples: %.2f MB per stored frame\n", s, s / 15 / 1e6 }'
