"""Summaries, tables, CSV files and the plot of a benchmark run. Needs numpy and mdreg (python/, with
its native module: 6-DoF rows are summarised by mdreg.metrics, the protocols of eval/METRICS.md),
and matplotlib for the plots only."""

import csv
import json
import math

import numpy as np

import mdreg.metrics as metrics
from mdreg.results import MEASURES_2D, MEASURES_3D

from . import kinds as sample_kinds

GROSS_DEG = 5.0  # an estimate off by more than this found the wrong motion
HEADLINE = "mdreg-MDv+"  # the ratios are mdreg's headline measure against each peer
HIGHLIGHT = ("mdreg-MDv", "mdreg-MDv+")
GT_KINDS = ("exact", "estimated", "mocap")  # never pooled: one summary, table and chart each
PIPELINE = "mdreg (all measures)"  # time-only row: mdreg's whole per-sample work
ROW_COLUMNS = (
    "scene",
    "sample",
    "gt",
    "rotation_deg",
    "reference_angle_deg",
    "method",
    "family",
    "threads",
    "status",
    "reason",
    "computed_rotation_deg",
    "error_deg",
    "abs_error_deg",
    "seconds",
    "cpu_seconds",
    "details",
    # view samples (6-DoF): eval/METRICS.md's per-pair metrics, empty for rotation rows
    "sample_kind",
    "overlap",
    "view_angle_deg",
    "modality",
    *metrics.PAIR_NUMBER_FIELDS[1:],
    "bestk_fraction_px",
    "ir_mutual_tau1",
)


def _finite(values):
    return [v for v in values if v is not None and math.isfinite(v)]


def _median(values):
    v = _finite(values)
    return float(np.median(v)) if v else float("nan")


def error_stats(abs_errors):
    """mean, median, p90 (linear interpolation) and max of the finite values; NaN when none."""
    v = np.asarray(_finite(abs_errors), dtype=np.float64)
    if v.size == 0:
        return {"mean": math.nan, "median": math.nan, "p90": math.nan, "max": math.nan}
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "max": float(v.max()),
    }


def _ratio(a, b):
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return math.nan
    return a / b


CANONICAL = (
    [f"cv-{d}-{e}" for d in ("SIFT", "ORB", "BRISK", "AKAZE") for e in ("RANSAC", "MAGSAC", "PnP-MAGSAC")]
    + ["o3d-FPFH-RANSAC", "o3d-FPFH-RANSAC+ICP"]
    + [
        "mdreg-" + m
        for m in (
            "SIFT",
            "SURF",
            "ORB",
            "BRISK",
            "FPFH",
            "SHOT352",
            "SHOT1344",
            "MD2dR",
            "MD3dR",
            "MD3dUR",
            "MDv",
            "MDv+",
        )
    ]
    + [PIPELINE]
)


def measure_ids(rows):
    """{method: mdreg measure id} of the rows read from mdreg's results (details.measure_id)."""
    out = {}
    for r in rows:
        mid = (r.get("details") or {}).get("measure_id") if isinstance(r.get("details"), dict) else None
        if isinstance(mid, int):
            out.setdefault(r["method"], mid)
    return out


def method_order(methods, ids=None):
    """OpenCV, Open3D, then mdreg's measures in measure-id order (built-ins, plugins from id 100,
    outside methods from 1000: ids maps a method to its id); other names last, sorted."""
    rank = {m: i for i, m in enumerate(CANONICAL)}
    ids = ids or {}
    return sorted(set(methods), key=lambda m: (rank.get(m, len(rank)), m not in ids, ids.get(m, 0), m))


