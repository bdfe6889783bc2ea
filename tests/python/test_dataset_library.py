"""mdreg.view / mdreg.import_tum: the library functions behind `mdreg-dataset view` and
`import-tum`, from Python, on the shared Kinect frames (a TUM sequence is made from them,
tum_sequence.py). Every HDF5 object and attribute they write is the CLI's for the same arguments;
a stopped run keeps what it says it keeps (view: the samples done; import: nothing), Ctrl-C stops
cleanly, and bad arguments are refused naming them with the catalogue left as it was.
"""

import json
import os
import shutil
import signal
import threading

import h5py
import numpy as np
import pytest

import mdreg
from conftest import GRABBER, run, tool
from tum_sequence import make_sequence

# --yaw -10,10 --tz 0.1 --noise-seed 7 on the command line.
VIEW = dict(yaw=[-10, 10], tz=0.1, noise_seed=7)
VIEW_CLI = ["--yaw", "-10,10", "--tz", "0.1", "--noise-seed", "7"]
SUFFIX = "_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.100"


def walk(path, ignore_command=False):
    """Every group, dataset (dtype, shape, bytes) and attribute, by name; the root's time of the last
    edit left out, and with ignore_command the command line a scene's meta_json records."""
    out = {}
    with h5py.File(path, "r") as f:

        def add(name, obj):
            for key, value in obj.attrs.items():
                if name == "/" and key == "modified_utc":
                    continue
                v = np.asarray(value)
                out[f"{name}@{key}"] = (v.dtype.str, v.shape, v.tobytes())
            if isinstance(obj, h5py.Dataset):
                v = obj[()]
                if ignore_command and name.endswith("/meta_json"):
                    meta = json.loads(v)
                    meta["tool"].pop("command")
                    v = json.dumps(meta, sort_keys=True)
                out[name] = (str(obj.dtype), obj.shape, np.asarray(v).tobytes())
            else:
                out[name + "/"] = "group"

        add("/", f["/"])
        f.visititems(add)
    return out


def expect_same(a, b, **kw):
    wa, wb = walk(a, **kw), walk(b, **kw)
    assert sorted(wa) == sorted(wb)
    differ = [k for k in wa if wa[k] != wb[k]]
    assert not differ, differ
    return len(wa)


def copy(src, tmp_path, name):
    path = tmp_path / f"{name}.h5"
    shutil.copy(src, path)
    return path


@pytest.fixture(scope="module")
def sequence(tmp_path_factory, data):
    """Three real Kinect frames as a TUM RGB-D sequence: two pairs of neighbours."""
    root = tmp_path_factory.mktemp("tum") / "seq"
    pcd = data / "kinect" / "grabber_sequences" / "pcd"
    make_sequence(
        root, [pcd / f"{GRABBER[0]}.pcd", pcd / f"{GRABBER[1]}.pcd", pcd / "frame_20121214T142256.332395.pcd"]
    )
    return root


@pytest.fixture(scope="module")
def viewed(catalogue, tmp_path_factory):
    """The session catalogue with milk's two VIEW samples."""
    path = copy(catalogue, tmp_path_factory.mktemp("viewed"), "cat")
    mdreg.view(path, scenes=["milk"], **VIEW)
    return path


@pytest.fixture(scope="module")
def imported(catalogue, sequence, tmp_path_factory):
    """The session catalogue with the sequence's first pair as scene seq_00000_00001."""
    path = copy(catalogue, tmp_path_factory.mktemp("imported"), "cat")
    mdreg.import_tum(path, sequence, scene_prefix="seq", max_pairs=1)
    return path


# --- the same catalogue as the command line -------------------------------------------------------


def test_view_writes_what_the_cli_writes(catalogue, tmp_path, core):
    lib, cli = copy(catalogue, tmp_path, "lib"), copy(catalogue, tmp_path, "cli")
    seen = []
    r = mdreg.view(lib, scenes=["milk"], progress=lambda d, t: seen.append((d, t)), **VIEW)
    run([tool("mdreg-dataset"), "view", "--catalogue", cli, "--scene", "milk", *VIEW_CLI, "--quiet"])
    n = expect_same(lib, cli)
    assert n > 100  # every object of both scenes, not an empty walk
    assert r["completed"] and r["planned"] == 2 and seen == [(1, 2), (2, 2)]
    assert r["samples"] == [f"milk/view_y-10.0{SUFFIX}", f"milk/view_y+10.0{SUFFIX}"]
    (scene,) = r["scenes"]
    assert (scene["name"], scene["b_origin"], scene["noise_added"], scene["samples"]) == (
        "milk",
        "synthesized",
        True,
        2,
    )
    cat = core.NativeCatalogue(str(lib))
    assert r["overlaps"] == [cat.load_sample(s).overlap for s in r["samples"]]
    assert r["config"]["yaw"] == "-10.0,10.0" and r["config"]["noise_seed"] == 7
    assert mdreg.verify(lib)["ok"]


