"""mdreg.Results reads mdreg-eval's files: the HDF5 and CSV views agree, typed as documented."""

import json
import shutil

import h5py
import numpy as np
import pytest

import mdreg
from conftest import ROTATIONS


def test_h5_and_csv_agree(eval_results, catalogue):
    h5 = mdreg.Results(eval_results, catalogue=catalogue)
    csv = mdreg.Results(eval_results / "results.csv")
    assert h5.path.endswith("results.h5") and len(h5) == len(csv) > 0
    for name in ("scene", "sample", "gt", "measure", "status", "reason"):
        assert list(h5.rows[name]) == list(csv.rows[name]), name
    for name in ("measure_id", "correspondences", "inliers", "iterations"):
        assert np.array_equal(h5.rows[name], csv.rows[name]), name
        assert h5.rows[name].dtype == np.int64
    # The CSV rounds reals (6 decimals for angles, 4 for rates and seconds); the HDF5 file does not.
    for name, tol in (
        ("rotation_deg", 1e-4),
        ("computed_rotation_deg", 1e-6),
        ("error_deg", 1e-6),
        ("abs_error_deg", 1e-6),
        ("inlier_rate", 1e-4),
        ("seconds", 1e-4),
    ):
        a, b = h5.rows[name], csv.rows[name]
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        assert np.allclose(a[~np.isnan(a)], b[~np.isnan(b)], atol=tol, rtol=0), name
    for name in ("measure", "samples", "failures"):
        assert list(h5.summary[name]) == list(csv.summary[name])


def test_contents(eval_results, catalogue):
    r = mdreg.Results(eval_results)
    with mdreg.Catalogue(catalogue) as cat:
        assert r.catalogue_id == cat.catalogue_id
        assert r.sample_ids == cat.sample_ids()
    # Per scene one sample per rotation, and the captured grabber pair's own sample (kind pair).
    kinds = dict(zip(r.rows["scene"] + "/" + r.rows["sample"], r.rows["kind"]))
    assert len(r.sample_ids) == 2 * len(ROTATIONS) + 1 and kinds["grabber/pair"] == "pair"
    assert sorted(set(kinds.values())) == ["pair", "pair_rotation", "rotation"]
    assert r.measures == list(mdreg.MEASURES)  # all twelve by default, in id order
    assert len(r) == 12 * len(r.sample_ids)
    assert r.T_sample_from_a.shape == (len(r), 4, 4) and r.H_sample_from_a.shape == (len(r), 3, 3)
    assert isinstance(r.config, dict) and r.config
    ok = r.rows["status"] == "ok"
    # A pair sample has no reference angle (rotation_deg, reference_angle_deg NaN): no angle error.
    angled = ok & (r.rows["kind"] != "pair")
    assert angled.any() and np.isfinite(r.rows["error_deg"][angled]).all()
    assert np.allclose(r.rows["abs_error_deg"][angled], np.abs(r.rows["error_deg"][angled]))
    assert np.isnan(r.rows["error_deg"][r.rows["kind"] == "pair"]).all()
    mdv = r.select(measure="MDv")
    assert len(mdv) == len(r.sample_ids)
    assert any("clusters" in r.details[i] for i in mdv)
    df = r.to_pandas()
    assert df.shape[0] == len(r) and "abs_error_deg" in df.columns
    json.dumps(r.config)


def test_pair_sample_is_scored_in_se3(eval_results, catalogue):
    """grabber/pair (B as captured, kind pair) has no angle or homography: every measure's row is
    scored in SE(3) against T_sample_from_a = T_b_from_a, with finite RRE and RTE where it is ok."""
    with mdreg.Catalogue(catalogue) as cat:
        s = cat.load_sample("grabber/pair")
        T_b_from_a = cat.scene("grabber").T_b_from_a
    assert s.kind == "pair" and np.array_equal(s.T_sample_from_a, T_b_from_a)
    assert np.isnan(s.H_sample_from_a).all() and np.isnan(s.rotation_deg) and np.isnan(s.reference_angle_deg)
    r = mdreg.Results(eval_results)
    rows = r.select(scene="grabber", sample="pair")
    assert sorted(r.rows["measure"][i] for i in rows) == sorted(mdreg.MEASURES)
    assert {r.rows["kind"][i] for i in rows} == {"pair"} and {r.rows["gt"][i] for i in rows} == {"estimated"}
    ok = [i for i in rows if r.rows["status"][i] == "ok"]
    assert len(ok) >= len(rows) // 2, [(r.rows["measure"][i], r.rows["reason"][i]) for i in rows]
    for i in ok:
        assert np.isfinite(r.rows["rre_deg"][i]) and np.isfinite(r.rows["rte_m"][i]), r.rows["measure"][i]
        assert np.isfinite(r.T_sample_from_a[i]).all(), r.rows["measure"][i]
    # The consensus lands on the captured motion (eval/METRICS.md: RR at 15 deg / 30 cm).
    (mdv,) = [i for i in rows if r.rows["measure"][i] == "MDv+"]
    assert r.rows["status"][mdv] == "ok" and r.rows["rre_deg"][mdv] < 15 and r.rows["rte_m"][mdv] < 0.3


