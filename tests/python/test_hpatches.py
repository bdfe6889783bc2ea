"""The hpatches protocol's curve (eval/METRICS.md "hpatches") through everything that reads results:
mdreg-eval writes it per row (results.h5 /rows/mma_mutual_px) and summarises it; mdreg.Results
reads it and refuses a corrupt one; mdreg.metrics summarises it with the same code; `score
--merge-into` carries it over unchanged.
"""

import csv
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

import mdreg
from mdreg import metrics

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def summary_rows(path):
    with open(os.path.join(path, "summary.csv"), newline="") as f:
        return {(r["kind"], r["gt"], r["measure"]): r for r in csv.DictReader(f)}


def test_two_d_rows_carry_the_curve_and_the_summary_is_its_mean(eval_results):
    r = mdreg.Results(eval_results)
    m = r.mma_mutual_px
    assert m.shape == (len(r), 10)
    names = r.rows["measure"]
    for name in ("SIFT", "SURF", "ORB", "BRISK"):
        rows = m[names == name]
        assert len(rows) and np.isfinite(rows).all(), name
        assert (np.diff(rows, axis=1) >= 0).all() and (rows >= 0).all() and (rows <= 1).all(), name
        assert rows[:, -1].mean() > 0.3, f"{name}: most mutual matches of a real frame are right within 10 px"
    for name in ("MD2dR", "FPFH", "SHOT352", "MD3dR", "MDv", "MDv+"):
        assert np.isnan(m[names == name]).all(), name
    # The summary's hpatches columns are the mean of the rows' curves (per kind and gt kind), and
    # mdreg.metrics gives the same from the rows.
    summary = summary_rows(eval_results)
    for (kind, gt, measure), row in summary.items():
        sel = (names == measure) & (r.rows["kind"] == kind) & (r.rows["gt"] == gt)
        if measure in ("SIFT", "ORB"):
            expect = m[sel].mean(axis=0)
            got = [float(row[f"hpatches.mma_{t}px"]) for t in range(1, 11)]
            assert got == pytest.approx(list(expect), abs=1e-6), (kind, gt, measure)
            pairs = [metrics.pair_record({"ok": True, "mma_mutual_px": c}, "s", "2d") for c in m[sel]]
            assert metrics.summarize("hpatches", pairs)["mma_3px"] == pytest.approx(expect[2], abs=1e-12)
        elif measure in ("FPFH", "MD2dR"):
            assert row["hpatches.mma_1px"] in ("", "nan"), (measure, row["hpatches.mma_1px"])


@pytest.mark.parametrize(
    "bad, words",
    [
        ([0.5] + [np.nan] * 9, "/rows/mma_mutual_px row"),
        ([2.0] * 10, "/rows/mma_mutual_px row"),
        (None, "expected float64"),
    ],
)
def test_a_corrupt_curve_is_refused_naming_it(eval_results, tmp_path, bad, words):
    out = tmp_path / "r"
    shutil.copytree(eval_results, out)
    with h5py.File(out / "results.h5", "a") as f:
        m = f["rows/mma_mutual_px"][()]
        if bad is None:
            del f["rows/mma_mutual_px"]
            f["rows/mma_mutual_px"] = m.astype(np.float32)
        else:
            m[0] = bad
            f["rows/mma_mutual_px"][...] = m
    with pytest.raises(mdreg.Error, match=words):
        mdreg.Results(out)


def test_pair_records_refuse_a_curve_that_is_not_fractions():
    with pytest.raises(ValueError, match=r"mma_mutual_px.*10 fractions"):
        metrics.summarize("hpatches", [{"scene": "s", "modality": "2d", "ok": True, "mma_mutual_px": [0.5] * 3}])


def test_score_merge_carries_the_curve(eval_results, catalogue, tmp_path):
    """An outside method merged into mdreg-eval's results keeps mdreg's rows' curves to the bit."""
    est = tmp_path / "est.csv"
    r = mdreg.Results(eval_results)
    i = int(np.argmax(r.rows["kind"] == "rotation"))
    sid = f"{r.rows['scene'][i]}/{r.rows['sample'][i]}"
    with open(est, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["sample", "method", "rotation_deg"])
        w.writerow([sid, "mine", "1.0"])
    out = tmp_path / "merged"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "mdreg",
            "score",
            "--catalogue",
            catalogue,
            "--estimates",
            est,
            "--out",
            out,
            "--merge-into",
            eval_results,
        ],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=os.path.join(REPO, "python")),
    )
    assert p.returncode == 0, p.stderr
    merged = mdreg.Results(out)
    keep = merged.rows["measure"] != "mine"
    np.testing.assert_array_equal(merged.mma_mutual_px[keep], r.mma_mutual_px)
    assert np.isnan(merged.mma_mutual_px[~keep]).all()
