"""tools/bench/peers: mdreg side by side with OpenCV and Open3D on the same catalogue samples.

tools/bench/peers --setup            create the peers venv (.peers-venv: OpenCV, Open3D, ...)
tools/bench/peers --check            harness check on noise-free pairs (A against rotated A)
tools/bench/peers [--quick]          build the catalogue, run peers and mdreg-eval, report
tools/bench/peers --kinds view [--quick]   the same on view samples (6-DoF, eval/METRICS.md)
tools/bench/peers --kinds pair --catalogue C   the same on a real sequence's pairs (6-DoF; C from
                                     mdreg-dataset import-tum, or ingest of a real pair)
"""

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time

import mdreg.metrics as metrics

from . import build, catalogue as cat, mdreg_results, report
from .kinds import ROTATED_KINDS, is_six_dof
from .angles import angle_from_h_deg, angle_from_t_deg, signed_error_deg

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
QUICK_SCENES = ("milk", "grabber-1", "mosd-learn0", "grabber-pair-1-2")
QUICK_ROTATIONS = (0.0, 15.0, 30.0, 45.0, 60.0)
# View samples: issue 11's targets (yaw and pitch -30..30 by 10, tz -0.2, 0, 0.2, 20 random poses
# up to 30 deg and 0.2 m, seed 1), and a --quick subset of them (the grid's corners, edges and
# centre, 5 random poses).
VIEW_GRID = {"yaw": tuple(range(-30, 31, 10)), "pitch": tuple(range(-30, 31, 10)), "tz": (-0.2, 0.0, 0.2), "random": 20}
QUICK_VIEW_GRID = {"yaw": (-30, 0, 30), "pitch": (-30, 0, 30), "tz": (-0.2, 0.0, 0.2), "random": 5}
# Kinds the harness builds from the Kinect scenes (rotate gives a static scene's B rotation samples
# and a moving one's, the grabber pairs', pair_rotation); pairs of a real sequence come only from a
# given --catalogue.
BUILT_KINDS = ("rotation", "pair_rotation", "view")
VIEW_MAX_ANGLE_DEG, VIEW_MAX_TRANSLATION_M, VIEW_SEED = 30.0, 0.2, 1
# Harness check limits (deg) on a noise-free pair at 30 deg. What these peers achieved before on
# the same kind of pair (docs/measurements): SIFT 0.014, Open3D FPFH+RANSAC 0.26, +ICP < 0.01.
# A harness bug (sign, axis, frame, wrong side) shows as errors of degrees, far above these.
CHECK_ROTATION_DEG = 30.0
# SIFT's homography angle moves by a few hundredths of a degree with sub-grey-level changes of the
# image (the grabber pair reads -0.029 on cv2.warpPerspective's image, -0.053 on the catalogue's,
# which differs from it by 1e-4 grey levels on average), so its limit is 0.1, not 0.02.
CHECK_LIMITS = {"cv-SIFT-RANSAC": 0.1, "o3d-FPFH-RANSAC": 0.6, "o3d-FPFH-RANSAC+ICP": 0.05}
CHECK_IMAGE_LIMIT = 1.0  # mean |sample rgb - warpPerspective(A rgb, H)| (grey levels)
CHECK_CLOUD_LIMIT_M = 0.005  # median |T^-1 p - A at the pixel p projects to| (one pixel ~ 2-4 mm)


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def _csv_list(text, conv=str):
    return [conv(x) for x in text.split(",") if x.strip()] if text else None


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="tools/bench/peers",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=__doc__,
        epilog="Errors: computed - reference_angle_deg of the sample, wrapped to (-180, 180], abs "
        "reported, the same for every method. Errors come from the 1-thread run (Open3D's "
        "multi-threaded RANSAC is not reproducible even with a seed); seconds are medians "
        "per sample for each thread count.",
    )
    p.add_argument("--setup", action="store_true", help="create the peers venv (done by the wrapper)")
    p.add_argument("--check", action="store_true", help="harness check on noise-free pairs at 30 deg")
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"subset: scenes {','.join(QUICK_SCENES)}, rotations {','.join(f'{r:g}' for r in QUICK_ROTATIONS)}",
    )
    p.add_argument("--catalogue", help="use this catalogue (built here first if it does not exist)")
    p.add_argument(
        "--out", help="output directory (default: out/peers[-<6-DoF kinds>][-quick] or out/peers-check in the repo)"
    )
    p.add_argument("--data", help="Kinect data directory (default: $MDREG_DATA or ../shared/data)")
    p.add_argument("--bin", help="mdreg binaries (default: $MDREG_BIN or build/bin in the repo)")
    p.add_argument(
        "--rotations",
        help="comma list of rotations (deg) for a built catalogue, e.g. "
        "-90,-60,-30,0,30,60,90; also selects samples of --catalogue",
    )
    p.add_argument("--max-rotation", type=float, default=60.0, help="sweep 0..max (deg) when building")
    p.add_argument("--rotation-res", type=float, default=5.0, help="sweep step (deg) when building")
    p.add_argument(
        "--kinds",
        default="rotation",
        help="sample kinds, comma list: rotation (in-plane, default), view, pair, "
        "pair_rotation (6-DoF); a built catalogue gets samples of these kinds; pair needs "
        "--catalogue (a real sequence: mdreg-dataset import-tum)",
    )
    p.add_argument(
        "--view-yaw",
        help="view grid yaw list (deg) when building, written with = "
        "(--view-yaw=-30,0,30); default -30..30 by 10, --quick "
        "-30,0,30",
    )
    p.add_argument("--view-pitch", help="view grid pitch list (deg), defaults as --view-yaw")
    p.add_argument("--view-tz", help="view grid tz list (m) when building (default -0.2,0,0.2)")
    p.add_argument(
        "--view-random",
        type=int,
        help="random view poses per scene when building "
        "(default 20; --quick 5), up to "
        f"{VIEW_MAX_ANGLE_DEG:g} deg and "
        f"{VIEW_MAX_TRANSLATION_M:g} m, seed {VIEW_SEED}",
    )
    p.add_argument("--scenes", help="comma list of scenes (default: all)")
    p.add_argument("--threads", default="1,2", help="thread counts to time (default 1,2); errors come from the first")
    p.add_argument("--methods", help="peer methods or prefixes, comma list (default: all), e.g. cv-SIFT,o3d")
    p.add_argument("--seed", type=int, default=1, help="random seed of every peer estimate")
    p.add_argument("--no-mdreg", action="store_true", help="do not run mdreg-eval")
    p.add_argument(
        "--timing-subset",
        choices=("all", "quick"),
        default="all",
        help="samples of the runs after the first --threads entry (timing only): all, or "
        "the --quick subset of them (on a loaded machine a full 2-thread pass of "
        "Open3D takes as long as the 1-thread one)",
    )
    p.add_argument(
        "--reuse",
        action="store_true",
        help="reuse the catalogue and the complete peers passes (peers-tN.jsonl) already "
        "in --out, e.g. to add mdreg's results to a finished run; mdreg-eval is rerun",
    )
    p.add_argument(
        "--mdreg-results",
        help="comma list of mdreg-eval output dirs (or results.csv "
        "files), one per --threads entry, instead of running it",
    )
    return p.parse_args(argv)


