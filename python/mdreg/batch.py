"""Batch evaluation of catalogues on a Dask distributed cluster (``python -m mdreg batch``).

One task evaluates one sample in the worker process through ``mdreg._core`` (an ``Evaluator`` per
worker, catalogue and configuration, so the model side of a scene, scene A, is computed once per
worker and reused for that scene's other samples; running ``mdreg-eval`` per sample would recompute
it and reopen the catalogue every time). A native crash kills only the worker process: Dask's nanny
restarts it and the scheduler retries the sample elsewhere (up to
``distributed.scheduler.allowed-failures`` times).

Layout of RESULTS:
    batch.json                     the configuration and catalogues of this run (a rerun must match)
    parts/<catalogue_id>/<scene>/<sample>.json   one finished sample (written atomically)
    results.csv, summary.csv, results.h5          the merged results (one catalogue), or
    <catalogue stem>/results.*                    one directory per catalogue when several are given
A rerun skips samples that have a part; the merged files are rewritten (atomically) when every sample
of a catalogue has one.

Paths stay under RESULTS: the catalogue_id and the scene and sample names that name the parts must
be plain names (1 to 128 letters, digits, '-', '_', '.', '+'; not '.' or '..'), else the catalogue is
refused before any work. RESULTS must be new, or hold only what a batch writes (the entries above,
mdreg's hidden lock and temporary names); a directory with other files, or holding a catalogue
being evaluated, is refused (mdreg-eval's rule, eval/RESULTS.md "Writing safely").
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import signal
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence

from .catalogue import Catalogue, _shown
from .errors import Error

# A name that becomes one path component under RESULTS: a plain name (dataset/src/files.cpp
# CheckPlainName) or a sample name, which may hold '+' (rot_+030.00).
_PLAIN_NAME = re.compile(r"[A-Za-z0-9_.+-]{1,128}")
# What a batch writes into RESULTS (besides the directories of several catalogues' results).
_BATCH_ENTRIES = ("batch.json", "parts", "config.toml", "results.csv", "summary.csv", "results.h5", "..lock")
_RESULT_FILES = ("config.toml", "results.csv", "summary.csv", "results.h5")
# mdreg's hidden names: a lock (.NAME.lock) or a temporary file or directory (.NAME.tmp-...).
_MDREG_HIDDEN = re.compile(r"\..+\.(?:lock|tmp-.*)", re.DOTALL)

# Per worker process: evaluators and C++ catalogues, keyed by what they depend on.
_WORKER_STATE: Dict[Any, Any] = {}


def _core():
    try:
        from . import _core
    except ImportError as e:
        raise Error(
            f"mdreg batch needs the native module mdreg._core ({e}); build it with CMake "
            "(-DMDREG_BUILD_PYTHON=ON) and pip install -e python"
        ) from None
    if not getattr(_core, "has_eval", False):
        raise Error("mdreg._core was built without the evaluator (configure with -DMDREG_BUILD_EVAL=ON)")
    return _core


def evaluate_task(
    catalogue_path: str,
    catalogue_id: str,
    sample_id: str,
    config_json: str,
    threads: int,
    plugins: Sequence[Dict[str, Any]] = (),
) -> Dict:
    """Runs in a worker: evaluates one sample; returns its part (the SampleResult as JSON, timings)."""
    core = _core()
    t0 = time.perf_counter()
    plugins_key = json.dumps(list(plugins), sort_keys=True)
    if plugins and _WORKER_STATE.get("plugins") != plugins_key:
        from .plugins import ensure

        ensure(plugins)  # before the options: they may select the plugins' measures
        _WORKER_STATE["plugins"] = plugins_key
    key = ("evaluator", catalogue_path, catalogue_id, config_json, threads, plugins_key)
    evaluator = _WORKER_STATE.get(key)
    if evaluator is None:
        # One evaluator per catalogue: its model-side cache is keyed by scene name only.
        for k in [k for k in _WORKER_STATE if k[0] == "evaluator"]:
            del _WORKER_STATE[k]
        evaluator = _WORKER_STATE[key] = core.Evaluator(core.EvalOptions.from_json(config_json), threads)
    # Keyed by the id too: a file rebuilt or replaced at the same path is opened anew.
    cat_key = ("catalogue", catalogue_path, catalogue_id)
    catalogue = _WORKER_STATE.get(cat_key)
    if catalogue is None:
        catalogue = core.NativeCatalogue(catalogue_path)
        found = catalogue.attributes().get("catalogue_id")
        if found != catalogue_id:  # another copy at that path on this worker: its rows would be of other data
            raise Error(
                f"{catalogue_path} on worker {socket.gethostname()} is catalogue {found}, not the client's "
                f"{catalogue_id}: every worker must see the client's catalogue file at the same path"
            )
        for k in [k for k in _WORKER_STATE if k[0] in ("catalogue", "scene") and k[1] == catalogue_path]:
            del _WORKER_STATE[k]
        _WORKER_STATE[cat_key] = catalogue
    # One scene's frames held at a time, as mdreg-eval holds them: tasks come scene by scene, and
    # reading A again for every sample cost 3-5 % of a sample's time.
    scene_name = sample_id.split("/", 1)[0]
    scene_key = ("scene", catalogue_path, catalogue_id)
    held = _WORKER_STATE.get(scene_key)
    if held is None or held[0] != scene_name:
        _WORKER_STATE.pop(scene_key, None)  # the old frames go before the new ones are read
        held = _WORKER_STATE[scene_key] = (scene_name, catalogue.load_scene(scene_name))
    result = evaluator.evaluate(held[1], catalogue.load_sample(sample_id))
    return dict(
        sample_id=sample_id,
        catalogue_id=catalogue_id,
        config_sha=hashlib.sha256(config_json.encode()).hexdigest(),
        result=json.loads(result.to_json()),
        seconds=result.seconds,
        task_seconds=time.perf_counter() - t0,
        worker_pid=os.getpid(),
    )


def _atomic_json(path: str, data: Any) -> None:
    """Temporary name beside the file a link names, every write/fsync/close checked, rename, fsync dir."""
    path = os.path.realpath(path)  # a symbolic link stays a link; its target is replaced
    directory = os.path.dirname(path)
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.tmp-", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:  # close errors raise here
            json.dump(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError):
            raise Error(f"{path}: cannot write ({e.strerror or e}); nothing was replaced") from None
        raise
    dfd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def _check_path_name(name: Any, where: str) -> None:
    """Refuses a name that is to be one path component under RESULTS unless it is a plain name."""
    if not isinstance(name, str) or not _PLAIN_NAME.fullmatch(name) or name in (".", ".."):
        raise Error(
            f"{where} is {_shown(str(name))[:160]!r}, not a plain name (1 to 128 letters, digits, '-', '_', '.', '+'; "
            "not '.' or '..'): it names a directory under --out, so the catalogue is refused"
        )


def _foreign_entries(directory: str) -> List[str]:
    """The entries of a batch's RESULTS that a batch does not write (results directories of several
    catalogues, which hold results files only, are a batch's)."""
    foreign = []
    for entry in sorted(os.listdir(directory)):
        path = os.path.join(directory, entry)
        if entry in _BATCH_ENTRIES or _MDREG_HIDDEN.fullmatch(entry):
            continue
        if os.path.isdir(path) and not os.path.islink(path):
            inside = os.listdir(path)
            if inside and all(n in _RESULT_FILES or _MDREG_HIDDEN.fullmatch(n) for n in inside):
                continue
        foreign.append(_shown(entry))
    return foreign


