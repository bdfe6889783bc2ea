#!/usr/bin/env bash
# Quiet means quiet (issue 15, part 5): a held-out-like run of mdreg-eval --quiet on a far (3-5 m)
# synthetic room, whose noisy normals make PCL's SHOT warn per keypoint and whose ICP is the slow
# kind, prints the start line and the progress line on stderr and the summary table on stdout,
# nothing else; what PCL would have printed is counted in the results instead.
set -u
. "$(dirname "$0")/../common/cli_test.sh"
cli_test_init eval-quiet
DS=$BIN/mdreg-dataset
$DS synth --out "$TMP/far" --seed 2 --depth-range 3:5 2>/dev/null || fail "synth far"
$DS ingest --catalogue "$TMP/far.h5" --scene room --a "$TMP/far/A.pcd" --b "$TMP/far/B.pcd" \
  --meta "$TMP/far/meta.json" 2>/dev/null || fail "ingest far"
$DS rotate --catalogue "$TMP/far.h5" --rotations -30,0,45 --quiet 2>/dev/null || fail "rotate far"
# The rotation samples: the pair's own sample (kind pair) would add a second table block.
$BIN/mdreg-eval --catalogue "$TMP/far.h5" --out "$TMP/r" --threads 2 --quiet --kind rotation >"$TMP/out" 2>"$TMP/err" \
  && pass "mdreg-eval --quiet runs" || fail "mdreg-eval --quiet: $(tail -3 "$TMP/err")"
python3 - "$TMP/out" "$TMP/err" "$TMP/r/results.csv" <<'PY' && pass "only the start line, the progress line and the summary" \
  || fail "quiet run printed more: $(head -c 600 "$TMP/err")"
import csv, re, sys
# stdout: the summary table (a header, a row per measure), then one per metrics protocol (its
# name, a header, a row per measure; imc and 3dmatch, averaged per scene, a row per measure of
# the one scene first), and where the results are.
out = [line for line in open(sys.argv[1]).read().splitlines() if line.strip()]
err = [r for r in re.split(r"[\r\n]", open(sys.argv[2]).read()) if r.strip()]
ok = len(out) == 1 + 12 + 3 * (2 + 12) + 2 * (2 + 2 * 12) + 1 and out[0].split()[:3] == ["kind", "gt", "measure"]
per_scene = "; each scene, then the mean over scenes"
ok &= [line for line in out if line.startswith("protocol ")] == [
    "protocol mdreg (eval/METRICS.md)", "protocol auc (eval/METRICS.md)",
    f"protocol imc (eval/METRICS.md{per_scene})",
    f"protocol 3dmatch (eval/METRICS.md{per_scene}; every column in summary.csv)",
    "protocol hpatches (eval/METRICS.md)"]
rows_out = [line for line in out[1:-1] if not line.startswith(("protocol ", "kind ", "scene "))]
ok &= len(rows_out) == 8 * 12
ok &= all(line.split()[0] == "rotation" or line.split()[:2] in (["room", "rotation"], ["(all)", "rotation"])
          for line in rows_out)
ok &= out[-1].startswith("results: ")
ok &= bool(err) and re.match(r"mdreg-eval: 3 sample\(s\), 2 thread\(s\); configuration goes to ", err[0]) is not None
progress = re.compile(r"\[\s*\d+/3\] room/rot_[-+]\d{3}\.\d\d +\d+\.\d+ samples/s, ETA \d+ s\s*$")
ok &= len(err) > 1 and all(progress.match(r) for r in err[1:])
rows = list(csv.DictReader(open(sys.argv[3])))
ok &= len(rows) == 3 * 12
sys.exit(0 if ok else 1)
PY
# Not quiet (issue 27): OpenCV's and PCL's own lines never reach stdout (OpenCV writes its INFO
# lines, e.g. the TBB parallel backend's, there), and PCL's per-keypoint SHOT warnings are counted
# in the results, not printed on stderr either.
$BIN/mdreg-eval --catalogue "$TMP/far.h5" --out "$TMP/r2" --threads 2 --rotations 0 --measures SIFT,ORB,SHOT352 \
  >"$TMP/out2" 2>"$TMP/err2" && pass "mdreg-eval at the default verbosity runs" || fail "default run: $(tail -3 "$TMP/err2")"
lib='^\[ *(INFO|WARN|ERROR|DEBUG|VERBOSE)|^\[pcl::|core\(parallel\)|OpenCL'
! grep -Eq "$lib" "$TMP/out2" && pass "no library log line on stdout" \
  || fail "library lines on stdout: $(grep -E "$lib" "$TMP/out2" | head -3)"
! grep -q "reference frame" "$TMP/err2" && pass "no per-keypoint PCL warning on stderr" \
  || fail "PCL warned per keypoint: $(grep -c "reference frame" "$TMP/err2") lines"
"${MDREG_PYTHON:-python3}" - "$TMP/r2" <<'PY' && pass "SHOT's keypoints without a descriptor are counted" || fail "not counted"
import json, sys
import h5py
with h5py.File(sys.argv[1] + "/results.h5", "r") as f:
    rows = f["rows"]
    found = [json.loads(d).get("keypoints_without_descriptor") for m, d in zip(rows["measure"][()], rows["details_json"][()])
             if (m.decode() if isinstance(m, bytes) else m) == "SHOT352"]
sys.exit(0 if found and all(isinstance(n, int) for n in found) else 1)
PY
cli_test_finish eval-quiet
