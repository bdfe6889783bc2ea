"""``python -m mdreg`` (also the ``mdreg`` console script): batch, score, plot and report."""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import threading
from typing import List, Optional, Tuple

from .errors import Error


def shown_dir(path: str) -> str:
    """A directory as the user gave it, without trailing slashes ("mine/" -> "mine"), for printing."""
    text = str(path)
    return text.rstrip("/") or text[:1]


def sample_kinds() -> List[str]:
    """The catalogue schema's sample kinds (dataset/schema/catalogue.json), for --kind."""
    from .catalogue import schema_table

    return list(schema_table()["sample"]["kind"]["kinds"])


def _angles(text: str) -> List[float]:
    try:
        return [float(a) for a in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of angles (deg)") from None


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _batch(args: argparse.Namespace) -> int:
    from .batch import SampleFilter, run_batch

    # TERM ends a batch as Ctrl-C does: finished samples kept, the cluster closed (and with it every
    # plugin worker, even one inside a call that never returns), exit 130.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)

    settings = list(args.set)
    if args.measures:
        settings.append(f"run.measures={args.measures}")
    if args.seed is not None:
        settings.append(f"run.random_seed={args.seed}")
    if args.exclude_from_fusion:
        settings.append(f"run.fusion_exclude={args.exclude_from_fusion}")
    report = run_batch(
        args.catalogues,
        args.out,
        scheduler=args.scheduler,
        workers=args.workers,
        threads=args.threads,
        config_file=args.config,
        settings=settings,
        progress=not args.no_progress,
        command_line=" ".join(["mdreg"] + sys.argv[1:]),
        plugins2d=args.plugin2d,
        plugins3d=args.plugin3d,
        plugins=args.plugin,
        sample_filter=SampleFilter(scene=args.scene, kind=args.kind, rotations=tuple(args.rotations), limit=args.limit),
        protocols=args.protocol,
    )
    rate = report.evaluated / report.seconds if report.seconds > 0 else 0.0
    print(
        f"mdreg batch: {report.evaluated} evaluated, {report.skipped} already done, "
        f"{len(report.failed)} failed in {report.seconds:.1f} s ({rate:.2f} samples/s)"
    )
    if report.task_seconds:
        print(f"  median seconds per sample in a worker: {statistics.median(report.task_seconds):.3f}")
    for sid, why in report.failed.items():
        print(f"  failed {sid}: {why}", file=sys.stderr)
    for out in report.outputs:
        print(f"  results: {out}/results.csv, {out}/summary.csv, {out}/results.h5, {out}/config.toml")
    if report.failed:
        print("  rerun the same command to retry the failed samples (finished ones are kept)", file=sys.stderr)
        return 1
    return 0


_RESULT_FILES = ("results.h5", "results.csv")


def results_inputs(path: str, out: str) -> List[Tuple[str, str]]:
    """(results, output directory) pairs for plot and report: the results themselves, or, for a
    directory that holds none but has subdirectories that do (a batch of several catalogues writes
    RESULTS/<catalogue>/), each of them into OUT/<catalogue>/."""
    if not os.path.isdir(path) or any(os.path.exists(os.path.join(path, n)) for n in _RESULT_FILES):
        return [(path, out)]
    subdirs = sorted(
        d
        for d in os.listdir(path)
        if d != "parts" and any(os.path.isfile(os.path.join(path, d, n)) for n in _RESULT_FILES)
    )
    if not subdirs:
        raise Error(
            f"results {shown_dir(path)}: no results.h5 or results.csv, nor subdirectories holding them "
            "(a batch of several catalogues writes one per catalogue; an unfinished batch none yet)"
        )
    return [(os.path.join(path, d), os.path.join(out, d)) for d in subdirs]


def _plot(args: argparse.Namespace) -> int:
    from .plot import plot_results
    from .results import Results

    for results, out in results_inputs(args.results, args.out):
        charts = plot_results(Results(results, catalogue=args.catalogue), out)
        for name, paths in charts.items():
            print(f"{name}: {', '.join(paths)}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from .report import write_report
    from .results import Results

    for results, out in results_inputs(args.results, args.out):
        written = write_report(Results(results, catalogue=args.catalogue), out)
        print(f"report: {written['html']} (self-contained) and {written['markdown']}")
    return 0


def _score(args: argparse.Namespace) -> int:
    import numpy as np
    from .results import Results
    from .score import score

    r = score(
        args.catalogue,
        args.estimates,
        args.out,
        merge_into=args.merge_into,
        force=args.force,
        command_line=" ".join(["mdreg"] + sys.argv[1:]),
        protocols=args.protocol,
    )
    f = r.estimates
    print(f"mdreg score: {len(f.estimates)} {f.kind} estimate(s) of {len(f.methods)} method(s) from {f.path}")
    summary = Results(r.out).summary
    for name, (mid, n) in r.methods.items():
        print(f"  {name} (measure id {mid}): {n} row(s)" + (" (replaced)" if name in r.replaced else ""))
        for i in np.flatnonzero(summary["measure_id"] == mid):
            line = f"    {summary['gt'][i]:9s} {int(summary['samples'][i])} sample(s)"
            if "kind" in summary:
                line = f"    {summary['kind'][i]:9s}" + line[4:]
            if np.isfinite(summary["mean_abs_error_deg"][i]):
                line += (
                    f", abs error mean {summary['mean_abs_error_deg'][i]:.4f} deg, median "
                    f"{summary['median_abs_error_deg'][i]:.4f}, max {summary['max_abs_error_deg'][i]:.4f}"
                )
            if "mdreg.mean_rre_all_deg" in summary and np.isfinite(summary["mdreg.mean_rre_all_deg"][i]):
                line += (
                    f", rre mean {summary['mdreg.mean_rre_all_deg'][i]:.4f} deg, rte mean "
                    f"{summary['mdreg.mean_rte_all_m'][i]:.4f} m, rr_1deg_2cm {summary['mdreg.rr_1deg_2cm'][i]:.3f}"
                )
            print(line)
    if args.merge_into:
        print(f"  merged with {r.merged_rows} row(s) of {shown_dir(args.merge_into)}")
    out = shown_dir(r.out)
    print(f"  results: {out}/results.csv, {out}/summary.csv, {out}/results.h5, {out}/config.toml")
    return 0


def _protocol_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--protocol",
        action="append",
        default=[],
        metavar="NAME",
        help="metrics protocol of the summary (repeatable): mdreg, auc, imc or 3dmatch (eval/METRICS.md); default all",
    )


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(
        prog="mdreg",
        description="mdreg from Python: batch evaluation on a "
        "Dask cluster, the 2014 report's charts, HTML/Markdown reports.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    b = sub.add_parser("batch", help="evaluate every sample of catalogues on a Dask cluster (resumable)")
    b.add_argument("catalogues", nargs="+", metavar="CATALOGUE", help="catalogue files (HDF5)")
    b.add_argument("--out", required=True, metavar="RESULTS", help="results directory (parts/ keeps finished samples)")
    b.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (default: a local cluster)"
    )
    b.add_argument("--workers", type=int, metavar="N", help="local cluster worker processes (default: one per core)")
    b.add_argument("--threads", type=int, metavar="N", help="evaluator threads per sample (default: cores / workers)")
    b.add_argument("--config", metavar="FILE", help="evaluator configuration, TOML or JSON (as mdreg-eval --config)")
    b.add_argument("--measures", metavar="LIST", help="comma list of measures (names or ids), as mdreg-eval")
    b.add_argument("--seed", type=int, metavar="N", help="base random seed (run.random_seed), as mdreg-eval")
    b.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one option, e.g. ransac2d.threshold_px=3.0 (repeatable)",
    )
    b.add_argument(
        "--plugin2d",
        action="append",
        default=[],
        metavar="NAME=module:function",
        help="a Python 2D descriptor fn(rgb, mask) -> (keypoints, descriptors) (repeatable; see mdreg.plugins)",
    )
    b.add_argument(
        "--plugin3d",
        action="append",
        default=[],
        metavar="NAME=module:function",
        help="a Python 3D descriptor fn(xyz, rgb, keypoints) -> descriptors (repeatable)",
    )
    b.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="LIB.so",
        help="a C++ descriptor plugin (repeatable; eval/PLUGINS.md)",
    )
    b.add_argument(
        "--exclude-from-fusion",
        metavar="LIST",
        help="comma list of measures that do not vote in MDv and MDv+ (run.fusion_exclude)",
    )
    b.add_argument("--scene", metavar="NAME", help="only this scene, as mdreg-eval --scene")
    b.add_argument(
        "--kind",
        default="all",
        choices=sample_kinds() + ["all"],
        help="only samples of this kind, as mdreg-eval --kind (default: all)",
    )
    b.add_argument(
        "--rotations",
        type=_angles,
        default=[],
        metavar="DEG,...",
        help="only samples with these rotations (deg), comma-separated, as mdreg-eval --rotations",
    )
    b.add_argument(
        "--limit",
        type=int,
        metavar="N",
        help="at most N samples of each catalogue (catalogue order, after the other filters)",
    )
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    _protocol_argument(b)
    b.set_defaults(func=_batch)

    s = sub.add_parser(
        "score",
        help="score estimates made outside mdreg against a catalogue's ground truth",
        description="Validates EST.csv as a whole (columns sample, method, then rotation_deg, "
        "or T00..T23, or H00..H22; see the README), then writes results.csv, summary.csv and "
        "results.h5 as mdreg-eval does. Nothing is written when any line is bad.",
    )
    s.add_argument("--catalogue", required=True, metavar="CAT.h5", help="the catalogue the estimates are of")
    s.add_argument("--estimates", required=True, metavar="EST.csv", help="the estimates (at most 256 MiB)")
    s.add_argument("--out", required=True, metavar="DIR", help="results directory to write (may be --merge-into's)")
    s.add_argument(
        "--merge-into",
        metavar="RESULTS_DIR",
        help="also write the rows of this results directory (same catalogue only)",
    )
    s.add_argument(
        "--force", action="store_true", help="replace methods already in --merge-into, and results already in --out"
    )
    _protocol_argument(s)
    s.set_defaults(func=_score)

    for name, func, what in (
        ("plot", _plot, "charts as PNG and SVG"),
        ("report", _report, "self-contained HTML report and its Markdown twin"),
    ):
        p = sub.add_parser(name, help=what)
        p.add_argument("results", metavar="RESULTS", help="results directory or results.h5 / results.csv")
        p.add_argument("--out", required=True, metavar="DIR", help="output directory")
        p.add_argument("--catalogue", metavar="CAT.h5", help="refuse results computed from another catalogue")
        p.set_defaults(func=func)

    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except Error as e:
        print(f"mdreg {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Ctrl-C: no traceback. Whatever was written is complete (every file is renamed into place).
        resume = " (finished samples are kept: run the same command again to resume)" if args.command == "batch" else ""
        print(f"\nmdreg {args.command}: interrupted{resume}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
