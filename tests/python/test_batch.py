"""mdreg batch on a local Dask cluster: same per-sample results as mdreg-eval, resumable, survives a
killed worker."""

import json
import os
import signal
import threading
import time

import h5py
import numpy as np
import pytest

import mdreg


def without_timings(d):
    # Wall times differ between runs by nature; "prepare3d" is the 3D preparation's time breakdown.
    if isinstance(d, dict):
        return {k: without_timings(v) for k, v in d.items() if "second" not in k and k != "prepare3d"}
    if isinstance(d, list):
        return [without_timings(v) for v in d]
    return d


def comparable(results):
    """Everything but wall times: rows, estimated transforms, details (derived parameters, seeds, clusters)."""
    rows = {k: v for k, v in results.rows.items() if "second" not in k}
    return rows, results.T_sample_from_a, results.H_sample_from_a, [without_timings(d) for d in results.details]


def assert_same_results(a, b):
    ra, Ta, Ha, da = comparable(a)
    rb, Tb, Hb, db = comparable(b)
    assert ra.keys() == rb.keys()
    for k in ra:
        if ra[k].dtype.kind == "f":
            assert np.array_equal(ra[k], rb[k], equal_nan=True), k
        else:
            assert list(ra[k]) == list(rb[k]), k
    assert np.array_equal(Ta, Tb, equal_nan=True) and np.array_equal(Ha, Hb, equal_nan=True)
    assert da == db
    assert a.catalogue_id == b.catalogue_id
    # The same configuration; "threads" (recorded beside it) does not change results.
    assert {k: v for k, v in a.config.items() if k != "threads"} == {
        k: v for k, v in b.config.items() if k != "threads"
    }


@pytest.fixture(scope="module")
def batch_out(tmp_path_factory, catalogue, core):
    """A batch on an existing 2-worker cluster (the --scheduler path); one worker is killed mid-sample."""
    from dask.distributed import Client, LocalCluster
    from mdreg.batch import run_batch

    out = tmp_path_factory.mktemp("batch")
    killed, done = {}, {}
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):

        def batch():
            done["report"] = run_batch(
                [str(catalogue)], str(out), scheduler=cluster.scheduler_address, threads=1, progress=False
            )

        thread = threading.Thread(target=batch)
        thread.start()
        deadline = time.monotonic() + 60
        while not killed and thread.is_alive() and time.monotonic() < deadline:
            busy = [w for w, keys in client.processing().items() if keys]
            if busy:
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                killed.update(pid=pid, keys=list(client.processing()[busy[0]]))
                os.kill(pid, signal.SIGKILL)  # a worker dies mid-sample; its nanny starts a new one
            time.sleep(0.01)
        thread.join(120)
    return out, done["report"], killed


def samples_of(catalogue):
    """How many samples the catalogue holds (every kind: rotation, pair_rotation, pair, view)."""
    with mdreg.Catalogue(catalogue) as cat:
        return len(cat)


def test_two_workers_equal_mdreg_eval(batch_out, eval_results, catalogue):
    out, report, _ = batch_out
    assert report.failed == {} and report.skipped == 0 and report.evaluated == samples_of(catalogue)
    assert report.outputs == [str(out)]
    for name in ("results.csv", "summary.csv", "results.h5"):
        assert (out / name).exists()
    batch, ev = mdreg.Results(out, catalogue=catalogue), mdreg.Results(eval_results)
    assert_same_results(batch, ev)
    # Same file format as mdreg-eval's: identical CSV headers and HDF5 layout.
    for name in ("results.csv", "summary.csv"):
        assert (out / name).read_text().splitlines()[0] == (eval_results / name).read_text().splitlines()[0]
    with h5py.File(out / "results.h5") as a, h5py.File(eval_results / "results.h5") as b:
        assert sorted(a["rows"]) == sorted(b["rows"]) and sorted(a["summary"]) == sorted(b["summary"])
        assert sorted(a.attrs) == sorted(b.attrs)


