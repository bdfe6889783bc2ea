import dataclasses
import glob
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from bench_helpers import write_catalogue
from peers_lib import catalogue as cat


@pytest.fixture
def catalogue(tmp_path):
    return write_catalogue(
        str(tmp_path / "c.h5"),
        {
            "milk": ("exact", 0.0, [30.0, 0.0, 5.0]),
            "pair": ("estimated", -0.6, [0.0, 10.0]),
        },
    )


def test_lists_every_sample_sorted_with_its_ground_truth(catalogue):
    refs = cat.list_samples(catalogue)
    assert [(r.scene, r.rotation_deg) for r in refs] == [
        ("milk", 0.0),
        ("milk", 5.0),
        ("milk", 30.0),
        ("pair", 0.0),
        ("pair", 10.0),
    ]
    pair10 = refs[-1]
    assert pair10.sample == "rot_+010.00" and pair10.sample_id == "pair/rot_+010.00"
    assert pair10.gt == "estimated"
    assert pair10.reference_angle_deg == pytest.approx(9.4)
    assert cat.catalogue_id(catalogue) == "abc123"


def test_filters_by_scene_and_rotation(catalogue):
    assert [r.sample_id for r in cat.list_samples(catalogue, scenes=["pair"])] == [
        "pair/rot_+000.00",
        "pair/rot_+010.00",
    ]
    assert [r.sample_id for r in cat.list_samples(catalogue, rotations=[0, 30.0000000001])] == [
        "milk/rot_+000.00",
        "milk/rot_+030.00",
        "pair/rot_+000.00",
    ]


def test_loads_scene_and_sample_arrays(catalogue):
    scene = cat.load_scene(catalogue, "milk")
    assert scene.rgb_a.shape == (6, 8, 3) and scene.rgb_a.dtype == np.uint8
    assert scene.xyz_a.dtype == np.float32
    assert scene.meta["source_a"]["path"] == "x.pcd"
    ref = cat.list_samples(catalogue, scenes=["milk"])[0]
    s = cat.load_sample(catalogue, ref)
    assert s.image_mask.shape == (6, 8) and s.T_sample_from_a.shape == (4, 4)


def test_valid_points_drops_nan():
    xyz = np.zeros((2, 3, 3), np.float32)
    xyz[0, 1] = np.nan
    xyz[1, 2, 2] = np.nan  # one NaN coordinate is enough to drop the point
    assert cat.valid_points(xyz).shape == (4, 3)


def test_refuses_other_schema_versions(tmp_path):
    path = write_catalogue(str(tmp_path / "v4.h5"), {"a": ("exact", 0.0, [0.0])}, schema_version=4)
    with pytest.raises(cat.CatalogueError, match="schema_version 4"):
        cat.list_samples(path)


REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def _ds(*args, version):
    """mdreg-dataset writing schema `version` (MDREG_CATALOGUE_VERSION, as tests/python do); fails,
    never skips, without the tools or the data."""
    ds = os.path.join(os.environ.get("MDREG_BIN") or os.path.join(REPO, "build", "bin"), "mdreg-dataset")
    env = {**os.environ, "MDREG_CATALOGUE_VERSION": str(version)}
    p = subprocess.run([ds, *map(str, args)], capture_output=True, text=True, env=env)
    if p.returncode != 0:
        pytest.fail(f"mdreg-dataset {' '.join(map(str, args))} exited {p.returncode}:\n{p.stderr}")


@pytest.fixture(scope="module")
def versions(tmp_path_factory):
    """The same catalogue written as schema version 2 and as version 3: a synthesized scene with
    rotation and view samples, and a captured pair (pair and pair_rotation samples)."""
    data = os.environ.get("MDREG_DATA") or os.path.join(REPO, "..", "shared", "data")
    kinect = os.path.join(data, "kinect")
    frames = sorted(glob.glob(os.path.join(kinect, "grabber_sequences", "pcd", "*.pcd")))
    out = {}
    for version in (2, 3):
        path = tmp_path_factory.mktemp(f"v{version}") / "cat.h5"
        milk = os.path.join(kinect, "milk_cartoon_all_small_clorox.pcd")
        _ds(
            "ingest",
            "--catalogue",
            path,
            "--scene",
            "milk",
            "--a",
            milk,
            "--synthesize-b",
            "kinect",
            "--seed",
            "1",
            version=version,
        )
        _ds("ingest", "--catalogue", path, "--scene", "grabber", "--a", frames[0], "--b", frames[1], version=version)
        _ds("rotate", "--catalogue", path, "--rotations", "0,30", "--quiet", version=version)
        _ds("view", "--catalogue", path, "--scene", "milk", "--pose", "10,-5,0,0,0,0.1", "--quiet", version=version)
        out[version] = str(path)
    return out


def _plain(ref):
    """A SampleRef's fields, NaN as a string (so that equal NaNs compare equal)."""
    return [repr(v) if isinstance(v, float) else v for v in dataclasses.astuple(ref)]


def _untimed(meta):
    """A scene's meta without what differs between two writes: the tool's command (it names the
    file) and the residual ICP's time."""
    meta = {**meta, "tool": None}
    if "residual" in meta:
        meta["residual"] = {**meta["residual"], "seconds": None}
    return meta


