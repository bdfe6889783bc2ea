"""Pure h5py/numpy reader of an mdreg catalogue (schema: dataset/SCHEMA.md, versions 1, 2 and 3).

    >>> cat = mdreg.Catalogue("catalogue.h5")
    >>> for info in cat.samples():
    ...     s = cat.load_sample(info.id)
    ...     print(s.id, s.kind, s.rotation_deg, s.overlap, s.xyz.shape, s.T_sample_from_a[:2, :2])

Version 1 files have rotation samples only (``kind`` reads as ``"rotation"``). View samples
(``kind == "view"``) carry ``overlap``, ``pose`` (yaw/pitch/roll in deg, tx/ty/tz in m) and
``pivot_z_m``; their ``rotation_deg``, ``reference_angle_deg`` and ``H_sample_from_a`` are NaN.

Version 3 is an index file whose /scenes/<scene> and /frames/<key> are external links to part
files in <catalogue_id>.parts: only links of the naming rule are accepted (checked before they are
followed, the part a regular file beside the index), HDF5_EXT_PREFIX must be unset, the index is
checked when the catalogue is opened and each part when it is first read.

Every problem with the file (missing, not HDF5, another schema, a schema version this reader does
not know, a missing dataset or attribute, a wrong shape, a link out of the file, storage elsewhere,
a filter that is not built in, tiny chunks, an overlong string) raises ``mdreg.Error`` naming the
file and the object. Opening a catalogue turns HDF5's plugin loading off in the process
(``mdreg._hdf5``).
"""

from __future__ import annotations

import collections
import functools
import json
import math
import os
import re
import stat
import sys
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterator, List, Optional

import h5py
import numpy as np

from . import _hdf5
from .errors import Error

SCHEMA = "mdreg.catalogue"
SCHEMA_VERSION = 3  # the newest version this reader knows (what mdreg-dataset writes)
READ_VERSIONS = (1, 2, 3)
PARTS_VERSION = 3  # an index file and part files in <catalogue_id>.parts (SCHEMA.md "Parts")
MAX_CATALOGUE_ID_CHARS = 64  # a catalogue_id that names a parts directory: lowercase hex, 1..64


def _parts_id(cid: str) -> bool:
    return 0 < len(cid) <= MAX_CATALOGUE_ID_CHARS and all(c in "0123456789abcdef" for c in cid)


def parts_dir_name(catalogue_id: str) -> str:
    """The name of a version-3 catalogue's parts directory beside its index (SCHEMA.md "Parts")."""
    return catalogue_id + ".parts"


_PLAIN = re.compile(r"[A-Za-z0-9_.-]{1,128}")
_PART_NAME = re.compile(r"([A-Za-z0-9_.-]{1,128})\.([1-9][0-9]{0,14})\.h5")
_OPEN_PARTS = 32  # part files kept open at once (a large catalogue has thousands)
GT_KINDS = ("exact", "estimated", "mocap")
SAMPLE_KINDS = ("rotation", "view", "pair", "pair_rotation")
# Only "rotation" is in-plane by construction; every other kind is a 6-DoF motion (SCHEMA.md).
IN_PLANE_KINDS = ("rotation",)
POSE_ATTRS = ("yaw_deg", "pitch_deg", "roll_deg", "tx_m", "ty_m", "tz_m")
VIEW_ATTRS = POSE_ATTRS + ("overlap", "pivot_z_m", "view_json")


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the colour camera (px)."""

    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass
class Frame:
    """An organized RGB-D frame: xyz (H, W, 3) float32 metres, NaN invalid; rgb (H, W, 3) uint8."""

    xyz: np.ndarray
    rgb: np.ndarray
    intrinsics: Intrinsics

    @property
    def height(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def width(self) -> int:
        return int(self.xyz.shape[1])

    def valid(self) -> np.ndarray:
        """(H, W) bool: finite point with z > 0 (the C++ Frame::IsValid rule)."""
        finite = np.isfinite(self.xyz).all(axis=2)
        with np.errstate(invalid="ignore"):
            return finite & (self.xyz[..., 2] > 0)


@dataclass(frozen=True)
class SampleInfo:
    """A sample's identity and ground truth, without pixels."""

    scene: str
    name: str
    rotation_deg: float  # NaN for view and pair samples
    reference_angle_deg: float  # NaN for view and pair samples
    gt: str
    kind: str = "rotation"  # "rotation" | "view" | "pair" | "pair_rotation"
    overlap: float = float("nan")  # view: fraction of A's valid pixels visible in the sample

    @property
    def id(self) -> str:
        return f"{self.scene}/{self.name}"


@dataclass
class Scene:
    """A scene: A/B snapshot pair (frames loaded on request), provenance, residual motion."""

    name: str
    b_origin: str  # "captured" | "synthesized"
    gt: str  # "exact" | "estimated" | "mocap"
    is_static: bool
    width: int
    height: int
    intrinsics: Intrinsics
    T_b_from_a: np.ndarray  # (4, 4)
    meta: Dict[str, Any]
    a: Optional[Frame] = None
    b: Optional[Frame] = None


@dataclass
class Sample:
    """A sample: scene B moved by a known motion, with its ground truth."""

    scene: str
    name: str
    rotation_deg: float
    reference_angle_deg: float
    gt: str
    frame: Frame
    image_mask: np.ndarray  # (H, W) uint8, 1 where the sample's image has data
    H_sample_from_a: np.ndarray  # (3, 3) px; all NaN for view samples
    T_sample_from_a: np.ndarray  # (4, 4) m
    kind: str = "rotation"
    overlap: float = float("nan")
    pose: Optional[Dict[str, float]] = None  # view: yaw_deg, pitch_deg, roll_deg, tx_m, ty_m, tz_m
    pivot_z_m: float = float("nan")
    view_meta: Optional[Dict[str, Any]] = None  # view: pose source, seeds, noise, render rule

    @property
    def id(self) -> str:
        return f"{self.scene}/{self.name}"

    @property
    def xyz(self) -> np.ndarray:
        return self.frame.xyz

    @property
    def rgb(self) -> np.ndarray:
        return self.frame.rgb


_SCHEMA_TABLE: Optional[Dict[str, Any]] = None


def schema_table() -> Dict[str, Any]:
    """The schema table (dataset/schema/catalogue.json, shipped as mdreg/catalogue_schema.json)."""
    global _SCHEMA_TABLE
    if _SCHEMA_TABLE is None:
        path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "catalogue_schema.json")
        try:
            with open(path, encoding="utf-8") as f:
                _SCHEMA_TABLE = json.load(f)
        except (OSError, ValueError) as e:
            raise Error(f"{path}: the catalogue schema table cannot be read ({e})") from None
    return _SCHEMA_TABLE


