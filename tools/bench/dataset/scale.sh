#!/usr/bin/env bash
# Scale benchmark of the catalogue (issue 25, item 3): a catalogue of --pairs pairs (default 3000)
# imported with --pairs-gap 1 from a long synthetic TUM sequence (tools/bench/dataset/make_sequence.py:
# a real sequence played forwards and backwards, every frame distinct), then the time and peak
# memory of: the import, `info`, `verify`, adding one sample to the big catalogue (`rotate` of one
# scene; its own work measured on a one-pair catalogue), and a Dask `batch` over --batch samples with
# 2 workers reading the catalogue concurrently. Prints a table with the issue's targets.
# Usage: tools/bench/dataset/scale.sh [--pairs N] [--batch N] [--out DIR] [--source DIR] [--keep] [--reuse]
# --source: the TUM-layout folder the sequence is made from (default /work/devsets/tum-fr1rpy; make one
# with tools/bench/real-motion/build-tum-fr1rpy.sh).
# --reuse: keep the catalogue and import figures of an earlier --keep run (the import is then not
# timed again).
# Runs under nice -n 10 (the machine is shared). The work directory (default /work/runs/scale, not
# the repository) holds the sequence and the catalogues; without --keep the catalogues are removed
# at the end (the sequence is kept for the next run).
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
BIN=${MDREG_BIN:-$ROOT/build/bin}
PY=${MDREG_PYTHON:-$ROOT/.venv/bin/python}
PAIRS=3000
BATCH=40
OUT=/work/runs/scale
SOURCE=/work/devsets/tum-fr1rpy
KEEP=0
REUSE=0
while [ $# -gt 0 ]; do
  case $1 in
    --pairs) PAIRS=$2; shift 2 ;;
    --batch) BATCH=$2; shift 2 ;;
    --out) OUT=$2; shift 2 ;;
    --source) SOURCE=$2; shift 2 ;;
    --keep) KEEP=1; shift ;;
    --reuse) REUSE=1; shift ;;
    *) echo "usage: $0 [--pairs N] [--batch N] [--out DIR] [--source DIR] [--keep] [--reuse]" >&2; exit 2 ;;
  esac
done
DS=$BIN/mdreg-dataset
mkdir -p "$OUT"
SEQ=$OUT/seq-$((PAIRS + 1))
CAT=$OUT/big.h5
SMALL=$OUT/small.h5
LOG=$OUT/scale.log
: >"$LOG"
# A catalogue of schema version 3 is its index and the parts in <catalogue_id>.parts beside it
# (dataset/SCHEMA.md): `mdreg-dataset remove` removes both.
remove_cat() { if [ -f "$1" ]; then "$DS" remove --catalogue "$1" >/dev/null; fi; }
cleanup() {
  [ "$KEEP" = 1 ] || { remove_cat "$CAT"; remove_cat "$SMALL"; rm -f "$OUT"/.*.lock "$OUT/import.time"; }
}
trap cleanup EXIT
declare -A WALL RSS
measure() {  # label, command...: wall seconds and peak RSS (MB) into WALL[label], RSS[label]
  local label=$1; shift
  echo "== $label: $*" >>"$LOG"
  /usr/bin/time -f "%e %M" -o "$OUT/time.$label" nice -n 10 "$@" >>"$LOG" 2>&1 || {
    echo "$label failed (see $LOG):" >&2; tail -20 "$LOG" >&2; exit 1; }
  read -r WALL[$label] kb <"$OUT/time.$label"
  RSS[$label]=$((kb / 1024))
  rm -f "$OUT/time.$label"
}
echo "scale benchmark: $PAIRS pairs (gap 1), $(nproc) cores, $(date -u +%Y-%m-%dT%H:%MZ), load: $(uptime | sed 's/.*load average: //')"
if [ ! -f "$SEQ/groundtruth.txt" ]; then
  rm -rf "$SEQ"
  if [ ! -f "$SOURCE/rgb.txt" ] || [ ! -f "$SOURCE/groundtruth.txt" ]; then
    echo "$0: --source $SOURCE is not a TUM-layout folder (rgb.txt, depth.txt, groundtruth.txt); make one with" >&2
    echo "  tools/bench/real-motion/build-tum-fr1rpy.sh GIT_DIR OUT_DIR (tools/bench/real-motion/README.md)" >&2
    exit 2
  fi
  echo "making the sequence ($((PAIRS + 1)) frames from $SOURCE) in $SEQ" >&2
  nice -n 10 "$PY" "$ROOT/tools/bench/dataset/make_sequence.py" --source "$SOURCE" --out "$SEQ" --frames $((PAIRS + 1))
fi
remove_cat "$SMALL"
if [ "$REUSE" = 1 ] && [ -f "$CAT" ] && [ -f "$OUT/import.time" ]; then
  read -r WALL[import] RSS[import] <"$OUT/import.time"
  echo "reusing $CAT and its import figures (--reuse)"
  # An index an earlier build wrote may hold summaries of another form: written again if so.
  nice -n 10 "$DS" upgrade --catalogue "$CAT" >>"$LOG" 2>&1 || {
    echo "upgrade of the reused $CAT failed (see $LOG):" >&2; tail -20 "$LOG" >&2; exit 1; }
