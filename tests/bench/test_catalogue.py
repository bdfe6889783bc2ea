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
    path = write_catalogue(str(tmp_path / "v3.h5"), {"a": ("exact", 0.0, [0.0])}, schema_version=3)
    with pytest.raises(cat.CatalogueError, match="schema_version 3"):
        cat.list_samples(path)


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
