#!/usr/bin/env bash
# Catalogue writers under hostile but ordinary use (issue 13): parallel writers, a lock held too
# long, kill -9 at several points, a full disk (write-size limit, XFSZ ignored), symbolic links, a
# read-only catalogue, sample-name collisions and absurd sweeps. Real Kinect frames from $MDREG_DATA.
# Catalogues are of schema version 3 (an index and parts in <catalogue_id>.parts beside it, SCHEMA.md
# "Edits in O(edit)"): a kill between the parts and the index leaves the old state and orphans, which the next
# writer removes.
set -u
BIN=${MDREG_BIN:?}
SRC=${MDREG_SOURCE_DIR:?}
DATA=${MDREG_DATA:-$SRC/../shared/data}
DS=$BIN/mdreg-dataset
TMP=$(mktemp -d /tmp/mdreg-writers.XXXXXX)
trap 'chmod -R u+w "$TMP"; rm -rf "$TMP"' EXIT
fails=0
pass() { echo "ok: $*"; }
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
PY=${MDREG_PYTHON:-$SRC/.venv/bin/python}
# The state of a catalogue: its index and every part the index names (parts are never rewritten:
# an edit writes new ones), without orphans a killed writer left.
hash() {
  "$PY" - "$1" <<'PY' | sha256sum | cut -d' ' -f1
import hashlib, os, sys
import h5py
path = os.path.realpath(sys.argv[1])
print(hashlib.sha256(open(path, "rb").read()).hexdigest())
with h5py.File(path, "r") as f:
    for group in ("scenes", "frames"):
        for name in sorted(f[group]) if group in f else []:
            link = f[group].get(name, getlink=True)
            if isinstance(link, h5py.ExternalLink):
                part = os.path.join(os.path.dirname(path), link.filename)
                print(name, hashlib.sha256(open(part, "rb").read()).hexdigest())
PY
}
pdir() { $DS info --catalogue "$1" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["parts_directory"])'; }
part_of() { "$PY" -c 'import h5py, sys; print(h5py.File(sys.argv[1], "r")["scenes"].get(sys.argv[2], getlink=True).filename)' "$1" "$2"; }
parts() { ls "$(pdir "$1")" | grep -v '^\.' | sort | tr '\n' ' '; }  # the part files in the parts directory
# A copy in another directory: the index and its parts directory (<catalogue_id>.parts) beside it.
copy_cat() { local d; d=$(pdir "$1") && cp "$1" "$2" && rm -rf "$(dirname "$2")/${d##*/}" && cp -r "$d" "$(dirname "$2")/"; }
scenes() { $DS info --catalogue "$1" --json | python3 -c 'import json,sys; print(" ".join(sorted(s["name"] for s in json.load(sys.stdin)["scenes"])))'; }
samples() {  # catalogue scene -> sample names
  $DS info --catalogue "$1" --json | python3 -c 'import json,sys; d=json.load(sys.stdin); print(" ".join(x["name"] for s in d["scenes"] if s["name"]==sys.argv[1] for x in s["samples"]))' "$2"
}
no_temp() { ! ls -a "$1" "$1"/*.parts 2>/dev/null | grep -q '\.tmp-'; }

[ -d "$DATA/kinect" ] || { echo "FAIL: test data not found at $DATA (set MDREG_DATA)"; exit 1; }
MILK=$DATA/kinect/milk_cartoon_all_small_clorox.pcd
MOSD=("$DATA"/mosd/learn0.pcd "$DATA"/mosd/learn3.pcd "$DATA"/mosd/learn9.pcd "$DATA"/mosd/learn17.pcd)

CAT=$TMP/cat.h5
$DS ingest --catalogue "$CAT" --scene milk --a "$MILK" --synthesize-b kinect --seed 1 2>/dev/null || fail "base ingest"
[ -d "$(pdir "$CAT")" ] && [ "$(parts "$CAT")" = "milk.1.h5 " ] && pass "a new catalogue is an index and a parts directory" \
  || fail "new catalogue layout: $(ls -a "$TMP" "$(pdir "$CAT")" 2>&1)"

# --- four ingests in parallel: all four scenes survive (before: only one did)
pids=()
for i in 0 1 2 3; do
  $DS ingest --catalogue "$CAT" --scene "m$i" --a "${MOSD[$i]}" --synthesize-b kinect --seed 1 2>"$TMP/par$i.log" &
  pids+=($!)
done
rcs=0
for p in "${pids[@]}"; do wait "$p" || rcs=$((rcs + 1)); done
[ $rcs = 0 ] || fail "parallel ingest: $rcs of 4 exited non-zero: $(cat "$TMP"/par*.log)"
got=$(scenes "$CAT")
[ "$got" = "m0 m1 m2 m3 milk" ] && pass "4 parallel ingests all survive" || fail "4 parallel ingests left: $got"
grep -q "waiting for another writer" "$TMP"/par*.log && pass "a waiting writer says so" || fail "no writer said it waits"

# --- two rotates of different scenes in parallel: both sets of samples survive
$DS rotate --catalogue "$CAT" --scene m0 --rotations 10,20 --quiet 2>"$TMP/r0.log" & p0=$!
$DS rotate --catalogue "$CAT" --scene m1 --rotations 30,40 --quiet 2>"$TMP/r1.log" & p1=$!
wait $p0 && wait $p1 || fail "parallel rotate exit: $(cat "$TMP"/r?.log)"
[ "$(samples "$CAT" m0)" = "rot_+010.00 rot_+020.00" ] && [ "$(samples "$CAT" m1)" = "rot_+030.00 rot_+040.00" ] \
  && pass "2 parallel rotates both survive" || fail "parallel rotates: m0 '$(samples "$CAT" m0)' m1 '$(samples "$CAT" m1)'"
$DS verify --catalogue "$CAT" --quiet && pass "verify after parallel writers" || fail "verify after parallel writers"

# --- a writer that cannot get the lock in time: clear message, nothing changed
before=$(hash "$CAT")
python3 - "$TMP/.cat.h5.lock" 3 <<'PY' &
import fcntl, sys, time
f = open(sys.argv[1], "a"); fcntl.flock(f, fcntl.LOCK_EX); time.sleep(float(sys.argv[2]))
PY
holder=$!
sleep 0.5
if $DS ingest --catalogue "$CAT" --scene late --a "$MILK" --synthesize-b kinect --lock-timeout 0.5 2>"$TMP/late.log"; then
  fail "lock timeout: exit 0"
else
  grep -q "being written by another process" "$TMP/late.log" && pass "lock timeout names the other writer" \
    || fail "lock timeout message: $(cat "$TMP/late.log")"
fi
wait $holder
[ "$(hash "$CAT")" = "$before" ] && no_temp "$TMP" && pass "lock timeout: catalogue unchanged, no temp" || fail "lock timeout changed things"

# --- sample names: collisions, duplicates, existing samples, absurd sweeps are errors
expect_error() {  # description, expected fragment, command...
  local what=$1 frag=$2; shift 2
  before=$(hash "$CAT")
  "$@" >"$TMP/out" 2>&1
  local rc=$?
  if [ $rc = 0 ]; then fail "$what: exit 0"; return; fi
  [ $rc -lt 128 ] || fail "$what: died of a signal (exit $rc)"
  grep -q -- "$frag" "$TMP/out" && pass "$what" || fail "$what: message lacks '$frag': $(cat "$TMP/out")"
  [ "$(hash "$CAT")" = "$before" ] || fail "$what: the catalogue changed"
  no_temp "$TMP" || fail "$what: a temporary file was left"
}
ro() { $DS rotate --catalogue "$CAT" --quiet "$@"; }
expect_error "rotations that round to one name" "both give sample rot_+030.00" ro --scene m1 --rotations 30.001,30.004
expect_error "a rotation given twice" "given twice" ro --scene m2 --rotations 10,10
expect_error "an existing sample" "sample 'm1/rot_+030.00' already exists" ro --scene m1 --rotations 30
expect_error "--rotation-res 1e-12" "--rotation-res must be >=" ro --scene m2 --max-rotation 60 --rotation-res 1e-12
expect_error "a sweep of too many samples" "would write" ro --scene m2 --max-rotation 180 --rotation-res 0.01
expect_error "--threads 1073741823" "--threads must be within" ro --scene m2 --rotations 5 --threads 1073741823
ro --scene m1 --rotations 30 --replace 2>/dev/null && [ "$(samples "$CAT" m1)" = "rot_+030.00 rot_+040.00" ] \
  && pass "--replace replaces an existing sample" || fail "rotate --replace"

# --- symbolic links: the link stays a link, its target changes
mkdir -p "$TMP/real"
copy_cat "$CAT" "$TMP/real/cat.h5"
ln -s real/cat.h5 "$TMP/link.h5"
ln -s link.h5 "$TMP/link2.h5"
tb=$(hash "$TMP/real/cat.h5")
$DS rotate --catalogue "$TMP/link2.h5" --scene m2 --rotations 15 --quiet 2>"$TMP/link.log" || fail "rotate through links: $(cat "$TMP/link.log")"
[ -L "$TMP/link.h5" ] && [ -L "$TMP/link2.h5" ] && [ "$(readlink "$TMP/link.h5")" = real/cat.h5 ] \
  && pass "the links stay links" || fail "a link was replaced by a file"
[ "$(hash "$TMP/real/cat.h5")" != "$tb" ] && [ "$(samples "$TMP/real/cat.h5" m2)" = "rot_+015.00" ] \
  && m2=$(part_of "$TMP/real/cat.h5" m2) && [ -f "$TMP/real/$m2" ] && [ ! -e "$TMP/$m2" ] \
  && pass "the link's target got the sample, in the parts beside the target" || fail "the link's target did not change"
no_temp "$TMP" && no_temp "$TMP/real" || fail "symlink edit left a temp"

# --- a read-only catalogue: refused, no temporary copy
mkdir -p "$TMP/ro"
copy_cat "$CAT" "$TMP/ro/cat.h5"
chmod a-w "$TMP/ro/cat.h5"
rb=$(hash "$TMP/ro/cat.h5")
if $DS ingest --catalogue "$TMP/ro/cat.h5" --scene x --a "$MILK" --synthesize-b kinect 2>"$TMP/ro.log"; then
  fail "read-only catalogue: exit 0"
else
  grep -q "read-only" "$TMP/ro.log" && pass "read-only catalogue refused" || fail "read-only message: $(cat "$TMP/ro.log")"
fi
[ "$(hash "$TMP/ro/cat.h5")" = "$rb" ] && no_temp "$TMP/ro" && pass "read-only: unchanged, no temp" || fail "read-only: changed or temp left"
chmod u+w "$TMP/ro/cat.h5"

# --- a file that is no catalogue, while another program writes it: refused, and that program's
# temporary file (TempNameBeside's form) is not taken for a killed catalogue writer's
mkdir -p "$TMP/foreign"
cp "$MILK" "$TMP/foreign/x.pcd"
printf 'VERSION .7\n' >"$TMP/foreign/.x.pcd.tmp-4242-0"
for cmd in "ingest --catalogue $TMP/foreign/x.pcd --scene x --a $MILK --synthesize-b kinect" "remove --catalogue $TMP/foreign/x.pcd"; do
  $DS $cmd >/dev/null 2>&1 && fail "$cmd on a PCD: exit 0"
done
[ -f "$TMP/foreign/.x.pcd.tmp-4242-0" ] && cmp -s "$MILK" "$TMP/foreign/x.pcd" \
  && pass "a PCD given as the catalogue is refused, its writer's temporary file kept" \
  || fail "a foreign file's temporary file was removed or the file changed: $(ls -A "$TMP/foreign")"

# --- full disk: a write-size limit (in 1 KiB blocks) with XFSZ ignored, for ingest and rotate,
# where the copy of the index fails, where the copy of the edited scene's part fails and where the
# new data does not fit
size_kb=$(( $(stat -c %s "$CAT") / 1024 ))
part_kb=$(( $(stat -c %s "$(pdir "$CAT")"/m3.*.h5) / 1024 ))
milk_kb=$(( $(stat -c %s "$(pdir "$CAT")"/milk.*.h5) / 1024 ))
for limit in $((size_kb / 2)) $((part_kb / 2)) $((part_kb + 300)); do
  before=$(hash "$CAT")
  [ $limit -lt $milk_kb ] || fail "limit ${limit}K: a new milk scene (${milk_kb}K) would fit"
  (trap '' XFSZ; ulimit -f $limit; exec $DS ingest --catalogue "$CAT" --scene full --a "$MILK" --synthesize-b kinect) \
    >"$TMP/full.log" 2>&1
  rc=$?
  [ $rc != 0 ] && [ $rc -lt 128 ] && pass "ingest at limit ${limit}K fails cleanly (exit $rc)" \
    || fail "ingest at limit ${limit}K: exit $rc: $(tail -2 "$TMP/full.log")"
  [ "$(hash "$CAT")" = "$before" ] && no_temp "$TMP" && pass "ingest at ${limit}K: catalogue intact, no temp" \
    || fail "ingest at ${limit}K damaged the catalogue or left a temp"
  (trap '' XFSZ; ulimit -f $limit; exec $DS rotate --catalogue "$CAT" --scene m3 --max-rotation 90 --rotation-res 10 --quiet) \
    >"$TMP/full.log" 2>&1
  rc=$?
  [ $rc != 0 ] && [ $rc -lt 128 ] && [ "$(hash "$CAT")" = "$before" ] && no_temp "$TMP" \
    && pass "rotate at limit ${limit}K fails cleanly, catalogue intact" \
    || fail "rotate at limit ${limit}K: exit $rc, $(tail -2 "$TMP/full.log")"
done
$DS verify --catalogue "$CAT" --quiet && pass "verify after the full-disk runs" || fail "verify after full disk"

# --- kill -9 at several points of a rotate and of an ingest: the catalogue is the old one or the
# complete new one, never damaged, and the next writer is not blocked
for delay in 0.05 0.3 0.8 1.5 3; do
  before=$(hash "$CAT")
  $DS rotate --catalogue "$CAT" --scene m2 --max-rotation 40 --rotation-res 2 --replace --quiet 2>/dev/null &
  pid=$!
  sleep $delay
  kill -9 $pid 2>/dev/null
  wait $pid 2>/dev/null
  now=$(hash "$CAT")
  if [ "$now" = "$before" ]; then
    pass "kill -9 of rotate after ${delay}s: catalogue unchanged"
  else
    n=$(samples "$CAT" m2 | wc -w)
    [ "$n" = 21 ] && pass "kill -9 of rotate after ${delay}s: complete new catalogue" || fail "kill -9 after ${delay}s: $n samples"
  fi
  $DS verify --catalogue "$CAT" --quiet || fail "verify after kill -9 at ${delay}s"
done
for delay in 0.1 0.6 1.2; do
  before=$(hash "$CAT")
  $DS ingest --catalogue "$CAT" --scene k --a "$MILK" --synthesize-b kinect --replace 2>/dev/null &
  pid=$!
  sleep $delay
  kill -9 $pid 2>/dev/null
  wait $pid 2>/dev/null
  [ "$(hash "$CAT")" = "$before" ] || [[ " $(scenes "$CAT") " == *" k "* ]] || fail "kill -9 of ingest at ${delay}s: neither old nor new"
  $DS verify --catalogue "$CAT" --quiet && pass "kill -9 of ingest after ${delay}s: catalogue valid" || fail "verify after ingest kill at ${delay}s"
done
timeout 60 $DS rotate --catalogue "$CAT" --scene m3 --rotations 5 --lock-timeout 5 --quiet 2>/dev/null \
  && pass "a killed writer does not block the next" || fail "writer after kill -9 blocked"
no_temp "$TMP" && pass "the next writer removed the killed writers' temporary index copies and parts" \
  || fail "temporary files left after the next writer: $(ls -a "$TMP" "$(pdir "$CAT")" | grep '\.tmp-')"

# --- a kill between the parts and the index (SIGKILL at that point, MDREG_TEST_KILL_BEFORE_INDEX):
# the old state reads, the new part is an orphan, and the next writer removes it
before=$(hash "$CAT")
old_parts=$(parts "$CAT")
MDREG_TEST_KILL_BEFORE_INDEX=1 $DS rotate --catalogue "$CAT" --scene m1 --rotations 50 --quiet 2>/dev/null
rc=$?
orphan=$(comm -13 <(echo $old_parts | tr ' ' '\n') <(parts "$CAT" | tr ' ' '\n'))
[ $rc = 137 ] && [ "$(hash "$CAT")" = "$before" ] && [ "$(samples "$CAT" m1)" = "rot_+030.00 rot_+040.00" ] \
  && [[ "$orphan" == m1.*.h5 ]] && pass "killed between the parts and the index: the old state, an orphan part $orphan" \
  || fail "kill before the index: exit $rc, samples '$(samples "$CAT" m1)', new parts '$orphan'"
$DS verify --catalogue "$CAT" --quiet || fail "verify after a kill before the index"
$DS rotate --catalogue "$CAT" --scene m1 --rotations 50 --quiet 2>/dev/null || fail "rotate after a kill before the index"
[ "$(samples "$CAT" m1)" = "rot_+030.00 rot_+040.00 rot_+050.00" ] && [ -n "$orphan" ] && [ ! -e "$(pdir "$CAT")/$orphan" ] \
  && ! [[ " $(parts "$CAT") " == *" $orphan "* ]] && no_temp "$TMP" \
  && pass "the next writer removed the orphan (and the killed writer's index copy) and used a new generation (parts: $(parts "$CAT"))" \
  || fail "after the next writer: parts $(parts "$CAT"), orphan $orphan"

# --- a first edit (a new catalogue) that fails leaves nothing but the index's lock file; one killed
# before its commit leaves a parts directory no index names, marked with the index's name, which the
# next first edit of that name, or `mdreg-dataset remove` of it, removes (SCHEMA.md "Parts")
NEW=$TMP/first
mkdir -p "$NEW"
$DS ingest --catalogue "$NEW/cat.h5" --scene x --a "$MILK" --b "${MOSD[0]}" >/dev/null 2>&1
rc=$?
left=$(ls -A "$NEW" | tr '\n' ' ')
[ $rc = 1 ] && [ "$left" = ".cat.h5.lock " ] && pass "a failed first edit leaves nothing but its lock file" \
  || fail "a failed first edit: exit $rc, left: $left"
first_kill() {  # a first edit of $1 killed between its parts and its index; prints its parts directory
  local before
  before=$(ls -d "$NEW"/*.parts 2>/dev/null)
  MDREG_TEST_KILL_BEFORE_INDEX=1 $DS ingest --catalogue "$1" --scene m --a "$MILK" --synthesize-b kinect --seed 1 \
    >/dev/null 2>&1
  echo "rc=$?"
  comm -13 <(echo "$before") <(ls -d "$NEW"/*.parts)
}
out=$(first_kill "$NEW/cat.h5")
killed=$(echo "$out" | sed -n 2p)
[ "$(echo "$out" | head -1)" = rc=137 ] && [ ! -e "$NEW/cat.h5" ] && [ -n "$(ls "$killed" 2>/dev/null)" ] \
  && pass "a first edit killed before its index leaves its parts in ${killed##*/}" \
  || fail "a killed first edit: $out, $(ls -A "$NEW")"
