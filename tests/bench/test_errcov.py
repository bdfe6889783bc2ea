"""tools/bench/real-motion/errcov.py: the mean products of rotation error vectors (eval/FUSION.md)."""

import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

from bench_helpers import ry

SCRIPT = Path(__file__).resolve().parents[2] / "tools" / "bench" / "real-motion" / "errcov.py"


def _write(tmp_path, errors_deg, gt=None):
    """Two pairs with ground truth ry(4) and ry(-2) (or `gt`, {scene: R_b_from_a}, of a catalogue
    already written); each measure's rotation is the ground truth's times its own yaw error."""
    if gt is None:
        gt = {"p0": ry(4.0), "p1": ry(-2.0)}
        with h5py.File(tmp_path / "cat.h5", "w") as c:
            c.attrs["schema"], c.attrs["schema_version"] = "mdreg.catalogue", 2
            for s, R in gt.items():
                T = np.eye(4)
                T[:3, :3] = R
                c.create_dataset(f"scenes/{s}/T_b_from_a", data=T)
    rows = [(m, s, e) for m, per_pair in errors_deg.items() for s, e in zip(gt, per_pair)]
    with h5py.File(tmp_path / "results.h5", "w") as f:
        T = np.tile(np.eye(4), (len(rows), 1, 1))
        for i, (_, s, e) in enumerate(rows):
            T[i, :3, :3] = gt[s] @ ry(e)
        f["rows/T_sample_from_a"] = T
        f["rows/measure"] = np.array([m for m, _, _ in rows], dtype=object).astype("S")
        f["rows/scene"] = np.array([s for _, s, _ in rows], dtype=object).astype("S")
        f["rows/status"] = np.array([b"ok"] * len(rows))


def test_products_of_the_error_vectors(tmp_path):
    _write(tmp_path, {"A": [0.3, -0.1], "B": [0.2, 0.1]})
    _check_products(tmp_path)


def _check_products(tmp_path):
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


def test_a_version_3_catalogue_is_read_through_its_checked_links(tmp_path):
    """A catalogue as mdreg-dataset writes it (version 3: an index and parts): the ground truth is
    its scenes' T_b_from_a; an index whose link leaves the catalogue is refused, naming the link."""
    repo = Path(__file__).resolve().parents[2]
    ds = Path(os.environ.get("MDREG_BIN") or repo / "build" / "bin") / "mdreg-dataset"
    pcd = Path(os.environ.get("MDREG_DATA") or repo.parent / "shared" / "data") / "kinect" / "grabber_sequences" / "pcd"
    frames = sorted(pcd.glob("*.pcd"))
    for s, (a, b) in {"p0": frames[:2], "p1": frames[1:3]}.items():
        subprocess.run([ds, "ingest", "--catalogue", tmp_path / "cat.h5", "--scene", s, "--a", a, "--b", b], check=True)
    with h5py.File(tmp_path / "cat.h5", "r") as c:
        assert c.attrs["schema_version"] == 3
        gt = {s: c["scenes"][s]["T_b_from_a"][()][:3, :3] for s in ("p0", "p1")}  # h5py follows the links
    _write(tmp_path, {"A": [0.3, -0.1], "B": [0.2, 0.1]}, gt=gt)
    _check_products(tmp_path)  # the products of the first test: the ground truth was each scene's
    cmd = [sys.executable, str(SCRIPT), str(tmp_path / "cat.h5"), str(tmp_path / "results.h5"), "--measures", "A,B"]
    with h5py.File(tmp_path / "cat.h5", "r+") as c:
        del c["scenes/p1"]
        c["scenes/p1"] = h5py.ExternalLink(str(tmp_path / "elsewhere.h5"), "/")
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode != 0 and "/scenes/p1: is an external link to the file '/" in r.stderr, r.stderr


def test_a_version_2_link_out_of_the_file_is_refused(tmp_path):
    """Versions 1 and 2 keep everything in the one file: an external link there is refused, naming
    it, before it is followed."""
    _write(tmp_path, {"A": [0.3, -0.1], "B": [0.2, 0.1]})
    with h5py.File(tmp_path / "cat.h5", "r+") as c:
        c["scenes/p1/T_b_from_a_elsewhere"] = h5py.ExternalLink(str(tmp_path / "missing.h5"), "/x")
    cmd = [sys.executable, str(SCRIPT), str(tmp_path / "cat.h5"), str(tmp_path / "results.h5"), "--measures", "A,B"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode != 0 and "/scenes/p1/T_b_from_a_elsewhere: is an external link" in r.stderr, r.stderr
