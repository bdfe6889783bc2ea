"""``python -m mdreg score``: estimates made outside mdreg, scored against the Kinect fixture's ground
truth, validated line by line, merged into mdreg-eval's results, and shown by plot and report."""

import csv
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

import mdreg
from conftest import REPO, run, tool
from mdreg.score import MAX_ESTIMATES_BYTES

T_COLUMNS = [f"T{r}{c}" for r in range(3) for c in range(4)]
H_COLUMNS = [f"H{r}{c}" for r in range(3) for c in range(3)]


def write_csv(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def score(*args, ok=True):
    """Runs the command line; returns the CompletedProcess (asserting its exit status)."""
    r = subprocess.run(
        [sys.executable, "-m", "mdreg", "score", *map(str, args)],
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(REPO / "python")),
    )
    if ok:
        assert r.returncode == 0, r.stderr
    else:
        assert r.returncode == 2, f"exit {r.returncode}\n{r.stdout}\n{r.stderr}"
        assert "Traceback" not in r.stderr, r.stderr
    return r


def rz(angle_deg):
    a = math.radians(angle_deg)
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def truth(catalogue):
    """{sample id: (SampleInfo, T_sample_from_a, H_sample_from_a)} of the fixture catalogue."""
    with mdreg.Catalogue(catalogue) as cat:
        out = {}
        for info in cat.samples():
            s = cat.load_sample(info.id)
            out[info.id] = (info, s.T_sample_from_a, s.H_sample_from_a)
        return out


def in_plane(truth):
    """The samples of kind rotation: the only ones with an angle and a homography to score (every
    other kind, here grabber's pair_rotation and pair samples, is 6-DoF and takes T rows only)."""
    return {sid: t for sid, t in truth.items() if t[0].kind == "rotation"}


@pytest.fixture(scope="module")
def perfect(tmp_path_factory, catalogue, truth, core):
    """The catalogue's own T of every sample and H and angle of every in-plane sample as methods
    PerfectT, PerfectH, PerfectRot, scored into one directory (the second and third merged into the first)."""
    d = tmp_path_factory.mktemp("perfect")
    flat = in_plane(truth)
    assert flat and len(flat) < len(truth)  # the fixture has both
    files = {
        "T": write_csv(
            d / "T.csv",
            ["sample", "method"] + T_COLUMNS,
            [[sid, "PerfectT"] + [repr(float(v)) for v in T[:3, :].ravel()] for sid, (_, T, _) in truth.items()],
        ),
        "H": write_csv(
            d / "H.csv",
            ["method", "sample"] + H_COLUMNS,  # column order is free
            [["PerfectH", sid] + [repr(float(v)) for v in H.ravel()] for sid, (_, _, H) in flat.items()],
        ),
        "rot": write_csv(
            d / "rot.csv",
            ["sample", "method", "rotation_deg"],
            [[sid, "PerfectRot", repr(i.reference_angle_deg)] for sid, (i, _, _) in flat.items()],
        ),
    }
    out = d / "out"
    score("--catalogue", catalogue, "--estimates", files["T"], "--out", out)
    score("--catalogue", catalogue, "--estimates", files["H"], "--out", out, "--merge-into", out)
    score("--catalogue", catalogue, "--estimates", files["rot"], "--out", out, "--merge-into", out)
    return out, files


