"""The 2014 report's charts from a results directory, as PNG and SVG.

- ``error_2d_<gt>``: absolute rotation error per simulated rotation, 2D measures with MDv and MDv+
  (the report's Figure 12);
- ``error_3d_<gt>``: the same for the 3D measures with MDv and MDv+ (Figure 11);
- ``inlier_rate_<gt>``: inlier rate per rotation for every estimator (MDv/MDv+ excluded: their
  "inliers" are votes);
- ``error_outside_<gt>``: the same for outside methods (``mdreg score``, ids from 1000) with MDv and
  MDv+, when the results hold any;
- ``timing``: seconds per sample for each measure (median bar, 10th-90th percentile whisker).

Measures are taken by the names in the rows: descriptor plugins (ids from 100) join the 2D or 3D
charts by the modality the configuration records for them (``config["plugins"]``).

Exact and estimated ground truth are never pooled: one chart each. Bars show the mean absolute error
over the samples at that rotation, whiskers their minimum and maximum; failed estimates are marked
with an x at the bottom of the axis.
"""

from __future__ import annotations

import os
from typing import Dict, List, Sequence

import numpy as np

from .results import MEASURES, MEASURES_2D, MEASURES_3D, MEASURES_FUSED, Results

FIRST_OUTSIDE_ID = 1000  # mdreg score's ids (python/mdreg/score.py)
# One colour per built-in measure, the same in every chart (tab20 has enough distinct hues).
_COLOURS = {
    m: c
    for m, c in zip(
        MEASURES,
        (
            "#1f77b4",
            "#aec7e8",
            "#ff7f0e",
            "#ffbb78",
            "#2ca02c",
            "#98df8a",
            "#17becf",
            "#9467bd",
            "#8c564b",
            "#c49c94",
            "#d62728",
            "#000000",
        ),
    )
}
# Plugins and outside methods take these in id order (none of them is a built-in's colour).
_EXTRA_COLOURS = (
    "#e377c2",
    "#bcbd22",
    "#7f7f7f",
    "#393b79",
    "#637939",
    "#8c6d31",
    "#843c39",
    "#7b4173",
    "#f7b6d2",
    "#dbdb8d",
    "#9edae5",
    "#c5b0d5",
    "#ff9896",
    "#5254a3",
    "#b5cf6b",
    "#e7ba52",
)


def measure_groups(results: Results) -> Dict[str, List[str]]:
    """Names of the measures present, in id order, by group: "2D", "3D", "fused", "outside" and
    "other" (a plugin whose modality the configuration does not record)."""
    recorded = {}
    plugins = results.config.get("plugins") if isinstance(results.config, dict) else None
    for p in plugins if isinstance(plugins, list) else []:
        if isinstance(p, dict) and p.get("modality") in ("2D", "3D"):
            recorded[str(p.get("name"))] = p["modality"]
    groups: Dict[str, List[str]] = {"2D": [], "3D": [], "fused": [], "outside": [], "other": []}
    for mid, name in results.measure_names.items():
        if name in MEASURES_2D or (name not in MEASURES and recorded.get(name) == "2D"):
            groups["2D"].append(name)
        elif name in MEASURES_3D or (name not in MEASURES and recorded.get(name) == "3D"):
            groups["3D"].append(name)
        elif name in MEASURES_FUSED:
            groups["fused"].append(name)
        elif mid >= FIRST_OUTSIDE_ID:
            groups["outside"].append(name)
        else:
            groups["other"].append(name)
    return groups


def measure_colours(results: Results) -> Dict[str, str]:
    """{name: colour}: the built-ins' fixed colours, then the others' in id order."""
    colours, k = {}, 0
    for name in results.measure_names.values():
        if name in _COLOURS:
            colours[name] = _COLOURS[name]
        else:
            colours[name] = _EXTRA_COLOURS[k % len(_EXTRA_COLOURS)]
            k += 1
    return colours


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams["svg.fonttype"] = "none"  # text stays text in the SVG: searchable, smaller
    return plt


