"""Results of mdreg-eval and ``mdreg batch`` (schema: eval/RESULTS.md, version 1; metrics_version 1 or 2).

``Results(path)`` reads a results directory (``results.h5``, else ``results.csv``) or one of its files.
Writing is left to the C++ writer (``mdreg-eval``, and ``mdreg._core.write_results`` for batch), so
there is one writer of the format.
"""

from __future__ import annotations

import csv
import json
import os
from typing import Any, Dict, List, Mapping, Optional, Sequence

import h5py
import numpy as np

from . import _hdf5
from .errors import Error

SCHEMA = "mdreg.results"
SCHEMA_VERSION = 1
# The built-in measures' names, by id: the 2014 report's (0..10) plus MDv+ (11). Rows of other
# measures (descriptor plugins from id 100, outside methods scored by ``mdreg score`` from id 1000)
# carry their own names in the ``measure`` column.
MEASURES = ("SIFT", "SURF", "ORB", "BRISK", "FPFH", "SHOT352", "SHOT1344", "MD2dR", "MD3dR", "MD3dUR", "MDv", "MDv+")
MEASURES_2D = ("SIFT", "SURF", "ORB", "BRISK", "MD2dR")
MEASURES_3D = ("FPFH", "SHOT352", "SHOT1344", "MD3dR", "MD3dUR")
MEASURES_FUSED = ("MDv", "MDv+")

# results.csv columns and their types (str, int, float), in file order.
ROW_COLUMNS = (
    ("scene", str),
    ("sample", str),
    ("gt", str),
    ("rotation_deg", float),
    ("reference_angle_deg", float),
    ("measure_id", int),
    ("measure", str),
    ("computed_rotation_deg", float),
    ("error_deg", float),
    ("abs_error_deg", float),
    ("correspondences", int),
    ("inliers", int),
    ("inlier_rate", float),
    ("iterations", int),
    ("seconds", float),
    ("status", str),
    ("reason", str),
)
SUMMARY_COLUMNS = (
    ("gt", str),
    ("measure_id", int),
    ("measure", str),
    ("samples", int),
    ("failures", int),
    ("mean_abs_error_deg", float),
    ("median_abs_error_deg", float),
    ("p90_abs_error_deg", float),
    ("max_abs_error_deg", float),
    ("mean_inlier_rate", float),
    ("median_seconds", float),
)
# metrics_version 1's summary columns and their metrics_version 2 names (eval/METRICS.md "Renamed
# columns"): a version-1 summary gets the new names beside its own, so readers use the new ones.
V1_SUMMARY_RENAMES = {
    "mean_rre_deg": "mdreg.mean_rre_all_deg",
    "median_rre_deg": "mdreg.median_rre_all_deg",
    "max_rre_deg": "mdreg.max_rre_all_deg",
    "mean_rte_m": "mdreg.mean_rte_all_m",
    "rr_1deg_2cm": "mdreg.rr_1deg_2cm",
    "rr_15deg_30cm": "mdreg.rr_15deg_30cm",
    "rr_rmse_20cm": "mdreg.rr_exact_rmse_20cm",
    "maa_rot_10deg": "mdreg.rot_acc_10deg",
    "fmr": "mdreg.fmr_bestk",
    "mma_1px": "mdreg.mma_bestk_1px",
    "mma_3px": "mdreg.mma_bestk_3px",
    "mma_5px": "mdreg.mma_bestk_5px",
    "mma_10px": "mdreg.mma_bestk_10px",
}