def test_killed_worker_loses_only_its_sample(batch_out, catalogue):
    out, report, killed = batch_out
    assert killed, "no worker was busy when the first sample finished"
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)  # it really died
    # Its sample was retried, nothing else was lost.
    assert report.failed == {} and report.evaluated == samples_of(catalogue)
    cid = mdreg.Catalogue(catalogue).catalogue_id
    for key in killed["keys"]:
        sid = str(key).split("-", 2)[2]
        assert json.loads((out / "parts" / cid / f"{sid}.json").read_text())["sample_id"] == sid


def test_rerun_skips_finished_samples(batch_out, catalogue, eval_results):
    """The default local cluster; a rerun evaluates only what has no part, and merges everything again."""
    from mdreg.batch import run_batch

    out, _, _ = batch_out
    before = (out / "results.h5").stat().st_mtime_ns
    part = next((out / "parts").rglob("*.json"))
    part.unlink()  # as if the run had died before this sample finished
    report = run_batch([str(catalogue)], str(out), workers=1, threads=1, progress=False)
    assert report.evaluated == 1 and report.skipped == samples_of(catalogue) - 1 and report.failed == {}
    assert (out / "results.h5").stat().st_mtime_ns != before and part.exists()
    assert_same_results(mdreg.Results(out), mdreg.Results(eval_results))
    # Another configuration into the same directory is refused, naming it.
    with pytest.raises(mdreg.Error, match="another configuration"):
        run_batch([str(catalogue)], str(out), settings=["run.random_seed=99"], progress=False)


# --- issue 27: mdreg-eval's sample filters, a clean Ctrl-C, several catalogues for plot and report ---


def batch_cli(*args, **kw):
    import subprocess
    import sys

    from conftest import REPO

    return subprocess.run(
        [sys.executable, "-m", "mdreg", "batch", *map(str, args)],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO / "python")),
        **kw,
    )


def test_filters_select_as_mdreg_eval(tmp_path, catalogue):
    r = batch_cli(catalogue, "--out", tmp_path / "b", "--scene", "milk", "--rotations", "30", "--measures", "ORB")
    assert r.returncode == 0, r.stderr
    res = mdreg.Results(tmp_path / "b")
    assert sorted(set(zip(res.rows["scene"], res.rows["sample"]))) == [("milk", "rot_+030.00")], r.stderr
    assert set(res.rows["measure"]) == {"ORB"}
    # --kind and --limit: the first N of each catalogue, in catalogue order, after the other filters.
    # Only milk's samples are in-plane (kind rotation; grabber moved: pair_rotation and pair), so
    # --limit 1 after --kind rotation keeps milk's first, not the catalogue's first (grabber's).
    r = batch_cli(catalogue, "--out", tmp_path / "l", "--kind", "rotation", "--limit", "1", "--measures", "ORB")
    assert r.returncode == 0, r.stderr
    with mdreg.Catalogue(catalogue) as cat:
        everything = [(s.scene, s.name, s.kind) for s in cat.samples()]
    first = [(scene, name) for scene, name, kind in everything if kind == "rotation"][:1]
    assert first and first != [everything[0][:2]]  # the kind filter matters here
    res = mdreg.Results(tmp_path / "l")
    assert list(dict.fromkeys(zip(res.rows["scene"], res.rows["sample"]))) == first
    assert set(res.rows["kind"]) == {"rotation"}
    r = batch_cli(catalogue, "--out", tmp_path / "p", "--kind", "pair_rotation", "--limit", "1", "--measures", "ORB")
    assert r.returncode == 0, r.stderr
    res = mdreg.Results(tmp_path / "p")
    first = [(scene, name) for scene, name, kind in everything if kind == "pair_rotation"][:1]
    assert list(dict.fromkeys(zip(res.rows["scene"], res.rows["sample"]))) == first
    # Filters that select nothing are refused before any work, naming the flag.
    for flags, words in (
        (["--scene", "nowhere"], "--scene"),
        (["--rotations", "12.5"], "--rotations"),
        (["--kind", "view"], "no samples to evaluate"),
        (["--limit", "0"], "--limit must be at least 1"),
    ):
        r = batch_cli(catalogue, "--out", tmp_path / "x", "--measures", "ORB", *flags)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, (flags, r.stderr)
    assert not (tmp_path / "x").exists()