def _bin_dir(a):
    return os.path.abspath(a.bin or os.environ.get("MDREG_BIN") or os.path.join(REPO, "build", "bin"))


def _machine():
    model = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpus": os.cpu_count(),
        "cpu_model": model,
        "system": platform.platform(),
        "python": platform.python_version(),
    }


def run_worker(catalogue_path, threads, out_path, scenes, rotations, methods, seed, kinds=("rotation",)):
    """Runs one peers pass in a child process with the thread count pinned; returns its lines."""
    env = dict(os.environ)
    from .worker import pin_thread_env

    pin_thread_env(env, threads)
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + (
        os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else ""
    )
    cmd = [
        sys.executable,
        "-m",
        "peers_lib.worker",
        "--catalogue",
        catalogue_path,
        "--threads",
        str(threads),
        "--out",
        out_path,
        "--seed",
        str(seed),
        "--kinds",
        ",".join(kinds),
    ]
    if scenes:
        cmd += ["--scenes", ",".join(scenes)]
    if rotations:
        cmd += ["--rotations", ",".join(repr(float(r)) for r in rotations)]
    if methods:
        cmd += ["--methods", ",".join(methods)]
    proc = subprocess.run(cmd, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"peers worker ({threads} thread(s)) exited {proc.returncode}")
    return read_jsonl(out_path)


