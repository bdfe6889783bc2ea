"""``python -m mdreg score``: results rows for estimates made outside mdreg (format: eval/RESULTS.md).

An estimates file (CSV, UTF-8) has a header line and one row per (sample, method):

- ``sample``: the sample id ``scene/sample`` of the catalogue; ``method``: the method's name;
- then ONE kind of estimate, the same for every row: ``rotation_deg`` (the angle about the optical
  axis), or ``T00..T23`` (the top 3x4 rows of ``T_sample_from_a``, row-major, metres), or
  ``H00..H22`` (``H_sample_from_a``, row-major, pixels).

A T row is scored like the evaluator's own poses: ``rre_deg``, ``rte_m`` and ``rmse_m``
(eval/METRICS.md) against the sample's ``T_sample_from_a`` and scene A's valid points, on every
sample kind. A sample of any kind but ``rotation`` is a 6-DoF sample (the evaluator's rule): it has
no reference angle, so only a T row can be scored on it.

The whole file is validated before anything is scored or written; every problem is an
``mdreg.Error`` naming the file and its line (the header is line 1). The rows are written by the
native writer (``mdreg._core.write_results``), the one writer of mdreg-eval's format, so that
``Results``, ``plot`` and ``report`` read them like the evaluator's own.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
import re
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Set, Tuple

import numpy as np

from .catalogue import Catalogue
from .errors import Error
from .results import MEASURES, Results

MAX_ESTIMATES_BYTES = 256 * 1024 * 1024  # larger files are refused before they are read
FIRST_OUTSIDE_ID = 1000  # measure ids of outside methods: 1000, 1001, ...
MAX_ERRORS_LISTED = 20  # problems listed in one error message
ORTHONORMAL_TOL = 1e-6  # max |R^T R - I| of a T's rotation
MAX_ROTATION_DEG = 1e6  # |rotation_deg| beyond this is refused (not an angle)
METHOD_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}")
# A decimal number as C's strtod reads it, without the words (nan, inf) and the underscores and
# surrounding blanks that Python's float() also takes.
NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")

ESTIMATE_COLUMNS = {
    "rotation": ("rotation_deg",),
    "T": tuple(f"T{r}{c}" for r in range(3) for c in range(4)),
    "H": tuple(f"H{r}{c}" for r in range(3) for c in range(3)),
}
KEY_COLUMNS = ("sample", "method")
_BUILTIN_NAMES = {m.lower() for m in MEASURES}


@dataclass(frozen=True)
class Estimate:
    """One row of an estimates file: a method's estimate on one sample."""

    line: int
    sample: str  # "scene/sample"
    method: str
    values: Tuple[float, ...]  # in the order of ESTIMATE_COLUMNS[kind]


@dataclass
class EstimatesFile:
    """A validated estimates file."""

    path: str
    sha256: str
    kind: str  # "rotation" | "T" | "H"
    estimates: List[Estimate]
    methods: List[str]  # in order of first appearance


@dataclass
class ScoreReport:
    """What ``score`` did: rows written per method (name -> (id, rows)), into which directory."""

    out: str
    estimates: EstimatesFile
    methods: Dict[str, Tuple[int, int]] = field(default_factory=dict)
    replaced: List[str] = field(default_factory=list)
    merged_rows: int = 0  # rows carried over from --merge-into


def _problems(path: str, problems: List[str]) -> Error:
    more = len(problems) - MAX_ERRORS_LISTED
    text = "\n  ".join(problems[:MAX_ERRORS_LISTED]) + (f"\n  ... and {more} more" if more > 0 else "")
    return Error(f"estimates {path}: {len(problems)} problem(s), nothing was written:\n  {text}")


def _listed(names: Sequence[str], limit: int = MAX_ERRORS_LISTED) -> str:
    """At most `limit` names, for a message (a header may have 10^5 columns)."""
    more = len(names) - limit
    return ", ".join(names[:limit]) + (f", ... ({more} more)" if more > 0 else "")