def test_perfect_estimates_give_zero_error(perfect, truth, catalogue):
    out, files = perfect
    r = mdreg.Results(out, catalogue=catalogue)
    assert r.measure_names == {1000: "PerfectT", 1001: "PerfectH", 1002: "PerfectRot"}
    flat = in_plane(truth)
    assert len(r) == len(truth) + 2 * len(flat)
    listed = {"T": list(truth), "H": list(flat), "rot": list(flat)}
    for i in range(len(r)):
        sid = f"{r.rows['scene'][i]}/{r.rows['sample'][i]}"
        info, T, H = truth[sid]
        m = r.rows["measure"][i]
        assert r.rows["status"][i] == "ok" and r.rows["reason"][i] == ""
        assert r.rows["gt"][i] == info.gt and r.rows["kind"][i] == info.kind
        assert same(np.array([r.rows["reference_angle_deg"][i]]), np.array([info.reference_angle_deg]))
        assert r.rows["correspondences"][i] == r.rows["inliers"][i] == r.rows["iterations"][i] == 0
        assert math.isnan(r.rows["inlier_rate"][i]) and math.isnan(r.rows["seconds"][i])
        err = r.rows["error_deg"][i]
        if info.kind == "pair":  # no reference angle: scored in SE(3) alone
            assert m == "PerfectT" and math.isnan(err) and math.isnan(r.rows["abs_error_deg"][i])
            assert r.rows["rre_deg"][i] < 1e-6 and r.rows["rte_m"][i] < 1e-12, sid
        else:
            assert abs(err) < 1e-9 and r.rows["abs_error_deg"][i] < 1e-9, (sid, m, err)
        if m == "PerfectT":
            assert np.array_equal(r.T_sample_from_a[i], T) and np.isnan(r.H_sample_from_a[i]).all()
        elif m == "PerfectH":
            assert np.array_equal(r.H_sample_from_a[i], H) and np.isnan(r.T_sample_from_a[i]).all()
        else:
            assert np.isnan(r.T_sample_from_a[i]).all() and np.isnan(r.H_sample_from_a[i]).all()
        details = r.details[i]
        kind = {"PerfectT": "T", "PerfectH": "H", "PerfectRot": "rot"}[m]
        assert details["source"] == "outside" and details["estimates_file"] == str(files[kind])
        with open(files[kind], "rb") as f:
            assert details["sha256"] == hashlib.sha256(f.read()).hexdigest()
        assert details["line"] == 2 + listed[kind].index(sid)
    # One summary row per sample kind, ground-truth kind and method, never pooled.
    s = r.summary
    got = {
        (k, g, m): (n, f, mx)
        for k, g, m, n, f, mx in zip(
            s["kind"], s["gt"], s["measure"], s["samples"], s["failures"], s["max_abs_error_deg"]
        )
    }
    want = {}
    for m, sids in (("PerfectT", truth), ("PerfectH", flat), ("PerfectRot", flat)):
        for sid in sids:
            key = (truth[sid][0].kind, truth[sid][0].gt, m)
            want[key] = want.get(key, 0) + 1
    assert sorted(got) == sorted(want)
    assert ("rotation", "exact", "PerfectH") in want and ("pair", "estimated", "PerfectT") in want
    for key, (n, f, mx) in got.items():
        assert n == want[key] and f == 0, key
        assert math.isnan(mx) if key[0] == "pair" else mx < 1e-9, key
    with open(out / "summary.csv") as f:
        lines = f.read().splitlines()
    assert any(line.startswith("exact,1000,PerfectT,2,0,0.000000,0.000000,0.000000,0.000000,,") for line in lines)


def test_known_offsets_give_that_signed_error(tmp_path, catalogue, truth, core):
    # computed - reference for each method: the wrap is half open, (-180, 180].
    offsets = {
        "plus_half": 0.5,
        "minus_half": -0.5,
        "over_seam": 359.5,
        "seam_pair": -359.8,
        "half_turn": 180.0,
        "minus_half_turn": -180.0,
        "two_turns": 720.25,
    }
    expected = {
        "plus_half": 0.5,
        "minus_half": -0.5,
        "over_seam": -0.5,
        "seam_pair": 0.2,
        "half_turn": 180.0,
        "minus_half_turn": 180.0,
        "two_turns": 0.25,
    }
    flat = in_plane(truth)  # the signed angle error is the in-plane samples' (kind rotation)
    rows = [
        [sid, m, repr(i.reference_angle_deg + off)] for m, off in offsets.items() for sid, (i, _, _) in flat.items()
    ]
    rot = write_csv(tmp_path / "rot.csv", ["sample", "method", "rotation_deg"], rows)
    # -179.9 against +179.9, written as T and as -2 H (H is read after dividing by H22).
    t_rows, h_rows = [], []
    for sid, (i, _, _) in flat.items():
        T = np.eye(4)
        T[:3, :3] = rz(i.reference_angle_deg + 0.5)
        T[:3, 3] = (0.01, -0.02, 0.5)
        t_rows.append([sid, "T_plus_half"] + [repr(float(v)) for v in T[:3, :].ravel()])
        h_rows.append(
            [sid, "H_minus_quarter"] + [repr(float(v)) for v in (-2.0 * rz(i.reference_angle_deg - 0.25)).ravel()]
        )
    tf = write_csv(tmp_path / "t.csv", ["sample", "method"] + T_COLUMNS, t_rows)
    hf = write_csv(tmp_path / "h.csv", ["sample", "method"] + H_COLUMNS, h_rows)
    out = tmp_path / "out"
    for f in (rot, tf, hf):
        r = score(
            "--catalogue", catalogue, "--estimates", f, "--out", out, *(["--merge-into", out] if f != rot else [])
        )
        if f == rot:
            assert f"plus_half (measure id 1000): {len(flat)} row(s)" in r.stdout
            assert "exact     2 sample(s), abs error mean 0.5000 deg, median 0.5000, max 0.5000" in r.stdout
    r = mdreg.Results(out)
    expected.update(T_plus_half=0.5, H_minus_quarter=-0.25)
    for i in range(len(r)):
        m = r.rows["measure"][i]
        assert abs(r.rows["error_deg"][i] - expected[m]) < 1e-9, (m, r.rows["error_deg"][i])
        assert abs(r.rows["abs_error_deg"][i] - abs(expected[m])) < 1e-9
    assert sorted(set(r.rows["measure"])) == sorted(expected)
    assert r.measures[: len(offsets)] == list(offsets)  # ids in order of first appearance


