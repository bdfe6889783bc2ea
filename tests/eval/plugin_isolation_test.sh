#!/usr/bin/env bash
# A C++ plugin that crashes (SIGSEGV), aborts, calls exit(0) or hangs costs only its own rows
# (eval/PLUGINS.md "What a failing plugin costs"): through mdreg-eval on a small real catalogue,
# the bad plugin's 2D and 3D measure fail on the chosen sample with the reason, its other samples
# are scored (the worker is restarted), every other measure's rows equal a run without the plugin,
# and the run exits 0. A TERM while a plugin hangs ends the run within a few seconds, exit 130,
# with the samples finished before it written and no worker left behind.
set -u
. "$(dirname "$0")/../common/cli_test.sh"
cli_test_init plugin-isolation
LIB=${MDREG_LIB:?}
PY=${MDREG_PYTHON:-python3}
CAT=$TMP/c.h5
$BIN/mdreg-dataset ingest --catalogue "$CAT" --scene milk --a "$DATA/kinect/milk_cartoon_all_small_clorox.pcd" \
  --synthesize-b kinect --seed 1 2>/dev/null || fail "ingest"
$BIN/mdreg-dataset rotate --catalogue "$CAT" --rotations 0,20,40 --quiet 2>/dev/null || fail "rotate"
OTHERS=SIFT,FPFH,MDv

$BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/ref" --measures $OTHERS --quiet >"$TMP/ref.log" 2>&1 ||
  fail "reference run: $(tail -5 "$TMP/ref.log")"

# compare REF RUN NAME REASON: the other measures' rows equal REF's; NAME and NAME3D are ok on the
# first and third sample and failed with REASON (NAME's, NAME3D's) on the second.
compare() {
  "$PY" - "$@" <<'PY'
import csv, sys
ref, run, name, reason = sys.argv[1:5]
def rows(d):
    return [r for r in csv.DictReader(open(d + "/results.csv"))]
skip = {"seconds", "sample_seconds"}
a = [r for r in rows(run) if r["measure"] in ("SIFT", "FPFH", "MDv")]
b = rows(ref)
assert len(a) == len(b) == 9, (len(a), len(b))
for x, y in zip(a, b):
    for k in y:
        if k not in skip:
            assert x[k] == y[k], (x["sample"], x["measure"], k, x[k], y[k])
for m in (name, name + "3D"):
    mine = [r for r in rows(run) if r["measure"] == m]
    assert [r["sample"] for r in mine] == ["rot_+000.00", "rot_+020.00", "rot_+040.00"], mine
    assert mine[0]["status"] == "ok" and mine[2]["status"] == "ok", (m, mine[0]["reason"], mine[2]["reason"])
    assert mine[1]["status"] == "failed", mine[1]
    want = reason.replace(name, m, 1)
    assert want in mine[1]["reason"], (m, mine[1]["reason"], want)
PY
}

# run MODE NAME CALLS [FLAGS...]: mdreg-eval with the bad plugin misbehaving on the listed calls
# (call 1 is scene A, call 2 the first sample, call 3 the second, ...: one sample at a time, so that
# the calls' numbers follow the samples' order).
run() {
  local mode=$1 name=$2 calls=$3
  shift 3
  rm -rf "$TMP/calls" && mkdir "$TMP/calls"
  MDREG_BAD_PLUGIN_DIR=$TMP/calls MDREG_BAD_PLUGIN_CALLS=$calls $BIN/mdreg-eval --catalogue "$CAT" \
    --out "$TMP/$mode" --plugin "$LIB/libmdreg_bad_${mode}_plugin.so" --measures $OTHERS,$name,${name}3D \
    --set run.fusion_exclude=$name,${name}3D --samples-at-once 1 --quiet "$@" >"$TMP/$mode.log" 2>&1
}

for spec in "segv SEGV plugin SEGV crashed (signal 11 SIGSEGV)" "abort ABORT plugin ABORT crashed (signal 6 SIGABRT)" \
  "exit0 EXIT0 plugin EXIT0 exited with status 0"; do
  read -r mode name reason <<<"$spec"
  run "$mode" "$name" 3 --threads 2
  rc=$?
  [ $rc = 0 ] && pass "$mode: exit 0" || fail "$mode: exit $rc: $(tail -5 "$TMP/$mode.log")"
  compare "$TMP/ref" "$TMP/$mode" "$name" "$reason" && pass "$mode: only its own rows failed" ||
    fail "$mode: rows"
