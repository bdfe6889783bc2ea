"""Pair samples (a real sequence's B as captured, 6-DoF) in the harness (issue 22, item 4):
catalogue listing, the worker's scoring, mdreg's rows, the report and the command line."""

import csv
import json
import math
import os

import h5py
import numpy as np
import pytest

from bench_helpers import add_pair_scene, peer_result, ry, write_catalogue
from peers_lib import catalogue as cat
from peers_lib import cli, report
from peers_lib.mdreg_results import read_results
from peers_lib import worker

SCENE = "tum-fr1rpy_00000_00001"


def _T(yaw_deg, t):
    T = np.eye(4)
    T[:3, :3] = ry(yaw_deg)
    T[:3, 3] = t
    return T


T_GT = _T(4.0, (0.01, 0.0, -0.002))


@pytest.fixture
def catalogue(tmp_path):
    path = write_catalogue(str(tmp_path / "c.h5"), {"milk": ("exact", 0.0, [0.0, 5.0])}, schema_version=2)
    with h5py.File(path, "a") as f:
        for s in f["scenes/milk/samples"].values():
            s.attrs["kind"] = "rotation"
    return add_pair_scene(path, SCENE, T_GT, rotations=[10.0])


def test_lists_pair_samples_of_an_imported_sequence_as_six_dof(catalogue):
    pairs = cat.list_samples(catalogue, kinds=["pair"])
    assert [r.sample_id for r in pairs] == [f"{SCENE}/pair"]
    p = pairs[0]
    assert p.kind == "pair" and p.gt == "mocap" and cat.is_six_dof(p.kind)
    assert p.view_angle_deg == pytest.approx(4.0)  # geodesic angle of T_sample_from_a
    assert math.isnan(p.overlap) and p.pose == () and math.isnan(p.reference_angle_deg)
    # the default is still the in-plane samples only, and the moving scene's rotated B is not one
    assert [r.sample_id for r in cat.list_samples(catalogue)] == ["milk/rot_+000.00", "milk/rot_+005.00"]
    assert [cat.is_six_dof(k) for k in cat.KINDS] == [k != "rotation" for k in cat.KINDS]
    assert cat.load_sample(catalogue, p).T_sample_from_a == pytest.approx(T_GT)


def test_a_moving_scenes_rotation_sample_reads_as_pair_rotation(catalogue):
    refs = cat.list_samples(catalogue, kinds=cat.KINDS)
    kinds = {r.sample_id: r.kind for r in refs}
    assert kinds[f"{SCENE}/rot_+010.00"] == "pair_rotation"  # as mdreg's C++ and Python readers
    assert kinds["milk/rot_+005.00"] == "rotation"
    # a rotated B is selected by its rotation, whether in-plane or not; a pair is not filtered by it
    picked = cat.list_samples(catalogue, rotations=[10.0, 5.0], kinds=cat.KINDS)
    assert [r.sample_id for r in picked] == ["milk/rot_+005.00", f"{SCENE}/pair", f"{SCENE}/rot_+010.00"]
    assert cat.list_samples(catalogue, rotations=[0.0], kinds=["pair_rotation"]) == []
    with h5py.File(catalogue, "a") as f:
        del f["scenes/milk"].attrs["static"]
    with pytest.raises(cat.CatalogueError, match="/scenes/milk lacks attribute static"):
        cat.list_samples(catalogue)


def test_the_worker_scores_a_pair_sample_in_se3(catalogue):
    ref = cat.list_samples(catalogue, kinds=["pair"])[0]
    result = peer_result(T_GT, computed_rotation_deg=0.3)  # an in-plane reading must not be what is scored
    r = worker.make_sample_row(ref, "o3d-FPFH-RANSAC+ICP", 1, result, 1, {"rre_deg": 0.0, "rte_m": 0.02})
    assert r["sample_kind"] == "pair" and r["status"] == "ok"
    assert r["rre_deg"] == 0.0 and r["rte_m"] == 0.02
    assert r["view_angle_deg"] == pytest.approx(4.0) and math.isnan(r["error_deg"])
    assert report.is_six_dof(r)
    rot = cat.list_samples(catalogue)[1]
    r = worker.make_sample_row(rot, "cv-SIFT-RANSAC", 1, dict(result, computed_rotation_deg=5.25), 1)
    assert r["sample_kind"] == "rotation" and r["error_deg"] == pytest.approx(0.25) and "rre_deg" not in r


MDREG_COLUMNS = (
    "scene,sample,gt,rotation_deg,reference_angle_deg,measure_id,measure,computed_rotation_deg,"
    "error_deg,abs_error_deg,seconds,status,reason,kind,overlap,view_angle_deg,rre_deg,rte_m,rmse_m,ir_gt"
).split(",")


