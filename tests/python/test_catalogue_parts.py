"""Schema version 3 (issue 25, item 1; dataset/SCHEMA.md "Edits in O(edit)"): a catalogue is an
index file and part files in <catalogue_id>.parts reached through external links. `mdreg-dataset upgrade`
converts a version-2 file with every sample and array unchanged; an edit rewrites only the scene it
touches; both readers (mdreg.Catalogue with h5py, the C++ reader through the CLI and _core) accept
only links of the naming rule, checked before they are followed, and refuse while HDF5_EXT_PREFIX is
set; mdreg-eval and a Dask batch read a version-3 catalogue as they read version 2.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import mdreg
from conftest import REPO, run, tool
from test_batch import assert_same_results

V2 = {**os.environ, "MDREG_CATALOGUE_VERSION": "2"}


def _ds(*args, env=None, check=True):
    r = subprocess.run([str(tool("mdreg-dataset")), *map(str, args)], capture_output=True, text=True, env=env)
    if check and r.returncode != 0:
        pytest.fail(f"mdreg-dataset {' '.join(map(str, args))} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    return r


def _parts_name(index: Path) -> str:
    """The parts directory's name: <catalogue_id>.parts beside the index (SCHEMA.md "Parts")."""
    with h5py.File(index, "r") as f:
        return f.attrs["catalogue_id"] + ".parts"


def _parts(index: Path) -> Path:
    return Path(index).parent / _parts_name(index)


def _copy(src: Path, dst: Path) -> Path:
    """A catalogue copied to another directory: its index and its parts directory."""
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy(src, dst / src.name)
    if _parts(src).is_dir():
        shutil.copytree(_parts(src), dst / _parts_name(src))
    return dst / src.name


@pytest.fixture(scope="module")
def v2(tmp_path_factory, data) -> Path:
    """A version-2 catalogue of every kind: a synthesized scene with rotation and view samples, a
    captured pair (pair and pair_rotation samples) and a TUM sequence at gaps 1 and 2 (frames stored
    once, pair samples linked to them)."""
    path = tmp_path_factory.mktemp("v2") / "cat.h5"
    kinect, pcd = data / "kinect", data / "kinect" / "grabber_sequences" / "pcd"
    milk = kinect / "milk_cartoon_all_small_clorox.pcd"
    frames = sorted(pcd.glob("*.pcd"))
    _ds(
        "ingest", "--catalogue", path, "--scene", "milk", "--a", milk, "--synthesize-b", "kinect", "--seed", "1", env=V2
    )
    _ds("ingest", "--catalogue", path, "--scene", "grabber", "--a", frames[0], "--b", frames[1], env=V2)
    _ds("rotate", "--catalogue", path, "--rotations", "0,30", "--quiet", env=V2)
    _ds("view", "--catalogue", path, "--scene", "milk", "--pose", "10,-5,0,0,0,0.1", env=V2)
    seq = path.parent / "seq"
    env = {**V2, "PYTHONPATH": f"{REPO / 'python'}:{REPO / 'tests' / 'python'}"}
    subprocess.run(
        [sys.executable, str(REPO / "tests" / "python" / "tum_sequence.py"), str(seq), *map(str, frames[:3])],
        check=True,
        env=env,
    )
    _ds("import-tum", "--catalogue", path, "--root", seq, env=V2)
    _ds("import-tum", "--catalogue", path, "--root", seq, "--pairs-gap", "2", env=V2)
    return path


@pytest.fixture(scope="module")
def v3(v2, tmp_path_factory) -> Path:
    path = _copy(v2, tmp_path_factory.mktemp("v3"))
    r = _ds("upgrade", "--catalogue", path)
    assert "schema version 2 -> 3" in r.stdout
    return path


def _same(a, b, where):
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), where
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b), where
    else:
        assert a == b, where


def test_upgrade_keeps_every_scene_sample_and_array(v2, v3):
    with mdreg.Catalogue(v2) as old, mdreg.Catalogue(v3) as new:
        assert old.schema_version == 2 and new.schema_version == 3 and _parts(new.path).is_dir()
        assert old.catalogue_id == new.catalogue_id
        assert old.attributes["created_utc"] == new.attributes["created_utc"]
        assert old.scenes() == new.scenes() and len(old.scenes()) == 5
        assert list(map(repr, old.samples())) == list(map(repr, new.samples())) and len(old) == len(new) == 9
        for name in old.scenes():
            a, b = old.load_scene(name), new.load_scene(name)
            for field in ("b_origin", "gt", "is_static", "width", "height", "intrinsics", "meta"):
                _same(getattr(a, field), getattr(b, field), f"{name}.{field}")
            _same(a.T_b_from_a, b.T_b_from_a, name)
            for frame in ("a", "b"):
                _same(getattr(a, frame).xyz, getattr(b, frame).xyz, f"{name}.{frame}.xyz")
                _same(getattr(a, frame).rgb, getattr(b, frame).rgb, f"{name}.{frame}.rgb")
        for info in old.samples():
            sa, sb = old.load_sample(info.id), new.load_sample(info.id)
            for field in sa.__dataclass_fields__:
                if field != "frame":
                    _same(getattr(sa, field), getattr(sb, field), f"{info.id}.{field}")
            _same(sa.xyz, sb.xyz, f"{info.id}.xyz")
            _same(sa.rgb, sb.rgb, f"{info.id}.rgb")
    # The C++ reader sees the same catalogue, and the frames stored once stay stored once.
    a, b = _ds("info", "--catalogue", v2, "--json"), _ds("info", "--catalogue", v3, "--json")
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    assert ja["scenes"] == jb["scenes"]
    frames = [_ds("info", "--catalogue", p).stdout.splitlines()[1] for p in (v2, v3)]
    assert frames[0].split(", about")[0] == frames[1].split(", about")[0] and "12 frames stored" in frames[0], frames
    _ds("verify", "--catalogue", v3, "--quiet")
    assert "nothing to do" in _ds("upgrade", "--catalogue", v3).stdout


