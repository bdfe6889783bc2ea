"""Bad input gives a clear mdreg.Error naming the file and what is wrong."""

import shutil

import h5py
import numpy as np
import pytest

import mdreg
from h5_catalogue import write_catalogue


def test_unknown_schema_version(tmp_path, core):
    path = tmp_path / "future.h5"
    write_catalogue(path, schema_version=4)
    with pytest.raises(mdreg.Error, match=r"future\.h5.*schema_version 4 is not supported"):
        mdreg.Catalogue(path)
    with pytest.raises(mdreg.Error, match=r"future\.h5"):  # the C++ reader refuses it too
        core.NativeCatalogue(str(path))


def test_not_a_catalogue(tmp_path):
    with pytest.raises(mdreg.Error, match=r"missing\.h5: no such file"):
        mdreg.Catalogue(tmp_path / "missing.h5")
    text = tmp_path / "text.h5"
    text.write_text("hello")
    with pytest.raises(mdreg.Error, match=r"text\.h5: not a readable HDF5 file"):
        mdreg.Catalogue(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["schema"] = "something.else"
    with pytest.raises(mdreg.Error, match=r"other\.h5: schema is 'something\.else', expected 'mdreg\.catalogue'"):
        mdreg.Catalogue(other)


@pytest.mark.parametrize(
    "drop",
    [
        "scenes/plane/samples/rot_+180.00/xyz",
        "scenes/plane/B/rgb",
        "scenes/plane/intrinsics",
        "scenes/plane/meta_json",
        "scenes/plane/samples/rot_+000.00/T_sample_from_a",
    ],
)
def test_missing_dataset(tmp_path, drop):
    path = tmp_path / "broken.h5"
    write_catalogue(path, drop=drop)
    with pytest.raises(mdreg.Error, match=rf"broken\.h5: missing dataset /{drop.replace('+', '[+]')}$"):
        mdreg.Catalogue(path)


def test_wrong_shape(tmp_path):
    path = tmp_path / "shape.h5"
    write_catalogue(path)
    with h5py.File(path, "r+") as f:
        del f["scenes/plane/samples/rot_+000.00/image_mask"]
        f["scenes/plane/samples/rot_+000.00/image_mask"] = np.array([1, 2, 3], np.uint8)
    with pytest.raises(mdreg.Error, match=r"shape\.h5: .*image_mask has shape \(3,\), expected \(48, 64\)"):
        mdreg.Catalogue(path)


def test_unknown_sample_and_scene(tmp_path):
    path = tmp_path / "ok.h5"
    write_catalogue(path)
    with mdreg.Catalogue(path) as cat:
        with pytest.raises(mdreg.Error, match=r"ok\.h5: scene 'plane' has no sample 'rot_\+005\.00'"):
            cat.load_sample("plane/rot_+005.00")
        with pytest.raises(mdreg.Error, match=r"no scene 'milk' \(scenes: plane\)"):
            cat.load_sample("milk/rot_+000.00")


def test_results_from_another_catalogue(tmp_path, eval_results, catalogue):
    other = tmp_path / "other.h5"
    other_id = write_catalogue(other)
    mdreg.Results(eval_results, catalogue=catalogue)  # its own catalogue: accepted
    with pytest.raises(
        mdreg.Error,
        match=rf"results\.h5: computed from catalogue [0-9a-f]+ .*not from .*other\.h5 "
        rf"\(catalogue_id {other_id}\)",
    ):
        mdreg.Results(eval_results, catalogue=other)
    with pytest.raises(mdreg.Error, match="computed from catalogue"):
        mdreg.Results(eval_results, catalogue=mdreg.Catalogue(other))


def test_bad_results_files(tmp_path, eval_results):
    copy = tmp_path / "r"
    shutil.copytree(eval_results, copy)
    with h5py.File(copy / "results.h5", "r+") as f:
        f.attrs["schema_version"] = 7
    with pytest.raises(mdreg.Error, match=r"results\.h5: schema_version 7 is not supported"):
        mdreg.Results(copy)
    with h5py.File(copy / "results.h5", "r+") as f:
        f.attrs["schema_version"] = 1
        del f["rows/inliers"]
    with pytest.raises(mdreg.Error, match=r"results\.h5: missing dataset /rows/inliers"):
        mdreg.Results(copy)
    with pytest.raises(mdreg.Error, match=r"nowhere: no such file"):
        mdreg.Results(tmp_path / "nowhere")