else
  remove_cat "$CAT"
  measure import "$DS" import-tum --catalogue "$CAT" --root "$SEQ" --intrinsics fr1 --pairs-gap 1 --scene-prefix scale
  echo "${WALL[import]} ${RSS[import]}" >"$OUT/import.time"
fi
# The index and the parts it names (info's "bytes"; du of the parts directory would count the
# orphan an earlier --reuse run's edit left for the next writer). `info --json` reads every part
# (the whole meta of each scene; dataset/SCHEMA.md "Scene summaries"): timed too.
measure info_json sh -c '"$0" info --catalogue "$1" --json >"$2"' "$DS" "$CAT" "$OUT/info.json"
bytes=$("$PY" -c 'import json,sys; print(json.load(open(sys.argv[1]))["bytes"])' "$OUT/info.json")
rm -f "$OUT/info.json"
# `info` (the listing, from the index alone) five times: the median, with the range, because a
# shared machine's speed changes by a third from one second to the next.
INFO_RUNS=()
for run in 1 2 3 4 5; do
  measure info "$DS" info --catalogue "$CAT"
  INFO_RUNS+=("${WALL[info]}")
done
read -r WALL[info] info_range < <(printf '%s\n' "${INFO_RUNS[@]}" | sort -n | awk '{a[NR] = $1} END {print a[3], a[1] ".." a[5]}')
frames=$(grep -ao '[0-9]* frames stored' "$LOG" | tail -1 | cut -d' ' -f1)
scenes=$("$DS" info --catalogue "$CAT" | sed -n 2p | cut -d' ' -f1)
measure verify "$DS" verify --catalogue "$CAT" --quiet
first=scale_00000_00001
# --replace: a --reuse run adds the same sample again
measure add_sample "$DS" rotate --catalogue "$CAT" --scene "$first" --rotations 10 --replace --quiet
"$DS" import-tum --catalogue "$SMALL" --root "$SEQ" --intrinsics fr1 --pairs-gap 1 --max-pairs 1 --scene-prefix scale >>"$LOG" 2>&1
measure own_work "$DS" rotate --catalogue "$SMALL" --scene "$first" --rotations 10 --quiet
rm -rf "$OUT/batch"
# The working tree's package (its _core built in place), not an older one installed in the venv.
export PYTHONPATH=$ROOT/python${PYTHONPATH:+:$PYTHONPATH}
measure batch "$PY" -m mdreg batch "$CAT" --out "$OUT/batch" --workers 2 --threads 1 --kind pair --limit "$BATCH" \
  --no-progress
rows=$(find "$OUT/batch/parts" -name '*.json' | wc -l)

awk -v pairs="$PAIRS" -v scenes="$scenes" -v bytes="$bytes" -v frames="$frames" -v batch="$rows" \
  -v ti="${WALL[import]}" -v mi="${RSS[import]}" -v tn="${WALL[info]}" -v mn="${RSS[info]}" -v rn="$info_range" \
  -v tj="${WALL[info_json]}" -v mj="${RSS[info_json]}" \
  -v tv="${WALL[verify]}" -v mv="${RSS[verify]}" -v ta="${WALL[add_sample]}" -v ma="${RSS[add_sample]}" \
  -v to="${WALL[own_work]}" -v tb="${WALL[batch]}" -v mb="${RSS[batch]}" 'BEGIN {
  rate = pairs / ti; per = bytes / frames / 1e6; over = ta - to
  printf "catalogue: %d scenes, %d frames stored, %.2f GB\n", scenes, frames, bytes / 1e9
  printf "%-34s %12s %10s   %-26s %s\n", "measure", "value", "peak MB", "target (2 cores)", "met"
  printf "%-34s %9.2f /s %10d   %-26s %s\n", "import-tum --pairs-gap 1", rate, mi, ">= 5 pairs/s", (rate >= 5 ? "yes" : "NO")
  printf "%-34s %9.3f MB %10s   %-26s %s\n", "bytes per stored 640x480 frame", per, "", "<= 1.5 MB", (per <= 1.5 ? "yes" : "NO")
  printf "%-34s %10.2f s %10d   %-26s %s\n", "info (median of 5, " rn " s)", tn, mn, "< 1 s", (tn < 1 ? "yes" : "NO")
  printf "%-34s %10.2f s %10d   %-26s %s\n", "info --json (reads every part)", tj, mj, "-", ""
  printf "%-34s %10.2f s %10d   %-26s %s\n", "verify", tv, mv, "-", ""
  printf "%-34s %10.2f s %10d   %-26s %s\n", "add one sample (rotate 1 scene)", ta, ma, "< 1 s + its own work", (over < 1 ? "yes" : "NO")
  printf "%-34s %10.2f s %10s   %-26s %s\n", "  its own work (1-pair catalogue)", to, "", "", ""
  printf "%-34s %10.2f s %10s   %-26s %s\n", "  overhead at this size", over, "", "< 1 s", ""
  printf "%-34s %10.2f s %10d   %-26s %s\n", "batch: " batch " pair samples, 2 workers", tb, mb, "-", ""
  printf "%-34s %9.2f /s\n", "  samples per second", batch / tb
}'
echo "load at the end: $(uptime | sed 's/.*load average: //'); log: $LOG"