def test_plain_h5py_reads_through_the_links_from_anywhere(v3, tmp_path):
    """The layout keeps h5py.File("cat.h5") the way in: the links resolve beside the index and the
    part, whatever the working directory."""
    with h5py.File(v3, "r") as f:
        assert int(f.attrs["schema_version"]) == 3
        seq = f["scenes/seq_00000_00001"]
        assert seq["A/xyz"].shape == seq["samples/pair/rgb"].shape[:2] + (3,)
        assert np.array_equal(seq["B/rgb"][()], f["scenes/seq_00001_00002/A/rgb"][()])
        assert np.array_equal(seq["samples/pair/xyz"][()], seq["B/xyz"][()], equal_nan=True)
        assert len(f["scenes/milk/samples"]) == 3


def test_an_edit_rewrites_only_its_scene(v3, tmp_path):
    path = _copy(v3, tmp_path)
    d = _parts(path)

    def files():  # the part files (the high-water mark .next-part is rewritten by every edit)
        return {p.name: p.stat().st_ino for p in d.iterdir() if not p.name.startswith(".")}

    before = files()
    _ds("rotate", "--catalogue", path, "--scene", "grabber", "--rotations", "45", "--quiet")
    after = files()
    new = sorted(set(after) - set(before))
    assert len(new) == 1 and new[0].startswith("grabber.") and new[0].endswith(".h5"), new
    assert all(after[n] == before[n] for n in before), "a part the edit did not touch was rewritten"
    with mdreg.Catalogue(path) as cat:
        assert "grabber/rot_+045.00" in cat.sample_ids() and len(cat) == 10
    # The superseded part is an orphan now, removed by the next writer.
    old = [n for n in before if n.startswith("grabber.")]
    _ds("rotate", "--catalogue", path, "--scene", "milk", "--rotations", "45", "--quiet")
    assert not any((d / n).exists() for n in old) and (d / new[0]).exists()
    _ds("verify", "--catalogue", path, "--quiet")


def _plant(path: Path, scene: str, filename: str, obj: str = "/"):
    with h5py.File(path, "r+") as f:
        del f[f"scenes/{scene}"]
        f[f"scenes/{scene}"] = h5py.ExternalLink(filename, obj)


def _part_of(path: Path, scene: str) -> str:
    with h5py.File(path, "r") as f:
        return f["scenes"].get(scene, getlink=True).filename


def _refused_by_both(path: Path, fragment: str, env=None, read_scene=None):
    """mdreg.Catalogue (opening, or reading `read_scene`) and the C++ reader (info, or verify when
    a scene is to be read) refuse it."""
    with pytest.raises(mdreg.Error) as e:
        with mdreg.Catalogue(path) as cat:
            if read_scene:
                cat.load_scene(read_scene)
    assert fragment in str(e.value), str(e.value)
    # info reads the index alone (its summaries); verify reads every part.
    r = _ds("verify" if read_scene else "info", "--catalogue", path, env=env, check=False)
    assert r.returncode == 1 and fragment in r.stderr, r.stderr


@pytest.mark.parametrize(
    "plant, fragment",
    [
        ("absolute", "is an external link to the file '/"),
        ("climbs", "is an external link to the file '{parts}/../"),
        ("other_dir", "is an external link to the file 'elsewhere/"),
        ("wrong_name", "is an external link to the file '{parts}/grabber.1.h5'"),
        ("leading_zero", "is an external link to the file '{parts}/milk.01.h5'"),
        ("object", "is an external link to the object '/samples'"),
        ("old_rule", "is an external link to the file 'cat.h5.d/"),
    ],
)
def test_index_links_outside_the_rule_are_refused(v3, tmp_path, plant, fragment):
    path = _copy(v3, tmp_path / "c")
    parts = _parts_name(path)
    real = _part_of(path, "milk")  # <catalogue_id>.parts/milk.<generation>.h5
    planted = tmp_path / "elsewhere"
    planted.mkdir()
    shutil.copy(path.parent / real, planted / Path(real).name)  # a valid scene, in the wrong place
    name = Path(real).name
    (path.parent / "cat.h5.d").mkdir()
    shutil.copy(path.parent / real, path.parent / "cat.h5.d" / name)  # the rule before: <index name>.d
    target = {
        "absolute": (str(planted / name), "/"),
        "climbs": (f"{parts}/../elsewhere/{name}", "/"),
        "other_dir": (f"elsewhere/{name}", "/"),
        "wrong_name": (f"{parts}/grabber.1.h5", "/"),
        "leading_zero": (f"{parts}/milk.01.h5", "/"),
        "object": (real, "/samples"),
        "old_rule": (f"cat.h5.d/{name}", "/"),
    }[plant]
    _plant(path, "milk", *target)
    _refused_by_both(path, fragment.format(parts=parts))
    _refused_by_both(path, "/scenes/milk")
    _refused_by_both(path, f"expected an external link to {parts}/milk.<generation>.h5 : /")


