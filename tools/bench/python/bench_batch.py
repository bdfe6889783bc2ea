#!/usr/bin/env python3
"""Batch throughput: `mdreg batch` with 1 and 2 local workers against `mdreg-eval --threads 2`.

    python tools/bench/python/bench_batch.py [--catalogue CAT.h5] [--rotations 0,10,...] [--out DIR]

Without --catalogue it builds one with mdreg-dataset from $MDREG_DATA (milk with a synthesized B,
exact ground truth; the grabber pair, estimated). Prints a Markdown table and writes DIR/bench.json:
samples per second for each way, the in-worker seconds per sample, and the scheduling overhead per
sample, measured two ways: (wall - cluster start - merge) * workers / samples - in-worker seconds,
and the round trip of an empty Dask task on the same cluster. It also gives the CPU seconds per
sample of each way (this process and every process it waited for: mdreg-eval, the Dask nannies and
their workers), which a loaded machine inflates far less than the wall time, and each way's
throughput relative to mdreg-eval's. With --repeat N the ways run N times, alternating, so that a
changing load falls on all of them; the table gives the median of the runs.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO / "python"))


def build_catalogue(path: Path, rotations: str, bin_dir: Path, data: Path) -> None:
    ds = bin_dir / "mdreg-dataset"
    k = data / "kinect"
    pcd = k / "grabber_sequences" / "pcd"
    cmds = [
        [
            ds,
            "ingest",
            "--catalogue",
            path,
            "--scene",
            "milk",
            "--a",
            k / "milk_cartoon_all_small_clorox.pcd",
            "--synthesize-b",
            "kinect",
            "--seed",
            "1",
        ],
        [
            ds,
            "ingest",
            "--catalogue",
            path,
            "--scene",
            "grabber",
            "--a",
            pcd / "frame_20121214T142255.814212.pcd",
            "--b",
            pcd / "frame_20121214T142256.068683.pcd",
            "--intrinsics",
            "fit",
        ],
        [ds, "rotate", "--catalogue", path, "--rotations", *rotations.split(","), "--quiet"],
    ]
    for c in cmds:
        subprocess.run([str(x) for x in c], check=True, capture_output=True)


def empty_task_round_trip(workers: int, n: int = 200) -> float:
    from dask.distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        client.submit(int, 0, pure=False).result()  # warm up
        t0 = time.perf_counter()
        for i in range(n):
            client.submit(int, i, pure=False).result()
        return (time.perf_counter() - t0) / n


def cluster_start(workers: int) -> float:
    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with (
        LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster),
    ):
        return time.perf_counter() - t0


def cpu_seconds() -> float:
    """User + system CPU of this process and of every child it has waited for."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    ap.add_argument("--catalogue")
    ap.add_argument("--rotations", default="0,10,20,30,40,50,60")
    ap.add_argument("--out")
    ap.add_argument("--repeat", type=int, default=1, help="run every way N times, alternating (default 1)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    bin_dir = Path(os.environ.get("MDREG_BIN") or REPO / "build" / "bin")
    data = Path(os.environ.get("MDREG_DATA") or REPO.parent / "shared" / "data")
    out = Path(args.out or tempfile.mkdtemp(prefix="mdreg-bench-batch-"))
    out.mkdir(parents=True, exist_ok=True)
    cat = Path(args.catalogue) if args.catalogue else out / "bench.h5"
    if not args.catalogue:
        build_catalogue(cat, args.rotations, bin_dir, data)
    import mdreg
    from mdreg.batch import run_batch

    n = len(mdreg.Catalogue(cat))

    runs: dict[str, list[dict]] = {}
    for rep in range(args.repeat):
        c0, t0 = cpu_seconds(), time.perf_counter()
        subprocess.run(
            [
                str(bin_dir / "mdreg-eval"),
                "--catalogue",
                str(cat),
                "--out",
                str(out / f"eval-{rep}"),
                "--threads",
                "2",
                "--quiet",
            ],
            check=True,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
        runs.setdefault("mdreg-eval --threads 2", []).append(
            dict(wall_s=wall, samples_per_s=n / wall, cpu_s_per_sample=(cpu_seconds() - c0) / n)
        )

        for workers, threads in ((1, 2), (2, 1)):
            start = cluster_start(workers)
            dest = out / f"batch-{workers}w-{rep}"
            c0, t0 = cpu_seconds(), time.perf_counter()
            report = run_batch([str(cat)], str(dest), workers=workers, threads=threads, progress=False)
            wall = time.perf_counter() - t0
            cpu = (cpu_seconds() - c0) / n
            if report.failed or report.evaluated != n:
                print(f"batch with {workers} workers: {report.failed}", file=sys.stderr)
                return 1
            task = statistics.median(report.task_seconds)
            overhead = (wall - start) * workers / n - statistics.mean(report.task_seconds)
            runs.setdefault(f"mdreg batch --workers {workers} (threads {threads})", []).append(
                dict(
                    wall_s=wall,
                    samples_per_s=n / wall,
                    cpu_s_per_sample=cpu,
                    cluster_start_s=start,
                    median_task_s=task,
                    overhead_per_sample_s=overhead,
                    empty_task_round_trip_s=empty_task_round_trip(workers),
                )
            )
    rows = {way: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for way, rs in runs.items()}
    base = rows["mdreg-eval --threads 2"]["samples_per_s"]

    print(f"catalogue {cat}: {n} samples; {os.cpu_count()} cores; median of {args.repeat} alternating run(s)\n")
    print(
        "| way | wall (s) | samples/s | vs mdreg-eval | CPU s/sample | cluster start (s) | "
        "median in-worker s/sample | overhead s/sample | empty task round trip (ms) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for way, r in rows.items():
        cells = [
            f"{r['wall_s']:.1f}",
            f"{r['samples_per_s']:.2f}",
            f"{r['samples_per_s'] / base:.2f}x",
            f"{r['cpu_s_per_sample']:.2f}",
        ]
        if "cluster_start_s" in r:
            cells += [
                f"{r['cluster_start_s']:.1f}",
                f"{r['median_task_s']:.2f}",
                f"{r['overhead_per_sample_s']:.3f}",
                f"{1000 * r['empty_task_round_trip_s']:.1f}",
            ]
        else:
            cells += ["-"] * 4
        print(f"| {way} | " + " | ".join(cells) + " |")
    (out / "bench.json").write_text(
        json.dumps(dict(catalogue=str(cat), samples=n, repeat=args.repeat, rows=rows, runs=runs), indent=2)
    )
    print(f"\n{out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