def _check_out(out: str, jobs: Sequence["CatalogueJob"]) -> None:
    """RESULTS is new or a batch's own (links followed, as mdreg-eval): refused before anything is
    written when it holds other files, or a catalogue being evaluated."""
    target = os.path.realpath(out)
    for job in jobs:
        if os.path.commonpath([os.path.realpath(job.path), target]) == target:
            raise Error(
                f"{out}: holds the catalogue {job.path} being evaluated; use a results directory beside it "
                "(--out is replaced by results, never the input)"
            )
    if not os.path.lexists(target):
        return
    if not os.path.isdir(target):
        raise Error(f"{out}: exists and is not a directory; expected a batch results directory")
    foreign = _foreign_entries(target)
    if foreign:
        listed = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise Error(
            f"{out}: holds files mdreg batch does not write ({listed}); expected a batch results "
            "directory: use another --out"
        )


@dataclass
class CatalogueJob:
    path: str
    catalogue_id: str
    sample_ids: List[str]
    out_dir: str
    parts_dir: str

    def part_path(self, sample_id: str) -> str:
        scene, sample = sample_id.split("/", 1)
        return os.path.join(self.parts_dir, scene, f"{sample}.json")


@dataclass(frozen=True)
class SampleFilter:
    """Which samples a batch evaluates, as mdreg-eval's --scene, --kind and --rotations; limit: at
    most this many of each catalogue (in catalogue order, after the other filters; None = all)."""

    scene: Optional[str] = None
    kind: str = "all"
    rotations: Sequence[float] = ()
    limit: Optional[int] = None

    def check(self) -> None:
        if self.limit is not None and self.limit < 1:
            raise Error(f"--limit must be at least 1, got {self.limit}")
        for i, r in enumerate(self.rotations):
            if not math.isfinite(r):
                raise Error(f"--rotations: {r} is not a finite angle")
            if any(abs(r - q) < 1e-6 for q in self.rotations[:i]):
                raise Error(f"--rotations: {r:g} is given twice")

    def select(self, cat: Catalogue) -> List[Any]:
        """The catalogue's samples that scene, kind and rotations keep, in catalogue order (no limit)."""
        if self.scene and not cat.has_scene(self.scene):
            return []
        infos = cat.samples(self.scene)
        if self.kind != "all":
            infos = [s for s in infos if s.kind == self.kind]
        if self.rotations:
            infos = [s for s in infos if any(abs(s.rotation_deg - r) < 1e-6 for r in self.rotations)]
        return infos