def test_an_index_naming_another_catalogues_parts_is_refused(v3, tmp_path):
    """A stranger's index beside ours, its catalogue_id changed, still linking our parts: its links
    name a parts directory that is not its own, and both readers refuse it naming the link."""
    path = _copy(v3, tmp_path / "c")
    ours = _parts_name(path)
    stranger = path.parent / "stranger.h5"
    shutil.copy(path, stranger)
    with h5py.File(stranger, "r+") as f:
        f.attrs["catalogue_id"] = "0123456789abcdef0123456789abcdef"
    _refused_by_both(stranger, f"is an external link to the file '{ours}/frames.")
    _refused_by_both(stranger, "expected an external link to 0123456789abcdef0123456789abcdef.parts/frames.")
    r = _ds("rotate", "--catalogue", stranger, "--scene", "milk", "--rotations", "5", "--quiet", check=False)
    assert r.returncode == 1 and f"is an external link to the file '{ours}/" in r.stderr, r.stderr
    # An id that is no plain hex name cannot name a directory at all.
    for bad in ("../c", "ABC", "", "a" * 65):
        with h5py.File(stranger, "r+") as f:
            f.attrs["catalogue_id"] = bad
        _refused_by_both(stranger, "/ attribute 'catalogue_id': is '")
        _refused_by_both(stranger, "lowercase hex digits, which name the parts directory")
    _ds("verify", "--catalogue", path, "--quiet")


def test_a_renamed_index_stays_readable(v3, tmp_path):
    """The parts directory is named from the catalogue's id, not the index's file name: `mv` within
    its directory keeps the catalogue whole for both readers and plain h5py."""
    path = _copy(v3, tmp_path / "c")
    moved = path.parent / "renamed.h5"
    path.rename(moved)
    with mdreg.Catalogue(moved) as cat:
        assert len(cat) == 9 and cat.load_sample("milk/rot_+030.00").xyz.shape[2] == 3
    with h5py.File(moved, "r") as f:
        assert len(f["scenes/milk/samples"]) == 3 and f["scenes/grabber/B/rgb"].shape[2] == 3
    _ds("verify", "--catalogue", moved, "--quiet")
    assert "5 scene(s), 9 sample(s)" in _ds("info", "--catalogue", moved).stdout
    _ds("rotate", "--catalogue", moved, "--scene", "milk", "--rotations", "12", "--quiet")
    with mdreg.Catalogue(moved) as cat:
        assert "milk/rot_+012.00" in cat.sample_ids()


def test_a_copy_beside_the_original_is_edited_without_breaking_it(v3, tmp_path):
    """`cp cat.h5 copy.h5`: both indices name the same parts. Each edit writes new parts, and a
    writer removes a part only when no index of that catalogue_id in the directory names it, so
    edits of either (twice, so that the second writer looks for orphans) keep the other whole."""
    path = _copy(v3, tmp_path / "c")
    copy = path.parent / "copy.h5"
    shutil.copy(path, copy)
    before = set(os.listdir(_parts(path)))
    for angle in ("45", "50"):
        _ds("rotate", "--catalogue", copy, "--scene", "grabber", "--rotations", angle, "--quiet")
    assert before <= set(os.listdir(_parts(path))), "a part the original names was removed"
    with mdreg.Catalogue(path) as cat, mdreg.Catalogue(copy) as other:
        assert len(cat) == 9 and len(other) == 11 and "grabber/rot_+050.00" in other.sample_ids()
        assert cat.load_sample("grabber/rot_+030.00").xyz.shape == other.load_sample("grabber/rot_+050.00").xyz.shape
    _ds("rotate", "--catalogue", path, "--scene", "milk", "--rotations", "7", "--quiet")
    _ds("rotate", "--catalogue", path, "--scene", "milk", "--rotations", "8", "--quiet")
    for p in (path, copy):
        _ds("verify", "--catalogue", p, "--quiet")
    with mdreg.Catalogue(copy) as other:
        assert "milk/rot_+007.00" not in other.sample_ids() and len(other) == 11
    # `remove` of the copy keeps what the original names; of the original, the parts directory too.
    r = _ds("remove", "--catalogue", copy)
    assert "kept for the copies" in r.stdout and not copy.exists(), r.stdout
    with mdreg.Catalogue(path) as cat:
        assert len(cat) == 11
    _ds("verify", "--catalogue", path, "--quiet")
    named = set()
    with h5py.File(path, "r") as f:
        for group in ("scenes", "frames"):
            named |= {Path(f[group].get(n, getlink=True).filename).name for n in f[group]}
    files = {f for f in os.listdir(_parts(path)) if not f.startswith(".")}  # not the high-water mark
    assert files == named, "remove left parts that no index names"
    parts = _parts(path)
    r = _ds("remove", "--catalogue", path)
    assert not path.exists() and not parts.exists(), r.stdout


def test_writers_of_two_copies_take_turns_on_the_parts_lock(v3, tmp_path):
    """The lock is per parts directory: a writer of a copy waits while the parts' lock is held."""
    import fcntl

    path = _copy(v3, tmp_path / "c")
    copy = path.parent / "copy.h5"
    shutil.copy(path, copy)
    lock = path.parent / f".{_parts_name(path)}.lock"
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        r = _ds(
            "rotate", "--catalogue", copy, "--scene", "milk", "--rotations", "5", "--lock-timeout", "1", check=False
        )
    assert r.returncode == 1 and "is being written by another process" in r.stderr and str(lock) in r.stderr, r.stderr
    _ds("rotate", "--catalogue", copy, "--scene", "milk", "--rotations", "5", "--quiet")


def test_a_part_that_is_missing_or_a_link_is_refused_when_read(v3, tmp_path):
    path = _copy(v3, tmp_path / "c")
    part = path.parent / _part_of(path, "milk")
    hidden = tmp_path / "hidden.h5"
    part.rename(hidden)
    _refused_by_both(path, "which does not exist", read_scene="milk")
    part.symlink_to(hidden)
    _refused_by_both(path, "which is not a regular file", read_scene="milk")


