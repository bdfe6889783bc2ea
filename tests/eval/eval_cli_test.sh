#!/usr/bin/env bash
# mdreg-eval end to end on a small real catalogue: files, columns, selection, and clear errors.
set -u
. "$(dirname "$0")/../common/cli_test.sh"
cli_test_init eval-cli
CAT=$TMP/c.h5
$BIN/mdreg-dataset ingest --catalogue "$CAT" --scene milk --a "$DATA/kinect/milk_cartoon_all_small_clorox.pcd" \
  --synthesize-b kinect --seed 1 2>/dev/null || fail "ingest"
$BIN/mdreg-dataset rotate --catalogue "$CAT" --rotations 0,15,45 --quiet 2>/dev/null || fail "rotate"

$BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/r" --rotations 15,45 --threads 2 >"$TMP/log" 2>&1 \
  && pass "mdreg-eval runs" || { fail "mdreg-eval: $(tail -5 "$TMP/log")"; }
grep -q "effective configuration" "$TMP/log" && pass "prints the configuration" || fail "no configuration printed"
grep -q "DescID         ComputedRot  EstError  InlierRate  ObjFuncEstErr  ObjFuncRot  numVotes" "$TMP/log" \
  && pass "prints the Figure 10 table" || fail "no Figure 10 table"
python3 - "$TMP/r" <<'PY' || fail "results files"
import csv, sys
d = sys.argv[1]
rows = list(csv.DictReader(open(d + "/results.csv")))
names = ["SIFT", "SURF", "ORB", "BRISK", "FPFH", "SHOT352", "SHOT1344", "MD2dR", "MD3dR", "MD3dUR", "MDv", "MDv+"]
assert len(rows) == 2 * 12, len(rows)
assert [r["measure"] for r in rows[:12]] == names
assert [int(r["measure_id"]) for r in rows[:12]] == list(range(12))
for col in ["scene", "sample", "gt", "rotation_deg", "measure_id", "measure", "computed_rotation_deg", "error_deg",
            "abs_error_deg", "correspondences", "inliers", "inlier_rate", "seconds", "status", "reason"]:
    assert col in rows[0], col
for r in rows:
    assert r["gt"] == "exact"
    if r["status"] == "ok":
        err = float(r["computed_rotation_deg"]) - float(r["rotation_deg"])
        assert abs(err - float(r["error_deg"])) < 1e-5, r
        assert abs(abs(float(r["error_deg"])) - float(r["abs_error_deg"])) < 1e-9
summary = list(csv.DictReader(open(d + "/summary.csv")))
assert [s["measure"] for s in summary] == names, [s["measure"] for s in summary]
assert all(int(s["samples"]) == 2 for s in summary)
mdvp = [s for s in summary if s["measure"] == "MDv+"][0]
assert float(mdvp["max_abs_error_deg"]) < 0.05, mdvp
PY
[ -s "$TMP/r/results.h5" ] && [ -s "$TMP/r/config.toml" ] && pass "results.h5 and config.toml" || fail "results.h5/config.toml"
# Three samples at once (the default at 2 threads) or one: the same rows, timings aside.
$BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/one" --rotations 15,45 --threads 2 --samples-at-once 1 --quiet \
  >/dev/null 2>&1 || fail "--samples-at-once 1"
python3 - "$TMP/r" "$TMP/one" <<'PY' && pass "--samples-at-once: the same rows" || fail "--samples-at-once changes rows"
import csv, sys
a, b = ([{k: v for k, v in r.items() if "seconds" not in k} for r in csv.DictReader(open(d + "/results.csv"))]
        for d in sys.argv[1:])
assert a == b and len(a) == 24, (len(a), len(b))
PY
# Three at once on every sample (the third slot used) against one at a time: the same rows.
$BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/three" --threads 2 --samples-at-once 3 --quiet \
  >/dev/null 2>&1 || fail "--samples-at-once 3"
$BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/one4" --threads 2 --samples-at-once 1 --quiet \
  >/dev/null 2>&1 || fail "--samples-at-once 1, every sample"
python3 - "$TMP/three" "$TMP/one4" <<'PY' && pass "--samples-at-once 3: the same rows" || fail "--samples-at-once 3 changes rows"
import csv, sys
a, b = ([{k: v for k, v in r.items() if "seconds" not in k} for r in csv.DictReader(open(d + "/results.csv"))]
        for d in sys.argv[1:])
assert a == b and len(a) >= 36, (len(a), len(b))  # three samples or more
PY
expect_error "too many at once" "--samples-at-once must be in 1..3 (--threads + 1), got 4" \
  $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --threads 2 --samples-at-once 4
# Measures and seeds: a subset, and the seed recorded.
$BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/s" --rotations 15 --measures SIFT,MDv --seed 7 --quiet >/dev/null 2>&1 \
  && [ "$(tail -n +2 "$TMP/s/results.csv" | cut -d, -f7 | tr '\n' ' ')" = "SIFT MDv " ] \
  && grep -q "random_seed = 7" "$TMP/s/config.toml" && pass "--measures and --seed" || fail "--measures/--seed"
