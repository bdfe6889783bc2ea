"""One pass of the peers over a catalogue with a pinned thread count, in its own process.

Run as `python -m peers_lib.worker --catalogue C --threads N --out rows.jsonl [...]`. The thread
count is pinned before OpenCV and Open3D are imported (OMP_NUM_THREADS and friends), then with
cv2.setNumThreads and open3d.utility.set_max_threads (Open3D 0.20 ignores OMP_NUM_THREADS).
Writes JSON lines: one {"kind": "info"} line, one {"kind": "row"} per sample and method (flushed
as it goes, so a long run shows progress and keeps what it did), one {"kind": "end"} line.

A 6-DoF sample's estimates are scored by mdreg.metrics.score_estimates: mdreg's own scoring code
(mdreg/score.hpp), on the matches each peer fitted its pose from, with the 3dmatch ground-truth
correspondences drawn as mdreg-eval draws them (its run.random_seed, --gt-seed).
"""

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

import mdreg.metrics as metrics

from . import catalogue as cat
from .angles import signed_error_deg

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "TBB_NUM_THREADS")


def pin_thread_env(env, threads):
    for k in THREAD_ENV:
        env[k] = str(threads)
    return env


def _family(method):
    return "opencv" if method.startswith("cv-") else "open3d"


def select_methods(all_methods, patterns):
    """Methods whose name equals a pattern, or starts with it (e.g. 'cv-SIFT', 'o3d'); keeps order."""
    if not patterns:
        return list(all_methods)
    chosen = [m for m in all_methods if any(m == p or m.startswith(p) for p in patterns)]
    unknown = [p for p in patterns if not any(m == p or m.startswith(p) for m in all_methods)]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; known: {list(all_methods)}")
    return chosen


def make_row(ref, method, threads, result, scene_samples):
    """A rotation sample's row: the in-plane angle error."""
    lap, model = result["time"], result["model_time"]
    angle = result["computed_rotation_deg"]
    ok = result["status"] == "ok" and math.isfinite(angle)
    err = signed_error_deg(angle, ref.reference_angle_deg) if ok else float("nan")
    return {
        "kind": "row",
        "sample_kind": "rotation",
        "scene": ref.scene,
        "sample": ref.sample,
        "gt": ref.gt,
        "rotation_deg": ref.rotation_deg,
        "reference_angle_deg": ref.reference_angle_deg,
        "method": method,
        "family": _family(method),
        "threads": threads,
        "status": "ok" if ok else "failed",
        "reason": result["reason"] if not ok else "",
        "computed_rotation_deg": angle if ok else float("nan"),
        "error_deg": err,
        "abs_error_deg": abs(err),
        # per sample: its own work plus its share of the model side (computed once per scene)
        "seconds": lap.wall_s + model.wall_s / scene_samples,
        "cpu_seconds": lap.cpu_s + model.cpu_s / scene_samples,
        "sample_seconds": lap.wall_s,
        "model_seconds": model.wall_s,
        "details": result["details"],
    }


RIGID_TOL = 1e-6  # max |R^T R - I| of a pose mdreg scores (as mdreg.metrics.score_estimates checks it)


def estimate_problem(result):
    """Why a peer's result has no estimate to score (never a made-up motion), or None: status ok
    and a finite, rigid 4 x 4 T."""
    T = result.get("T")
    if result["status"] != "ok" or T is None or np.shape(T) != (4, 4) or not bool(np.all(np.isfinite(T))):
        return result["reason"] or "no finite 4x4 estimate"
    T = np.asarray(T, dtype=np.float64)
    R = T[:3, :3]
    if not (np.abs(R.T @ R - np.eye(3)).max() <= RIGID_TOL and np.linalg.det(R) > 0 and (T[3] == [0, 0, 0, 1]).all()):
        return "not a rigid transform"
    return None


def estimate_ok(result):
    return estimate_problem(result) is None


def modality_of(method):
    """The modality of a peer's matches: OpenCV's are 2D keypoints, Open3D's 3D points."""
    return "2d" if method.startswith("cv-") else "3d"


def estimate_for_scoring(method, result):
    """The dict mdreg.metrics.score_estimates takes for a peer's 6-DoF result: its pose and the
    matches it was fitted from (OpenCV: every best-K match, with or without depth, as pixels;
    Open3D: the FPFH correspondences its RANSAC was given, and every mutual match)."""
    ok = estimate_ok(result)
    est = {
        "measure": method,
        "modality": modality_of(method),
        "ok": ok,
        "reason": "" if ok else estimate_problem(result),
        "T_sample_from_a": np.asarray(result["T"], dtype=np.float64) if ok else None,
    }
    for key in ("match_px", "match_m", "mutual_m"):
        pair = result.get(key)
        if pair is not None:
            est[f"{key}_a"], est[f"{key}_b"] = (np.asarray(x, dtype=np.float64) for x in pair)
    return est


