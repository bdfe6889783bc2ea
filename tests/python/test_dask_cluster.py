"""`python -m mdreg batch --scheduler` against a real Dask cluster: a scheduler and two workers started
as separate processes with distributed's own command-line tools (`dask scheduler`, `dask worker`) on
loopback, as on a cluster of machines. The rows equal mdreg-eval's; a worker killed with SIGKILL
mid-run loses no sample; a second run on the same output resumes (evaluates only what has no part).
Also: a worker with --nthreads 2 runs two samples at once; a worker refuses a catalogue at the
client's path that is not the client's (another copy, or a file rebuilt since it opened one).

Workers run without a nanny, so a killed worker is gone for good (a lost machine); the nanny's
restart of a crashed worker is test_batch.py's case. Mid-run is decided by watching the output, not
by the clock: the kill comes once the batch has written its first part and the scheduler reports the
victim busy with a sample, and the catalogue's 5 samples take seconds, so the batch is still running.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import mdreg
from conftest import REPO, run, tool
from test_batch import assert_same_results, samples_of

sys.path.insert(0, str(REPO / "tools" / "bench" / "python"))
from bench_dask_cluster import end_processes  # noqa: E402  (the benchmark's cluster uses it too)

DASK = Path(sys.executable).with_name("dask")  # distributed's command-line tool, beside this Python
START_S = 60  # bound on a process start-up (scheduler file written, worker registered)
RUN_S = 180  # bound on one batch run
SUMMARY = re.compile(r"mdreg batch: (\d+) evaluated, (\d+) already done, (\d+) failed")


def wait_for(what, cond, timeout, procs=()):
    """cond()'s first true value, polled every 50 ms; fails after timeout s or when a process of procs exits."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        for p in procs:
            if p.poll() is not None:
                pytest.fail(f"{p.args[:3]} exited {p.returncode} while waiting for {what}")
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


class Cluster:
    """Processes started here, each in its own session, logs in DIR/<name>.log; close() ends them all."""

    def __init__(self, tmp: Path, pythonpath=()):
        self.tmp, self.procs, self.client = tmp, {}, None
        self.env = dict(
            os.environ,
            PYTHONPATH=os.pathsep.join(
                [str(REPO / "python"), *map(str, pythonpath)]
                + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
            ),
        )

    def spawn(self, name, cmd, **kw):
        with open(self.tmp / f"{name}.log", "w") as log:
            p = subprocess.Popen(
                [str(c) for c in cmd],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=self.env,
                cwd=self.tmp,
                start_new_session=True,
                **kw,
            )
        self.procs[name] = p
        return p

    def log(self, name):
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def start(self, workers, nthreads=1):
        if not DASK.exists():
            pytest.fail(f"{DASK} not found: install distributed into this Python's environment")
        file = self.tmp / "scheduler.json"
        # Port 0: the scheduler binds a free loopback port itself and writes it to the scheduler file.
        # --idle-timeout and the workers' --death-timeout end them should this test die without closing.
        sched = self.spawn(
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
                return None  # not written yet, or half written

        self.address = wait_for("the scheduler file", address, START_S, [sched])
        assert self.address.startswith("tcp://127.0.0.1:")
        for name in workers:
            self.worker(name, nthreads)
        from dask.distributed import Client

        self.client = Client(self.address, timeout=START_S)
        wait_for(
            f"workers {workers} to register",
            lambda: sorted(self.workers()) == sorted(workers),
            START_S,
            list(self.procs.values()),
        )

    def worker(self, name, nthreads=1):
        """Starts `dask worker` (no nanny: a killed worker stays dead; exits 60 s after losing the scheduler)."""
        return self.spawn(
            name,
            [
                DASK,
                "worker",
                "--scheduler-file",
                self.tmp / "scheduler.json",
                "--host",
                "127.0.0.1",
                "--no-nanny",
                "--nthreads",
                nthreads,
                "--no-dashboard",
                "--name",
                name,
                "--death-timeout",
                "60",
                "--local-directory",
                self.tmp / name,
            ],
        )

    def workers(self):
        """name -> (address, pid) of the workers the scheduler knows."""
        pids = self.client.run(os.getpid)
        return {w["name"]: (a, pids.get(a)) for a, w in self.client.scheduler_info()["workers"].items()}

    def close(self):
        if self.client is not None:
            self.client.close()
        end_processes(list(self.procs.values()))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory, request):
    c = Cluster(tmp_path_factory.mktemp("dask-cluster"))
    request.addfinalizer(c.close)  # before anything starts: a failed start-up is cleaned up too
    c.start(["worker-a", "worker-b"])
    return c