def _mdreg_csv(path, refs, rre, status="ok"):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=MDREG_COLUMNS)
        w.writeheader()
        for ref in refs:
            w.writerow(
                {
                    "scene": ref.scene,
                    "sample": ref.sample,
                    "gt": ref.gt,
                    "measure_id": 11,
                    "measure": "MDv+",
                    "seconds": 0.5,
                    "status": status,
                    "reason": "" if status == "ok" else "too few inliers",
                    "kind": ref.kind,
                    "view_angle_deg": f"{ref.view_angle_deg:.6f}",
                    "rre_deg": rre,
                    "rte_m": 0.004,
                    "rmse_m": 0.01,
                    "ir_gt": 0.2,
                }
            )
    return str(path)


def test_mdreg_pair_rows_come_from_the_metric_columns(tmp_path, catalogue):
    refs = cat.list_samples(catalogue, kinds=["pair"])
    rows, missing, _ = read_results(_mdreg_csv(tmp_path / "results.csv", refs, 0.36), refs, 1)
    assert missing == [] and len(rows) == 1
    r = rows[0]
    assert r["sample_kind"] == "pair" and r["method"] == "mdreg-MDv+"
    assert (r["rre_deg"], r["rte_m"]) == (0.36, 0.004) and math.isnan(r["overlap"])


def test_pair_report_is_a_six_dof_table_without_an_overlap_table(tmp_path, catalogue):
    refs = cat.list_samples(catalogue, kinds=["pair"])
    rows, _, _ = read_results(_mdreg_csv(tmp_path / "results.csv", refs, 0.36), refs, 1)
    ss = report.view_summarise(rows, 1, [1])
    md = report.view_markdown(ss, [1], kind="pair")
    assert "#### pair samples (6-DoF), mocap ground truth" in md
    assert "| **mdreg-MDv+** | 1 | 0 | 0.200 |" in md  # n, failures, mean best-K IR
    assert "| **mdreg-MDv+** | 0.360 | 0.360 | 0.360 | 4.0 |" in md  # the mdreg protocol, RTE in mm
    assert report.binned_markdown(rows, 1, "overlap", report.OVERLAP_BINS, "overlap") == ""
    by_angle = report.binned_markdown(rows, 1, "view_angle_deg", report.ANGLE_BINS_DEG, "angle", kind="pair")
    assert "#### pair samples, mocap ground truth" in by_angle and "[0, 5) (n=1)" in by_angle


def test_kinds_pair_without_a_catalogue_is_refused_before_anything_is_built(tmp_path, capsys):
    out = tmp_path / "out"
    for argv in (["--kinds", "pair"], ["--kinds", "view,pair", "--reuse"]):
        with pytest.raises(SystemExit) as e:
            cli.main(argv + ["--out", str(out), "--data", str(tmp_path / "no-data")])
        assert "needs --catalogue" in str(e.value) and "import-tum" in str(e.value)
    assert not out.exists()


def test_kinds_pair_runs_peers_and_mdreg_on_the_pair_samples(tmp_path, catalogue, monkeypatch):
    """The command line end to end on a given catalogue, with the peers' pass and mdreg-eval's
    results stood in for (OpenCV and Open3D are not in the test venv)."""
    refs = cat.list_samples(catalogue, kinds=["pair"])
    calls = []

    def fake_worker(path, threads, out_path, scenes, rotations, methods, seed, kinds=("rotation",)):
        calls.append((scenes, rotations, tuple(kinds)))
        result = peer_result(T_GT)
        scores = {"rre_deg": 0.0, "rte_m": 0.0, "rmse_m": 0.0}  # as mdreg scores an exact estimate
        rows = [worker.make_sample_row(r, "cv-SIFT-PnP-MAGSAC", threads, result, 1, scores) for r in refs]
        return {}, json.loads(json.dumps(rows)), {"wall_seconds": 1.0}

    monkeypatch.setattr(cli, "run_worker", fake_worker)
    given = _mdreg_csv(tmp_path / "results.csv", refs, 0.36)
    out = tmp_path / "out"
    argv = ["--kinds", "pair", "--catalogue", catalogue, "--out", str(out), "--threads", "1", "--mdreg-results", given]
    assert cli.main(argv) == 0
    assert calls == [([SCENE], None, ("pair",))]
    md = (out / "summary.md").read_text()
    assert "#### pair samples (6-DoF), mocap ground truth" in md
    assert "| cv-SIFT-PnP-MAGSAC | 0.000 |" in md and "| **mdreg-MDv+** | 0.360 |" in md
    assert "by overlap" not in md and "view samples" not in md
    assert os.path.exists(out / "pair_summary.csv") and os.path.exists(out / "error_vs_pair.png")
    assert cli.eval_kind_args(["pair"]) == ["--kind=pair"] and cli.eval_kind_args(["rotation", "view"]) == []
