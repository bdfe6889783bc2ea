"""Python descriptor plugins end to end through `batch`: numpy-only 2D and 3D descriptors scored and
voting like the built-ins, and plugins that raise or return bad shapes, dtypes or NaN keypoints giving
failed rows with their own message while the run goes on."""

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

import mdreg
from conftest import rows_of

HERE = Path(__file__).resolve().parent
PLUGINS_2D = [
    "harris=plugin_examples:harris_rings",
    "raiser=plugin_examples:raises",
    "shape2d=plugin_examples:wrong_shape",
    "dtype2d=plugin_examples:wrong_dtype",
    "nan2d=plugin_examples:nan_keypoints",
]
PLUGINS_3D = ["shape3d=plugin_examples:local_shape", "rows3d=plugin_examples:wrong_rows_3d"]
NAMES = ["harris", "raiser", "shape2d", "dtype2d", "nan2d", "shape3d", "rows3d"]


@pytest.fixture(scope="module")
def plugin_batch(tmp_path_factory, catalogue, core):
    from mdreg.batch import run_batch

    # The workers import the plugin module by name, as a user's would from their PYTHONPATH.
    os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])
    out = tmp_path_factory.mktemp("plugin-batch")
    report = run_batch(
        [str(catalogue)],
        str(out),
        workers=2,
        threads=1,
        progress=False,
        settings=["run.measures=SIFT,FPFH,MDv,MDv+," + ",".join(NAMES)],
        plugins2d=PLUGINS_2D,
        plugins3d=PLUGINS_3D,
    )
    assert not report.failed, report.failed
    return out, mdreg.Results(str(out))


def test_plugins_get_ids_from_100_in_order_and_are_recorded(plugin_batch):
    out, results = plugin_batch
    ids = {name: {int(r["measure_id"]) for r in rows_of(results, name).values()} for name in NAMES}
    first = min(min(v) for v in ids.values())
    assert first >= 100
    assert [ids[n] for n in NAMES] == [{first + i} for i in range(len(NAMES))], ids
    recorded = results.config["plugins"]
    assert [p["name"] for p in recorded] == NAMES
    sha = hashlib.sha256((HERE / "plugin_examples.py").read_bytes()).hexdigest()
    for p in recorded:
        prov = p["provenance"]
        assert (
            prov["module"] == "plugin_examples"
            and prov["sha256"] == sha
            and prov["path"].endswith("plugin_examples.py")
        )
    assert recorded[0]["provenance"]["function"] == "harris_rings" and recorded[0]["modality"] == "2D"
    assert recorded[5]["modality"] == "3D"


def test_a_working_2d_and_3d_plugin_are_scored_and_vote(plugin_batch, catalogue):
    _, results = plugin_batch
    harris = rows_of(results, "harris")
    shape3d = rows_of(results, "shape3d")
    ids = mdreg.Catalogue(catalogue).sample_ids()
    assert sorted(harris) == sorted(shape3d) == sorted(ids)  # every sample of the fixture
    # B of the milk scene is A with fresh Kinect noise: at 0 and 30 deg the motion is exact.
    for sid in ("milk/rot_+000.00", "milk/rot_+030.00"):
        assert harris[sid]["status"] == "ok", harris[sid]["reason"]
        assert abs(harris[sid]["error_deg"]) < 1.0, harris[sid]
    assert shape3d["milk/rot_+000.00"]["status"] == "ok", shape3d["milk/rot_+000.00"]["reason"]
    assert abs(shape3d["milk/rot_+000.00"]["error_deg"]) < 1.0
    i = results.select(measure="MDv+", sample="rot_+030.00", scene="milk")[0]
    voters = [v["measure"] for v in results.details[i]["votes"]]  # MDv+ lists the votes it counted
    assert "harris" in voters, voters
    assert results.rows["status"][i] == "ok" and abs(results.rows["error_deg"][i]) < 0.05