# --dump-config is valid TOML that --config reads back.
$BIN/mdreg-eval --dump-config >"$TMP/d.toml" && $BIN/mdreg-eval --config "$TMP/d.toml" --dump-config >"$TMP/d2.toml" \
  && cmp -s "$TMP/d.toml" "$TMP/d2.toml" && pass "--dump-config round trip" || fail "--dump-config"
# Errors: clear, non-zero.
expect_error "missing catalogue" "$TMP/none.h5: no such catalogue" $BIN/mdreg-eval --catalogue "$TMP/none.h5" --out "$TMP/x"
echo "garbage" >"$TMP/bad.h5"
expect_error "unreadable catalogue" "$TMP/bad.h5: not an HDF5 file" $BIN/mdreg-eval --catalogue "$TMP/bad.h5" --out "$TMP/x"
printf '[ransac2d]\nthreshold_px = -1\n' >"$TMP/bad.toml"
expect_error "bad configuration" "$TMP/bad.toml" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --config "$TMP/bad.toml"
expect_error "unknown key" "unknown configuration key" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --set ransac2d.nope=1
expect_error "no such rotation" "no samples" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --rotations 99
# View samples (6-DoF) are scored: a pose and the metrics of eval/METRICS.md; --kind selects.
# A copy of a version-3 catalogue in another directory is its index and parts directory.
mkdir -p "$TMP/vc" && cp -r "$CAT" "$(dirname "$CAT")"/*.parts "$TMP/vc/"
$BIN/mdreg-dataset view --catalogue "$TMP/vc/c.h5" --yaw 10 --quiet >/dev/null 2>&1 || fail "view"
$BIN/mdreg-eval --catalogue "$TMP/vc/c.h5" --out "$TMP/v" --measures SIFT,FPFH --quiet >"$TMP/vlog" 2>&1 \
  && [ "$(tail -n +2 "$TMP/v/results.csv" | wc -l)" = 8 ] \
  && [ "$(awk -F, '$19 == "view" && $16 == "ok" && $23 != "" && $9 == ""' "$TMP/v/results.csv" | wc -l)" = 2 ] \
  && [ "$(awk -F, '$19 == "rotation" && $16 == "ok" && $23 != "" && $9 != ""' "$TMP/v/results.csv" | wc -l)" = 6 ] \
  && grep -q "^view" "$TMP/vlog" && ! grep -q "pcl::" "$TMP/vlog" \
  && pass "view samples scored with rre_deg, rotation samples keep the angle headline" \
  || fail "view samples: $(cat "$TMP/vlog"; head -3 "$TMP/v/results.csv")"
$BIN/mdreg-eval --catalogue "$TMP/vc/c.h5" --out "$TMP/vr" --measures SIFT --kind rotation --quiet >/dev/null 2>&1 \
  && [ "$(tail -n +2 "$TMP/vr/results.csv" | wc -l)" = 3 ] && pass "--kind rotation" || fail "--kind rotation"
expect_error "bad --kind" "--kind" $BIN/mdreg-eval --catalogue "$TMP/vc/c.h5" --out "$TMP/x" --kind views
# Strict parsing: nothing skipped, wrapped, rounded or ignored.
expect_error "one unmatched rotation" "no samples with rotation 99" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --rotations 15,99
expect_error "a rotation twice" "is given twice" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --rotations 15,15
expect_error "integer out of range" "expected an integer in" \
  $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --set ransac2d.max_iterations=4294967297
printf '[ransac2d]\nmax_iterations = 4294967297\n' >"$TMP/wrap.toml"
expect_error "integer out of range in a file" "$TMP/wrap.toml: config ransac2d.max_iterations: expected an integer" \
  $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --config "$TMP/wrap.toml"
expect_error "not a number" "is not a finite number" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --set ransac2d.threshold_px=0.1x
expect_error "NaN" "is not a finite number" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --set ransac2d.threshold_px=nan
expect_error "seed beyond 63 bits" "run.random_seed must be in 0..9223372036854775807" \
  $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --seed 9223372036854775808
$BIN/mdreg-eval --seed 9223372036854775807 --dump-config >"$TMP/seed.toml" 2>&1 && grep -q "random_seed = 9223372036854775807$" "$TMP/seed.toml" \
  && $BIN/mdreg-eval --config "$TMP/seed.toml" --dump-config | grep -q "random_seed = 9223372036854775807$" \
  && pass "a 63-bit seed is exact" || fail "seed precision: $(grep random_seed "$TMP/seed.toml")"
expect_error "threads bounded" "--threads must be in 1..256" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --threads 1073741823
expect_error "config is a directory" "not a configuration file" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --config "$TMP"
expect_error "config is a device" "not a configuration file" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --config /dev/zero
python3 -c "print('{\"run\":' * 100000 + '1' + '}' * 100000)" >"$TMP/deep.json"
expect_error "deeply nested JSON" "JSON nested deeper than" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --config "$TMP/deep.json"
head -c 2000000 /dev/zero | tr '\0' ' ' >"$TMP/big.toml"
expect_error "a huge config" "larger than the" $BIN/mdreg-eval --catalogue "$CAT" --out "$TMP/x" --config "$TMP/big.toml"
cli_test_finish "eval CLI"