def test_a_scene_parts_frame_link_outside_the_rule_is_refused(v3, tmp_path):
    path = _copy(v3, tmp_path / "c")
    part = path.parent / _part_of(path, "seq_00000_00001")
    with h5py.File(part, "r+") as f:
        link = f.get("A", getlink=True)
        assert isinstance(link, h5py.ExternalLink) and link.filename.startswith("frames.")
        del f["A"]
        f["A"] = h5py.ExternalLink(str(part.parent / link.filename), link.path)  # absolute: refused
    _refused_by_both(path, "/A: is an external link to the file '/", read_scene="seq_00000_00001")
    with h5py.File(part, "r+") as f:
        del f["A"]
        f["A"] = h5py.ExternalLink(link.filename, "/../x")
    _refused_by_both(path, "/A: is an external link to the object '/../x'", read_scene="seq_00000_00001")


def test_a_bad_frame_in_a_frames_part_is_refused_when_read(v3, tmp_path):
    path = _copy(v3, tmp_path / "c")
    """A frames part is checked a frame at a time, the frames a scene links when it is first read."""
    with h5py.File(path, "r") as f:
        key = f["scenes/seq_00000_00001"].get("A", getlink=True).path[1:]  # the scene's A
        link = f["frames"].get(key, getlink=True)
    with h5py.File(path.parent / link.filename, "r+", libver=("earliest", "v110")) as f:
        f[link.path].attrs["width"] = np.int64(2)
    _refused_by_both(path, f"{link.path}/rgb", read_scene="seq_00000_00001")
    _refused_by_both(path, "has shape (480, 640, 3)", read_scene="seq_00000_00001")


def test_hdf5_ext_prefix_is_refused(v3, tmp_path, monkeypatch):
    """HDF5 looks in HDF5_EXT_PREFIX first: a part planted there would be read instead of ours."""
    planted = tmp_path / "planted"
    shutil.copytree(_parts(v3), planted / _parts_name(v3))
    env = {**os.environ, "HDF5_EXT_PREFIX": str(planted)}
    monkeypatch.setenv("HDF5_EXT_PREFIX", str(planted))
    _refused_by_both(v3, "HDF5_EXT_PREFIX is set", env=env)
    r = _ds("rotate", "--catalogue", v3, "--scene", "milk", "--rotations", "5", env=env, check=False)
    assert r.returncode == 1 and "HDF5_EXT_PREFIX is set" in r.stderr


def test_a_symlinked_catalogue_is_edited_at_its_target(v3, tmp_path):
    path = _copy(v3, tmp_path / "real")
    link = tmp_path / "link.h5"
    link.symlink_to(path)
    _ds("rotate", "--catalogue", link, "--scene", "milk", "--rotations", "7", "--quiet")
    assert link.is_symlink() and not (tmp_path / _parts_name(path)).exists() and _parts(path).is_dir()
    with mdreg.Catalogue(link) as cat:
        assert "milk/rot_+007.00" in cat.sample_ids()


def test_mdreg_eval_and_a_dask_batch_read_version_3_as_version_2(catalogue, eval_results, tmp_path):
    """The session catalogue (version 2) upgraded: mdreg-eval's rows and a 2-worker batch's equal
    mdreg-eval's on the version-2 file."""
    path = _copy(catalogue, tmp_path / "v3")
    _ds("upgrade", "--catalogue", path)
    out = tmp_path / "eval"
    run([tool("mdreg-eval"), "--catalogue", path, "--out", out, "--threads", "2", "--quiet"])
    assert_same_results(mdreg.Results(out), mdreg.Results(eval_results))
    batch = tmp_path / "batch"
    run(
        [
            sys.executable,
            "-m",
            "mdreg",
            "batch",
            path,
            "--out",
            batch,
            "--workers",
            "2",
            "--threads",
            "1",
            "--no-progress",
        ],
        env={**os.environ, "PYTHONPATH": str(REPO / "python")},
    )
    assert_same_results(mdreg.Results(batch, catalogue=path), mdreg.Results(eval_results))


def _set_summary(path: Path, scene: str, text: str):
    with h5py.File(path, "r+", libver=("earliest", "v110")) as f:
        del f[f"summaries/{scene}"]
        f[f"summaries/{scene}"] = text


def test_info_reads_the_index_alone(v3, tmp_path):
    """`info` prints every scene from the index's summaries (SCHEMA.md "Scene summaries"): with a
    scene part's bytes destroyed it still prints the same (and mdreg.Catalogue lists the samples),
    while verify, which reads every part, fails naming that part."""
    path = _copy(v3, tmp_path / "c")
    before = _ds("info", "--catalogue", path).stdout
    part = path.parent / _part_of(path, "milk")
    size = part.stat().st_size
    part.write_bytes(b"\0" * size)  # same size: the byte count info prints stays the same
    assert _ds("info", "--catalogue", path).stdout == before
    # --json prints each scene's whole record, meta included, so it reads every part
    r = _ds("info", "--catalogue", path, "--json", check=False)
    assert r.returncode == 1 and part.name in r.stderr, r.stderr
    assert "5 scene(s), 9 sample(s), 12 frames stored" in _ds("info", "--catalogue", path).stdout
    with mdreg.Catalogue(path) as cat:
        assert len(cat.samples()) == 9
    r = _ds("verify", "--catalogue", path, "--quiet", check=False)
    assert r.returncode == 1 and part.name in r.stderr, r.stderr


def test_a_summary_of_another_part_is_not_used(v3, tmp_path):
    """A summary names the part it was made from; one of another part (an index edited by other
    means) is ignored and the scene's part read instead, by both readers."""
    path = _copy(v3, tmp_path / "c")
    with h5py.File(path, "r") as f:
        summary = json.loads(f["summaries/milk"][()])
    summary["part"], summary["samples"], summary["frames"] = "milk.999.h5", [], 0
    _set_summary(path, "milk", json.dumps(summary))
    assert "  milk: 640x480, B synthesized, gt exact, 3 samples\n" in _ds("info", "--catalogue", path).stdout
    with mdreg.Catalogue(path) as cat:
        assert len(cat.samples("milk")) == 3


