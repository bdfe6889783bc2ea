"""mdreg.register, mdreg.Registrar and `mdreg-eval register` (eval/include/mdreg/register.hpp): two
frames in, every measure's estimate and the fused pose out, with no catalogue and no ground truth.
The ground truth of the exported view sample is read only to check the answer."""

import json
import threading
import time

import numpy as np
import pytest

import mdreg
from conftest import run, tool

VIEW = "view_y+15.0_p-10.0_r+00.0_tx+0.000_ty+0.000_tz+0.100"
# The built-in measures: "all" would also run what other tests registered in this process (plugins,
# a hanging one among them), while the command line, a process of its own, has the built-ins.
BUILTIN = ",".join(mdreg.MEASURES)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, data):
    """milk (B synthesized) with a view sample (15 deg yaw, -10 deg pitch, 10 cm) and a 30 deg
    rotation sample; the view sample exported as PCDs with its ground truth."""
    d = tmp_path_factory.mktemp("register")
    cat = d / "cat.h5"
    ds = tool("mdreg-dataset")
    milk = data / "kinect" / "milk_cartoon_all_small_clorox.pcd"
    run([ds, "ingest", "--catalogue", cat, "--scene", "milk", "--a", milk, "--synthesize-b", "kinect", "--seed", "1"])
    run([ds, "view", "--catalogue", cat, "--pose", "15,-10,0,0,0,0.1", "--quiet"])
    run([ds, "rotate", "--catalogue", cat, "--rotations", "30", "--quiet"])
    run([ds, "export", "--catalogue", cat, "--sample", f"milk/{VIEW}", "--out", d / "exp"])
    gt = np.array(json.loads((d / "exp" / f"{VIEW}.json").read_text())["T_sample_from_a"], dtype=float)
    return cat, d / "exp" / "A.pcd", d / "exp" / f"{VIEW}.pcd", gt


