"""A catalogue from a stranger (issue 23, part A): a catalogue names only itself, and both readers
keep one error contract. Soft and external links, virtual datasets, external raw storage and filters
that are not built in are refused before any data is read, by mdreg.Catalogue (h5py alone), the C++
reader (_core.NativeCatalogue) and the CLI alike, naming the file and the object; writers refuse them
before they copy or touch anything; no HDF5 plugin is loaded in a process that reads a catalogue;
the chunk-count bomb and a 200 MB string are refused quickly and cheaply (peak RSS of a child
asserted); bad names and bytes are mdreg.Error in Python, as in C++; `info` escapes what it prints.
"""

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import mdreg
from conftest import run, tool
from h5_catalogue import H, W, write_catalogue

S = "scenes/plane"
SAMPLE = f"{S}/samples/rot_+180.00"
LIBVER = ("earliest", "v110")  # as SCHEMA.md allows writers


def _external_link(f, tmp):
    with h5py.File(tmp / "victim.h5", "w", libver=LIBVER) as v:
        v.create_group("samples")
    del f[f"{S}/samples"]
    f[f"{S}/samples"] = h5py.ExternalLink(str(tmp / "victim.h5"), "/samples")


def _external_storage(f, tmp):
    secret = tmp / "secret.txt"
    secret.write_bytes(b"root:x:0:0:root:/root:/bin/bash\n" * 300)
    del f[f"{SAMPLE}/rgb"]
    f[SAMPLE].create_dataset("rgb", shape=(H, W, 3), dtype="u1", external=[(str(secret), 0, H * W * 3)])


def _virtual(f, tmp):
    with h5py.File(tmp / "source.h5", "w", libver=LIBVER) as src:
        src.create_dataset("rgb", data=np.full((H, W, 3), 7, np.uint8))
    layout = h5py.VirtualLayout(shape=(H, W, 3), dtype="u1")
    layout[:] = h5py.VirtualSource(str(tmp / "source.h5"), "rgb", shape=(H, W, 3))
    del f[f"{SAMPLE}/rgb"]
    f[SAMPLE].create_virtual_dataset("rgb", layout)