@pytest.mark.parametrize("stale", ["summary", "part"])
def test_verify_names_a_summary_that_disagrees_with_its_part_and_upgrade_rewrites_it(v3, tmp_path, stale):
    """A summary is made from its part when the part is written; if either is changed by other means
    (h5py) they disagree: verify names the scene and the fields (info would print the summary's),
    and upgrade writes the summary again from the part, after which verify passes."""
    path = _copy(v3, tmp_path / "c")
    if stale == "summary":
        with h5py.File(path, "r") as f:
            summary = json.loads(f["summaries/milk"][()])
        summary["samples"][0]["reference_angle_deg"] += 1.0  # info would print the summary's
        _set_summary(path, "milk", json.dumps(summary))
    else:
        with h5py.File(path.parent / _part_of(path, "milk"), "r+") as f:
            meta = json.loads(f["meta_json"][()])
            meta["source_a"] = {"path": "edited with h5py"}  # a field the summary holds (info lists it)
            del f["meta_json"]
            f.create_dataset("meta_json", data=json.dumps(meta), dtype=h5py.string_dtype("utf-8"))
    field = "samples" if stale == "summary" else "meta"
    part = path.parent / _part_of(path, "milk")
    said = f"/summaries/milk disagrees with its part {part} in {field} (the part or the summary was changed"
    r = _ds("verify", "--catalogue", path, "--quiet", check=False)
    assert r.returncode == 1 and f"scene milk: {said}" in r.stderr and r.stderr.count("disagrees") == 1, r.stderr
    r = _ds("upgrade", "--catalogue", path)
    assert f"replacing {said}" in r.stderr and "wrote the summaries of 1 scene(s)" in r.stdout, (r.stdout, r.stderr)
    _ds("verify", "--catalogue", path, "--quiet")
    info = json.loads(_ds("info", "--catalogue", path, "--json").stdout)
    (milk,) = [s for s in info["scenes"] if s["name"] == "milk"]
    assert len(milk["samples"]) == 3 and (stale == "summary" or milk["meta"]["source_a"]["path"] == "edited with h5py")
    assert stale == "summary" or "\n      A: edited with h5py\n" in _ds("info", "--catalogue", path).stdout


def test_upgrade_removes_a_summary_that_would_be_over_the_limit(v3, tmp_path):
    """A part whose meta grew (h5py) past what a summary may hold: upgrade removes the stale summary,
    which it cannot replace, and commits (info then reads that scene's part); verify passes."""
    path = _copy(v3, tmp_path / "c")
    limit = mdreg.catalogue.schema_table()["max_json_bytes"]
    with h5py.File(path.parent / _part_of(path, "milk"), "r+") as f:
        # A field the summary holds, grown: the meta's other fields (which it does not) are dropped,
        # so that the summary is over the limit while the meta is not.
        meta = {"noise_model": json.loads(f["meta_json"][()])["noise_model"], "source_a": {"path": ""}}
        meta["source_a"]["path"] = "x" * (limit - len(json.dumps(meta)) - 10)  # meta_json within the limit
        del f["meta_json"]
        f.create_dataset("meta_json", data=json.dumps(meta), dtype=h5py.string_dtype("utf-8"))
    r = _ds("upgrade", "--catalogue", path)
    assert "removed 1 summary(ies) now over max_json_bytes" in r.stdout, (r.stdout, r.stderr)
    with h5py.File(path, "r") as f:
        assert "milk" not in f["summaries"] and "grabber" in f["summaries"]
    _ds("verify", "--catalogue", path, "--quiet")
    info = json.loads(_ds("info", "--catalogue", path, "--json").stdout)
    assert [len(s["meta"]["source_a"]["path"]) for s in info["scenes"] if s["name"] == "milk"] == [
        len(meta["source_a"]["path"])
    ]
    # the listing reads that scene from its part
    assert f"\n      A: {meta['source_a']['path']}\n" in _ds("info", "--catalogue", path).stdout


@pytest.mark.parametrize(
    "change, fragment",
    [
        (lambda s: {k: v for k, v in s.items() if k != "frames"}, "frames"),
        (lambda s: {**s, "extra": 1}, "extra"),
        (lambda s: {**s, "width": 99999}, "width"),
        (lambda s: {**s, "samples": [{"name": "x"}]}, "samples"),
        (lambda s: {**s, "samples": [{**s["samples"][0], "kind": "warp"}]}, "samples kind"),
        (lambda s: "[" * 100 + "]" * 100, "nested deeper than 64 levels"),
        (lambda s: {**s, "meta": {**s["meta"], "tool": {}}}, "meta: expected an object of the scene's meta fields"),
        (lambda s: {**s, "meta": {"source_a": {"path": "a", "sha256": "0"}}}, "meta: expected an object"),
        (lambda s: {**s, "meta": {"source_a": "a"}}, "meta: expected an object"),
        (lambda s: {**s, "meta": {"residual": {"rotation_deg": "1"}}}, "meta: expected an object"),
        (lambda s: {**s, "meta": {"source_b": {"path": 7}}}, "meta: expected an object"),
        (lambda s: {**s, "meta": {"noise_model": {"random_seed": 1.5}}}, "meta: expected an object"),
        (lambda s: {**s, "meta": {"noise_model": {"random_seed": 2**64}}}, "meta: expected an object"),
        # NaN is no JSON: nlohmann refuses it, and Python's json (which takes it) is told to
        (lambda s: json.dumps({**s, "samples": [{**s["samples"][0], "rotation_deg": float("nan")}]}), "is not JSON"),
        (lambda s: json.dumps({**s, "frames": 12345}).replace("12345", "1e400"), "is not JSON"),  # beyond a double
        (lambda s: "\ufeff" + json.dumps(s), "is not JSON"),  # a byte-order mark
        (
            lambda s: json.dumps({**s, "samples": [{**s["samples"][0], "name": "x"}]}).replace('"x"', '"\\ud800"'),
            "is not JSON",
        ),
        (lambda s: {**s, "meta": {"noise_model": {"random_seed": 1.0}}}, "meta: expected an object"),
        (lambda s: {**s, "meta": {"residual": {"rotation_deg": True}}}, "meta: expected an object"),
    ],
)
def test_a_bad_summary_is_refused_by_both_readers(v3, tmp_path, change, fragment):
    path = _copy(v3, tmp_path / "c")
    with h5py.File(path, "r") as f:
        summary = json.loads(f["summaries/milk"][()])
    changed = change(summary)
    _set_summary(path, "milk", changed if isinstance(changed, str) else json.dumps(changed))
    r = _ds("info", "--catalogue", path, check=False)
    assert r.returncode == 1 and "/summaries/milk" in r.stderr and fragment in r.stderr, r.stderr
    with pytest.raises(mdreg.Error) as e:
        with mdreg.Catalogue(path) as cat:
            cat.samples()
    assert "/summaries/milk" in str(e.value) and fragment in str(e.value), str(e.value)


