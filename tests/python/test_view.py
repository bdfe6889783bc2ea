"""mdreg-dataset view end to end on the shared Kinect frames: samples verify, read back with h5py
alone (schema 2), hold exact ground truth, refuse overwrites and bad input, do not depend on the
thread count; version-1 catalogues still read and are upgraded when edited."""

import hashlib
import json
import shutil
import subprocess

import h5py
import numpy as np
import pytest

import mdreg
from conftest import run, tool
from h5_catalogue import write_catalogue

GRID = ["--yaw", "-20,20", "--pitch", "-10,10", "--tz", "-0.2,0.2"]


def sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def pose_of(name):
    """The pose encoded in a view sample name: view_y+10.0_p-05.0_r+00.0_tx+0.000_ty+0.000_tz+0.200."""
    parts = name.split("_")[1:]
    keys = {"y": "yaw_deg", "p": "pitch_deg", "r": "roll_deg", "tx": "tx_m", "ty": "ty_m", "tz": "tz_m"}
    out = {}
    for p in parts:
        key = p.rstrip("+-.0123456789")
        out[keys[key]] = float(p[len(key) :])
    return out


def view_transform(pose, pivot_z):
    """The schema's composition, restated here from dataset/SCHEMA.md: [R, c + t - R c]."""
    y, p, r = (np.radians(pose[k]) for k in ("yaw_deg", "pitch_deg", "roll_deg"))
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rx = np.array([[1, 0, 0], [0, np.cos(p), -np.sin(p)], [0, np.sin(p), np.cos(p)]])
    rz = np.array([[np.cos(r), -np.sin(r), 0], [np.sin(r), np.cos(r), 0], [0, 0, 1]])
    R = ry @ rx @ rz
    c = np.array([0, 0, pivot_z])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = c + np.array([pose["tx_m"], pose["ty_m"], pose["tz_m"]]) - R @ c
    return T


@pytest.fixture(scope="module")
def viewed(tmp_path_factory, catalogue):
    """The session catalogue (milk synthesized, grabber captured) plus a view grid and 2 random poses."""
    path = tmp_path_factory.mktemp("view") / "cat.h5"
    shutil.copy(catalogue, path)
    r = run(
        [
            tool("mdreg-dataset"),
            "view",
            "--catalogue",
            path,
            *GRID,
            "--random",
            "2",
            "--seed",
            "3",
            "--max-angle",
            "30",
            "--max-translation",
            "0.2",
            "--quiet",
        ]
    )
    assert "view sample(s) written" in r.stderr
    return path


def test_cpp_reader_sees_kind_and_overlap(viewed, core):
    py, cpp = mdreg.Catalogue(viewed), core.NativeCatalogue(str(viewed))
    assert [(s.id, s.kind) for s in py.samples()] == [(s.id, s.kind) for s in cpp.samples()]
    for info in cpp.samples():
        if info.kind == "view":
            s = cpp.load_sample(info.id)
            assert s.kind == "view" and s.overlap == info.overlap == py.load_sample(info.id).overlap
            assert np.isnan(s.H_sample_from_a).all()


