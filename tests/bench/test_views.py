"""View samples (6-DoF) in the harness: catalogue listing, lifting, mdreg's rows, peer rows, report."""

import csv
import math
import re

import numpy as np
import pytest

from bench_helpers import add_view_samples, peer_result, ry, view_name, write_catalogue
from peers_lib import catalogue as cat
from peers_lib import report
from peers_lib.mdreg_results import ResultsError, read_results
from peers_lib.worker import make_view_row

VIEW = view_name(30, 0, 0, 0, 0, 0.2)


@pytest.fixture
def catalogue(tmp_path):
    path = write_catalogue(str(tmp_path / "c.h5"), {"milk": ("exact", 0.0, [0.0, 5.0])})
    return add_view_samples(path, "milk", [(30.0, 0.2), (-10.0, 0.0)], overlap=0.8)


def test_lists_view_samples_by_kind_with_overlap_angle_and_pose(catalogue):
    assert [r.sample for r in cat.list_samples(catalogue)] == ["rot_+000.00", "rot_+005.00"]
    views = cat.list_samples(catalogue, kinds=["view"])
    assert [r.sample for r in views] == [VIEW, view_name(-10, 0, 0, 0, 0, 0)]  # by name
    v = views[0]
    assert v.kind == "view" and v.gt == "exact" and v.overlap == pytest.approx(0.8)
    assert v.view_angle_deg == pytest.approx(30.0)  # geodesic angle of Ry(30)
    assert v.pose == (30.0, 0.0, 0.0, 0.0, 0.0, 0.2)
    both = cat.list_samples(catalogue, rotations=[5.0], kinds=("rotation", "view"))
    assert [r.kind for r in both] == ["rotation", "view", "view"]  # rotations filter rotations only
    with pytest.raises(cat.CatalogueError, match="unknown sample kind"):
        cat.list_samples(catalogue, kinds=["homography"])


def test_a_view_sample_without_overlap_is_refused(catalogue):
    import h5py

    with h5py.File(catalogue, "a") as f:
        del f[f"scenes/milk/samples/{VIEW}"].attrs["overlap"]
    with pytest.raises(cat.CatalogueError, match=re.escape(f"{VIEW} lacks attribute overlap")):
        cat.list_samples(catalogue, kinds=["view"])


def test_lift_back_projects_keypoints_with_the_depth_of_their_nearest_pixel():
    K = np.array([[500.0, 0, 2.0], [0, 400.0, 1.0], [0, 0, 1]])
    xyz = np.full((3, 5, 3), np.nan, np.float32)
    xyz[1, 3] = (0.0, 0.0, 2.0)  # only its z is used
    p = cat.lift([[3.2, 0.9], [0.0, 0.0]], xyz, K)
    assert p[0] == pytest.approx([(3.2 - 2.0) * 2.0 / 500.0, (0.9 - 1.0) * 2.0 / 400.0, 2.0])
    assert np.all(np.isnan(p[1]))  # no depth there


COLUMNS = [
    "scene",
    "sample",
    "gt",
    "rotation_deg",
    "reference_angle_deg",
    "measure_id",
    "measure",
    "computed_rotation_deg",
    "error_deg",
    "abs_error_deg",
    "seconds",
    "status",
    "reason",
]
POSE = ["rre_deg", "rte_m", "rmse_m", "ir_gt", "kind", "overlap", "view_angle_deg"]


def _write(path, rows, columns):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    return str(path)


def _mdreg_row(ref, measure, rre, rte, rmse, status="ok", overlap=None, kind=None):
    view = ref.kind == "view"
    return {
        "scene": ref.scene,
        "sample": ref.sample,
        "gt": ref.gt,
        "rotation_deg": "" if view else ref.rotation_deg,
        "reference_angle_deg": "" if view else repr(ref.reference_angle_deg),
        "measure_id": 11,
        "measure": measure,
        "computed_rotation_deg": "" if view else ref.reference_angle_deg,
        "error_deg": "" if view else 0.0,
        "abs_error_deg": "" if view else 0.0,
        "seconds": 0.5,
        "status": status,
        "reason": "" if status == "ok" else "too few inliers",
        "rre_deg": rre,
        "rte_m": rte,
        "rmse_m": rmse,
        "ir_gt": 0.4,
        "kind": kind or ref.kind,
        "overlap": ref.overlap if overlap is None else overlap,
        "view_angle_deg": ref.view_angle_deg,
    }


