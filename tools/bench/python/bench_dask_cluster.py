#!/usr/bin/env python3
"""Batch throughput on a real Dask cluster against its number of workers and threads.

    python tools/bench/python/bench_dask_cluster.py [--catalogue CAT.h5] [--rotations 0,5,...] [--repeat 2] [--out DIR]

Each run starts a fresh cluster with distributed's command-line tools (`dask scheduler` and
`dask worker --no-nanny --nthreads T` processes on loopback, free ports chosen by the scheduler),
then times `python -m mdreg batch CAT --scheduler ADDRESS --threads E` on a fresh output directory, so
no run reuses another's worker caches. Configurations (workers x worker threads, evaluator threads
per sample E): 1 x 1, 2 x 1, 1 x 2 (E = 1), and 1 x 1 with E = 2 (the second core inside one sample).
samples/s is the batch's own figure (client connection, evaluation, merge; not the interpreter's
start). Each run's rows are checked against mdreg-eval's. Without --catalogue it builds milk and the
grabber pair rotated by --rotations (26 samples). Prints a Markdown table with `uptime` before and
after (the machine may be shared) and writes DIR/bench_dask_cluster.json.
"""

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO / "python"))
from bench_batch import build_catalogue  # noqa: E402  (beside this script)

DASK = Path(sys.executable).with_name("dask")
CONFIGS = ((1, 1, 1), (2, 1, 1), (1, 2, 1), (1, 1, 2))  # workers, worker --nthreads, batch --threads
SUMMARY = re.compile(r"mdreg batch: (\d+) evaluated, (\d+) already done, (\d+) failed in ([\d.]+) s")
TIMEOUT_S = 900  # bound on a start-up or a batch run


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def wait_for(what, cond, procs):
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        if any(p.poll() is not None for p in procs):
            raise RuntimeError(f"a cluster process exited while waiting for {what}")
        time.sleep(0.1)
    raise RuntimeError(f"timed out waiting for {what}")


class Cluster:
    """A scheduler and `workers` workers as processes; a context manager that ends them all."""

    def __init__(self, tmp: Path, workers: int, nthreads: int, env):
        self.tmp, self.workers, self.nthreads, self.env, self.procs = tmp, workers, nthreads, env, []

    def __enter__(self):
        from dask.distributed import Client

        file = self.tmp / "scheduler.json"
        try:
            self._spawn(
                "scheduler",
                [
                    DASK,
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    file,
                    "--idle-timeout",
                    "600",
                ],
            )

            def address():
                try:
                    return json.loads(file.read_text())["address"]
                except (OSError, ValueError, KeyError):
                    return None

            self.address = wait_for("the scheduler file", address, self.procs)
            for i in range(self.workers):
                self._spawn(
                    f"worker-{i}",
                    [
                        DASK,
                        "worker",
                        "--scheduler-file",
                        file,
                        "--host",
                        "127.0.0.1",
                        "--no-nanny",
                        "--nthreads",
                        self.nthreads,
                        "--no-dashboard",
                        "--death-timeout",
                        "60",
                        "--local-directory",
                        self.tmp / f"worker-{i}",
                    ],
                )
            with Client(self.address, timeout=60) as client:
                wait_for("the workers", lambda: len(client.scheduler_info()["workers"]) == self.workers, self.procs)
        except BaseException:
            self.__exit__()
            raise
        return self

    def _spawn(self, name, cmd):
        with open(self.tmp / f"{name}.log", "w") as log:
            self.procs.append(
                subprocess.Popen(
                    [str(c) for c in cmd],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL,
                    env=self.env,
                    cwd=self.tmp,
                    start_new_session=True,
                )
            )

    def __exit__(self, *exc):
        end_processes(self.procs)


def end_processes(procs) -> None:
    """SIGTERM to each process's session, in reverse start order (the scheduler last: a worker closes
    cleanly while it is up), SIGKILL after 10 s. Used by tests/python/test_dask_cluster.py too."""
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def rows_without_timings(results_dir: Path):
    import mdreg

    return {k: v for k, v in mdreg.Results(results_dir).rows.items() if "second" not in k}