@pytest.mark.parametrize(
    "meta",
    [
        {"noise_model": {"random_seed": 2**64 - 1}},
        {"noise_model": {"random_seed": -(2**63)}},
        {"residual": {"rotation_deg": None, "translation_m": 0}},
        {"residual": {}, "source_a": {}},
        {},
    ],
)
def test_a_summary_at_the_edges_of_its_types_is_read_by_both_readers(v3, tmp_path, meta):
    path = _copy(v3, tmp_path / "c")
    with h5py.File(path, "r") as f:
        summary = json.loads(f["summaries/milk"][()])
    _set_summary(path, "milk", json.dumps({**summary, "meta": meta}))
    milk = _scene_block(_ds("info", "--catalogue", path).stdout, "milk")
    seed = meta.get("noise_model", {}).get("random_seed")
    assert ("B synthesized: seed " in milk) == (seed is not None) and ", residual " not in milk, milk
    assert seed is None or milk.endswith(f"B synthesized: seed {seed}") or f"B synthesized: seed {seed}\n" in milk, milk
    with mdreg.Catalogue(path) as cat:
        assert len(cat.samples("milk")) == 3


def test_info_lists_the_typed_fields_of_a_hostile_part_meta(v3, tmp_path):
    """A scene read from its part (no summary): its meta_json's listed fields of another type are
    not listed, and nothing else breaks (before, info indexed them unchecked)."""
    path = _copy(v3, tmp_path / "c")
    with h5py.File(path, "r+", libver=("earliest", "v110")) as f:
        del f["summaries/grabber"]
    with h5py.File(path.parent / _part_of(path, "grabber"), "r+") as f:
        meta = json.loads(f["meta_json"][()])
        meta["residual"], meta["source_a"] = {"rotation_deg": "x", "translation_m": None}, {"path": 7}
        meta["noise_model"] = {"random_seed": [1]}
        del f["meta_json"]
        f.create_dataset("meta_json", data=json.dumps(meta), dtype=h5py.string_dtype("utf-8"))
    grabber = _scene_block(_ds("info", "--catalogue", path).stdout, "grabber")
    assert grabber.startswith("  grabber: 640x480, B captured, gt estimated, ") and "residual" not in grabber, grabber
    assert "A: " not in grabber and "seed" not in grabber and f"B: {meta['source_b']['path']}" in grabber, grabber


def test_a_summary_holds_the_listed_meta_and_lists_as_the_whole_file_does(v2, v3):
    """A summary keeps, of its scene's meta, only the fields info lists (the schema table's
    summary_meta); the listing made from the summaries is the one a version-2 file gives."""
    listed = mdreg.catalogue.schema_table()["summary_meta"]
    with h5py.File(v3, "r") as f:
        metas = {n: json.loads(f["summaries"][n][()])["meta"] for n in f["summaries"]}
    with mdreg.Catalogue(v3) as cat:
        for name, meta in metas.items():
            whole = cat.scene(name).meta
            assert meta == {k: {f: whole[k][f] for f in listed[k] if f in whole[k]} for k in listed if k in whole}
    assert any("residual" in m for m in metas.values()) and any("noise_model" in m for m in metas.values())
    a, b = (_ds("info", "--catalogue", p).stdout.splitlines()[2:] for p in (v2, v3))
    assert a == b and any("residual" in line for line in a) and any("B synthesized: seed" in line for line in a)


def test_a_summary_of_the_whole_meta_is_refused_and_upgrade_writes_it_again(v3, tmp_path):
    """A summary as an earlier mdreg wrote it (the scene's whole meta): both readers refuse it,
    naming upgrade, which writes it again from its part."""
    path = _copy(v3, tmp_path / "c")
    with mdreg.Catalogue(path) as cat:
        whole = cat.scene("grabber").meta
    with h5py.File(path, "r") as f:
        summary = json.loads(f["summaries/grabber"][()])
    _set_summary(path, "grabber", json.dumps({**summary, "meta": whole}))
    r = _ds("info", "--catalogue", path, check=False)
    assert r.returncode == 1 and "/summaries/grabber: meta: expected" in r.stderr and "upgrade" in r.stderr, r.stderr
    with pytest.raises(mdreg.Error, match="/summaries/grabber: meta: expected .* upgrade"):
        with mdreg.Catalogue(path) as cat:
            cat.samples()
    r = _ds("upgrade", "--catalogue", path)
    assert "wrote the summaries of 1 scene(s)" in r.stdout, (r.stdout, r.stderr)
    with h5py.File(path, "r") as f:
        assert json.loads(f["summaries/grabber"][()]) == summary
    _ds("verify", "--catalogue", path, "--quiet")