def test_mdreg_view_rows_come_from_the_metric_columns(tmp_path, catalogue):
    samples = cat.list_samples(catalogue, kinds=("rotation", "view"))
    by_name = {r.sample: r for r in samples}
    rot0, v30, v_m10 = by_name["rot_+000.00"], by_name[VIEW], by_name[view_name(-10, 0, 0, 0, 0, 0)]
    path = _write(
        tmp_path / "results.csv",
        [
            _mdreg_row(rot0, "MDv+", "", "", ""),
            _mdreg_row(v30, "MDv+", 0.05, 0.003, 0.004),
            _mdreg_row(v_m10, "MDv+", "", "", "", status="failed"),
        ],
        COLUMNS + POSE,
    )
    rows, missing, _ = read_results(path, samples, threads=1)
    by = {r["sample"]: r for r in rows}
    assert missing == ["milk/rot_+005.00"]
    v = by[VIEW]
    assert v["sample_kind"] == "view" and v["status"] == "ok" and v["method"] == "mdreg-MDv+"
    assert (v["rre_deg"], v["rte_m"], v["rmse_m"], v["ir_gt"]) == (0.05, 0.003, 0.004, 0.4)
    assert v["view_angle_deg"] == pytest.approx(30.0) and v["overlap"] == pytest.approx(0.8)
    f = by[v_m10.sample]
    assert f["status"] == "failed" and f["reason"] == "too few inliers" and math.isnan(f["rre_deg"])
    assert by["rot_+000.00"]["sample_kind"] == "rotation" and by["rot_+000.00"]["error_deg"] == 0.0


def test_mdreg_results_without_the_metric_columns_leave_view_rows_out_and_say_so(tmp_path, catalogue):
    samples = cat.list_samples(catalogue, kinds=("rotation", "view"))
    path = _write(tmp_path / "results.csv", [_mdreg_row(s, "SIFT", "", "", "") for s in samples], COLUMNS)
    notes = []
    rows, missing, _ = read_results(path, samples, threads=1, notes=notes)
    assert [r["sample_kind"] for r in rows] == ["rotation", "rotation"] and missing == []
    assert len(notes) == 1 and "no column(s) rre_deg, rte_m, rmse_m" in notes[0]
    assert "2 6-DoF sample(s) are left out" in notes[0]


def test_mdreg_view_rows_must_agree_with_the_catalogue(tmp_path, catalogue):
    samples = cat.list_samples(catalogue, kinds=("view",))
    bad_overlap = _write(
        tmp_path / "a.csv", [_mdreg_row(samples[0], "MDv+", 0.1, 0.0, 0.0, overlap=0.5)], COLUMNS + POSE
    )
    with pytest.raises(ResultsError, match="overlap 0.5, catalogue says 0.8"):
        read_results(bad_overlap, samples, threads=1)
    bad_kind = _write(
        tmp_path / "b.csv", [_mdreg_row(samples[0], "MDv+", 0.1, 0.0, 0.0, kind="rotation")], COLUMNS + POSE
    )
    with pytest.raises(ResultsError, match="kind 'rotation', catalogue says 'view'"):
        read_results(bad_kind, samples, threads=1)
    wrong_angle = _mdreg_row(samples[0], "MDv+", 0.1, 0.0, 0.0)
    wrong_angle["view_angle_deg"] = 29.9
    bad_angle = _write(tmp_path / "d.csv", [wrong_angle], COLUMNS + POSE)
    with pytest.raises(ResultsError, match="view_angle_deg 29.9, the catalogue's"):
        read_results(bad_angle, samples, threads=1)
    bad_rre = _write(tmp_path / "c.csv", [_mdreg_row(samples[0], "MDv+", -1.0, 0.0, 0.0)], COLUMNS + POSE)
    with pytest.raises(ResultsError, match="out of range"):
        read_results(bad_rre, samples, threads=1)