def rre_deg(T, gt):
    R = T[:3, :3].T @ gt[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def test_pcds_arrays_and_the_cli_give_one_pose_near_the_truth(exported, core, tmp_path):
    _, a_pcd, b_pcd, gt = exported
    from_pcd = mdreg.register(a_pcd, b_pcd, measures=BUILTIN)
    a, b = mdreg.load_pcd(a_pcd), mdreg.load_pcd(b_pcd)
    from_arrays = mdreg.register((a.rgb, a.xyz), (b.rgb, b.xyz), measures=BUILTIN)
    from_frames = mdreg.register(a, b, threads=2, measures=BUILTIN)
    cli = run([tool("mdreg-eval"), "register", "--a", a_pcd, "--b", b_pcd, "--json", "--quiet"])
    from_cli = json.loads(cli.stdout)
    assert from_pcd.ok and from_pcd.pose_from == "MDv+" and from_pcd.reason == ""
    T = from_pcd.T_b_from_a
    assert np.array_equal(T, from_arrays.T_b_from_a)
    assert np.array_equal(T, from_frames.T_b_from_a)  # 2 threads: the same bits
    assert np.array_equal(T, np.array(from_cli["T_b_from_a"], dtype=float))
    assert from_cli["ok"] and len(from_cli["measures"]) == len(from_pcd.measures) == 12
    assert rre_deg(T, gt) < 0.1
    assert np.linalg.norm(T[:3, 3] - gt[:3, 3]) < 0.005
    # Every measure reports what it was given, what it kept, its iterations and its time.
    for name, e in from_pcd.measures.items():
        assert e.ok, (name, e.reason)
        assert 0 < e.inliers <= e.correspondences and e.seconds > 0, name
        assert e.iterations > 0 or name == "MDv", name  # MDv clusters the votes: no iterations
        assert rre_deg(e.T_b_from_a, gt) < 1.0, name
    assert from_pcd["SIFT"].matches_px[0].shape[1] == 2 and len(from_pcd["SIFT"].matches_px[0]) > 0
    assert from_pcd["FPFH"].matches_m[0].shape[1] == 3 and len(from_pcd["FPFH"].matches_m[0]) > 0
    assert from_pcd.provenance["config"]["run"]["random_seed"] == 1
    assert "MDv+" in repr(from_pcd) and "ok" in repr(from_pcd)


def test_depth_images_with_intrinsics_register_too(exported):
    _, a_pcd, b_pcd, gt = exported
    a, b = mdreg.load_pcd(a_pcd), mdreg.load_pcd(b_pcd)
    # Millimetre depth as a Kinect writes it; the frames are back-projected with the intrinsics.
    da = np.nan_to_num(a.xyz[..., 2] * 1000, nan=0).round().astype(np.uint16)
    db = np.nan_to_num(b.xyz[..., 2] * 1000, nan=0).round().astype(np.uint16)
    k = (a.intrinsics.fx, a.intrinsics.fy, a.intrinsics.cx, a.intrinsics.cy)
    r = mdreg.register((a.rgb, da), (b.rgb, db), intrinsics=k, measures="SIFT,FPFH,MDv+")
    assert r.ok, r.reason
    assert rre_deg(r.T_b_from_a, gt) < 0.2
    f = mdreg.frame_from_arrays(a.rgb, depth=da, intrinsics=k)
    valid = da > 0
    assert np.isnan(f.xyz[~valid]).all()
    assert np.allclose(f.xyz[valid], a.xyz[valid], atol=0.0006)  # 0.5 mm rounding of the depth


def test_a_catalogue_sample_registers_as_mdreg_eval_estimates_it(exported, core):
    cat = exported[0]
    for sid in (f"milk/{VIEW}", "milk/rot_+030.00"):
        r = mdreg.register_sample(cat, sid, threads=2, measures=BUILTIN)
        scored = core.evaluate_sample(str(cat), sid, core.EvalOptions(run_measures=BUILTIN), 1)
        assert [m.measure for m in scored.measures] == list(r.measures)
        for m in scored.measures:
            e = r.measures[m.measure]
            assert e.ok == m.ok and e.reason == m.reason, (sid, m.measure)
            assert np.array_equal(e.T_b_from_a, m.T_sample_from_a, equal_nan=True), (sid, m.measure)
            assert np.array_equal(e.H_b_from_a, m.H_sample_from_a, equal_nan=True), (sid, m.measure)
            assert (e.inliers, e.correspondences, e.iterations) == (m.inliers, m.correspondences, m.iterations)
    assert mdreg.register_sample(cat, "milk/rot_+030.00", measures="SIFT").motion == "in-plane"


def test_a_prepared_model_gives_what_separate_calls_give(exported):
    cat, a_pcd, b_pcd, _ = exported
    c = mdreg.Catalogue(cat)
    a = c.load_scene("milk").a
    bs = [mdreg.load_pcd(b_pcd), c.load_sample("milk/rot_+030.00").frame]
    reg = mdreg.Registrar(measures="SIFT,SHOT352,MD2dR,MDv+")
    model = reg.prepare(a)
    assert model.seconds > 0 and model.frame.width == 640
    for b in bs:
        once = reg.register(model, b)
        alone = mdreg.register(a, b, measures="SIFT,SHOT352,MD2dR,MDv+")
        assert np.array_equal(once.T_b_from_a, alone.T_b_from_a, equal_nan=True)
        for name in alone.measures:
            assert np.array_equal(once[name].T_b_from_a, alone[name].T_b_from_a, equal_nan=True), name
    assert reg.measures == ["SIFT", "SHOT352", "MD2dR", "MDv+"]


def test_a_pair_that_cannot_be_registered_fails_with_a_reason(exported, tmp_path):
    _, a_pcd, b_pcd, _ = exported
    a = mdreg.load_pcd(a_pcd)
    no_depth = (a.rgb, np.full(a.xyz.shape, np.nan, dtype=np.float32))
    r = mdreg.register(a, no_depth, measures=BUILTIN)
    assert not r.ok and r.reason and np.isnan(r.T_b_from_a).all()
    assert "failed" in repr(r)
    for name, e in r.measures.items():
        assert not e.ok and e.reason and np.isnan(e.T_b_from_a).all(), name
    # The command line says so with exit status 3 and prints no pose: a B with depth on a 6 x 6
    # patch only reads, and nothing registers on it.
    xyz = no_depth[1].copy()
    xyz[200:206, 300:306] = a.xyz[200:206, 300:306]
    mdreg.save_pcd(tmp_path / "patch.pcd", mdreg.Frame(xyz=xyz, rgb=a.rgb, intrinsics=a.intrinsics))
    import subprocess

    p = subprocess.run(
        [str(tool("mdreg-eval")), "register", "--a", str(a_pcd), "--b", str(tmp_path / "patch.pcd"), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 3, p.stderr
    assert "not registered (MDv+): " in p.stdout and "T_b_from_a" not in p.stdout


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda a: mdreg.register(a, (a.rgb, a.xyz[..., 2])), "depth needs the camera's intrinsics"),
        (lambda a: mdreg.register(a, (a.rgb[:10], a.xyz)), "xyz must be a floating-point array of rgb's shape"),
        (lambda a: mdreg.register(a, (a.rgb.astype(np.float32), a.xyz)), "rgb must be an (H, W, 3) uint8 array"),
        (lambda a: mdreg.register(a, a, measures="NOPE"), "run.measures: unknown measure 'NOPE'"),
        (lambda a: mdreg.register(a, a, measures="FPFH", pose_from="SIFT"), "pose_from: SIFT is not among"),
        (lambda a: mdreg.register(a, a, seed=-1), "seed must be a non-negative integer"),
        (lambda a: mdreg.register(a, a, config={"ransac2d.nope": 1}), "ransac2d.nope"),
        (lambda a: mdreg.register(a, "/nonexistent/b.pcd"), "/nonexistent/b.pcd"),
        (lambda a: mdreg.register(a, 42), "expected an mdreg.Frame, a PCD path"),
        (lambda a: mdreg.register(a, a, intrinsics=(1, 2, 3)), "intrinsics must be"),
        (lambda a: mdreg.register(a, a, threads=0), "threads must be in 1.."),
        (lambda a: mdreg.register(a, a, intrinsics=(0, 525, 320, 240)), "fx and fy > 0"),
        (lambda a: mdreg.register(a, a, intrinsics=(525, 525, float("nan"), 240)), "must be finite"),
        # Points that are the exact back-projection of another camera than the one given.
        (lambda a: mdreg.register(a, a, intrinsics=(500, 500, 320, 240)), "exact back-projection of intrinsics"),
        (
            lambda a: mdreg.Registrar(measures="SIFT").register(
                mdreg.Registrar(measures="SIFT").prepare(a), a, image_mask=np.ones((480, 640), np.float32)
            ),
            "image_mask: expected a bool or uint8",
        ),
    ],
)
def test_bad_input_is_refused_by_name(exported, call, message):
    a = mdreg.load_pcd(exported[1])
    with pytest.raises(mdreg.Error) as e:
        call(a)
    assert message in str(e.value)


