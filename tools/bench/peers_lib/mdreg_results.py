"""mdreg's side: runs build/bin/mdreg-eval and reads its results.csv (eval/RESULTS.md, version 1)
into the benchmark's rows, with the error recomputed by the one definition used for every method.
The 2D measures' best-K match fractions (the mdreg protocol's mma_bestk columns) come from the
results.h5 beside it.

6-DoF samples (every kind but rotation: view, pair, pair_rotation) are scored by the per-row
metric columns of eval/METRICS.md (POSE_COLUMNS), which mdreg-eval computes itself; a results.csv
without them yields no 6-DoF rows, and says so."""

import csv
import math
import os
import subprocess
import time

from .angles import signed_error_deg
from .catalogue import is_six_dof
from .files import write_text_atomic

REQUIRED_COLUMNS = (
    "scene",
    "sample",
    "gt",
    "rotation_deg",
    "reference_angle_deg",
    "measure_id",
    "measure",
    "computed_rotation_deg",
    "error_deg",
    "abs_error_deg",
    "seconds",
    "status",
    "reason",
)
POSE_COLUMNS = ("rre_deg", "rte_m", "rmse_m")  # needed for 6-DoF rows (METRICS.md, per pair)
OPTIONAL_COLUMNS = ("ir_gt", "kind", "overlap", "view_angle_deg")
# metrics_version 2's per-row errors of the protocols (eval/METRICS.md); NaN when the file has none
PROTOCOL_COLUMNS = ("superglue_error_deg", "imc_error_deg", "info_error_m2", "ir_mutual")
PREFIX = "mdreg-"
OUTSIDE_PREFIX = "outside-"  # methods scored by `mdreg score` (measure ids from 1000): not mdreg's
FIRST_OUTSIDE_ID = 1000


class ResultsError(Exception):
    pass


def _float(text):
    text = (text or "").strip()
    if text == "" or text.lower() == "nan":
        return float("nan")
    return float(text)


def run_eval(binary, catalogue_path, out_dir, threads, extra_args=()):
    """Runs mdreg-eval; returns {"ok", "reason", "wall_seconds", "loadavg_start", "loadavg_end"}."""
    if not os.access(binary, os.X_OK):
        return {"ok": False, "reason": f"{binary} not found"}
    os.makedirs(out_dir, exist_ok=True)
    # An earlier version of this harness wrote its run info inside the results directory, which
    # mdreg-eval then refused to write again (it holds a file mdreg-eval does not write).
    legacy = os.path.join(out_dir, RUN_INFO)
    if os.path.isfile(legacy):
        os.remove(legacy)
    cmd = [binary, "--catalogue", catalogue_path, "--out", out_dir, "--threads", str(threads), "--quiet", *extra_args]
    # The benchmark rebuilds its catalogue, so its earlier results are another catalogue's, which
    # mdreg-eval keeps unless forced. Forced only when the directory holds mdreg-eval's files and
    # nothing else: anything else in it stays, and mdreg-eval says why it will not write there.
    if os.listdir(out_dir) and set(os.listdir(out_dir)) <= RESULT_FILES:
        cmd.append("--force")
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    info = {
        "ok": proc.returncode == 0,
        "command": cmd,
        "wall_seconds": wall,
        "loadavg_start": load0,
        "loadavg_end": os.getloadavg(),
    }
    if proc.returncode == 0:
        write_run_info(out_dir, wall, threads, cmd, load0, info["loadavg_end"])
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-3:]
        how = f"was killed by signal {-proc.returncode}" if proc.returncode < 0 else f"exited {proc.returncode}"
        info["reason"] = f"mdreg-eval {how}" + (": " + " | ".join(tail) if tail else "")
    return info


