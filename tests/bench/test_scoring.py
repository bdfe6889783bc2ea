"""The harness scores peers with mdreg's own code (mdreg.metrics.score_estimates, eval/METRICS.md):
on a real view sample built by mdreg-dataset from the shared Kinect data, the worker's rows of an
OpenCV-like and an Open3D-like estimate, with matches made here from the ground truth, get the
errors and ratios mdreg gives its own measures; a match without depth counts wrong."""

import math
import os
import subprocess

import numpy as np
import pytest

import mdreg
import mdreg.metrics as metrics
from bench_helpers import peer_result
from peers_lib import catalogue as cat
from peers_lib import report, worker

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
POSE = "10,-5,0,0,0,0.1"  # yaw, pitch, roll (deg), tx, ty, tz (m)


def _run(cmd):
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if p.returncode != 0:
        pytest.fail(f"{' '.join(map(str, cmd))} exited {p.returncode}:\n{p.stderr}")


@pytest.fixture(scope="module")
def view_catalogue(tmp_path_factory):
    """milk (B synthesised) with one view sample; fails (never skips) without the tools or data."""
    bin_dir = os.environ.get("MDREG_BIN") or os.path.join(REPO, "build", "bin")
    data = os.environ.get("MDREG_DATA") or os.path.join(REPO, "..", "shared", "data")
    ds = os.path.join(bin_dir, "mdreg-dataset")
    path = tmp_path_factory.mktemp("scoring") / "cat.h5"
    milk = os.path.join(data, "kinect", "milk_cartoon_all_small_clorox.pcd")
    _run([ds, "ingest", "--catalogue", path, "--scene", "milk", "--a", milk, "--synthesize-b", "kinect", "--seed", "1"])
    _run([ds, "view", "--catalogue", path, "--scene", "milk", "--pose", POSE, "--quiet"])
    return str(path)


@pytest.fixture(scope="module")
def sample(view_catalogue):
    (ref,) = cat.list_samples(view_catalogue, kinds=["view"])
    native = mdreg._core.NativeCatalogue(view_catalogue)
    scene = cat.load_scene(view_catalogue, "milk")
    return (
        ref,
        scene,
        cat.load_sample(view_catalogue, ref),
        native.load_scene("milk"),
        native.load_sample(ref.sample_id),
    )


def _project(T, p, K):
    q = p @ T[:3, :3].T + T[:3, 3]
    return np.stack([K[0, 0] * q[:, 0] / q[:, 2] + K[0, 2], K[1, 1] * q[:, 1] / q[:, 2] + K[1, 2]], axis=1)


def _opencv_like(scene, s, rng):
    """20 exact 2D matches (A's pixels with depth, projected by T_gt), 10 wrong ones, and 5 A pixels
    without depth: 35 best-K matches, as OpenCvPeer.run_view reports them (match_px)."""
    z = scene.xyz_a[..., 2]
    good = np.argwhere(z > 0)
    pick = good[rng.choice(len(good), 30, replace=False)]
    px_a = pick[:, ::-1].astype(np.float64)
    xyz = scene.xyz_a[pick[:, 0], pick[:, 1]].astype(np.float64)
    px_b = _project(s.T_sample_from_a, xyz, scene.K)
    px_b[20:] += 40.0  # 40 px off in u and v: wrong at every threshold
    holes = np.argwhere(~(z > 0))[:5][:, ::-1].astype(np.float64)
    return np.vstack([px_a, holes]), np.vstack([px_b, holes])


