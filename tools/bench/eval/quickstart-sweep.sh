#!/usr/bin/env bash
# The quick-start sweep's speed (issue 25, item 5): the catalogue tools/quickstart.sh evaluates
# (synth --seed 1 --depth-range 0.8:3, ingest, rotate --max-rotation 60 --rotation-res 5: 13 rotated
# samples and the pair), built in DIR on first use, then mdreg-eval on it at THREADS, RUNS times:
# each run's wall, user + system CPU and peak RSS (GNU time), the machine's load before each, and
# the best and median wall per sample (the 13 rotated samples, as issue 25 counts them; the pair
# sample is evaluated too). With a second binary directory the two are interleaved run by run, so
# that load drifts hit both, and their rows are compared (compare_results.py, exit 1 if they differ).
#   tools/bench/eval/quickstart-sweep.sh [--bin DIR] [--before DIR] [--threads N] [--runs N] [--out DIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
BIN=$ROOT/build/bin
BEFORE=
THREADS=2
RUNS=5
OUT=$ROOT/out/bench-quickstart-sweep
usage() {
  echo "usage: $0 [--bin DIR] [--before DIR] [--threads N] [--runs N] [--out DIR]" >&2
  exit 2
}
while [ $# -gt 0 ]; do
  [ $# -ge 2 ] || usage
  case $1 in
    --bin) BIN=$2 ;;
    --before) BEFORE=$2 ;;
    --threads) THREADS=$2 ;;
    --runs) RUNS=$2 ;;
    --out) OUT=$2 ;;
    *) usage ;;
  esac
  shift 2
done
PY=${PYTHON:-$ROOT/.venv/bin/python}
[ -x /usr/bin/time ] || { echo "$0: GNU time (/usr/bin/time) is required" >&2; exit 2; }
mkdir -p "$OUT"
CAT=$OUT/catalogue.h5
if [ ! -f "$CAT" ]; then
  rm -rf "$OUT/synth"
  # A catalogue an interrupted run left half-built: removed with its parts directory (<id>.parts).
  if [ -f "$CAT.new" ]; then "$BIN/mdreg-dataset" remove --catalogue "$CAT.new" >/dev/null; fi
  "$BIN/mdreg-dataset" synth --out "$OUT/synth" --seed 1 --depth-range 0.8:3 >/dev/null
  "$BIN/mdreg-dataset" ingest --catalogue "$CAT.new" --scene synth --a "$OUT/synth/A.pcd" --b "$OUT/synth/B.pcd" \
    --meta "$OUT/synth/meta.json" >/dev/null
  "$BIN/mdreg-dataset" rotate --catalogue "$CAT.new" --max-rotation 60 --rotation-res 5 --quiet >/dev/null
  mv "$CAT.new" "$CAT"
fi
ROTATED=13
echo "$(nproc) cores, --threads $THREADS, $RUNS runs, catalogue $CAT ($ROTATED rotated samples + the pair)"
labels=(after)
dirs=("$BIN")
if [ -n "$BEFORE" ]; then
  labels=(before after)
  dirs=("$BEFORE" "$BIN")
fi
trap 'rm -f "$OUT/runs.$$"' EXIT  # also when a run fails or the benchmark is stopped
for ((r = 1; r <= RUNS; r++)); do
  for k in "${!labels[@]}"; do
    label=${labels[$k]}
    load=$(cut -d' ' -f1 /proc/loadavg)
    /usr/bin/time -f "%e %U %S %M" -o "$OUT/$label.time" "${dirs[$k]}/mdreg-eval" --catalogue "$CAT" \
      --out "$OUT/$label" --threads "$THREADS" --quiet --force >/dev/null 2>"$OUT/$label.log" ||
      { echo "$label run $r failed: $(tail -3 "$OUT/$label.log")" >&2; exit 1; }
    read -r wall user sys rss <"$OUT/$label.time"
    echo "$label $r $wall $user $sys $rss $load" >>"$OUT/runs.$$"
  done
done
echo "| build | run | wall s | user+sys s | peak RSS MB | load before |"
echo "|---|---|---|---|---|---|"
awk '{ printf "| %s | %d | %.2f | %.2f | %.0f | %s |\n", $1, $2, $3, $4 + $5, $6 / 1024, $7 }' "$OUT/runs.$$"
echo
echo "| build | best wall s/sample | median wall s/sample | median user+sys s |"
echo "|---|---|---|---|"
for label in "${labels[@]}"; do
  awk -v l="$label" -v n="$ROTATED" '$1 == l { w[++k] = $3; c[k] = $4 + $5 }
    END {
      for (i = 1; i <= k; i++) for (j = i + 1; j <= k; j++) {
        if (w[j] < w[i]) { t = w[i]; w[i] = w[j]; w[j] = t }
        if (c[j] < c[i]) { t = c[i]; c[i] = c[j]; c[j] = t }
      }
      m = (k % 2) ? w[(k + 1) / 2] : (w[k / 2] + w[k / 2 + 1]) / 2
      mc = (k % 2) ? c[(k + 1) / 2] : (c[k / 2] + c[k / 2 + 1]) / 2
      printf "| %s | %.3f | %.3f | %.2f |\n", l, w[1] / n, m / n, mc
    }' "$OUT/runs.$$"
done
echo "load now: $(cut -d' ' -f1-3 /proc/loadavg)"
if [ -n "$BEFORE" ]; then
  "$PY" "$ROOT/tools/bench/eval/compare_results.py" "$OUT/before" "$OUT/after"
fi