def test_view_samples_verify_and_read_back(viewed, catalogue):
    run([tool("mdreg-dataset"), "verify", "--catalogue", viewed])
    cat = mdreg.Catalogue(viewed)
    assert cat.schema_version == 2
    views = [s for s in cat.samples() if s.kind == "view"]
    assert len(views) == 2 * (8 + 2)
    # The samples it had (rotation, pair_rotation, pair) are kept as they were, of the same kinds.
    before = [(s.id, s.kind) for s in mdreg.Catalogue(catalogue).samples()]
    assert [(s.id, s.kind) for s in cat.samples() if s.kind != "view"] == before
    assert {k for _, k in before} == {"rotation", "pair_rotation", "pair"}
    info = json.loads(run([tool("mdreg-dataset"), "info", "--catalogue", viewed, "--json"]).stdout)
    cpp = {(sc["name"], s["name"]): s for sc in info["scenes"] for s in sc["samples"]}
    for v in views:
        assert 0.2 < v.overlap < 1.0, v.id
        assert cpp[(v.scene, v.name)]["kind"] == "view"
        assert cpp[(v.scene, v.name)]["overlap"] == pytest.approx(v.overlap, abs=0)
        s = cat.load_sample(v.id)
        scene = cat.scene(v.scene)
        assert s.pose == pytest.approx(pose_of(v.name), abs=1e-12)
        np.testing.assert_allclose(
            s.T_sample_from_a, view_transform(s.pose, s.pivot_z_m) @ scene.T_b_from_a, atol=1e-12
        )
        assert np.isnan(s.H_sample_from_a).all() and np.isnan(s.rotation_deg) and np.isnan(s.reference_angle_deg)
        valid = s.frame.valid()
        assert not (valid & (s.image_mask == 0)).any()
        assert s.gt == scene.gt
        expected_source = "A" if scene.b_origin == "synthesized" else "B"
        assert s.view_meta["rendered_from"] == expected_source
        assert s.view_meta["noise"] == ("kinect" if expected_source == "A" else "sensor (captured B, nothing added)")
        if s.view_meta["pose_source"] == "random":
            assert s.view_meta["random_seed"] == 3
    assert {cat.scene(v.scene).b_origin for v in views} == {"synthesized", "captured"}


def test_noise_free_view_holds_exact_points_of_a(tmp_path, catalogue):
    """h5py alone: each valid pixel, mapped back by inv(T_sample_from_a), is A's point at the A pixel
    it projects to (float precision), and that A point is visible from the sample's pixel."""
    path = tmp_path / "cat.h5"
    shutil.copy(catalogue, path)
    run(
        [
            tool("mdreg-dataset"),
            "view",
            "--catalogue",
            path,
            "--scene",
            "milk",
            "--pose",
            "15,-10,5,0.03,0,-0.1",
            "--noise",
            "none",
            "--quiet",
        ]
    )
    cat = mdreg.Catalogue(path)
    s = cat.load_sample("milk/view_y+15.0_p-10.0_r+05.0_tx+0.030_ty+0.000_tz-0.100")
    a = cat.load_scene("milk").a
    k = a.intrinsics
    valid = s.frame.valid()
    q = s.xyz[valid].astype(np.float64)
    Ti = np.linalg.inv(s.T_sample_from_a)
    p = q @ Ti[:3, :3].T + Ti[:3, 3]
    ua = np.rint(k.fx * p[:, 0] / p[:, 2] + k.cx).astype(int)
    va = np.rint(k.fy * p[:, 1] / p[:, 2] + k.cy).astype(int)
    assert ((ua >= 0) & (ua < a.width) & (va >= 0) & (va < a.height)).all()
    err = np.linalg.norm(a.xyz[va, ua].astype(np.float64) - p, axis=1)
    assert np.nanmax(err) < 2e-6, np.nanmax(err)
    assert s.view_meta["noise"] == "none"
    # The sample's pixel and the moved point's projection agree within the splat bound.
    vv, uu = np.nonzero(valid)
    du = k.fx * q[:, 0] / q[:, 2] + k.cx - uu
    dv = k.fy * q[:, 1] / q[:, 2] + k.cy - vv
    assert np.hypot(du, dv).max() <= s.view_meta["render"]["max_triangle_px"] / np.sqrt(3) + 1e-6
    assert np.percentile(np.hypot(du, dv), 99) < 1.5