done

# A hang: the call is killed after run.plugin_timeout_s; the run goes on.
start=$(date +%s.%N)
run hang HANG 3 --set run.plugin_timeout_s=3
rc=$?
took=$(awk "BEGIN { print $(date +%s.%N) - $start }")
[ $rc = 0 ] && pass "hang: exit 0 (${took} s)" || fail "hang: exit $rc: $(tail -5 "$TMP/hang.log")"
compare "$TMP/ref" "$TMP/hang" HANG "plugin HANG timed out after 3 s (run.plugin_timeout_s)" &&
  pass "hang: only its own rows failed" || fail "hang: rows"
grep -q "plugin_timeout_s = 3" "$TMP/hang/config.toml" && pass "run.plugin_timeout_s stored" ||
  fail "run.plugin_timeout_s not in config.toml"
$BIN/mdreg-eval --dump-config | grep -q "^plugin_timeout_s = 300" && pass "--dump-config prints plugin_timeout_s" ||
  fail "--dump-config lacks plugin_timeout_s"
expect_error "a bad time limit" "run.plugin_timeout_s must be in (0, 86400]" \
  $BIN/mdreg-eval --dump-config --set run.plugin_timeout_s=0

# TERM (or INT) while the plugin hangs on the second sample (no time limit in sight): the run ends
# within a few seconds, exit 130, the first sample written, no worker left.
cp "$LIB/libmdreg_bad_hang_plugin.so" "$TMP/term-hang.so"  # a path of its own, to look for its workers
for sig in TERM INT; do
  rm -rf "$TMP/calls" && mkdir "$TMP/calls"
  MDREG_BAD_PLUGIN_DIR=$TMP/calls MDREG_BAD_PLUGIN_CALLS=3 $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/$sig" \
    --plugin "$TMP/term-hang.so" --measures $OTHERS,HANG --samples-at-once 1 --quiet >"$TMP/$sig.log" 2>&1 &
  pid=$!
  for _ in $(seq 600); do
    [ "$(cat "$TMP/calls/HANG.calls" 2>/dev/null)" = 3 ] && break
    sleep 0.1
  done
  sleep 1  # inside the hanging call
  start=$(date +%s.%N)
  kill -$sig $pid
  wait $pid
  rc=$?
  took=$(awk "BEGIN { print $(date +%s.%N) - $start }")
  [ $rc = 130 ] && pass "$sig during a hang: exit 130" || fail "$sig during a hang: exit $rc: $(tail -5 "$TMP/$sig.log")"
  awk "BEGIN { exit !($took < 5) }" && pass "$sig during a hang: ended in ${took} s" || fail "$sig took ${took} s"
  "$PY" - "$TMP/$sig" <<'PY' && pass "$sig: the finished sample is written" || fail "$sig: results"
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1] + "/results.csv")))
assert {r["sample"] for r in rows} == {"rot_+000.00"}, [r["sample"] for r in rows]
assert [r["status"] for r in rows if r["measure"] == "HANG"] == ["ok"], rows
PY
  grep -q "interrupted: 1 of 3 sample(s) evaluated and written" "$TMP/$sig.log" && pass "$sig: says what it kept" ||
    fail "$sig: $(tail -3 "$TMP/$sig.log")"
  sleep 0.5
  pgrep -f "$TMP/term-hang.so" >/dev/null && fail "$sig: a worker outlived the run" || pass "$sig: no worker left"
done

# The well-behaved AKAZE plugin: the same rows for any --threads.
for t in 1 2; do
  $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/akaze$t" --plugin "$LIB/libmdreg_akaze.so" --measures AKAZE,MDv \
    --threads $t --quiet >/dev/null 2>&1 || fail "AKAZE --threads $t"
done
"$PY" - "$TMP/akaze1" "$TMP/akaze2" <<'PY' && pass "AKAZE: same rows at 1 and 2 threads" || fail "AKAZE rows differ by threads"
import csv, sys
a, b = ([{k: v for k, v in r.items() if "seconds" not in k} for r in csv.DictReader(open(d + "/results.csv"))]
        for d in sys.argv[1:])
assert a == b and len(a) == 6 and all(r["status"] == "ok" for r in a), (a, b)
PY
cli_test_finish "plugin isolation"