def _filter_40001(f, tmp=None, name=f"{SAMPLE}/rgb"):
    """A chunk written as if filter 40001 (not built in, not registered) had run on it: reading it
    makes HDF5 look for a plugin library."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_chunk((H, W, 3))
    dcpl.set_filter(40001, h5py.h5z.FLAG_OPTIONAL, ())
    parent, leaf = name.rsplit("/", 1)
    del f[name]
    d = h5py.h5d.create(f[parent].id, leaf.encode(), h5py.h5t.STD_U8LE, h5py.h5s.create_simple((H, W, 3)), dcpl=dcpl)
    d.write_direct_chunk((0, 0, 0), b"\1" * (H * W * 3), filter_mask=0)


def _tiny_chunks(f, tmp):
    x = f[f"{SAMPLE}/xyz"][()]
    del f[f"{SAMPLE}/xyz"]
    f[SAMPLE].create_dataset("xyz", data=x, chunks=(1, 1, 1), compression="gzip")


def _attr(f, group, name, value):
    if name in f[group].attrs:
        del f[group].attrs[name]
    f[group].attrs[name] = value


def _rename_group(f, parent, old, new: bytes):
    g = f[parent]
    g.id.links.create_hard(new, g.id, old.encode())
    g.id.unlink(old.encode())


def _vlen_attr(f, name):
    value = np.empty(1, dtype=object)
    value[0] = np.arange(3)
    f.attrs.create(name, value, dtype=h5py.vlen_dtype("i8"))


def _meta(f, value):
    del f[f"{S}/meta_json"]
    f.create_dataset(f"{S}/meta_json", data=value)


# (id, mutation(f, tmp), object the messages must name, fragment all three messages hold)
CASES = [
    ("external_link", _external_link, f"/{S}/samples", "is an external link to"),
    ("soft_link", lambda f, t: f.__setitem__("scenes/ghost", h5py.SoftLink(f"/{S}")), "/scenes/ghost", "soft link"),
    (
        "dangling_soft_link",
        lambda f, t: f.__setitem__(f"{S}/samples/ghost", h5py.SoftLink("/nowhere")),
        f"/{S}/samples/ghost",
        "is a soft link to '/nowhere'",
    ),
    (
        "soft_link_dataset",
        lambda f, t: (f.__delitem__(f"{S}/meta_json"), f.__setitem__(f"{S}/meta_json", h5py.SoftLink("/x"))),
        f"/{S}/meta_json",
        "soft link",
    ),
    (
        "external_link_missing_file",
        lambda f, t: f.__setitem__(f"{S}/samples/ghost", h5py.ExternalLink("/nonexistent.h5", "/x")),
        f"/{S}/samples/ghost",
        "is an external link to '/nonexistent.h5:/x'",
    ),
    ("external_storage", _external_storage, f"/{SAMPLE}/rgb", "stores its data in the external file"),
    ("virtual_dataset", _virtual, f"/{SAMPLE}/rgb", "is a virtual dataset"),
    ("filter_40001", _filter_40001, f"/{SAMPLE}/rgb", "uses HDF5 filter 40001"),
    ("chunks_1x1x1", _tiny_chunks, f"/{SAMPLE}/xyz", "is stored in chunks of 4 bytes (1, 1, 1)"),
    (
        "string_attribute_too_long",
        lambda f, t: _attr(f, "/", "catalogue_id", "x" * 5000),
        "/ attribute 'catalogue_id'",
        "at most 4096 bytes",
    ),
    (
        "fixed_string_too_long",
        lambda f, t: _attr(f, S, "gt", np.bytes_(b"exact" + b" " * 5000)),
        f"/{S} attribute 'gt'",
        "at most 4096 bytes",
    ),
    (
        "meta_json_too_long",
        lambda f, t: _meta(f, np.array('{"a": "' + "x" * 8_400_000 + '"}', dtype=h5py.string_dtype())),
        f"/{S}/meta_json",
        "at most 8388608 bytes",
    ),
    (
        "enum_width",
        lambda f, t: _attr(f, S, "width", np.array(W, dtype=h5py.enum_dtype({"w": W}, basetype="i8"))),
        f"/{S} attribute 'width'",
        "has type enum",
    ),
    ("exact_nul_junk", lambda f, t: _attr(f, S, "gt", np.bytes_(b"exact\0junk")), f"/{S} attribute 'gt'", "NUL byte"),
    (
        "sample_gt_nul_junk",
        lambda f, t: _attr(f, SAMPLE, "gt", np.bytes_(b"exact\0junk")),
        f"/{SAMPLE} attribute 'gt'",
        "NUL byte",
    ),
    (
        "scene_name_not_utf8",
        lambda f, t: _rename_group(f, "scenes", "plane", b"pl\xffne"),
        "/scenes/pl\\xffne",
        "not UTF-8",
    ),
    (
        "sample_name_not_utf8",
        lambda f, t: h5py.h5g.create(f[f"{S}/samples"].id, b"rot\xff"),
        f"/{S}/samples/rot\\xff",
        "not UTF-8",
    ),
    (
        "catalogue_id_not_utf8",
        lambda f, t: _attr(f, "/", "catalogue_id", np.bytes_(b"\xff\xfe")),
        "/ attribute 'catalogue_id'",
        "not UTF-8",
    ),
    ("gt_not_utf8", lambda f, t: _attr(f, S, "gt", np.bytes_(b"ex\xffct")), f"/{S} attribute 'gt'", "ex\\xffct"),
    ("meta_json_not_utf8", lambda f, t: _meta(f, np.bytes_(b'{"a": "\xff"}')), f"/{S}/meta_json", "is not JSON"),
    (
        "root_attribute_vlen",
        lambda f, t: _vlen_attr(f, "extra"),
        "/ attribute 'extra'",
        "has type vlen",
    ),
]


def _read_everything_python(path):
    with mdreg.Catalogue(path) as cat:
        cat.attributes
        for s in cat.scenes():
            cat.scene(s)
        for info in cat.samples():
            cat.load_sample(info.id)


def _read_everything_cpp(core, path):
    c = core.NativeCatalogue(str(path))
    c.attributes()
    for s in c.scenes():
        c.load_scene(s, False)
    for info in c.samples():
        c.load_sample(info.scene, info.name)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_hostile_catalogue_refused_by_every_reader(tmp_path, core, case):
    """The shared schema table's new rules, both readers and the CLI: the same files refused, each
    message naming the file and the object (Python raised KeyError, AttributeError or
    UnicodeDecodeError on some; the readers disagreed on an enum width and b'exact\\0junk')."""
    name, mutate, obj, fragment = case
    path = tmp_path / f"{name}.h5"
    write_catalogue(path)
    with h5py.File(path, "r+", libver=LIBVER) as f:
        mutate(f, tmp_path)
    messages = {}
    with pytest.raises(mdreg.Error) as e:
        _read_everything_python(path)
    messages["python"] = str(e.value)
    with pytest.raises(mdreg.Error) as e:
        _read_everything_cpp(core, path)
    messages["c++"] = str(e.value)
    r = subprocess.run([str(tool("mdreg-dataset")), "verify", "--catalogue", str(path)], capture_output=True, text=True)
    assert r.returncode == 1, r
    messages["cli"] = r.stderr + r.stdout
    for reader, msg in messages.items():
        assert str(path) in msg, f"{reader}: {msg}"
        assert obj in msg, f"{reader} does not name {obj}: {msg}"
        assert fragment in msg, f"{reader} lacks '{fragment}': {msg}"


def test_utf8_text_and_hard_links_still_read(tmp_path, core):
    """What the rules allow: UTF-8 names and strings beyond ASCII, fixed-length strings padded with
    NULs, a second hard link to a dataset (as pair samples are stored), chunks of the minimum."""
    path = tmp_path / "fine.h5"
    write_catalogue(path)
    with h5py.File(path, "r+", libver=LIBVER) as f:
        _attr(f, "/", "tool_version", "h5py, naïve écriture ✓")
        _attr(f, S, "gt", np.array(b"exact", dtype="S16"))  # NUL-padded to 16 bytes
        _rename_group(f, "scenes", "plane", "plané".encode())
        g = f["scenes/plané/samples/rot_+000.00"]
        del g["image_mask"]
        g["image_mask"] = f["scenes/plané/samples/rot_+180.00/image_mask"]  # a hard link
        x = g["xyz"][()]
        del g["xyz"]
        g.create_dataset("xyz", data=x, chunks=(16, 32, 2), compression="gzip")  # 4096 bytes a chunk
    _read_everything_python(path)
    _read_everything_cpp(core, path)
    run([tool("mdreg-dataset"), "verify", "--catalogue", path])
    assert mdreg.Catalogue(path).scenes() == ["plané"] == core.NativeCatalogue(str(path)).scenes()


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_writers_refuse_a_link_out_of_the_catalogue(tmp_path):
    """Item 1: rotate, rotate --replace and view edited the file an external link named, in place
    and without a lock. Now each refuses before copying; neither file changes, no copy is left."""
    path = tmp_path / "cat.h5"
    write_catalogue(path)
    with h5py.File(path, "r+", libver=LIBVER) as f:
        _external_link(f, tmp_path)
    before = {p.name: _digest(p) for p in (path, tmp_path / "victim.h5")}
    ds = str(tool("mdreg-dataset"))
    for args in (
        ["rotate", "--rotations", "45"],
        ["rotate", "--rotations", "180", "--replace"],
        ["view", "--yaw", "10", "--scene", "plane"],
    ):
        r = subprocess.run([ds, *args, "--catalogue", str(path)], capture_output=True, text=True)
        assert r.returncode == 1, (args, r)
        assert f"/{S}/samples: is an external link to" in r.stderr, (args, r.stderr)
    assert {p.name: _digest(p) for p in (path, tmp_path / "victim.h5")} == before
    assert not [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_external_storage_is_never_read(tmp_path, core):
    """Item 2: a sample's rgb stored in another local file was read as its pixels (export wrote
    those bytes into a PNG). Now every reader refuses it and export writes nothing."""
    path = tmp_path / "cat.h5"
    write_catalogue(path)
    with h5py.File(path, "r+", libver=LIBVER) as f:
        _external_storage(f, tmp_path)
    out = tmp_path / "exported"
    r = subprocess.run(
        [
            str(tool("mdreg-dataset")),
            "export",
            "--catalogue",
            str(path),
            "--sample",
            "plane/rot_+180.00",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1 and "stores its data in the external file" in r.stderr, r
    assert not out.exists() or not any(out.iterdir())
    with pytest.raises(mdreg.Error, match="secret.txt"):
        mdreg.Catalogue(path)
    with pytest.raises(mdreg.Error, match="secret.txt"):
        core.NativeCatalogue(str(path))


@pytest.fixture
def plugin_dir(tmp_path):
    """A directory holding a shared library whose constructor appends to $MDREG_TEST_PLUGIN_MARKER:
    the library HDF5 would dlopen from HDF5_PLUGIN_PATH when it looks for a filter."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler (cc) to build the test plugin (build-essential)")
    d = tmp_path / "plugins"
    d.mkdir()
    src = d / "marker.c"
    src.write_text(
        "#include <stdio.h>\n#include <stdlib.h>\n"
        "__attribute__((constructor)) static void loaded(void) {\n"
        '  const char* m = getenv("MDREG_TEST_PLUGIN_MARKER");\n'
        '  FILE* f = m ? fopen(m, "a") : NULL;\n'
        '  if (f) { fputs("loaded\\n", f); fclose(f); }\n}\n'
        "int H5PLget_plugin_type(void) { return 0; }\n"
        "const void* H5PLget_plugin_info(void) { return NULL; }\n"
    )
    subprocess.run([cc, "-shared", "-fPIC", "-o", str(d / "libmdreg_test_filter.so"), str(src)], check=True)
    src.unlink()
    return d


