"""The evaluator from Python: options take their keys and defaults from C++, results match mdreg-eval."""

import math
import pickle
import tomllib

import numpy as np
import pytest

import mdreg
from conftest import run, tool


def flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        out.update(flatten(v, key) if isinstance(v, dict) else {key: v})
    return out


def test_options_come_from_cpp(core):
    dumped = flatten(tomllib.loads(run([tool("mdreg-eval"), "--dump-config"]).stdout))
    options = core.EvalOptions()
    assert sorted(core.EvalOptions.keys()) == sorted(dumped)
    for key, value in dumped.items():
        mine = options[key]
        if isinstance(value, float):
            assert math.isclose(mine, value, rel_tol=1e-9), key  # the TOML prints 12 digits
        else:
            assert mine == value, key
    assert repr(options) == "EvalOptions()  # the C++ defaults"


def test_options_kwargs_repr_errors(core):
    o = core.EvalOptions(ransac2d_threshold_px=0.5, vote={"vote_threshold_deg": 0.3}, run_measures="SIFT,MDv")
    assert o["ransac2d.threshold_px"] == 0.5 and o["vote.vote_threshold_deg"] == 0.3
    assert o == eval(repr(o), {"EvalOptions": core.EvalOptions})  # the repr is readable and complete
    assert "ransac2d_threshold_px=0.5" in repr(o)
    assert pickle.loads(pickle.dumps(o)) == o and core.EvalOptions.from_json(o.to_json()) == o
    o["ransac2d.threshold_px"] = "2.5"  # text is parsed as the field's type, as on the command line
    assert o["ransac2d.threshold_px"] == 2.5
    with pytest.raises(mdreg.Error, match="unknown evaluator option 'ransac2d_treshold_px'"):
        core.EvalOptions(ransac2d_treshold_px=1.0)
    # A key that moved into its descriptor's section says where it went, however it is written.
    for kw in (
        {"features2d": {"sift_features": 3}},
        {"features2d.orb_levels": 4},
        {"features3d.fpfh_radius_factor": 0.3},
        {"run": {"refine_max_depth_m": 2.0}},
    ):
        with pytest.raises(
            mdreg.Error,
            match="is now '(features2d.sift.features|features2d.orb.levels|features3d.fpfh.radius_factor"
            "|mdv_plus.refine_max_depth_m)'",
        ):
            core.EvalOptions(**kw)
    assert core.EvalOptions(features2d_sift_features=3)["features2d.sift.features"] == 3
    assert core.EvalOptions(features3d_fpfh_radius_factor=0.3)["features3d.fpfh.radius_factor"] == 0.3
    # The keyword form of a moved key names where it went too.
    with pytest.raises(mdreg.Error, match="is now 'mdv_plus.refine_max_depth_m'"):
        core.EvalOptions(run_refine_max_depth_m=2.0)
    with pytest.raises(mdreg.Error, match="is now 'md3dur.with_shot1344'"):
        core.EvalOptions(run_md3dur_with_shot1344=True)


def test_the_report_profile_comes_first_and_explicit_values_win():
    """run.profile sets the 2014 run's values; an explicit value wins whatever the order of the keys,
    as in mdreg-eval --config (EvalConfig::FromFile). from_dict sorted the keys, so run.profile came
    after match3d and reset its best_k to the report's 140."""
    core = mdreg._core
    for o in (
        core.EvalOptions(match3d_best_k=50, run_profile="report"),
        core.EvalOptions(run_profile="report", match3d_best_k=50),
        core.EvalOptions.from_dict({"match3d": {"best_k": 50}, "run": {"profile": "report"}}),
        core.EvalOptions.from_json(
            '{"features3d": {"profile": "adaptive"}, "match3d": {"best_k": 50}, "run": {"profile": "report"}}'
        ),
    ):
        assert o["run.profile"] == "report"
        assert o["match3d.best_k"] == 50
        assert o["ransac2d.threshold_px"] == 0.1  # the profile's, not given explicitly
    o = core.EvalOptions.from_json('{"features3d": {"profile": "adaptive"}, "run": {"profile": "report"}}')
    assert o["features3d.profile"] == "adaptive"
    # Round trip: what to_json wrote reads back to itself, profile and overrides alike.
    assert core.EvalOptions.from_json(o.to_json()) == o
    with pytest.raises(mdreg.Error, match="threshold_px = -1"):
        core.EvalOptions(ransac2d_threshold_px=-1.0)  # the C++ Check() names the field
    with pytest.raises(mdreg.Error, match="run.measures"):
        core.EvalOptions(run_measures="SIFT,NOPE")


