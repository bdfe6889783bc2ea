"""Reads an mdreg catalogue (dataset/SCHEMA.md) with h5py (versions 1 and 2) or mdreg.Catalogue
(version 3), and mdreg.metrics for the viewpoint angle.

Version 3 is an index with part files reached through external links, which a reader must check
before it follows them (SCHEMA.md "Parts (version 3)"): that is mdreg.Catalogue's job, so this
reader hands a version-3 catalogue to it rather than following the links with h5py.

Sample kinds (schema 2, dataset/schema/catalogue.json "kinds"): only "rotation" (and every sample
of version 1) is in-plane; "view" (a synthesised viewpoint), "pair" (a real sequence's B as
captured) and "pair_rotation" (a moving scene's B rotated) are 6-DoF motions, scored in SE(3).
list_samples selects by kind, rotation by default. As mdreg's own readers, a sample of kind
"rotation" on a scene that is not static (attribute static = 0) reads as "pair_rotation".
"""

import contextlib
import dataclasses
import json
import os

import h5py
import numpy as np

import mdreg
import mdreg.metrics

from .kinds import KINDS, ROTATED_KINDS, is_six_dof  # noqa: F401 (is_six_dof: part of this interface)

SCHEMA = "mdreg.catalogue"
READ_VERSIONS = (1, 2, 3)
PARTS_VERSION = 3  # and later: read through mdreg.Catalogue
POSE_ATTRS = ("yaw_deg", "pitch_deg", "roll_deg", "tx_m", "ty_m", "tz_m")


class CatalogueError(Exception):
    pass


