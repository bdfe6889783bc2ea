"""Malformed catalogues of every kind dataset/SCHEMA.md names (issue 13): the pure-h5py reader
(mdreg.Catalogue), the C++ reader (_core.NativeCatalogue) and the CLI (mdreg-dataset verify) all refuse
the same files, each with a message naming the file and the object; a catalogue declaring
30000 x 30000 frames is refused before anything is allocated (peak RSS of a child asserted)."""

import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest

import mdreg
from conftest import run, run_with_peak_rss, tool
from h5_catalogue import H, W, write_catalogue

S = "scenes/plane"
SAMPLE = f"{S}/samples/rot_+180.00"


def _replace(f, name, data=None, *, shape=None, dtype=None, chunks=None):
    del f[name]
    if data is not None:
        f.create_dataset(name, data=data)
    else:
        f.create_dataset(name, shape=shape, dtype=dtype, chunks=chunks)


def _attr(f, group, name, value):
    del f[group].attrs[name]
    f[group].attrs[name] = value


# (id, mutation, object the message must name, fragment of the message)
CASES = [
    (
        "intrinsics_long",
        lambda f: _replace(f, f"{S}/intrinsics", np.arange(1, 10, dtype=np.float64)),
        f"/{S}/intrinsics",
        "shape (9,)",
    ),
    (
        "intrinsics_short",
        lambda f: _replace(f, f"{S}/intrinsics", np.array([60.0, 60.0, 31.5])),
        f"/{S}/intrinsics",
        "shape (3,)",
    ),
    (
        "intrinsics_float32",
        lambda f: _replace(f, f"{S}/intrinsics", np.array([60, 60, 31.5, 23.5], np.float32)),
        f"/{S}/intrinsics",
        "float32",
    ),
    (
        "mask_extra_dim",
        lambda f: _replace(f, f"{SAMPLE}/image_mask", np.ones((H, W, 1), np.uint8)),
        f"/{SAMPLE}/image_mask",
        "shape (48, 64, 1)",
    ),
    (
        "mask_uint16",
        lambda f: _replace(f, f"{SAMPLE}/image_mask", np.ones((H, W), np.uint16)),
        f"/{SAMPLE}/image_mask",
        "uint16",
    ),
    ("xyz_float64", lambda f: _replace(f, f"{S}/A/xyz", np.zeros((H, W, 3), np.float64)), f"/{S}/A/xyz", "float64"),
    (
        "sample_xyz_float64",
        lambda f: _replace(f, f"{SAMPLE}/xyz", np.zeros((H, W, 3), np.float64)),
        f"/{SAMPLE}/xyz",
        "float64",
    ),
    ("rgb_int16", lambda f: _replace(f, f"{S}/B/rgb", np.zeros((H, W, 3), np.int16)), f"/{S}/B/rgb", "int16"),
    (
        "rgb_4_channels",
        lambda f: _replace(f, f"{SAMPLE}/rgb", np.zeros((H, W, 4), np.uint8)),
        f"/{SAMPLE}/rgb",
        "shape (48, 64, 4)",
    ),
    ("K_wrong_shape", lambda f: _replace(f, f"{S}/K", np.eye(4)), f"/{S}/K", "shape (4, 4)"),
    ("T_b_from_a_3x4", lambda f: _replace(f, f"{S}/T_b_from_a", np.eye(4)[:3]), f"/{S}/T_b_from_a", "shape (3, 4)"),
    (
        "H_rank3",
        lambda f: _replace(f, f"{SAMPLE}/H_sample_from_a", np.eye(3)[None]),
        f"/{SAMPLE}/H_sample_from_a",
        "shape (1, 3, 3)",
    ),
    (
        "T_sample_int",
        lambda f: _replace(f, f"{SAMPLE}/T_sample_from_a", np.eye(4, dtype=np.int64)),
        f"/{SAMPLE}/T_sample_from_a",
        "int64",
    ),
    (
        "meta_json_array",
        lambda f: _replace(f, f"{S}/meta_json", np.array([b"{}", b"{}"])),
        f"/{S}/meta_json",
        "shape (2,)",
    ),
    (
        "declared_30000",
        lambda f: _replace(f, f"{SAMPLE}/xyz", shape=(30000, 30000, 3), dtype=np.float32, chunks=(64, 64, 3)),
        f"/{SAMPLE}/xyz",
        "shape (30000, 30000, 3)",
    ),
    (
        "width_30000",
        lambda f: (_attr(f, S, "width", np.int64(30000)), _attr(f, S, "height", np.int64(30000))),
        f"/{S}",
        "30000 x 30000",
    ),
    ("width_float", lambda f: _attr(f, S, "width", 64.0), f"/{S} attribute 'width'", "float64"),
    ("width_string", lambda f: _attr(f, S, "width", "64"), f"/{S} attribute 'width'", "string"),
    ("width_array", lambda f: _attr(f, S, "width", np.array([64, 64])), f"/{S} attribute 'width'", "shape (2,)"),
    (
        "schema_version_1_5",
        lambda f: _attr(f, "/", "schema_version", 1.5),
        "/ attribute 'schema_version'",
        "has type float64",
    ),
    (
        "schema_version_string",
        lambda f: _attr(f, "/", "schema_version", "1"),
        "/ attribute 'schema_version'",
        "has type string",
    ),
    ("gt_unknown", lambda f: _attr(f, S, "gt", "guessed"), f"/{S} attribute 'gt'", "guessed"),
    ("sample_gt_unknown", lambda f: _attr(f, SAMPLE, "gt", "maybe"), f"/{SAMPLE} attribute 'gt'", "maybe"),
    ("b_origin_unknown", lambda f: _attr(f, S, "b_origin", "dreamed"), f"/{S} attribute 'b_origin'", "dreamed"),
    (
        "rotation_string",
        lambda f: _attr(f, SAMPLE, "rotation_deg", "180"),
        f"/{SAMPLE} attribute 'rotation_deg'",
        "string",
    ),
    ("static_missing", lambda f: f[S].attrs.__delitem__("static"), f"/{S}", "no attribute"),
    ("catalogue_id_missing", lambda f: f["/"].attrs.__delitem__("catalogue_id"), "catalogue_id", "catalogue_id"),
    (
        "samples_not_group",
        lambda f: (f.__delitem__(f"{S}/samples"), f.create_dataset(f"{S}/samples", data=1)),
        f"/{S}/samples",
        "not a group",
    ),
    ("A_not_group", lambda f: (f.__delitem__(f"{S}/A"), f.create_dataset(f"{S}/A", data=1)), f"/{S}/A", ""),
    (
        "bad_bytes_in_name",
        lambda f: (f.move(S, "scenes/pl\x01ne"), f.__delitem__("scenes/pl\x01ne/K")),
        "/scenes/pl\\x01ne/K",
        "missing",
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_malformed_catalogue_refused_by_every_reader(tmp_path, core, case):
    name, mutate, obj, fragment = case
    path = tmp_path / f"{name}.h5"
    write_catalogue(path)
    with h5py.File(path, "r+") as f:
        mutate(f)
    messages = {}
    with pytest.raises(mdreg.Error) as e:
        with mdreg.Catalogue(path) as cat:
            for info in cat.samples():
                cat.load_sample(info.id)
    messages["python"] = str(e.value)
    with pytest.raises(mdreg.Error) as e:
        c = core.NativeCatalogue(str(path))
        for info in c.samples():
            c.load_sample(info.scene, info.name)
    messages["c++"] = str(e.value)
    r = subprocess.run([str(tool("mdreg-dataset")), "verify", "--catalogue", str(path)], capture_output=True, text=True)
    assert r.returncode == 1, r
    messages["cli"] = r.stderr
    for reader, msg in messages.items():
        assert str(path) in msg, f"{reader}: {msg}"
        assert obj in msg, f"{reader} does not name {obj}: {msg}"
        assert fragment in msg, f"{reader} lacks '{fragment}': {msg}"


def test_good_catalogues_are_read_by_every_reader(tmp_path, core, catalogue):
    """The h5py-written file and the one mdreg-dataset built from the Kinect frames both read."""
    small = tmp_path / "ok.h5"
    write_catalogue(small)
    for path in (small, catalogue):
        with mdreg.Catalogue(path) as cat:
            ids = cat.sample_ids()
            assert ids and cat.load_sample(ids[-1]).xyz.dtype == np.float32
        c = core.NativeCatalogue(str(path))
        assert [s.scene + "/" + s.name for s in c.samples()] == ids
        run([tool("mdreg-dataset"), "verify", "--catalogue", path])


def _peak_rss_mb(code: str, path) -> tuple:
    """Runs code in a child Python (with this test's sys.path) and returns (exit code, stderr, peak RSS MB)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    return run_with_peak_rss([sys.executable, "-c", code, str(path)], env=env)


@pytest.mark.parametrize("reader", ["python", "c++"])
def test_declared_30000x30000_costs_no_memory(tmp_path, reader):
    path = tmp_path / "bomb.h5"
    write_catalogue(path)
    with h5py.File(path, "r+") as f:
        for side in ("A", "B"):  # declared, chunked, never written: a small file
            _replace(f, f"{S}/{side}/xyz", shape=(30000, 30000, 3), dtype=np.float32, chunks=(64, 64, 3))
            _replace(f, f"{S}/{side}/rgb", shape=(30000, 30000, 3), dtype=np.uint8, chunks=(64, 64, 3))
        _attr(f, S, "width", np.int64(30000))
        _attr(f, S, "height", np.int64(30000))
    assert os.path.getsize(path) < 10_000_000
    opener = (
        "mdreg.Catalogue(p).load_scene('plane')"
        if reader == "python"
        else "mdreg._core.NativeCatalogue(p).load_scene('plane')"
    )
    code = (
        "import sys, mdreg, mdreg._core\np = sys.argv[1]\ntry:\n    "
        + opener
        + "\nexcept mdreg.Error as e:\n    print(e, file=sys.stderr); sys.exit(3)\n"
    )
    rc, err, peak = _peak_rss_mb(code, path)
    assert rc == 3, err
    assert "30000 x 30000" in err and "bomb.h5" in err, err
    # Before: 2.7 GB before std::bad_alloc. The interpreter with numpy, h5py and _core is ~100 MB.
    assert peak < 400, f"{reader} reader peaked at {peak:.0f} MB"


def test_damaged_pixel_chunk_is_an_mdreg_error(tmp_path, core):
    """Bytes of a compressed pixel chunk overwritten: both readers raise mdreg.Error naming the file."""
    path = tmp_path / "damaged.h5"
    write_catalogue(path)
    with h5py.File(path, "r") as f:
        info = f[f"{SAMPLE}/xyz"].id.get_chunk_info(0)
    with open(path, "r+b") as f:
        f.seek(info.byte_offset + info.size // 2)
        f.write(b"\xff" * 64)
    expected = r"damaged\.h5: " + re.escape(f"/{SAMPLE}/xyz cannot be read")
    with mdreg.Catalogue(path) as cat, pytest.raises(mdreg.Error, match=expected):
        cat.load_sample(SAMPLE.split("/", 1)[1].replace("/samples/", "/"))
    with pytest.raises(mdreg.Error, match=r"damaged\.h5"):
        core.NativeCatalogue(str(path)).load_sample("plane", "rot_+180.00")


@pytest.mark.parametrize("fmt", ["ascii", "binary", "binary_compressed"])
def test_save_pcd_onto_a_full_disk_is_an_error(tmp_path, core, data, fmt):
    """_core.save_pcd under a 1 MiB file-size limit (SIGXFSZ ignored): mdreg.Error, previous file kept."""
    target = tmp_path / "f.pcd"
    target.write_text("previous")
    src = data / "kinect" / "grabber_sequences" / "pcd" / "frame_20121214T142255.814212.pcd"
    code = (
        "import resource, signal, sys, mdreg\nfrom mdreg import _core\n"
        "f = _core.load_pcd(sys.argv[1])\nsignal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))\n"
        "try:\n    _core.save_pcd(sys.argv[2], f, format=sys.argv[3])\n"
        "except mdreg.Error as e:\n    print(e, file=sys.stderr); sys.exit(3)\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    r = subprocess.run(
        [sys.executable, "-c", code, str(src), str(target), fmt], env=env, capture_output=True, text=True
    )
    assert r.returncode == 3, r.stderr
    assert f"{target}: write failed" in r.stderr, r.stderr
    assert target.read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pcd"]


@pytest.mark.parametrize("depth", [64, 65, 1_000_000])
def test_deep_meta_json_is_refused_alike(tmp_path, core, depth):
    """meta_json nested beyond the table's max_json_depth (64): both readers and the CLI refuse it
    (before: a million levels crashed mdreg-dataset info with a stack overflow)."""
    path = tmp_path / "deep.h5"
    write_catalogue(path)
    text = '{"a":' * (depth - 1) + "[]" + "}" * (depth - 1)
    with h5py.File(path, "r+") as f:
        del f[f"{S}/meta_json"]
        f.create_dataset(f"{S}/meta_json", data=text, dtype=h5py.string_dtype("utf-8"))
    r = subprocess.run([str(tool("mdreg-dataset")), "info", "--catalogue", str(path)], capture_output=True, text=True)
    if depth <= mdreg.catalogue.schema_table()["max_json_depth"]:
        mdreg.Catalogue(path).scene("plane")
        core.NativeCatalogue(str(path)).load_scene("plane", False)
        assert r.returncode == 0, r.stderr
        return
    with pytest.raises(mdreg.Error, match=r"deep\.h5: /scenes/plane/meta_json: JSON nested deeper than 64"):
        mdreg.Catalogue(path).scene("plane")
    with pytest.raises(mdreg.Error, match=r"deep\.h5: /scenes/plane/meta_json: JSON nested deeper than 64"):
        core.NativeCatalogue(str(path)).load_scene("plane", False)
    assert r.returncode == 1 and "nested deeper than 64" in r.stderr, r