@dataclass
class BatchReport:
    evaluated: int = 0
    skipped: int = 0
    failed: Dict[str, str] = field(default_factory=dict)  # sample id -> error
    seconds: float = 0.0
    task_seconds: List[float] = field(default_factory=list)  # in-worker time per evaluated sample
    sample_seconds: List[float] = field(default_factory=list)  # evaluator's own time per sample
    outputs: List[str] = field(default_factory=list)


def _plan(catalogues: Sequence[str], out: str, sample_filter: Optional[SampleFilter] = None) -> List[CatalogueJob]:
    jobs, stems = [], {}
    sample_filter = sample_filter or SampleFilter()
    sample_filter.check()
    picked: List[Any] = []
    for path in catalogues:
        path = os.path.abspath(path)
        with Catalogue(path) as cat:  # validates the file before any work is sent out
            cid, infos = cat.catalogue_id, sample_filter.select(cat)
        _check_path_name(cid, f"{path}: attribute catalogue_id of /")  # parts/<catalogue_id>
        for s in infos:  # parts/<catalogue_id>/<scene>/<sample>.json
            _check_path_name(s.scene, f"{path}: scene name of /scenes/{_shown(s.scene)}")
            _check_path_name(s.name, f"{path}: sample name of /scenes/{_shown(s.scene)}/samples/{_shown(s.name)}")
        picked += infos
        ids = [s.id for s in infos][: sample_filter.limit]  # as mdreg-eval: rotation and 6-DoF samples alike
        stem = os.path.splitext(os.path.basename(path))[0]
        stems[stem] = stems.get(stem, 0) + 1
        if stems[stem] > 1:
            stem = f"{stem}-{stems[stem]}"
        jobs.append(CatalogueJob(path, cid, ids, out, os.path.join(out, "parts", cid)))
    if len({j.catalogue_id for j in jobs}) != len(jobs):
        raise Error("the same catalogue (catalogue_id) is given twice: " + ", ".join(j.path for j in jobs))
    where = ", ".join(catalogues)
    if sample_filter.scene and not any(s.scene == sample_filter.scene for s in picked):
        raise Error(f"{where}: no scene {sample_filter.scene!r} with samples to evaluate (--scene)")
    for r in sample_filter.rotations:  # each asked rotation must select samples, as in mdreg-eval
        if not any(abs(s.rotation_deg - r) < 1e-6 for s in picked):
            raise Error(f"{where}: no samples with rotation {r:g} deg (--rotations)")
    if not picked:
        raise Error(f"{where}: no samples to evaluate (run mdreg-dataset rotate, or check --scene/--kind/--rotations)")
    if len(jobs) > 1:
        for job, path in zip(jobs, catalogues):
            job.out_dir = os.path.join(
                out,
                os.path.splitext(os.path.basename(job.path))[0]
                if sum(os.path.basename(j.path) == os.path.basename(job.path) for j in jobs) == 1
                else job.catalogue_id[:12],
            )
    return [j for j in jobs if j.sample_ids]  # named as without filters: a filtered run writes the same places