def _T(yaw, tz):
    T = np.eye(4)
    T[:3, :3] = ry(yaw)
    T[2, 3] = tz
    return T


def test_peer_view_row_carries_its_scores_and_keeps_a_failure_a_failure(catalogue):
    """make_view_row takes the errors mdreg scored (test_scoring.py scores real estimates) and the
    sample's identity from the catalogue; a failure keeps its reason."""
    ref = cat.list_samples(catalogue, kinds=["view"])[0]
    assert ref.sample == VIEW
    result = peer_result(_T(30.0, 0.2))
    scores = {"rre_deg": 0.0, "rte_m": 0.01, "rmse_m": 0.01, "ir_gt": 0.25, "bestk_fraction_px": [0.1, 0.25, 0.3, 0.4]}
    r = make_view_row(ref, "cv-SIFT-PnP-MAGSAC", 1, result, 4, scores)
    assert r["sample_kind"] == "view" and r["status"] == "ok" and r["modality"] == "2d"
    assert (r["rte_m"], r["ir_gt"], r["bestk_fraction_px"]) == (0.01, 0.25, [0.1, 0.25, 0.3, 0.4])
    assert r["seconds"] == pytest.approx(2.0) and r["view_angle_deg"] == pytest.approx(30.0)
    assert r["pose"]["yaw_deg"] == 30.0 and r["pose"]["tz_m"] == 0.2
    failed = make_view_row(
        ref,
        "o3d-FPFH-RANSAC",
        1,
        dict(result, status="failed", T=None, reason="RANSAC found no model"),
        4,
        {"rre_deg": math.nan, "ir_gt": 0.5},
    )
    assert failed["status"] == "failed" and failed["reason"] == "RANSAC found no model"
    assert math.isnan(failed["rre_deg"]) and failed["ir_gt"] == 0.5  # its matches keep their ratio
    assert failed["family"] == "open3d" and failed["modality"] == "3d"
    # an "ok" without a finite estimate is a failure, never a made-up motion
    nan_T = make_view_row(ref, "cv-SIFT-PnP-MAGSAC", 1, dict(result, T=np.full((4, 4), np.nan)), 4, {})
    assert nan_T["status"] == "failed" and nan_T["reason"] == "no finite 4x4 estimate"


def _vrow(method, rre, rte, angle, overlap, status="ok", threads=1, seconds=1.0):
    return {
        "sample_kind": "view",
        "scene": "s",
        "sample": f"v{angle}-{overlap}",
        "gt": "exact",
        "method": method,
        "family": "mdreg" if method.startswith("mdreg-") else "opencv",
        "threads": threads,
        "status": status,
        "reason": "" if status == "ok" else "no model",
        "rre_deg": rre,
        "rte_m": rte,
        "rmse_m": rte,
        "ir_gt": 0.5,
        "seconds": seconds,
        "view_angle_deg": angle,
        "overlap": overlap,
    }