def _json_depth(value: Any) -> int:
    """Nesting depth as nlohmann's parser counts it (a scalar 0, [] or {} 1), without recursion."""
    depth, stack = 0, [(value, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, (list, dict)):
            depth = max(depth, d)
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return depth


def _refuse_lone_surrogates(value: Any) -> None:
    """ValueError if a key or string of the JSON value holds a lone surrogate (an escape such as
    \\ud800 that is no UTF-16 pair): nlohmann refuses them. Without recursion."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, str):
            try:
                v.encode("utf-8")
            except UnicodeEncodeError:
                raise ValueError("a string holds a lone surrogate escape") from None
        elif isinstance(v, dict):
            stack.extend(v.keys())
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)


def _shown(text: "str | bytes") -> str:
    """Bytes outside printable ASCII as \\xNN (UTF-8 bytes), as the C++ side prints them."""
    raw = text if isinstance(text, bytes) else text.encode("utf-8", "surrogateescape")
    return "".join(chr(b) if 32 <= b < 127 else f"\\x{b:02x}" for b in raw)


def _b(name: str) -> bytes:
    return name.encode("utf-8", "surrogateescape")


def _attr_type(group: h5py.Group, name: str):
    """An attribute's HDF5 type (h5py TypeID) and shape, without reading its value."""
    a = h5py.h5a.open(group.id, _b(name))
    return a.get_type(), a.shape


_CLASS_NAMES = {
    h5py.h5t.STRING: "string",
    h5py.h5t.ENUM: "enum",
    h5py.h5t.BITFIELD: "bitfield",
    h5py.h5t.OPAQUE: "opaque",
    h5py.h5t.COMPOUND: "compound",
    h5py.h5t.REFERENCE: "reference",
    h5py.h5t.ARRAY: "array",
    h5py.h5t.VLEN: "vlen",
    getattr(h5py.h5t, "TIME", 2): "time",
}


def _type_matches(tid, want: str) -> bool:
    """By HDF5 type class, size and sign, as the C++ reader (an enum or a bitfield is no integer)."""
    c, size = tid.get_class(), tid.get_size()
    unsigned = c == h5py.h5t.INTEGER and tid.get_sign() == h5py.h5t.SGN_NONE
    return {
        "float64": c == h5py.h5t.FLOAT and size == 8,
        "float32": c == h5py.h5t.FLOAT and size == 4,
        "uint8": unsigned and size == 1,
        "int": c == h5py.h5t.INTEGER,
        "float": c == h5py.h5t.FLOAT,
        "string": c == h5py.h5t.STRING,
    }.get(want, False)


def _type_name(tid) -> str:
    c, size = tid.get_class(), tid.get_size()
    if c == h5py.h5t.INTEGER:
        return ("uint" if tid.get_sign() == h5py.h5t.SGN_NONE else "int") + str(8 * size)
    if c == h5py.h5t.FLOAT:
        return f"float{8 * size}"
    return _CLASS_NAMES.get(c, f"HDF5 type class {c}")


def _text(value: Any) -> str:
    """A string value as str; bytes that are not UTF-8 kept as surrogates (shown as \\xNN)."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "surrogateescape")
    if isinstance(value, np.ndarray) and value.shape == ():
        return _text(value[()])
    return str(value)


def _is_utf8(name: bytes) -> bool:
    try:
        name.decode("utf-8")
        return True
    except UnicodeDecodeError:
        return False


# What a stray h5py or decoding exception becomes at the reader's boundary (mdreg.Error is itself a
# RuntimeError, and passes through unchanged).
_STRAY = (KeyError, RuntimeError, UnicodeError, AttributeError, ValueError, TypeError, OSError)


def _reading(method: Callable) -> Callable:
    """Public reader methods raise mdreg.Error, naming the file and what was being read."""

    @functools.wraps(method)
    def guarded(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except Error:
            raise
        except _STRAY as e:
            what = method.__name__ + (f"({', '.join(_shown(str(a)) for a in args)})" if args else "")
            raise Error(f"catalogue {self.path}: {what}: {type(e).__name__}: {_shown(str(e))}") from None

    return guarded


def _moving_scene_rule(kind: str, sample: h5py.Group) -> str:
    """Writers before the pair kinds gave a moving scene's rotated B kind "rotation": on a scene
    that is not static it reads as "pair_rotation" (as the C++ reader; SCHEMA.md "Sample kinds")."""
    if kind != "rotation":
        return kind
    return "rotation" if int(sample.parent.parent.attrs["static"]) != 0 else "pair_rotation"


def _plain(name: str) -> bool:
    return bool(_PLAIN.fullmatch(name)) and name not in (".", "..")


def _part_name(file: str) -> Optional[tuple]:
    """(stem, generation) of a part file name ``<stem>.<generation>.h5``, else None (as C++ ParsePartName)."""
    m = _PART_NAME.fullmatch(file)
    if not m or not _plain(m.group(1)):
        return None
    return m.group(1), int(m.group(2))


_SUMMARY_FIELDS = {
    "part",
    "width",
    "height",
    "intrinsics",
    "b_origin",
    "gt",
    "static",
    "meta",
    "frames",
    "T_b_from_a",
    "samples",
}
_SUMMARY_SAMPLE_FIELDS = {"name", "kind", "gt", "rotation_deg", "reference_angle_deg", "overlap"}


def _catalogue_order(info: "SampleInfo"):
    rank = {"rotation": 0, "pair_rotation": 0, "view": 1}.get(info.kind, 2)
    return (rank, info.rotation_deg if rank == 0 else 0.0, info.name)


class Catalogue:
    """Read-only typed access to a catalogue file, with h5py alone.

    The structure (attributes, datasets, shapes and dtypes of every scene and sample, every link,
    every dataset's storage, every string's length) is checked when the file is opened, so a
    damaged, foreign or hostile file fails at once with a clear message; pixel data is read only
    when a frame or sample is loaded.
    """

    def __init__(self, path: "os.PathLike[str] | str"):
        self.path = os.fspath(path)
        self._raw: Optional[_hdf5.CappedFile] = None
        # Version 3: which file is being checked, its role, the parts directory, the parts checked
        # and the part files open (at most _OPEN_PARTS, least recently used closed first).
        self._role = "whole"  # "whole" | "index" | "scene" | "frames"
        self._version = 0
        self._where: Optional[str] = None
        # The parts directory is <catalogue_id>.parts beside the index (links resolved), named
        # when the index's validated catalogue_id is known (_check).
        self._index_dir = os.path.dirname(os.path.realpath(self.path))
        self._parts_name = ""
        self._parts_dir = ""
        self._checked: set = set()
        self._frame_sizes: Dict[str, tuple] = {}  # "<frames part>/<key>" checked: (width, height)
        self._open: "collections.OrderedDict[str, h5py.File]" = collections.OrderedDict()
        if not os.path.exists(self.path):
            raise Error(f"catalogue {self.path}: no such file")
        _hdf5.disable_plugins()
        # Checked through a file whose reads can be capped (strings are measured before they are
        # read), then read through an ordinary handle on the same file.
        try:
            raw = _hdf5.CappedFile(self.path)
        except OSError as e:
            raise Error(f"catalogue {self.path}: cannot be opened ({e})") from None
        with raw:
            try:
                self._file = h5py.File(raw, "r")
            except OSError as e:
                raise Error(f"catalogue {self.path}: not a readable HDF5 file ({e})") from None
            self._raw = raw
            try:
                self._guarded_check()
            finally:
                self._file.close()
                self._raw = None
                self._role = "index" if self._version >= PARTS_VERSION else "whole"
            try:
                self._file = h5py.File(self.path, "r")
            except OSError as e:
                raise Error(f"catalogue {self.path}: not a readable HDF5 file ({e})") from None
            if not self._same_file(raw):
                self._file.close()
                raise Error(f"catalogue {self.path}: was replaced while it was being opened; open it again")

    def _same_file(self, raw: _hdf5.CappedFile) -> bool:
        try:
            a, b = os.fstat(raw.fileno()), os.fstat(self._file.id.get_vfd_handle())
        except (OSError, TypeError, ValueError, AttributeError):
            return True  # a driver without a descriptor: nothing to compare
        return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)

    @_reading
    def _guarded_check(self) -> None:
        self._check()

    # -- validation ---------------------------------------------------------------------------
    # Driven by the schema table (catalogue_schema.json = dataset/schema/catalogue.json), the
    # same table the C++ reader compiles in, so both accept and refuse the same files. Only links,
    # types, shapes and storage are looked at, and strings are measured before they are read:
    # nothing is read or allocated before it is known to fit.
    def _fail(self, what: str) -> None:
        raise Error(f"catalogue {self._where or self.path}: {what}")

    def _limit(self, name: str) -> int:
        table = schema_table()
        return table["max_json_bytes"] if name in table["json_strings"] else table["max_string_bytes"]

    def _capped(self, read: Callable[[], Any], where: str, limit: int) -> Any:
        """read(), with single file reads capped while the file is being checked."""
        raw = self._raw
        if raw is None:
            return read()
        raw.cap, raw.refused = limit + _hdf5.HEAP_SLACK, 0
        try:
            return read()
        except Exception:  # h5py re-raises the file's OSError; whatever it raises, the cap says why
            if raw.refused:
                self._fail(
                    f"{where} is a string of more than {limit} bytes; "
                    f"expected at most {limit} bytes (dataset/SCHEMA.md)"
                )
            raise
        finally:
            raw.cap = None

    def _string(self, holder, name: Optional[str], where: str, limit: int, utf8: bool = False) -> str:
        """The text of a string attribute ``name`` of group ``holder`` (or of the string dataset
        ``holder`` when name is None), refused when longer than ``limit`` bytes (measured before it
        is read) or, fixed-length, holding a NUL byte inside (C reads "exact" of "exact\\0junk");
        with ``utf8``, also when it is not UTF-8 text."""
        hid = h5py.h5a.open(holder.id, _b(name)) if name is not None else holder.id
        tid, space = hid.get_type(), hid.get_space()
        count = max(space.get_simple_extent_npoints(), 0)
        if tid.get_class() != h5py.h5t.STRING:
            return ""
        fixed = not tid.is_variable_str()
        too_long = f"expected at most {limit} bytes (dataset/SCHEMA.md)"
        if fixed and tid.get_size() * count > limit:
            self._fail(f"{where} is a string of {tid.get_size() * count} bytes; {too_long}")
        value = self._capped(lambda: holder.attrs[name] if name is not None else holder[()], where, limit)
        items = list(np.ravel(value)) if isinstance(value, np.ndarray) else [value]
        total = 0
        for v in items:
            raw = v if isinstance(v, bytes) else _b(str(v))
            if fixed and b"\0" in raw:
                self._fail(f"{where} holds a NUL byte inside the string; expected a string without NUL bytes")
            if utf8 and not _is_utf8(raw):
                self._fail(f"{where}: is not UTF-8 text; expected UTF-8 text (dataset/SCHEMA.md)")
            total += len(raw)
        if not fixed and total > limit:
            self._fail(f"{where} is a string of {total} bytes; {too_long}")
        return _text(items[0]) if len(items) == 1 else ""

    def _check(self) -> None:
        table = schema_table()
        root = self._file
        if "schema" not in root.attrs:
            self._fail("no root attribute 'schema': not an mdreg catalogue")
        tid, _ = _attr_type(root, "schema")
        if tid.get_class() == h5py.h5t.STRING:
            schema = self._string(root, "schema", "/ attribute 'schema'", table["max_string_bytes"])
        else:
            schema = repr(root.attrs["schema"])
        if schema != table["schema"]:
            self._fail(f"schema is '{_shown(schema)}', expected '{table['schema']}'")
        if "schema_version" not in root.attrs:
            self._fail("no root attribute 'schema_version'")
        self._check_attrs(root, table["root"])  # schema_version a scalar integer, as in C++
        version = int(root.attrs["schema_version"])
        if version not in table["read_versions"]:
            self._fail(
                f"schema_version {version!r} is not supported by this reader "
                f"(it reads versions {', '.join(map(str, table['read_versions']))})"
            )
        self._version = version
        if version >= PARTS_VERSION:
            self._role = "index"
            where = "/ attribute 'catalogue_id'"
            cid = self._string(root, "catalogue_id", where, table["max_string_bytes"], utf8=True)
            if not _parts_id(cid):
                self._fail(
                    f"{where}: is '{_shown(cid)}'; expected 1 to {MAX_CATALOGUE_ID_CHARS} lowercase hex digits, "
                    "which name the parts directory (dataset/SCHEMA.md)"
                )
            self._parts_name = parts_dir_name(cid)
            self._parts_dir = os.path.join(self._index_dir, self._parts_name)
            if os.environ.get("HDF5_EXT_PREFIX"):
                self._fail(
                    "HDF5_EXT_PREFIX is set, and HDF5 would look for the catalogue's parts there first; "
                    "expected it unset to read a schema version 3 catalogue (dataset/SCHEMA.md)"
                )
        self._check_root_attributes()
        self._check_self_contained()
        for g in table["root"]["groups"]:
            self._need_group(root, g)
        for g in table["root"].get("optional_groups", []):
            if g in root:
                self._need_group(root, g)
        if self._role == "index":
            # Every scene and frame is a part, named by the rule (checked above), checked when read.
            for group in ("scenes", "frames"):
                for name in root[group].keys() if group in root else ():
                    if not isinstance(root[group].get(name, getlink=True), h5py.ExternalLink):
                        part = "frames" if group == "frames" else name
                        obj = f"/{name}" if group == "frames" else "/"
                        self._fail(
                            f"/{group}/{_shown(name)}: is not an external link; expected an external link to "
                            f"{self._parts_name}/{part}.<generation>.h5 : {obj} (dataset/SCHEMA.md)"
                        )
            self._check_summaries(table)
            return
        self._check_frames(table)
        for name, scene in self._file["scenes"].items():
            if not isinstance(scene, h5py.Group):
                self._fail(f"{_shown(scene.name)} is not a group; expected a scene group")
            self._check_scene(scene, table)

    def _check_summaries(self, table: dict) -> None:
        """A version-3 index's optional /summaries (SCHEMA.md "Scene summaries"), as the C++ reader
        checks it: each child a scalar string dataset named as a scene, of at most max_json_bytes
        (mdreg-dataset info reads them; this reader reads the parts)."""
        root = self._file
        if "summaries" not in root:
            return
        form = "a scalar string dataset (JSON) named as a scene of /scenes (dataset/SCHEMA.md)"
        group = root.get("summaries")
        if not isinstance(group, h5py.Group):
            self._fail(f"/summaries: is not a group; expected {form}")
        for name in group.keys():
            where = f"/summaries/{_shown(name)}"
            if name not in root["scenes"]:
                self._fail(f"{where}: names no scene of /scenes; expected {form}")
            d = group.get(name)
            if not isinstance(d, h5py.Dataset):
                self._fail(f"{where}: is not a dataset; expected {form}")
            if d.id.get_type().get_class() != h5py.h5t.STRING:
                self._fail(f"{where}: has type {_type_name(d.id.get_type())}; expected {form}")
            if d.shape != ():
                self._fail(f"{where}: has shape {d.shape}; expected {form}")
            self._string(d, None, where, table["max_json_bytes"])

    def _check_root_attributes(self) -> None:
        """Every root attribute (``attributes`` returns them all): a number, or a string within the
        string limit, as the C++ reader checks."""
        limit = schema_table()["max_string_bytes"]
        root = self._file
        for i in range(h5py.h5a.get_num_attrs(root.id)):
            aid = h5py.h5a.open(root.id, index=i, index_type=h5py.h5.INDEX_NAME, order=h5py.h5.ITER_INC)
            where = f"/ attribute '{_shown(aid.name)}'"
            if not _is_utf8(aid.name):
                self._fail(f"{where}: has a name that is not UTF-8; expected names of UTF-8 text (dataset/SCHEMA.md)")
            tid = aid.get_type()
            c = tid.get_class()
            if c == h5py.h5t.STRING:
                self._string(root, aid.name.decode("utf-8"), where, limit, utf8=True)
                continue
            if c not in (h5py.h5t.INTEGER, h5py.h5t.FLOAT, h5py.h5t.ENUM):
                self._fail(f"{where}: has type {_type_name(tid)}; expected a number or a string (dataset/SCHEMA.md)")
            if aid.get_storage_size() > limit:
                self._fail(
                    f"{where}: holds {aid.get_storage_size()} bytes; expected at most {limit} bytes (dataset/SCHEMA.md)"
                )

    def _check_self_contained(self, under: bytes = b"") -> None:
        """Every link is a hard link with a UTF-8 name and every dataset keeps its data in this file,
        in built-in filters and chunks no smaller than the table's minimum: checked before any group or
        dataset is opened by name (the C++ reader's SelfContained, in the same order, but that the C++
        reader checks an index's summaries' storage with the summaries, after the links: a file with
        two faults may be refused for another of them first). ``under``: only the links below that
        child of the root."""
        own = "only groups and datasets of the catalogue file itself (hard links, dataset/SCHEMA.md)"
        root = h5py.h5g.open(self._file.id, b"/")
        links: List[tuple] = []
        start = h5py.h5g.open(root, under) if under else root
        start.links.visit(
            lambda name, info: links.append((under + b"/" + name if under else name, info.type)),
            idx_type=h5py.h5.INDEX_NAME,
            order=h5py.h5.ITER_INC,
            info=True,
        )
        for name, kind in links:
            where = _shown(b"/" + name)
            if kind == h5py.h5l.TYPE_SOFT:
                self._fail(f"{where}: is a soft link to '{_shown(root.links.get_val(name))}'; expected {own}")
            if kind == h5py.h5l.TYPE_EXTERNAL:
                file, obj = root.links.get_val(name)
                if self._part_link(name, file, obj):
                    continue  # checked against the naming rule; never walked into
                self._fail(f"{where}: is an external link to '{_shown(file + b':' + obj)}'; expected {own}")
            if kind != h5py.h5l.TYPE_HARD:
                self._fail(f"{where}: is a user-defined link (type {kind}); expected {own}")
            if not _is_utf8(name):
                self._fail(f"{where}: has a name that is not UTF-8; expected names of UTF-8 text (dataset/SCHEMA.md)")
            if h5py.h5o.get_info(root, name).type == h5py.h5o.TYPE_DATASET:
                self._check_storage(h5py.h5d.open(root, name), where)

    # -- version 3: the index's links and the parts (SCHEMA.md "What readers check") -----------
    def _index_link(self, frames: bool, name: str, file: bytes, obj: bytes) -> str:
        """The part an index link /scenes/<name> (/frames/<name>) names, checked against the rule."""
        where = f"/{'frames' if frames else 'scenes'}/{_shown(name)}"
        stem = "frames" if frames else name
        want_obj = f"/{name}" if frames else "/"
        form = (
            f"an external link to {self._parts_name}/{_shown(stem)}.<generation>.h5 : {_shown(want_obj)} "
            "(a part beside the index, dataset/SCHEMA.md)"
        )
        text = file.decode("utf-8", "surrogateescape")
        prefix = self._parts_name + "/"
        parsed = _part_name(text[len(prefix) :]) if text.startswith(prefix) else None
        if parsed is None or parsed[0] != stem:
            self._fail(f"{where}: is an external link to the file '{_shown(file)}'; expected {form}")
        if obj.decode("utf-8", "surrogateescape") != want_obj:
            self._fail(f"{where}: is an external link to the object '{_shown(obj)}'; expected {form}")
        return text[len(prefix) :]

    def _part_file(self, where: str, part: str) -> str:
        """The path of a part, which must be a regular file (not a link) in a real parts directory."""
        path = os.path.join(self._parts_dir, part)
        problem = None
        try:
            if not stat.S_ISDIR(os.lstat(self._parts_dir).st_mode):
                problem = f"lies in {self._parts_dir}, which is not a directory"
            elif not stat.S_ISREG(os.lstat(path).st_mode):
                problem = "is not a regular file"
        except OSError:
            problem = "does not exist"
        if problem:
            self._fail(
                f"{where}: names the part {_shown(path)}, which {problem}; expected a part file in "
                f"{self._parts_name} beside the index (dataset/SCHEMA.md)"
            )
        return path

    def _part_link(self, name: bytes, file: bytes, obj: bytes) -> bool:
        """Whether an external link is one the checked file's role allows (checked, its part too)."""
        n = name.decode("utf-8", "surrogateescape")
        if self._role == "index":
            group, _, rest = n.partition("/")
            if group not in ("scenes", "frames") or not rest or "/" in rest:
                return False
            self._index_link(group == "frames", rest, file, obj)
            return True
        if self._role != "scene":
            return False
        dataset = ""
        if n in ("A", "B"):
            pass
        elif n.startswith("samples/") and n.count("/") == 2 and n.endswith(("/rgb", "/xyz")):
            dataset = n[-3:]
        else:
            return False
        where = f"/{_shown(n)}"
        form = (
            f"an external link to frames.<generation>.h5 : /<key>{'/' + dataset if dataset else ''}, "
            f"a frames part in {self._parts_name} (dataset/SCHEMA.md)"
        )
        ftext, otext = file.decode("utf-8", "surrogateescape"), obj.decode("utf-8", "surrogateescape")
        parsed = _part_name(ftext)
        if parsed is None or parsed[0] != "frames":
            self._fail(f"{where}: is an external link to the file '{_shown(file)}'; expected {form}")
        key = otext[: -len(dataset) - 1] if dataset and otext.endswith("/" + dataset) else (None if dataset else otext)
        if key is None or not key.startswith("/") or not _plain(key[1:]):
            self._fail(f"{where}: is an external link to the object '{_shown(obj)}'; expected {form}")
        self._part_file(where, ftext)
        self._validated_part(ftext, frames=True, key=key[1:])
        return True

    def _frame_link(self, group: h5py.Group, name: str, h: int, w: int) -> bool:
        """A scene part's dataset reached through an external link to a frames part (checked by
        _part_link): its frame must be there with the scene's size. Not followed here (the part was
        opened through a file object, whose directory HDF5 does not know)."""
        first = name.split("/")[0]
        link = group.get(first, getlink=True)
        if not isinstance(link, h5py.ExternalLink):
            return False
        key = link.path.split("/")[1]
        where = f"{_shown(group.name.rstrip('/'))}/{_shown(first)}"
        size = self._frame_sizes.get(f"{link.filename}/{key}")  # _part_link checked it: not opened again
        if size is not None:
            if size != (w, h):
                self._fail(f"{where}: names a {size[0]} x {size[1]} frame; expected the scene's {w} x {h}")
            return True
        with h5py.File(os.path.join(self._parts_dir, link.filename), "r") as f:
            frame = f.get(key)
            if not isinstance(frame, h5py.Group):
                self._fail(
                    f"{where}: names the frame /{_shown(key)} of {_shown(link.filename)}, which it does not hold"
                )
            size = (int(frame.attrs["width"]), int(frame.attrs["height"]))
        if size != (w, h):
            self._fail(f"{where}: names a {size[0]} x {size[1]} frame; expected the scene's {w} x {h}")
        return True

    def _validated_part(self, part: str, frames: bool, key: str = "") -> None:
        """Checks a part (a scene, or frames) once: the checks of a catalogue, on its root. A frames
        part (thousands of frames) is checked one frame at a time: ``key``, the one a scene links
        (never empty: _part_link checked it is a plain name)."""
        checked = f"{part}/{key}" if frames else part
        if checked in self._checked:
            return
        path = os.path.join(self._parts_dir, part)
        saved = (self._file, self._raw, self._role, self._where)
        try:
            raw = _hdf5.CappedFile(path)
        except OSError as e:
            self._fail(f"part {_shown(path)} cannot be opened ({e})")
        with raw:
            try:
                f = h5py.File(raw, "r")
            except OSError as e:
                self._fail(f"part {_shown(path)} is not a readable HDF5 file ({e})")
            self._file, self._raw, self._role, self._where = f, raw, "frames" if frames else "scene", path
            try:
                table = schema_table()
                self._check_root_attributes()
                if frames:  # _part_link names the frame: only it is checked
                    link = f.get(key, getlink=True)
                    if not isinstance(link, h5py.HardLink) or not isinstance(f.get(key), h5py.Group):
                        self._fail(f"/{_shown(key)}: is not a frame group of this file; expected a frame group")
                    self._check_self_contained(_b(key))
                    self._frame_sizes[checked] = self._check_frame(f[key], table)
                    return
                self._check_self_contained()
                self._check_scene(f, table)
            finally:
                f.close()
                self._file, self._raw, self._role, self._where = saved
                if not sys.exc_info()[0]:
                    self._checked.add(checked)

    def _part(self, name: str) -> h5py.Group:
        """The root group (the scene) of the part the index's /scenes/<name> names: the link checked,
        the part checked on first use, then opened by its path."""
        link = self._file["scenes"].get(name, getlink=True)
        if not isinstance(link, h5py.ExternalLink):
            self._fail(f"/scenes/{_shown(name)}: is not an external link; expected a link to a part")
        part = self._index_link(False, name, _b(link.filename), _b(link.path))
        self._part_file(f"/scenes/{_shown(name)}", part)
        f = self._open.pop(part, None)
        if f is None:
            self._validated_part(part, frames=False)
            f = h5py.File(os.path.join(self._parts_dir, part), "r")
        self._open[part] = f
        while len(self._open) > _OPEN_PARTS:
            self._open.popitem(last=False)[1].close()
        return f["/"]

    def _check_storage(self, d, where: str) -> None:
        table = schema_table()
        own = "data stored in the catalogue file itself (dataset/SCHEMA.md)"
        dcpl = d.get_create_plist()
        layout = dcpl.get_layout()
        if layout == h5py.h5d.VIRTUAL:
            self._fail(f"{where}: is a virtual dataset (its data is read from other files); expected {own}")
        if dcpl.get_external_count() > 0:
            self._fail(
                f"{where}: stores its data in the external file '{_shown(dcpl.get_external(0)[0])}'; expected {own}"
            )
        allowed = ", ".join(f"{name} ({i})" for i, name in table["filters"].items())
        for i in range(dcpl.get_nfilters()):
            code, _, _, name = dcpl.get_filter(i)
            if str(code) not in table["filters"]:
                self._fail(
                    f"{where}: uses HDF5 filter {code} ('{_shown(name)}'); expected only the built-in filters "
                    f"{allowed} (dataset/SCHEMA.md)"
                )
        if layout != h5py.h5d.CHUNKED:
            return
        chunk = dcpl.get_chunk()
        element = d.get_type().get_size()
        chunk_bytes = element * int(np.prod(chunk, dtype=np.float64))
        data_bytes = element * max(d.get_space().get_simple_extent_npoints(), 0)
        minimum = table["min_chunk_bytes"]
        if chunk_bytes < min(minimum, data_bytes):
            self._fail(
                f"{where}: is stored in chunks of {chunk_bytes} bytes {tuple(chunk)}; expected chunks of at least "
                f"{minimum} bytes, or one chunk for the whole dataset (dataset/SCHEMA.md)"
            )

    def _check_attrs(self, group: h5py.Group, spec: Dict[str, Any]) -> Dict[str, int]:
        values = {}
        for a, want in spec.get("attrs", {}).items():
            where = f"{_shown(group.name)} attribute '{a}'"
            if a not in group.attrs:
                self._fail(f"{_shown(group.name)} has no attribute '{a}'")
            tid, shape = _attr_type(group, a)
            if not _type_matches(tid, want):
                self._fail(f"{where} has type {_type_name(tid)}, expected a scalar {want}")
            if shape != ():
                self._fail(f"{where} has shape {shape}, expected a scalar {want}")
            if want == "int":
                values[a] = int(group.attrs[a])
            elif want == "string":
                v = self._string(group, a, where, self._limit(a))
                if a in spec.get("choices", {}) and v not in spec["choices"][a]:
                    self._fail(f"{where} is '{_shown(v)}', expected {' or '.join(spec['choices'][a])}")
        return values

    def _need_group(self, group: h5py.Group, name: str) -> None:
        where = f"{_shown(group.name.rstrip('/'))}/{name}"
        if name not in group:
            self._fail(f"missing group {where}")
        if not isinstance(group[name], h5py.Group):
            self._fail(f"{where} is not a group")

    def _need(self, group: h5py.Group, name: str, dtype: str, shape: tuple) -> None:
        where = f"{_shown(group.name)}/{name}"
        if name not in group:
            self._fail(f"missing dataset {where}")
        ds = group[name]
        if not isinstance(ds, h5py.Dataset):
            self._fail(f"{where} is not a dataset")
        tid = ds.id.get_type()
        if not _type_matches(tid, dtype):
            self._fail(f"{where} has dtype {_type_name(tid)}, expected {dtype}")
        if ds.shape != shape:
            self._fail(f"{where} has shape {ds.shape}, expected {shape}")
        if dtype == "string":
            self._string(ds, None, where, self._limit(name))

    def _check_datasets(self, group: h5py.Group, spec: Dict[str, Any], h: int, w: int) -> None:
        for name, want in spec.get("datasets", {}).items():
            if self._role == "scene" and self._frame_link(group, name, h, w):
                continue
            shape = tuple(h if d == "H" else w if d == "W" else int(d) for d in want["shape"])
            self._need(group, name, want["dtype"], shape)

    def _check_size(self, group: h5py.Group, w: int, h: int, table: Dict[str, Any]) -> None:
        if not (1 <= w <= table["max_width"] and 1 <= h <= table["max_height"]):
            self._fail(
                f"{_shown(group.name)} claims a {w} x {h} frame, expected width 1..{table['max_width']} "
                f"and height 1..{table['max_height']} (SCHEMA.md)"
            )

    def _check_frames(self, table: Dict[str, Any]) -> None:
        """The stored frames of recorded sequences (/frames/<key>, SCHEMA.md "Frames"), if any."""
        if "frames" not in self._file:
            return
        for frame in self._file["frames"].values():
            if not isinstance(frame, h5py.Group):
                self._fail(f"{_shown(frame.name)} is not a group; expected a frame group")
            self._check_frame(frame, table)

    def _check_frame(self, frame: h5py.Group, table: Dict[str, Any]) -> tuple:
        """One frame group of the table's ``frame``; its (width, height)."""
        v = self._check_attrs(frame, table["frame"])
        self._check_size(frame, v["width"], v["height"], table)
        self._check_datasets(frame, table["frame"], v["height"], v["width"])
        return int(v["width"]), int(v["height"])

    def _check_scene(self, scene: h5py.Group, table: Dict[str, Any]) -> None:
        spec = table["scene"]
        v = self._check_attrs(scene, spec)
        w, h = v["width"], v["height"]
        self._check_size(scene, w, h, table)
        self._check_datasets(scene, spec, h, w)
        for g in spec["groups"]:
            self._need_group(scene, g)
        for sname, s in scene["samples"].items():
            if not isinstance(s, h5py.Group):
                self._fail(f"{_shown(s.name)} is not a group; expected a sample group")
            self._check_attrs(s, table["sample"])
            self._check_datasets(s, table["sample"], h, w)
            kind = self._kind(s)
            self._check_attrs(s, table["sample"]["kind"]["kinds"][kind])
            if kind == "view":
                overlap = float(s.attrs["overlap"])
                if not 0.0 <= overlap <= 1.0:
                    self._fail(f"{_shown(s.name)} attribute overlap {overlap!r} is not in [0, 1]")

    def _kind(self, s: h5py.Group) -> str:
        """The sample's kind (the table's sample.kind): required from its version on, else the default."""
        spec = schema_table()["sample"]["kind"]
        attr = spec["attr"]
        if attr not in s.attrs:
            if self._version < spec["required_from_version"]:
                return _moving_scene_rule(spec["default"], s)
            self._fail(f"{_shown(s.name)} has no attribute '{attr}' (schema version {self._version})")
        tid, shape = _attr_type(s, attr)
        if not _type_matches(tid, "string") or shape != ():
            self._fail(f"{_shown(s.name)} attribute '{attr}' has type {_type_name(tid)}, expected a scalar string")
        where = f"{_shown(s.name)} attribute '{attr}'"
        kind = self._string(s, attr, where, schema_table()["max_string_bytes"])
        if kind not in spec["kinds"]:
            self._fail(
                f"{_shown(s.name)} attribute '{attr}' is '{_shown(kind)}', expected {' or '.join(spec['kinds'])}"
            )
        return _moving_scene_rule(kind, s)

    def _json(self, text: str, where: str) -> Any:
        """A JSON field (meta_json, view_json) as the C++ reader takes it: UTF-8, JSON, nested at most
        max_json_depth levels."""
        try:
            text.encode("utf-8")
        except UnicodeEncodeError:
            self._fail(f"{where} is not JSON (not UTF-8 text)")
        deep = object()

        # What Python's json takes and JSON (and nlohmann, the C++ reader) does not: NaN, Infinity,
        # numbers beyond a double, lone surrogate escapes. An integer is nlohmann's when it fits 64
        # bits (signed or not); beyond, nlohmann holds it as a double.
        def constant(name):
            raise ValueError(f"{name} is not a JSON value")

        def finite(s):
            v = float(s)
            if not math.isfinite(v):
                raise ValueError(f"number overflow parsing '{s[:32]}'")
            return v

        def integer(s):
            v = int(s)
            return v if -(2**63) <= v < 2**64 else finite(s)

        try:
            value = json.loads(text, parse_constant=constant, parse_float=finite, parse_int=integer)
            _refuse_lone_surrogates(value)
        except ValueError as e:  # json.JSONDecodeError is one
            self._fail(f"{where} is not JSON ({e})")
        except RecursionError:
            value = deep
        max_depth = schema_table()["max_json_depth"]
        if value is deep or _json_depth(value) > max_depth:  # as the C++ reader: it refuses the same
            self._fail(
                f"{where}: JSON nested deeper than {max_depth} levels; expected "
                "provenance (dataset/SCHEMA.md meta_json)"
            )
        return value

    # -- access -------------------------------------------------------------------------------
    @property
    @_reading
    def attributes(self) -> Dict[str, Any]:
        """Root attributes (schema, schema_version, catalogue_id, created_utc, tool_version, ...)."""
        out = {}
        for k, v in self._file.attrs.items():
            out[k] = (
                int(v)
                if np.issubdtype(np.asarray(v).dtype, np.integer)
                else (_text(v) if isinstance(v, (bytes, str, np.ndarray)) and np.asarray(v).shape == () else v)
            )
        return out

    @property
    @_reading
    def catalogue_id(self) -> str:
        return _text(self._file.attrs["catalogue_id"])

    @property
    @_reading
    def schema_version(self) -> int:
        return int(self._file.attrs["schema_version"])

    @_reading
    def scenes(self) -> List[str]:
        """Scene names, sorted (HDF5 group order)."""
        return list(self._file["scenes"].keys())

    @_reading
    def has_scene(self, name: str) -> bool:
        return self._file["scenes"].get(name, getlink=True) is not None  # a link is not followed

    def _scene_group(self, name: str) -> h5py.Group:
        if self._file["scenes"].get(name, getlink=True) is None:
            self._fail(f"no scene '{_shown(name)}' (scenes: {', '.join(map(_shown, self.scenes())) or 'none'})")
        if self._role == "index":
            return self._part(name)
        return self._file["scenes"][name]

    def _read(self, group: h5py.Group, name: str) -> np.ndarray:
        """A dataset's values; a damaged chunk (h5py's OSError) becomes an mdreg.Error naming it."""
        try:
            return group[name][()]
        except OSError as e:
            self._fail(f"{_shown(group.name)}/{name} cannot be read ({e}); the file is damaged")

    def _frame(self, group: h5py.Group, intrinsics: Intrinsics) -> Frame:
        return Frame(xyz=self._read(group, "xyz"), rgb=self._read(group, "rgb"), intrinsics=intrinsics)

    @_reading
    def scene(self, name: str, with_frames: bool = False) -> Scene:
        """A scene's record; ``with_frames`` also reads the A and B frames."""
        g = self._scene_group(name)
        fx, fy, cx, cy = (float(v) for v in g["intrinsics"][()])
        k = Intrinsics(fx, fy, cx, cy)
        meta = self._json(_text(g["meta_json"][()]), f"{_shown(g.name)}/meta_json")
        scene = Scene(
            name=name,
            b_origin=_text(g.attrs["b_origin"]),
            gt=_text(g.attrs["gt"]),
            is_static=bool(int(g.attrs["static"])),
            width=int(g.attrs["width"]),
            height=int(g.attrs["height"]),
            intrinsics=k,
            T_b_from_a=g["T_b_from_a"][()],
            meta=meta,
        )
        if with_frames:
            scene.a = self._frame(g["A"], k)
            scene.b = self._frame(g["B"], k)
        return scene

    @_reading
    def load_scene(self, name: str) -> Scene:
        """The scene with its A and B frames (as the C++ Catalogue::LoadScene)."""
        return self.scene(name, with_frames=True)

    @_reading
    def samples(self, scene: Optional[str] = None) -> List[SampleInfo]:
        """Samples of one scene, or of every scene, in catalogue order (as the C++ reader: per scene the
        rotation samples by angle, then view samples by name, then the pair sample)."""
        names = [scene] if scene else self.scenes()
        out = []
        for n in names:
            summarized = self._summary_samples(n)
            if summarized is not None:
                out.extend(sorted(summarized, key=_catalogue_order))
                continue
            here = []
            for sname, s in self._scene_group(n)["samples"].items():
                here.append(
                    SampleInfo(
                        scene=n,
                        name=sname,
                        rotation_deg=float(s.attrs["rotation_deg"]),
                        reference_angle_deg=float(s.attrs["reference_angle_deg"]),
                        gt=_text(s.attrs["gt"]),
                        kind=self._kind(s),
                        overlap=float(s.attrs.get("overlap", np.nan)),
                    )
                )
            out.extend(sorted(here, key=_catalogue_order))
        return out

    def _check_summary_scene(self, j: dict, where: str, form: str, table: dict) -> None:
        """The scene fields of a summary, as the C++ reader checks them (ParseSummary)."""

        def number(v):
            return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))

        for field, hi in (("width", table["max_width"]), ("height", table["max_height"])):
            v = j[field]
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= hi:
                self._fail(f"{where}: {field}: expected an integer in 1..{hi} {form}")
        if not isinstance(j["intrinsics"], list) or len(j["intrinsics"]) != 4 or not all(map(number, j["intrinsics"])):
            self._fail(f"{where}: intrinsics: expected [fx, fy, cx, cy] {form}")
        if j["b_origin"] not in table["scene"]["choices"]["b_origin"]:
            self._fail(f"{where}: b_origin: expected {' | '.join(table['scene']['choices']['b_origin'])} {form}")
        if j["gt"] not in table["scene"]["choices"]["gt"]:
            self._fail(f"{where}: gt: expected {' | '.join(table['scene']['choices']['gt'])} {form}")
        if not isinstance(j["static"], bool):
            self._fail(f"{where}: static: expected true or false {form}")
        listed = table["summary_meta"]  # of the scene's meta, what `info` lists, of these types

        def listed_type(v, kind):  # number: a JSON number or null (NaN as JSON writes it)
            if isinstance(v, bool):
                return False
            integer = isinstance(v, int) and -(2**63) <= v < 2**64  # as nlohmann holds integers
            return {"number": v is None or isinstance(v, (int, float)), "integer": integer}.get(
                kind, kind == "string" and isinstance(v, str)
            )

        meta = j["meta"]
        if not isinstance(meta, dict) or not all(
            k in listed
            and isinstance(v, dict)
            and all(f in listed[k] and listed_type(x, listed[k][f]) for f, x in v.items())
            for k, v in meta.items()
        ):
            shown = json.dumps(listed, separators=(",", ":"), sort_keys=True)  # as nlohmann dumps it
            self._fail(
                f"{where}: meta: expected an object of the scene's meta fields {shown}"
                f" only, of those types (a summary of an earlier mdreg holds the whole meta:"
                f" `mdreg-dataset upgrade` writes it again)"
                f" {form}"
            )
        if not isinstance(j["T_b_from_a"], list) or len(j["T_b_from_a"]) != 16 or not all(map(number, j["T_b_from_a"])):
            self._fail(f"{where}: T_b_from_a: expected 16 numbers, row-major {form}")

    def _summary_samples(self, name: str) -> Optional[List[SampleInfo]]:
        """Version 3: a scene's samples from its summary in the index (SCHEMA.md "Scene summaries"),
        checked as the C++ reader checks it, so that listing samples opens no part; None when the
        index has none for the scene or it summarizes another part than the one linked."""
        if self._role != "index" or "summaries" not in self._file:
            return None
        d = self._file["summaries"].get(name)
        if not isinstance(d, h5py.Dataset):
            return None
        table = schema_table()
        where = f"/summaries/{_shown(name)}"
        j = self._json(self._string(d, None, where, table["max_json_bytes"]), where)
        form = '(dataset/SCHEMA.md "Scene summaries")'
        if not isinstance(j, dict) or set(j) != _SUMMARY_FIELDS:
            self._fail(
                f"{where}: has the fields {sorted(j) if isinstance(j, dict) else type(j).__name__}; "
                f"expected exactly {sorted(_SUMMARY_FIELDS)} {form}"
            )
        link = self._file["scenes"].get(name, getlink=True)
        if not isinstance(j["part"], str) or not isinstance(link, h5py.ExternalLink):
            self._fail(f"{where}: part: expected a string {form}")
        self._check_summary_scene(j, where, form, table)
        if not isinstance(j["samples"], list):
            self._fail(f"{where}: samples: expected an array {form}")
        kinds, gts = table["sample"]["kind"]["kinds"], table["sample"]["choices"]["gt"]
        out = []
        for e in j["samples"]:
            if not isinstance(e, dict) or set(e) != _SUMMARY_SAMPLE_FIELDS:
                self._fail(f"{where}: samples: expected objects of {sorted(_SUMMARY_SAMPLE_FIELDS)} {form}")
            if not isinstance(e["name"], str) or not e["name"] or "/" in e["name"] or e["name"].startswith("."):
                self._fail(f"{where}: samples name: expected a sample name (no '/', not starting with '.') {form}")
            if e["kind"] not in kinds or e["gt"] not in gts:
                self._fail(f"{where}: samples kind or gt: expected {' | '.join(kinds)}; {' | '.join(gts)} {form}")
            nums = []
            for f in ("rotation_deg", "reference_angle_deg", "overlap"):
                v = e[f]
                if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                    self._fail(f"{where}: samples {f}: expected a number or null {form}")
                nums.append(float("nan") if v is None else float(v))
            out.append(SampleInfo(name, e["name"], nums[0], nums[1], e["gt"], e["kind"], nums[2]))
        frames, most = j["frames"], 2 + len(j["samples"])  # after the samples, as the C++ reader
        if not isinstance(frames, int) or isinstance(frames, bool) or not 0 <= frames <= most:
            self._fail(f"{where}: frames: expected an integer in 0..{most} {form}")
        if j["part"] != os.path.basename(link.filename):
            return None  # another part's summary: the part is read instead
        return out

    @_reading
    def sample_ids(self) -> List[str]:
        return [s.id for s in self.samples()]

    @_reading
    def load_sample(self, scene_or_id: str, name: Optional[str] = None) -> Sample:
        """Loads ``"scene/sample"`` (or ``scene, name``) with its pixels and ground truth."""
        if name is None:
            if "/" not in scene_or_id:
                self._fail(f"sample id '{_shown(scene_or_id)}' is not of the form scene/sample")
            scene_or_id, name = scene_or_id.split("/", 1)
        g = self._scene_group(scene_or_id)
        if name not in g["samples"]:
            self._fail(f"scene '{_shown(scene_or_id)}' has no sample '{_shown(name)}'")
        s = g["samples"][name]
        fx, fy, cx, cy = (float(v) for v in g["intrinsics"][()])
        sample = Sample(
            scene=scene_or_id,
            name=name,
            rotation_deg=float(s.attrs["rotation_deg"]),
            reference_angle_deg=float(s.attrs["reference_angle_deg"]),
            gt=_text(s.attrs["gt"]),
            frame=self._frame(s, Intrinsics(fx, fy, cx, cy)),
            image_mask=self._read(s, "image_mask"),
            H_sample_from_a=self._read(s, "H_sample_from_a"),
            T_sample_from_a=self._read(s, "T_sample_from_a"),
            kind=self._kind(s),
        )
        if sample.kind == "view":
            sample.overlap = float(s.attrs["overlap"])
            sample.pose = {a: float(s.attrs[a]) for a in POSE_ATTRS}
            sample.pivot_z_m = float(s.attrs["pivot_z_m"])
            sample.view_meta = self._json(_text(s.attrs["view_json"]), f"{_shown(s.name)} attribute 'view_json'")
        return sample

    def __iter__(self) -> Iterator[SampleInfo]:
        return iter(self.samples())

    @_reading
    def __len__(self) -> int:
        return sum(len(self._scene_group(n)["samples"]) for n in self.scenes())

    def close(self) -> None:
        while self._open:
            self._open.popitem()[1].close()
        self._file.close()

    def __enter__(self) -> "Catalogue":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Catalogue('{self.path}', {len(self.scenes())} scenes, {len(self)} samples)"
