"""The per-row curves of results.h5 through everything that reads results: the hpatches protocol's
MMA at 1..10 px (/rows/mma_mutual_px, eval/METRICS.md "hpatches") and 3dmatch's IR at tau1 =
1..20 cm (/rows/ir_mutual_tau1, "3dmatch", the FMR over tau1). mdreg-eval writes them per row and
summarises them; mdreg.Results reads them and refuses a corrupt one; mdreg.metrics summarises them
with the same code; `score --merge-into` carries them over unchanged.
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


def test_three_d_rows_carry_their_ir_over_tau1_and_the_summary_is_its_fmr(eval_results):
    r = mdreg.Results(eval_results)
    c = r.ir_mutual_tau1
    assert c.shape == (len(r), 20)
    names = r.rows["measure"]
    for name in ("FPFH", "SHOT352", "SHOT1344"):
        sel = names == name
        rows = c[sel]
        assert len(rows) and np.isfinite(rows).all(), name
        assert (np.diff(rows, axis=1) >= 0).all() and (rows >= 0).all() and (rows <= 1).all(), name
        np.testing.assert_array_equal(rows[:, 9], r.rows["ir_mutual"][sel])  # tau1 = 0.1 m: ir_mutual
        assert rows[:, -1].mean() > rows[:, 0].mean(), name
    for name in ("SIFT", "MD2dR", "MD3dR", "MDv", "MDv+"):
        assert np.isnan(c[names == name]).all(), name
    # The summary's FMR over tau1: per scene the fraction of pairs with IR at tau1 above 0.05, then
    # the mean over scenes; mdreg.metrics gives the same from the rows, and 10 cm is the fmr.
    for (kind, gt, measure), row in summary_rows(eval_results).items():
        sel = (names == measure) & (r.rows["kind"] == kind) & (r.rows["gt"] == gt)
        if measure not in ("FPFH", "SHOT352"):
            continue
        scenes = r.rows["scene"][sel]
        for cm in (1, 5, 10, 20):
            expect = np.mean([(c[sel][scenes == s, cm - 1] > 0.05).mean() for s in sorted(set(scenes))])
            assert float(row[f"3dmatch.fmr_tau1_{cm}cm"]) == pytest.approx(expect, abs=1e-6), (kind, measure, cm)
        assert row["3dmatch.fmr_tau1_10cm"] == row["3dmatch.fmr"]
        pairs = [
            metrics.pair_record({"ok": True, "ir_mutual": v[9], "ir_mutual_tau1": v}, s, "3d")
            for v, s in zip(c[sel], scenes)
        ]
        got = metrics.summarize("3dmatch", pairs)
        assert got["fmr_tau1_5cm"] == pytest.approx(float(row["3dmatch.fmr_tau1_5cm"]), abs=1e-6)


CURVES = {"mma_mutual_px": 10, "ir_mutual_tau1": 20}


@pytest.mark.parametrize("name", CURVES)
@pytest.mark.parametrize("bad, words", [("half", "values in"), ("above", "values in"), ("float32", "expected float64")])
def test_a_corrupt_curve_is_refused_naming_it(eval_results, tmp_path, name, bad, words):
    out = tmp_path / "r"
    shutil.copytree(eval_results, out)
    n = CURVES[name]
    with h5py.File(out / "results.h5", "a") as f:
        m = f[f"rows/{name}"][()]
        if bad == "float32":
            del f[f"rows/{name}"]
            f[f"rows/{name}"] = m.astype(np.float32)
        else:
            m[0] = [0.5] + [np.nan] * (n - 1) if bad == "half" else [2.0] * n
            f[f"rows/{name}"][...] = m
    with pytest.raises(mdreg.Error, match=f"/rows/{name}.*" + words):
        mdreg.Results(out)


@pytest.mark.parametrize("name, protocol", [("mma_mutual_px", "hpatches"), ("ir_mutual_tau1", "3dmatch")])
def test_pair_records_refuse_a_curve_that_is_not_fractions(name, protocol):
    n = CURVES[name]
    for bad in ([0.5] * 3, [1.5] * n):
        with pytest.raises(ValueError, match=rf"{name}.*{n} fractions"):
            metrics.summarize(protocol, [{"scene": "s", "modality": "2d", "ok": True, name: bad}])


def test_score_merge_carries_the_curves(eval_results, catalogue, tmp_path):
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
    for name in CURVES:
        np.testing.assert_array_equal(getattr(merged, name)[keep], getattr(r, name))
        assert np.isnan(getattr(merged, name)[~keep]).all()
        assert np.isfinite(getattr(r, name)).any()