$DS ingest --catalogue "$NEW/cat.h5" --scene m --a "$MILK" --synthesize-b kinect --seed 1 >/dev/null 2>&1 \
  || fail "a first edit after a killed one"
[ -n "$killed" ] && [ ! -e "$killed" ] && [ ! -e "$NEW/.${killed##*/}.lock" ] && [ "$(ls -d "$NEW"/*.parts | wc -l)" = 1 ] \
  && no_temp "$NEW" && $DS verify --catalogue "$NEW/cat.h5" --quiet \
  && pass "the next first edit of that name removed what the killed one left" \
  || fail "after the next first edit: $(ls -A "$NEW")"
out=$(first_kill "$NEW/b.h5")
killed=$(echo "$out" | sed -n 2p)
r=$($DS remove --catalogue "$NEW/b.h5" 2>&1)
[ -n "$killed" ] && [ ! -e "$killed" ] && [[ "$r" == *"left: 1 parts directory(ies), 1 temporary index copy(ies)"* ]] \
  && no_temp "$NEW" && $DS verify --catalogue "$NEW/cat.h5" --quiet \
  && pass "remove of a catalogue whose first edit was killed removes its parts directory and index copy (the other kept)" \
  || fail "remove after a killed first edit: $r; $(ls -A "$NEW")"
