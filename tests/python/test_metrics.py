"""mdreg.metrics, the bound metrics module (eval/include/mdreg/metrics.hpp): the protocols' reference
numbers through Python (tests/eval/protocols_test.cpp holds them all, with how they were made), and
strict input checks."""

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import run, tool

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "eval" / "reference"))
import fixture  # noqa: E402  the conformance fixture, made the same way as in protocols_test.cpp

import mdreg  # noqa: E402
import mdreg.metrics as metrics  # noqa: E402
import mdreg.results  # noqa: E402


def test_protocols_are_listed_with_their_reference_and_columns():
    by = {p["name"]: p for p in metrics.protocols()}
    assert list(by) == ["mdreg", "auc", "imc", "3dmatch", "hpatches"] and metrics.version == 2
    assert "ddcf11f42e7e0732a0c4607648f9448ea8d73590" in by["auc"]["reference"]
    assert by["auc"]["parameters"]["thresholds_deg"] == [5.0, 10.0, 20.0]
    assert by["3dmatch"]["columns"][0] == "rr" and "maa_10deg" in by["imc"]["columns"]


def test_superglue_errors_and_auc_match_the_reference():
    pairs = fixture.pose_pairs()
    errors = [metrics.superglue_pose_error_deg(Te, Tg) if Te is not None else np.inf for _, Tg, Te in pairs]
    assert errors[0] == pytest.approx(10.298185975816656, abs=1e-9)
    assert metrics.pose_auc(errors, [5, 10, 20]) == pytest.approx(
        [0.21348121490952976, 0.4401387384313581, 0.6537529420184567], abs=1e-9
    )
    assert metrics.pose_auc([5.0, 10.0, 0.5, np.inf, 20.0, 7.25, 5.0], [5, 10, 20]) == pytest.approx(
        [0.1357142857142857, 0.3696428571428571, 0.5517857142857143], abs=1e-9
    )


def test_imc_and_3dmatch_match_the_reference():
    pairs = fixture.pose_pairs()
    records = []
    for i, (scene, Tg, Te) in enumerate(pairs):
        rec = {"scene": scene, "ok": Te is not None, "pose": Te is not None, "overlap": 0.05 if i % 5 == 2 else 0.5}
        if Te is not None:
            rec["imc_error_deg"] = metrics.imc_pose_error_deg(Te, Tg)
            info = metrics.information_matrix(fixture.correspondences(i))
            rec["info_error_m2"] = metrics.information_error_m2(Te, Tg, info)
        records.append(rec)
    imc = metrics.summarize("imc", records)
    assert imc["maa_5deg"] == pytest.approx(0.20363636363636364, abs=1e-9)
    assert imc["maa_10deg"] == pytest.approx(0.43954545454545463, abs=1e-9)
    assert metrics.summarize("3dmatch", records)["rr"] == pytest.approx(0.8396825396825397, abs=1e-9)
    # The boundary: exactly 0.2^2 registers (<=).
    off = np.eye(4)
    off[0, 3] = 0.2
    p = metrics.information_error_m2(off, np.eye(4), metrics.information_matrix(fixture.correspondences(98, 1)))
    assert p == 0.2**2
    assert metrics.summarize("3dmatch", [{"scene": "e", "ok": True, "pose": True, "info_error_m2": p}])["rr"] == 1.0


def test_bad_inputs_are_refused_naming_what_is_wrong():
    with pytest.raises(ValueError, match="unknown metrics protocol 'kitti'.*mdreg, auc, imc, 3dmatch, hpatches"):
        metrics.summarize("kitti", [])
    with pytest.raises(ValueError, match=r"pairs\[0\]: unknown key 'rre'"):
        metrics.summarize("mdreg", [{"rre": 1.0}])
    with pytest.raises(ValueError, match=r"pairs\[0\]\['modality'\]"):
        metrics.summarize("mdreg", [{"modality": "4d"}])
    with pytest.raises(Exception, match="T_est"):
        metrics.imc_pose_error_deg(np.eye(3), np.eye(4))
    assert metrics.translation_error_m([1, 2, 2], [0, 0, 0]) == 3.0
    with pytest.raises(Exception, match="t_gt"):
        metrics.translation_error_m([1, 2, 2], [0, 0])
    with pytest.raises(Exception, match="correspondences"):
        metrics.information_matrix(np.zeros((4, 2)))