def test_refuses_to_overwrite_without_replace(viewed, tmp_path):
    path = tmp_path / "cat.h5"
    shutil.copy(viewed, path)
    before = sha(path)
    ds = tool("mdreg-dataset")
    r = subprocess.run(
        [
            str(ds),
            "view",
            "--catalogue",
            str(path),
            "--scene",
            "milk",
            "--yaw",
            "20",
            "--pitch",
            "10",
            "--tz",
            "0.2",
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0
    assert "milk/view_y+20.0_p+10.0_r+00.0_tx+0.000_ty+0.000_tz+0.200 already exists (use --replace" in r.stderr
    assert sha(path) == before
    run(
        [
            ds,
            "view",
            "--catalogue",
            path,
            "--scene",
            "milk",
            "--yaw",
            "20",
            "--pitch",
            "10",
            "--tz",
            "0.2",
            "--replace",
            "--quiet",
        ]
    )
    assert len(mdreg.Catalogue(path)) == len(mdreg.Catalogue(viewed))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--pose", "1,2,3"], "expected yaw,pitch,roll,tx,ty,tz"),
        (["--pose", "1,2,3,0,0,x"], "'x' is not a finite number"),
        (["--yaw", "10.05"], "not a multiple of 0.1 deg"),
        (["--yaw", "nan"], "not a finite number"),
        (["--yaw", "1,,2"], "'' is not a finite number"),
        (["--yaw", "30:-30:10"], "needs MIN <= MAX and STEP > 0"),
        (["--pitch", "91"], "outside [-90, 90]"),
        (["--tz", "0.0005"], "not a multiple of 1 mm"),
        (["--yaw", "10,10"], "is given twice"),
        (["--noise", "gauss", "--yaw", "10"], "--noise 'gauss' is neither kinect nor none"),
        ([], "no pose given"),
        (["--random", "-1"], "--random must be >= 0"),
        (["--random", "5", "--max-angle", "0", "--max-translation", "0"], "cannot draw that many distinct poses"),
        (["--scene", "nope", "--yaw", "10"], "no scene 'nope'"),
        (["--yaw", "10", "--threads", "0"], "--threads must be >= 1"),
        (["--yaw", "10", "--random", "1", "--seed", "-1"], "--seed"),
        (["--yaw", "10", "--noise-seed", "-1"], "--noise-seed"),
    ],
)
def test_bad_input_is_refused_and_changes_nothing(viewed, tmp_path, args, message):
    path = tmp_path / "cat.h5"
    shutil.copy(viewed, path)
    before = sha(path)
    r = subprocess.run(
        [str(tool("mdreg-dataset")), "view", "--catalogue", str(path), *args], capture_output=True, text=True
    )
    assert r.returncode != 0
    assert message in r.stderr, r.stderr
    assert sha(path) == before
    assert not list(tmp_path.glob(".*tmp*"))


def test_results_do_not_depend_on_threads(tmp_path, catalogue):
    paths = []
    for threads in ("1", "2"):
        path = tmp_path / f"t{threads}.h5"
        shutil.copy(catalogue, path)
        run(
            [
                tool("mdreg-dataset"),
                "view",
                "--catalogue",
                path,
                "--scene",
                "milk",
                "--yaw",
                "-10,10",
                "--tz",
                "0.1",
                "--random",
                "2",
                "--seed",
                "9",
                "--threads",
                threads,
                "--quiet",
            ]
        )
        paths.append(path)
    a, b = mdreg.Catalogue(paths[0]), mdreg.Catalogue(paths[1])
    assert a.sample_ids() == b.sample_ids()
    for sid in a.sample_ids():
        x, y = a.load_sample(sid), b.load_sample(sid)
        np.testing.assert_array_equal(x.xyz, y.xyz)
        np.testing.assert_array_equal(x.rgb, y.rgb)
        assert x.overlap == y.overlap or (np.isnan(x.overlap) and np.isnan(y.overlap))


def test_version_1_reads_and_is_upgraded_when_edited(tmp_path):
    path = tmp_path / "v1.h5"
    write_catalogue(path, schema_version=1)
    cat = mdreg.Catalogue(path)
    assert cat.schema_version == 1
    assert [(s.name, s.kind) for s in cat.samples()] == [("rot_+000.00", "rotation"), ("rot_+180.00", "rotation")]
    assert np.isnan(cat.samples()[0].overlap) and cat.load_sample("plane/rot_+180.00").pose is None
    cat.close()
    ds = tool("mdreg-dataset")
    run([ds, "verify", "--catalogue", path])  # the C++ reader reads version 1
    run([ds, "view", "--catalogue", path, "--pose", "5,0,0,0,0,0.05", "--quiet"])
    run([ds, "verify", "--catalogue", path])
    with h5py.File(path, "r") as f:
        assert int(f.attrs["schema_version"]) == 2
        for name, s in f["scenes/plane/samples"].items():
            assert s.attrs["kind"] == ("view" if name.startswith("view_") else "rotation")
    cat = mdreg.Catalogue(path)
    view = cat.load_sample("plane/view_y+05.0_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.050")
    assert view.kind == "view" and 0.5 < view.overlap < 1


