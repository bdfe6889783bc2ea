"""Registering two RGB-D frames, with no catalogue and no ground truth (eval/include/mdreg/register.hpp).

    import mdreg
    r = mdreg.register("a.pcd", "b.pcd")            # every measure; the pose is MDv+'s
    if r.ok:
        print(r.T_b_from_a)                          # (4, 4): a point of A's camera frame into B's
    else:
        print("failed:", r.reason)
    r.measures["SIFT"].inliers                       # every measure's own estimate

A frame is an ``mdreg.Frame``, a PCD path, a pair of numpy arrays ``(rgb, xyz)`` (H x W x 3 uint8
and H x W x 3 float32 metres, NaN invalid) or ``(rgb, depth)`` (H x W, with ``intrinsics``), or an
``open3d.geometry.RGBDImage`` made with ``convert_rgb_to_intensity=False``, with ``intrinsics``.
One frame against many: ``Registrar`` prepares A once.
"""

import os
from typing import Any, Dict, Optional, Sequence, Union

import numpy as np

from .catalogue import Frame, Intrinsics
from .errors import Error

__all__ = ["Registrar", "frame_from_arrays", "register", "register_sample"]

IntrinsicsLike = Union[Intrinsics, Sequence[float], np.ndarray, Any]


def _core():
    from . import _core_module

    core = _core_module()
    if not getattr(core, "has_eval", False):
        raise Error("mdreg._core was built without the evaluator (configure with -DMDREG_BUILD_EVAL=ON)")
    return core


def _default_intrinsics() -> Intrinsics:
    """The Kinect v1 intrinsics a PCD gets when none are given (the C++ Intrinsics defaults)."""
    k = _core().NativeIntrinsics()
    return Intrinsics(k.fx, k.fy, k.cx, k.cy)


def _intrinsics(k: Optional[IntrinsicsLike], what: str) -> Optional[Intrinsics]:
    """Intrinsics from mdreg.Intrinsics, (fx, fy, cx, cy), a 3x3 K, or open3d's PinholeCameraIntrinsic:
    finite, with fx and fy > 0, or mdreg.Error naming `what`."""
    out = _intrinsics_of(k, what)
    if out is not None:
        values = (out.fx, out.fy, out.cx, out.cy)
        if not all(np.isfinite(values)) or not (out.fx > 0 and out.fy > 0):
            raise Error(f"{what}: intrinsics must be finite, with fx and fy > 0 (px), got {values}")
    return out


def _intrinsics_of(k: Optional[IntrinsicsLike], what: str) -> Optional[Intrinsics]:
    if k is None or isinstance(k, Intrinsics):
        return k
    if hasattr(k, "intrinsic_matrix"):  # open3d.camera.PinholeCameraIntrinsic
        k = np.asarray(k.intrinsic_matrix)
    arr = np.asarray(k, dtype=np.float64)
    if arr.shape == (3, 3):
        if arr[0, 1] != 0 or arr[1, 0] != 0 or not np.array_equal(arr[2], [0.0, 0.0, 1.0]):
            raise Error(
                f"{what}: a 3x3 camera matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {arr.tolist()}"
            )
        return Intrinsics(float(arr[0, 0]), float(arr[1, 1]), float(arr[0, 2]), float(arr[1, 2]))
    if arr.shape == (4,):
        return Intrinsics(*(float(v) for v in arr))
    raise Error(f"{what}: intrinsics must be mdreg.Intrinsics, (fx, fy, cx, cy) or a 3x3 K, got shape {arr.shape}")