MILK0, MILK30 = "milk/rot_+000.00", "milk/rot_+030.00"
I12 = ["1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0"]
ROT = ["sample", "method", "rotation_deg"]
# (name, lines of the file, line named in the error, words in the error)
BAD_FILES = [
    ("unknown sample", [ROT, [MILK0, "m", "1"], ["milk/rot_+045.00", "m", "1"]], 3, "not in the catalogue"),
    ("sample without scene", [ROT, ["rot_+000.00", "m", "1"]], 2, "not in the catalogue"),
    ("duplicate", [ROT, [MILK0, "m", "1"], [MILK30, "m", "1"], [MILK0, "m", "2"]], 4, "duplicate of line 2"),
    ("trailing junk", [ROT, [MILK0, "m", "0.1x"]], 2, "'0.1x'"),
    ("empty value", [ROT, [MILK0, "m", "1"], [MILK30, "m", ""]], 3, "expected a finite decimal number"),
    ("nan", [ROT, [MILK0, "m", "nan"]], 2, "'nan'"),
    ("inf", [ROT, [MILK0, "m", "-inf"]], 2, "'-inf'"),
    ("overflow", [ROT, [MILK0, "m", "1e999"]], 2, "'1e999'"),
    ("blank around", [ROT, [MILK0, "m", " 1.0"]], 2, "' 1.0'"),
    ("underscore", [ROT, [MILK0, "m", "1_0"]], 2, "'1_0'"),
    ("hex", [ROT, [MILK0, "m", "0x10"]], 2, "'0x10'"),
    ("scaled T", [["sample", "method"] + T_COLUMNS, [MILK0, "m", "1.01"] + I12[1:]], 2, "not orthonormal"),
    (
        "reflection T",
        [["sample", "method"] + T_COLUMNS, [MILK0, "m", "1"] + I12[1:], [MILK30, "m", "-1"] + I12[1:]],
        3,
        "reflection",
    ),
    ("T with nan", [["sample", "method"] + T_COLUMNS, [MILK0, "m"] + I12[:3] + ["nan"] + I12[4:]], 2, "T03"),
    (
        "H22 zero",
        [["sample", "method"] + H_COLUMNS, [MILK0, "m", "1", "0", "0", "0", "1", "0", "0", "0", "0"]],
        2,
        "H22 is 0",
    ),
    ("rotation beyond an angle", [ROT, [MILK0, "m", "-1e7"]], 2, "not an angle"),
    (
        "singular H",
        [["sample", "method"] + H_COLUMNS, [MILK0, "m", "1", "0", "0", "2", "0", "0", "0", "0", "1"]],
        2,
        "singular",
    ),
    (
        "H22 inf",
        [["sample", "method"] + H_COLUMNS, [MILK0, "m", "1", "0", "0", "0", "1", "0", "0", "0", "inf"]],
        2,
        "H22",
    ),
    ("missing T column", [["sample", "method"] + T_COLUMNS[:-1], [MILK0, "m"] + I12[:-1]], 1, "missing column(s) T23"),
    ("missing method column", [["sample", "rotation_deg"], [MILK0, "1"]], 1, "missing column(s) method"),
    ("no estimate column", [["sample", "method"], [MILK0, "m"]], 1, "no estimate columns"),
    ("two kinds", [ROT + T_COLUMNS, [MILK0, "m", "0"] + I12], 1, "more than one estimate kind"),
    ("unknown column", [ROT + ["seconds"], [MILK0, "m", "1", "0.5"]], 1, "unknown column(s) 'seconds'"),
    ("header twice", [ROT + ["method"], [MILK0, "m", "1", "n"]], 1, "more than once"),
    ("too many fields", [ROT, [MILK0, "m", "1"], [MILK30, "m", "1", "2"]], 3, "4 field(s), the header has 3"),
    ("too few fields", [ROT, [MILK0, "m"]], 2, "2 field(s), the header has 3"),
    ("record over two lines", [ROT, ["milk/rot_+000.00\nx", "m", "1"], [MILK30, "m", "1x"]], 4, "line 2: sample"),
    ("blank line", [ROT, [MILK0, "m", "1"], [], [MILK30, "m", "1"]], 3, "0 field(s)"),
    ("built-in name", [ROT, [MILK0, "SIFT", "1"]], 2, "built-in measure"),
    ("built-in name in other case", [ROT, [MILK0, "mdv+", "1"]], 2, "built-in measure"),
    ("empty method", [ROT, [MILK0, "", "1"]], 2, "is not a name"),
    ("method with a blank", [ROT, [MILK0, "my method", "1"]], 2, "is not a name"),
    ("method with a comma", [ROT, [MILK0, "a,b", "1"]], 2, "is not a name"),
    ("method with a slash", [ROT, [MILK0, "../x", "1"]], 2, "is not a name"),
    ("method too long", [ROT, [MILK0, "m" * 65, "1"]], 2, "is not a name"),
    ("header only", [ROT], None, "a header and no rows"),
    ("empty", [], None, "empty file"),
]