def test_version_2_sample_without_kind_is_refused(viewed, tmp_path):
    path = tmp_path / "cat.h5"
    shutil.copy(viewed, path)
    with h5py.File(path, "a") as f:
        del f["scenes/milk/samples/rot_+030.00"].attrs["kind"]
    with pytest.raises(mdreg.Error, match=r"rot_\+030\.00 has no attribute 'kind' \(schema version 2\)"):
        mdreg.Catalogue(path)
    r = subprocess.run([str(tool("mdreg-dataset")), "verify", "--catalogue", str(path)], capture_output=True, text=True)
    assert r.returncode != 0 and "has no attribute kind" in r.stderr


@pytest.mark.parametrize(
    "attr, value, message",
    [
        ("yaw_deg", 11.0, "T_sample_from_a is not ViewTransform(pose, pivot_z_m) * T_b_from_a"),
        ("overlap", 1.5, "overlap 1.500000 is not in [0, 1]"),
        ("pivot_z_m", -1.0, "pivot_z_m is not a positive depth"),
    ],
)
def test_verify_catches_tampered_view_samples(viewed, tmp_path, attr, value, message):
    path = tmp_path / "cat.h5"
    shutil.copy(viewed, path)
    name = "view_y+20.0_p+10.0_r+00.0_tx+0.000_ty+0.000_tz+0.200"
    with h5py.File(path, "a") as f:
        f[f"scenes/milk/samples/{name}"].attrs[attr] = value
    r = subprocess.run([str(tool("mdreg-dataset")), "verify", "--catalogue", str(path)], capture_output=True, text=True)
    assert r.returncode != 0
    assert f"sample milk/{name}: {message}" in r.stderr, r.stderr


@pytest.fixture(scope="module")
def view_results(tmp_path_factory, data):
    """mdreg-eval on milk (B synthesized) with rotations 0 and 30 and two view samples."""
    small = tmp_path_factory.mktemp("view-small") / "small.h5"
    ds = tool("mdreg-dataset")
    run(
        [
            ds,
            "ingest",
            "--catalogue",
            small,
            "--scene",
            "milk",
            "--a",
            data / "kinect" / "milk_cartoon_all_small_clorox.pcd",
            "--synthesize-b",
            "kinect",
            "--seed",
            "1",
        ]
    )
    run([ds, "rotate", "--catalogue", small, "--rotations", "0,30", "--quiet"])
    run([ds, "view", "--catalogue", small, "--pose", "15,-10,0,0,0,0.1", "--pose", "-20,5,3,0.05,0,-0.1", "--quiet"])
    out = tmp_path_factory.mktemp("view-eval")
    run([tool("mdreg-eval"), "--catalogue", small, "--out", out, "--threads", "2", "--quiet"])
    return out, small