def test_import_tum_writes_what_the_cli_writes(catalogue, sequence, tmp_path):
    lib, cli = copy(catalogue, tmp_path, "lib"), copy(catalogue, tmp_path, "cli")
    seen = []
    r = mdreg.import_tum(lib, sequence, scene_prefix="seq", intrinsics="fr1", progress=lambda d, t: seen.append((d, t)))
    run([tool("mdreg-dataset"), "import-tum", "--catalogue", cli, "--root", sequence, "--scene-prefix", "seq",
         "--intrinsics", "fr1", "--quiet"])  # fmt: skip
    expect_same(lib, cli, ignore_command=True)
    assert r["completed"] and r["scenes"] == ["seq_00000_00001", "seq_00001_00002"] and seen == [(1, 2), (2, 2)]
    assert (r["usable_frames"], r["frames_stored"], r["intrinsics_source"]) == (3, 3, "fr1")
    assert r["intrinsics"].fx == 517.3 and r["config"]["intrinsics"] == "fr1"
    with h5py.File(lib, "r") as f:
        meta = json.loads(f["scenes/seq_00000_00001/meta_json"][()])
    assert meta["tool"]["command"] == "mdreg.import_tum (Python)"
    assert mdreg.verify(lib)["ok"]


def test_default_configs_are_the_clis(core):
    for command in ("view", "import-tum"):
        r = run([tool("mdreg-dataset"), command, "--dump-config"])
        assert core.default_config(command) == r.stdout, command


# --- stopping -------------------------------------------------------------------------------------


def test_stopped_view_keeps_the_first_sample_and_nothing_else(catalogue, tmp_path):
    stopped, first = copy(catalogue, tmp_path, "stopped"), copy(catalogue, tmp_path, "first")
    r = mdreg.view(stopped, scenes=["milk"], progress=lambda d, t: d < 1, **VIEW)
    assert not r["completed"] and r["samples"] == [f"milk/view_y-10.0{SUFFIX}"] and r["planned"] == 2
    mdreg.view(first, scenes=["milk"], **{**VIEW, "yaw": [-10]})
    expect_same(stopped, first)


def test_stopped_import_tum_leaves_the_catalogue_byte_identical(catalogue, sequence, tmp_path):
    path = copy(catalogue, tmp_path, "cat")
    before = path.read_bytes()
    r = mdreg.import_tum(path, sequence, progress=lambda d, t: d < 1)
    assert not r["completed"] and r["scenes"] == [] and r["frames_stored"] == 0, "nothing was written"
    assert path.read_bytes() == before
    assert not [p for p in os.listdir(tmp_path) if ".tmp-" in p]


def test_ctrl_c_stops_import_tum_and_writes_nothing(catalogue, sequence, tmp_path):
    path = copy(catalogue, tmp_path, "cat")
    before = path.read_bytes()

    def progress(done, total):
        os.kill(os.getpid(), signal.SIGINT)  # as if Ctrl-C came while the first pair was written

    with pytest.raises(KeyboardInterrupt):
        mdreg.import_tum(path, sequence, progress=progress)
    assert path.read_bytes() == before


def test_ctrl_c_stops_view_after_the_current_sample(catalogue, tmp_path):
    """SIGINT while samples render without the GIL: KeyboardInterrupt at the next sample; the ones
    written are kept and the catalogue verifies."""
    path = copy(catalogue, tmp_path, "cat")
    before = len(mdreg.Catalogue(path))
    calls = []

    def progress(done, total):
        if not calls:
            threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGINT)).start()
        calls.append(done)

    with pytest.raises(KeyboardInterrupt):
        mdreg.view(path, scenes=["milk"], yaw="-15:15:5", threads=1, noise="none", progress=progress)
    written = len(mdreg.Catalogue(path)) - before
    # The sample whose callback met the interrupt is written too.
    assert 1 <= written < 7 and len(calls) <= written <= len(calls) + 1
    assert mdreg.verify(path)["ok"]


