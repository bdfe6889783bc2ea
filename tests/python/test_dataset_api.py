"""mdreg.ingest / mdreg.rotate / mdreg.verify: the library functions behind mdreg-dataset, from
Python. A catalogue built with them from the shared Kinect frames is accepted by
`mdreg-dataset verify` and holds byte for byte the sample data of the CLI's (conftest `catalogue`:
milk with B synthesized, seed 1; grabber, a captured pair with fitted intrinsics; rotations 0, 30).
Progress callbacks see every item, can stop the work, and Ctrl-C stops it cleanly.
"""

import json
import os
import shutil
import signal
import subprocess
import threading

import h5py
import numpy as np
import pytest

import mdreg
from conftest import GRABBER, ROTATIONS, run, tool


def sources(data):
    kinect = data / "kinect"
    pcd = kinect / "grabber_sequences" / "pcd"
    return kinect / "milk_cartoon_all_small_clorox.pcd", pcd / f"{GRABBER[0]}.pcd", pcd / f"{GRABBER[1]}.pcd"


@pytest.fixture(scope="session")
def py_catalogue(tmp_path_factory, data, core):
    """The conftest catalogue, built from Python; with the calls' results and progress seen."""
    path = tmp_path_factory.mktemp("pycat") / "cat.h5"
    milk, g1, g2 = sources(data)
    seen = {"ingest": [], "rotate": []}
    # One file, as the conftest catalogue (schema version 2), so that the two files compare dataset
    # by dataset; the library creates version 3 otherwise (test_catalogue_parts).
    os.environ["MDREG_CATALOGUE_VERSION"] = "2"
    try:
        r1 = mdreg.ingest(
            path,
            scene="milk",
            a=milk,
            synthesize_b="kinect",
            noise={"random_seed": 1},
            progress=lambda d, t: seen["ingest"].append((d, t)),
        )
        r2 = mdreg.ingest(path, scene="grabber", a=g1, b=g2, intrinsics="fit")
        rr = mdreg.rotate(
            path, rotations=[float(r) for r in ROTATIONS], progress=lambda d, t: seen["rotate"].append((d, t))
        )
    finally:
        del os.environ["MDREG_CATALOGUE_VERSION"]
    return path, r1, r2, rr, seen


def test_verify_accepts_the_python_catalogue(py_catalogue, catalogue):
    path = py_catalogue[0]
    # As the CLI's: the 4 rotated samples and the captured grabber pair's sample of kind pair.
    with mdreg.Catalogue(path) as py, mdreg.Catalogue(catalogue) as cli:
        kinds = [(s.id, s.kind) for s in py.samples()]
        assert kinds == [(s.id, s.kind) for s in cli.samples()]
    assert ("grabber/pair", "pair") in kinds and sum(k == "pair" for _, k in kinds) == 1
    n = len(kinds)
    r = run([tool("mdreg-dataset"), "verify", "--catalogue", path])
    assert f"OK (2 scenes, {n} samples verified)" in r.stdout
    v = mdreg.verify(path)
    assert v["ok"] and v["problems"] == [] and (v["scenes"], v["samples"]) == (2, n)


def test_results_say_what_was_decided(py_catalogue):
    _, r1, r2, rr, seen = py_catalogue
    (milk,) = r1["scenes"]
    assert (milk["name"], milk["b_origin"], milk["gt"], milk["measured"]) == ("milk", "synthesized", "exact", False)
    assert r1["config"]["noise"]["random_seed"] == 1 and r1["config"]["synthesize_b"] == "kinect"
    (grabber,) = r2["scenes"]
    # A hand-held pair moved between the snapshots: measured, not static, estimated ground truth.
    assert grabber["measured"] and grabber["intrinsics_source"] == "fit"
    assert grabber["is_static"] is False and grabber["gt"] == "estimated"
    assert grabber["residual_rotation_deg"] > r2["config"]["static_tolerance"]["rotation_deg"]
    assert any("not static" in w for w in grabber["warnings"])
    assert rr["completed"] and rr["planned"] == 4
    assert rr["samples"] == ["grabber/rot_+000.00", "grabber/rot_+030.00", "milk/rot_+000.00", "milk/rot_+030.00"]
    assert seen["ingest"] == [(1, 1)]
    assert seen["rotate"] == [(1, 4), (2, 4), (3, 4), (4, 4)]


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]

        f.visititems(visit)
    return out