def test_view_rows_carry_the_metrics_and_rotation_rows_keep_the_angle(view_results):
    out, small = view_results
    res = mdreg.Results(out)
    rows = res.rows
    view = rows["kind"] == "view"
    assert view.sum() == 2 * 12 and (~view).sum() == 2 * 12  # 2 views, 2 rotations, 12 measures
    cat = mdreg.Catalogue(small)
    for i in np.flatnonzero(view & (rows["status"] == "ok")):
        gt = cat.load_sample(f"{rows['scene'][i]}/{rows['sample'][i]}").T_sample_from_a
        T = res.T_sample_from_a[i]
        # METRICS.md restated: the geodesic angle of R_est^T R_gt and |t_est - t_gt|.
        c = np.clip((np.trace(T[:3, :3].T @ gt[:3, :3]) - 1) / 2, -1, 1)
        assert abs(np.degrees(np.arccos(c)) - rows["rre_deg"][i]) < 1e-5
        assert abs(np.linalg.norm(T[:3, 3] - gt[:3, 3]) - rows["rte_m"][i]) < 1e-7
        assert np.isnan(rows["error_deg"][i]) and np.isnan(res.H_sample_from_a[i]).all()
    assert np.isfinite(rows["error_deg"][~view]).all()
    mdv_plus = view & (rows["measure"] == "MDv+")
    assert (rows["rre_deg"][mdv_plus] < 0.1).all() and (rows["rte_m"][mdv_plus] < 0.005).all()
    s = res.summary
    k = np.flatnonzero((s["kind"] == "view") & (s["measure"] == "MDv+"))
    assert len(k) == 1 and s["mdreg.rr_1deg_2cm"][k[0]] == 1.0 and s["metrics_version"][k[0]] == 2
    fpfh = np.flatnonzero((s["kind"] == "view") & (s["measure"] == "FPFH"))[0]
    sift = np.flatnonzero((s["kind"] == "view") & (s["measure"] == "SIFT"))[0]
    assert 0 < s["mdreg.fmr_bestk"][fpfh] <= 1 and np.isnan(s["mdreg.mma_bestk_3px"][fpfh])
    assert 0 < s["mdreg.mma_bestk_3px"][sift] <= 1 and np.isnan(s["mdreg.fmr_bestk"][sift])
    # Every protocol's columns under its name (eval/METRICS.md); MDv+ registers under each.
    for col in ("auc.auc_5deg", "imc.maa_10deg", "3dmatch.rr"):
        assert 0 < s[col][k[0]] <= 1, col
    assert s["3dmatch.rr"][k[0]] == 1.0 and s["3dmatch.median_rre_deg"][k[0]] < 0.1
    # IR and FMR over all mutual matches: 3D measures only.
    assert 0 < s["3dmatch.fmr"][fpfh] <= 1 and 0 < s["3dmatch.ir"][fpfh] <= 1 and np.isnan(s["3dmatch.fmr"][sift])
    f3d = view & (rows["measure"] == "FPFH")
    assert ((rows["ir_mutual"][f3d] >= 0) & (rows["ir_mutual"][f3d] <= 1)).all()
    assert np.isnan(rows["ir_mutual"][view & (rows["measure"] == "SIFT")]).all()
    with h5py.File(out / "results.h5") as f:
        assert f.attrs["metrics_version"] == 2
        config = json.loads(f["config_json"][()])
        protocols = config["metrics"]["protocols"]
        assert [p["name"] for p in protocols] == ["mdreg", "auc", "imc", "3dmatch", "hpatches"]
        assert protocols[3]["parameters"]["max_rmse_m"] == [0.2] and "OverlapPredator" in protocols[3]["reference"]
    # The 3dmatch correspondences are drawn with a seed of their own, recorded in every row.
    assert all(d["gt_correspondences"]["count"] > 0 for d, v in zip(res.details, view) if v)
    # Keypoints a 3D descriptor could not describe are counted per row (PCL's warnings are silenced
    # under --quiet): never more than the keypoints.
    for i in np.flatnonzero(np.isin(rows["measure"], ["FPFH", "SHOT352", "SHOT1344"])):
        n = res.details[i]["keypoints_without_descriptor"]
        assert isinstance(n, int) and 0 <= n <= res.details[i]["keypoints_b"]


def test_view_charts_and_report(view_results, tmp_path):
    from mdreg.plot import plot_results
    from mdreg.report import write_report

    out, _ = view_results
    charts = plot_results(out, tmp_path / "plots")
    assert {"view_vs_angle", "view_vs_overlap"} <= set(charts)
    paths = write_report(out, tmp_path / "report")
    text = open(paths["markdown"]).read()
    assert "view_vs_angle" in text and "RR 1deg/2cm" in text


def test_batch_scores_view_samples_like_mdreg_eval(view_results, tmp_path, core):
    from mdreg.batch import run_batch
    from test_batch import assert_same_results

    out, small = view_results
    report = run_batch([str(small)], str(tmp_path / "batch"), workers=1, threads=2, progress=False)
    assert report.failed == {} and report.evaluated == 4
    batch = mdreg.Results(tmp_path / "batch")
    assert_same_results(batch, mdreg.Results(out))
    for k in ("rre_deg", "rte_m", "rmse_m", "ir_gt", "overlap"):
        assert np.array_equal(batch.rows[k], mdreg.Results(out).rows[k], equal_nan=True), k