def _child(code: str, *args, env=None) -> subprocess.CompletedProcess:
    env = dict(env or os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], env=env, capture_output=True, text=True)


def test_no_plugin_is_loaded(tmp_path, core, plugin_dir):
    """Item 3: a dataset with filter 40001 made HDF5 load a library from HDF5_PLUGIN_PATH, whose
    constructor ran under verify (which then said OK) and under mdreg.Catalogue. The plugin below
    does run when plain h5py reads the file (the control); it never runs under mdreg's readers, and
    a process that opened a catalogue or a results file loads no plugin at all afterwards."""
    bad, good = tmp_path / "filter_40001.h5", tmp_path / "good.h5"
    write_catalogue(bad)
    write_catalogue(good)
    with h5py.File(bad, "r+", libver=LIBVER) as f:
        _filter_40001(f)
    marker = tmp_path / "marker"
    env = dict(os.environ, HDF5_PLUGIN_PATH=str(plugin_dir), MDREG_TEST_PLUGIN_MARKER=str(marker))
    read_plain = (
        "import sys, h5py\ntry:\n    h5py.File(sys.argv[1], 'r')[sys.argv[2]][()]\nexcept OSError as e:\n    print(e)\n"
    )
    r = _child(read_plain, bad, f"/{SAMPLE}/rgb", env=env)
    assert marker.exists(), f"the control did not load the test plugin: {r}"
    marker.unlink()

    r = subprocess.run(
        [str(tool("mdreg-dataset")), "verify", "--catalogue", str(bad)], env=env, capture_output=True, text=True
    )
    assert r.returncode == 1 and "uses HDF5 filter 40001" in r.stderr, r
    for opener in ("mdreg.Catalogue(sys.argv[1])", "mdreg._core.NativeCatalogue(sys.argv[1])"):
        r = _child(
            f"import sys, mdreg, mdreg._core\ntry:\n    {opener}\nexcept mdreg.Error as e:\n    print(e)", bad, env=env
        )
        assert "uses HDF5 filter 40001" in r.stdout, r
    assert not marker.exists(), "a plugin was loaded by an mdreg reader"

    # In-process: once mdreg opened a catalogue (or a results file), h5py in the same process
    # loads no plugin for any file.
    for opener in ("mdreg.Catalogue(sys.argv[1])", "mdreg.Results(sys.argv[1])"):
        code = (
            "import sys, h5py, mdreg\nfrom mdreg import _hdf5\n"
            f"try:\n    {opener}\nexcept mdreg.Error:\n    pass\n"
            "assert _hdf5.plugin_loading_state() == 0, _hdf5.plugin_loading_state()\n"
            "try:\n    h5py.File(sys.argv[2], 'r')[sys.argv[3]][()]\nexcept OSError as e:\n    print(e)\n"
        )
        r = _child(code, good, bad, f"/{SAMPLE}/rgb", env=env)
        assert r.returncode == 0, r
        assert not marker.exists(), f"{opener}: a plugin was loaded afterwards in the same process"