def test_the_cli_refuses_bad_input_by_name(exported, tmp_path):
    import subprocess

    _, a_pcd, _, _ = exported
    bad = tmp_path / "bad.pcd"
    bad.write_text(
        "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 640\nHEIGHT 480\nDATA binary\n"
    )
    for args, message in [
        (["--b", str(bad)], str(bad)),
        (["--b", str(a_pcd), "--measures", "NOPE"], "unknown measure 'NOPE'"),
        (["--b", str(a_pcd), "--intrinsics", "525,525,320"], "--intrinsics"),
        (["--b", str(a_pcd), "--intrinsics", "525,-1,320,240"], "fy"),
        (["--b", str(a_pcd), "--set", "ransac2d.threshold_px=nan"], "ransac2d.threshold_px"),
        (["--b", str(a_pcd), "--seed", "-1"], "got -1"),  # was read as 2^64 - 1 and refused under that name
        (["--b", str(a_pcd), "--seed", "18446744073709551616"], "'18446744073709551616' is not an integer"),
        (["--b", str(a_pcd), "--threads", "999"], "--threads must be in 1..256, got 999"),
    ]:
        p = subprocess.run(
            [str(tool("mdreg-eval")), "register", "--a", str(a_pcd), *args, "--quiet"], capture_output=True, text=True
        )
        assert p.returncode != 0 and p.returncode != 3, (args, p.stderr)
        assert message in p.stderr, (args, p.stderr)
        assert p.stdout == "", args
    # mdreg-eval's own --seed is read the same way.
    p = subprocess.run([str(tool("mdreg-eval")), "--dump-config", "--seed", "-1"], capture_output=True, text=True)
    assert p.returncode == 1 and "got -1" in p.stderr, p.stderr


