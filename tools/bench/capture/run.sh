#!/bin/sh
# Benchmark of `mdreg-capture record` at full speed (issue 4): sustained frames per second written,
# drops, peak memory (max RSS), for the replay and fakenect sources and binary_compressed vs binary.
#   tools/bench/capture/run.sh [BUILD_DIR] [SECONDS] [WRITERS] [RATE_HZ]
# RATE_HZ 0 (default) = full speed: the replay source runs unpaced and the fakenect dump is stamped
# with one time for all frames (fakenect never sleeps); RATE_HZ 60 = the goal rate, twice Kinect's.
# Needs the shared Kinect frames ($MDREG_DATA, default ../shared/data) and ~20 GB free in $TMPDIR.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../.." && pwd)
build=${1:-$root/build}
seconds=${2:-60}
writers=${3:-2}
rate=${4:-0}
data=${MDREG_DATA:-$root/../shared/data}
pcd=$data/kinect/grabber_sequences/pcd
bin=$build/bin
work=$(mktemp -d "${TMPDIR:-/tmp}/mdreg-bench-capture.XXXXXX")
trap 'rm -rf "$work"' EXIT
[ -d "$pcd" ] || { echo "no Kinect frames at $pcd (set MDREG_DATA)" >&2; exit 1; }

# A fakenect dump that lasts: the three frames listed 3000 times (later copies are symlinks).
"$bin/make-fakenect-dump" --out "$work/dump" --fps "$rate" --repeat 3000 "$pcd"/*.pcd >/dev/null

echo "| source | format | writers | rate Hz | s | frames grabbed | written | dropped | fps written | queue peak | max RSS MB |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for source in replay fakenect; do
  for format in binary_compressed binary; do
    out=$work/out
    rm -rf "$out"
    if [ "$source" = replay ]; then
      set -- env "$bin/mdreg-capture" record --backend replay --source "$pcd" --loop --fps "$rate"
    else
      set -- env LD_LIBRARY_PATH=/usr/lib/x86_64-linux-gnu/fakenect FAKENECT_PATH="$work/dump" \
        "$bin/mdreg-capture" record --backend freenect
    fi
    /usr/bin/time -v -o "$work/time.txt" "$@" --out "$out" --scene bench --seconds "$seconds" \
      --format "$format" --writers "$writers" >"$work/summary.json" 2>"$work/stderr.txt" || true
    rss_kb=$(sed -n 's/.*Maximum resident set size (kbytes): //p' "$work/time.txt")
    python3 - "$work/summary.json" "$source" "$format" "$writers" "$rss_kb" "$rate" <<'PY'
import json, sys
lines = [l for l in open(sys.argv[1]) if l.startswith('{')]
s = json.loads(lines[-1])
st = s["stats"]
print(f"| {sys.argv[2]} | {sys.argv[3]} | {sys.argv[4]} | {sys.argv[6]} | {s['total_seconds']:.1f} | {st['offered']} | {st['written']} | "
      f"{st['dropped']} | {s['fps_written']:.1f} | {st['queue_peak']} | {int(sys.argv[5]) / 1024:.0f} |")
PY
  done
done
rm -rf "$work/out"