def read_jsonl(path):
    info, rows, end = {}, [], {}
    with open(path) as f:
        for line in f:
            rec = json.loads(line)
            if rec["kind"] == "info":
                info = rec
            elif rec["kind"] == "end":
                end = rec
            else:
                rows.append(rec)
    return info, rows, end


def _view_build_args(a):
    grid = QUICK_VIEW_GRID if a.quick else VIEW_GRID
    pick = lambda text, key: _csv_list(text, float) or list(grid[key])  # noqa: E731
    n = grid["random"] if a.view_random is None else a.view_random
    return build.view_args(
        pick(a.view_yaw, "yaw"),
        pick(a.view_pitch, "pitch"),
        pick(a.view_tz, "tz"),
        n,
        VIEW_MAX_ANGLE_DEG,
        VIEW_MAX_TRANSLATION_M,
        VIEW_SEED,
    )


def _prepare_catalogue(a, out_dir, bin_dir, plan, scenes, rotations, kinds=("rotation",)):
    path = os.path.abspath(a.catalogue) if a.catalogue else os.path.join(out_dir, "catalogue.h5")
    if (a.catalogue or a.reuse) and os.path.exists(path):
        _log(f"catalogue: {path} ({'given' if a.catalogue else 'reused'})")
        return path, False
    _log(f"building catalogue {path} ...")
    t0 = time.perf_counter()
    build.build(
        os.path.join(bin_dir, "mdreg-dataset"),
        path,
        plan,
        rotations=rotations,
        max_rotation=a.max_rotation,
        rotation_res=a.rotation_res,
        log_path=os.path.join(out_dir, "build.log"),
        scenes=scenes,
        rotate=any(k in ROTATED_KINDS for k in kinds),
        views=_view_build_args(a) if "view" in kinds else None,
    )
    _log(f"catalogue built in {time.perf_counter() - t0:.1f} s")
    return path, True


def eval_kind_args(kinds):
    """mdreg-eval's arguments evaluating the samples of the given kinds only: --kind takes one kind
    (or all), so with several kinds it evaluates them all and its rows are filtered when read."""
    return [f"--kind={kinds[0]}"] if len(kinds) == 1 else []


def _mdreg(a, bin_dir, catalogue_path, out_dir, samples, thread_list, eval_args=None):
    """mdreg's rows and per-sample seconds per thread count, and a status line."""
    rows, per_sample, runs = [], {}, {}
    given = _csv_list(a.mdreg_results)
    if a.no_mdreg and not given:
        return rows, per_sample, "mdreg: not run (--no-mdreg)", runs
    binary = os.path.join(bin_dir, "mdreg-eval")
    status = []
    for i, t in enumerate(thread_list):
        if given:
            if i >= len(given):
                status.append(f"{t} thr: no results given")
                continue
            src = given[i]
            csv_path = src if src.endswith(".csv") else os.path.join(src, "results.csv")
        else:
            d = os.path.join(out_dir, f"mdreg-t{t}")
            _log(f"mdreg-eval, {t} thread(s) ...")
            info = mdreg_results.run_eval(binary, catalogue_path, d, t, eval_args[i] if eval_args else ())
            runs[t] = info
            if not info["ok"]:
                status.append(f"{t} thr: not available ({info['reason']})")
                continue
            csv_path = os.path.join(d, "results.csv")
        if not os.path.exists(csv_path):
            status.append(f"{t} thr: not available ({csv_path} missing)")
            continue
        cid = cat.catalogue_id(catalogue_path)
        rid = mdreg_results.results_catalogue_id(os.path.join(os.path.dirname(csv_path), "results.h5"))
        if cid and rid and cid != rid:
            raise SystemExit(f"{csv_path}: computed from catalogue {rid}, not {catalogue_path} ({cid})")
        notes = []
        r, missing, ps = mdreg_results.read_results(csv_path, samples, t, notes)
        rows += r
        run = mdreg_results.read_run_info(os.path.dirname(csv_path))
        if run and run.get("wall_seconds"):
            # mdreg's whole per-sample work: the run's wall time over the samples it evaluated
            # (model side, I/O and all; results.csv has no per-sample wall time)
            n = mdreg_results.count_samples(csv_path)
            ps = {sid: run["wall_seconds"] / n for sid in ps}
            runs.setdefault(t, {}).update(run, samples_evaluated=n)
        per_sample[t] = ps
        status.append(
            f"{t} thr: {csv_path}"
            + (f" ({len(missing)} sample(s) missing)" if missing else "")
            + "".join(f" ({n})" for n in notes)
        )
    line = "mdreg: " + "; ".join(status)
    if not per_sample:
        line = "mdreg: not available: " + "; ".join(status)
    return rows, per_sample, line, runs