def _check_manifest(out: str, config: Dict[str, Any], jobs: List[CatalogueJob]) -> None:
    _check_out(out, jobs)
    path = os.path.join(out, "batch.json")
    manifest = {"config": config, "catalogues": {j.catalogue_id: j.path for j in jobs}}
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            old = json.load(f)
        if old.get("config") != config:
            raise Error(
                f"{out} holds results computed with another configuration (see {path}): "
                "use another --out, or remove that directory to start over"
            )
        manifest["catalogues"] = {**old.get("catalogues", {}), **manifest["catalogues"]}
    os.makedirs(out, exist_ok=True)
    _atomic_json(path, manifest)


def _merge(
    job: CatalogueJob,
    options: Any,
    threads: int,
    command_line: str,
    plugins: Sequence[Dict[str, Any]],
    protocols: Sequence[str] = (),
) -> str:
    core = _core()
    results = []
    for sid in job.sample_ids:  # catalogue order, as mdreg-eval
        with open(job.part_path(sid), encoding="utf-8") as f:
            results.append(core.SampleResult.from_json(json.dumps(json.load(f)["result"])))
    os.makedirs(job.out_dir, exist_ok=True)
    core.write_results(
        job.out_dir,
        results,
        job.path,
        job.catalogue_id,
        options,
        threads,
        command_line,
        core_plugins(plugins),
        protocols=list(protocols),
    )
    return job.out_dir


def core_plugins(plugins: Sequence[Dict[str, Any]]) -> List[Dict[str, Any]]:
    """What the results' configuration records of the plugins: each registered measure's id, name and
    modality, with its spec (module, function, file, sha256, or the library and its sha256)."""
    out = []
    for spec in plugins:
        for mid in spec.get("ids") or []:
            name = spec["name"] or next((m["name"] for m in _core().measures() if m["id"] == mid), "")
            out.append(
                {
                    "id": mid,
                    "name": name,
                    "modality": {"2d": "2D", "3d": "3D"}.get(spec["kind"], "plugin"),
                    "provenance": {k: spec[k] for k in ("kind", "module", "function", "path", "sha256")},
                }
            )
    return out


def _options(config_file: Optional[str], settings: Sequence[str]):
    core = _core()
    options = core.EvalOptions.from_file(config_file) if config_file else core.EvalOptions.defaults()
    for item in settings:
        if "=" not in item:
            raise Error(f"--set expects KEY=VALUE, got '{item}'")
        key, value = item.split("=", 1)
        options.set(key.strip(), value.strip())
    options.check()
    return options


# The environment of a local cluster's worker processes, over Dask's pre-spawn defaults
# (MALLOC_TRIM_THRESHOLD_=65536, OMP_NUM_THREADS=1): glibc trimming the heap at 64 KiB made a
# sample 2x slower than in mdreg-eval, one OpenMP thread 1.5x. These are mdreg-eval's malloc
# thresholds (eval/src/driver/eval_main.cpp mallopt); OpenMP gets the task's threads.
_MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(64 << 20), "MALLOC_TRIM_THRESHOLD_": str(128 << 20)}


def _local_cluster(make: Callable[..., Any], n_workers: int, threads: int) -> Any:
    """A local cluster run as mdreg-eval runs (malloc thresholds, OpenMP threads), whose worker
    processes ignore Ctrl-C: a terminal sends SIGINT to the whole process group, and only this
    process should stop (and then close the cluster), not the workers each with a traceback.
    Ignored signals stay ignored in the processes spawned meanwhile."""
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.update(_MALLOC_ENV, OMP_NUM_THREADS=str(threads))
    main = threading.current_thread() is threading.main_thread()  # signal.signal works there only
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
            return make(n_workers=n_workers, threads_per_worker=1, processes=True, dashboard_address=None)
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)