def test_evaluate_sample_matches_mdreg_eval(core, catalogue, eval_results):
    sid = "milk/rot_+030.00"
    # The built-in measures only: descriptors another test registered in this process would be in "all".
    result = core.evaluate_sample(
        str(catalogue), sid, core.EvalOptions(run_measures=",".join(mdreg.MEASURES)), threads=2
    )
    assert result.id == sid and result.gt == "exact" and result.rotation_deg == 30.0
    assert [m.measure for m in result.measures] == list(mdreg.MEASURES)
    ev = mdreg.Results(eval_results)
    rows = ev.select(scene="milk", sample="rot_+030.00")
    for m, i in zip(result.measures, rows):
        assert m.measure_id == ev.rows["measure_id"][i] and m.status == ev.rows["status"][i]
        assert (m.correspondences, m.inliers, m.iterations) == (
            ev.rows["correspondences"][i],
            ev.rows["inliers"][i],
            ev.rows["iterations"][i],
        )
        if m.ok:  # bit-identical: seeds derive from (base seed, sample id, measure), not from the run
            assert m.computed_rotation_deg == ev.rows["computed_rotation_deg"][i]
            assert m.error_deg == ev.rows["error_deg"][i]
        assert np.array_equal(m.T_sample_from_a, ev.T_sample_from_a[i], equal_nan=True)
        assert np.array_equal(m.H_sample_from_a, ev.H_sample_from_a[i], equal_nan=True)
    clusters = result.mdv_clusters
    assert isinstance(clusters, list) and clusters and "mean_deg" in clusters[0]
    assert result.measure("MDv").details["clusters"] == clusters
    back = core.SampleResult.from_json(result.to_json())
    assert back.to_json() == result.to_json() and pickle.loads(pickle.dumps(result)).to_json() == result.to_json()
    # The same through a C++ Catalogue and a reusable Evaluator (the model side cached per scene).
    ev2 = core.Evaluator(core.EvalOptions(run_measures="SIFT,FPFH"), threads=1)
    r2 = ev2.evaluate_sample(core.NativeCatalogue(str(catalogue)), sid)
    assert [m.measure for m in r2.measures] == ["SIFT", "FPFH"]
    assert r2.measure("SIFT").computed_rotation_deg == result.measure("SIFT").computed_rotation_deg


def test_the_best_k_match_fractions_are_a_typed_field_that_survives_json(core, catalogue):
    """What the summary's mdreg.mma_bestk_* read back is a typed field of the row (issue 26), carried
    by the batch part JSON, and the details keep provenance only (no copy of a typed value); a part
    written before the field (the fractions only in the details) reads the same."""
    import json

    result = core.evaluate_sample(str(catalogue), "milk/rot_+030.00", core.EvalOptions(run_measures="SIFT,FPFH"))
    sift, fpfh = result.measure("SIFT"), result.measure("FPFH")
    assert len(sift.bestk_fraction_px) == 4 and 0 < sift.bestk_fraction_px[-1] <= 1 and fpfh.bestk_fraction_px == []
    assert sift.bestk_fraction_px == sorted(sift.bestk_fraction_px)  # within 1, 3, 5, 10 px
    for m in (sift, fpfh):
        assert not {"gt_match_fraction_px", "ir_gt", "ir_mutual"} & set(m.details), m.details.keys()
    assert fpfh.details["mutual_matches"] > 0 and 0 <= fpfh.ir_mutual <= 1
    back = core.SampleResult.from_json(result.to_json())
    assert back.measure("SIFT").bestk_fraction_px == sift.bestk_fraction_px
    old = json.loads(result.to_json())
    for m in old["measures"]:
        del m["bestk_fraction_px"]
        if m["measure"] == "SIFT":  # as the evaluator wrote them before the typed field
            m["details"]["gt_match_fraction_px"] = dict(zip(("1", "3", "5", "10"), sift.bestk_fraction_px))
    assert core.SampleResult.from_json(json.dumps(old)).measure("SIFT").bestk_fraction_px == sift.bestk_fraction_px


def test_evaluate_errors(core, catalogue):
    with pytest.raises(mdreg.Error, match="rot_\\+099.00"):
        core.evaluate_sample(str(catalogue), "milk/rot_+099.00")
    with pytest.raises(mdreg.Error, match="nowhere.h5"):
        core.evaluate_sample("/nowhere.h5", "milk/rot_+000.00")


def test_library_log_lines_stay_off_stdout(catalogue):
    # Issue 27: OpenCV writes its INFO lines (the TBB parallel backend's, OpenCL's) to stdout; a
    # process that imports mdreg._core and evaluates a sample prints nothing there itself.
    import os
    import subprocess
    import sys

    from conftest import REPO

    code = (
        "from mdreg import _core\n"
        f"r = _core.evaluate_sample({str(catalogue)!r}, 'milk/rot_+030.00', "
        "_core.EvalOptions(run_measures='SIFT,ORB,SHOT352'), 2)\n"
        "assert r.measure('SIFT').ok\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO / "python")),
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout == "", p.stdout
    assert "reference frame" not in p.stderr  # PCL's per-keypoint warnings are counted, not printed