def _header_kind(path: str, header: List[str]) -> Tuple[str, Dict[str, int]]:
    """The estimate kind of a header, and each column's index. Raises for line 1's problems.
    Linear in the number of columns (sets and one counting pass, no list searches)."""
    where = f"estimates {path}:1 (header)"
    index: Dict[str, int] = {}
    dup: Dict[str, None] = {}
    for i, c in enumerate(header):
        if c in index:
            dup.setdefault(c, None)
        else:
            index[c] = i
    if dup:
        raise Error(f"{where}: column(s) {_listed(sorted(dup))} appear more than once")
    missing = [c for c in KEY_COLUMNS if c not in index]
    if missing:
        raise Error(f"{where}: missing column(s) {', '.join(missing)} (found: {_listed(header)})")
    present = {k: [c for c in cols if c in index] for k, cols in ESTIMATE_COLUMNS.items()}
    kinds = [k for k, cols in present.items() if cols]
    if not kinds:
        raise Error(
            f"{where}: no estimate columns; expected rotation_deg, or T00..T23, or H00..H22 (found: {_listed(header)})"
        )
    # A row has one estimate; columns of two kinds would leave it unclear which one is scored.
    if len(kinds) > 1:
        raise Error(
            f"{where}: columns of more than one estimate kind ({', '.join(kinds)}); a file holds "
            "rotation_deg, or T00..T23, or H00..H22, not a mix (write one file per kind)"
        )
    kind = kinds[0]
    absent = [c for c in ESTIMATE_COLUMNS[kind] if c not in index]
    if absent:
        raise Error(
            f"{where}: missing column(s) {', '.join(absent)} (a {kind} estimate needs "
            f"{', '.join(ESTIMATE_COLUMNS[kind])})"
        )
    known = set(KEY_COLUMNS) | set(ESTIMATE_COLUMNS[kind])
    unknown = [c for c in header if c not in known]
    if unknown:
        raise Error(
            f"{where}: {len(unknown)} unknown column(s) {_listed([repr(c) for c in unknown])} (expected sample, "
            f"method and {', '.join(ESTIMATE_COLUMNS[kind])})"
        )
    return kind, index


def _number(text: str) -> Optional[float]:
    """The finite value of a strict decimal number, else None."""
    if not NUMBER.fullmatch(text):
        return None
    v = float(text)
    return v if math.isfinite(v) else None


def _check_values(kind: str, values: Tuple[float, ...]) -> Optional[str]:
    """Why a parsed estimate is not one of its kind, or None."""
    if kind == "rotation" and abs(values[0]) > MAX_ROTATION_DEG:
        return f"rotation_deg {values[0]!r} is beyond +-{MAX_ROTATION_DEG:g} deg (not an angle)"
    if kind == "T":
        r = np.array(values, dtype=np.float64).reshape(3, 4)[:, :3]
        off = float(np.abs(r.T @ r - np.eye(3)).max())
        if off > ORTHONORMAL_TOL:
            return f"the rotation of T is not orthonormal (max |R^T R - I| = {off:.3g} > {ORTHONORMAL_TOL:g})"
        det = float(np.linalg.det(r))
        if det < 0:
            return f"the rotation of T is a reflection (det {det:.6f}, expected +1)"
    if kind == "H":
        if values[8] == 0.0:
            return "H22 is 0 (H cannot be normalised)"
        det = float(np.linalg.det(np.array(values, dtype=np.float64).reshape(3, 3) / values[8]))
        if not math.isfinite(det) or det == 0.0:
            return f"H is singular (det of H / H22 is {det!r}): not a homography"
    return None


def is_six_dof(kind: str) -> bool:
    """A sample kind scored by its pose alone (eval/src/driver/evaluator.cpp: every kind but rotation)."""
    return kind != "rotation"


