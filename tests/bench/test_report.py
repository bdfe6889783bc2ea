import csv
import math

import pytest

from peers_lib import report
from peers_lib.timing import Lap
from peers_lib.worker import make_row, select_methods
from peers_lib.catalogue import SampleRef


def _row(scene, rot, method, threads, abs_err, seconds, gt="exact", status="ok", angle=None):
    return {
        "scene": scene,
        "sample": f"rot_{rot:+07.2f}",
        "gt": gt,
        "rotation_deg": rot,
        "reference_angle_deg": rot,
        "method": method,
        "family": "mdreg" if method.startswith("mdreg-") else "opencv",
        "threads": threads,
        "status": status,
        "reason": "",
        "computed_rotation_deg": rot + abs_err if angle is None else angle,
        "error_deg": abs_err,
        "abs_error_deg": abs_err if status == "ok" else math.nan,
        "seconds": seconds,
        "cpu_seconds": seconds,
        "details": {},
    }


def test_error_stats():
    s = report.error_stats([float(x) for x in range(1, 11)] + [math.nan])
    assert s == {"mean": 5.5, "median": 5.5, "p90": pytest.approx(9.1), "max": 10.0}
    assert math.isnan(report.error_stats([])["mean"])


def test_summary_errors_from_the_error_run_times_from_each_and_ratios():
    rows = []
    for i, rot in enumerate((0.0, 5.0, 10.0)):
        rows.append(_row("s", rot, "cv-SIFT-RANSAC", 1, 0.1 * (i + 1), 1.0))
        rows.append(_row("s", rot, "cv-SIFT-RANSAC", 2, 9.0, 0.5))  # 2-thread errors are ignored
        rows.append(_row("s", rot, "mdreg-MDv+", 1, 0.02, 0.1))
        rows.append(_row("s", rot, "mdreg-MDv+", 2, 0.02, 0.1))
    rows.append(_row("s", 15.0, "cv-SIFT-RANSAC", 1, math.nan, 1.0, status="failed"))
    rows.append(_row("s", 15.0, "cv-SIFT-RANSAC", 2, math.nan, 0.5, status="failed"))
    rows.append(_row("p", 0.0, "cv-SIFT-RANSAC", 1, 0.7, 1.0, gt="estimated"))
    pipeline = {
        1: {f"s/rot_{r:+07.2f}": 2.0 for r in (0.0, 5.0, 10.0, 15.0)},
        2: {f"s/rot_{r:+07.2f}": 1.5 for r in (0.0, 5.0, 10.0, 15.0)},
    }
    ss = report.summarise(rows, 1, [1, 2], pipeline)
    by = {(s["gt"], s["method"]): s for s in ss}
    sift = by[("exact", "cv-SIFT-RANSAC")]
    assert sift["samples"] == 4 and sift["failures"] == 1 and sift["gross"] == 0
    assert sift["mean"] == pytest.approx(0.2) and sift["max"] == pytest.approx(0.3)
    assert sift["median_seconds_1"] == 1.0 and sift["median_seconds_2"] == 0.5
    assert sift["ratio_mean_error"] == pytest.approx(0.1)  # 0.02 / 0.2
    assert sift["ratio_seconds_1"] == pytest.approx(2.0)  # 2.0 / 1.0
    assert sift["ratio_seconds_2"] == pytest.approx(3.0)  # 1.5 / 0.5
    assert math.isnan(by[("exact", "mdreg-MDv+")]["ratio_mean_error"])  # no ratio with itself
    # the kinds are never pooled, and no MDv+ among the estimated rows: no ratio
    est = by[("estimated", "cv-SIFT-RANSAC")]
    assert est["samples"] == 1 and math.isnan(est["ratio_mean_error"])
    assert by[("exact", report.PIPELINE)]["median_seconds_1"] == 2.0


def test_thread_difference_shows_non_reproducible_methods():
    rows = [
        _row("s", 0.0, "o3d-FPFH-RANSAC", 1, 0.1, 1.0, angle=0.1),
        _row("s", 0.0, "o3d-FPFH-RANSAC", 2, 0.4, 1.0, angle=-0.3),
    ]
    ss = report.summarise(rows, 1, [1, 2])
    assert ss[0]["thread_max_diff_deg"] == pytest.approx(0.4)


def test_tables_csv_and_order(tmp_path):
    rows = [
        _row("s", 0.0, m, 1, 0.1, 1.0)
        for m in ("mdreg-MDv+", "o3d-FPFH-RANSAC", "cv-ORB-RANSAC", "cv-SIFT-MAGSAC", "mdreg-SIFT")
    ]
    ss = report.summarise(rows, 1, [1])
    assert [s["method"] for s in ss] == [
        "cv-SIFT-MAGSAC",
        "cv-ORB-RANSAC",
        "o3d-FPFH-RANSAC",
        "mdreg-SIFT",
        "mdreg-MDv+",
    ]
    md = report.markdown_tables(ss, [1], "note")
    assert "| **mdreg-MDv+** | 1 | 0 | 0 | 0.100 |" in md and "note" in md
    report.write_rows_csv(str(tmp_path / "r.csv"), rows)
    with open(tmp_path / "r.csv") as f:
        back = list(csv.DictReader(f))
    assert len(back) == 5 and float(back[0]["abs_error_deg"]) == pytest.approx(0.1)


def test_worker_row_uses_the_one_error_definition_and_amortises_the_model():
    ref = SampleRef("s", "rot_+000.00", "exact", 0.0, 0.0)
    result = {
        "status": "ok",
        "reason": "",
        "computed_rotation_deg": 359.9,
        "time": Lap(1.0, 0.8),
        "model_time": Lap(13.0, 6.5),
        "details": {},
    }
    r = make_row(ref, "cv-SIFT-RANSAC", 1, result, scene_samples=13)
    assert r["error_deg"] == pytest.approx(-0.1) and r["abs_error_deg"] == pytest.approx(0.1)
    assert r["seconds"] == pytest.approx(2.0) and r["cpu_seconds"] == pytest.approx(1.3)
    failed = make_row(
        ref, "o3d-FPFH-RANSAC", 1, dict(result, status="failed", reason="none", computed_rotation_deg=math.nan), 13
    )
    assert failed["status"] == "failed" and failed["reason"] == "none" and failed["family"] == "open3d"


def test_method_selection_by_name_or_prefix():
    known = ["cv-SIFT-RANSAC", "cv-SIFT-MAGSAC", "cv-ORB-RANSAC", "o3d-FPFH-RANSAC"]
    assert select_methods(known, None) == known
    assert select_methods(known, ["cv-SIFT", "o3d"]) == ["cv-SIFT-RANSAC", "cv-SIFT-MAGSAC", "o3d-FPFH-RANSAC"]
    with pytest.raises(ValueError, match="unknown"):
        select_methods(known, ["SURF"])


def test_gross_errors_are_counted_apart_from_failures():
    rows = [_row("s", 0.0, "o3d-FPFH-RANSAC", 1, e, 1.0) for e in (0.1, 5.5, 167.0)]
    rows.append(_row("s", 5.0, "o3d-FPFH-RANSAC", 1, math.nan, 1.0, status="failed"))
    s = report.summarise(rows, 1, [1])[0]
    assert s["gross"] == 2 and s["failures"] == 1 and s["max"] == 167.0