# Runs argv[2:] and writes its peak RSS (KB) to argv[1]. A process's peak counts the memory of the
# process it was forked from (and keeps it across exec), so the command is started from this small
# interpreter, not from the test process, which may hold hundreds of MB.
_MEASURE = (
    "import os, sys\npid = os.posix_spawn(sys.argv[2], sys.argv[2:], os.environ)\n"
    "_, status, usage = os.wait4(pid, 0)\nopen(sys.argv[1], 'w').write(str(usage.ru_maxrss))\n"
    "sys.exit(os.waitstatus_to_exitcode(status))\n"
)


def _peak(cmd, env=None) -> tuple:
    """Runs cmd; returns (exit code, stdout + stderr, seconds, peak RSS in MB)."""
    report = Path(tempfile.mkstemp(prefix="mdreg-peak-")[1])
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-c", _MEASURE, report, shutil.which(str(cmd[0])) or cmd[0], *cmd[1:]],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    seconds = time.perf_counter() - t0
    peak_mb = int(report.read_text() or 0) / 1024
    report.unlink()
    return r.returncode, r.stdout, seconds, peak_mb


def _python_reader(which: str) -> list:
    code = (
        "import sys, mdreg, mdreg._core\np = sys.argv[1]\ntry:\n"
        + (
            "    c = mdreg.Catalogue(p)\n    c.attributes\n    [c.load_sample(i.id) for i in c.samples()]\n"
            if which == "python"
            else "    c = mdreg._core.NativeCatalogue(p)\n    c.attributes()\n"
            "    [c.load_sample(i.scene, i.name) for i in c.samples()]\n"
        )
        + "except mdreg.Error as e:\n    print(e); sys.exit(3)\n"
    )
    return [sys.executable, "-c", code]


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))