def summarise(rows, error_threads, time_threads, pipeline_seconds=None):
    """One summary per (gt, method).

    rows: benchmark rows of every run; errors come from the run with error_threads (1: the
    reproducible one), median seconds from each run in time_threads. pipeline_seconds:
    {threads: {sample_id: seconds}} of mdreg's whole per-sample work, for the time ratios.
    """
    pipeline_seconds = pipeline_seconds or {}
    out = []
    for gt in GT_KINDS:
        gt_rows = [r for r in rows if r["gt"] == gt]
        if not gt_rows:
            continue
        sample_ids = {f"{r['scene']}/{r['sample']}" for r in gt_rows}
        summaries = {}
        for m in method_order((r["method"] for r in gt_rows), measure_ids(gt_rows)):
            m_rows = [r for r in gt_rows if r["method"] == m]
            err_rows = [r for r in m_rows if r["threads"] == error_threads]
            s = {
                "gt": gt,
                "method": m,
                "family": m_rows[0]["family"],
                "samples": len(err_rows),
                "failures": sum(r["status"] != "ok" for r in err_rows),
            }
            ok_errors = [r["abs_error_deg"] for r in err_rows if r["status"] == "ok"]
            s["gross"] = sum(e > GROSS_DEG for e in ok_errors)
            s.update(error_stats(ok_errors))
            for t in time_threads:
                t_rows = [r for r in m_rows if r["threads"] == t]
                s[f"median_seconds_{t}"] = _median([r["seconds"] for r in t_rows])
                s[f"median_cpu_seconds_{t}"] = _median([r.get("cpu_seconds") for r in t_rows])
            s["thread_max_diff_deg"] = _thread_diff(m_rows)
            summaries[m] = s
        if pipeline_seconds:
            s = {
                "gt": gt,
                "method": PIPELINE,
                "family": "mdreg",
                "samples": len(sample_ids & set(next(iter(pipeline_seconds.values())))),
                "failures": math.nan,
                "gross": math.nan,
                **error_stats([]),
                "thread_max_diff_deg": math.nan,
            }
            for t in time_threads:
                per = pipeline_seconds.get(t, {})
                s[f"median_seconds_{t}"] = _median([per[i] for i in sample_ids if i in per])
                s[f"median_cpu_seconds_{t}"] = math.nan
            summaries[PIPELINE] = s
        head = summaries.get(HEADLINE)
        pipe = summaries.get(PIPELINE)
        for m, s in summaries.items():
            peer = s["family"] != "mdreg"
            s["ratio_mean_error"] = _ratio(head["mean"], s["mean"]) if head and peer else math.nan
            s["ratio_median_error"] = _ratio(head["median"], s["median"]) if head and peer else math.nan
            for t in time_threads:
                s[f"ratio_seconds_{t}"] = (
                    _ratio(pipe[f"median_seconds_{t}"], s[f"median_seconds_{t}"]) if pipe and peer else math.nan
                )
            out.append(s)
    return out


def _thread_diff(m_rows):
    """Max |angle difference| between runs with different thread counts, over common samples."""
    by = {}
    for r in m_rows:
        if r["status"] == "ok":
            by.setdefault((r["scene"], r["sample"]), {})[r["threads"]] = r["computed_rotation_deg"]
    diffs = []
    for angles in by.values():
        vals = list(angles.values())
        if len(vals) > 1:
            diffs.append(max(vals) - min(vals))
    return max(diffs) if diffs else math.nan


def _fmt(v, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, (int, np.integer)):
        return str(v)
    return f"{v:.{digits}f}"


def _fmt_ratio(v):
    if v is None or not math.isfinite(v):
        return ""
    return f"{v:.0f}" if v >= 10 else f"{v:.2f}" if v >= 0.1 else f"{v:.2g}"