def run_batch(
    catalogues: Sequence[str],
    out: str,
    *,
    scheduler: Optional[str] = None,
    workers: Optional[int] = None,
    threads: Optional[int] = None,
    config_file: Optional[str] = None,
    settings: Sequence[str] = (),
    progress: bool = True,
    command_line: str = "",
    on_part: Optional[Callable[[Dict[str, Any]], None]] = None,
    plugins2d: Sequence[str] = (),
    plugins3d: Sequence[str] = (),
    plugins: Sequence[str] = (),
    sample_filter: Optional[SampleFilter] = None,
    protocols: Sequence[str] = (),
) -> BatchReport:
    """Evaluates every sample of ``catalogues`` into ``out`` (see the module doc). Returns a BatchReport.

    plugins2d / plugins3d: ``NAME=module:function`` Python descriptors; plugins: C++ plugin libraries
    (see mdreg.plugins). They are registered here first (ids from 100: libraries, then 2D, then 3D, each
    in the order given) and in every worker with the same ids; the module must be importable there.
    sample_filter: which samples (SampleFilter: scene, kind, rotations, limit); default all.
    protocols: the metrics protocols of the summary (eval/METRICS.md: mdreg, auc, imc, 3dmatch, hpatches); default all.

    scheduler: address of an existing Dask scheduler (``tcp://host:port``); otherwise a LocalCluster of
    ``workers`` processes (default: one per core) with one task at a time each. threads: evaluator
    threads per task (default: cores / workers, at least 1). on_part: called in this process with
    every part as it is saved (tests use it).
    """
    _core()  # fail early, before a cluster starts, when the native module is missing
    from .metrics import check_protocols

    protocols = check_protocols(protocols)  # an unknown name is refused before any work
    from dask.distributed import Client, LocalCluster, as_completed

    t_start = time.perf_counter()
    out = os.path.abspath(out)
    from .plugins import parse_spec, resolve

    specs = (
        [parse_spec(p, "cpp") for p in plugins]
        + [parse_spec(p, "2d") for p in plugins2d]
        + [parse_spec(p, "3d") for p in plugins3d]
    )
    plugin_list = [s.to_dict() for s in resolve(specs)]
    options = _options(config_file, settings)
    config = options.to_dict()
    if plugin_list:
        config["plugins"] = plugin_list  # a rerun with other plugins (or changed files) is refused
    config_json = options.to_json()
    jobs = _plan(catalogues, out, sample_filter)
    _check_manifest(out, config, jobs)
    report = BatchReport()
    todo = []
    for job in jobs:
        for sid in job.sample_ids:
            if os.path.exists(job.part_path(sid)):
                report.skipped += 1
            else:
                todo.append((job, sid))

    cores = os.cpu_count() or 1
    cluster = None
    per_task_threads = threads or 1
    if todo:
        if scheduler:
            client = Client(scheduler)
            n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        else:
            n_workers = workers or cores
            cluster = _local_cluster(LocalCluster, n_workers, threads or max(1, cores // n_workers))
            client = Client(cluster)
        per_task_threads = threads or max(1, cores // n_workers)
        try:
            futures = {}
            for job, sid in todo:
                fut = client.submit(
                    evaluate_task,
                    job.path,
                    job.catalogue_id,
                    sid,
                    config_json,
                    per_task_threads,
                    plugin_list,
                    key=f"mdreg-{job.catalogue_id[:12]}-{sid}",
                    pure=False,
                )
                futures[fut] = (job, sid)
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(
                    total=len(todo) + report.skipped,
                    initial=report.skipped,
                    unit="sample",
                    desc="mdreg batch",
                    file=sys.stderr,
                    smoothing=0.1,
                )
            for fut in as_completed(futures):
                job, sid = futures[fut]
                try:
                    part = fut.result()
                except Exception as e:  # the sample's error, or KilledWorker after repeated crashes
                    report.failed[f"{job.path}:{sid}"] = f"{type(e).__name__}: {e}"
                else:
                    _atomic_json(job.part_path(sid), part)
                    report.evaluated += 1
                    report.task_seconds.append(part.get("task_seconds", math.nan))
                    report.sample_seconds.append(part.get("seconds", math.nan))
                    if on_part:
                        on_part(part)
                if bar:
                    bar.update(1)
            if bar:
                bar.close()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()

    for job in jobs:
        if all(os.path.exists(job.part_path(sid)) for sid in job.sample_ids):
            report.outputs.append(_merge(job, options, per_task_threads, command_line, plugin_list, protocols))
    report.seconds = time.perf_counter() - t_start
    return report