def test_summaries_are_checked_when_the_index_is_opened(v3, tmp_path):
    path = _copy(v3, tmp_path / "c")
    with h5py.File(path, "r+", libver=("earliest", "v110")) as f:
        f["summaries/nosuch"] = "{}"
    _refused_by_both(path, "/summaries/nosuch: names no scene of /scenes")
    with h5py.File(path, "r+", libver=("earliest", "v110")) as f:
        del f["summaries/nosuch"]
        del f["summaries/milk"]
        f["summaries/milk"] = np.zeros(3)
    _refused_by_both(path, "/summaries/milk: has type float64")
    with h5py.File(path, "r+", libver=("earliest", "v110")) as f:
        del f["summaries/milk"]
        f["summaries/milk"] = "x" * (8 * 1024 * 1024 + 1)
    _refused_by_both(path, "8388608 bytes")
    # Its storage too (the C++ reader checks it with the summaries, after the links)
    with h5py.File(path, "r+", libver=("earliest", "v110")) as f:
        del f["summaries/milk"]
        f["summaries"].create_dataset("milk", shape=(1,), dtype="S16", external=[(str(tmp_path / "ext.bin"), 0, 16)])
    _refused_by_both(path, "/summaries/milk: stores its data in the external file")


def test_upgrade_adds_the_summaries_an_index_lacks(v3, tmp_path):
    """An index without summaries (written before them) is read from its parts; `upgrade` adds them
    (the index alone is rewritten) and then does nothing."""
    path = _copy(v3, tmp_path / "c")

    def scenes():  # the listing (from the summaries when they are there); the index's size changes
        return _listing(path)

    before = scenes()
    parts = sorted(os.listdir(_parts(path)))
    with h5py.File(path, "r+", libver=("earliest", "v110")) as f:
        del f["summaries"]
    assert scenes() == before
    assert "wrote the summaries of 5 scene(s)" in _ds("upgrade", "--catalogue", path).stdout
    assert sorted(os.listdir(_parts(path))) == parts
    with h5py.File(path, "r") as f:
        assert sorted(f["summaries"]) == sorted(f["scenes"])
    assert scenes() == before
    _ds("verify", "--catalogue", path, "--quiet")  # every summary field against its part
    assert "nothing to do" in _ds("upgrade", "--catalogue", path).stdout


def _scene_block(listing: str, scene: str) -> str:
    """The lines `info` lists for one scene: its own line and the indented ones below it."""
    lines = listing.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith(f"  {scene}: "))
    end = next((i for i in range(at + 1, len(lines)) if not lines[i].startswith("      ")), len(lines))
    return "\n".join(lines[at:end])


def _listing(path: Path) -> list:
    """`info`'s listing of every scene (from the summaries where there are), without the lines
    that give the index's own size."""
    lines = _ds("info", "--catalogue", path).stdout.splitlines()
    return [lines[1].split(", about")[0]] + lines[2:]


def _rotate(path: Path, angle: str, scene: str = "grabber"):
    return _ds("rotate", "--catalogue", path, "--scene", scene, "--rotations", angle, "--quiet")


def test_a_copy_that_cannot_be_read_keeps_every_part(v3, tmp_path):
    """A writer removes orphans only when it can tell what every possible index of its id beside it
    names (SCHEMA.md "Parts"): a copy held open for writing (HDF5's file lock) makes it remove none,
    saying which file, and the copy reads whole once it is closed."""
    path = _copy(v3, tmp_path / "c")
    copy = path.parent / "copy.h5"
    shutil.copy(path, copy)
    _rotate(copy, "45")  # a part only the copy names
    orphan = _parts(path) / "grabber.999.h5"
    shutil.copy(path.parent / _part_of(path, "grabber"), orphan)  # named by no index
    with h5py.File(copy, "r+"):
        r = _rotate(path, "46")
        assert f"{copy}" in r.stderr and "no orphan parts were removed" in r.stderr, r.stderr
    assert orphan.exists()
    _ds("verify", "--catalogue", copy, "--quiet")
    with mdreg.Catalogue(copy) as cat:
        assert "grabber/rot_+045.00" in cat.sample_ids()
    # Readable again: the next writer removes the orphan, and nothing the copy names.
    r = _rotate(path, "47")
    assert "no orphan parts" not in r.stderr and not orphan.exists(), r.stderr
    _ds("verify", "--catalogue", copy, "--quiet")
    # `remove` fails closed the same way: the original goes, every part stays.
    shutil.copy(path.parent / _part_of(path, "grabber"), orphan)
    with h5py.File(copy, "r+"):
        r = _ds("remove", "--catalogue", path)
        assert "no orphan parts were removed" in r.stderr and f"{copy}" in r.stderr, r.stderr
    assert not path.exists() and orphan.exists()
    _ds("verify", "--catalogue", copy, "--quiet")