def read_results(csv_path, samples, threads, notes=None):
    """Rows (benchmark format) from a results.csv, for the catalogue samples given (SampleRef list).

    Rotation samples: the error is recomputed as computed - reference (wrapped), with the reference
    taken from the catalogue; the file's own error_deg must agree with it (to 1e-6 deg), and its gt
    and reference_angle_deg must be the catalogue's. 6-DoF samples: rre_deg, rte_m, rmse_m (and
    ir_gt when present) are taken from the file, which must have those columns; overlap and the
    viewpoint angle come from the catalogue, and the file's kind (when present) must agree with it.
    Without the columns the 6-DoF rows are left out and a sentence saying so is appended to notes.
    Raises ResultsError naming the file and row.
    Returns (rows, missing_sample_ids, per_sample_seconds) where per_sample_seconds maps a sample
    id to its wall time (column sample_seconds when the file has it, else the sum of the measures'
    seconds, which with several threads is an upper bound).
    """
    notes = [] if notes is None else notes
    by_id = {r.sample_id: r for r in samples}
    rows, seen, per_sample = [], set(), {}
    skipped_views = set()
    with open(csv_path, newline="") as f:
        reader = csv.DictReader(f)
        fields = reader.fieldnames or []
        missing_cols = [c for c in REQUIRED_COLUMNS if c not in fields]
        if missing_cols:
            raise ResultsError(f"{csv_path}: missing column(s) {missing_cols}")
        has_sample_seconds = "sample_seconds" in fields
        pose_missing = [c for c in POSE_COLUMNS if c not in fields]
        for line_no, rec in enumerate(reader, start=2):
            sid = f"{rec['scene']}/{rec['sample']}"
            ref = by_id.get(sid)
            if ref is None:
                continue  # a results file may cover more samples than this benchmark selected
            where = f"{csv_path}:{line_no} ({sid}, {rec['measure']})"
            if rec["gt"] != ref.gt:
                raise ResultsError(f"{where}: gt {rec['gt']!r}, catalogue says {ref.gt!r}")
            if "kind" in fields and rec["kind"] and rec["kind"] != ref.kind:
                raise ResultsError(f"{where}: kind {rec['kind']!r}, catalogue says {ref.kind!r}")
            if is_six_dof(ref.kind) and pose_missing:
                skipped_views.add(sid)
                continue
            seen.add(sid)
            seconds = _float(rec["seconds"])
            if has_sample_seconds:
                per_sample[sid] = _float(rec["sample_seconds"])
            elif math.isfinite(seconds):
                per_sample[sid] = per_sample.get(sid, 0.0) + seconds
            measure_id = int(rec["measure_id"])
            outside = measure_id >= FIRST_OUTSIDE_ID
            row = {
                "kind": "row",
                "sample_kind": ref.kind,
                "scene": ref.scene,
                "sample": ref.sample,
                "gt": ref.gt,
                "rotation_deg": ref.rotation_deg,
                "reference_angle_deg": ref.reference_angle_deg,
                "method": (OUTSIDE_PREFIX if outside else PREFIX) + rec["measure"],
                "family": "outside" if outside else "mdreg",
                "threads": threads,
                "seconds": seconds,
                "cpu_seconds": float("nan"),
                "details": {"measure_id": measure_id},
            }
            if is_six_dof(ref.kind):
                row.update(_view_fields(rec, ref, where))
            else:
                row.update(_rotation_fields(rec, ref, where))
            rows.append(row)
    if skipped_views:
        notes.append(
            f"{csv_path} has no column(s) {', '.join(pose_missing)}: mdreg's rows of "
            f"{len(skipped_views)} 6-DoF sample(s) are left out (an mdreg-eval that writes "
            "the per-row metrics of eval/METRICS.md gives them)"
        )
    curves = row_curves(os.path.join(os.path.dirname(csv_path), "results.h5"))
    for row in rows:
        if is_six_dof(row["sample_kind"]):
            found = curves.get((row["scene"], row["sample"], row["details"]["measure_id"]), {})
            row["bestk_fraction_px"] = found.get("bestk_fraction_px", [])
            for name in CURVES:
                row[name] = found.get(name, [])
    missing = sorted(set(by_id) - seen - skipped_views)
    return rows, missing, per_sample


BESTK_THRESHOLDS_PX = ("1", "3", "5", "10")  # details_json gt_match_fraction_px of results before the column
CURVES = ("ir_mutual_tau1",)  # results.h5's per-row curves the protocols read (not in results.csv)


def row_curves(results_h5):
    """{(scene, sample, measure_id): {"bestk_fraction_px": [fraction of the best-K matches within 1,
    3, 5, 10 px] (2D), "ir_mutual_tau1": [IR at tau1 = 1..20 cm] (3D)}} of a results.h5, read and
    checked by mdreg.Results (results.csv carries neither); empty without the file. A row without
    one has [] for it."""
    if not os.path.exists(results_h5):
        return {}
    import mdreg

    try:
        r = mdreg.Results(results_h5)
    except mdreg.Error as e:
        raise ResultsError(str(e)) from None
    rows, out = r.rows, {}
    for i in range(len(r)):
        bestk = [float(v) for v in r.bestk_fraction_px[i]]
        if all(math.isnan(v) for v in bestk):  # none, or written before the column (then in the details)
            fractions = r.details[i].get("gt_match_fraction_px") if i < len(r.details) else None
            bestk = [float(fractions.get(t, 0.0)) for t in BESTK_THRESHOLDS_PX] if isinstance(fractions, dict) else []
        entry = {"bestk_fraction_px": bestk}
        for name in CURVES:
            c = getattr(r, name)
            values = [] if c is None else [float(v) for v in c[i]]
            entry[name] = [] if all(math.isnan(v) for v in values) else values
        out[(str(rows["scene"][i]), str(rows["sample"][i]), int(rows["measure_id"][i]))] = entry
    return out


