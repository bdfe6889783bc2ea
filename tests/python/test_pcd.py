"""_core PCD I/O: numpy arrays in the documented layout, lossless round trips, clear errors."""

import numpy as np
import pytest

import mdreg


@pytest.fixture(scope="module")
def milk(core, data):
    return core.load_pcd(str(data / "kinect" / "milk_cartoon_all_small_clorox.pcd"))


def test_layout(milk):
    xyz, rgb = milk.xyz, milk.rgb
    assert xyz.shape == (480, 640, 3) and xyz.dtype == np.float32
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    valid = np.isfinite(xyz).all(axis=2)
    assert milk.count_valid() == int((valid & (np.nan_to_num(xyz[..., 2]) > 0)).sum())
    # Invalid pixels are NaN in all three coordinates (SCHEMA.md), table-top depths in metres.
    assert np.array_equal(np.isnan(xyz).any(axis=2), np.isnan(xyz).all(axis=2))
    z = xyz[..., 2][valid]
    assert 0.3 < np.median(z) < 3.0
    assert 0 < valid.sum() < 640 * 480 and rgb.std() > 10


@pytest.mark.parametrize("fmt", ["binary_compressed", "binary", "ascii"])
def test_round_trip_is_lossless(core, milk, tmp_path, fmt):
    path = str(tmp_path / f"milk_{fmt}.pcd")
    core.save_pcd(path, milk, fmt)
    back = core.load_pcd(path)
    assert np.array_equal(back.xyz, milk.xyz, equal_nan=True)
    assert np.array_equal(back.rgb, milk.rgb)


def test_numpy_round_trip(core, tmp_path):
    rng = np.random.default_rng(7)
    xyz = rng.uniform(-2, 2, size=(12, 16, 3)).astype(np.float32)
    xyz[..., 2] = np.abs(xyz[..., 2]) + 0.5
    xyz[3:5, 4:9] = np.nan
    rgb = rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)
    path = str(tmp_path / "arrays.pcd")
    core.save_pcd(path, xyz, rgb)
    back = core.load_pcd(path, core.NativeIntrinsics(fx=100, fy=100, cx=7.5, cy=5.5))
    assert np.array_equal(back.xyz, xyz, equal_nan=True) and np.array_equal(back.rgb, rgb)
    assert back.intrinsics.fx == 100 and back.intrinsics.cx == 7.5
    # A Frame built from arrays keeps them; non-contiguous input is accepted.
    f = core.NativeFrame(xyz[:, ::-1], rgb[:, ::-1])
    assert np.array_equal(f.xyz, xyz[:, ::-1], equal_nan=True)


def test_errors_name_the_file(core, tmp_path):
    missing = str(tmp_path / "nope.pcd")
    with pytest.raises(mdreg.Error, match="nope.pcd"):
        core.load_pcd(missing)
    garbage = tmp_path / "garbage.pcd"
    garbage.write_bytes(b"not a point cloud\n" * 10)
    with pytest.raises(mdreg.Error, match="garbage.pcd"):
        core.load_pcd(str(garbage))
    assert issubclass(mdreg.Error, RuntimeError) and core.Error is mdreg.Error
    with pytest.raises(mdreg.Error, match=r"xyz: expected an array of shape \(N, N, 3\)"):
        core.save_pcd(str(tmp_path / "x.pcd"), np.zeros((4, 4), np.float32))
    with pytest.raises(mdreg.Error):
        core.save_pcd(str(tmp_path / "y.pcd"), np.zeros((4, 4, 3), np.float32), None, "yaml")
    with pytest.raises(mdreg.Error, match="fx"):
        core.NativeIntrinsics(fx=-1)