VIEW_POSE = "10,-5,0,0,0,0.1"
# python -m mdreg runs the working tree's package, as test_score.py does.
ENV = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2] / "python"))


@pytest.fixture(scope="module")
def view_catalogue(tmp_path_factory, catalogue):
    d = tmp_path_factory.mktemp("protocols")
    cat = d / "cat.h5"
    shutil.copy(catalogue, cat)
    run([tool("mdreg-dataset"), "view", "--catalogue", cat, "--scene", "milk", "--pose", VIEW_POSE])
    return cat


def _t_estimates(path, r, method, rows):
    """An estimates file of T rows: the given rows' estimates of Results r, as method."""
    with open(path, "w") as f:
        f.write("sample,method," + ",".join(f"T{i}{j}" for i in range(3) for j in range(4)) + "\n")
        for i in rows:
            values = ",".join(repr(float(v)) for v in r.T_sample_from_a[i][:3].ravel())
            f.write(f"{r.rows['scene'][i]}/{r.rows['sample'][i]},{method},{values}\n")
    return path


def _score(cat, est, out, *extra):
    cmd = [sys.executable, "-m", "mdreg", "score", "--catalogue", cat, "--estimates", est, "--out", out, *extra]
    return run(cmd, env=ENV)


def _eval(cat, out, *extra):
    return run(
        [tool("mdreg-eval"), "--catalogue", cat, "--out", out, "--kind", "view", "--measures", "SIFT,FPFH,MDv+"]
        + ["--threads", "2", "--quiet", *extra]
    )


def test_protocol_selects_the_summary_columns_and_is_recorded(view_catalogue, tmp_path):
    out = tmp_path / "r"
    p = _eval(view_catalogue, out, "--protocol", "3dmatch", "--protocol", "auc")
    with open(out / "summary.csv") as f:
        header = next(csv.reader(f))
    metric = [c for c in header if "." in c]
    assert metric[0] == "3dmatch.rr" and {c.split(".")[0] for c in metric} == {"3dmatch", "auc"}
    assert "protocol 3dmatch" in p.stdout and "protocol auc" in p.stdout and "protocol imc" not in p.stdout
    with h5py.File(out / "results.h5") as f:
        config = json.loads(f["config_json"][()])
        assert [q["name"] for q in config["metrics"]["protocols"]] == ["3dmatch", "auc"]
        assert "3dmatch.rr" in f["summary"] and "imc.maa_10deg" not in f["summary"]
    s = mdreg.Results(out).summary
    mdv = list(s["measure"]).index("MDv+")
    assert s["3dmatch.rr"][mdv] == 1.0 and s["auc.auc_20deg"][mdv] > 0.9


@pytest.mark.parametrize("bad, why", [("kitti", "unknown metrics protocol 'kitti'"), ("auc", "given twice")])
def test_an_unknown_or_repeated_protocol_is_refused_before_any_work(view_catalogue, tmp_path, bad, why):
    out = tmp_path / "r"
    for cmd in (
        [tool("mdreg-eval"), "--catalogue", view_catalogue, "--out", out],
        [sys.executable, "-m", "mdreg", "batch", view_catalogue, "--out", out, "--no-progress"],
    ):
        p = subprocess.run(
            [str(c) for c in cmd] + ["--protocol", "auc", "--protocol", bad], capture_output=True, text=True, env=ENV
        )
        assert p.returncode != 0 and why in p.stderr and not out.exists(), p.stderr