def batch(cluster, name, catalogue, out, *options):
    """Starts `python -m mdreg batch --scheduler` as a process (output in DIR/<name>.log)."""
    return cluster.spawn(
        name,
        [
            sys.executable,
            "-m",
            "mdreg",
            "batch",
            catalogue,
            "--out",
            out,
            "--scheduler",
            cluster.address,
            "--threads",
            "1",
            "--no-progress",
            *options,
        ],
    )


def finish(cluster, name, proc):
    """Waits (bounded) for a batch process; returns (evaluated, already done, failed) from its summary."""
    try:
        proc.wait(RUN_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{name} still running after {RUN_S} s:\n{cluster.log(name)}")
    text = cluster.log(name)
    assert proc.returncode == 0, text
    m = SUMMARY.search(text)
    assert m, text
    return tuple(int(g) for g in m.groups())


def parts(out):
    """sample id -> (bytes, mtime_ns) of every finished sample's part."""
    return {
        json.loads(p.read_text())["sample_id"]: (p.read_bytes(), p.stat().st_mtime_ns)
        for p in (out / "parts").rglob("*.json")
    }


@pytest.fixture(scope="module")
def killed_run(cluster, catalogue, tmp_path_factory):
    """A batch on the 2-worker cluster during which one worker is killed with SIGKILL while it holds a sample."""
    out = tmp_path_factory.mktemp("cluster-batch")
    proc = batch(cluster, "batch-1", catalogue, out)

    def busy_after_first_part():
        if not any((out / "parts").rglob("*.json")):
            return None
        return next(((w, keys) for w, keys in cluster.client.processing().items() if keys), None)

    victim, keys = wait_for("a first part and a busy worker", busy_after_first_part, RUN_S, [proc])
    name, pid = next((n, pid) for n, (a, pid) in cluster.workers().items() if a == victim)
    assert pid == cluster.procs[name].pid  # no nanny: the worker is the process started here
    os.kill(pid, signal.SIGKILL)
    counts = finish(cluster, "batch-1", proc)
    return out, counts, dict(name=name, pid=pid, keys=[str(k) for k in keys])


def test_rows_equal_mdreg_eval(killed_run, catalogue, eval_results):
    out, counts, _ = killed_run
    assert counts == (samples_of(catalogue), 0, 0)
    assert_same_results(mdreg.Results(out, catalogue=catalogue), mdreg.Results(eval_results))


def test_killed_worker_loses_no_sample(killed_run, cluster, catalogue):
    out, counts, killed = killed_run
    assert cluster.procs[killed["name"]].wait(10) == -signal.SIGKILL  # it really died, by the signal
    survivors = sorted({"worker-a", "worker-b"} - {killed["name"]})
    wait_for("the scheduler to drop the killed worker", lambda: sorted(cluster.workers()) == survivors, START_S)
    done = parts(out)
    assert sorted(done) == sorted(s.id for s in mdreg.Catalogue(catalogue).samples())
    cid = mdreg.Catalogue(catalogue).catalogue_id
    for key in killed["keys"]:  # the samples it held were finished all the same (retried on the other)
        sid = key.split("-", 2)[2]
        assert key.startswith(f"mdreg-{cid[:12]}-") and sid in done
    assert {json.loads(b)["worker_pid"] for b, _ in done.values()} <= {p.pid for p in cluster.procs.values()}


def test_rerun_resumes_without_recomputing(killed_run, cluster, catalogue, eval_results):
    """The same command on the finished output evaluates nothing: every part is kept as it was."""
    out, _, _ = killed_run
    before = parts(out)
    assert finish(cluster, "batch-2", batch(cluster, "batch-2", catalogue, out)) == (0, samples_of(catalogue), 0)
    assert parts(out) == before
    assert_same_results(mdreg.Results(out, catalogue=catalogue), mdreg.Results(eval_results))


def test_interrupted_batch_resumes(cluster, catalogue, eval_results, tmp_path):
    """The batch process itself killed after its first part; the rerun evaluates only the rest."""
    out = tmp_path / "out"
    proc = batch(cluster, "batch-3", catalogue, out)
    wait_for("a first part", lambda: any((out / "parts").rglob("*.json")), RUN_S, [proc])
    os.kill(proc.pid, signal.SIGKILL)  # parts are written by this process only: none is added after
    assert proc.wait(10) == -signal.SIGKILL
    kept, n = parts(out), samples_of(catalogue)
    assert 1 <= len(kept) < n, sorted(kept)
    evaluated, skipped, failed = finish(cluster, "batch-4", batch(cluster, "batch-4", catalogue, out))
    assert (evaluated, skipped, failed) == (n - len(kept), len(kept), 0)
    now = parts(out)
    assert len(now) == n and {k: now[k] for k in kept} == kept  # the earlier parts untouched
    assert_same_results(mdreg.Results(out, catalogue=catalogue), mdreg.Results(eval_results))


# A 2D descriptor whose first two calls in a process must overlap: they can only when the worker
# evaluates two samples at once. Otherwise the first waits out the barrier's bound and both raise.
# The first two calls wait for each other (up to 30 s). Across processes: each call runs in a plugin
# worker process of its own (eval/PLUGINS.md), so the calls are counted in a file beside the module.
BARRIER_PLUGIN = """
import fcntl, os, time
from plugin_examples import harris_rings
CALLS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "barrier.calls")
def arrivals(arrive):
    with open(CALLS, "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        if arrive:
            f.write("x")
            f.flush()
        f.seek(0)
        return len(f.read())
def describe(rgb, mask):
    if arrivals(True) <= 2:
        deadline = time.monotonic() + 30
        while arrivals(False) < 2:
            if time.monotonic() > deadline:
                raise RuntimeError("Barrier: the other call did not come within 30 s")
            time.sleep(0.01)
    return harris_rings(rgb, mask)
"""


def test_worker_threads_evaluate_at_once(tmp_path_factory, request, catalogue):
    """One worker with --nthreads 2 runs two samples at the same time (its threads are not serialized
    behind one evaluator's thread pool of --threads 1)."""
    tmp = tmp_path_factory.mktemp("dask-threads")
    (tmp / "barrier_plugin.py").write_text(BARRIER_PLUGIN)
    c = Cluster(tmp, pythonpath=[tmp, Path(__file__).parent])
    request.addfinalizer(c.close)
    c.start(["worker-t2"], nthreads=2)
    out = tmp / "out"
    proc = batch(c, "batch", catalogue, out, "--plugin2d", "barrier=barrier_plugin:describe", "--measures", "barrier")
    n = samples_of(catalogue)
    assert finish(c, "batch", proc) == (n, 0, 0)
    rows = mdreg.Results(out).rows
    assert len(rows["sample"]) == n and not [r for r in rows["reason"] if "Barrier" in r], list(rows["reason"])


@pytest.fixture
def two_catalogues(tmp_path, data):
    """Two catalogues with the same sample id and other data (milk unrotated, B synthesized with seeds 1 and 2)."""
    paths = []
    for seed in (1, 2):
        path = tmp_path / f"milk-seed{seed}.h5"
        ds = tool("mdreg-dataset")
        run(
            [
                ds,
                "ingest",
                "--catalogue",
                path,
                "--scene",
                "milk",
                "--a",
                data / "kinect" / "milk_cartoon_all_small_clorox.pcd",
                "--synthesize-b",
                "kinect",
                "--seed",
                seed,
            ]
        )
        run([ds, "rotate", "--catalogue", path, "--rotations", "0", "--quiet"])
        paths.append(path)
    return paths


def test_worker_opens_the_catalogue_the_client_planned(tmp_path_factory, request, two_catalogues):
    """The path the client sends names another file on the worker (another copy, a rebuilt catalogue):
    the worker refuses it, naming both catalogue ids, rather than compute rows of other data; and a
    worker that opened a catalogue before does not keep using it once another file is at that path."""
    a, b = two_catalogues
    tmp = tmp_path_factory.mktemp("dask-catalogue")
    c = Cluster(tmp)
    request.addfinalizer(c.close)
    c.start([])  # no worker yet: the batch plans and submits, then waits
    link = tmp / "cat.h5"
    link.symlink_to(a)
    proc = batch(c, "batch-a", link, tmp / "out-a")
    wait_for(
        "the batch's tasks",
        lambda: c.client.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks)) >= 1,
        RUN_S,
        [proc],
    )
    link.unlink()
    link.symlink_to(b)  # what the worker will find at the path the client planned with
    c.worker("worker")
    try:
        proc.wait(RUN_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"batch-a still running after {RUN_S} s:\n{c.log('batch-a')}")
    ids = [mdreg.Catalogue(p).catalogue_id for p in (a, b)]
    assert proc.returncode == 1 and f"is catalogue {ids[1]}, not the client's {ids[0]}" in c.log("batch-a"), c.log(
        "batch-a"
    )
    assert not (tmp / "out-a" / "parts").exists() or not any((tmp / "out-a" / "parts").rglob("*.json"))

    # The worker evaluates b (and keeps it open); then a is put at the path again.
    assert finish(c, "batch-b", batch(c, "batch-b", link, tmp / "out-b")) == (1, 0, 0)
    link.unlink()
    link.symlink_to(a)
    assert finish(c, "batch-a2", batch(c, "batch-a2", link, tmp / "out-a2")) == (1, 0, 0)
    for out, cat in (("out-b", b), ("out-a2", a)):
        ref = tmp / f"eval-{out}"
        run([tool("mdreg-eval"), "--catalogue", cat, "--out", ref, "--threads", "1", "--quiet"])
        assert_same_results(mdreg.Results(tmp / out), mdreg.Results(ref))