def convention_check(path):
    """The catalogue's conventions as the peers read them, on noise-free (B = A) samples: the
    sample image is A's warped by H_sample_from_a, and the sample cloud is A's moved by
    T_sample_from_a. Returns (ok, markdown lines)."""
    import cv2
    import numpy as np

    ok = True
    lines = [
        "convention check (B = A): sample vs A moved by the catalogue's H and T",
        "",
        "| sample | mean abs(rgb - warp(A, H)) (grey) | median cloud residual (mm) | "
        "H angle | T angle | verdict | cv-SIFT-RANSAC on warp(A, H) |",
        "|---|---|---|---|---|---|---|",
    ]
    from .opencv_peers import OpenCvPeer

    for ref in cat.list_samples(path):
        scene = cat.load_scene(path, ref.scene)
        s = cat.load_sample(path, ref)
        h, w = s.image_mask.shape
        warped = cv2.warpPerspective(scene.rgb_a, s.H_sample_from_a, (w, h), flags=cv2.INTER_LINEAR)
        inner = cv2.erode((s.image_mask > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        img_err = float(np.abs(warped.astype(np.float64) - s.rgb.astype(np.float64)).mean(axis=2)[inner].mean())
        pts = s.xyz.reshape(-1, 3).astype(np.float64)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        T_inv = np.linalg.inv(s.T_sample_from_a)
        p_a = pts @ T_inv[:3, :3].T + T_inv[:3, 3]
        fx, fy, cx, cy = scene.intrinsics
        u = np.rint(fx * p_a[:, 0] / p_a[:, 2] + cx).astype(int)
        v = np.rint(fy * p_a[:, 1] / p_a[:, 2] + cy).astype(int)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        q = scene.xyz_a[v[inside], u[inside]].astype(np.float64)
        d = np.linalg.norm(q - p_a[inside], axis=1)
        cloud_err = float(np.median(d[np.isfinite(d)]))
        passed = img_err <= CHECK_IMAGE_LIMIT and cloud_err <= CHECK_CLOUD_LIMIT_M
        # the same estimate on OpenCV's own warp of A: how much SIFT's homography angle moves with
        # resampling differences alone
        own_mask = cv2.warpPerspective(np.ones((h, w), np.uint8), s.H_sample_from_a, (w, h), flags=cv2.INTER_NEAREST)
        own = OpenCvPeer(scene.rgb_a).run(warped, own_mask)["cv-SIFT-RANSAC"]
        own_err = signed_error_deg(own["computed_rotation_deg"], ref.reference_angle_deg)
        ok &= passed
        lines.append(
            f"| {ref.sample_id} | {img_err:.4f} | {cloud_err * 1000:.3f} | "
            f"{angle_from_h_deg(s.H_sample_from_a):.4f} | "
            f"{angle_from_t_deg(s.T_sample_from_a):.4f} | {'pass' if passed else 'FAIL'} | {own_err:+.4f} |"
        )
    return ok, lines


def main_check(a):
    out_dir = os.path.abspath(a.out or os.path.join(REPO, "out", "peers-check"))
    os.makedirs(out_dir, exist_ok=True)
    bin_dir = _bin_dir(a)
    data = build.data_dir(a.data, REPO)
    path = os.path.join(out_dir, "catalogue.h5")
    build.build(
        os.path.join(bin_dir, "mdreg-dataset"),
        path,
        build.check_plan(data),
        rotations=[CHECK_ROTATION_DEG],
        log_path=os.path.join(out_dir, "build.log"),
    )
    runs = {}
    for tag, t in (("t1", 1), ("t1-repeat", 1), ("t2", 2)):
        _log(f"peers, {t} thread(s) [{tag}] ...")
        runs[tag] = run_worker(
            path, t, os.path.join(out_dir, f"peers-{tag}.jsonl"), None, None, _csv_list(a.methods), a.seed
        )[1]
    ok, lines = convention_check(path)
    lines += [
        "",
        f"harness check: noise-free pairs (B = A) rotated by {CHECK_ROTATION_DEG:g} deg, "
        "signed error computed - reference (deg)",
        "",
        "| scene | method | error (1 thr) | limit | repeat 1 thr: same? | error (2 thr) | s (1 thr) |",
        "|---|---|---|---|---|---|---|",
    ]
    key = lambda r: (r["scene"], r["method"])  # noqa: E731
    rep = {key(r): r for r in runs["t1-repeat"]}
    two = {key(r): r for r in runs["t2"]}
    for r in runs["t1"]:
        limit = CHECK_LIMITS.get(r["method"])
        same = r["status"] == rep[key(r)]["status"] and (
            r["status"] != "ok" or r["computed_rotation_deg"] == rep[key(r)]["computed_rotation_deg"]
        )
        verdict = ""
        if limit is not None:
            passed = r["status"] == "ok" and r["abs_error_deg"] <= limit
            verdict = "pass" if passed else "FAIL"
            ok &= passed
        ok &= same
        lines.append(
            f"| {r['scene']} | {r['method']} | {r['error_deg']:+.4f} | "
            f"{'' if limit is None else f'{limit:g} {verdict}'} | {'yes' if same else 'NO'} | "
            f"{two[key(r)]['error_deg']:+.4f} | {r['seconds']:.3f} |"
        )
    samples = cat.list_samples(path)
    mrows, _, mline, _ = _mdreg(a, bin_dir, path, out_dir, samples, [1])
    if mrows:
        lines += ["", "mdreg on the same pairs (informational, 1 thread):", ""]
        for r in mrows:
            e = f"{r['error_deg']:+.4f}" if r["status"] == "ok" else f"failed: {r['reason']}"
            lines.append(f"- {r['scene']} {r['method']}: {e}")
    lines += ["", mline, "", "harness check: " + ("PASSED" if ok else "FAILED")]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out_dir, "check.md"), "w") as f:
        f.write(text)
    print(text)
    return 0 if ok else 1