def test_an_opencv_row_counts_a_match_without_depth_wrong_as_mdreg_does(sample):
    ref, scene, s, nscene, nsample = sample
    px = _opencv_like(scene, s, np.random.default_rng(1))
    T = s.T_sample_from_a.copy()
    T[0, 3] += 0.01  # 1 cm off in x
    results = {"cv-SIFT-PnP-MAGSAC": peer_result(T, match_px=px)}
    seed = worker.default_gt_seed()
    scores = worker.score_sample(nscene, nsample, ["cv-SIFT-PnP-MAGSAC"], results, seed)
    r = worker.make_view_row(
        ref, "cv-SIFT-PnP-MAGSAC", 1, results["cv-SIFT-PnP-MAGSAC"], 4, scores["cv-SIFT-PnP-MAGSAC"]
    )
    # 20 right of 35: the 5 without depth are in the denominator (the harness used to give 20 / 30).
    assert r["ir_gt"] == pytest.approx(20 / 35, abs=1e-12) and r["modality"] == "2d"
    assert r["bestk_fraction_px"] == pytest.approx([20 / 35] * 4, abs=1e-12)
    assert r["rte_m"] == pytest.approx(0.01, abs=1e-12) and r["rre_deg"] == pytest.approx(0.0, abs=1e-6)
    assert r["imc_error_deg"] == metrics.imc_pose_error_deg(T, s.T_sample_from_a)
    assert r["superglue_error_deg"] == metrics.superglue_pose_error_deg(T, s.T_sample_from_a)
    assert 0 < r["info_error_m2"] <= 0.01**2 * 1.0001  # a pure translation: |t|^2
    assert math.isnan(r["ir_mutual"]) and r["seconds"] == pytest.approx(2.0)
    # the same estimate as mdreg scores it: its protocols see the row as mdreg-eval sees its own
    pair = report.pair_records([r])[0]
    assert pair["modality"] == "2d" and pair["ok"] and pair["pose"]
    assert metrics.summarize("mdreg", [pair])["mma_bestk_3px"] == pytest.approx(20 / 35)
    assert metrics.summarize("3dmatch", [pair])["rr"] == 1.0