SCORE_FIELDS = metrics.PAIR_NUMBER_FIELDS[1:]  # all but overlap (the sample's, from the catalogue)


def scores_of(measure_result):
    """The per-pair errors of one scored estimate (a mdreg MeasureResult), as a row's fields."""
    out = {k: float(getattr(measure_result, k)) for k in SCORE_FIELDS}
    out["bestk_fraction_px"] = [float(v) for v in measure_result.bestk_fraction_px]
    out["ir_mutual_tau1"] = [float(v) for v in measure_result.ir_mutual_tau1]
    return out


def make_view_row(ref, method, threads, result, scene_samples, scores):
    """A 6-DoF sample's row (any kind but rotation: view, pair, pair_rotation): the per-pair errors
    of eval/METRICS.md (scores: scores_of the estimate scored by mdreg.metrics.score_estimates); a
    failure keeps its reason and has no error (NaN), never a made-up motion."""
    lap, model = result["time"], result["model_time"]
    ok = estimate_ok(result)
    nan = float("nan")
    reason = "" if ok else estimate_problem(result)
    row = {
        "kind": "row",
        "sample_kind": ref.kind,
        "scene": ref.scene,
        "sample": ref.sample,
        "gt": ref.gt,
        "rotation_deg": nan,
        "reference_angle_deg": nan,
        "overlap": ref.overlap,
        "view_angle_deg": ref.view_angle_deg,
        "pose": dict(zip(cat.POSE_ATTRS, ref.pose)),
        "method": method,
        "family": _family(method),
        "modality": modality_of(method),
        "threads": threads,
        "status": "ok" if ok else "failed",
        "reason": reason,
        "computed_rotation_deg": nan,
        "error_deg": nan,
        "abs_error_deg": nan,
        "seconds": lap.wall_s + model.wall_s / scene_samples,
        "cpu_seconds": lap.cpu_s + model.cpu_s / scene_samples,
        "sample_seconds": lap.wall_s,
        "model_seconds": model.wall_s,
        "details": result["details"],
    }
    row.update(scores)  # a failure has no pose error (NaN); its matches keep their ratios, as mdreg's
    return row


def score_sample(native_scene, native_sample, methods, results, gt_seed):
    """{method: scores_of(...)} of the peers' estimates on one 6-DoF sample, scored by mdreg."""
    estimates = [estimate_for_scoring(m, results[m]) for m in methods]
    scored = metrics.score_estimates(native_scene, native_sample, estimates, gt_seed)
    return {m: scores_of(r) for m, r in zip(methods, scored.measures)}


def make_sample_row(ref, method, threads, result, scene_samples, scores=None):
    """The row of any sample: scored in SE(3) for a 6-DoF kind (make_view_row, with the scores of
    score_sample), by the in-plane angle for a rotation sample (make_row; scores unused)."""
    if cat.is_six_dof(ref.kind):
        return make_view_row(ref, method, threads, result, scene_samples, scores)
    return make_row(ref, method, threads, result, scene_samples)


def all_methods():
    """(rotation methods, 6-DoF methods), in report order; Open3D's serve both."""
    from . import open3d_peers, opencv_peers

    o3d = list(open3d_peers.METHODS)
    return opencv_peers.method_names() + o3d, opencv_peers.view_method_names() + o3d