def with_v2_names(summary: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """A summary of metrics_version 1 with its renamed columns also under their version-2 names."""
    for old, new in V1_SUMMARY_RENAMES.items():
        if old in summary and new not in summary:
            summary[new] = summary[old]
    return summary


# Extra per-row datasets of results.h5 (not in the CSV).
MATRIX_COLUMNS = (
    ("T_sample_from_a", (4, 4)),
    ("H_sample_from_a", (3, 3)),
    ("mma_mutual_px", (10,)),
    ("ir_mutual_tau1", (20,)),
    ("bestk_fraction_px", (4,)),
)
# The per-row curves among them: a row has none (all NaN) or a fraction in [0, 1] at every point.
CURVE_COLUMNS = ("mma_mutual_px", "ir_mutual_tau1", "bestk_fraction_px")


def _text(value: Any) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _column_array(values: Sequence[Any], kind: type) -> np.ndarray:
    if kind is str:
        return np.array([_text(v) for v in values], dtype=object)
    if kind is int:
        return np.array([int(v) for v in values], dtype=np.int64)
    return np.array([float("nan") if v is None or v == "" else float(v) for v in values], dtype=np.float64)


class Results:
    """Typed access to a results directory or file.

    Attributes: ``path`` (the file read), ``rows`` and ``summary`` (dicts of 1-D numpy columns),
    ``config`` (dict), ``catalogue_id``, ``catalogue_path``, ``tool_version``, ``created_utc``,
    ``measure_names`` ({id: name}, from the rows' ``measure`` column); from results.h5 also ``command_line``,
    ``T_sample_from_a`` (N, 4, 4), ``H_sample_from_a`` (N, 3, 3), ``mma_mutual_px`` (N, 10),
    ``ir_mutual_tau1`` (N, 20), ``bestk_fraction_px`` (N, 4) and ``details`` (list of dicts). ``catalogue`` (a path or a ``mdreg.Catalogue``) makes the reader
    refuse results computed from another catalogue.
    """

    def __init__(self, path: "os.PathLike[str] | str", catalogue: Any = None):
        path = os.fspath(path)
        if os.path.isdir(path):
            h5 = os.path.join(path, "results.h5")
            path = h5 if os.path.exists(h5) else os.path.join(path, "results.csv")
        self.path = path
        if not os.path.exists(path):
            raise Error(f"results {path}: no such file")
        self.config: Dict[str, Any] = {}
        self.catalogue_id: Optional[str] = None
        self.catalogue_path: Optional[str] = None
        self.tool_version: Optional[str] = None
        self.created_utc: Optional[str] = None
        self.command_line: Optional[str] = None
        self.details: List[Dict[str, Any]] = []
        self.T_sample_from_a: Optional[np.ndarray] = None
        self.H_sample_from_a: Optional[np.ndarray] = None
        self.mma_mutual_px: Optional[np.ndarray] = None  # hpatches: (N, 10), NaN where a row has none
        self.ir_mutual_tau1: Optional[np.ndarray] = None  # 3dmatch: (N, 20), NaN where a row has none
        self.bestk_fraction_px: Optional[np.ndarray] = None  # mdreg: (N, 4), NaN where a row has none
        if path.endswith(".csv"):
            self.rows = read_csv(path, ROW_COLUMNS)
            summary = os.path.join(os.path.dirname(path), "summary.csv")
            self.summary = with_v2_names(
                read_csv(summary, SUMMARY_COLUMNS) if os.path.exists(summary) else summary_of_rows(self)
            )
        else:
            self._read_h5(path)
        self._check_measure_names()
        if catalogue is not None:
            self.check_catalogue(catalogue)

    def _fail(self, what: str) -> None:
        raise Error(f"results {self.path}: {what}")

    def _json(self, text: str, where: str) -> Any:
        try:
            return json.loads(text or "{}")
        except json.JSONDecodeError as e:
            self._fail(f"{where} is not JSON ({e})")

    def _check_measure_names(self) -> None:
        """One name per measure id and one id per name, in the rows and in the summary."""
        for group, columns in (("rows", self.rows), ("summary", self.summary)):
            names: Dict[int, str] = {}
            ids: Dict[str, int] = {}
            for mid, name in zip(columns["measure_id"], columns["measure"]):
                mid = int(mid)
                if names.setdefault(mid, name) != name:
                    self._fail(f"{group}: measure id {mid} is named both '{names[mid]}' and '{name}'")
                if ids.setdefault(name, mid) != mid:
                    self._fail(f"{group}: measure '{name}' has both ids {ids[name]} and {mid}")

    def _read_h5(self, path: str) -> None:
        _hdf5.disable_plugins()  # a results file names filters by number too: no library is loaded for one
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            raise Error(f"results {path}: not a readable HDF5 file ({e})") from None
        with f:
            schema = _text(f.attrs.get("schema", ""))
            if schema != SCHEMA:
                self._fail(f"schema is '{schema}', expected '{SCHEMA}'")
            version = f.attrs.get("schema_version")
            if version is None or int(version) != SCHEMA_VERSION:
                self._fail(
                    f"schema_version {np.asarray(version).tolist()!r} is not supported (this reader reads {SCHEMA_VERSION})"
                )
            for key in ("catalogue_id",):
                if key not in f.attrs:
                    self._fail(f"no root attribute '{key}'")
            self.catalogue_id = _text(f.attrs["catalogue_id"])
            self.catalogue_path = _text(f.attrs.get("catalogue", ""))
            self.tool_version = _text(f.attrs.get("tool_version", ""))
            self.created_utc = _text(f.attrs.get("created_utc", ""))
            self.command_line = _text(f.attrs.get("command_line", ""))
            if "config_json" in f:
                self.config = self._json(_text(f["config_json"][()]), "/config_json")
            self.rows = self._read_group(f, "rows", ROW_COLUMNS)
            n = len(self.rows["measure"])
            for name, shape in MATRIX_COLUMNS:
                if f"rows/{name}" in f:
                    ds = f[f"rows/{name}"]
                    if not isinstance(ds, h5py.Dataset) or ds.shape != (n,) + shape or ds.dtype != np.float64:
                        self._fail(
                            f"/rows/{name} is {getattr(ds, 'dtype', 'a group')} {getattr(ds, 'shape', '')}, "
                            f"expected float64 {(n,) + shape}"
                        )
                    setattr(self, name, ds[()])
                    if name in CURVE_COLUMNS:
                        m = getattr(self, name)
                        bad = ~(np.isnan(m).all(axis=1) | (np.isfinite(m) & (m >= 0) & (m <= 1)).all(axis=1))
                        if bad.any():
                            self._fail(
                                f"/rows/{name} row {int(np.argmax(bad))}: expected all NaN or {shape[0]} values "
                                "in [0, 1]"
                            )
                else:
                    setattr(self, name, np.full((n,) + shape, np.nan))
            if "rows/details_json" in f:
                texts = f["rows/details_json"][()]
                if len(texts) != n:
                    self._fail(f"/rows/details_json has {len(texts)} rows, /rows/measure has {n}")
                self.details = [self._json(_text(t), f"/rows/details_json[{i}]") for i, t in enumerate(texts)]
            else:
                self.details = [{} for _ in range(n)]
            has_summary = "summary" in f
            if has_summary:
                self.summary = with_v2_names(self._read_group(f, "summary", SUMMARY_COLUMNS))
        if not has_summary:  # the file is closed: the rows are summarised by mdreg-eval's own code
            self.summary = with_v2_names(summary_of_rows(self))

    def _read_group(self, f: h5py.File, group: str, columns: Sequence) -> Dict[str, np.ndarray]:
        if group not in f:
            self._fail(f"missing group /{group}")
        out, n = {}, None
        for name, kind in columns:
            if name not in f[group]:
                self._fail(f"missing dataset /{group}/{name}")
            data = f[group][name][()]
            if kind is str:
                data = np.array([_text(v) for v in data], dtype=object)
            if n is not None and len(data) != n:
                self._fail(f"/{group}/{name} has {len(data)} rows, /{group}/{columns[0][0]} has {n}")
            n = len(data)
            out[name] = data
        # Columns added after schema version 1 was written down (e.g. sample_seconds) come along as they are.
        for name, ds in f[group].items():
            if name in out or name in ("details_json",) or not isinstance(ds, h5py.Dataset) or ds.ndim != 1:
                continue
            data = ds[()]
            if len(data) == n:
                out[name] = np.array([_text(v) for v in data], dtype=object) if data.dtype.kind in "OSU" else data
        return out

    def check_catalogue(self, catalogue: Any) -> None:
        """Raises mdreg.Error when these results were not computed from ``catalogue``."""
        from .catalogue import Catalogue

        opened = catalogue if isinstance(catalogue, Catalogue) else Catalogue(catalogue)
        try:
            if self.catalogue_id is None:
                self._fail(f"has no catalogue_id (a CSV file): cannot check it against {opened.path}")
            if self.catalogue_id != opened.catalogue_id:
                self._fail(
                    f"computed from catalogue {self.catalogue_id} ({self.catalogue_path or 'unknown path'}), "
                    f"not from {opened.path} (catalogue_id {opened.catalogue_id})"
                )
        finally:
            if opened is not catalogue:
                opened.close()

    def __len__(self) -> int:
        return len(self.rows["measure"])

    @property
    def measure_names(self) -> Dict[int, str]:
        """{measure id: name} of the measures present, in id order (names from the rows themselves)."""
        names = {int(i): str(n) for i, n in zip(self.rows["measure_id"], self.rows["measure"])}
        return dict(sorted(names.items()))

    @property
    def measures(self) -> List[str]:
        """Measure names present, in id order: built-ins (0..11), plugins (100..), outside methods (1000..)."""
        return list(self.measure_names.values())

    @property
    def sample_ids(self) -> List[str]:
        seen: Dict[str, None] = {}
        for scene, sample in zip(self.rows["scene"], self.rows["sample"]):
            seen.setdefault(f"{scene}/{sample}", None)
        return list(seen)

    def select(self, **equal: Any) -> np.ndarray:
        """Row indices whose columns equal the given values, e.g. ``select(measure="MDv", gt="exact")``."""
        mask = np.ones(len(self), dtype=bool)
        for column, value in equal.items():
            mask &= self.rows[column] == value
        return np.flatnonzero(mask)

    def to_pandas(self):
        """The rows as a pandas DataFrame (requires pandas)."""
        return _data_frame(self.rows)

    def summary_to_pandas(self):
        return _data_frame(self.summary)

    def __repr__(self) -> str:
        return f"Results('{self.path}', {len(self.sample_ids)} samples, {len(self)} rows)"


def _data_frame(columns: Mapping[str, np.ndarray]):
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("mdreg.Results.to_pandas needs pandas: pip install pandas") from None
    return pd.DataFrame({k: v for k, v in columns.items()})


def read_csv(path: str, columns: Sequence) -> Dict[str, np.ndarray]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = [name for name, _ in columns if name not in (reader.fieldnames or [])]
        if missing:
            raise Error(f"results {path}: missing columns {', '.join(missing)}")
        records = list(reader)
        extra = [c for c in reader.fieldnames if c not in {name for name, _ in columns}]
    out = {name: _column_array([r[name] for r in records], kind) for name, kind in columns}
    for name in extra:  # later additions: numbers when they all parse, else text
        try:
            out[name] = _column_array([r[name] for r in records], float)
        except ValueError:
            out[name] = _column_array([r[name] for r in records], str)
    return out


def summary_of_rows(results: "Results") -> Dict[str, np.ndarray]:
    """summary.csv's columns for results read without their summary (a results.csv without its
    summary.csv, a results.h5 without /summary), computed by mdreg-eval's own Summarize through the
    native module (``mdreg._core.summarize_results``, the protocols of ``mdreg.metrics``; those stored
    in the results' configuration, else all). A results.csv has no estimates' matrices: its rows have
    no pose, so the protocol columns that need one are empty."""
    try:
        from . import _core
    except ImportError as e:
        raise Error(
            f"results {results.path}: no summary beside it, and summarising its rows needs the native "
            f"module mdreg._core ({e}); build it (tools/setup.sh) or keep the summary with the rows"
        ) from None
    from .score import sample_results

    stored = results.config.get("metrics", {}) if isinstance(results.config, dict) else {}
    protocols = [p["name"] for p in stored.get("protocols", []) if isinstance(p, dict) and "name" in p]
    samples = sample_results(_core, results)
    columns = _core.summarize_results(samples, protocols)
    columns["metrics_version"] = [_core.metrics.version] * len(columns["measure"])  # as the writer stores it
    kinds = dict(SUMMARY_COLUMNS, kind=str, metrics_version=int)
    return {name: _column_array(values, kinds.get(name, float)) for name, values in columns.items()}