def markdown_tables(summaries, time_threads, mdreg_note=None):
    """One markdown table per gt kind."""
    cols = ["method", "n", "fail", f">{GROSS_DEG:g} deg", "mean", "median", "p90", "max"]
    cols += [f"med s ({t} thr)" for t in time_threads]
    cols += [f"med cpu s ({time_threads[0]} thr)"]
    cols += ["1 vs 2 thr max dangle"] if len(time_threads) > 1 else []
    cols += ["MDv+/peer mean err", "MDv+/peer median err"]
    cols += [f"mdreg/peer s ({t} thr)" for t in time_threads]
    parts = []
    for gt in GT_KINDS:
        ss = [s for s in summaries if s["gt"] == gt]
        if not ss:
            continue
        title = {
            "exact": "exact ground truth (synthesised B)",
            "estimated": "estimated ground truth (real A/B pairs; reference includes the ICP-measured motion)",
            "mocap": "motion-capture ground truth (TUM RGB-D / ETH3D pairs; reference includes the measured motion)",
        }[gt]
        lines = [
            f"#### {title}: abs error (deg), seconds per sample",
            "",
            "| " + " | ".join(cols) + " |",
            "|" + "---|" * len(cols),
        ]
        for s in ss:
            bold = s["method"] in HIGHLIGHT
            name = f"**{s['method']}**" if bold else s["method"]
            vals = [
                name,
                _fmt(s["samples"]),
                _fmt(s["failures"]),
                _fmt(s["gross"]),
                _fmt(s["mean"]),
                _fmt(s["median"]),
                _fmt(s["p90"]),
                _fmt(s["max"]),
            ]
            vals += [_fmt(s[f"median_seconds_{t}"]) for t in time_threads]
            vals.append(_fmt(s[f"median_cpu_seconds_{time_threads[0]}"]))
            if len(time_threads) > 1:
                vals.append(_fmt(s["thread_max_diff_deg"], 4))
            vals += [_fmt_ratio(s["ratio_mean_error"]), _fmt_ratio(s["ratio_median_error"])]
            vals += [_fmt_ratio(s[f"ratio_seconds_{t}"]) for t in time_threads]
            lines.append("| " + " | ".join(vals) + " |")
        if mdreg_note:
            lines += ["", mdreg_note]
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def is_six_dof(row):
    """A row of a 6-DoF sample (any kind but rotation); rows without sample_kind are rotation rows."""
    return sample_kinds.is_six_dof(row.get("sample_kind", "rotation"))


def row_modality(row):
    """The modality of a row's matches, as mdreg's protocols see it: the row's own (peers), else by
    method (OpenCV 2D, Open3D 3D, mdreg's measures by their kind; MDv, MDv+, plugins and outside
    methods 'other')."""
    if row.get("modality") in metrics.MODALITIES:
        return row["modality"]
    m = row["method"]
    name = m[len("mdreg-") :] if m.startswith("mdreg-") else None
    if m.startswith("cv-") or name in MEASURES_2D:
        return "2d"
    if m.startswith("o3d-") or name in MEASURES_3D:
        return "3d"
    return "other"


def pair_records(rows):
    """The rows as mdreg.metrics PairRecord dicts (one scene per catalogue scene)."""
    return [metrics.pair_record(r, r["scene"], row_modality(r)) for r in rows]


def protocol_names():
    return [p["name"] for p in metrics.protocols()]


def protocol_summary(rows):
    """{'<protocol>.<column>': value} of every protocol of mdreg.metrics over one group of 6-DoF rows
    (one sample kind, gt kind and method): the same code as mdreg-eval's summary.csv."""
    pairs = pair_records(rows)
    out = {}
    for name in protocol_names():
        for column, value in metrics.summarize(name, pairs).items():
            out[f"{name}.{column}"] = value
    return out


ANGLE_BINS_DEG = (0.0, 5.0, 15.0, 25.0, 35.0, 180.0)  # viewpoint angle (geodesic, of T_gt); edges
# fall between the grid's angles (0, 10, 14.1, 20, 22.3, 28.2, 30, 31.6, 35.9, 42.2 deg)
OVERLAP_BINS = (0.0, 0.5, 0.7, 0.8, 0.9, 1.0)  # the last bin includes 1


