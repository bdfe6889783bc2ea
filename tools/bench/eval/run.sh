#!/usr/bin/env bash
# Benchmark of mdreg-eval: accuracy of every measure on the Kinect fixture catalogue (exact and
# estimated ground truth kept apart) for the homography and the similarity 2D model, and speed:
# seconds per sample and a 13-rotation sweep with 1 and 2 threads, peak memory.
# Usage: tools/bench/eval/run.sh [--out DIR] [--quick]   (--quick: 3 scenes, rotations 0,30,60)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
BIN=${MDREG_BIN:-$ROOT/build/bin}
export MDREG_BIN=$BIN
OUT=$ROOT/out/bench-eval
QUICK=0
while [ $# -gt 0 ]; do
  case $1 in
    --out) OUT=$2; shift 2 ;;
    --quick) QUICK=1; shift ;;
    *) echo "usage: $0 [--out DIR] [--quick]" >&2; exit 2 ;;
  esac
done
[ -x "$BIN/mdreg-eval" ] || { echo "run.sh: $BIN/mdreg-eval not found: build it first (tools/setup.sh)" >&2; exit 2; }
mkdir -p "$OUT"
CAT=$OUT/kinect.h5
SCENE_ARGS=()
if [ $QUICK = 1 ]; then
  CAT=$OUT/kinect-quick.h5
  [ -f "$CAT" ] || "$ROOT/tools/bench/make-kinect-catalogue.sh" "$CAT" --rotations 0,30,60 >/dev/null
else
  [ -f "$CAT" ] || "$ROOT/tools/bench/make-kinect-catalogue.sh" "$CAT" >/dev/null
fi
# A run's wall seconds and peak RSS go to OUT/NAME.run.txt, beside mdreg-eval's results directory
# OUT/NAME and not in it: mdreg-eval refuses to write again into a directory holding other files.
run() {  # name, mdreg-eval args...
  local name=$1; shift
  PYTHONPATH="$ROOT/tools/bench" python3 - "$OUT/$name" "$BIN/mdreg-eval" "$@" --out "$OUT/$name" --quiet <<'PY'
import os, resource, subprocess, sys, time
from peers_lib.files import write_text_atomic
results = sys.argv[1]
legacy = os.path.join(results, "run.txt")  # where an earlier run.sh wrote it
if os.path.isfile(legacy):
    os.remove(legacy)
t0 = time.monotonic()
proc = subprocess.run(sys.argv[2:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
wall = time.monotonic() - t0
if proc.returncode != 0:
    sys.exit(f"run.sh: {' '.join(sys.argv[2:])} exited {proc.returncode}:\n{proc.stderr.strip()}")
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
write_text_atomic(results + ".run.txt", f"{wall:.3f} {rss:.0f}\n")
PY
}
echo "mdreg-eval benchmark, $(nproc) cores, $(date -u +%Y-%m-%dT%H:%MZ), catalogue $CAT"
run homography --catalogue "$CAT" --threads 2
run similarity --catalogue "$CAT" --threads 2 --set ransac2d.model=similarity
run sweep-1thread --catalogue "$CAT" --scene milk --threads 1
run sweep-2threads --catalogue "$CAT" --scene milk --threads 2
python3 - "$OUT" <<'PY'
import csv, os, statistics, sys
out = sys.argv[1]
def summary(name):
    return list(csv.DictReader(open(os.path.join(out, name, "summary.csv"))))
def fmt(v, n=3):
    return "-" if v in ("", None) else f"{float(v):.{n}f}"
for model in ("homography", "similarity"):
    rows = summary(model)
    for gt in ("exact", "estimated"):
        sel = [r for r in rows if r["gt"] == gt]
        if not sel:
            continue
        print(f"\n### 2D model {model}, gt {gt} ({sel[0]['samples']} samples per measure)\n")
        print("| measure | mean abs (deg) | median | p90 | max | failures | mean inlier rate | median s |")
        print("|---|---|---|---|---|---|---|---|")
        for r in sel:
            print(f"| {r['measure']} | {fmt(r['mean_abs_error_deg'], 4)} | {fmt(r['median_abs_error_deg'], 4)} | "
                  f"{fmt(r['p90_abs_error_deg'], 4)} | {fmt(r['max_abs_error_deg'], 4)} | {r['failures']} | "
                  f"{fmt(r['mean_inlier_rate'])} | {fmt(r['median_seconds'])} |")
print("\n### speed (scene milk, 13 rotations)\n")
walls = {}
for name in ("sweep-1thread", "sweep-2threads", "homography"):
    wall, rss = open(os.path.join(out, name + ".run.txt")).read().split()
    rows = list(csv.DictReader(open(os.path.join(out, name, "results.csv"))))
    per_sample = {}
    for r in rows:
        per_sample[(r["scene"], r["sample"])] = float(r["sample_seconds"])
    secs = list(per_sample.values())
    first = [v for k, v in per_sample.items()][:1]
    walls[name] = float(wall)
    print(f"- {name}: {len(secs)} samples, whole run {float(wall):.2f} s wall, peak RSS {rss} MB, "
          f"median sample {statistics.median(secs):.3f} s, max {max(secs):.3f} s")
print(f"- speed-up 1 -> 2 threads on the sweep: {walls['sweep-1thread'] / walls['sweep-2threads']:.2f}x")
PY
