"""A self-contained HTML report (images embedded) and its Markdown twin from a results directory.

Sections: provenance and configuration, the summary table (per gt kind and measure), the charts of
``mdreg.plot``, and for every sample the report's Figure-10 table: ``DescID ComputedRot EstError
InlierRate ObjFuncEstErr ObjFuncRot numVotes`` sorted by error, where the ObjFunc columns and
numVotes are MDv's (the report's layout), followed by MDv's vote clusters when recorded.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from typing import Any, Dict, List, Sequence

import numpy as np

from .plot import plot_results
from .results import Results


def _num(v: Any, digits: int = 3) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return "n/a" if math.isnan(f) else f"{f:.{digits}f}"


def _flatten(config: Any, prefix: str = "") -> List[tuple]:
    if isinstance(config, dict):
        out = []
        for k in sorted(config):
            out += _flatten(config[k], f"{prefix}.{k}" if prefix else str(k))
        return out
    return [(prefix, json.dumps(config) if not isinstance(config, str) else config)]


def outside_sources(results: Results) -> List[tuple]:
    """("outside NAME (id N)", "FILE (sha256 ...)") for each outside method (mdreg score), in id order."""
    seen: Dict[int, tuple] = {}
    for i, d in enumerate(results.details):
        if isinstance(d, dict) and d.get("source") == "outside":
            mid = int(results.rows["measure_id"][i])
            seen.setdefault(
                mid,
                (
                    f"outside {results.rows['measure'][i]} (id {mid})",
                    f"{d.get('estimates_file', '?')} (sha256 {d.get('sha256', '?')})",
                ),
            )
    return [seen[k] for k in sorted(seen)]


# Each protocol's headline columns under the protocol's name (eval/METRICS.md); a version-1
# summary has the mdreg ones under their new names too (mdreg.results.with_v2_names).
_METRIC_COLUMNS = (
    ("mdreg.mean_rre_all_deg", "mdreg mean RRE, all (deg)", 4),
    ("mdreg.mean_rte_all_m", "mdreg mean RTE, all (m)", 4),
    ("mdreg.rr_1deg_2cm", "mdreg RR 1deg/2cm", 3),
    ("mdreg.rr_exact_rmse_20cm", "mdreg RR exact RMSE<0.2m", 3),
    ("mdreg.rot_acc_10deg", "mdreg rot. acc. 10deg", 3),
    ("mdreg.fmr_bestk", "mdreg FMR best-K", 3),
    ("mdreg.mma_bestk_3px", "mdreg MMA best-K 3px", 3),
    ("auc.auc_5deg", "auc AUC@5", 3),
    ("auc.auc_10deg", "auc AUC@10", 3),
    ("auc.auc_20deg", "auc AUC@20", 3),
    ("imc.maa_10deg", "imc mAA@10", 3),
    ("3dmatch.rr", "3dmatch RR", 3),
    ("3dmatch.median_rre_deg", "3dmatch median RRE (deg)", 4),
    ("3dmatch.median_rte_m", "3dmatch median RTE (m)", 4),
)


def summary_table(results: Results) -> tuple:
    s = results.summary
    metrics = [c for c in _METRIC_COLUMNS if c[0] in s]  # results written before the 6-DoF metrics lack them
    header = (
        (["kind"] if "kind" in s else [])
        + [
            "gt",
            "id",
            "measure",
            "samples",
            "failures",
            "mean |err| (deg)",
            "median (deg)",
            "p90 (deg)",
            "max (deg)",
            "mean inlier rate",
            "median time (s)",
        ]
        + [c[1] for c in metrics]
    )
    body = []
    for i in range(len(s["measure"])):
        body.append(
            ([s["kind"][i]] if "kind" in s else [])
            + [
                s["gt"][i],
                str(int(s["measure_id"][i])),
                s["measure"][i],
                str(int(s["samples"][i])),
                str(int(s["failures"][i])),
            ]
            + [
                _num(s[c][i], 4)
                for c in ("mean_abs_error_deg", "median_abs_error_deg", "p90_abs_error_deg", "max_abs_error_deg")
            ]
            + [_num(s["mean_inlier_rate"][i], 3), _num(s["median_seconds"][i], 3)]
            + [_num(s[c][i], d) for c, _, d in metrics]
        )
    return header, body


def _clusters(details: Dict[str, Any]) -> List[str]:
    clusters = details.get("clusters") if isinstance(details, dict) else None
    if not isinstance(clusters, list):
        return []
    winner = details.get("winner", -1)
    lines = []
    for k, c in enumerate(clusters):
        if not isinstance(c, dict):
            lines.append(f"cluster {k}: {json.dumps(c)}")
            continue
        mean = c.get("mean_deg", c.get("rotation_deg", c.get("mean")))
        members = c.get("member_names") or c.get("measures") or c.get("members") or c.get("votes") or []
        extra = {
            key: v
            for key, v in c.items()
            if key not in ("mean_deg", "rotation_deg", "mean", "measures", "votes", "members", "member_names")
        }
        text = (
            "winner " if k == winner else ""
        ) + f"cluster {k}: mean {_num(mean, 3)} deg, {len(members) if isinstance(members, list) else '?'} votes"
        if members:
            text += f" ({', '.join(str(m) for m in members)})"
        if extra:
            text += f" {json.dumps(extra, sort_keys=True)}"
        lines.append(text)
    return lines


def sample_tables(results: Results) -> List[Dict[str, Any]]:
    """Figure-10 tables, one per sample: {id, gt, rotation_deg, header, rows, clusters}."""
    rows = results.rows
    out = []
    header = ["DescID", "ComputedRot", "EstError", "InlierRate", "ObjFuncEstErr", "ObjFuncRot", "numVotes", "status"]
    for sid in results.sample_ids:
        scene, sample = sid.split("/", 1)
        idx = np.flatnonzero((rows["scene"] == scene) & (rows["sample"] == sample))
        mdv = [i for i in idx if rows["measure"][i] == "MDv"]
        obj_err = obj_rot = votes = float("nan")
        clusters: List[str] = []
        if mdv:
            i = mdv[0]
            obj_err, obj_rot, votes = rows["abs_error_deg"][i], rows["computed_rotation_deg"][i], rows["inliers"][i]
            if results.details:
                clusters = _clusters(results.details[i])

        def key(i):
            e = rows["abs_error_deg"][i]
            return (rows["status"][i] != "ok", e if np.isfinite(e) else math.inf, rows["measure_id"][i])

        table = []
        for i in sorted(idx, key=key):
            fused = rows["measure"][i] in ("MDv", "MDv+")
            table.append(
                [
                    f"{rows['measure'][i]} ({int(rows['measure_id'][i])})",
                    _num(rows["computed_rotation_deg"][i]),
                    _num(rows["abs_error_deg"][i]),
                    "n/a" if fused else _num(rows["inlier_rate"][i]),
                    _num(obj_err),
                    _num(obj_rot),
                    "n/a" if not mdv else str(int(votes)),
                    rows["status"][i] + (f": {rows['reason'][i]}" if rows["reason"][i] else ""),
                ]
            )
        out.append(
            dict(
                id=sid,
                gt=rows["gt"][idx[0]],
                rotation_deg=float(rows["rotation_deg"][idx[0]]),
                reference_angle_deg=float(rows["reference_angle_deg"][idx[0]]),
                header=header,
                rows=table,
                clusters=clusters,
            )
        )
    return out


def _md_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    esc = lambda s: str(s).replace("|", "\\|")
    lines = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in body]
    return "\n".join(lines)


def _html_table(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in header)
    b = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in body)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


_CSS = """body{font-family:sans-serif;margin:2em;max-width:1500px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:13px}
th,td{border:1px solid #bbb;padding:3px 7px;text-align:right}th{background:#e8eef5}
td:first-child,th:first-child{text-align:left}img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}
code,pre{font-size:12px}details{margin-bottom:1em}h2{border-bottom:2px solid #345;padding-bottom:3px}"""


def write_report(results: "Results | str", out_dir: str) -> Dict[str, str]:
    """Writes report.html (self-contained), report.md and the charts (plots/) into ``out_dir``."""
    if not isinstance(results, Results):
        results = Results(results)
    os.makedirs(out_dir, exist_ok=True)
    charts = plot_results(results, os.path.join(out_dir, "plots"))
    title = "mdreg evaluation report"
    prov = [
        ("results", results.path),
        ("catalogue", results.catalogue_path or "n/a"),
        ("catalogue_id", results.catalogue_id or "n/a"),
        ("tool_version", results.tool_version or "n/a"),
        ("created_utc", results.created_utc or "n/a"),
        ("samples", str(len(results.sample_ids))),
        ("rows", str(len(results))),
        ("measures", ", ".join(results.measures)),
    ]
    prov += outside_sources(results)
    config = _flatten(results.config)
    s_header, s_body = summary_table(results)
    samples = sample_tables(results)

    md = [
        f"# {title}",
        "",
        _md_table(["", "value"], prov),
        "",
        "## Summary",
        "Absolute in-plane rotation errors over the ok rows and the standard metrics of eval/METRICS.md, per sample kind and ground-truth kind (never pooled).",
        "",
        _md_table(s_header, s_body),
        "",
        "## Charts",
        "",
    ]
    for name, paths in charts.items():
        md.append(f"![{name}](plots/{os.path.basename(paths[0])})")
        md.append("")
    md += [
        "## Per-sample tables (the report's Figure 10)",
        "EstError is |computed - reference| in degrees; ObjFuncEstErr, ObjFuncRot and numVotes are MDv's.",
        "",
    ]
    for t in samples:
        md += [
            f"### {t['id']} ({t['gt']} ground truth, rotation {t['rotation_deg']:g} deg, "
            f"reference {t['reference_angle_deg']:.3f} deg)",
            "",
            _md_table(t["header"], t["rows"]),
            "",
        ]
        if t["clusters"]:
            md += ["MDv vote clusters:", ""] + [f"- {c}" for c in t["clusters"]] + [""]
    md += ["## Configuration", "", _md_table(["key", "value"], config) if config else "(not recorded)", ""]

    parts = [
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{title}</title>"
        f"<style>{_CSS}</style></head><body><h1>{title}</h1>",
        _html_table(["", "value"], prov),
        "<h2>Summary</h2><p>Absolute in-plane rotation errors over the ok rows and the standard metrics of "
        "eval/METRICS.md, per sample kind and ground-truth kind (never pooled).</p>",
        _html_table(s_header, s_body),
        "<h2>Charts</h2>",
    ]
    for name, paths in charts.items():
        with open(paths[0], "rb") as f:
            data = base64.b64encode(f.read()).decode("ascii")
        parts.append(
            f"<figure><img alt='{html.escape(name)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{html.escape(name)}</figcaption></figure>"
        )
    parts.append(
        "<h2>Per-sample tables (the report's Figure 10)</h2><p>EstError is |computed - reference| in "
        "degrees; ObjFuncEstErr, ObjFuncRot and numVotes are MDv's.</p>"
    )
    for t in samples:
        parts.append(
            f"<h3>{html.escape(t['id'])} ({t['gt']} ground truth, rotation {t['rotation_deg']:g} deg, "
            f"reference {t['reference_angle_deg']:.3f} deg)</h3>"
        )
        parts.append(_html_table(t["header"], t["rows"]))
        if t["clusters"]:
            parts.append(
                "<p>MDv vote clusters:</p><ul>" + "".join(f"<li>{html.escape(c)}</li>" for c in t["clusters"]) + "</ul>"
            )
    parts.append("<h2>Configuration</h2>")
    parts.append(_html_table(["key", "value"], config) if config else "<p>(not recorded)</p>")
    parts.append("</body></html>")

    html_path, md_path = os.path.join(out_dir, "report.html"), os.path.join(out_dir, "report.md")
    with open(html_path, "w", encoding="utf-8") as f:
        f.write("\n".join(parts))
    with open(md_path, "w", encoding="utf-8") as f:
        f.write("\n".join(md))
    return {"html": html_path, "markdown": md_path, "plots": os.path.join(out_dir, "plots")}