def _save(fig, out_dir: str, name: str) -> List[str]:
    paths = []
    for ext in ("png", "svg"):
        path = os.path.join(out_dir, f"{name}.{ext}")
        fig.savefig(path, dpi=110, bbox_inches="tight")
        paths.append(path)
    return paths


def _rotations(results: Results, gt: str) -> np.ndarray:
    rows = results.rows
    r = np.unique(rows["rotation_deg"][rows["gt"] == gt])
    return r[np.isfinite(r)]  # view samples have no in-plane rotation


# Bins of the view charts: the ground truth's geodesic angle (deg) and the overlap (fraction).
VIEW_ANGLE_BINS = (0, 5, 10, 15, 20, 25, 30, 35, 45, 60, 90, 180)
OVERLAP_BINS = (0.0, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


def _view_chart(
    results: Results, column: str, bins: Sequence[float], xlabel: str, out_dir: str, name: str
) -> List[str]:
    """Registration recall (1 deg, 2 cm) and median RRE of every measure against a view sample
    property (eval/METRICS.md; a failure counts as not registered and is left out of the median)."""
    rows = results.rows
    if "kind" not in rows or column not in rows or "rre_deg" not in rows:
        return []
    view = rows["kind"] == "view"
    if not np.any(view):
        return []
    plt = _pyplot()
    colours, groups = measure_colours(results), measure_groups(results)
    edges = np.asarray(bins, dtype=float)
    value = rows[column]
    which = np.digitize(value, edges[1:-1])  # bin index of every row
    used = sorted(set(int(b) for b in which[view & np.isfinite(value)]))
    if not used:
        return []
    centres = [(edges[b] + edges[b + 1]) / 2 for b in used]
    labels = [f"{edges[b]:g}-{edges[b + 1]:g}" for b in used]
    fig, (ax_rr, ax_err) = plt.subplots(1, 2, figsize=(13.0, 5.0))
    for m in results.measures:
        sel = view & (rows["measure"] == m)
        if not np.any(sel):
            continue
        rr, med = [], []
        for b in used:
            inb = sel & (which == b) & np.isfinite(value)
            rre, rte = rows["rre_deg"][inb], rows["rte_m"][inb]
            rr.append(float(np.mean((rre <= 1.0) & (rte <= 0.02))) if np.any(inb) else np.nan)
            ok = rre[np.isfinite(rre)]
            med.append(float(np.median(ok)) if len(ok) else np.nan)
        style = "-" if m in groups["2D"] else ("-." if m in groups["fused"] else "--")
        ax_rr.plot(centres, rr, style, marker="o", markersize=3.5, color=colours[m], label=m)
        ax_err.plot(centres, med, style, marker="o", markersize=3.5, color=colours[m], label=m)
    for ax in (ax_rr, ax_err):
        ax.set_xticks(centres)
        ax.set_xticklabels(labels, rotation=30)
        ax.set_xlabel(xlabel)
        ax.grid(True, alpha=0.3)
    ax_rr.set_ylim(-0.02, 1.02)
    ax_rr.set_ylabel("registration recall (RRE <= 1 deg and RTE <= 2 cm)")
    ax_err.set_yscale("log")
    ax_err.set_ylabel("median RRE over the ok rows (deg, log)")
    fig.suptitle(
        f"View samples ({int(np.sum(view & (rows['measure'] == results.measures[0])))} per measure): "
        "solid 2D, dashed 3D, dash-dot fused"
    )
    ax_err.legend(ncol=1, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    paths = _save(fig, out_dir, name)
    plt.close(fig)
    return paths


def _error_chart(results: Results, gt: str, measures: Sequence[str], title: str, out_dir: str, name: str):
    plt = _pyplot()
    rows = results.rows
    colours = measure_colours(results)
    present = [m for m in measures if np.any((rows["measure"] == m) & (rows["gt"] == gt))]
    if not present:
        return []
    rotations = _rotations(results, gt)
    width = 0.8 / len(present)
    fig, ax = plt.subplots(figsize=(min(15.0, max(8.0, 0.12 * len(rotations) * len(present) + 3)), 5.0))
    floor = 1e-4  # deg: where a zero error (or a failure marker) is drawn on the log axis
    for k, m in enumerate(present):
        means, lo, hi, failed_x = [], [], [], []
        for i, rot in enumerate(rotations):
            sel = (rows["measure"] == m) & (rows["gt"] == gt) & (rows["rotation_deg"] == rot)
            ok = sel & (rows["status"] == "ok")
            err = rows["abs_error_deg"][ok]
            err = err[np.isfinite(err)]
            if np.any(sel & ~ok):
                failed_x.append(i + (k - (len(present) - 1) / 2) * width)
            if len(err):
                mean = max(float(err.mean()), floor)
                means.append(mean)
                lo.append(max(0.0, mean - max(float(err.min()), floor)))
                hi.append(max(0.0, float(err.max()) - mean))
            else:
                means.append(np.nan), lo.append(0.0), hi.append(0.0)
        x = np.arange(len(rotations)) + (k - (len(present) - 1) / 2) * width
        bold = m in MEASURES_FUSED
        ax.bar(
            x,
            means,
            width,
            color=colours[m],
            label=m,
            edgecolor="black" if bold else "none",
            linewidth=0.6,
            yerr=[lo, hi],
            error_kw=dict(elinewidth=0.6, capsize=1.5, ecolor="#444444"),
        )
        if failed_x:
            ax.plot(failed_x, [floor * 1.3] * len(failed_x), "x", color=colours[m], markersize=6, markeredgewidth=1.5)
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(rotations)))
    ax.set_xticklabels([f"{r:g}" for r in rotations])
    ax.set_xlabel("simulated rotation about the optical axis (deg)")
    ax.set_ylabel("absolute rotation error (deg, log scale)")
    samples_per_rot = len({(s, n) for s, n, g in zip(rows["scene"], rows["sample"], rows["gt"]) if g == gt})
    ax.set_title(f"{title}: {gt} ground truth, {samples_per_rot} samples (bar: mean, whisker: min-max, x: failed)")
    ax.grid(True, axis="y", which="major", alpha=0.3)
    ax.legend(ncol=min(len(present), 7), loc="upper center", bbox_to_anchor=(0.5, -0.13), frameon=False)
    paths = _save(fig, out_dir, name)
    plt.close(fig)
    return paths