def read_estimates(path: str, sample_ids: Set[str], six_dof_ids: Set[str] = frozenset()) -> EstimatesFile:
    """Reads and validates an estimates file against the catalogue's sample ids (six_dof_ids: those
    of 6-DoF samples, which take T rows only).

    Raises mdreg.Error listing every problem (up to MAX_ERRORS_LISTED) with its line.
    """
    try:
        st = os.stat(path)
    except OSError as e:
        raise Error(f"estimates {path}: cannot be read ({e.strerror})") from None
    if not os.path.isfile(path):
        raise Error(f"estimates {path}: not a regular file")
    if st.st_size > MAX_ESTIMATES_BYTES:
        raise Error(
            f"estimates {path}: {st.st_size} bytes, more than the {MAX_ESTIMATES_BYTES} bytes "
            "(256 MiB) this reader takes; split it into several files"
        )
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_ESTIMATES_BYTES + 1)
    except OSError as e:
        raise Error(f"estimates {path}: cannot be read ({e.strerror})") from None
    if len(raw) > MAX_ESTIMATES_BYTES:  # it grew after stat
        raise Error(f"estimates {path}: more than {MAX_ESTIMATES_BYTES} bytes")
    sha256 = hashlib.sha256(raw).hexdigest()
    try:
        text = raw.decode("utf-8-sig")  # a leading byte-order mark (spreadsheets write one) is dropped
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise Error(f"estimates {path}:{line}: not UTF-8 text (byte {e.start})") from None
    if not text.strip():
        raise Error(f"estimates {path}: empty file (expected a header line: sample,method,...)")

    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = next(reader)
    except csv.Error as e:
        raise Error(f"estimates {path}:1 (header): not CSV ({e})") from None
    kind, index = _header_kind(path, header)
    columns = ESTIMATE_COLUMNS[kind]
    problems: List[str] = []
    estimates: List[Estimate] = []
    first_line: Dict[Tuple[str, str], int] = {}
    methods: Dict[str, None] = {}
    while True:
        line = reader.line_num + 1  # where the record starts (a quoted field may span lines)
        try:
            fields = next(reader)
        except StopIteration:
            break
        except csv.Error as e:
            problems.append(f"line {line}: not CSV ({e})")
            break  # the reader cannot resynchronise after a broken quote
        where = f"line {line}"
        if len(fields) != len(header):
            problems.append(f"{where}: {len(fields)} field(s), the header has {len(header)}")
            continue
        sample, method = fields[index["sample"]], fields[index["method"]]
        bad = False
        if sample not in sample_ids:
            problems.append(f"{where}: sample {sample!r} is not in the catalogue (expected scene/sample)")
            bad = True
        if not METHOD_NAME.fullmatch(method):
            problems.append(
                f"{where}: method {method!r} is not a name (1 to 64 of A-Z a-z 0-9 _ . + -, "
                "starting with a letter or digit)"
            )
            bad = True
        elif method.lower() in _BUILTIN_NAMES:
            problems.append(
                f"{where}: method {method!r} is the name of a built-in measure ({', '.join(MEASURES)}); choose another"
            )
            bad = True
        values = []
        for c in columns:
            v = _number(fields[index[c]])
            if v is None:
                problems.append(f"{where}: {c} is {fields[index[c]]!r}, expected a finite decimal number")
                bad = True
            values.append(v)
        if bad:
            continue
        if kind != "T" and sample in six_dof_ids:
            problems.append(
                f"{where}: sample {sample} is a 6-DoF sample (no reference angle): a {kind} estimate cannot "
                "be scored on it; give its pose as T00..T23"
            )
            continue
        key = (sample, method)
        if key in first_line:
            problems.append(f"{where}: duplicate of line {first_line[key]} (sample {sample}, method {method})")
            continue
        why = _check_values(kind, tuple(values))
        if why:
            problems.append(f"{where}: {why}")
            continue
        first_line[key] = line
        methods.setdefault(method, None)
        estimates.append(Estimate(line=line, sample=sample, method=method, values=tuple(values)))
    if problems:
        raise _problems(path, problems)
    if not estimates:
        raise Error(f"estimates {path}: a header and no rows (expected one row per sample and method)")
    return EstimatesFile(path=path, sha256=sha256, kind=kind, estimates=estimates, methods=list(methods))


def _deg(rad: float) -> float:
    return rad * 180.0 / math.pi  # the C++ Deg(): the same rounding as the evaluator's angles


def estimate_angle_deg(kind: str, values: Sequence[float]) -> float:
    """The angle about the optical axis, read as the evaluator reads its own estimates."""
    if kind == "rotation":
        return float(values[0])
    if kind == "T":
        return _deg(math.atan2(values[4], values[0]))  # atan2(T10, T00)
    h22 = values[8]
    return _deg(math.atan2(values[3] / h22, values[0] / h22))  # atan2(H10, H00) of H / H22