def _rotation_fields(rec, ref, where):
    angle = _float(rec["computed_rotation_deg"])
    ok = rec["status"] == "ok" and math.isfinite(angle)
    err = signed_error_deg(angle, ref.reference_angle_deg) if ok else float("nan")
    if abs(_float(rec["reference_angle_deg"]) - ref.reference_angle_deg) > 1e-6:
        raise ResultsError(
            f"{where}: reference_angle_deg {rec['reference_angle_deg']}, catalogue says {ref.reference_angle_deg}"
        )
    if ok:
        theirs = _float(rec["error_deg"])
        if not (abs(signed_error_deg(theirs, err)) <= 1e-6):
            raise ResultsError(f"{where}: error_deg {theirs} disagrees with computed - reference = {err}")
    return {
        "status": "ok" if ok else "failed",
        "reason": "" if ok else (rec["reason"] or "failed"),
        "computed_rotation_deg": angle if ok else float("nan"),
        "error_deg": err,
        "abs_error_deg": abs(err),
    }


def _view_fields(rec, ref, where):
    nan = float("nan")
    rre, rte, rmse = (_float(rec[c]) for c in POSE_COLUMNS)
    ok = rec["status"] == "ok" and math.isfinite(rre) and math.isfinite(rte)
    if ok and not (0.0 <= rre <= 180.0 and rte >= 0.0):
        raise ResultsError(f"{where}: rre_deg {rre} / rte_m {rte} out of range")
    if "overlap" in rec and rec["overlap"] and abs(_float(rec["overlap"]) - ref.overlap) > 1e-6:
        raise ResultsError(f"{where}: overlap {rec['overlap']}, catalogue says {ref.overlap}")
    if (
        "view_angle_deg" in rec
        and rec["view_angle_deg"]
        and abs(_float(rec["view_angle_deg"]) - ref.view_angle_deg) > 1e-5
    ):
        raise ResultsError(
            f"{where}: view_angle_deg {rec['view_angle_deg']}, the catalogue's "
            f"T_sample_from_a gives {ref.view_angle_deg}"
        )
    reason = ""
    if not ok:
        reason = rec["reason"] or ("no rre_deg / rte_m" if rec["status"] == "ok" else "failed")
    return {
        "status": "ok" if ok else "failed",
        "reason": reason,
        "overlap": ref.overlap,
        "view_angle_deg": ref.view_angle_deg,
        "computed_rotation_deg": nan,
        "error_deg": nan,
        "abs_error_deg": nan,
        "rre_deg": rre if ok else nan,
        "rte_m": rte if ok else nan,
        "rmse_m": rmse if ok else nan,
        "ir_gt": _float(rec.get("ir_gt", "")),
        **{c: _float(rec.get(c, "")) for c in PROTOCOL_COLUMNS},
    }


def results_catalogue_id(results_h5):
    """The catalogue_id attribute of a results.h5, or None (no file, no h5py, or no attribute)."""
    if not os.path.exists(results_h5):
        return None
    import h5py

    with h5py.File(results_h5, "r") as f:
        v = f.attrs.get("catalogue_id")
        return None if v is None else (v.decode() if isinstance(v, bytes) else str(v))


RESULT_FILES = {"config.toml", "results.csv", "summary.csv", "results.h5"}  # what mdreg-eval writes
RUN_INFO = "peers-run.json"  # the benchmark's note of an mdreg-eval run: <results dir>.peers-run.json


def run_info_path(out_dir):
    """Beside the results directory, not in it: mdreg-eval refuses a directory holding files it
    does not write."""
    return os.path.normpath(out_dir) + "." + RUN_INFO


def write_run_info(out_dir, wall_seconds, threads, command, loadavg_start=None, loadavg_end=None):
    import json

    text = json.dumps(
        {
            "wall_seconds": wall_seconds,
            "threads": threads,
            "command": command,
            "loadavg_start": loadavg_start,
            "loadavg_end": loadavg_end,
        },
        indent=1,
    )
    write_text_atomic(run_info_path(out_dir), text)


def read_run_info(out_dir):
    import json

    for path in (run_info_path(out_dir), os.path.join(out_dir, RUN_INFO)):  # then where it used to be
        if os.path.exists(path):
            with open(path) as f:
                return json.load(f)
    return None


def count_samples(csv_path):
    """Distinct samples (scene/sample) in a results.csv."""
    with open(csv_path, newline="") as f:
        return len({(r["scene"], r["sample"]) for r in csv.DictReader(f)})