def failure_reasons(rows, limit=3):
    """'reason (count); ...' of the failed rows, most frequent first."""
    counts = {}
    for r in rows:
        if r["status"] != "ok":
            counts[r["reason"] or "failed"] = counts.get(r["reason"] or "failed", 0) + 1
    top = sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    text = "; ".join(f"{k} ({v})" for k, v in top[:limit])
    return text + (f"; {len(top) - limit} other reason(s)" if len(top) > limit else "")


def view_summarise(rows, error_threads, time_threads, pipeline_seconds=None):
    """One summary per (gt, method) of the 6-DoF rows (give one kind's): eval/METRICS.md's per-measure metrics over
    the error_threads run (failures in the denominators), median seconds per sample of each run in
    time_threads, mean ir_gt and the failure reasons. pipeline_seconds as in summarise."""
    pipeline_seconds = pipeline_seconds or {}
    rows = [r for r in rows if is_six_dof(r)]
    out = []
    for gt in GT_KINDS:
        gt_rows = [r for r in rows if r["gt"] == gt]
        if not gt_rows:
            continue
        for m in method_order((r["method"] for r in gt_rows), measure_ids(gt_rows)):
            m_rows = [r for r in gt_rows if r["method"] == m]
            err_rows = [r for r in m_rows if r["threads"] == error_threads]
            s = {
                "gt": gt,
                "method": m,
                "family": m_rows[0]["family"],
                "modality": row_modality(m_rows[0]),
                "samples": len(err_rows),
                "failures": sum(r["status"] != "ok" for r in err_rows),
                "metrics_version": metrics.version,
            }
            s.update(protocol_summary(err_rows))
            ir = _finite([r.get("ir_gt") for r in err_rows])
            s["mean_ir_gt"] = float(np.mean(ir)) if ir else math.nan
            for t in time_threads:
                s[f"median_seconds_{t}"] = _median([r["seconds"] for r in m_rows if r["threads"] == t])
            s["failure_reasons"] = failure_reasons(err_rows)
            out.append(s)
        if pipeline_seconds:
            ids = {f"{r['scene']}/{r['sample']}" for r in gt_rows}
            s = {
                "gt": gt,
                "method": PIPELINE,
                "family": "mdreg",
                "samples": len(ids & set(next(iter(pipeline_seconds.values())))),
            }
            if s["samples"]:
                for t in time_threads:
                    per = pipeline_seconds.get(t, {})
                    s[f"median_seconds_{t}"] = _median([per[i] for i in ids if i in per])
                out.append(s)
    return out


def _fmt_mm(v):
    return "" if v is None or not math.isfinite(v) else f"{v * 1000:.1f}"


# The 3dmatch columns shown in their own tables (summary.csv has every column).
FMR_GRID_PREFIXES = {
    "fmr_tau2_": "FMR over tau2 (IR > tau2, tau1 = 0.1 m)",
    "fmr_tau1_": "FMR over tau1 (IR at tau1 > 0.05)",
}
SPLIT_PREFIXES = ("3dmatch_", "3dlomatch_")


def _protocol_tables(name):
    """[(title, columns)] of one protocol's markdown tables: its headline columns, and for 3dmatch
    also the FMR over tau2 and over tau1, and the split by overlap."""
    (p,) = [p for p in metrics.protocols() if p["name"] == name]
    cols = p["columns"]
    grids = {prefix: [c for c in cols if c.startswith(prefix)] for prefix in FMR_GRID_PREFIXES}
    split = [c for c in cols if c.startswith(SPLIT_PREFIXES)]
    gridded = {c for g in grids.values() for c in g}
    head = [c for c in cols if c not in gridded and c not in split]
    out = [(f"protocol {name}", head)]
    for prefix, grid in grids.items():
        if grid:
            out.append((f"protocol {name}: {FMR_GRID_PREFIXES[prefix]}", grid))
    if split:
        out.append((f"protocol {name}: 3DMatch (overlap >= 0.3) and 3DLoMatch (0.1-0.3) splits", split))
    return out