def _outside_estimate(est: Estimate, f: EstimatesFile, measure_id: int) -> Dict[str, Any]:
    """One estimate as mdreg.metrics.score_estimates takes it: scored by mdreg::Score, the code that
    scores mdreg-eval's own measures (the angle, its error against the sample's reference angle, and
    for a T row every pose error of eval/METRICS.md, 3dmatch's information-matrix error included)."""
    est_dict: Dict[str, Any] = {
        "measure": est.method,
        "measure_id": measure_id,
        "modality": "other",  # no matches: nothing of one descriptor's modality to score
        "ok": True,
        "rotation_deg": estimate_angle_deg(f.kind, est.values),
        "details": {
            "source": "outside",
            "estimates_file": os.path.abspath(f.path),
            "sha256": f.sha256,
            "line": est.line,
        },
    }
    if f.kind == "T":
        T = np.eye(4)
        T[:3, :] = np.array(est.values).reshape(3, 4)
        est_dict["T_sample_from_a"] = T
    elif f.kind == "H":
        est_dict["H_sample_from_a"] = np.array(est.values, dtype=np.float64).reshape(3, 3)
    return est_dict


# The per-row curves of results.h5 the native rows carry (mdreg.Results reads each as (N, K)).
_CURVES = ("mma_mutual_px", "ir_mutual_tau1", "bestk_fraction_px")


def _rescore_v1_columns(catalogue_path: str, results: Results, rows: Dict[str, np.ndarray]) -> None:
    """Results of metrics_version 1 have no protocol errors: the auc and imc ones are computed here
    from each row's T and the catalogue's ground truth (mdreg.metrics); 3dmatch's needs the sample's
    cloud and stays empty (its columns then say nothing rather than count a failure)."""
    from . import metrics as mm

    if "superglue_error_deg" in rows:
        return
    n = len(results)
    sg, imc = np.full(n, np.nan), np.full(n, np.nan)
    truths: Dict[str, Optional[np.ndarray]] = {}
    with Catalogue(catalogue_path) as cat:
        ids = {s.id for s in cat.samples()}
        for i in range(n):
            sid = f"{rows['scene'][i]}/{rows['sample'][i]}"
            if sid not in truths:
                truths[sid] = np.asarray(cat.load_sample(sid).T_sample_from_a, dtype=np.float64) if sid in ids else None
            T_gt, T = truths[sid], results.T_sample_from_a[i]
            if T_gt is not None and np.isfinite(T_gt).all() and np.isfinite(T).all():
                sg[i] = mm.superglue_pose_error_deg(T, T_gt)
                imc[i] = mm.imc_pose_error_deg(T, T_gt)
    rows.update(superglue_error_deg=sg, imc_error_deg=imc, info_error_m2=np.full(n, np.nan))


def sample_results(core: Any, results: Results, catalogue_path: Optional[str] = None) -> List[Any]:
    """The rows of a results directory as mdreg._core.SampleResults, typed by the native reader of
    the writer's columns (one per sample, in the order of the rows; eval/RESULTS.md). A results.csv
    has no matrices, curves or details: they are NaN and empty. With ``catalogue_path``, rows of
    metrics_version 1 get their auc and imc errors from the catalogue's ground truth."""
    rows = {k: v for k, v in results.rows.items()}
    if catalogue_path is not None and results.T_sample_from_a is not None:
        _rescore_v1_columns(catalogue_path, results, rows)
    curves = {name: getattr(results, name) for name in _CURVES if getattr(results, name, None) is not None}
    details = results.details if len(results.details) == len(results) else None
    try:
        return core.sample_results_from_rows(
            results.path, rows, results.T_sample_from_a, results.H_sample_from_a, curves, details
        )
    except ValueError as e:  # a value of the wrong kind (mdreg.Error is raised as it is)
        raise Error(f"results {results.path}: {e}") from None


def _core_module():
    try:
        from . import _core
    except ImportError as e:
        raise Error(
            f"score needs the native module mdreg._core, which writes the results files ({e}); "
            "build it: cmake --build build --target _core (or tools/quickstart.sh)"
        ) from None
    return _core