def same_rows(a, b) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k], b[k], equal_nan=True) if a[k].dtype.kind == "f" else list(a[k]) == list(b[k]) for k in a
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--catalogue")
    ap.add_argument("--rotations", default=",".join(str(r) for r in range(0, 61, 5)))
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out")
    args = ap.parse_args()
    bin_dir = Path(os.environ.get("MDREG_BIN") or REPO / "build" / "bin")
    data = Path(os.environ.get("MDREG_DATA") or REPO.parent / "shared" / "data")
    out = Path(args.out or tempfile.mkdtemp(prefix="mdreg-bench-dask-")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    cat = Path(args.catalogue).resolve() if args.catalogue else out / "bench.h5"
    if not args.catalogue:
        build_catalogue(cat, args.rotations, bin_dir, data)
    import mdreg
    from mdreg.batch import _atomic_json

    n = len([s for s in mdreg.Catalogue(cat).samples() if s.kind != "view"])
    subprocess.run(
        [str(bin_dir / "mdreg-eval"), "--catalogue", str(cat), "--out", str(out / "eval"), "--threads", "1", "--quiet"],
        check=True,
        capture_output=True,
    )
    reference = rows_without_timings(out / "eval")
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO / "python"), os.environ.get("PYTHONPATH")]))
    )

    load_before, runs = uptime(), []
    for workers, nthreads, threads in CONFIGS:
        for rep in range(args.repeat):
            tmp = out / f"{workers}x{nthreads}-t{threads}-{rep}"
            tmp.mkdir()
            with Cluster(tmp, workers, nthreads, env) as cluster:  # env: workers import this tree's mdreg
                t0 = time.perf_counter()
                r = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "mdreg",
                        "batch",
                        str(cat),
                        "--out",
                        str(tmp / "results"),
                        "--scheduler",
                        cluster.address,
                        "--threads",
                        str(threads),
                        "--no-progress",
                    ],
                    capture_output=True,
                    text=True,
                    env=env,
                    timeout=TIMEOUT_S,
                )
                wall = time.perf_counter() - t0
            m = SUMMARY.search(r.stdout)
            if r.returncode != 0 or not m or int(m.group(1)) != n:
                print(f"batch {tmp.name} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}", file=sys.stderr)
                return 1
            if not same_rows(rows_without_timings(tmp / "results"), reference):
                print(f"batch {tmp.name}: rows differ from mdreg-eval's", file=sys.stderr)
                return 1
            seconds = float(m.group(4))
            runs.append(
                dict(
                    workers=workers,
                    nthreads=nthreads,
                    threads=threads,
                    run=rep,
                    batch_s=seconds,
                    process_wall_s=wall,
                    samples_per_s=n / seconds,
                )
            )
            print(f"{tmp.name}: {n / seconds:.2f} samples/s", file=sys.stderr)
    load_after = uptime()

    table = [
        "| workers x worker threads | evaluator threads per sample | samples/s (each run) | mean | vs 1 x 1 |",
        "|---|---|---|---|---|",
    ]
    means = {}
    for workers, nthreads, threads in CONFIGS:
        rates = [
            r["samples_per_s"]
            for r in runs
            if (r["workers"], r["nthreads"], r["threads"]) == (workers, nthreads, threads)
        ]
        means[(workers, nthreads, threads)] = statistics.mean(rates)
    for (workers, nthreads, threads), mean in means.items():
        rates = [
            r["samples_per_s"]
            for r in runs
            if (r["workers"], r["nthreads"], r["threads"]) == (workers, nthreads, threads)
        ]
        table.append(
            f"| {workers} x {nthreads} | {threads} | {', '.join(f'{x:.2f}' for x in rates)} | {mean:.2f} | "
            f"{mean / means[(1, 1, 1)]:.2f}x |"
        )
    print(f"catalogue {cat}: {n} samples; {os.cpu_count()} cores; rows equal mdreg-eval's in every run")
    print(f"load before: {load_before}\nload after:  {load_after}\n")
    print("\n".join(table))
    _atomic_json(
        str(out / "bench_dask_cluster.json"),
        dict(
            catalogue=str(cat),
            samples=n,
            cores=os.cpu_count(),
            load_before=load_before,
            load_after=load_after,
            runs=runs,
            table="\n".join(table),
        ),
    )
    print(f"\n{out / 'bench_dask_cluster.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