def _without_run_details(meta):
    meta = json.loads(meta)
    meta.pop("tool")  # the command line
    meta.get("residual", {}).pop("seconds", None)
    return meta


def test_sample_data_is_byte_for_byte_the_clis(py_catalogue, catalogue):
    py, cli = _datasets(py_catalogue[0]), _datasets(catalogue)
    assert sorted(py) == sorted(cli)
    samples = [n for n in py if "/samples/" in n]
    with mdreg.Catalogue(py_catalogue[0]) as cat:
        infos = cat.samples()
    pairs = [s for s in infos if s.kind == "pair"]
    # xyz, rgb, image_mask, H, T per sample; a pair sample's rgb and xyz are hard links to its
    # scene's B/rgb and B/xyz (one object, which visititems visits once, under B).
    assert len(samples) == 5 * len(infos) - 2 * len(pairs)
    for path in (py_catalogue[0], catalogue):
        with h5py.File(path, "r") as f:
            for p in pairs:
                for name in ("rgb", "xyz"):
                    here, b = f[f"scenes/{p.scene}/samples/{p.name}/{name}"], f[f"scenes/{p.scene}/B/{name}"]
                    assert here.id == b.id and here[()].tobytes() == b[()].tobytes(), (path, p.id, name)
    for name in py:
        if name.endswith("meta_json"):
            assert _without_run_details(py[name]) == _without_run_details(cli[name]), name
            continue
        a, b = np.asarray(py[name]), np.asarray(cli[name])
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name


def test_options_are_strict(tmp_path, data):
    milk, _, _ = sources(data)
    path = tmp_path / "cat.h5"
    with pytest.raises(mdreg.Error, match="unknown option 'nosie.random_seed'"):
        mdreg.ingest(path, scene="milk", a=milk, synthesize_b="kinect", nosie={"random_seed": 1})
    with pytest.raises(mdreg.Error, match="noise.random_seed: expected an integer"):
        mdreg.ingest(path, scene="milk", a=milk, synthesize_b="kinect", noise={"random_seed": "one"})
    with pytest.raises(mdreg.Error, match="dropout_random must be in"):
        mdreg.ingest(path, scene="milk", a=milk, synthesize_b="kinect", noise={"dropout_random": 2.0})
    with pytest.raises(mdreg.Error, match="synthesize_b must be none or kinect"):
        mdreg.ingest(path, scene="milk", a=milk, synthesize_b="gauss")
    assert not path.exists()
    with pytest.raises(mdreg.Error, match="--rotation-res must be >="):
        mdreg.rotate(path, rotation_res_deg=0.0)


def _copy(src, tmp_path):
    path = tmp_path / "cat.h5"
    shutil.copy(src, path)
    return path


def test_progress_returning_false_stops_rotate_and_keeps_what_was_written(py_catalogue, tmp_path):
    path = _copy(py_catalogue[0], tmp_path)
    before = len(mdreg.Catalogue(path))
    r = mdreg.rotate(path, rotations=[10, 20, 40], progress=lambda d, t: d < 2)
    assert not r["completed"] and r["samples"] == ["grabber/rot_+010.00", "grabber/rot_+020.00"]
    assert len(mdreg.Catalogue(path)) == before + 2
    assert mdreg.verify(path)["ok"]


def test_progress_returning_false_stops_ingest_and_writes_nothing(tmp_path, data):
    milk, g1, _ = sources(data)
    path = tmp_path / "cat.h5"
    mdreg.ingest(path, scene="first", a=g1, synthesize_b="kinect")
    before = [s for s in mdreg.Catalogue(path).scenes()]
    r = mdreg.ingest(path, scene="milk", a=milk, synthesize_b="kinect", progress=lambda d, t: False)
    assert not r["completed"] and [s["name"] for s in r["scenes"]] == ["milk"]
    assert mdreg.Catalogue(path).scenes() == before