def _metric_cell(column, v):
    if column.endswith("_pairs"):
        return "" if v is None or not math.isfinite(v) else f"{v:.0f}"
    return _fmt_mm(v) if column.endswith("_m") else _fmt(v)


def _metric_header(column):
    return column[:-2] + "_mm" if column.endswith("_m") else column


def view_markdown(summaries, time_threads, note=None, kind="view"):
    """The 6-DoF summaries of one sample kind, per gt kind: a table of failures, best-K IR and
    seconds, then one table per protocol of mdreg.metrics with its columns (lengths in mm)."""
    base = ["method", "n", "fail", "mean IR gt (best-K)"] + [f"med s ({t} thr)" for t in time_threads] + ["failures"]
    parts = []
    for gt in GT_KINDS:
        ss = [s for s in summaries if s["gt"] == gt]
        if not ss:
            continue
        lines = [
            f"#### {kind} samples (6-DoF), {gt} ground truth: failures, seconds per sample",
            "",
            "| " + " | ".join(base) + " |",
            "|" + "---|" * len(base),
        ]
        for s in ss:
            name = f"**{s['method']}**" if s["method"] in HIGHLIGHT else s["method"]
            vals = [name, _fmt(s.get("samples"))]
            vals += ["", ""] if s["method"] == PIPELINE else [_fmt(s["failures"]), _fmt(s["mean_ir_gt"])]
            vals += [_fmt(s.get(f"median_seconds_{t}")) for t in time_threads]
            vals.append(s.get("failure_reasons", ""))
            lines.append("| " + " | ".join(vals) + " |")
        scored = [s for s in ss if s["method"] != PIPELINE]
        for protocol in protocol_names():
            for title, cols in _protocol_tables(protocol):
                counts = [s.get(f"{protocol}.{c}") for s in scored for c in cols if c.endswith("_pairs")]
                if counts and not any(v and math.isfinite(v) for v in counts):
                    continue  # a split table without a pair in any split (pair samples have no overlap)
                values = [s.get(f"{protocol}.{c}") for s in scored for c in cols]
                if not any(isinstance(v, float) and math.isfinite(v) for v in values):
                    # hpatches: its curve (every mutual nearest neighbour of all keypoints) is in
                    # mdreg-eval's results.h5 and summary.csv, not in the rows this report reads.
                    lines += ["", f"{title}: no method here has a value (eval/METRICS.md says what it needs)."]
                    continue
                lines += [
                    "",
                    f"#### {kind} samples, {gt} ground truth, {title} (eval/METRICS.md, metrics_version "
                    f"{metrics.version})",
                    "",
                    "| method | " + " | ".join(_metric_header(c) for c in cols) + " |",
                    "|---|" + "---|" * len(cols),
                ]
                for s in scored:
                    name = f"**{s['method']}**" if s["method"] in HIGHLIGHT else s["method"]
                    cells = [_metric_cell(c, s.get(f"{protocol}.{c}")) for c in cols]
                    lines.append(f"| {name} | " + " | ".join(cells) + " |")
        if note:
            lines += ["", note]
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n" if parts else ""


def _bin_label(lo, hi, last, fmt):
    return f"[{fmt(lo)}, {fmt(hi)}{']' if last else ')'}"


def bin_summary(rows):
    """pairs, failures, and the mdreg protocol's median RRE (over every estimate) and rr_1deg_2cm
    (mdreg.metrics) of a bin's rows."""
    m = metrics.summarize("mdreg", pair_records(rows))
    return {
        "pairs": len(rows),
        "failures": sum(r["status"] != "ok" for r in rows),
        "median_rre_deg": m["median_rre_all_deg"],
        "rr_1deg_2cm": m["rr_1deg_2cm"],
    }