def run(
    catalogue_path,
    threads,
    out_path,
    scenes=None,
    rotations=None,
    methods=None,
    random_seed=1,
    progress=True,
    kinds=("rotation",),
    gt_seed=None,
):
    pin_thread_env(os.environ, threads)
    import cv2  # noqa: E402 (after the thread environment is pinned)
    import open3d as o3d
    from . import open3d_peers, opencv_peers

    cv2.setNumThreads(threads)
    o3d.utility.set_max_threads(threads)
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    rot_methods, six_dof_methods = all_methods()
    known = list(dict.fromkeys(rot_methods + six_dof_methods))
    chosen = select_methods(known, methods)
    # keyed by cat.is_six_dof(kind)
    methods_for = {False: [m for m in chosen if m in rot_methods], True: [m for m in chosen if m in six_dof_methods]}
    want_cv = any(m.startswith("cv-") for m in chosen)
    want_o3d = any(m.startswith("o3d-") for m in chosen)
    gt_seed = default_gt_seed() if gt_seed is None else gt_seed
    native = mdreg_core().NativeCatalogue(catalogue_path)
    refs = cat.list_samples(catalogue_path, scenes, rotations, kinds)
    if not refs:
        raise ValueError(f"{catalogue_path}: no samples selected")
    by_scene = {}
    for r in refs:
        by_scene.setdefault(r.scene, []).append(r)
    start = time.perf_counter()
    with open(out_path, "w") as out:
        info = {
            "kind": "info",
            "threads": threads,
            "cv2_threads": cv2.getNumThreads(),
            "o3d_max_threads": o3d.utility.get_max_threads(),
            "cv2_version": cv2.__version__,
            "o3d_version": o3d.__version__,
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
            "loadavg_start": os.getloadavg(),
            "methods": chosen,
            "samples": len(refs),
            "random_seed": random_seed,
            "gt_seed": gt_seed,
            "metrics_version": metrics.version,
            "opencv_options": vars(opencv_peers.OpenCvOptions(random_seed=random_seed)),
            "open3d_options": vars(open3d_peers.Open3dOptions(random_seed=random_seed)),
        }
        out.write(json.dumps(info) + "\n")
        done = 0
        for scene_name, scene_refs in by_scene.items():
            scene = cat.load_scene(catalogue_path, scene_name)
            six_dof = any(cat.is_six_dof(r.kind) for r in scene_refs)
            native_scene = native.load_scene(scene_name) if six_dof else None
            cv_peer = (
                opencv_peers.OpenCvPeer(
                    scene.rgb_a,
                    opencv_peers.OpenCvOptions(random_seed=random_seed),
                    scene.xyz_a if six_dof else None,
                    scene.K if six_dof else None,
                )
                if want_cv
                else None
            )
            o3d_peer = (
                open3d_peers.Open3dPeer(scene.xyz_a, open3d_peers.Open3dOptions(random_seed=random_seed))
                if want_o3d
                else None
            )
            for ref in scene_refs:
                sample = cat.load_sample(catalogue_path, ref)
                pose = cat.is_six_dof(ref.kind)
                results = {}
                if cv_peer is not None:
                    results.update(
                        cv_peer.run_view(sample.rgb, sample.image_mask)
                        if pose
                        else cv_peer.run(sample.rgb, sample.image_mask)
                    )
                if o3d_peer is not None:
                    results.update(o3d_peer.run(sample.xyz, matches=pose))
                scores = (
                    score_sample(native_scene, native.load_sample(ref.sample_id), methods_for[pose], results, gt_seed)
                    if pose
                    else {}
                )
                for m in methods_for[pose]:
                    row = make_sample_row(ref, m, threads, results[m], len(scene_refs), scores.get(m))
                    out.write(json.dumps(row) + "\n")
                out.flush()
                done += 1
                if progress:
                    print(
                        f"\r[peers, {threads} thread(s)] {done}/{len(refs)} {ref.sample_id}   ",
                        end="",
                        file=sys.stderr,
                        flush=True,
                    )
        out.write(
            json.dumps({"kind": "end", "wall_seconds": time.perf_counter() - start, "loadavg_end": os.getloadavg()})
            + "\n"
        )
    if progress:
        print(file=sys.stderr)


def mdreg_core():
    """mdreg's native module (python/ on PYTHONPATH, built: tools/setup.sh)."""
    from mdreg import _core

    return _core


def default_gt_seed():
    """mdreg-eval's default run.random_seed: the seed of its 3dmatch ground-truth correspondences."""
    return int(mdreg_core().EvalOptions()["run.random_seed"])


def main(argv=None):
    p = argparse.ArgumentParser(prog="peers_lib.worker", description=__doc__)
    p.add_argument("--catalogue", required=True)
    p.add_argument("--threads", type=int, required=True)
    p.add_argument("--out", required=True, help="JSON-lines output")
    p.add_argument("--scenes", default="", help="comma list (default: all)")
    p.add_argument("--rotations", default="", help="comma list of rotation_deg (default: all)")
    p.add_argument("--methods", default="", help="comma list of names or prefixes (default: all)")
    p.add_argument("--kinds", default="rotation", help="sample kinds, comma list (catalogue.KINDS)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument(
        "--gt-seed",
        type=int,
        default=None,
        help="run.random_seed of the mdreg-eval run compared (default: its default)",
    )
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.threads < 1:
        p.error("--threads must be >= 1")
    split = lambda s: [x for x in s.split(",") if x] or None  # noqa: E731
    rotations = split(a.rotations)
    run(
        a.catalogue,
        a.threads,
        a.out,
        split(a.scenes),
        [float(r) for r in rotations] if rotations else None,
        split(a.methods),
        a.seed,
        progress=not a.quiet,
        kinds=split(a.kinds) or ("rotation",),
        gt_seed=a.gt_seed,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