@pytest.mark.parametrize(
    "name, message",
    [
        ("raiser", "raiser raised ValueError: this plugin always fails"),
        ("shape2d", "shape2d: keypoints must be (N, 2) float32, got (10, 3) float32"),
        ("dtype2d", "dtype2d: keypoints must be (N, 2) float32, got (10, 2) float64"),
        ("nan2d", "nan2d: keypoint 2 is not finite"),
        ("rows3d", "rows3d: descriptors must be (K, D) float32 with K = "),
    ],
)
def test_a_failing_plugin_gives_failed_rows_with_its_message(plugin_batch, catalogue, name, message):
    _, results = plugin_batch
    rows = rows_of(results, name)
    assert sorted(rows) == sorted(mdreg.Catalogue(catalogue).sample_ids())  # every sample, every kind
    for r in rows.values():
        assert r["status"] == "failed" and message in r["reason"], r["reason"]


def test_failing_plugins_do_not_change_the_built_ins(plugin_batch, eval_results):
    """SIFT and FPFH rows are the same as mdreg-eval's without any plugin."""
    _, results = plugin_batch
    plain = mdreg.Results(str(eval_results))
    for name in ("SIFT", "FPFH"):
        a, b = rows_of(results, name), rows_of(plain, name)
        assert a.keys() == b.keys()
        for sid in a:
            for col in ("computed_rotation_deg", "inliers", "correspondences", "status"):
                assert a[sid][col] == b[sid][col] or (np.isnan(a[sid][col]) and np.isnan(b[sid][col])), (name, sid, col)


def test_a_rerun_with_other_plugins_is_refused(plugin_batch, catalogue):
    from mdreg.batch import run_batch

    out, _ = plugin_batch
    with pytest.raises(mdreg.Error, match="another configuration"):
        run_batch(
            [str(catalogue)],
            str(out),
            workers=1,
            threads=1,
            progress=False,
            settings=["run.measures=SIFT,harris"],
            plugins2d=PLUGINS_2D[:1],
        )


def test_registration_is_strict(core):
    import plugin_examples

    with pytest.raises(mdreg.Error, match="is taken by a built-in"):
        mdreg.register_descriptor2d("sift", plugin_examples.harris_rings)
    with pytest.raises(mdreg.Error, match="not valid"):
        mdreg.register_descriptor2d("bad name", plugin_examples.harris_rings)
    with pytest.raises(mdreg.Error, match="not valid"):
        mdreg.register_descriptor3d("123", plugin_examples.local_shape)
    with pytest.raises(mdreg.Error, match="not callable"):
        mdreg.register_descriptor2d("notfn", 42)
    with pytest.raises(mdreg.Error, match="expected NAME=module:function"):
        from mdreg.plugins import parse_spec

        parse_spec("nameonly", "2d")
    # The same function again keeps its id; another function under the same name is refused.
    a = mdreg.register_descriptor2d("again", plugin_examples.harris_rings)
    assert mdreg.register_descriptor2d("again", plugin_examples.harris_rings) == a
    with pytest.raises(mdreg.Error, match="is taken by a plugin"):
        mdreg.register_descriptor2d("again", plugin_examples.raises)
    assert [m["name"] for m in mdreg.measures()][:12] == list(mdreg.MEASURES)


def test_fusion_exclude_keeps_a_plugin_out_of_the_votes(core, catalogue):
    import plugin_examples

    mdreg.register_descriptor2d("harris_x", plugin_examples.harris_rings)
    cat = core.NativeCatalogue(str(catalogue))
    opts = core.EvalOptions(run_measures="harris_x,MDv,MDv+", run_fusion_exclude="harris_x")
    r = core.Evaluator(opts, 2).evaluate_sample(cat, "milk/rot_+030.00")
    assert r.measure("harris_x").ok
    for name in ("MDv", "MDv+"):
        d = r.measure(name).details
        assert "harris_x" not in [v["measure"] for v in d["votes"]] and d["excluded_from_votes"] == ["harris_x"]
    with pytest.raises(mdreg.Error, match="run.fusion_exclude: unknown measure 'nope'"):
        core.Evaluator(core.EvalOptions(run_fusion_exclude="nope"), 1)