def test_an_open3d_row_gets_ir_gt_and_the_3dmatch_ir_from_its_matches(sample):
    ref, scene, s, nscene, nsample = sample
    a = cat.valid_points(scene.xyz_a)[::500].astype(np.float64)
    b = a @ s.T_sample_from_a[:3, :3].T + s.T_sample_from_a[:3, 3]
    b[: len(b) // 4] += 0.5  # a quarter 0.5 m off
    given = (a, b)
    mutual = (a[::2], b[::2])
    results = {
        m: peer_result(s.T_sample_from_a, match_m=given, mutual_m=mutual)
        for m in ("o3d-FPFH-RANSAC", "o3d-FPFH-RANSAC+ICP")
    }
    results["o3d-FPFH-RANSAC+ICP"] = dict(results["o3d-FPFH-RANSAC+ICP"], status="failed", T=None, reason="ICP")
    scores = worker.score_sample(nscene, nsample, list(results), results, worker.default_gt_seed())
    ok = worker.make_view_row(ref, "o3d-FPFH-RANSAC", 1, results["o3d-FPFH-RANSAC"], 4, scores["o3d-FPFH-RANSAC"])
    n, wrong = len(a), len(range(0, len(a) // 4))
    assert ok["ir_gt"] == pytest.approx((n - wrong) / n, abs=1e-12)
    m_wrong = len(range(0, len(a) // 4, 2))
    assert ok["ir_mutual"] == pytest.approx((len(mutual[0]) - m_wrong) / len(mutual[0]), abs=1e-12)
    assert ok["rre_deg"] == pytest.approx(0.0, abs=1e-6) and ok["info_error_m2"] == pytest.approx(0.0, abs=1e-12)
    failed = worker.make_view_row(
        ref, "o3d-FPFH-RANSAC+ICP", 1, results["o3d-FPFH-RANSAC+ICP"], 4, scores["o3d-FPFH-RANSAC+ICP"]
    )
    # a failure has no pose error, never a made-up motion; its matches keep their ratios (as mdreg's)
    assert failed["status"] == "failed" and failed["reason"] == "ICP"
    assert all(math.isnan(failed[k]) for k in ("rre_deg", "rte_m", "rmse_m", "info_error_m2", "imc_error_deg"))
    assert failed["ir_gt"] == ok["ir_gt"]
    ss = report.view_summarise([ok, failed], 1, [1])
    by = {x["method"]: x for x in ss}
    assert by["o3d-FPFH-RANSAC"]["3dmatch.rr"] == 1.0 and by["o3d-FPFH-RANSAC+ICP"]["3dmatch.rr"] == 0.0
    assert by["o3d-FPFH-RANSAC"]["3dmatch.fmr"] == 1.0 and by["o3d-FPFH-RANSAC"]["metrics_version"] == 2
    # IR at each tau1 of 3dmatch's grid: the off quarter (0.5 m) is an outlier at every tau1 up to 20 cm
    assert ok["ir_mutual_tau1"] == pytest.approx([ok["ir_mutual"]] * 20, abs=1e-12)
    assert failed["ir_mutual_tau1"] == ok["ir_mutual_tau1"]  # the failure keeps its matches' ratios
    assert by["o3d-FPFH-RANSAC"]["3dmatch.fmr_tau1_1cm"] == 1.0
    assert by["o3d-FPFH-RANSAC+ICP"]["3dmatch.fmr_tau1_20cm"] == 1.0  # FMR is of the matches, not the pose


def test_mdreg_rows_carry_their_curves_from_results_h5(view_catalogue, tmp_path):
    """mdreg's own rows in the harness take the best-K fractions and the IR over tau1 from the
    results.h5 beside results.csv (which carries neither), and summarise as mdreg-eval did."""
    from peers_lib import mdreg_results

    bin_dir = os.environ.get("MDREG_BIN") or os.path.join(REPO, "build", "bin")
    out = tmp_path / "r"
    _run(
        [
            os.path.join(bin_dir, "mdreg-eval"),
            "--catalogue",
            view_catalogue,
            "--out",
            out,
            "--kind",
            "view",
            "--measures",
            "SIFT,FPFH",
            "--threads",
            "1",
            "--quiet",
        ]
    )
    samples = cat.list_samples(view_catalogue, kinds=["view"])
    rows, missing, _ = mdreg_results.read_results(str(out / "results.csv"), samples, threads=1)
    assert not missing
    by = {r["method"]: r for r in rows}
    own = mdreg.Results(out)
    (i,) = np.flatnonzero(own.rows["measure"] == "FPFH")
    assert by["mdreg-FPFH"]["ir_mutual_tau1"] == list(own.ir_mutual_tau1[i]) and len(own.ir_mutual_tau1[i]) == 20
    assert by["mdreg-SIFT"]["ir_mutual_tau1"] == [] and len(by["mdreg-SIFT"]["bestk_fraction_px"]) == 4
    ss = {x["method"]: x for x in report.view_summarise(rows, 1, [1])}
    k = int(np.flatnonzero(own.summary["measure"] == "FPFH")[0])
    for cm in (1, 10, 20):
        col = f"3dmatch.fmr_tau1_{cm}cm"
        assert ss["mdreg-FPFH"][col] == own.summary[col][k], col


def test_an_ok_without_a_finite_estimate_is_a_failure(sample):
    ref, scene, s, nscene, nsample = sample
    bad = peer_result(np.full((4, 4), np.nan))
    scores = worker.score_sample(nscene, nsample, ["cv-ORB-PnP-MAGSAC"], {"cv-ORB-PnP-MAGSAC": bad}, 1)
    r = worker.make_view_row(ref, "cv-ORB-PnP-MAGSAC", 1, bad, 4, scores["cv-ORB-PnP-MAGSAC"])
    assert r["status"] == "failed" and r["reason"] == "no finite 4x4 estimate" and math.isnan(r["rre_deg"])
    assert math.isnan(r["ir_gt"])  # no match given: no ratio
    # A pose that is not rigid (mdreg's scorer refuses one) is the row's failure, not the run's.
    sheared = np.eye(4)
    sheared[0, 1] = 1e-3
    bad = peer_result(sheared)
    scores = worker.score_sample(nscene, nsample, ["cv-ORB-PnP-MAGSAC"], {"cv-ORB-PnP-MAGSAC": bad}, 1)
    r = worker.make_view_row(ref, "cv-ORB-PnP-MAGSAC", 1, bad, 4, scores["cv-ORB-PnP-MAGSAC"])
    assert r["status"] == "failed" and r["reason"] == "not a rigid transform" and math.isnan(r["rre_deg"])


def test_open3d_matches_are_its_ransac_correspondences_and_every_mutual_match(sample):
    """Open3D's own matching (needs open3d: the peers venv)."""
    pytest.importorskip("open3d")
    from peers_lib import open3d_peers

    ref, scene, s, nscene, nsample = sample
    peer = open3d_peers.Open3dPeer(scene.xyz_a)
    out = peer.run(s.xyz, matches=True)
    given, mutual = out["o3d-FPFH-RANSAC"]["match_m"], out["o3d-FPFH-RANSAC"]["mutual_m"]
    assert out["o3d-FPFH-RANSAC+ICP"]["match_m"] is given
    assert len(mutual[0]) > 100 and len(given[0]) in (len(mutual[0]), peer.model.points)
    scores = worker.score_sample(nscene, nsample, list(out), out, worker.default_gt_seed())
    for m in out:
        assert 0 < scores[m]["ir_mutual"] <= 1 and 0 < scores[m]["ir_gt"] <= 1
    assert "match_m" not in peer.run(s.xyz)["o3d-FPFH-RANSAC"]  # untimed extras only when asked
