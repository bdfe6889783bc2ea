"""mdreg: multi-descriptor registration across the 2D/3D modalities, from Python.

Pure-Python parts (numpy and h5py only):
    Catalogue   typed reader of a catalogue file (dataset/SCHEMA.md)
    Frame       an organized RGB-D frame (numpy arrays); Intrinsics, Sample, SampleInfo, Scene
    Results     reader of mdreg-eval / ``mdreg batch`` results (eval/RESULTS.md)
    Error       the exception of every mdreg reader (a RuntimeError)

With the native module ``mdreg._core`` (``mdreg.has_core()``):
    ingest, rotate, verify   what ``mdreg-dataset ingest|rotate|verify`` does, with progress
    load_pcd, save_pcd       organized PCD files as mdreg.Frame
    register, Registrar      register two RGB-D frames, no catalogue needed (mdreg.register)
``mdreg._core`` (internal) also holds NativeFrame, NativeCatalogue, NativeIntrinsics and
NativeSampleInfo, the C++ twins the evaluator uses; the public names are ``mdreg.Frame``,
``mdreg.Catalogue``, ``mdreg.Intrinsics`` and ``mdreg.SampleInfo``.
Command line: ``python -m mdreg {batch,score,plot,report} --help``.
"""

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
    timeout = core.DEFAULT_LOCK_TIMEOUT_S if lock_timeout_s is None else lock_timeout_s
    return core.ingest(os.fspath(catalogue), sources, config, replace, timeout, "mdreg.ingest (Python)", progress)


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
    core = _core_module()
    timeout = core.DEFAULT_LOCK_TIMEOUT_S if lock_timeout_s is None else lock_timeout_s
    return core.rotate(
        os.fspath(catalogue),
        list(scenes or []),
        config,
        core.DEFAULT_THREADS if threads is None else threads,
        replace,
        timeout,
        progress,
    )


def verify(catalogue: PathLike, *, progress: Optional[ProgressFn] = None) -> Dict[str, Any]:
    """Checks a catalogue as ``mdreg-dataset verify`` does: shapes, units, ground-truth
    consistency, metadata. Returns {"ok", "scenes", "samples", "problems": [str], "completed"};
    progress(done, total) per scene."""
    return _core_module().verify(os.fspath(catalogue), progress)
