"""mdreg: multi-descriptor registration across the 2D/3D modalities, from Python.

Pure-Python parts (numpy and h5py only):
    Catalogue   typed reader of a catalogue file (dataset/SCHEMA.md)
    Frame       an organized RGB-D frame (numpy arrays); Intrinsics, Sample, SampleInfo, Scene
    Results     reader of mdreg-eval / ``mdreg batch`` results (eval/RESULTS.md)
    Error       the exception of every mdreg reader (a RuntimeError)

With the native module ``mdreg._core`` (``mdreg.has_core()``):
    ingest, rotate, view, import_tum, verify
                             what ``mdreg-dataset ingest|rotate|view|import-tum|verify``
                             does, with progress
    load_pcd, save_pcd       organized PCD files as mdreg.Frame
    register, Registrar      register two RGB-D frames, no catalogue needed (mdreg.register)
``mdreg._core`` (internal) also holds NativeFrame, NativeCatalogue, NativeIntrinsics and
NativeSampleInfo, the C++ twins the evaluator uses; the public names are ``mdreg.Frame``,
``mdreg.Catalogue``, ``mdreg.Intrinsics`` and ``mdreg.SampleInfo``.
Command line: ``python -m mdreg {batch,score,plot,report} --help``.
"""

import numbers
import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

from .errors import Error
from .catalogue import Catalogue, Frame, Intrinsics, Sample, SampleInfo, Scene
from .results import Results, MEASURES
from .plugins import load_plugin, measures, register_descriptor2d, register_descriptor3d
from .register import Registrar, frame_from_arrays, register, register_sample

__all__ = [
    "Catalogue",
    "Error",
    "Frame",
    "Intrinsics",
    "MEASURES",
    "Registrar",
    "Results",
    "Sample",
    "SampleInfo",
    "Scene",
    "frame_from_arrays",
    "has_core",
    "import_tum",
    "ingest",
    "load_pcd",
    "load_plugin",
    "measures",
    "register",
    "register_sample",
    "register_descriptor2d",
    "register_descriptor3d",
    "rotate",
    "save_pcd",
    "verify",
    "view",
]
# The one place of the version: the top-level CMakeLists.txt (the tools, _core) and
# pyproject.toml (pip) read it from this line.
__version__ = "0.1.0"

PathLike = Union[str, "os.PathLike[str]"]
# progress(done, total) after each item; return False to stop (None or True goes on). With tqdm:
#   bar = tqdm(unit="sample")
#   def progress(done, total): bar.total = total; bar.update(done - bar.n)
ProgressFn = Callable[[int, int], Optional[bool]]


def has_core() -> bool:
    """True when the native module ``mdreg._core`` can be imported."""
    try:
        from . import _core  # noqa: F401  (the import is the test)
    except ImportError:
        return False
    return True


def _core_module():
    try:
        from . import _core
    except ImportError as e:
        raise Error(f"this needs the native module mdreg._core, which is not importable ({e})") from None
    return _core


def load_pcd(path: PathLike, intrinsics: Optional[Intrinsics] = None) -> Frame:
    """Reads an organized PCD as a Frame; a PCD holds no intrinsics: the frame gets `intrinsics`
    (default: the Kinect v1 ones). Raises mdreg.Error naming the file."""
    core = _core_module()
    k = (
        core.NativeIntrinsics()
        if intrinsics is None
        else core.NativeIntrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
    )
    f = core.load_pcd(os.fspath(path), k)
    return Frame(xyz=f.xyz, rgb=f.rgb, intrinsics=Intrinsics(k.fx, k.fy, k.cx, k.cy))


def save_pcd(path: PathLike, frame: Frame, format: str = "binary_compressed") -> None:
    """Writes a Frame as an organized XYZRGBA PCD, atomically (binary_compressed | binary | ascii)."""
    _core_module().save_pcd(os.fspath(path), frame.xyz, frame.rgb, format)