def frame_from_arrays(
    rgb: np.ndarray,
    xyz: Optional[np.ndarray] = None,
    *,
    depth: Optional[np.ndarray] = None,
    intrinsics: Optional[IntrinsicsLike] = None,
    depth_scale: Optional[float] = None,
) -> Frame:
    """An mdreg.Frame from numpy arrays: rgb (H, W, 3) uint8 with either xyz (H, W, 3) metres (NaN
    where invalid) or depth (H, W) with intrinsics. depth_scale is metres per depth unit: by default
    0.001 for integer depth (millimetres, as OpenNI and the Kinect write it; TUM's PNGs are 1/5000)
    and 1 for floating-point depth. Zero, negative and non-finite depths are invalid pixels.
    Back-projection: x = (u - cx) z / fx, y = (v - cy) z / fy (u column, v row)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise Error(f"rgb must be an (H, W, 3) uint8 array, got {rgb.shape} {rgb.dtype}")
    k = _intrinsics(intrinsics, "intrinsics")
    if (xyz is None) == (depth is None):
        raise Error("give exactly one of xyz (H, W, 3) and depth (H, W)")
    if xyz is not None:
        xyz = np.asarray(xyz)
        if xyz.shape != rgb.shape or not np.issubdtype(xyz.dtype, np.floating):
            raise Error(f"xyz must be a floating-point array of rgb's shape {rgb.shape}, got {xyz.shape} {xyz.dtype}")
        return Frame(
            xyz=np.ascontiguousarray(xyz, dtype=np.float32),
            rgb=np.ascontiguousarray(rgb),
            intrinsics=k or _default_intrinsics(),
        )
    depth = np.asarray(depth)
    if depth.shape != rgb.shape[:2]:
        raise Error(f"depth must be (H, W) = {rgb.shape[:2]} as rgb, got {depth.shape}")
    if k is None:
        raise Error("depth needs the camera's intrinsics (intrinsics=(fx, fy, cx, cy) or a 3x3 K)")
    if np.issubdtype(depth.dtype, np.integer):
        scale = 0.001 if depth_scale is None else float(depth_scale)
    elif np.issubdtype(depth.dtype, np.floating):
        scale = 1.0 if depth_scale is None else float(depth_scale)
    else:
        raise Error(f"depth must be an integer or floating-point array, got {depth.dtype}")
    if not (np.isfinite(scale) and scale > 0):
        raise Error(f"depth_scale must be a positive number of metres per unit, got {depth_scale}")
    z = depth.astype(np.float64) * scale
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(z) | (z <= 0)
    z[bad] = np.nan
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    xyz = np.empty(rgb.shape, dtype=np.float32)
    xyz[..., 0] = (u - k.cx) * z / k.fx
    xyz[..., 1] = (v - k.cy) * z / k.fy
    xyz[..., 2] = z
    return Frame(xyz=xyz, rgb=np.ascontiguousarray(rgb), intrinsics=k)


def _frame(f: Any, intrinsics: Optional[IntrinsicsLike], what: str):
    """The native frame of any accepted form (see the module's docstring)."""
    core = _core()
    k = _intrinsics(intrinsics, f"{what} intrinsics")
    if isinstance(f, core.NativeFrame):
        if k is not None:
            raise Error(f"{what}: a NativeFrame carries its own intrinsics; set its .intrinsics instead of intrinsics=")
        return f
    if isinstance(f, (str, os.PathLike)):
        from . import load_pcd

        f = load_pcd(f, k)
    elif isinstance(f, tuple):
        if len(f) != 2:
            raise Error(f"{what}: a tuple must be (rgb, xyz) or (rgb, depth), got {len(f)} items")
        rgb, second = f
        second = np.asarray(second)
        f = (
            frame_from_arrays(rgb, second, intrinsics=k)
            if second.ndim == 3
            else frame_from_arrays(rgb, depth=second, intrinsics=k)
        )
    elif hasattr(f, "color") and hasattr(f, "depth") and not isinstance(f, Frame):  # open3d RGBDImage
        color = np.asarray(f.color)
        if color.ndim != 3:
            raise Error(
                f"{what}: the RGBDImage holds intensity, not colour; make it with "
                "RGBDImage.create_from_color_and_depth(..., convert_rgb_to_intensity=False)"
            )
        if color.dtype != np.uint8:
            raise Error(f"{what}: the RGBDImage's colour must be uint8 RGB, got {color.dtype}")
        # Open3D's RGBDImage holds depth in metres (create_from_color_and_depth divides by its depth_scale).
        f = frame_from_arrays(color, depth=np.asarray(f.depth, dtype=np.float32), intrinsics=k, depth_scale=1.0)
    if not isinstance(f, Frame):
        raise Error(
            f"{what}: expected an mdreg.Frame, a PCD path, (rgb, xyz), (rgb, depth) or an open3d RGBDImage, "
            f"got {type(f).__name__}"
        )
    if k is not None and intrinsics is not None:
        f = Frame(xyz=f.xyz, rgb=f.rgb, intrinsics=k)
    i = f.intrinsics
    return core.NativeFrame(f.xyz, f.rgb, core.NativeIntrinsics(i.fx, i.fy, i.cx, i.cy))


def _options(measures: Union[None, str, Sequence[str]], config: Any, seed: Optional[int]):
    core = _core()
    if config is None:
        options = core.EvalOptions.defaults()
    elif isinstance(config, core.EvalOptions):
        options = core.EvalOptions.from_json(config.to_json())
    elif isinstance(config, (str, os.PathLike)):
        options = core.EvalOptions.from_file(os.fspath(config))
    elif isinstance(config, dict):
        options = core.EvalOptions.defaults()
        for key, value in config.items():
            if isinstance(value, dict):
                for field, v in value.items():
                    options.set(f"{key}.{field}", v)
            else:
                options.set(key, value)
    else:
        raise Error(f"config must be EvalOptions, a TOML/JSON path or a dict, got {type(config).__name__}")
    if measures is not None:
        options.set("run.measures", measures if isinstance(measures, str) else ",".join(measures))
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise Error(f"seed must be a non-negative integer, got {seed!r}")
        options.set("run.random_seed", int(seed))
    options.check()
    return options


class Registrar:
    """Registers frames with one configuration. ``prepare(a)`` computes A's side once;
    ``register(model, b)`` then costs only B's side and the matching (one A against many Bs)."""

    def __init__(
        self,
        *,
        measures: Union[None, str, Sequence[str]] = None,
        config: Any = None,
        seed: Optional[int] = None,
        threads: int = 1,
        pose_from: Optional[str] = None,
    ):
        self.options = _options(measures, config, seed)
        self._native = _core().NativeRegistrar(self.options, threads, pose_from or "")

    @property
    def measures(self):
        return self._native.measures

    def prepare(self, a: Any, intrinsics: Optional[IntrinsicsLike] = None):
        """A's prepared model (a PreparedModel), for register(model, b)."""
        return self._native.prepare(_frame(a, intrinsics, "a"))

    def register(
        self,
        model: Any,
        b: Any,
        *,
        intrinsics: Optional[IntrinsicsLike] = None,
        seed_key: str = "register",
        motion: str = "6dof",
        image_mask: Optional[np.ndarray] = None,
    ):
        """The Registration of b against the prepared model (or against frame a, prepared now).
        motion: "6dof", or "in-plane" when b is a's image turned about the optical axis (homography
        and 1-D votes, as for rotation samples); image_mask: (H, W), non-zero where b has data."""
        core = _core()
        nb = _frame(b, intrinsics, "b")  # checked before A's side is computed
        if not isinstance(model, core.PreparedModel):
            model = self.prepare(model, intrinsics)
        return self._native.register(model, nb, seed_key=seed_key, motion=motion, image_mask=image_mask)

    def __repr__(self) -> str:
        return f"Registrar(measures={','.join(self.measures)})"


def register(
    a: Any,
    b: Any,
    *,
    measures: Union[None, str, Sequence[str]] = None,
    config: Any = None,
    seed: Optional[int] = None,
    threads: int = 1,
    pose_from: Optional[str] = None,
    intrinsics: Optional[IntrinsicsLike] = None,
    seed_key: str = "register",
):
    """Registers frame b against frame a: a Registration with .ok, .reason, .T_b_from_a (the pose of
    `pose_from`, MDv+ by default; a point of A's camera frame into B's) and .measures (every measure's
    estimate). measures: names or a comma list (default all); config: EvalOptions, a TOML/JSON file or a
    {"section.field": value} dict; seed: run.random_seed; seed_key: the key every seed derives from
    (mdreg-eval uses the sample id). intrinsics apply to both frames where given. Raises mdreg.Error for
    bad input; a pair that cannot be registered gives ok = False with the reason."""
    # Both frames are read and checked before any work: bad input is refused at once.
    na, nb = _frame(a, intrinsics, "a"), _frame(b, intrinsics, "b")
    r = Registrar(measures=measures, config=config, seed=seed, threads=threads, pose_from=pose_from)
    return r.register(r.prepare(na), nb, seed_key=seed_key)


def register_sample(
    catalogue: Any,
    sample_id: str,
    *,
    measures: Union[None, str, Sequence[str]] = None,
    config: Any = None,
    seed: Optional[int] = None,
    threads: int = 1,
    pose_from: Optional[str] = None,
):
    """Registers a catalogue sample ("scene/sample") as mdreg-eval does: scene A against the sample's
    frame, with the sample id as seed key, the motion model of its kind (rotation samples: in-plane)
    and its image mask. The pose is mdreg-eval's to the bit; no ground truth is read into it."""
    from .catalogue import Catalogue

    cat = catalogue if isinstance(catalogue, Catalogue) else Catalogue(catalogue)
    sample = cat.load_sample(sample_id)
    scene = cat.load_scene(sample.scene)
    r = Registrar(measures=measures, config=config, seed=seed, threads=threads, pose_from=pose_from)
    return r.register(
        r.prepare(scene.a),
        sample.frame,
        seed_key=sample.id,
        motion=_core().sample_motion(sample.kind),
        image_mask=sample.image_mask,
    )