def _inlier_chart(results: Results, gt: str, out_dir: str) -> List[str]:
    plt = _pyplot()
    rows = results.rows
    colours, groups = measure_colours(results), measure_groups(results)
    # Estimators with inlier rates: not the votes (MDv, MDv+) nor outside methods (no correspondences).
    measures = [
        m
        for m in results.measures
        if m not in groups["fused"] + groups["outside"]
        and np.any((rows["measure"] == m) & (rows["gt"] == gt) & np.isfinite(rows["inlier_rate"]))
    ]
    if not measures:
        return []
    rotations = _rotations(results, gt)
    fig, ax = plt.subplots(figsize=(9.0, 5.0))
    for m in measures:
        ys = []
        for rot in rotations:
            ok = (rows["measure"] == m) & (rows["gt"] == gt) & (rows["rotation_deg"] == rot) & (rows["status"] == "ok")
            r = rows["inlier_rate"][ok]
            ys.append(float(np.mean(r)) if len(r) else np.nan)
        style = "-" if m in groups["2D"] else "--"
        ax.plot(rotations, ys, style, marker="o", markersize=3.5, color=colours[m], label=m)
    ax.set_xlabel("simulated rotation about the optical axis (deg)")
    ax.set_ylabel("inlier rate (inliers / correspondences)")
    ax.set_ylim(0, 1)
    ax.set_title(f"RANSAC inlier rate: {gt} ground truth (solid: 2D, dashed: 3D; mean over samples)")
    ax.grid(True, alpha=0.3)
    ax.legend(ncol=5, loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False)
    paths = _save(fig, out_dir, f"inlier_rate_{gt}")
    plt.close(fig)
    return paths