def test_an_exception_in_the_callback_stops_the_work_and_is_raised(py_catalogue, tmp_path):
    path = _copy(py_catalogue[0], tmp_path)
    before = len(mdreg.Catalogue(path))

    def progress(done, total):
        if done == 1:
            raise ValueError("enough")

    with pytest.raises(ValueError, match="enough"):
        mdreg.rotate(path, rotations=[10, 20], progress=progress)
    assert len(mdreg.Catalogue(path)) == before + 1 and mdreg.verify(path)["ok"]


def test_ctrl_c_stops_rotate_cleanly(py_catalogue, tmp_path):
    """SIGINT while the work runs without the GIL: KeyboardInterrupt after the current sample; the
    samples written are kept and the catalogue verifies."""
    path = _copy(py_catalogue[0], tmp_path)
    before = len(mdreg.Catalogue(path))
    rotations = [float(r) for r in range(-180, 181, 5) if r not in (0, 30)]
    calls = []

    def progress(done, total):
        if not calls:
            threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
        calls.append(done)

    with pytest.raises(KeyboardInterrupt):
        mdreg.rotate(path, rotations=rotations, progress=progress)
    written = len(mdreg.Catalogue(path)) - before
    # The sample whose callback met the interrupt is written too.
    assert 1 <= written < 2 * len(rotations) and len(calls) <= written <= len(calls) + 1
    assert mdreg.verify(path)["ok"]


def test_tqdm_bar_as_progress(py_catalogue, tmp_path):
    import io
    from tqdm import tqdm

    path = _copy(py_catalogue[0], tmp_path)
    shown = io.StringIO()
    bar = tqdm(unit="sample", file=shown, mininterval=0)

    def progress(done, total):
        bar.total = total
        bar.update(done - bar.n)

    mdreg.rotate(path, rotations=[10, 20], progress=progress)
    bar.close()
    assert (bar.n, bar.total) == (4, 4) and "4/4" in shown.getvalue()


def test_one_public_name_per_concept():
    assert mdreg.Frame.__module__ == "mdreg.catalogue" and mdreg.Catalogue.__module__ == "mdreg.catalogue"
    for name in ("ingest", "rotate", "verify", "load_pcd", "save_pcd", "Frame", "Catalogue"):
        assert name in mdreg.__all__


def test_load_and_save_pcd_speak_mdreg_frame(data, tmp_path):
    milk, _, _ = sources(data)
    f = mdreg.load_pcd(milk)
    assert isinstance(f, mdreg.Frame) and f.xyz.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    mdreg.save_pcd(tmp_path / "m.pcd", f)
    g = mdreg.load_pcd(tmp_path / "m.pcd", intrinsics=mdreg.Intrinsics(500.0, 500.0, 320.0, 240.0))
    assert g.intrinsics.fx == 500.0
    assert np.array_equal(f.rgb, g.rgb) and np.array_equal(np.isnan(f.xyz), np.isnan(g.xyz))
    assert np.array_equal(np.nan_to_num(f.xyz), np.nan_to_num(g.xyz))


def test_the_readme_example_runs(tmp_path, data, core, monkeypatch):
    import re
    from conftest import REPO

    text = (REPO / "README.md").read_text(encoding="utf-8")
    code = re.search(r"```python\n(import mdreg\nfrom tqdm.*?)```", text, re.S)
    assert code, "README has no mdreg.ingest example"
    monkeypatch.chdir(tmp_path)
    exec(compile(code.group(1).replace("../shared/data", str(data)), "README.md", "exec"), {})
    assert len(mdreg.Catalogue(tmp_path / "py.h5")) == 13


def test_one_public_name_per_concept(core):
    """No class of the native module shadows a public name of mdreg: the C++ twins are Native*."""
    public = {n for n in mdreg.__all__ if isinstance(getattr(mdreg, n), type)}
    native = {n for n in dir(core) if isinstance(getattr(core, n), type)}
    assert {"Frame", "Catalogue", "Intrinsics", "SampleInfo"} <= public
    # The same name is the same object (mdreg.Error is what _core raises), never a second class.
    shadowed = sorted(n for n in public & native if getattr(core, n) is not getattr(mdreg, n))
    assert not shadowed, shadowed
    assert {"NativeFrame", "NativeCatalogue", "NativeIntrinsics", "NativeSampleInfo"} <= native