def ingest(
    catalogue: PathLike,
    *,
    scene: Optional[str] = None,
    a: Optional[PathLike] = None,
    b: Optional[PathLike] = None,
    meta: Optional[PathLike] = None,
    capture_dir: Optional[PathLike] = None,
    replace: bool = False,
    lock_timeout_s: Optional[float] = None,
    progress: Optional[ProgressFn] = None,
    **config: Any,
) -> Dict[str, Any]:
    """Adds scenes to a catalogue (created if missing), as ``mdreg-dataset ingest``: one scene
    from snapshots `a` and `b` (or `a` alone with ``synthesize_b="kinect"``), or every scene
    directory mdreg-capture wrote under `capture_dir`. A captured pair is measured by ICP: static
    (exact ground truth) within ``static_tolerance``, else estimated ground truth.

    `config` holds the keys of ``mdreg-dataset ingest --dump-config`` without the section:
    ``intrinsics`` ("" | "fit" | "fx,fy,cx,cy"), ``synthesize_b`` ("none" | "kinect"),
    ``require_static``, ``static_tolerance={"rotation_deg": .., "translation_m": ..}``,
    ``noise={"random_seed": .., ...}``; an unknown key or a bad value raises mdreg.Error.
    `progress(done, total)` is called per scene; returning False, or Ctrl-C, stops it and nothing
    is written (Ctrl-C then raises KeyboardInterrupt). Returns {"scenes": [...], "completed",
    "seconds", "config"}.
    """
    core = _core_module()
    if capture_dir is not None:
        if scene is not None or a is not None or b is not None or meta is not None:
            raise Error("ingest: give capture_dir, or scene and a (and b or synthesize_b), not both")
        sources = [tuple(s) for s in core.capture_sources(os.fspath(capture_dir))]
        if config.get("synthesize_b") == "kinect":
            sources = [(s, pa, "", pm) for s, pa, _, pm in sources]
    else:
        if scene is None or a is None:
            raise Error("ingest: scene and a are required (or capture_dir)")
        sources = [(scene, os.fspath(a), "" if b is None else os.fspath(b), "" if meta is None else os.fspath(meta))]
    return core.ingest(
        _path(catalogue, "ingest", "catalogue"),
        sources,
        config,
        _flag(replace, "ingest", "replace"),
        _lock_timeout(lock_timeout_s, "ingest", core),
        "mdreg.ingest (Python)",
        _progress_fn(progress, "ingest"),
    )


def rotate(
    catalogue: PathLike,
    *,
    scenes: Optional[Sequence[str]] = None,
    threads: Optional[int] = None,
    replace: bool = False,
    lock_timeout_s: Optional[float] = None,
    progress: Optional[ProgressFn] = None,
    **config: Any,
) -> Dict[str, Any]:
    """Adds rotation samples (B rotated about the optical axis, exact geometry) to `scenes`
    (default: all), as ``mdreg-dataset rotate``; the samples do not depend on `threads`.

    `config`: ``max_rotation_deg``, ``rotation_res_deg`` (a sweep 0..max) or ``rotations`` (a
    list, deg), as in ``mdreg-dataset rotate --dump-config``. `progress(done, total)` per sample;
    returning False, or Ctrl-C, stops after the current sample and keeps the ones written.
    Returns {"samples": [ids], "planned", "completed", "seconds", "config"}.
    """
    return _on_scenes("rotate", catalogue, scenes, config, threads, replace, lock_timeout_s, progress)


def view(
    catalogue: PathLike,
    *,
    scenes: Optional[Sequence[str]] = None,
    threads: Optional[int] = None,
    replace: bool = False,
    lock_timeout_s: Optional[float] = None,
    progress: Optional[ProgressFn] = None,
    **config: Any,
) -> Dict[str, Any]:
    """Adds view samples (each scene seen from new virtual camera poses: 6-DoF, occlusion, exact
    ground truth; dataset/SCHEMA.md "View samples") to `scenes` (default: all), as
    ``mdreg-dataset view``; the samples do not depend on `threads`.

    `config` holds the keys of ``mdreg-dataset view --dump-config`` without the section: the pose
    lists ``yaw``, ``pitch``, ``roll`` (deg) and ``tx``, ``ty``, ``tz`` (m), each "a,b,MIN:MAX:STEP"
    as on the command line, a number or a list of numbers (the grid is their product); ``poses``, a list of
    "yaw,pitch,roll,tx,ty,tz" or of 6 numbers; ``random`` (count), ``max_angle_deg``,
    ``max_translation_m``, ``random_seed``; ``noise`` ("kinect" | "none"), ``noise_seed``;
    ``render={"max_edge_jump": .., "max_triangle_px": .., "near_m": ..}``. An unknown key or a bad
    value raises mdreg.Error, and an existing sample without ``replace=True`` too (nothing written).
    `progress(done, total)` per sample; returning False, or Ctrl-C, stops after the current sample
    and keeps the ones written (Ctrl-C then raises KeyboardInterrupt). Returns {"samples": [ids],
    "overlaps", "scenes": [{"name", "b_origin", "noise_added", "pivot_z_m", "samples"}],
    "planned", "completed", "seconds", "render_seconds", "config"}.
    """
    for key in ("yaw", "pitch", "roll", "tx", "ty", "tz"):
        if key in config:
            config[key] = _value_list(config[key], key)
    if "poses" in config:
        config["poses"] = _pose_list(config["poses"])
    return _on_scenes("view", catalogue, scenes, config, threads, replace, lock_timeout_s, progress)