def test_ctrl_c_is_clean_and_resumable(tmp_path, catalogue):
    import subprocess
    import sys

    from conftest import REPO

    out = tmp_path / "b"
    cmd = [sys.executable, "-m", "mdreg", "batch", str(catalogue), "--out", str(out), "--workers", "1"]
    cmd += ["--threads", "1", "--no-progress", "--measures", "SIFT,FPFH"]
    p = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO / "python")),
        start_new_session=True,  # its own process group: Ctrl-C reaches every process of it, as in a terminal
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list((out / "parts").rglob("*.json")):
        time.sleep(0.05)
    assert list((out / "parts").rglob("*.json")), "no sample finished"
    os.killpg(p.pid, signal.SIGINT)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 130, (p.returncode, stderr)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert "interrupted" in stderr and "run the same command again to resume" in stderr
    done = len(list((out / "parts").rglob("*.json")))
    r = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(REPO / "python")))
    assert r.returncode == 0, r.stderr
    n = samples_of(catalogue)
    assert f"{n - done} evaluated, {done} already done" in r.stdout, r.stdout
    assert len(mdreg.Results(out)) == n * 2


def test_plot_and_report_take_a_batch_of_several_catalogues(tmp_path, catalogue):
    import subprocess
    import sys

    from conftest import REPO, run, tool

    # A copy would be the same catalogue (catalogue_id): a second one is ingested afresh.
    fresh = tmp_path / "fresh.h5"
    from conftest import data_dir

    kinect = data_dir() / "kinect"
    run(
        [tool("mdreg-dataset"), "ingest", "--catalogue", fresh, "--scene", "milk"]
        + ["--a", kinect / "milk_cartoon_all_small_clorox.pcd", "--synthesize-b", "kinect", "--seed", "2"]
    )
    run([tool("mdreg-dataset"), "rotate", "--catalogue", fresh, "--rotations", "0", "--quiet"])
    out = tmp_path / "batch"
    r = batch_cli(catalogue, fresh, "--out", out, "--measures", "ORB,SIFT", "--scene", "milk", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert (out / "cat" / "results.h5").exists() and (out / "fresh" / "results.h5").exists()
    env = dict(os.environ, PYTHONPATH=str(REPO / "python"))
    for command in ("plot", "report"):
        p = subprocess.run(
            [sys.executable, "-m", "mdreg", command, f"{out}/", "--out", str(tmp_path / command)],
            capture_output=True,
            text=True,
            env=env,
        )
        assert p.returncode == 0, p.stderr
        for name in ("cat", "fresh"):
            assert any((tmp_path / command / name).iterdir()), (command, name, p.stdout)
    p = subprocess.run(
        [sys.executable, "-m", "mdreg", "plot", str(tmp_path), "--out", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert p.returncode == 2 and "nor subdirectories holding them" in p.stderr


def test_workers_run_one_thread_openmp_regions_inline(tmp_path, catalogue):
    """batch's workers evaluate through _core, which carries mdreg-eval's GOMP_parallel
    (eval/src/driver/omp_inline.cpp): PCL's kd-tree queries must bind to it, not to libgomp's, or
    every neighbour query pays libgomp's team barrier (tools/bench/python/bench_batch.py)."""
    import subprocess
    import sys

    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); from mdreg import _core as c\n"
        "ev = c.Evaluator(c.EvalOptions(run_measures='FPFH'), 1)\n"
        "ev.evaluate_sample(c.NativeCatalogue(sys.argv[2]), 'milk/rot_+030.00')\n"
    )
    log = tmp_path / "ld"
    env = dict(os.environ, LD_DEBUG="bindings", LD_DEBUG_OUTPUT=str(log))
    python_dir = os.path.join(os.path.dirname(mdreg.__file__), os.pardir)
    subprocess.run([sys.executable, "-c", script, python_dir, str(catalogue)], env=env, check=True)
    bindings = [
        line
        for f in tmp_path.glob("ld.*")
        for line in f.read_text().splitlines()
        if "`GOMP_parallel'" in line and "libpcl_kdtree" in line
    ]
    assert bindings, "PCL's kd-tree never called GOMP_parallel: the test no longer sees what it checks"
    assert all("_core" in line.split(" to ")[1] for line in bindings), bindings