def main(argv=None):
    a = parse_args(sys.argv[1:] if argv is None else argv)
    if a.setup:
        _log("--setup is done by the tools/bench/peers wrapper (it creates .peers-venv)")
        return 2
    if a.check:
        return main_check(a)
    thread_list = _csv_list(a.threads, int)
    if not thread_list or any(t < 1 for t in thread_list):
        raise SystemExit("--threads: a comma list of thread counts >= 1")
    kinds = _csv_list(a.kinds) or ["rotation"]
    bad = [k for k in kinds if k not in cat.KINDS]
    if bad:
        raise SystemExit(f"--kinds: unknown kind(s) {bad}; known: {','.join(cat.KINDS)}")
    given_only = [k for k in kinds if k not in BUILT_KINDS]
    if given_only and not a.catalogue:
        raise SystemExit(
            f"--kinds {','.join(given_only)} needs --catalogue: pair samples come from a real sequence "
            "(mdreg-dataset import-tum, or ingest of a real pair); this harness builds only "
            f"{', '.join(BUILT_KINDS)} samples"
        )
    tag = "".join(f"-{k}" for k in kinds if is_six_dof(k)) + ("-quick" if a.quick else "")
    out_dir = os.path.abspath(a.out or os.path.join(REPO, "out", f"peers{tag}"))
    os.makedirs(out_dir, exist_ok=True)
    bin_dir = _bin_dir(a)
    scenes = _csv_list(a.scenes) or (list(QUICK_SCENES) if a.quick else None)
    rotations = _csv_list(a.rotations, float) or (list(QUICK_ROTATIONS) if a.quick else None)
    existing = a.catalogue or (os.path.join(out_dir, "catalogue.h5") if a.reuse else None)
    plan = [] if existing and os.path.exists(existing) else build.scene_plan(build.data_dir(a.data, REPO))
    t_start = time.perf_counter()
    started = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    path, built = _prepare_catalogue(a, out_dir, bin_dir, plan, scenes, rotations, kinds)
    samples = cat.list_samples(path, scenes, rotations if not built else None, kinds)
    if not samples:
        raise SystemExit(f"{path}: no samples selected")
    _log(f"{len(samples)} sample(s) in {len({s.scene for s in samples})} scene(s)")
    run_info = {
        "command": "tools/bench/peers " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:])),
        "started_utc": started,
        "machine": _machine(),
        "catalogue": path,
        "samples": len(samples),
        "kinds": kinds,
        "threads": thread_list,
        "peers": {},
        "mdreg": {},
    }
    rows = []
    # The peers get exactly the selected samples; mdreg-eval evaluates the whole catalogue and its
    # rows are filtered to the same samples when read.
    timing_samples = samples
    if a.timing_subset == "quick":
        timing_samples = [
            s
            for s in samples
            if s.scene in QUICK_SCENES
            and (s.kind not in ROTATED_KINDS or any(abs(s.rotation_deg - r) < 1e-6 for r in QUICK_ROTATIONS))
        ]
        if not timing_samples:
            raise SystemExit("--timing-subset quick: no sample of the quick subset is selected")
    run_info["timing_subset"] = {"name": a.timing_subset, "samples": len(timing_samples)}
    for i, t in enumerate(thread_list):
        sel = samples if i == 0 else timing_samples
        wanted = {s.sample_id for s in sel}
        jsonl = os.path.join(out_dir, f"peers-t{t}.jsonl")
        reused = None
        if a.reuse and os.path.exists(jsonl):
            reused = read_jsonl(jsonl)
            have = {f"{r['scene']}/{r['sample']}" for r in reused[1]}
            if not reused[2] or have != wanted:
                _log(f"{jsonl}: incomplete or other samples ({len(have)} vs {len(wanted)}): rerun")
                reused = None
        if reused:
            _log(f"peers, {t} thread(s): reusing {jsonl}")
            info, r, end = reused
        else:
            _log(f"peers, {t} thread(s) ...")
            rots = sorted({s.rotation_deg for s in sel if s.kind in ROTATED_KINDS})
            info, r, end = run_worker(
                path, t, jsonl, sorted({s.scene for s in sel}), rots or None, _csv_list(a.methods), a.seed, kinds
            )
            r = [x for x in r if f"{x['scene']}/{x['sample']}" in wanted]
        rows += r
        run_info["peers"][t] = {"info": info, "end": end}
    # mdreg-eval evaluates the selected kind, or the whole catalogue for several (its rows are
    # filtered to the selected samples); runs on the quick timing subset are limited to its rotations.
    kind_args = tuple(eval_kind_args(kinds))
    eval_args = [kind_args] + [
        kind_args
        + (("--rotations=" + ",".join(f"{r:g}" for r in QUICK_ROTATIONS),) if a.timing_subset == "quick" else ())
        for _ in thread_list[1:]
    ]
    mrows, per_sample, mline, mruns = _mdreg(a, bin_dir, path, out_dir, samples, thread_list, eval_args)
    rows += mrows
    # Runs after the first are timed on the timing subset: mdreg's rows too, for like ratios.
    timing_ids = {s.sample_id for s in timing_samples}
    rows = [r for r in rows if r["threads"] == thread_list[0] or f"{r['scene']}/{r['sample']}" in timing_ids]
    for t in thread_list[1:]:
        if t in per_sample:
            per_sample[t] = {k: v for k, v in per_sample[t].items() if k in timing_ids}
    run_info["mdreg"] = {"status": mline, "runs": mruns}
    run_info["wall_seconds"] = time.perf_counter() - t_start
    error_threads = thread_list[0]
    rot_rows = [r for r in rows if not report.is_six_dof(r)]
    six_dof_rows = [r for r in rows if report.is_six_dof(r)]
    n_rot = sum(s.kind == "rotation" for s in samples)
    tables = ""
    summaries = []
    if rot_rows:
        summaries = report.summarise(rot_rows, error_threads, thread_list, per_sample)
        note = (
            f"Errors from the {error_threads}-thread run ({n_rot} samples). {mline}. "
            "'mdreg (all measures)': mdreg-eval's wall time over the samples it evaluated (its "
            "whole per-sample work, model side and I/O included; without a timed run, the sum of "
            "the measures' seconds); the mdreg/peer time ratios use it."
        )
        if a.timing_subset != "all" and len(thread_list) > 1:
            note += (
                f" Seconds with {','.join(map(str, thread_list[1:]))} thread(s): on the quick "
                f"subset ({len(timing_samples)} samples) only."
            )
        tables = report.markdown_tables(summaries, thread_list, note)
        png = os.path.join(out_dir, "error_vs_rotation.png")
        report.plot(png, rot_rows, error_threads, f"mdreg vs OpenCV / Open3D, {n_rot} samples, {started}")
    # One section per 6-DoF kind: view (synthesised) and pair (captured) samples are never pooled.
    six_dof_kinds = [k for k in cat.KINDS if is_six_dof(k) and any(r["sample_kind"] == k for r in six_dof_rows)]
    for kind in six_dof_kinds:
        k_rows = [r for r in six_dof_rows if r["sample_kind"] == kind]
        n_kind = sum(s.kind == kind for s in samples)
        k_summaries = report.view_summarise(k_rows, error_threads, thread_list, per_sample)
        vnote = (
            f"{n_kind} {kind} samples, metrics from the {error_threads}-thread run "
            f"(eval/METRICS.md, metrics_version {metrics.version}: every protocol of mdreg.metrics, "
            "peers and mdreg scored by mdreg's own code, mdreg.metrics.score_estimates for the peers, "
            "on the matches each fitted its pose from; lengths in mm). "
            f"{mline}."
        )
        tables += ("\n" if tables else "") + report.view_markdown(k_summaries, thread_list, vnote, kind)
        for key, edges, title in (
            ("view_angle_deg", report.ANGLE_BINS_DEG, "viewpoint angle (deg)"),
            ("overlap", report.OVERLAP_BINS, "overlap"),
        ):
            binned = report.binned_markdown(k_rows, error_threads, key, edges, title, kind=kind)
            tables += ("\n" + binned) if binned else ""
        report.plot_view(
            os.path.join(out_dir, f"error_vs_{kind}.png"),
            k_rows,
            error_threads,
            f"{kind} samples: mdreg vs OpenCV / Open3D, {n_kind} samples, {started}",
        )
        report.write_summary_csv(os.path.join(out_dir, f"{kind}_summary.csv"), k_summaries)
    report.write_rows_csv(os.path.join(out_dir, "results.csv"), rows)
    report.write_summary_csv(os.path.join(out_dir, "summary.csv"), summaries)
    with open(os.path.join(out_dir, "summary.md"), "w") as f:
        f.write(tables)
    with open(os.path.join(out_dir, "run.json"), "w") as f:
        json.dump(run_info, f, indent=1, default=str)
    print(tables)
    written = ["results.csv", "summary.md", "run.json"]
    written += ["summary.csv", "error_vs_rotation.png"] if rot_rows else []
    written += [f for k in six_dof_kinds for f in (f"{k}_summary.csv", f"error_vs_{k}.png")]
    print(f"wrote {out_dir}/{', '.join(written)} (total {run_info['wall_seconds']:.0f} s)")
    return 0