def import_tum(
    catalogue: PathLike,
    root: PathLike,
    *,
    scene_prefix: Optional[str] = None,
    replace: bool = False,
    allow_outside_root: bool = False,
    lock_timeout_s: Optional[float] = None,
    progress: Optional[ProgressFn] = None,
    **config: Any,
) -> Dict[str, Any]:
    """Adds a TUM RGB-D or ETH3D SLAM sequence (directory `root`: rgb.txt, depth.txt,
    groundtruth.txt) to a catalogue (created if missing), as ``mdreg-dataset import-tum``: frame
    pairs (i, i + pairs_gap) become scenes PREFIX_<depth i>_<depth j> (default prefix: the
    directory's name) with motion-capture ground truth, each with its pair sample.

    `config` holds the keys of ``mdreg-dataset import-tum --dump-config`` without the section:
    ``pairs_gap``, ``max_pairs`` (0: all), ``intrinsics`` ("" | fr1 | fr2 | fr3 | ros |
    "fx,fy,cx,cy"), ``depth_factor`` (units per metre), ``max_association_dt_s``,
    ``max_gt_gap_s``; an unknown key or a bad value raises mdreg.Error. `progress(done, total)`
    per pair; returning False, or Ctrl-C, stops it and nothing is written (Ctrl-C then raises
    KeyboardInterrupt). Returns {"scenes": [names], "completed", "seconds", the frame counts
    ("rgb_frames", "associated", "usable_frames", "frames_stored", ...), "intrinsics",
    "intrinsics_source", "width", "height", "config"}.
    """
    core = _core_module()
    if scene_prefix is not None and not isinstance(scene_prefix, str):
        raise Error(f"import_tum: scene_prefix must be a str (letters, digits, - _ .), got {scene_prefix!r}")
    return core.import_tum(
        _path(catalogue, "import_tum", "catalogue"),
        _path(root, "import_tum", "root"),
        scene_prefix or "",
        config,
        _flag(replace, "import_tum", "replace"),
        _flag(allow_outside_root, "import_tum", "allow_outside_root"),
        _lock_timeout(lock_timeout_s, "import_tum", core),
        "mdreg.import_tum (Python)",
        _progress_fn(progress, "import_tum"),
    )


def verify(catalogue: PathLike, *, progress: Optional[ProgressFn] = None) -> Dict[str, Any]:
    """Checks a catalogue as ``mdreg-dataset verify`` does: shapes, units, ground-truth
    consistency, metadata. Returns {"ok", "scenes", "samples", "problems": [str], "completed"};
    progress(done, total) per scene."""
    return _core_module().verify(_path(catalogue, "verify", "catalogue"), _progress_fn(progress, "verify"))


# Argument checks of the dataset functions: a wrong type is an mdreg.Error naming the function,
# the argument and the form expected, not a pybind11 TypeError listing signatures.
def _on_scenes(fn, catalogue, scenes, config, threads, replace, lock_timeout_s, progress) -> Dict[str, Any]:
    """rotate and view: samples added to scenes, with the same run arguments."""
    core = _core_module()
    return getattr(core, fn)(
        _path(catalogue, fn, "catalogue"),
        _scene_list(scenes, fn),
        config,
        _threads(threads, fn, core),
        _flag(replace, fn, "replace"),
        _lock_timeout(lock_timeout_s, fn, core),
        _progress_fn(progress, fn),
    )