$DS remove --catalogue "$NEW/b.h5" >/dev/null 2>&1 && fail "remove of a missing catalogue succeeded" \
  || pass "remove of a missing catalogue with nothing left fails"

# --- import-tum, whose frames are stored once (SCHEMA.md "Frames"): a full disk and kill -9 leave
# the catalogue as it was or complete, and a later import links the frames an earlier one stored
PCDS=("$DATA"/kinect/grabber_sequences/pcd/*.pcd "$MILK" "${MOSD[0]}")
SEQ=$TMP/seq
PYTHONPATH=$SRC/python:$SRC/tests/python "$PY" "$SRC/tests/python/tum_sequence.py" "$SEQ" "${PCDS[@]:0:5}" \
  || fail "making a TUM sequence from ${PCDS[0]} ..."
size_kb=$(( $(stat -c %s "$CAT") / 1024 ))
for limit in $((size_kb / 2)) $((size_kb + 1000)) $((size_kb + 4000)); do
  before=$(hash "$CAT")
  (trap '' XFSZ; ulimit -f $limit; exec $DS import-tum --catalogue "$CAT" --root "$SEQ") >"$TMP/full.log" 2>&1
  rc=$?
  [ $rc != 0 ] && [ $rc -lt 128 ] && [ "$(hash "$CAT")" = "$before" ] && no_temp "$TMP" \
    && pass "import-tum at limit ${limit}K fails cleanly, catalogue intact" \
    || fail "import-tum at limit ${limit}K: exit $rc, $(tail -2 "$TMP/full.log")"
done
for delay in 0.2 0.7 1.5; do
  before=$(hash "$CAT")
  $DS import-tum --catalogue "$CAT" --root "$SEQ" --replace 2>/dev/null &
  pid=$!
  sleep $delay
  kill -9 $pid 2>/dev/null
  wait $pid 2>/dev/null
  [ "$(hash "$CAT")" = "$before" ] || [[ " $(scenes "$CAT") " == *" seq_00003_00004 "* ]] \
    || fail "kill -9 of import-tum at ${delay}s: neither old nor new"
  $DS verify --catalogue "$CAT" --quiet && pass "kill -9 of import-tum after ${delay}s: catalogue valid" \
    || fail "verify after import-tum kill at ${delay}s"
done
$DS import-tum --catalogue "$CAT" --root "$SEQ" --replace 2>"$TMP/tum.log" && grep -q "4 scene(s) added" "$TMP/tum.log" \
  && no_temp "$TMP" || fail "import-tum after the kills: $(tail -2 "$TMP/tum.log")"
$DS import-tum --catalogue "$CAT" --root "$SEQ" --pairs-gap 2 2>"$TMP/tum.log" \
  && grep -q "3 scene(s) added .* 0 frame(s) stored" "$TMP/tum.log" && $DS verify --catalogue "$CAT" --quiet \
  && pass "import-tum --pairs-gap 2 links the 5 frames gap 1 stored" || fail "second gap: $(tail -1 "$TMP/tum.log")"

# --- the one checked PCD writer, through mdreg-capture: ascii onto a size-limited write is an error
# and leaves no scene, so no meta.json with the hash of a truncated file (before: exit 0, 3 MB PCDs)
CAP=$BIN/mdreg-capture
if [ -x "$CAP" ]; then
  for fmt in ascii binary binary_compressed; do
    (trap '' XFSZ; ulimit -f 1000; exec "$CAP" pair --backend replay --fps 0 --source "$DATA/kinect/grabber_sequences/pcd" \
      --out "$TMP/cap" --scene desk --format $fmt) >"$TMP/cap.log" 2>&1
    rc=$?
    [ $rc = 1 ] && grep -q "write failed" "$TMP/cap.log" && [ ! -e "$TMP/cap/desk/meta.json" ] && no_temp "$TMP/cap" \
      && pass "capture pair --format $fmt onto a full disk fails, writes nothing" \
      || fail "capture --format $fmt on a full disk: exit $rc, $(tail -1 "$TMP/cap.log"), $(ls -a "$TMP/cap" 2>&1)"
  done
else
  fail "$CAP not built (the PCD full-disk check runs through it)"
fi

echo
[ $fails = 0 ] && { echo "catalogue writers: all passed"; exit 0; }
echo "catalogue writers: $fails failed"
exit 1