def binned(rows, threads, key, edges):
    """{(gt, method): [(bin index, bin_summary of the rows in the bin)]}: rows of one run binned by
    row[key] (lo <= x < hi; the last bin includes its upper edge)."""
    out = {}
    sel = [r for r in rows if is_six_dof(r) and r["threads"] == threads]
    for gt in GT_KINDS:
        g = [r for r in sel if r["gt"] == gt]
        for m in method_order((r["method"] for r in g), measure_ids(g)):
            m_rows = [r for r in g if r["method"] == m]
            cells = []
            for i in range(len(edges) - 1):
                lo, hi, last = edges[i], edges[i + 1], i == len(edges) - 2
                b = [r for r in m_rows if lo <= r[key] < hi or (last and r[key] == hi)]
                cells.append((i, bin_summary(b)))
            out[(gt, m)] = cells
    return out


def binned_markdown(rows, threads, key, edges, title, fmt=lambda v: f"{v:g}", kind="view"):
    """Median RRE (deg) / rr_1deg_2cm per bin of row[key], one row per method, per gt kind; no
    table for a gt kind none of whose rows has a value in the bins (pairs have no overlap)."""
    table = binned(rows, threads, key, edges)
    labels = [_bin_label(edges[i], edges[i + 1], i == len(edges) - 2, fmt) for i in range(len(edges) - 1)]
    parts = []
    for gt in GT_KINDS:
        keys = [k for k in table if k[0] == gt]
        if not keys:
            continue
        counts = [table[keys[0]][i][1]["pairs"] for i in range(len(labels))]
        keep = [i for i, c in enumerate(counts) if c]
        if not keep:
            continue
        lines = [
            f"#### {kind} samples, {gt} ground truth: median RRE (deg) / RR 1deg/2cm by {title}",
            "",
            "| method | " + " | ".join(f"{labels[i]} (n={counts[i]})" for i in keep) + " |",
            "|---|" + "---|" * len(keep),
        ]
        for k in keys:
            cells = table[k]
            vals = []
            for i in keep:
                ps = cells[i][1]
                vals.append(
                    f"{_fmt(ps['median_rre_deg'])} / {_fmt(ps['rr_1deg_2cm'], 2)}"
                    + (f" ({ps['failures']} fail)" if ps["failures"] else "")
                )
            name = f"**{k[1]}**" if k[1] in HIGHLIGHT else k[1]
            lines.append(f"| {name} | " + " | ".join(vals) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n" if parts else ""


def plot_view(path, rows, threads, title, dpi=90):
    """Median RRE against viewpoint angle bins and overlap bins, one line per method (log y); no
    overlap panels when no row has an overlap (pair samples)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = [g for g in GT_KINDS if any(r["gt"] == g for r in rows if is_six_dof(r))]
    if not kinds:
        return False
    panels = [("view_angle_deg", ANGLE_BINS_DEG, "viewpoint angle (deg, bin centre)")]
    if any(math.isfinite(r.get("overlap", math.nan)) for r in rows if is_six_dof(r)):
        panels.append(("overlap", OVERLAP_BINS, "overlap (bin centre)"))
    fig, axes = plt.subplots(len(kinds), len(panels), figsize=(6.5 * len(panels), 4.8 * len(kinds)), squeeze=False)
    floor = 1e-3
    cmap = plt.get_cmap("tab20")
    for row_axes, gt in zip(axes, kinds):
        for ax, (key, edges, xlabel) in zip(row_axes, panels):
            table = {k: v for k, v in binned(rows, threads, key, edges).items() if k[0] == gt}
            for i, ((_, m), cells) in enumerate(table.items()):
                xs, ys = [], []
                for j, ps in cells:
                    if ps["pairs"] and math.isfinite(ps["median_rre_deg"]):
                        hi = min(edges[j + 1], 50.0) if key == "view_angle_deg" else edges[j + 1]
                        xs.append((edges[j] + hi) / 2)
                        ys.append(max(ps["median_rre_deg"], floor))
                style = (
                    dict(color="black" if m == "mdreg-MDv" else "crimson", lw=3, marker="o")
                    if m in HIGHLIGHT
                    else dict(color="0.6", lw=0.9, ls=":")
                    if m.startswith("mdreg-")
                    else dict(color=cmap(i % 20), lw=1.3, marker=".", ls="--" if m.startswith("o3d-") else "-")
                )
                ax.plot(xs, ys, label=m, **style)
            _label_axes(ax, xlabel, "median RRE (deg)", f"{gt} ground truth, {threads} thread")
    _finish(fig, axes, title, path, dpi, 0.84 if len(panels) == 2 else 0.7)
    return True


JSON_COLUMNS = ("details", "bestk_fraction_px", "ir_mutual_tau1")


def write_rows_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(ROW_COLUMNS)
        for r in rows:
            w.writerow(
                [
                    json.dumps(r.get(c, {} if c == "details" else [])) if c in JSON_COLUMNS else _csv_value(r.get(c))
                    for c in ROW_COLUMNS
                ]
            )


def _csv_value(v):
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    return "" if v is None else v


def write_summary_csv(path, summaries):
    if not summaries:
        return
    keys = list(dict.fromkeys(k for s in summaries for k in s))
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for s in summaries:
            w.writerow([_csv_value(s.get(k)) for k in keys])


def curves(rows, threads, gt):
    """{method: (rotations, median abs error over scenes, failures)} of one run and gt kind (the
    median: a single gross failure would otherwise hide every other difference)."""
    out = {}
    sel = [r for r in rows if r["threads"] == threads and r["gt"] == gt]
    for m in method_order((r["method"] for r in sel), measure_ids(sel)):
        by_rot = {}
        for r in sel:
            if r["method"] == m:
                by_rot.setdefault(r["rotation_deg"], []).append(r)
        rots = sorted(by_rot)
        means = [error_stats([r["abs_error_deg"] for r in by_rot[x] if r["status"] == "ok"])["median"] for x in rots]
        fails = [sum(r["status"] != "ok" for r in by_rot[x]) for x in rots]
        out[m] = (rots, means, fails)
    return out


def plot(path, rows, threads, title, dpi=90):
    """Median abs error (over scenes) against rotation, one line per method, MDv and MDv+ thick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = [g for g in GT_KINDS if any(r["gt"] == g for r in rows)]
    fig, axes = plt.subplots(1, len(kinds), figsize=(7.5 * len(kinds), 5.2), squeeze=False)
    floor = 1e-4  # a log axis cannot show 0
    peer_cmap = plt.get_cmap("tab20")
    for ax, gt in zip(axes[0], kinds):
        cs = curves(rows, threads, gt)
        peers = [m for m in cs if not m.startswith("mdreg-")]
        for m, (rots, means, fails) in cs.items():
            y = [max(v, floor) if math.isfinite(v) else np.nan for v in means]
            if m in HIGHLIGHT:
                style = dict(color="black" if m == "mdreg-MDv" else "crimson", lw=3.0, zorder=5, marker="o", ms=5)
            elif m.startswith("mdreg-"):
                style = dict(color="0.6", lw=0.9, ls=":", zorder=2)
            else:
                i = peers.index(m)
                style = dict(
                    color=peer_cmap(i % 20),
                    lw=1.3,
                    zorder=3,
                    ls="--" if m.startswith("o3d-") else "-." if m.startswith("outside-") else "-",
                )
            ax.plot(rots, y, label=m, **style)
        n_scenes = len({r["scene"] for r in rows if r["gt"] == gt})
        _label_axes(
            ax,
            "rotation (deg)",
            "median abs error over scenes (deg)",
            f"{gt} ground truth ({n_scenes} scene(s), {threads} thread)",
        )
    _finish(fig, axes, title, path, dpi, 0.87)


def _label_axes(ax, xlabel, ylabel, title):
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)


def _finish(fig, axes, title, path, dpi, right):
    """The legend of the first panel at the right, the title, and the PNG written."""
    import matplotlib.pyplot as plt

    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, right, 0.95))
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