def view_angle_deg(T):
    """The viewpoint angle of a sample: the geodesic angle of T_sample_from_a's rotation
    (mdreg.metrics.rotation_error_deg against the identity). ValueError for a non-finite or
    non-4x4 T."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("not a finite 4x4 transform")
    return mdreg.metrics.rotation_error_deg(T[:3, :3], np.eye(3))


@dataclasses.dataclass(frozen=True)
class SampleRef:
    scene: str
    sample: str
    gt: str  # "exact" | "estimated"
    rotation_deg: float
    reference_angle_deg: float
    kind: str = "rotation"
    overlap: float = float("nan")  # view samples: fraction of A's valid pixels visible
    view_angle_deg: float = float("nan")  # 6-DoF samples: geodesic angle of T_sample_from_a
    pose: tuple = ()  # view samples: POSE_ATTRS values

    @property
    def sample_id(self):
        return f"{self.scene}/{self.sample}"


def _text(value):
    return value.decode() if isinstance(value, bytes) else str(value)


def _check_root(f, path):
    schema = _text(f.attrs.get("schema", ""))
    if schema != SCHEMA:
        raise CatalogueError(f"{path}: attribute schema is {schema!r}, expected {SCHEMA!r}")
    version = int(f.attrs.get("schema_version", -1))
    if version not in READ_VERSIONS:
        raise CatalogueError(f"{path}: schema_version {version} is not supported (this reader knows 1, 2 and 3)")
    if "scenes" not in f:
        raise CatalogueError(f"{path}: no /scenes group")
    return version


_VERSIONS = {}  # _identity of a file: its checked schema version (every call asks first)


def _version(path):
    key = _identity(path)
    if key not in _VERSIONS:
        with h5py.File(path, "r") as f:
            _VERSIONS[key] = _check_root(f, path)
    return _VERSIONS[key]


def _self_contained(f, path):
    """Versions 1 and 2 keep every object in the file itself (dataset/SCHEMA.md "A catalogue names
    only itself"): a soft or external link, or a dataset whose data lives in another file, is refused,
    naming it, before anything is read through it."""

    def bad_link(name, link):
        if isinstance(link, h5py.HardLink):
            return None
        kinds = {h5py.ExternalLink: "an external link", h5py.SoftLink: "a soft link"}
        return name, kinds.get(type(link), "a user-defined link")

    found = f.visititems_links(bad_link)
    if found:
        raise CatalogueError(
            f"{path}: /{found[0]}: is {found[1]}; expected only objects of the file itself (dataset/SCHEMA.md)"
        )

    def bad_storage(name, obj):
        if isinstance(obj, h5py.Dataset) and (obj.is_virtual or obj.external):
            return name
        return None

    found = f.visititems(bad_storage)
    if found:
        raise CatalogueError(
            f"{path}: /{found}: stores its data in other files; expected data stored in the file itself (dataset/SCHEMA.md)"
        )


def _identity(path):
    """What tells a file apart from the one that was at `path` before (a rename or rewrite)."""
    st = os.stat(path)
    return (os.path.abspath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


_SELF_CONTAINED = set()  # _identity of the version-1 and 2 files checked (the whole file is walked)


@contextlib.contextmanager
def open_h5(path):
    """A version-1 or 2 catalogue open with h5py, checked to name only itself (once per file: a
    worker reads scene after sample from one catalogue)."""
    with h5py.File(path, "r") as f:
        _check_root(f, path)
        key = _identity(path)
        if key not in _SELF_CONTAINED:
            _self_contained(f, path)
            _SELF_CONTAINED.add(key)
        yield f


_OPEN = {}  # the last version-3 catalogue opened: {(path, device, inode, size, mtime, ctime): mdreg.Catalogue}


@contextlib.contextmanager
def _checked(path):
    """mdreg.Catalogue of a version-3 catalogue, its errors as CatalogueError. The last one opened
    stays open while its index file is unchanged (a worker reads scene after sample from one
    catalogue; opening it again for each would check the index again)."""
    key = _identity(path)
    try:
        c = _OPEN.get(key)
        if c is None:
            for old in _OPEN.values():
                old.close()
            _OPEN.clear()
            c = mdreg.Catalogue(path)
            _OPEN[key] = c
        yield c
    except mdreg.Error as e:
        raise CatalogueError(str(e)) from None


def catalogue_id(path):
    """The catalogue's root catalogue_id attribute, or None when the writer did not set one."""
    if _version(path) >= PARTS_VERSION:
        with _checked(path) as c:
            return c.catalogue_id
    with open_h5(path) as f:
        value = f.attrs.get("catalogue_id")
        return None if value is None else _text(value)


def list_samples(path, scenes=None, rotations=None, kinds=("rotation",)):
    """Samples of the catalogue of the given kinds (sorted by scene, kind, rotation, name).

    scenes: iterable of scene names to keep (None: all); rotations: iterable of rotation_deg values
    of the rotated samples (ROTATED_KINDS) to keep (matched within 1e-6 deg; None: all; view and
    pair samples are not filtered by it); kinds: sample kinds to keep (of KINDS).
    """
    kinds = tuple(kinds)
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        raise CatalogueError(f"unknown sample kind(s) {unknown}; known: {list(KINDS)}")
    keep_scenes = None if scenes is None else set(scenes)
    keep_rot = None if rotations is None else [float(r) for r in rotations]
    if _version(path) >= PARTS_VERSION:
        out = _list_checked(path, keep_scenes, keep_rot, kinds)
        out.sort(key=_order)
        return out
    out = []
    with open_h5(path) as f:
        for scene_name, scene in f["scenes"].items():
            if keep_scenes is not None and scene_name not in keep_scenes:
                continue
            if "samples" not in scene:
                continue
            for sample_name, s in scene["samples"].items():
                where = f"{path}: /scenes/{scene_name}/samples/{sample_name}"
                kind = _text(s.attrs.get("kind", "rotation"))
                if kind not in KINDS:
                    raise CatalogueError(f"{where}: kind {kind!r} is not one of {', '.join(KINDS)}")
                kind = _moving_scene_rule(kind, scene, f"{path}: /scenes/{scene_name}")
                if kind not in kinds:
                    continue
                need = ("rotation_deg", "reference_angle_deg", "gt") + (
                    ("overlap",) + POSE_ATTRS if kind == "view" else ()
                )
                for attr in need:
                    if attr not in s.attrs:
                        raise CatalogueError(f"{where} lacks attribute {attr}")
                gt = _text(s.attrs["gt"])
                if gt not in ("exact", "estimated", "mocap"):
                    raise CatalogueError(f"{where}: gt {gt!r} is not 'exact', 'estimated' or 'mocap'")
                rot = float(s.attrs["rotation_deg"])
                if kind in ROTATED_KINDS and keep_rot is not None and not any(abs(rot - r) < 1e-6 for r in keep_rot):
                    continue
                if not is_six_dof(kind):
                    out.append(SampleRef(scene_name, sample_name, gt, rot, float(s.attrs["reference_angle_deg"])))
                    continue
                # every 6-DoF kind: scored against T_sample_from_a
                if "T_sample_from_a" not in s:
                    raise CatalogueError(f"{where}/T_sample_from_a is missing")
                try:
                    angle = view_angle_deg(s["T_sample_from_a"][()])
                except ValueError as e:
                    raise CatalogueError(f"{where}/T_sample_from_a: {e}") from None
                out.append(
                    SampleRef(
                        scene_name,
                        sample_name,
                        gt,
                        rot,
                        float(s.attrs["reference_angle_deg"]),
                        kind,
                        float(s.attrs["overlap"]) if kind == "view" else float("nan"),
                        angle,
                        tuple(float(s.attrs[a]) for a in POSE_ATTRS) if kind == "view" else (),
                    )
                )
    out.sort(key=_order)
    return out


def _order(r):
    return (r.scene, KINDS.index(r.kind), r.rotation_deg if r.kind in ROTATED_KINDS else 0.0, r.sample)


def _list_checked(path, keep_scenes, keep_rot, kinds):
    """list_samples of a version-3 catalogue, through mdreg.Catalogue (which checked every field
    list_samples checks by hand for versions 1 and 2). A 6-DoF sample's T_sample_from_a and pose
    are in its part: its sample is loaded."""
    out = []
    with _checked(path) as c:
        for info in c.samples():
            if keep_scenes is not None and info.scene not in keep_scenes:
                continue
            if info.kind not in kinds:
                continue
            rot = float(info.rotation_deg)
            if info.kind in ROTATED_KINDS and keep_rot is not None and not any(abs(rot - r) < 1e-6 for r in keep_rot):
                continue
            if not is_six_dof(info.kind):
                out.append(SampleRef(info.scene, info.name, info.gt, rot, float(info.reference_angle_deg)))
                continue
            s = c.load_sample(info.scene, info.name)
            try:
                angle = view_angle_deg(s.T_sample_from_a)
            except ValueError as e:
                raise CatalogueError(f"{path}: /scenes/{info.scene}/samples/{info.name}/T_sample_from_a: {e}") from None
            view = info.kind == "view"
            out.append(
                SampleRef(
                    info.scene,
                    info.name,
                    info.gt,
                    rot,
                    float(info.reference_angle_deg),
                    info.kind,
                    float(s.overlap) if view else float("nan"),
                    angle,
                    tuple(float(s.pose[a]) for a in POSE_ATTRS) if view else (),
                )
            )
    return out


def _moving_scene_rule(kind, scene, where):
    """Writers before the pair kinds gave a moving scene's rotated B kind "rotation": on a scene
    that is not static it reads as "pair_rotation" (dataset/SCHEMA.md; as mdreg's C++ and Python
    readers, which also require the scene's static attribute)."""
    if kind != "rotation":
        return kind
    if "static" not in scene.attrs:
        raise CatalogueError(f"{where} lacks attribute static")
    return "rotation" if int(scene.attrs["static"]) != 0 else "pair_rotation"


@dataclasses.dataclass
class SceneData:
    name: str
    intrinsics: np.ndarray  # fx, fy, cx, cy (px)
    rgb_a: np.ndarray  # H x W x 3 uint8
    xyz_a: np.ndarray  # H x W x 3 float32, NaN invalid
    meta: dict

    @property
    def K(self):
        fx, fy, cx, cy = self.intrinsics
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@dataclasses.dataclass
class SampleData:
    ref: SampleRef
    rgb: np.ndarray  # H x W x 3 uint8
    xyz: np.ndarray  # H x W x 3 float32, NaN invalid
    image_mask: np.ndarray  # H x W uint8, 1 where the sample's image has data
    T_sample_from_a: np.ndarray
    H_sample_from_a: np.ndarray


def _array(group, name, path, dtype, ndim):
    if name not in group:
        raise CatalogueError(f"{path}: {group.name}/{name} is missing")
    a = group[name][()]
    if a.dtype != dtype or a.ndim != ndim:
        raise CatalogueError(f"{path}: {group.name}/{name} is {a.dtype} with {a.ndim} dims, expected {dtype} {ndim}-D")
    return a


def load_scene(path, scene_name):
    if _version(path) >= PARTS_VERSION:
        with _checked(path) as c:
            if not c.has_scene(scene_name):
                raise CatalogueError(f"{path}: no scene {scene_name!r}")
            s = c.load_scene(scene_name)
            k = s.intrinsics
            return SceneData(scene_name, np.array([k.fx, k.fy, k.cx, k.cy]), s.a.rgb, s.a.xyz, s.meta)
    with open_h5(path) as f:
        if scene_name not in f["scenes"]:
            raise CatalogueError(f"{path}: no scene {scene_name!r}")
        g = f["scenes"][scene_name]
        meta_raw = g["meta_json"][()] if "meta_json" in g else b"{}"
        return SceneData(
            name=scene_name,
            intrinsics=np.asarray(g["intrinsics"][()], dtype=np.float64),
            rgb_a=_array(g["A"], "rgb", path, np.uint8, 3),
            xyz_a=_array(g["A"], "xyz", path, np.float32, 3),
            meta=json.loads(_text(meta_raw)),
        )


def load_sample(path, ref):
    if _version(path) >= PARTS_VERSION:
        with _checked(path) as c:
            s = c.load_sample(ref.scene, ref.sample)
            return SampleData(ref, s.rgb, s.xyz, s.image_mask, s.T_sample_from_a, s.H_sample_from_a)
    with open_h5(path) as f:
        g = f["scenes"][ref.scene]["samples"][ref.sample]
        return SampleData(
            ref=ref,
            rgb=_array(g, "rgb", path, np.uint8, 3),
            xyz=_array(g, "xyz", path, np.float32, 3),
            image_mask=_array(g, "image_mask", path, np.uint8, 2),
            T_sample_from_a=np.asarray(g["T_sample_from_a"][()], dtype=np.float64),
            H_sample_from_a=np.asarray(g["H_sample_from_a"][()], dtype=np.float64),
        )


def valid_points(xyz):
    """N x 3 float64 array of the valid (non-NaN) points of an H x W x 3 cloud."""
    pts = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    return pts[np.all(np.isfinite(pts), axis=1)]


def lift(points_px, xyz, K):
    """N x 3 camera points of keypoints: the depth z of each keypoint's nearest pixel of xyz,
    back-projected through K at the keypoint's own (sub-pixel) position; NaN where no depth."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    h, w = xyz.shape[:2]
    u = np.clip(np.rint(pts[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(int), 0, h - 1)
    z = xyz[v, u, 2].astype(np.float64)
    z[~(z > 0)] = np.nan
    return np.stack([(pts[:, 0] - K[0, 2]) * z / K[0, 0], (pts[:, 1] - K[1, 2]) * z / K[1, 1], z], axis=1)
