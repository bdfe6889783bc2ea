"""Plugins cannot take a batch down (eval/PLUGINS.md "What a failing plugin costs"): a Python plugin that
segfaults, calls os._exit or hangs, and a C++ plugin that segfaults, cost only their own rows (failed,
with the reason); every other measure's rows equal mdreg-eval's without plugins and no sample is lost
(no KilledWorker). A TERM while a plugin hangs ends the batch within a few seconds, exit 130, with the
finished samples kept."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import mdreg
from conftest import rows_of

HERE = Path(__file__).resolve().parent
BAD_2D = ["pysegv=plugin_examples:segfaults", "pyexit=plugin_examples:exits", "pyhang=plugin_examples:hangs"]
BAD_3D = ["pysegv3=plugin_examples:segfaults_3d"]
TIMEOUT_S = 2


@pytest.fixture(scope="module")
def bad_batch(tmp_path_factory, catalogue, core):
    from conftest import bin_dir

    from mdreg.batch import run_batch

    os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])
    os.environ["MDREG_BAD_PLUGIN_CALLS"] = "all"  # the C++ SEGV plugin crashes on every call
    os.environ["MDREG_BAD_PLUGIN_DIR"] = str(tmp_path_factory.mktemp("calls"))
    out = tmp_path_factory.mktemp("bad-batch")
    t0 = time.perf_counter()
    report = run_batch(
        [str(catalogue)],
        str(out),
        workers=1,
        threads=2,
        progress=False,
        settings=[
            "run.measures=SIFT,FPFH,SEGV,pysegv,pyexit,pyhang,pysegv3",
            f"run.plugin_timeout_s={TIMEOUT_S}",
        ],
        plugins=[str(bin_dir().parent / "lib" / "libmdreg_bad_segv_plugin.so")],
        plugins2d=BAD_2D,
        plugins3d=BAD_3D,
    )
    return report, mdreg.Results(str(out)), time.perf_counter() - t0


@pytest.mark.parametrize(
    "name, reason",
    [
        ("pysegv", "plugin pysegv crashed (signal 11 SIGSEGV)"),
        ("pyexit", "plugin pyexit exited with status 0"),
        ("pyhang", f"plugin pyhang timed out after {TIMEOUT_S} s (run.plugin_timeout_s)"),
        ("pysegv3", "plugin pysegv3 crashed (signal 11 SIGSEGV)"),
        ("SEGV", "plugin SEGV crashed (signal 11 SIGSEGV)"),
    ],
)
def test_a_plugin_that_crashes_exits_or_hangs_fails_its_own_rows(bad_batch, catalogue, name, reason):
    report, results, _ = bad_batch
    assert not report.failed, report.failed  # no sample lost to a dead worker
    rows = rows_of(results, name)
    assert sorted(rows) == sorted(mdreg.Catalogue(catalogue).sample_ids())
    for r in rows.values():
        assert r["status"] == "failed" and reason in r["reason"], r["reason"]


def test_the_other_measures_rows_are_those_of_a_run_without_plugins(bad_batch, eval_results):
    _, results, seconds = bad_batch
    plain = mdreg.Results(str(eval_results))
    for name in ("SIFT", "FPFH"):
        a, b = rows_of(results, name), rows_of(plain, name)
        assert a.keys() == b.keys() and a
        for sid in a:
            for col in ("computed_rotation_deg", "error_deg", "inliers", "correspondences", "status", "rre_deg"):
                same = a[sid][col] == b[sid][col] or (np.isnan(a[sid][col]) and np.isnan(b[sid][col]))
                assert same, (name, sid, col, a[sid][col], b[sid][col])
    print(f"batch with five failing plugins: {seconds:.1f} s")


def test_term_while_a_plugin_hangs_ends_the_batch_and_keeps_what_finished(tmp_path, catalogue):
    from conftest import REPO

    out = tmp_path / "b"
    calls = tmp_path / "calls"
    cmd = [sys.executable, "-m", "mdreg", "batch", str(catalogue), "--out", str(out), "--workers", "1"]
    cmd += ["--threads", "1", "--no-progress", "--measures", "SIFT,late", "--plugin2d"]
    cmd += ["late=plugin_examples:hangs_from_third_call"]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "python"), str(HERE)]), MDREG_TEST_CALLS=str(calls))
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not (calls.exists() and len(calls.read_text()) >= 3):
        time.sleep(0.1)
    assert calls.exists() and len(calls.read_text()) >= 3, "the plugin never reached its hanging call"
    time.sleep(1)  # inside the hanging call
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=60)
    took = time.monotonic() - t0
    assert p.returncode == 130, (p.returncode, stderr)
    assert took < 10, f"TERM took {took:.1f} s"
    assert "interrupted" in stderr and "Traceback" not in stderr, stderr
    parts = list((out / "parts").rglob("*.json"))
    assert len(parts) == 1, parts  # the first sample; the second hung
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", "hangs_from_third_call"], capture_output=True, text=True).stdout.split()
    assert not left, f"plugin workers outlived the batch: {left}"
    print(f"TERM to exit: {took:.2f} s")