def _merged_options(core: Any, results: Results) -> Tuple[Any, int, Any]:
    """The EvalOptions, threads and plugin record stored with the results being merged into."""
    if not isinstance(results.config, dict):
        raise Error(f"results {results.path}: config_json is not a JSON object")
    config = dict(results.config)
    threads = config.pop("threads", 1)
    plugins = config.pop("plugins", None)
    config.pop("metrics", None)  # the protocols of that summary (metrics_version 2): this score's are its own
    try:
        options = core.EvalOptions.from_dict(config)
    except Exception as e:
        raise Error(f"results {results.path}: its configuration cannot be carried over by this build ({e})") from None
    if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
        raise Error(f"results {results.path}: config_json threads is {threads!r}, expected a positive integer")
    return options, threads, plugins


def _writer_takes_plugins(core: Any) -> bool:
    return "plugins" in (core.write_results.__doc__ or "")


def _has_results(directory: str) -> bool:
    return any(os.path.exists(os.path.join(directory, n)) for n in ("results.h5", "results.csv", "summary.csv"))


def _same_dir(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


@dataclass
class _Base:
    """What the outside rows are added to: nothing, or the results of --merge-into."""

    samples: List[Any]  # mdreg._core.SampleResult, in row order
    ids: Dict[str, int]  # outside methods present -> their measure ids
    replaced: List[str]
    options: Any  # mdreg._core.EvalOptions
    threads: int
    plugins: Any  # the plugin record of the merged config, or None
    command_line: str


def _merge_base(
    core: Any, merge_into: str, f: EstimatesFile, catalogue_path: str, catalogue_id: str, force: bool, command_line: str
) -> _Base:
    existing = Results(merge_into)
    if not existing.path.endswith(".h5"):
        raise Error(
            f"results {existing.path}: --merge-into needs a results directory with its results.h5 "
            "(the CSV files do not hold the estimates, details and configuration)"
        )
    where = os.path.dirname(existing.path) or "."
    if existing.catalogue_id != catalogue_id:
        raise Error(
            f"results {existing.path}: computed from catalogue {existing.catalogue_id} "
            f"({existing.catalogue_path or 'unknown path'}), not from {catalogue_path} "
            f"(catalogue_id {catalogue_id}); refusing to merge"
        )
    present = existing.measure_names
    by_name = {name: mid for mid, name in present.items()}
    replaced = []
    for m in f.methods:
        if m not in by_name:
            continue
        if by_name[m] < FIRST_OUTSIDE_ID:
            raise Error(
                f"estimates {f.path}: method {m!r} is measure {by_name[m]} of mdreg in {where}, "
                "not an outside method; choose another name"
            )
        if not force:
            raise Error(
                f"estimates {f.path}: method {m!r} is already in {where} (measure id "
                f"{by_name[m]}); pass --force to replace its rows, or rename it"
            )
        replaced.append(m)
    options, threads, plugins = _merged_options(core, existing)
    if plugins and not _writer_takes_plugins(core):
        raise Error(f"results {existing.path}: records plugins, which this build's writer cannot carry over")
    if existing.T_sample_from_a is None or existing.H_sample_from_a is None:
        raise Error(f"results {existing.path}: no estimates (T_sample_from_a, H_sample_from_a) to carry over")
    # --force: every row of a replaced method goes, wherever the new file has it or not
    samples = core.merge_sample_results(sample_results(core, existing, catalogue_path), [], replaced)
    return _Base(
        samples=samples,
        ids={name: mid for name, mid in by_name.items() if mid >= FIRST_OUTSIDE_ID},
        replaced=replaced,
        options=options,
        threads=threads,
        plugins=plugins,
        command_line=f"{command_line} (merged into results of: {existing.command_line or 'unknown command'})",
    )


def _add_outside_rows(core: Any, catalogue_path: str, base: _Base, f: EstimatesFile) -> Dict[str, Tuple[int, int]]:
    """Scores every estimate with mdreg::Score (mdreg.metrics.score_estimates, against the sample's
    ground truth and its scene's A, the 3dmatch correspondences drawn from the configuration's
    run.random_seed as mdreg-eval draws them) and joins the rows to base.samples; returns {method:
    (measure id, rows)}."""
    from . import metrics as mm

    next_id = max([FIRST_OUTSIDE_ID - 1] + list(base.ids.values())) + 1
    for m in f.methods:  # a method already present keeps its id; new ones continue after the largest
        if m not in base.ids:
            base.ids[m] = next_id
            next_id += 1
    by_sample: Dict[str, List[Estimate]] = {}
    for e in f.estimates:
        by_sample.setdefault(e.sample, []).append(e)
    seed = int(base.options["run.random_seed"])
    native = core.NativeCatalogue(catalogue_path)
    scored, scenes = [], {}
    for sid in [s.id for s in native.samples() if s.id in by_sample]:  # samples new to the results: catalogue order
        sample = native.load_sample(sid)
        if sample.scene not in scenes:
            scenes = {sample.scene: native.load_scene(sample.scene)}  # one scene's A at a time
        estimates = [_outside_estimate(e, f, base.ids[e.method]) for e in by_sample[sid]]
        scored.append(mm.score_estimates(scenes[sample.scene], sample, estimates, seed))
    base.samples = core.merge_sample_results(base.samples, scored, [])
    counts = {m: 0 for m in f.methods}
    for e in f.estimates:
        counts[e.method] += 1
    return {m: (base.ids[m], counts[m]) for m in f.methods}


def score(
    catalogue_path: str,
    estimates_path: str,
    out: str,
    merge_into: Optional[str] = None,
    force: bool = False,
    command_line: str = "",
    protocols: Sequence[str] = (),
) -> ScoreReport:
    """Validates an estimates file, scores it against the catalogue's ground truth and writes
    results.csv, summary.csv and results.h5 into ``out`` (with the rows of ``merge_into``).

    Nothing is written when any check fails. ``force`` replaces methods already in ``merge_into``
    and lets ``out`` be a directory that already holds other results (another catalogue's too).
    ``out`` follows mdreg-eval's rule (eval/RESULTS.md "Writing safely"): a directory holding
    anything but mdreg's four results files, or the catalogue, is refused even with ``force``; a
    link stays a link and the directory it names is checked and replaced. A fresh score stores the
    evaluator's default configuration (it does not describe outside rows); a merge keeps the
    merged directory's. ``protocols``: the metrics protocols of the summary (eval/METRICS.md); default all.
    """
    core = _core_module()
    from .metrics import check_protocols

    protocols = check_protocols(protocols)  # before any work
    with Catalogue(catalogue_path) as cat:
        infos = {s.id: s for s in cat.samples()}
        catalogue_id = cat.catalogue_id
    f = read_estimates(estimates_path, set(infos), {sid for sid, i in infos.items() if is_six_dof(i.kind)})
    if merge_into is not None:
        base = _merge_base(core, merge_into, f, catalogue_path, catalogue_id, force, command_line)
    else:
        base = _Base(
            samples=[],
            ids={},
            replaced=[],
            options=core.EvalOptions(),
            threads=1,
            plugins=None,
            command_line=command_line,
        )
    if (merge_into is None or not _same_dir(out, merge_into)) and _has_results(out) and not force:
        raise Error(f"{out} already holds results; pass --merge-into {out} to add to them, or --force to replace them")
    if os.path.exists(out) and not os.path.isdir(out):
        raise Error(f"--out {out}: exists and is not a directory")
    carried = sum(len(s.measures) for s in base.samples)
    methods = _add_outside_rows(core, catalogue_path, base, f)
    results = base.samples
    kwargs = {"plugins": base.plugins} if base.plugins is not None and _writer_takes_plugins(core) else {}
    # mdreg-eval's results directory (eval/RESULTS.md "Writing safely"): new, or holding only the
    # four results files; never one with other files or the catalogue, --force or not; the
    # directory a link names is the one replaced, as a unit.
    core.write_results(
        out,
        results,
        os.path.abspath(catalogue_path),
        catalogue_id,
        base.options,
        base.threads,
        base.command_line,
        force=force,
        shared=False,
        protocols=list(protocols),
        **kwargs,
    )
    return ScoreReport(out=out, estimates=f, methods=methods, replaced=base.replaced, merged_rows=carried)
