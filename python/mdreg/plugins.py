"""Your own descriptors as measures: Python functions and C++ plugins (eval/PLUGINS.md).

The pinned signatures of a Python descriptor:

* 2D: ``fn(rgb, mask) -> (keypoints, descriptors)``. ``rgb`` is ``(H, W, 3)`` uint8, ``mask`` is
  ``(H, W)`` bool, true where the image has data. ``keypoints`` is ``(N, 2)`` float32 pixel positions
  (x = column, y = row); ``descriptors`` is ``(N, D)``: float32 is matched with L2, uint8 with Hamming
  (packed bits).
* 3D: ``fn(xyz, rgb, keypoints) -> descriptors``. ``xyz`` is ``(H, W, 3)`` float32 in metres, NaN where
  invalid; ``keypoints`` is ``(K, 3)`` float32, mdreg's own 3D keypoints of that cloud in metres;
  ``descriptors`` is ``(K, D)`` float32, a row of NaN meaning "no descriptor here".

mdreg matches them with the built-ins' rules (best-K, cross-check, ratio), fits the modality's RANSAC,
scores them, and lets them vote in MDv and MDv+ (``run.fusion_exclude`` keeps named measures out of
the votes). A function that raises or returns the wrong shape or dtype gives failed rows whose reason is
its message; the run goes on. Registered measures get ids from 100 in order of registration.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import os
import sys
from dataclasses import asdict, dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence

from .errors import Error


def _core():
    from .batch import _core as core

    return core()


def _sha256(path: Optional[str]) -> Optional[str]:
    if not path or not os.path.isfile(path):
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def provenance(fn: Callable) -> Dict[str, Any]:
    """Where a function comes from, as stored with the results: module, function, file and its sha256."""
    module = inspect.getmodule(fn)
    path = getattr(module, "__file__", None)
    path = os.path.abspath(path) if path else None
    return {
        "module": getattr(fn, "__module__", None),
        "function": getattr(fn, "__qualname__", repr(fn)),
        "path": path,
        "sha256": _sha256(path),
    }


def register_descriptor2d(name: str, fn: Callable, *, id: Optional[int] = None) -> int:
    """Registers ``fn(rgb, mask) -> (keypoints, descriptors)`` as the 2D measure ``name``; returns its id."""
    if not callable(fn):
        raise Error(f"register_descriptor2d({name!r}): {fn!r} is not callable")
    return _core().register_descriptor2d(name, fn, provenance(fn), -1 if id is None else id)


def register_descriptor3d(name: str, fn: Callable, *, id: Optional[int] = None) -> int:
    """Registers ``fn(xyz, rgb, keypoints) -> descriptors`` as the 3D measure ``name``; returns its id."""
    if not callable(fn):
        raise Error(f"register_descriptor3d({name!r}): {fn!r} is not callable")
    return _core().register_descriptor3d(name, fn, provenance(fn), -1 if id is None else id)


def load_plugin(path: str) -> List[int]:
    """Loads a C++ descriptor plugin (a shared library, eval/PLUGINS.md); returns the ids it added."""
    return list(_core().load_plugin(os.path.abspath(path)))


def measures() -> List[Dict[str, Any]]:
    """Every registered measure in id order (id, name, modality, kind, builtin, provenance)."""
    return list(_core().measures())


@dataclass
class PluginSpec:
    """One ``--plugin2d NAME=module:function`` (or 3D, or a C++ ``--plugin PATH``) of a batch."""

    kind: str  # "2d", "3d" or "cpp"
    name: str  # the measure's name ("" for a C++ plugin: it names its own)
    module: str  # module name, or the library path for a C++ plugin
    function: str = ""
    path: Optional[str] = None
    sha256: Optional[str] = None
    ids: Optional[List[int]] = None

    def to_dict(self) -> Dict[str, Any]:
        return asdict(self)


def parse_spec(text: str, kind: str) -> PluginSpec:
    """``NAME=module:function`` (kind 2d or 3d) or a library path (kind cpp), checked strictly."""
    if kind == "cpp":
        path = os.path.abspath(text)
        if not os.path.isfile(path):
            raise Error(f"--plugin {text}: no such file (expected a shared library)")
        return PluginSpec("cpp", "", path, path=path, sha256=_sha256(path))
    name, eq, target = text.partition("=")
    module, colon, function = target.partition(":")
    if not eq or not colon or not name.strip() or not module.strip() or not function.strip():
        raise Error(f"--plugin{kind} {text!r}: expected NAME=module:function, e.g. mine=mypkg.features:describe")
    return PluginSpec(kind, name.strip(), module.strip(), function.strip())


def _import(spec: PluginSpec) -> Callable:
    try:
        module = importlib.import_module(spec.module)
    except Exception as e:  # ImportError, or the module's own error at import
        raise Error(f"plugin {spec.name}: cannot import module {spec.module!r}: {type(e).__name__}: {e}") from None
    obj: Any = module
    for part in spec.function.split("."):
        if not hasattr(obj, part):
            raise Error(f"plugin {spec.name}: module {spec.module!r} has no {spec.function!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise Error(f"plugin {spec.name}: {spec.module}:{spec.function} is not callable")
    return obj


# How a Python plugin's worker starts: with this process's import path, so that it imports what
# this process would (mdreg itself included), then mdreg._plugin_worker serves the function.
_WORKER_BOOT = (
    "import json, sys; sys.path[:0] = json.loads(sys.argv[1])['sys_path']; "
    "from mdreg._plugin_worker import main; sys.exit(main(sys.argv[1:]))"
)


def worker_command(spec: PluginSpec) -> List[str]:
    """The argv of a worker process that serves the Python plugin ``spec`` (resolved: path, sha256)."""
    data = {k: getattr(spec, k) for k in ("kind", "name", "module", "function", "path", "sha256")}
    data["sys_path"] = [p or os.getcwd() for p in sys.path]
    return [sys.executable, "-c", _WORKER_BOOT, json.dumps(data)]


def _register_isolated(spec: PluginSpec, id: int = -1) -> int:
    """Registers a resolved Python plugin as computed in worker processes (eval/PLUGINS.md)."""
    prov = {k: getattr(spec, k) for k in ("module", "function", "path", "sha256")}
    return _core().register_isolated_descriptor(spec.name, spec.kind.upper(), worker_command(spec), prov, id)


def resolve(specs: Sequence[PluginSpec]) -> List[PluginSpec]:
    """Imports every spec in this process and registers it, in order, recording files, hashes and ids.
    The client of a batch calls it first; its ids are then imposed on every worker. Python plugins are
    registered to run in worker processes of their own, as C++ ones always do."""
    out = []
    for spec in specs:
        if spec.kind == "cpp":
            spec.ids = load_plugin(spec.module)
        else:
            prov = provenance(_import(spec))
            spec.path, spec.sha256 = prov["path"], prov["sha256"]
            spec.ids = [_register_isolated(spec)]
        out.append(spec)
    return out


def ensure(specs: Sequence[Dict[str, Any]]) -> None:
    """In a worker: registers the specs (as resolved by the client) with the client's ids, refusing a
    module or library whose file changed since (its sha256 differs). No plugin code runs here: each
    runs in worker processes of its own."""
    for d in specs:
        spec = PluginSpec(**d)
        if _sha256(spec.path) != spec.sha256:
            what = spec.path if spec.kind == "cpp" else f"{spec.name}: {spec.path}"
            raise Error(f"plugin {what} changed since the batch started (sha256 differs)")
        if spec.kind == "cpp":
            ids = load_plugin(spec.path)
            if ids != spec.ids:
                raise Error(
                    f"plugin {spec.path} registered ids {ids} in this worker, the client {spec.ids}: "
                    "use a fresh worker process for this batch"
                )
            continue
        _register_isolated(spec, spec.ids[0])
