"""tools/bench/real-motion/errcov.py: the mean products of rotation error vectors (eval/FUSION.md)."""

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from bench_helpers import ry

SCRIPT = Path(__file__).resolve().parents[2] / "tools" / "bench" / "real-motion" / "errcov.py"


def _write(tmp_path, errors_deg):
    """Two pairs with ground truth ry(4) and ry(-2); each measure off by its own yaw error per pair."""
    gt = {"p0": 4.0, "p1": -2.0}
    with h5py.File(tmp_path / "cat.h5", "w") as c:
        for s, yaw in gt.items():
            T = np.eye(4)
            T[:3, :3] = ry(yaw)
            c.create_dataset(f"scenes/{s}/T_b_from_a", data=T)
    rows = [(m, s, e) for m, per_pair in errors_deg.items() for s, e in zip(gt, per_pair)]
    with h5py.File(tmp_path / "results.h5", "w") as f:
        T = np.tile(np.eye(4), (len(rows), 1, 1))
        for i, (_, s, e) in enumerate(rows):
            T[i, :3, :3] = ry(gt[s] + e)
        f["rows/T_sample_from_a"] = T
        f["rows/measure"] = np.array([m for m, _, _ in rows], dtype=object).astype("S")
        f["rows/scene"] = np.array([s for _, s, _ in rows], dtype=object).astype("S")
        f["rows/status"] = np.array([b"ok"] * len(rows))


def test_products_of_the_error_vectors(tmp_path):
    _write(tmp_path, {"A": [0.3, -0.1], "B": [0.2, 0.1]})
    out = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path / "cat.h5"), str(tmp_path / "results.h5"), "--measures", "A,B"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    lines = {l.split()[0]: [float(x) for x in l.split()[1:]] for l in out.splitlines()[2:4]}
    # yaw errors about one axis: the products are those of the signed angles, averaged over pairs
    np.testing.assert_allclose(lines["A"], [(0.09 + 0.01) / 2, (0.06 - 0.01) / 2], atol=1e-4)
    np.testing.assert_allclose(lines["B"], [(0.06 - 0.01) / 2, (0.04 + 0.01) / 2], atol=1e-4)
    assert "over 2 pairs" in out


def test_one_measure_is_refused(tmp_path):
    _write(tmp_path, {"A": [0.3, -0.1]})
    r = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path / "cat.h5"), str(tmp_path / "results.h5"), "--measures", "A"],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "at least two" in r.stderr
