"""mdreg.Results reads mdreg-eval's files: the HDF5 and CSV views agree, typed as documented."""

import json

import numpy as np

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
    assert len(r.sample_ids) == 2 * len(ROTATIONS)
    assert r.measures == list(mdreg.MEASURES)  # all twelve by default, in id order
    assert len(r) == 12 * len(r.sample_ids)
    assert r.T_sample_from_a.shape == (len(r), 4, 4) and r.H_sample_from_a.shape == (len(r), 3, 3)
    assert isinstance(r.config, dict) and r.config
    ok = r.rows["status"] == "ok"
    assert np.allclose(r.rows["abs_error_deg"][ok], np.abs(r.rows["error_deg"][ok]))
    mdv = r.select(measure="MDv")
    assert len(mdv) == len(r.sample_ids)
    assert any("clusters" in r.details[i] for i in mdv)
    # The summary recomputed in Python matches the C++ one (same quantile rule).
    from mdreg.results import summarize

    mine = summarize(r.rows)
    for name in ("gt", "measure", "samples", "failures"):
        assert list(mine[name]) == list(r.summary[name])
    for name in ("mean_abs_error_deg", "median_abs_error_deg", "p90_abs_error_deg", "max_abs_error_deg"):
        assert np.allclose(mine[name], r.summary[name], equal_nan=True), name
    df = r.to_pandas()
    assert df.shape[0] == len(r) and "abs_error_deg" in df.columns
    json.dumps(r.config)