def _timing_chart(results: Results, out_dir: str) -> List[str]:
    plt = _pyplot()
    rows = results.rows
    colours = measure_colours(results)
    # Measures with a time (outside methods have none: mdreg did not run them).
    measures = [m for m in results.measures if np.any((rows["measure"] == m) & np.isfinite(rows["seconds"]))]
    if not measures:
        return []
    med, lo, hi = [], [], []
    for m in measures:
        s = rows["seconds"][rows["measure"] == m] * 1000.0
        s = s[np.isfinite(s)]
        q10, q50, q90 = np.percentile(s, [10, 50, 90]) if len(s) else (np.nan,) * 3
        med.append(q50), lo.append(q50 - q10), hi.append(q90 - q50)
    fig, ax = plt.subplots(figsize=(8.0, 0.42 * len(measures) + 1.6))
    y = np.arange(len(measures))
    ax.barh(y, med, xerr=[lo, hi], color=[colours[m] for m in measures], error_kw=dict(elinewidth=0.7, capsize=2))
    ax.set_yticks(y)
    ax.set_yticklabels(measures)
    ax.invert_yaxis()
    for yi, v, up in zip(y, med, hi):
        if np.isfinite(v):
            ax.annotate(
                f"{v:.0f} ms" if v >= 10 else f"{v:.2g} ms",
                (v + (up if np.isfinite(up) else 0), yi),
                xytext=(4, -4),
                textcoords="offset points",
                fontsize=8,
            )
    ax.set_xlabel("wall time per sample (ms; bar: median, whisker: 10th-90th percentile)")
    ax.set_title(
        f"Time per measure over {len(results.sample_ids)} samples "
        "(work shared by several measures is not counted twice)"
    )
    ax.grid(True, axis="x", alpha=0.3)
    paths = _save(fig, out_dir, "timing")
    plt.close(fig)
    return paths


def plot_results(results: "Results | str", out_dir: str) -> Dict[str, List[str]]:
    """Writes every chart into ``out_dir``; returns {chart name: [png, svg]}."""
    if not isinstance(results, Results):
        results = Results(results)
    os.makedirs(out_dir, exist_ok=True)
    charts: Dict[str, List[str]] = {}
    groups = measure_groups(results)
    for gt in ("exact", "estimated"):
        if not np.any(results.rows["gt"] == gt) or not len(_rotations(results, gt)):
            continue  # no in-plane samples of this gt kind (view samples have their own charts)
        for name, measures, title in (
            (f"error_2d_{gt}", groups["2D"] + groups["fused"], "2D measures with MDv and MDv+"),
            (f"error_3d_{gt}", groups["3D"] + groups["fused"], "3D measures with MDv and MDv+"),
            (
                f"error_outside_{gt}",
                groups["outside"] + groups["other"] + groups["fused"],
                ("Outside methods" if not groups["other"] else "Outside methods and other measures")
                + " with MDv and MDv+",
            ),
        ):
            if name.startswith("error_outside") and not groups["outside"] + groups["other"]:
                continue
            paths = _error_chart(results, gt, measures, title, out_dir, name)
            if paths:
                charts[name] = paths
        paths = _inlier_chart(results, gt, out_dir)
        if paths:
            charts[f"inlier_rate_{gt}"] = paths
    for name, column, bins, label in (
        (
            "view_vs_angle",
            "view_angle_deg",
            VIEW_ANGLE_BINS,
            "viewpoint change: geodesic angle of the ground truth (deg)",
        ),
        ("view_vs_overlap", "overlap", OVERLAP_BINS, "overlap: fraction of A's valid pixels visible"),
    ):
        paths = _view_chart(results, column, bins, label, out_dir, name)
        if paths:
            charts[name] = paths
    paths = _timing_chart(results, out_dir)
    if paths:
        charts["timing"] = paths
    return charts
