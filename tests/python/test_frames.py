"""Frames stored once (issue 25, item 2; dataset/SCHEMA.md "Frames"): a TUM sequence made from
three real Kinect frames, imported with --pairs-gap 1 and then 2 into one catalogue. Each frame is
one /frames group that the scenes' A and B are hard links to; h5py (mdreg.Catalogue) and the C++
reader (mdreg._core.NativeCatalogue) read the same arrays, which are the source frames; a frame
group that breaks the schema is refused by both."""

import json
import os
import shutil

import h5py
import numpy as np
import pytest

import mdreg
from conftest import run, tool
from tum_sequence import FACTOR, make_sequence


@pytest.fixture(scope="module")
def imported(tmp_path_factory, data):
    tmp = tmp_path_factory.mktemp("frames")
    pcds = sorted((data / "kinect" / "grabber_sequences" / "pcd").glob("*.pcd"))[:3]
    assert len(pcds) == 3
    sources = make_sequence(tmp / "seq", pcds)
    cat = tmp / "c.h5"
    # One file (schema version 2): /frames in the file itself; version 3 keeps them in a frames part
    # (test_catalogue_parts).
    env = {**os.environ, "MDREG_CATALOGUE_VERSION": "2"}
    for gap in ("1", "2"):
        cmd = [tool("mdreg-dataset"), "import-tum", "--catalogue", cat, "--root", tmp / "seq", "--pairs-gap", gap]
        run(cmd, env=env)
    return cat, sources


def test_each_frame_is_stored_once_and_scenes_link_to_it(imported):
    cat, _ = imported
    with h5py.File(cat, "r") as f:
        assert len(f["frames"]) == 3
        scenes = f["scenes"]
        assert sorted(scenes) == ["seq_00000_00001", "seq_00000_00002", "seq_00001_00002"]
        for name, scene in scenes.items():
            tum = json.loads(scene["meta_json"][()])["tum"]
            for part in ("a", "b"):
                frame = f[tum[part]["frame"]]
                for d in ("rgb", "xyz"):
                    assert scene[f"{part.upper()}/{d}"] == frame[d], f"{name} {part} {d}"  # the same dataset
            assert scene["samples/pair/xyz"] == scene["B/xyz"]
        assert scenes["seq_00000_00001"]["B/rgb"] == scenes["seq_00001_00002"]["A/rgb"]
        assert scenes["seq_00000_00002"]["B/xyz"] == scenes["seq_00001_00002"]["B/xyz"]


def test_both_readers_read_the_source_frames(imported, core):
    cat, sources = imported
    py = mdreg.Catalogue(cat)
    native = core.NativeCatalogue(str(cat))
    for name in py.scenes():
        s, n = py.load_scene(name), native.load_scene(name)
        i, j = (int(k) for k in name.split("_")[1:])
        for frame, native_frame, k in ((s.a, n.a, i), (s.b, n.b, j)):
            rgb, units = sources[k]
            assert np.array_equal(frame.rgb, native_frame.rgb) and np.array_equal(frame.rgb, rgb)
            assert np.array_equal(frame.xyz, native_frame.xyz, equal_nan=True)
            z = frame.xyz[..., 2]
            assert np.array_equal(np.isnan(z), units == 0)
            assert np.array_equal(z[units > 0], (units[units > 0] / FACTOR).astype(np.float32))
        pair = py.load_sample(name, "pair")
        assert np.array_equal(pair.xyz, s.b.xyz, equal_nan=True)


def test_a_bad_frame_group_is_refused_by_both_readers(imported, core, tmp_path):
    cat = tmp_path / "bad.h5"
    shutil.copy(imported[0], cat)
    with h5py.File(cat, "r+", libver=("earliest", "v110")) as f:
        key = sorted(f["frames"])[0]
        f["frames"][key].attrs["width"] = np.int64(2)
    where = f"/frames/{key}/rgb"
    with pytest.raises(mdreg.Error, match=f"{where} has shape"):
        mdreg.Catalogue(cat)
    with pytest.raises(Exception, match=f"{where}: has shape"):
        core.NativeCatalogue(str(cat))