def _path(value: Any, fn: str, name: str) -> str:
    if isinstance(value, bytes):
        value = os.fsdecode(value)  # a bytes path, as os functions take it
    if not isinstance(value, (str, os.PathLike)):
        raise Error(f"{fn}: {name} must be a path (str, bytes or os.PathLike), got {type(value).__name__}")
    path = os.fspath(value)
    return os.fsdecode(path) if isinstance(path, bytes) else path


def _scene_list(scenes: Any, fn: str) -> List[str]:
    """The scenes named, each once; None: every scene. A generator is read once, as a list."""
    if scenes is None:
        return []
    bad = Error(f"{fn}: scenes must be a list of scene names, each once, e.g. scenes=['milk'], got {scenes!r}")
    if isinstance(scenes, (str, bytes)):
        raise bad
    try:
        names = list(scenes)
    except TypeError:
        raise bad from None
    if not names or not all(isinstance(n, str) for n in names) or len(set(names)) != len(names):
        raise bad  # an empty list would mean every scene to the library: say None for that
    return names


def _flag(value: Any, fn: str, name: str) -> bool:
    if _is_numpy_bool(value):
        value = bool(value)
    if not isinstance(value, bool):
        raise Error(f"{fn}: {name} must be True or False, got {value!r}")
    return value


def _is_numpy_bool(v: Any) -> bool:
    return type(v).__module__ == "numpy" and type(v).__name__ in ("bool", "bool_")


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and not _is_numpy_bool(v)


MAX_THREADS = 256  # the library's bound (mdreg/commands.hpp)


def _threads(threads: Any, fn: str, core: Any) -> int:
    if threads is None:
        return core.DEFAULT_THREADS
    if not isinstance(threads, numbers.Integral) or isinstance(threads, bool) or _is_numpy_bool(threads):
        raise Error(f"{fn}: threads must be an integer (worker threads, 1..{MAX_THREADS}), got {threads!r}")
    if not 1 <= int(threads) <= MAX_THREADS:
        raise Error(f"{fn}: threads must be in 1..{MAX_THREADS}, got {threads!r}")
    return int(threads)


def _lock_timeout(seconds: Any, fn: str, core: Any) -> float:
    if seconds is None:
        return core.DEFAULT_LOCK_TIMEOUT_S
    if not _is_number(seconds):
        raise Error(f"{fn}: lock_timeout_s must be a number of seconds, got {seconds!r}")
    try:
        value = float(seconds)
    except OverflowError:
        raise Error(f"{fn}: lock_timeout_s must be a finite number of seconds >= 0, got {seconds!r}") from None
    return value


def _progress_fn(progress: Any, fn: str) -> Optional[ProgressFn]:
    if progress is not None and not callable(progress):
        raise Error(f"{fn}: progress must be a callable progress(done, total) or None, got {progress!r}")
    return progress


def _value_list(value: Any, key: str) -> str:
    """A view pose list: the command line's text, or numbers (written exactly, shortest repr)."""
    if isinstance(value, str):
        return value
    if _is_number(value):
        return repr(float(value))
    if isinstance(value, (list, tuple)) and value and all(_is_number(v) for v in value):
        return ",".join(repr(float(v)) for v in value)
    raise Error(f"view: {key} must be a number, a list of numbers or a str 'a,b,MIN:MAX:STEP', got {value!r}")


def _pose_list(poses: Any) -> List[str]:
    """Explicit view poses: "yaw,pitch,roll,tx,ty,tz" strings or sequences of 6 numbers."""
    if isinstance(poses, (str, bytes)) or not isinstance(poses, (list, tuple)):
        raise Error(f"view: poses must be a list of 'yaw,pitch,roll,tx,ty,tz' or of 6 numbers, got {poses!r}")
    out = []
    for p in poses:
        if isinstance(p, str):
            out.append(p)
        elif isinstance(p, (list, tuple)) and len(p) == 6 and all(_is_number(v) for v in p):
            out.append(",".join(repr(float(v)) for v in p))
        else:
            raise Error(f"view: each of poses must be 'yaw,pitch,roll,tx,ty,tz' or 6 numbers (deg, m), got {p!r}")
    return out