def test_results_without_their_summary_are_summarised_by_mdreg_evals_own_code(eval_results, tmp_path):
    """A results.h5 without /summary, or a results.csv without summary.csv, reads with the summary
    mdreg-eval's Summarize computes (mdreg._core.summarize_results, mdreg.metrics's protocols): the
    same as the file's own, to the bit from results.h5; from results.csv, whose rows have no estimates'
    matrices, the columns that need no pose."""
    own = mdreg.Results(eval_results)
    h5 = tmp_path / "h5"
    h5.mkdir()
    shutil.copy(eval_results / "results.h5", h5 / "results.h5")
    with h5py.File(h5 / "results.h5", "a") as f:
        del f["summary"]
    again = mdreg.Results(h5).summary
    assert set(again) == set(own.summary)
    for name, column in own.summary.items():
        if column.dtype.kind == "f":
            assert np.array_equal(column, again[name], equal_nan=True), name
        else:
            assert list(column) == list(again[name]), name
    csv_only = tmp_path / "csv"
    csv_only.mkdir()
    shutil.copy(eval_results / "results.csv", csv_only / "results.csv")
    from_csv = mdreg.Results(csv_only).summary
    for name in ("kind", "gt", "measure", "samples", "failures"):
        assert list(from_csv[name]) == list(own.summary[name]), name
    for name in ("mean_abs_error_deg", "median_abs_error_deg", "p90_abs_error_deg", "max_abs_error_deg"):
        assert np.allclose(from_csv[name], own.summary[name], equal_nan=True, rtol=0, atol=1e-6), name
    pair = [i for i, k in enumerate(own.summary["kind"]) if k == "pair"]
    assert pair and all(np.isfinite(own.summary["mdreg.rr_1deg_2cm"][i]) for i in pair)
    assert all(np.isnan(from_csv["auc.auc_5deg"][i]) for i in pair)  # no pose in a results.csv


def test_rows_read_back_natively_and_written_again_are_the_same_rows(eval_results, catalogue, tmp_path, core):
    """mdreg.score.sample_results (the native reader of the writer's columns, issue 26) gives back
    SampleResults that mdreg's writer turns into the same rows, every column, matrix and curve to the
    bit; it refuses rows that are not the writer's, naming the file, the column and the row."""
    from mdreg.score import sample_results

    own = mdreg.Results(eval_results)
    samples = sample_results(core, own)
    assert len(samples) == len(set(zip(own.rows["scene"], own.rows["sample"])))
    with mdreg.Catalogue(catalogue) as cat:
        catalogue_id = cat.catalogue_id
    out = tmp_path / "again"
    core.write_results(str(out), samples, str(catalogue), catalogue_id, core.EvalOptions(), 2, "", shared=False)
    again = mdreg.Results(out)
    assert set(again.rows) == set(own.rows)
    for name, column in own.rows.items():
        if column.dtype.kind == "f":
            assert np.array_equal(column, again.rows[name], equal_nan=True), name
        else:
            assert list(column) == list(again.rows[name]), name
    for name in ("T_sample_from_a", "H_sample_from_a", "mma_mutual_px", "ir_mutual_tau1", "bestk_fraction_px"):
        assert np.array_equal(getattr(own, name), getattr(again, name), equal_nan=True), name
    assert again.details == own.details
    rows = dict(own.rows)
    bad = [
        ({k: v for k, v in rows.items() if k != "measure"}, r"no /rows/measure"),
        (dict(rows, inliers=rows["inliers"] + 0.5), r"/rows/inliers row 0 is .*expected an integer"),
        (dict(rows, inliers=-rows["inliers"] - 1), r"/rows/inliers row 0 is .*expected an integer"),
        (dict(rows, status=np.array(["maybe"] * len(own), dtype=object)), r"/rows/status row 0 is 'maybe'"),
        (dict(rows, gt=np.array(["guessed"] * len(own), dtype=object)), r"row 0: .*guessed"),
        (dict(rows, seconds=rows["seconds"][:-1]), r"/rows/seconds has \d+ rows"),
        (dict(rows, measure=np.array([1] * len(own), dtype=object)), r"/rows/measure holds 1, expected strings"),
    ]
    for columns, words in bad:
        with pytest.raises(mdreg.Error, match=r"results.h5: " + words):
            core.sample_results_from_rows(own.path, columns, own.T_sample_from_a, own.H_sample_from_a, {}, own.details)
    curves = {"ir_mutual_tau1": own.ir_mutual_tau1[:, :10]}  # a curve of the wrong width
    with pytest.raises(mdreg.Error, match=r"/rows/ir_mutual_tau1 row \d+: expected none \(all NaN\) or 20 fractions"):
        core.sample_results_from_rows(own.path, rows, None, None, curves, None)
    nan_details = [dict(d, bad=float("nan")) for d in own.details]
    with pytest.raises(mdreg.Error, match=r"/rows/details_json row 0: not JSON"):
        core.sample_results_from_rows(own.path, rows, None, None, {}, nan_details)
    moved = dict(rows, rotation_deg=rows["rotation_deg"].copy())
    moved["rotation_deg"][1] += 1.0  # the second row of the first sample disagrees with the first
    assert rows["sample"][0] == rows["sample"][1]
    with pytest.raises(mdreg.Error, match=r"row 1 of sample .* disagrees"):
        core.sample_results_from_rows(own.path, moved, None, None, {}, None)