def test_a_grabber_frame_needs_its_camera(data):
    """The grabber recordings are exact back-projections of (525, 525, 320, 240): read with the
    Kinect default (cx 319.5, cy 239.5) they are refused by name, with their own they register."""
    import subprocess

    d = data / "kinect" / "grabber_sequences" / "pcd"
    a, b = d / "frame_20121214T142255.814212.pcd", d / "frame_20121214T142256.068683.pcd"
    with pytest.raises(mdreg.Error, match="exact back-projection of intrinsics"):
        mdreg.register(a, b, measures="SIFT")
    assert mdreg.register(a, b, measures="SIFT", intrinsics=(525, 525, 320, 240)).ok
    p = subprocess.run(
        [str(tool("mdreg-eval")), "register", "--a", str(a), "--b", str(b), "--quiet"], capture_output=True, text=True
    )
    assert p.returncode == 1 and "frame A: its points are the exact back-projection" in p.stderr, p.stderr
    p = subprocess.run(
        [str(tool("mdreg-eval")), "register", "--a", str(a), "--b", str(b), "--fit-intrinsics", "--measures", "SIFT"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0 and "fitted intrinsics" in p.stderr, p.stderr
    # The evaluation's own options do not silently pass to register.
    p = subprocess.run(
        [str(tool("mdreg-eval")), "--threads", "1", "register", "--a", str(a), "--b", str(b)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 1 and "--threads is an option of the evaluation" in p.stderr, p.stderr


def test_a_sample_result_json_is_read_strictly(exported, core):
    import json

    cat = exported[0]
    text = core.evaluate_sample(str(cat), "milk/rot_+030.00", core.EvalOptions(run_measures="SIFT")).to_json()
    for field, value, message in [
        ("correspondences", -1, "a count (an integer >= 0)"),  # was read as 2^64 - 1
        ("iterations", 3.7, "an integer"),  # was truncated to 3
        ("rre_deg", True, "a number or null"),  # was read as 1.0
        ("T_sample_from_a", [1.0] * 15, "a 4x4 matrix"),  # was read with one entry missing... or thrown past
    ]:
        j = json.loads(text)
        j["measures"][0][field] = value
        with pytest.raises(mdreg.Error, match="not a SampleResult JSON") as e:
            core.SampleResult.from_json(json.dumps(j))
        assert message in str(e.value), (field, str(e.value))


def test_register_releases_the_gil(exported):
    a = mdreg.load_pcd(exported[1])
    b = mdreg.load_pcd(exported[2])
    ticks = []
    done = threading.Event()

    def tick():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.005)

    t = threading.Thread(target=tick)
    t.start()
    try:
        t0 = time.perf_counter()
        mdreg.register(a, b, measures="SIFT,FPFH,SHOT352,MDv+")
        t1 = time.perf_counter()
    finally:
        done.set()
        t.join()
    during = [x for x in ticks if t0 < x < t1]
    # With the GIL held for the whole call the other thread could not tick at all inside it.
    assert len(during) >= 0.3 * (t1 - t0) / 0.005 * 0.5, (len(during), t1 - t0)


def test_an_open3d_rgbd_image_registers_where_open3d_is_importable(exported):
    """Open3D is optional (not in the project's venv): this runs where it is importable, e.g. a venv
    with `pip install open3d` and the working tree on sys.path (checked with Open3D 0.20)."""
    o3d = pytest.importorskip("open3d")
    _, a_pcd, b_pcd, gt = exported

    def rgbd(f, intensity=False):
        z = np.nan_to_num(f.xyz[..., 2] * 1000, nan=0).round().astype(np.uint16)
        return o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(f.rgb)),
            o3d.geometry.Image(z),
            depth_scale=1000.0,
            depth_trunc=10.0,
            convert_rgb_to_intensity=intensity,
        )

    a, b = mdreg.load_pcd(a_pcd), mdreg.load_pcd(b_pcd)
    k = o3d.camera.PinholeCameraIntrinsic(640, 480, a.intrinsics.fx, a.intrinsics.fy, a.intrinsics.cx, a.intrinsics.cy)
    r = mdreg.register(rgbd(a), rgbd(b), intrinsics=k, measures="SIFT,FPFH,MDv+")
    assert r.ok, r.reason
    assert rre_deg(r.T_b_from_a, gt) < 0.1
    with pytest.raises(mdreg.Error, match="convert_rgb_to_intensity=False"):
        mdreg.register(rgbd(a, intensity=True), rgbd(b), intrinsics=k)