@pytest.mark.parametrize("name,lines,line,words", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_is_refused_naming_its_line(tmp_path, catalogue, core, name, lines, line, words):
    est = write_csv(tmp_path / "est.csv", lines[0], lines[1:]) if lines else tmp_path / "est.csv"
    if not lines:
        est.write_bytes(b"")
    out = tmp_path / "out"
    r = score("--catalogue", catalogue, "--estimates", est, "--out", out, ok=False)
    assert f"estimates {est}" in r.stderr, r.stderr
    if line is not None:
        assert (f"line {line}:" in r.stderr) or (f"{est}:{line}" in r.stderr), r.stderr
    assert words in r.stderr, r.stderr
    assert not out.exists()  # nothing written


def test_every_problem_is_listed_before_anything_is_scored(tmp_path, catalogue, core):
    est = write_csv(
        tmp_path / "est.csv", ROT, [[MILK0, "m", "1"], ["nope/x", "m", "1"], [MILK30, "m", "nan"], [MILK0, "m", "2"]]
    )
    r = score("--catalogue", catalogue, "--estimates", est, "--out", tmp_path / "out", ok=False)
    assert "3 problem(s)" in r.stderr and all(f"line {n}:" in r.stderr for n in (3, 4, 5)), r.stderr


def test_non_utf8_and_oversized_files_are_refused(tmp_path, catalogue, core):
    est = tmp_path / "latin1.csv"
    est.write_bytes(b"sample,method,rotation_deg\nmilk/rot_+000.00,caf\xe9,1\n")
    r = score("--catalogue", catalogue, "--estimates", est, "--out", tmp_path / "out", ok=False)
    assert f"{est}:2: not UTF-8" in r.stderr
    big = tmp_path / "big.csv"
    with open(big, "wb") as f:
        f.write(b"sample,method,rotation_deg\n")
        f.truncate(MAX_ESTIMATES_BYTES + 1)  # sparse: refused by its size, never read
    r = score("--catalogue", catalogue, "--estimates", big, "--out", tmp_path / "out", ok=False)
    assert "more than the 268435456 bytes" in r.stderr
    r = score("--catalogue", catalogue, "--estimates", tmp_path, "--out", tmp_path / "out", ok=False)
    assert "not a regular file" in r.stderr
    r = score("--catalogue", catalogue, "--estimates", tmp_path / "none.csv", "--out", tmp_path / "out", ok=False)
    assert "cannot be read" in r.stderr
    # A byte-order mark (spreadsheets write one) is not part of the first column's name.
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbfsample,method,rotation_deg\nmilk/rot_+000.00,m,0.5\n")
    score("--catalogue", catalogue, "--estimates", bom, "--out", tmp_path / "out")
    assert mdreg.Results(tmp_path / "out").measures == ["m"]


def h5_rows(path):
    with h5py.File(path, "r") as f:
        return {k: f["rows"][k][()] for k in f["rows"]}, json.loads(f["config_json"][()])


def same(a, b):
    if a.dtype.kind == "f":
        return np.array_equal(a, b, equal_nan=True)
    return np.array_equal(a, b)


@pytest.fixture(scope="module")
def merged(tmp_path_factory, eval_results, catalogue, truth, core):
    """A copy of mdreg-eval's results with PerfectT merged in place, and the files before."""
    d = tmp_path_factory.mktemp("merged")
    out = d / "eval"
    shutil.copytree(eval_results, out)
    est = write_csv(
        d / "T.csv",
        ["sample", "method"] + T_COLUMNS,
        [[sid, "PerfectT"] + [repr(float(v)) for v in T[:3, :].ravel()] for sid, (_, T, _) in truth.items()],
    )
    score("--catalogue", catalogue, "--estimates", est, "--out", out, "--merge-into", out)
    return out, est


def test_merge_keeps_the_evaluators_rows_unchanged(merged, eval_results, catalogue, truth):
    out, _ = merged
    before, config_before = h5_rows(eval_results / "results.h5")
    after, config_after = h5_rows(out / "results.h5")
    builtin = after["measure_id"] < 1000
    assert builtin.sum() == len(before["measure_id"]) and (~builtin).sum() == len(truth)
    groups = {(i.kind, i.gt) for i, _, _ in truth.values()}  # summary rows: per sample kind and gt
    for k, v in before.items():
        assert same(after[k][builtin], v), k  # byte-identical values, details and matrices included
    assert config_after == config_before
    for name in ("results.csv", "summary.csv"):
        old = (eval_results / name).read_text().splitlines()
        new = (out / name).read_text().splitlines()
        assert [line for line in new if ",PerfectT," not in line] == old, name
        assert sum(",PerfectT," in line for line in new) == (len(truth) if name == "results.csv" else len(groups))
    r = mdreg.Results(out, catalogue=catalogue)
    assert r.measures == list(mdreg.MEASURES) + ["PerfectT"]
    assert r.sample_ids == mdreg.Results(eval_results).sample_ids
    # each sample's rows stay together, the outside row after the built-ins
    assert [r.rows["measure"][i] for i in range(13)] == list(mdreg.MEASURES) + ["PerfectT"]
    with h5py.File(out / "results.h5", "r") as f:
        assert "merged into results of:" in f.attrs["command_line"]


def as_plugin(results_h5, config=None):
    """Renames SIFT's rows (id 0) as a descriptor plugin's would be named: AKAZE, id 100."""
    with h5py.File(results_h5, "a") as f:
        names, ids = f["rows/measure"][()].astype(object), f["rows/measure_id"][()]
        names[ids == 0], ids[ids == 0] = "AKAZE", 100
        del f["rows/measure"], f["rows/measure_id"], f["summary"]
        f["rows"].create_dataset("measure", data=names, dtype=h5py.string_dtype())
        f["rows"].create_dataset("measure_id", data=ids)
        if config is not None:
            del f["config_json"]
            f.create_dataset("config_json", data=json.dumps(config), dtype=h5py.string_dtype())


def test_merge_refuses_present_methods_unless_forced(merged, tmp_path, catalogue, truth):
    out, est = merged
    snapshot = {n: (out / n).read_bytes() for n in ("results.csv", "summary.csv", "results.h5")}
    r = score("--catalogue", catalogue, "--estimates", est, "--out", out, "--merge-into", out, ok=False)
    assert "'PerfectT' is already in" in r.stderr and "--force" in r.stderr
    assert all((out / n).read_bytes() == b for n, b in snapshot.items())  # nothing written
    # --force replaces every row of the method; it keeps its id. A new method continues after it.
    first = next(iter(in_plane(truth)))  # an angle is scored on an in-plane sample only
    rot = write_csv(tmp_path / "rot.csv", ROT, [[first, "PerfectT", "10"], [first, "Other", "0"]])
    work = tmp_path / "work"
    score("--catalogue", catalogue, "--estimates", rot, "--out", work, "--merge-into", out, "--force")
    res = mdreg.Results(work)
    assert res.measure_names[1000] == "PerfectT" and res.measure_names[1001] == "Other"
    assert len(res.select(measure="PerfectT")) == 1 and len(res) == len(mdreg.MEASURES) * len(truth) + 2
    assert all((out / n).read_bytes() == b for n, b in snapshot.items())  # --out elsewhere: DIR untouched
    # A measure mdreg itself evaluated is never replaced.
    fake = tmp_path / "fake"
    shutil.copytree(work, fake)
    as_plugin(fake / "results.h5")
    plugin = write_csv(tmp_path / "p.csv", ROT, [[first, "AKAZE", "1"]])
    r = score("--catalogue", catalogue, "--estimates", plugin, "--out", fake, "--merge-into", fake, "--force", ok=False)
    assert "'AKAZE' is measure 100 of mdreg" in r.stderr


def test_merge_refuses_another_catalogues_results(tmp_path, data, eval_results, catalogue):
    other = tmp_path / "other.h5"
    ds = tool("mdreg-dataset")
    run(
        [
            ds,
            "ingest",
            "--catalogue",
            other,
            "--scene",
            "milk",
            "--a",
            data / "kinect" / "milk_cartoon_all_small_clorox.pcd",
            "--synthesize-b",
            "kinect",
            "--seed",
            "1",
        ]
    )
    run([ds, "rotate", "--catalogue", other, "--rotations", "0", "--quiet"])
    with mdreg.Catalogue(other) as o, mdreg.Catalogue(catalogue) as c:
        ids = (o.catalogue_id, c.catalogue_id)
    assert ids[0] != ids[1]
    est = write_csv(tmp_path / "est.csv", ROT, [[MILK0, "m", "0"]])
    r = score(
        "--catalogue", other, "--estimates", est, "--out", tmp_path / "out", "--merge-into", eval_results, ok=False
    )
    assert ids[0] in r.stderr and ids[1] in r.stderr and "refusing to merge" in r.stderr
    assert not (tmp_path / "out").exists()


def test_out_with_results_is_not_overwritten_silently(tmp_path, eval_results, catalogue):
    out = tmp_path / "eval"
    shutil.copytree(eval_results, out)
    est = write_csv(tmp_path / "est.csv", ROT, [[MILK0, "m", "0"]])
    r = score("--catalogue", catalogue, "--estimates", est, "--out", out, ok=False)
    assert "already holds results" in r.stderr
    assert (out / "results.h5").read_bytes() == (eval_results / "results.h5").read_bytes()
    score("--catalogue", catalogue, "--estimates", est, "--out", out, "--force")
    assert mdreg.Results(out).measures == ["m"]
    r = score(
        "--catalogue",
        catalogue,
        "--estimates",
        est,
        "--out",
        tmp_path / "o2",
        "--merge-into",
        tmp_path / "nothing",
        ok=False,
    )
    assert "no such file" in r.stderr


def test_plot_and_report_show_the_outside_method(merged, tmp_path):
    out, _ = merged
    plots = tmp_path / "plots"
    r = subprocess.run(
        [sys.executable, "-m", "mdreg", "plot", str(out), "--out", str(plots)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    for gt in ("exact", "estimated"):
        svg = (plots / f"error_outside_{gt}.svg").read_text()
        assert ">PerfectT<" in svg and ">MDv+<" in svg
        assert ">PerfectT<" not in (plots / f"error_2d_{gt}.svg").read_text()
    assert ">PerfectT<" not in (plots / "timing.svg").read_text()  # outside methods have no time
    rep = tmp_path / "report"
    r = subprocess.run(
        [sys.executable, "-m", "mdreg", "report", str(out), "--out", str(rep)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    md = (rep / "report.md").read_text()
    assert "| exact | 1000 | PerfectT | 2 | 0 | 0.0000 |" in md
    assert "PerfectT (1000)" in md and "outside PerfectT (id 1000)" in md
    assert "PerfectT" in (rep / "report.html").read_text()


def test_damaged_results_are_refused(merged, tmp_path, catalogue):
    out, est = merged
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    n = len(mdreg.Results(out))
    with h5py.File(bad / "results.h5", "a") as f:
        names = f["rows/measure"][()].astype(object)
        names[0] = "NotSIFT"  # id 0 now has two names
        del f["rows/measure"]
        f["rows"].create_dataset("measure", data=names, dtype=h5py.string_dtype())
    with pytest.raises(mdreg.Error, match="measure id 0 is named both 'NotSIFT' and 'SIFT'"):
        mdreg.Results(bad)
    shutil.copy(out / "results.h5", bad / "results.h5")
    with h5py.File(bad / "results.h5", "a") as f:
        texts = f["rows/details_json"][()].astype(object)
        texts[5] = "{not json"
        del f["rows/details_json"]
        f["rows"].create_dataset("details_json", data=texts, dtype=h5py.string_dtype())
        T = f["rows/T_sample_from_a"][()]
        del f["rows/T_sample_from_a"]
        f["rows"].create_dataset("T_sample_from_a", data=T[:-1])
    with pytest.raises(
        mdreg.Error, match=rf"/rows/T_sample_from_a is float64 \({n - 1}, 4, 4\), expected float64 \({n}, 4, 4\)"
    ):
        mdreg.Results(bad)
    with h5py.File(bad / "results.h5", "a") as f:
        del f["rows/T_sample_from_a"]
    with pytest.raises(mdreg.Error, match=r"/rows/details_json\[5\] is not JSON"):
        mdreg.Results(bad)
    r = score(
        "--catalogue", catalogue, "--estimates", est, "--out", tmp_path / "o", "--merge-into", bad, "--force", ok=False
    )
    assert "details_json[5] is not JSON" in r.stderr and not (tmp_path / "o").exists()
    est_file = tmp_path / "file"
    est_file.write_text("x")
    r = score("--catalogue", catalogue, "--estimates", est, "--out", est_file, ok=False)
    assert "exists and is not a directory" in r.stderr and est_file.read_text() == "x"


def test_peers_benchmark_reads_outside_rows(merged, catalogue, truth):
    sys.path.insert(0, str(REPO / "tools" / "bench"))
    from peers_lib import catalogue as peers_catalogue, report
    from peers_lib.mdreg_results import read_results

    out, _ = merged
    rows, missing, _ = read_results(str(out / "results.csv"), peers_catalogue.list_samples(str(catalogue)), threads=1)
    assert missing == []
    outside = [r for r in rows if r["method"] == "outside-PerfectT"]
    # The peers' list_samples keeps the in-plane samples (kind rotation) by default.
    assert len(outside) == len(in_plane(truth)) and all(
        r["family"] == "outside" and r["abs_error_deg"] < 1e-5 for r in outside
    )
    ss = report.summarise(rows, 1, [1])
    order = [s["method"] for s in ss if s["gt"] == "exact"]
    assert order == ["mdreg-" + m for m in mdreg.MEASURES] + ["outside-PerfectT"]


# None in sys.modules makes "from . import _core" raise ImportError, as when it was never built.
WITHOUT_CORE = """
import sys
sys.modules["mdreg._core"] = None
sys.path.insert(0, {python!r})
from mdreg.__main__ import main
sys.exit(main(["score", "--catalogue", {catalogue!r}, "--estimates", {est!r}, "--out", {out!r}]))
"""


def test_without_core_says_so(tmp_path, catalogue):
    est = write_csv(tmp_path / "est.csv", ROT, [[MILK0, "m", "0"]])
    code = WITHOUT_CORE.format(
        python=str(REPO / "python"), catalogue=str(catalogue), est=str(est), out=str(tmp_path / "o")
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2 and "needs the native module mdreg._core" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_plot_places_plugin_measures_by_their_recorded_modality(merged, tmp_path):
    out, _ = merged
    fake = tmp_path / "plugin"
    shutil.copytree(out, fake)
    as_plugin(fake / "results.h5", {"plugins": [{"id": 100, "name": "AKAZE", "modality": "2D", "provenance": {}}]})
    res = mdreg.Results(fake)
    assert res.measures == list(mdreg.MEASURES[1:]) + ["AKAZE", "PerfectT"]
    plots = tmp_path / "plots"
    r = subprocess.run(
        [sys.executable, "-m", "mdreg", "plot", str(fake), "--out", str(plots)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert ">AKAZE<" in (plots / "error_2d_exact.svg").read_text()
    assert ">AKAZE<" not in (plots / "error_3d_exact.svg").read_text()
    assert ">AKAZE<" not in (plots / "error_outside_exact.svg").read_text()
    assert (
        ">AKAZE<" in (plots / "timing.svg").read_text() and ">AKAZE<" in (plots / "inlier_rate_exact.svg").read_text()
    )


# --- 6-DoF (issue 27): T rows scored like the evaluator's poses, on view samples too -----------------

VIEW_POSE = "10,-5,0,0.02,0,0.1"  # yaw, pitch, roll (deg), tx, ty, tz (m)


@pytest.fixture(scope="module")
def viewed_eval(tmp_path_factory, catalogue):
    """A copy of the catalogue with one milk view sample, and mdreg-eval's results on that sample."""
    d = tmp_path_factory.mktemp("score_view")
    cat = d / "cat.h5"
    shutil.copy(catalogue, cat)
    run([tool("mdreg-dataset"), "view", "--catalogue", cat, "--scene", "milk", "--pose", VIEW_POSE])
    out = d / "eval"
    run(
        [
            tool("mdreg-eval"),
            "--catalogue",
            cat,
            "--out",
            out,
            "--kind",
            "view",
            "--measures",
            "SIFT,ORB,FPFH,MD3dR",
            "--threads",
            "2",
            "--quiet",
        ]
    )
    return cat, out


def eval_rows_as_estimates(results_dir, path):
    """Every ok row of a results directory as a T row of an outside method "copy_<measure>"."""
    r = mdreg.Results(results_dir)
    rows, expected = [], {}
    for i in range(len(r)):
        if r.rows["status"][i] != "ok":
            continue
        sid = f"{r.rows['scene'][i]}/{r.rows['sample'][i]}"
        name = f"copy_{r.rows['measure'][i]}"
        rows.append([sid, name] + [repr(float(v)) for v in r.T_sample_from_a[i][:3, :].ravel()])
        expected[(sid, name)] = {k: float(r.rows[k][i]) for k in ("rre_deg", "rte_m", "rmse_m")}
    return write_csv(path, ["sample", "method"] + T_COLUMNS, rows), expected


def test_t_rows_on_a_view_sample_match_the_evaluator(viewed_eval, tmp_path):
    cat, eval_out = viewed_eval
    est, expected = eval_rows_as_estimates(eval_out, tmp_path / "copied.csv")
    assert len(expected) >= 3, expected  # SIFT, ORB, FPFH, MD3dR: most register this mild view
    out = tmp_path / "out"
    r = score("--catalogue", cat, "--estimates", est, "--out", out)
    assert "rre mean" in r.stdout and "nan" not in r.stdout, r.stdout
    got = mdreg.Results(out)
    assert len(got) == len(expected)
    for i in range(len(got)):
        key = (f"{got.rows['scene'][i]}/{got.rows['sample'][i]}", got.rows["measure"][i])
        assert got.rows["kind"][i] == "view" and got.rows["status"][i] == "ok"
        for k, v in expected[key].items():
            assert math.isfinite(got.rows[k][i]) and abs(got.rows[k][i] - v) < 1e-6, (key, k, got.rows[k][i], v)
    # The CSV as written: the same digits as mdreg-eval's for each copied row.
    with open(eval_out / "results.csv") as f:
        theirs = {(f"{x['scene']}/{x['sample']}", f"copy_{x['measure']}"): x for x in csv.DictReader(f)}
    with open(out / "results.csv") as f:
        for x in csv.DictReader(f):
            mine = theirs[(f"{x['scene']}/{x['sample']}", x["measure"])]
            assert (x["rre_deg"], x["rte_m"]) == (mine["rre_deg"], mine["rte_m"]), (x, mine)
            assert abs(float(x["rmse_m"]) - float(mine["rmse_m"])) < 1e-7
            assert x["kind"] == "view" and x["view_angle_deg"] and x["overlap"] == mine["overlap"]
            # Scored by mdreg::Score itself: 3dmatch's information-matrix error over the same seeded
            # ground-truth correspondences as the evaluator's row.
            assert mine["info_error_m2"] and abs(float(x["info_error_m2"]) - float(mine["info_error_m2"])) < 1e-12
    # The summary's 6-DoF metrics are filled from the T rows.
    s = got.summary
    assert all(math.isfinite(v) for v in s["mdreg.mean_rre_all_deg"]) and all(
        math.isfinite(v) for v in s["mdreg.rr_1deg_2cm"]
    )
    # auc, imc and 3dmatch from the T rows, by the evaluator's own scorer.
    assert all(math.isfinite(v) for v in s["auc.auc_10deg"]) and all(math.isfinite(v) for v in s["imc.maa_10deg"])
    assert all(0 <= v <= 1 for v in s["3dmatch.rr"])


def test_t_rows_merge_into_view_results(viewed_eval, tmp_path):
    cat, eval_out = viewed_eval
    est, expected = eval_rows_as_estimates(eval_out, tmp_path / "copied.csv")
    out = tmp_path / "eval"
    shutil.copytree(eval_out, out)
    score("--catalogue", cat, "--estimates", est, "--out", out, "--merge-into", out)
    got = mdreg.Results(out)
    for i in range(len(got)):
        key = (f"{got.rows['scene'][i]}/{got.rows['sample'][i]}", got.rows["measure"][i])
        if key in expected:
            assert abs(got.rows["rre_deg"][i] - expected[key]["rre_deg"]) < 1e-6


def test_t_rows_on_rotation_samples_get_the_6dof_metrics(perfect, truth):
    out, _ = perfect
    r = mdreg.Results(out)
    for i in range(len(r)):
        if r.rows["measure"][i] == "PerfectT":
            assert r.rows["rre_deg"][i] < 1e-6 and r.rows["rte_m"][i] < 1e-12 and r.rows["rmse_m"][i] < 1e-12
        else:  # an angle or a homography has no pose
            assert math.isnan(r.rows["rre_deg"][i]) and math.isnan(r.rows["rmse_m"][i])
    s = r.summary
    for m, rr in zip(s["measure"], s["mdreg.rr_1deg_2cm"]):
        assert (rr == 1.0) if m == "PerfectT" else math.isnan(rr)


@pytest.mark.parametrize("kind", ["rotation", "H"])
def test_an_angle_or_homography_on_a_view_sample_is_refused(viewed_eval, tmp_path, kind):
    cat, _ = viewed_eval
    with mdreg.Catalogue(cat) as c:
        view = next(s.id for s in c.samples() if s.kind == "view")
    identity_h = ["1", "0", "0", "0", "1", "0", "0", "0", "1"]
    header, values = (ROT, ["0"]) if kind == "rotation" else (["sample", "method"] + H_COLUMNS, identity_h)
    est = write_csv(tmp_path / "est.csv", header, [[MILK0, "m"] + values, [view, "m"] + values])
    r = score("--catalogue", cat, "--estimates", est, "--out", tmp_path / "out", ok=False)
    assert f"line 3: sample {view} is a 6-DoF sample" in r.stderr and "T00..T23" in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_out_as_users_write_it(tmp_path, eval_results, catalogue):
    # "results/" for --out and --merge-into: the lock goes beside, never inside, and mdreg-eval then
    # takes the directory as its own; the printed paths have no "//" and name config.toml.
    out = tmp_path / "results"
    shutil.copytree(eval_results, out)
    est = write_csv(tmp_path / "est.csv", ROT, [[MILK0, "m", "0"]])
    r = score("--catalogue", catalogue, "--estimates", est, "--out", f"{out}/", "--merge-into", f"{out}/")
    assert sorted(os.listdir(out)) == ["config.toml", "results.csv", "results.h5", "summary.csv"], os.listdir(out)
    assert (tmp_path / ".results.lock").exists()
    assert f"results: {out}/results.csv, {out}/summary.csv, {out}/results.h5, {out}/config.toml" in r.stdout
    assert "//" not in r.stdout
    run([tool("mdreg-eval"), "--catalogue", catalogue, "--out", f"{out}/", "--measures", "ORB", "--quiet"])
    assert mdreg.Results(out).measures == ["ORB"]
    # mine/ fresh, relative to the working directory, then through a link with a trailing slash.
    env = dict(os.environ, PYTHONPATH=str(REPO / "python"))
    for target in ("mine/", "./mine", "link/"):
        if target == "link/":
            os.symlink("mine", tmp_path / "link")
        p = subprocess.run(
            [sys.executable, "-m", "mdreg", "score", "--catalogue", str(catalogue), "--estimates", str(est)]
            + ["--out", target, "--force"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            env=env,
        )
        assert p.returncode == 0, p.stderr
        assert sorted(os.listdir(tmp_path / "mine")) == ["config.toml", "results.csv", "results.h5", "summary.csv"]
        assert "//" not in p.stdout
    assert (tmp_path / "link").is_symlink()