@pytest.fixture(scope="module")
def chunk_bomb(tmp_path_factory, catalogue):
    """Item 5, as filed: the milk sample's xyz (480 x 640 x 3) in (1, 1, 1) gzip chunks (86 MB)."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.h5"
    shutil.copy(catalogue, path)
    write = (  # by a child: writing it takes a process to 3.5 GB
        "import sys, h5py\nwith h5py.File(sys.argv[1], 'r+', libver=('earliest', 'v110')) as f:\n"
        "    g = f['scenes/milk/samples/rot_+030.00']\n    x = g['xyz'][()]\n    del g['xyz']\n"
        "    g.create_dataset('xyz', data=x, chunks=(1, 1, 1), compression='gzip')\n"
    )
    r = _child(write, path)
    assert r.returncode == 0, r
    return path


@pytest.mark.parametrize("reader", ["python", "c++", "verify", "mdreg-eval"])
def test_chunk_count_bomb_is_refused_quickly(tmp_path, chunk_bomb, reader):
    """Before: verify, mdreg-eval and Python each took 8-14 s and 3.6 GB. Now refused at open."""
    if reader in ("python", "c++"):
        cmd = _python_reader(reader) + [chunk_bomb]
    elif reader == "verify":
        cmd = [tool("mdreg-dataset"), "verify", "--catalogue", chunk_bomb]
    else:
        cmd = [tool("mdreg-eval"), "--catalogue", chunk_bomb, "--out", tmp_path / "out", "--measures", "ORB", "--quiet"]
    rc, out, seconds, peak = _peak(cmd, env=_env())
    assert rc in (1, 3), out
    assert "/scenes/milk/samples/rot_+030.00/xyz: is stored in chunks of 4 bytes (1, 1, 1)" in out, out
    assert seconds < 5 and peak < 400, f"{reader}: {seconds:.1f} s, {peak:.0f} MB"


def test_200mb_string_attribute_is_refused_before_it_is_read(tmp_path):
    """A 200 MB catalogue_id cost 1.2 GB (info) and 1.7 GB (Python); it is refused by its stored
    length (C++) or before its heap collection is read (Python)."""
    path = tmp_path / "long.h5"
    write_catalogue(path)
    # By a child, which takes 1 GB to write it (this process stays small).
    write = (
        "import sys, h5py\nwith h5py.File(sys.argv[1], 'r+') as f:\n    f.attrs['catalogue_id'] = 'x' * 200_000_000\n"
    )
    assert _child(write, path).returncode == 0
    limits = {"c++": 300, "info": 300, "python": 600}  # Python: HDF5 2.0 zeroes one buffer of the length
    for reader, limit in limits.items():
        cmd = (
            [tool("mdreg-dataset"), "info", "--catalogue", path]
            if reader == "info"
            else _python_reader(reader) + [path]
        )
        rc, out, seconds, peak = _peak(cmd, env=_env())
        assert rc in (1, 3) and "/ attribute 'catalogue_id'" in out and "at most 4096 bytes" in out, out
        assert peak < limit, f"{reader}: {peak:.0f} MB"


def test_info_escapes_what_it_prints(tmp_path):
    """Scene names and provenance reached the terminal raw (escape sequences included); `info`
    prints them as errors do (\\xNN), and --json escapes them as JSON."""
    path = tmp_path / "cat.h5"
    write_catalogue(path)
    evil = "pl\x1b]0;owned\x07ne\x1b[2J"
    with h5py.File(path, "r+", libver=LIBVER) as f:
        _rename_group(f, "scenes", "plane", evil.encode())
        del f[f"scenes/{evil}/meta_json"]
        f.create_dataset(
            f"scenes/{evil}/meta_json", data='{"source_a": {"path": "/tmp/\\u001b[31mred"}}', dtype=h5py.string_dtype()
        )
        _attr(f, "/", "tool_version", "v\x1b[5m")
    r = run([tool("mdreg-dataset"), "info", "--catalogue", path])
    assert "\x1b" not in r.stdout and "\x07" not in r.stdout, repr(r.stdout)
    assert "pl\\x1b]0;owned\\x07ne\\x1b[2J" in r.stdout and "/tmp/\\x1b[31mred" in r.stdout, r.stdout
    assert "v\\x1b[5m" in r.stdout, r.stdout
    r = run([tool("mdreg-dataset"), "info", "--catalogue", path, "--json"])
    assert "\x1b" not in r.stdout and "\\u001b" in r.stdout, r.stdout