def test_reads_version_3_as_version_2(versions):
    """A version-3 catalogue (an index and parts, read through mdreg.Catalogue) lists and loads the
    same samples, ground truth and arrays as the same catalogue written as version 2 (h5py)."""
    import h5py

    with h5py.File(versions[3], "r") as f:
        assert f.attrs["schema_version"] == 3 and isinstance(f["scenes"].get("milk", getlink=True), h5py.ExternalLink)
    refs = {v: cat.list_samples(p, kinds=cat.KINDS) for v, p in versions.items()}
    assert len(refs[2]) == 6 and {r.kind for r in refs[2]} == {"rotation", "view", "pair", "pair_rotation"}
    assert [_plain(r) for r in refs[3]] == [_plain(r) for r in refs[2]]
    for ref in refs[2]:
        a, b = (cat.load_sample(versions[v], ref) for v in (2, 3))
        for field in ("rgb", "xyz", "image_mask", "T_sample_from_a", "H_sample_from_a"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=f"{ref.sample_id} {field}")
    for scene in ("milk", "grabber"):
        a, b = (cat.load_scene(versions[v], scene) for v in (2, 3))
        np.testing.assert_array_equal(a.xyz_a, b.xyz_a)
        np.testing.assert_array_equal(a.rgb_a, b.rgb_a)
        np.testing.assert_array_equal(a.intrinsics, b.intrinsics)
        assert _untimed(a.meta) == _untimed(b.meta)
    assert len(cat.catalogue_id(versions[3])) == 32
    with pytest.raises(cat.CatalogueError, match="no scene 'nope'"):
        cat.load_scene(versions[3], "nope")


def test_a_version_3_link_outside_the_catalogue_is_refused_before_it_is_followed(versions, tmp_path):
    """An index whose scene link leaves its parts directory (a stranger's catalogue) is refused by
    every entry point, naming the link, before it is followed (the file it names does not exist:
    following it would fail otherwise)."""
    import h5py

    index = tmp_path / "cat.h5"
    shutil.copy(versions[3], index)
    with h5py.File(versions[3], "r") as f:
        parts = f["scenes"].get("milk", getlink=True).filename.split("/")[0]
    shutil.copytree(os.path.join(os.path.dirname(versions[3]), parts), tmp_path / parts)
    with h5py.File(index, "r+") as f:
        del f["scenes/milk"]
        f["scenes/milk"] = h5py.ExternalLink(str(tmp_path / "missing.h5"), "/")  # followed: "cannot open"
    ref = cat.SampleRef("milk", "rot_+000.00", "exact", 0.0, 0.0)
    for read in (
        cat.list_samples,
        cat.catalogue_id,
        lambda p: cat.load_scene(p, "milk"),
        lambda p: cat.load_sample(p, ref),
    ):
        with pytest.raises(cat.CatalogueError, match="/scenes/milk: is an external link to the file '/"):
            read(str(index))


def test_reads_version_2_and_skips_view_samples(tmp_path):
    import h5py

    path = write_catalogue(str(tmp_path / "v2.h5"), {"a": ("exact", 0.0, [0.0, 5.0])}, schema_version=2)
    with h5py.File(path, "a") as f:
        for s in f["scenes/a/samples"].values():
            s.attrs["kind"] = "rotation"
        f.copy("scenes/a/samples/rot_+005.00", "scenes/a/samples/view_y+10.0_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.000")
        v = f["scenes/a/samples/view_y+10.0_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.000"]
        v.attrs["kind"] = "view"
        v.attrs["rotation_deg"] = v.attrs["reference_angle_deg"] = float("nan")
    assert [r.sample for r in cat.list_samples(path)] == ["rot_+000.00", "rot_+005.00"]


def test_names_a_missing_attribute(catalogue):
    import h5py

    with h5py.File(catalogue, "a") as f:
        del f["scenes/milk/samples/rot_+005.00"].attrs["reference_angle_deg"]
    with pytest.raises(cat.CatalogueError, match="rot_\\+005.00 lacks attribute reference_angle_deg"):
        cat.list_samples(catalogue)


@pytest.mark.parametrize("plant", ["external_link", "soft_link", "external_storage"])
def test_a_version_2_catalogue_names_only_itself(catalogue, tmp_path, plant):
    """Versions 1 and 2 keep everything in the one file (dataset/SCHEMA.md): an external or soft
    link, or a dataset stored in another file, is refused by every entry point, naming it."""
    import h5py

    where = "scenes/milk/samples/rot_+005.00/extra"
    with h5py.File(catalogue, "r+") as f:
        if plant == "external_link":
            f[where] = h5py.ExternalLink(str(tmp_path / "missing.h5"), "/x")
        elif plant == "soft_link":
            f[where] = h5py.SoftLink("/scenes/pair")
        else:
            (tmp_path / "raw.bin").write_bytes(bytes(8))
            f.create_dataset(where, shape=(2,), dtype="<f4", external=[(str(tmp_path / "raw.bin"), 0, 8)])
    ref = cat.SampleRef("milk", "rot_+005.00", "exact", 5.0, 5.0)
    fragment = {
        "external_link": "is an external link; expected only objects",
        "soft_link": "is a soft link; expected only objects",
        "external_storage": "stores its data in other files",
    }[plant]
    for read in (
        cat.list_samples,
        cat.catalogue_id,
        lambda p: cat.load_scene(p, "milk"),
        lambda p: cat.load_sample(p, ref),
    ):
        with pytest.raises(cat.CatalogueError, match=re.escape(f"/{where}: {fragment}")):
            read(catalogue)
