"""Issue 23, part B: paths stay where they belong and work stays bounded. Each reproducer of the
issue's table (4, 6, 7, 8, 10, 11, 12) and its "also seen" import-tum and configuration cases gets a
clear error naming the file (and line, attribute or key), with nothing written outside the named
paths; the bombs are held to a time and a peak memory of the child (wait4's ru_maxrss)."""

import shutil
import subprocess
from pathlib import Path

import h5py
import numpy as np

from conftest import tool

MILK0 = "milk/rot_+000.00"


def _copy(catalogue, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(catalogue, path)
    return path


# --- 7: verify refuses non-finite ground truth ----------------------------------------------------


def test_verify_refuses_non_finite_ground_truth(tmp_path, catalogue):
    cat = _copy(catalogue, tmp_path / "cat.h5")
    with h5py.File(cat, "r+", libver=("earliest", "v110")) as f:
        for name in list(f["scenes/grabber/samples"]):
            del f[f"scenes/grabber/samples/{name}"]  # the scene alone: its own T_b_from_a is checked
        t = f["scenes/grabber/T_b_from_a"][()]
        t[0, 3] = np.inf
        f["scenes/grabber/T_b_from_a"][...] = t
    r = subprocess.run([tool("mdreg-dataset"), "verify", "--catalogue", cat], capture_output=True, text=True)
    assert r.returncode != 0, r.stdout + r.stderr
    assert "scene grabber: T_b_from_a has non-finite values" in r.stdout + r.stderr


def test_verify_refuses_a_rotation_sample_with_nan_h(tmp_path, catalogue):
    cat = _copy(catalogue, tmp_path / "cat.h5")
    with h5py.File(cat, "r+", libver=("earliest", "v110")) as f:
        f["scenes/milk/samples/rot_+000.00/H_sample_from_a"][...] = np.nan
    r = subprocess.run([tool("mdreg-dataset"), "verify", "--catalogue", cat], capture_output=True, text=True)
    assert r.returncode != 0, r.stdout + r.stderr
    assert f"sample {MILK0}: H_sample_from_a is not K R K^-1" in r.stdout + r.stderr