def test_a_hidden_copy_keeps_its_parts_and_unrelated_files_do_not_stop_cleaning(v3, tmp_path, data):
    """`cp cat.h5 .cat.h5.bak` is a copy too; an HDF5 file that is no catalogue, another catalogue's
    index and a text file are not, and do not keep orphans."""
    path = _copy(v3, tmp_path / "c")
    backup = path.parent / ".cat.h5.bak"
    shutil.copy(path, backup)
    with h5py.File(path.parent / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    (path.parent / "notes.txt").write_text("not hdf5")
    milk = data / "kinect" / "milk_cartoon_all_small_clorox.pcd"
    stranger = path.parent / "stranger.h5"  # another catalogue_id, its parts beside ours
    _ds("ingest", "--catalogue", stranger, "--scene", "s", "--a", milk, "--synthesize-b", "kinect", "--seed", "1")
    orphan = _parts(path) / "grabber.999.h5"
    shutil.copy(path.parent / _part_of(path, "grabber"), orphan)
    for angle in ("45", "46"):  # the second writer sees the first one's replaced part
        r = _rotate(path, angle)
        assert "no orphan parts" not in r.stderr, r.stderr
    assert not orphan.exists()
    _ds("verify", "--catalogue", backup, "--quiet")
    with mdreg.Catalogue(backup) as cat:
        assert len(cat) == 9
    _ds("verify", "--catalogue", stranger, "--quiet")


def test_a_parts_directory_that_is_a_link_is_refused_by_both_readers(v3, tmp_path):
    """SCHEMA.md "Parts": <catalogue_id>.parts is a directory of its own, not a link to one (whose
    target anyone could change); both readers refuse it naming the index and the link."""
    path = _copy(v3, tmp_path / "c")
    parts = _parts(path)
    moved = tmp_path / "elsewhere"
    parts.rename(moved)
    parts.symlink_to(moved)
    _refused_by_both(path, f"lies in {parts}, which is not a directory", read_scene="milk")
    r = _ds("verify", "--catalogue", path, check=False)
    assert f"{path}: /scenes/" in r.stderr, r.stderr


def test_a_generation_a_removed_copy_used_is_never_used_again(v3, tmp_path):
    """SCHEMA.md "Parts": a generation a committed index named is never used again, even once that
    index is removed (the parts directory's high-water mark), so a saved copy of the removed index
    put back fails naming its missing part instead of reading another edit's scene."""
    path = _copy(v3, tmp_path / "c")
    copy = path.parent / "copy.h5"
    shutil.copy(path, copy)
    _rotate(copy, "45")
    saved = tmp_path / "saved.h5"
    shutil.copy(copy, saved)
    used = _part_of(copy, "grabber")
    _ds("remove", "--catalogue", copy)
    assert not (path.parent / used).exists()
    _rotate(path, "46")
    assert _part_of(path, "grabber") != used and not (path.parent / used).exists()
    shutil.copy(saved, copy)
    r = _ds("verify", "--catalogue", copy, "--quiet", check=False)
    assert r.returncode == 1 and f"{Path(used).name}, which does not exist" in r.stderr, r.stderr
    _ds("verify", "--catalogue", path, "--quiet")


def test_remove_keeps_the_high_water_mark_while_an_index_of_the_id_is_left(v3, tmp_path, data):
    """An index of the id that names no part (every scene removed from a copy) still uses
    generations: removing the last index that names parts keeps the parts directory and its
    high-water mark, so the empty copy's next edit never reuses a removed index's generation."""
    path = _copy(v3, tmp_path / "c")
    empty = path.parent / "empty.h5"
    shutil.copy(path, empty)
    with h5py.File(empty, "r+") as f:
        for group in ("scenes", "summaries", "frames"):
            for name in list(f.get(group, {})):
                del f[group][name]
    with mdreg.Catalogue(empty) as cat:
        assert cat.scenes() == []
    _rotate(path, "45")
    saved = tmp_path / "saved.h5"
    shutil.copy(path, saved)
    used = _part_of(path, "grabber")
    parts = _parts(path)
    r = _ds("remove", "--catalogue", path)
    assert "the directory stays for the 1 other index(es)" in r.stdout, r.stdout
    mark = parts / ".next-part"
    assert mark.is_file() and int(mark.read_text()) > int(Path(used).name.split(".")[1]), r.stdout
    assert [f for f in os.listdir(parts) if not f.startswith(".")] == []
    shutil.copy(saved, path)  # the removed index put back: its parts are gone, and stay gone
    frames = sorted((data / "kinect" / "grabber_sequences" / "pcd").glob("*.pcd"))
    _ds("ingest", "--catalogue", empty, "--scene", "grabber", "--a", frames[0], "--b", frames[1])
    _rotate(empty, "45")
    assert not (path.parent / used).exists(), "an edit of the empty copy reused a removed index's generation"
    r = _ds("verify", "--catalogue", path, "--quiet", check=False)
    assert r.returncode == 1 and f"{Path(used).name}, which does not exist" in r.stderr, r.stderr


@pytest.mark.parametrize("broken", ["truncated", "number beyond a double"])
def test_upgrade_replaces_a_summary_it_cannot_parse(v3, tmp_path, broken):
    """A summary that is no valid JSON summary (which info refuses) is written again from its part
    by `upgrade`, not left to fail it (a number beyond a double was an exception upgrade did not
    catch, before it became a refusal naming the summary)."""
    path = _copy(v3, tmp_path / "c")

    def scenes():  # the listing (from the summaries when they are there); the index's size changes
        return _listing(path)

    before = scenes()
    with h5py.File(path, "r") as f:
        summary = json.loads(f["summaries/milk"][()])
    text = '{"part": ' if broken == "truncated" else json.dumps({**summary, "frames": 12345}).replace("12345", "1e400")
    _set_summary(path, "milk", text)
    r = _ds("info", "--catalogue", path, check=False)
    assert r.returncode == 1 and "/summaries/milk" in r.stderr, r.stderr
    r = _ds("upgrade", "--catalogue", path)
    assert "wrote the summaries of 1 scene(s)" in r.stdout and "/summaries/milk" in r.stderr, (r.stdout, r.stderr)
    assert scenes() == before
    _ds("verify", "--catalogue", path, "--quiet")  # every summary field against its part