def test_view_summary_tables_and_bins():
    rows = [
        _vrow("cv-SIFT-PnP-MAGSAC", 0.5, 0.01, 2.0, 0.95),
        _vrow("cv-SIFT-PnP-MAGSAC", 2.0, 0.05, 20.0, 0.6),
        _vrow("cv-SIFT-PnP-MAGSAC", math.nan, math.nan, 40.0, 0.4, status="failed"),
        _vrow("cv-SIFT-PnP-MAGSAC", 9.0, 9.0, 40.0, 0.4, threads=2, seconds=0.5),  # timing only
        _vrow("mdreg-MDv+", 0.01, 0.001, 2.0, 0.95),
        _vrow("mdreg-MDv+", 0.02, 0.002, 20.0, 0.6),
        _vrow("mdreg-MDv+", 0.03, 0.003, 40.0, 0.4),
    ]
    rows.append(
        {"scene": "s", "sample": "rot_+000.00", "gt": "exact", "method": "cv-SIFT-RANSAC", "threads": 1, "status": "ok"}
    )  # a rotation row: not a view row
    ss = report.view_summarise(rows, 1, [1, 2], {1: {"s/v2.0-0.95": 3.0}})
    by = {s["method"]: s for s in ss}
    sift = by["cv-SIFT-PnP-MAGSAC"]
    assert sift["samples"] == 3 and sift["failures"] == 1 and sift["metrics_version"] == 2
    # every protocol's columns, as mdreg.metrics computes them over the 1-thread rows
    assert sift["mdreg.mean_rre_all_deg"] == pytest.approx(1.25) and sift["mdreg.rr_1deg_2cm"] == pytest.approx(1 / 3)
    assert sift["mdreg.mma_bestk_1px"] == 0.0  # 2D rows without best-K fractions: no accurate match
    assert {k.split(".")[0] for k in sift if "." in k} == {"mdreg", "auc", "imc", "3dmatch", "hpatches"}
    assert math.isnan(sift["3dmatch.rr"])  # no info_error_m2: empty, never a failure
    assert sift["median_seconds_1"] == 1.0 and sift["median_seconds_2"] == 0.5
    assert sift["failure_reasons"] == "no model (1)" and sift["mean_ir_gt"] == 0.5
    assert by["mdreg-MDv+"]["mdreg.rr_1deg_2cm"] == 1.0
    assert by[report.PIPELINE]["median_seconds_1"] == 3.0
    md = report.view_markdown(ss, [1, 2], "note")
    assert "| cv-SIFT-PnP-MAGSAC | 3 | 1 | 0.500 | 1.000 | 0.500 | no model (1) |" in md
    assert "| **mdreg-MDv+** | 3 | 0 |" in md and "note" in md
    assert "#### view samples, exact ground truth, protocol mdreg (eval/METRICS.md, metrics_version 2)" in md
    assert "| cv-SIFT-PnP-MAGSAC | 1.250 | 1.250 | 2.000 | 30.0 | 0.333 |" in md  # RTE in mm
    assert "protocol 3dmatch: FMR over tau2" in md and "protocol 3dmatch: 3DMatch (overlap >= 0.3)" in md
    assert "protocol 3dmatch: FMR over tau1 (IR at tau1 > 0.05)" in md
    by_angle = report.binned_markdown(rows, 1, "view_angle_deg", report.ANGLE_BINS_DEG, "angle")
    assert "[0, 5) (n=1)" in by_angle and "[35, 180] (n=1)" in by_angle and "[5, 15)" not in by_angle
    assert "| cv-SIFT-PnP-MAGSAC | 0.500 / 1.00 | 2.000 / 0.00 |  / 0.00 (1 fail) |" in by_angle
    by_overlap = report.binned_markdown(rows, 1, "overlap", report.OVERLAP_BINS, "overlap")
    assert "[0.9, 1] (n=1)" in by_overlap


def test_view_build_arguments_are_the_targets_grid_and_random_poses():
    from peers_lib import build

    args = build.view_args([-30, 0, 30], [-30, 0, 30], [-0.2, 0.0, 0.2], 5, 30.0, 0.2, 1)
    assert args == [
        "--yaw=-30,0,30",
        "--pitch=-30,0,30",
        "--tz=-0.2,0,0.2",
        "--random",
        "5",
        "--max-angle",
        "30",
        "--max-translation",
        "0.2",
        "--seed",
        "1",
    ]
    assert build.view_args(None, None, [0.1], 0, 30.0, 0.2, 1) == ["--tz=0.1"]