# --- bad arguments --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(yaw="10,x"), r"--yaw \(view.yaw\) '10,x': 'x' is not a finite number"),
        (dict(yaw=[10, "x"]), r"view: yaw must be a number, a list of numbers or a str 'a,b,MIN:MAX:STEP'"),
        (dict(pitch=True), r"view: pitch must be a number"),
        (dict(yw="10"), r"view: unknown option 'yw'"),
        (dict(poses=[(1, 2, 3)]), r"view: each of poses must be 'yaw,pitch,roll,tx,ty,tz' or 6 numbers"),
        (dict(poses="1,2,3,0,0,0"), r"view: poses must be a list"),
        (dict(yaw="10", scenes="milk"), r"view: scenes must be a list of scene names, each once"),
        (dict(yaw="10", scenes=["milk", "milk"]), r"view: scenes must be a list of scene names, each once"),
        (dict(yaw="10", scenes=[]), r"view: scenes must be a list of scene names"),
        (dict(yaw="10", scenes=3), r"view: scenes must be a list of scene names"),
        (dict(yaw="10", threads=2**40), r"view: threads must be in 1..256"),
        (dict(yaw="10", lock_timeout_s=10**400), r"view: lock_timeout_s must be a finite number"),
        (dict(yaw="10", threads=1.5), r"view: threads must be an integer"),
        (dict(yaw="10", threads=0), r"view: threads must be in 1..256"),
        (dict(yaw="10", replace="yes"), r"view: replace must be True or False"),
        (dict(yaw="10", progress=3), r"view: progress must be a callable"),
        (dict(yaw="10", lock_timeout_s="1"), r"view: lock_timeout_s must be a number of seconds"),
        (dict(yaw="10", noise="gauss"), r"noise must be kinect or none, got 'gauss'"),
        (dict(yaw="10", render={"max_triangle_px": 1.0}), r"max_triangle_px must be >= 1.5"),
        (dict(yaw="10", random=-1), r"--random must be >= 0"),
        (dict(), r"view: no pose given"),
        (dict(yaw="10", scenes=["nope"]), r"no scene 'nope'"),
        (dict(yaw="-10", tz="0.1", noise_seed=7), r"already exists \(use --replace"),
    ],
)
def test_view_refuses_bad_arguments(viewed, tmp_path, kw, message):
    path = copy(viewed, tmp_path, "cat")
    before = path.read_bytes()
    kw.setdefault("scenes", ["milk"])
    with pytest.raises(mdreg.Error, match=message):
        mdreg.view(path, **kw)
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(pairs_gap=0), r"--pairs-gap must be >= 1"),
        (dict(pairs_gap="2"), r"pairs_gap: expected an integer"),
        (dict(intrinsics="fr4"), r"--intrinsics 'fr4'"),
        (dict(depth_factor=-1.0), r"--depth-factor must be > 0"),
        (dict(pair_gap=2), r"import-tum: unknown option 'pair_gap'"),
        (dict(scene_prefix=3), r"import_tum: scene_prefix must be a str"),
        (dict(scene_prefix="a b"), r"scene prefix 'a b' contains ' '"),
        (dict(allow_outside_root=1), r"import_tum: allow_outside_root must be True or False"),
        (dict(lock_timeout_s=-1.0), r"--lock-timeout must be within"),
        (dict(root=5), r"import_tum: root must be a path"),
        (dict(root="missing"), r"not a directory"),
        (dict(scene_prefix="seq", max_pairs=1), r"scene 'seq_00000_00001' already exists in .* \(use --replace\)"),
    ],
)
def test_import_tum_refuses_bad_arguments(imported, sequence, tmp_path, kw, message):
    path = copy(imported, tmp_path, "cat")
    before = path.read_bytes()
    root = kw.pop("root", sequence)
    if root == "missing":
        root = tmp_path / "missing"
    with pytest.raises(mdreg.Error, match=message):
        mdreg.import_tum(path, root, **kw)
    assert path.read_bytes() == before


def test_scenes_from_a_generator_are_those_scenes_only(catalogue, tmp_path):
    """A generator of names is read once as the list it yields, not taken for "every scene"."""
    path = copy(catalogue, tmp_path, "cat")
    scenes = sorted({s.scene for s in mdreg.Catalogue(path).samples()})
    assert "milk" in scenes and len(scenes) > 1
    r = mdreg.view(path, scenes=(n for n in ["milk"]), yaw=[5], threads=np.int64(1), replace=np.bool_(False))
    assert r["samples"] == [f"milk/view_y+05.0_p+00.0_r+00.0_tx+0.000_ty+0.000_tz+0.000"]


def test_a_progress_whose_truth_raises_stops_and_keeps_what_was_written(catalogue, tmp_path):
    path = copy(catalogue, tmp_path, "cat")
    before = len(mdreg.Catalogue(path))

    class Bad:
        def __bool__(self):
            raise ValueError("no truth here")

    with pytest.raises(ValueError, match="no truth here"):
        mdreg.view(path, scenes=["milk"], yaw=[-5, 5], threads=1, progress=lambda d, t: Bad())
    assert len(mdreg.Catalogue(path)) == before + 1, "the first sample, written before the callback, is kept"
    assert mdreg.verify(path)["ok"]


def test_the_dataset_functions_are_public():
    for name in ("ingest", "rotate", "view", "import_tum", "verify"):
        assert name in mdreg.__all__ and callable(getattr(mdreg, name))