def test_batch_and_score_write_the_protocols_asked_for(view_catalogue, tmp_path):
    out = tmp_path / "b"
    run(
        [
            sys.executable,
            "-m",
            "mdreg",
            "batch",
            view_catalogue,
            "--out",
            out,
            "--kind",
            "view",
            "--measures",
            "FPFH",
            "--workers",
            "1",
            "--threads",
            "1",
            "--no-progress",
            "--protocol",
            "imc",
        ],
        env=ENV,
    )
    (sub,) = [d for d in out.iterdir() if d.is_dir() and d.name != "parts"] or [out]
    s = mdreg.Results(sub).summary
    assert "imc.maa_10deg" in s and "auc.auc_5deg" not in s and "mdreg.rr_1deg_2cm" not in s
    r = mdreg.Results(sub)
    est = _t_estimates(tmp_path / "est.csv", r, "copy", range(len(r)))
    sc = tmp_path / "s"
    _score(view_catalogue, est, sc, "--protocol", "auc")
    s = mdreg.Results(sc).summary
    assert "auc.auc_5deg" in s and "imc.maa_10deg" not in s and math.isfinite(s["auc.auc_5deg"][0])


def test_metrics_version_1_summaries_read_under_the_new_names(view_catalogue, tmp_path):
    out = tmp_path / "r"
    _eval(view_catalogue, out, "--protocol", "mdreg")
    # A version-1 summary.csv: the base columns and the renamed ones under their old names.
    old = {v: k for k, v in mdreg.results.V1_SUMMARY_RENAMES.items()}
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    v1 = tmp_path / "v1"
    v1.mkdir()
    shutil.copy(out / "results.csv", v1 / "results.csv")
    fields = [c for c in rows[0] if "." not in c] + list(old.values())
    with open(v1 / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for row in rows:
            w.writerow(
                {
                    **{c: row[c] for c in fields if c in row},
                    **{o: row[n] for n, o in old.items()},
                    "metrics_version": "1",
                }
            )
    s = mdreg.Results(v1 / "results.csv").summary
    new = mdreg.Results(out / "results.csv").summary  # the CSV's digits on both sides
    assert (s["metrics_version"] == 1).all() and "maa_rot_10deg" in s
    for name in V1_CHECKED:
        np.testing.assert_allclose(s[name], new[name], rtol=1e-12, equal_nan=True)


V1_CHECKED = ("mdreg.rr_1deg_2cm", "mdreg.mean_rre_all_deg", "mdreg.fmr_bestk", "mdreg.rot_acc_10deg")


def test_score_rescores_the_rows_of_version_1_results_it_merges(view_catalogue, tmp_path):
    """Rows of metrics_version 1 carry no protocol errors: score computes auc's and imc's from their T
    and the ground truth (the evaluator's own numbers); 3dmatch's columns stay empty, not failures."""
    v2 = tmp_path / "v2"
    _eval(view_catalogue, v2)
    v1 = tmp_path / "v1"
    shutil.copytree(v2, v1)
    with h5py.File(v1 / "results.h5", "a") as f:
        for name in ("superglue_error_deg", "imc_error_deg", "info_error_m2"):
            del f["rows"][name]
        f.attrs["metrics_version"] = 1
    r = mdreg.Results(v2)
    est = _t_estimates(tmp_path / "est.csv", r, "outside", [0])
    out = tmp_path / "merged"
    _score(view_catalogue, est, out, "--merge-into", v1)
    got = mdreg.Results(out)
    for i in range(len(r)):
        j = [
            k
            for k in range(len(got))
            if got.rows["measure"][k] == r.rows["measure"][i] and got.rows["sample"][k] == r.rows["sample"][i]
        ][0]
        for name in ("superglue_error_deg", "imc_error_deg"):
            assert got.rows[name][j] == pytest.approx(r.rows[name][i], abs=1e-9, nan_ok=True), name
        assert math.isnan(got.rows["info_error_m2"][j])
    s, s2 = got.summary, r.summary
    for m in ("SIFT", "FPFH", "MDv+"):
        a, b = list(s["measure"]).index(m), list(s2["measure"]).index(m)
        assert s["auc.auc_10deg"][a] == pytest.approx(s2["auc.auc_10deg"][b], abs=1e-12)
        assert math.isnan(s["3dmatch.rr"][a])


SCORED = ("rre_deg", "rte_m", "rmse_m", "superglue_error_deg", "imc_error_deg", "info_error_m2", "ir_gt")


def _outside(e, modality):
    """A measure's estimate given back as an outside estimate: its pose and the matches it was fitted from."""
    est = {"measure": f"outside-{e.measure}", "modality": modality, "ok": e.ok, "reason": e.reason}
    est["T_sample_from_a"] = np.asarray(e.T_b_from_a) if e.ok else None
    key, (a, b) = ("match_px", e.matches_px) if modality == "2d" else ("match_m", e.matches_m)
    est[f"{key}_a"], est[f"{key}_b"] = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return est


def test_outside_estimates_are_scored_as_mdreg_scores_its_own(view_catalogue, core):
    """score_estimates is mdreg::Score: SIFT's and FPFH's estimates and matches, given back as outside
    estimates (as the peers harness gives OpenCV's and Open3D's), score to the bit as the evaluator
    scored them, the 3dmatch ground-truth correspondences drawn from the same run seed."""
    cat = core.NativeCatalogue(str(view_catalogue))
    (sid,) = [s.id for s in cat.samples("milk") if s.kind == "view"]
    scene, sample = cat.load_scene("milk"), cat.load_sample(sid)
    options = core.EvalOptions(run_measures="SIFT,FPFH")
    seed = int(options["run.random_seed"])
    own = {m.measure: m for m in core.evaluate_sample(cat, sid, options).measures}
    reg = mdreg.register_sample(str(view_catalogue), sid, measures=["SIFT", "FPFH"])
    sift, fpfh = reg["SIFT"], reg["FPFH"]
    assert sift.ok and fpfh.ok and len(sift.matches_px[0]) > 20 and len(fpfh.matches_m[0]) > 20
    scored = metrics.score_estimates(scene, sample, [_outside(sift, "2d"), _outside(fpfh, "3d")], seed)
    got = {m.measure: m for m in scored.measures}
    for name in ("SIFT", "FPFH"):
        for k in SCORED:
            assert getattr(got[f"outside-{name}"], k) == getattr(own[name], k), (name, k)
        assert got[f"outside-{name}"].details["gt_correspondences"] == own[name].details["gt_correspondences"]
    assert got["outside-SIFT"].bestk_fraction_px == own["SIFT"].bestk_fraction_px
    assert 0 < own["SIFT"].ir_gt < 1 and 0 < own["FPFH"].info_error_m2 < 0.04
    # Without mutual matches there is no ir_mutual; with them, Predator's (dist < 0.1).mean().
    assert math.isnan(got["outside-FPFH"].ir_mutual)
    a, b = (np.asarray(x, np.float64) for x in fpfh.matches_m)
    mutual = dict(_outside(fpfh, "3d"), mutual_m_a=a, mutual_m_b=b)
    (m,) = metrics.score_estimates(scene, sample, [mutual], seed).measures
    T = np.asarray(sample.T_sample_from_a)
    d = np.linalg.norm(a.astype(np.float32).astype(np.float64) @ T[:3, :3].T + T[:3, 3] - b.astype(np.float32), axis=1)
    assert m.ir_mutual == pytest.approx(metrics.inlier_ratio(list(d)), abs=1e-6) and m.ir_gt == own["FPFH"].ir_gt
    # and its IR at each tau1 of 3dmatch's grid (fmr_wrt_distance's k / 100.0), 10 cm its ir_mutual
    assert len(m.ir_mutual_tau1) == 20 and m.ir_mutual_tau1[9] == m.ir_mutual
    for cm in (1, 5, 20):
        assert m.ir_mutual_tau1[cm - 1] == pytest.approx(float((d < cm / 100.0).mean()), abs=1e-6), cm
    assert got["outside-FPFH"].ir_mutual_tau1 == [] and got["outside-SIFT"].ir_mutual_tau1 == []


def test_an_outside_match_without_depth_counts_wrong_as_mdreg_counts_its_own(view_catalogue, core):
    """A 2D match whose A pixel has no depth has no checkable error: ir_gt and the best-K fractions
    count it wrong (the peers harness used to drop it, scoring OpenCV more kindly than mdreg)."""
    cat = core.NativeCatalogue(str(view_catalogue))
    (sid,) = [s.id for s in cat.samples("milk") if s.kind == "view"]
    scene, sample = cat.load_scene("milk"), cat.load_sample(sid)
    seed = int(core.EvalOptions()["run.random_seed"])
    sift = mdreg.register_sample(str(view_catalogue), sid, measures=["SIFT"])["SIFT"]
    est = _outside(sift, "2d")
    (base,) = metrics.score_estimates(scene, sample, [est], seed).measures
    with mdreg.Catalogue(view_catalogue) as c:
        xyz = c.load_scene("milk").a.xyz
    v, u = np.argwhere(~(xyz[..., 2] > 0))[0]  # a pixel of A without depth
    n = len(est["match_px_a"])
    holed = dict(
        est,
        match_px_a=np.vstack([est["match_px_a"], [[u, v]]]),
        match_px_b=np.vstack([est["match_px_b"], [[u, v]]]),
    )
    (m,) = metrics.score_estimates(scene, sample, [holed], seed).measures
    right = round(base.ir_gt * n)
    assert 0 < right < n and m.ir_gt == pytest.approx(right / (n + 1), abs=1e-12)
    assert m.bestk_fraction_px == pytest.approx([f * n / (n + 1) for f in base.bestk_fraction_px], abs=1e-12)
    assert m.rre_deg == base.rre_deg  # the pose is scored alike


def test_score_estimates_refuses_bad_estimates_naming_them(view_catalogue, core):
    cat = core.NativeCatalogue(str(view_catalogue))
    (sid,) = [s.id for s in cat.samples("milk") if s.kind == "view"]
    scene, sample = cat.load_scene("milk"), cat.load_sample(sid)
    ok = {"measure": "x", "modality": "2d", "ok": True, "T_sample_from_a": np.eye(4)}
    with pytest.raises(mdreg.Error, match=r"estimates\[0\]: unknown key 'T'"):
        metrics.score_estimates(scene, sample, [{"measure": "x", "T": np.eye(4)}], 1)
    with pytest.raises(mdreg.Error, match=r"estimates\[1\]: 2 match_px_a rows against 1 match_px_b rows"):
        metrics.score_estimates(
            scene, sample, [ok, dict(ok, match_px_a=np.zeros((2, 2)), match_px_b=np.zeros((1, 2)))], 1
        )
    with pytest.raises(mdreg.Error, match=r"estimates\[0\]: ok without a finite 4 x 4"):
        metrics.score_estimates(scene, sample, [dict(ok, T_sample_from_a=np.full((4, 4), np.nan))], 1)
    with pytest.raises(mdreg.Error, match="mutual_m_a and mutual_m_b go together"):
        metrics.score_estimates(scene, sample, [dict(ok, modality="3d", mutual_m_a=np.zeros((1, 3)))], 1)
    with pytest.raises(Exception, match=r"match_m_a"):
        metrics.score_estimates(scene, sample, [dict(ok, match_m_a=np.zeros((2, 2)), match_m_b=np.zeros((2, 2)))], 1)
    # Strict: ok and modality are required, a bool is a bool and a str a str, a pose is rigid.
    for missing in ("ok", "modality"):
        with pytest.raises(mdreg.Error, match=rf"estimates\[0\]: no '{missing}'"):
            metrics.score_estimates(scene, sample, [{k: v for k, v in ok.items() if k != missing}], 1)
    for key, value, words in [
        ("ok", 1, "expected True or False"),
        ("ok", "yes", "expected True or False"),
        ("measure", 5, "expected a str"),
        ("modality", b"2d", "expected a str"),
        ("reason", None, "expected a str"),
    ]:
        with pytest.raises(mdreg.Error, match=rf"estimates\[0\]\['{key}'\]: {words}"):
            metrics.score_estimates(scene, sample, [dict(ok, **{key: value})], 1)
    assert metrics.score_estimates(scene, sample, [dict(ok, ok=np.bool_(True))], 1).measures[0].ok
    sheared, flipped, bottom = np.eye(4), np.diag([1.0, 1.0, -1.0, 1.0]), np.eye(4)
    sheared[0, 1] = 1e-3
    bottom[3, 0] = 0.5
    for T, words in [(sheared, "not orthonormal"), (flipped, "a reflection"), (bottom, "bottom row")]:
        with pytest.raises(mdreg.Error, match=rf"estimates\[0\]\['T_sample_from_a'\]: .*{words}"):
            metrics.score_estimates(scene, sample, [dict(ok, T_sample_from_a=T)], 1)
    rotation = cat.load_sample([s.id for s in cat.samples("milk") if s.kind == "rotation"][0])
    # A rotation sample's headline is the in-plane angle: an ok estimate gives it; its error is
    # against the sample's reference angle, wrapped (mdreg-eval's rule).
    with pytest.raises(mdreg.Error, match=r"estimates\[0\]: ok without a rotation_deg"):
        metrics.score_estimates(scene, rotation, [ok], 1)
    (m,) = metrics.score_estimates(
        scene, rotation, [dict(ok, rotation_deg=rotation.reference_angle_deg + 190.0)], 1
    ).measures
    assert m.ok and m.error_deg == pytest.approx(-170.0, abs=1e-9) and math.isfinite(m.rre_deg)  # T given: scored
    with pytest.raises(mdreg.Error, match=r"estimates\[0\]\['rotation_deg'\]: expected a finite angle"):
        metrics.score_estimates(scene, rotation, [dict(ok, rotation_deg=math.inf)], 1)
    with pytest.raises(mdreg.Error, match=r"estimates\[0\]\['measure_id'\]: 5 is not an outside method's id"):
        metrics.score_estimates(scene, rotation, [dict(ok, rotation_deg=0.0, measure_id=5)], 1)
    assert metrics.score_estimates(scene, rotation, [dict(ok, rotation_deg=np.int64(3))], 1).measures[0].ok
    half = np.eye(4)
    half[0, 3] = np.nan
    for extra, words in [
        ({"rotation_deg": True}, r"\['rotation_deg'\]: expected a number"),
        ({"rotation_deg": "3"}, r"\['rotation_deg'\]: expected a number"),
        ({"rotation_deg": 0.0, "T_sample_from_a": half}, r"\['T_sample_from_a'\]: not finite"),
        (
            {"rotation_deg": 0.0, "H_sample_from_a": np.zeros((3, 3))},
            r"\['H_sample_from_a'\]: expected a finite homography",
        ),
        (
            {"modality": "other", "match_px_a": np.zeros((1, 2)), "match_px_b": np.zeros((1, 2))},
            r": modality 'other' has no matches",
        ),
    ]:
        with pytest.raises(mdreg.Error, match=r"estimates\[0\]" + words):
            metrics.score_estimates(scene, rotation, [dict(ok, **extra)], 1)


def test_pair_record_reads_rows_strictly():
    rec = metrics.pair_record({"status": "ok", "rre_deg": "0.5", "ir_gt": None}, "s", "2d")
    assert rec["ok"] and rec["pose"] and rec["rre_deg"] == 0.5 and math.isnan(rec["ir_gt"])
    assert metrics.summarize("mdreg", [rec])["rr_1deg_2cm"] == 0.0  # no rte_m: not registered
    assert not metrics.pair_record({"ok": True, "has_pose": False}, "s", "other")["pose"]
    with pytest.raises(mdreg.Error, match="modality '4d'"):
        metrics.pair_record({"ok": True}, "s", "4d")
