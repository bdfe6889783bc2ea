"""Builds the benchmark's catalogue from the shared Kinect data with mdreg-dataset."""

import glob
import os
import subprocess
import sys

GRABBER_INTRINSICS = "525,525,320,240"  # the grabber XML's fx, fy, cx, cy


class BuildError(Exception):
    pass


def data_dir(explicit=None, repo=None):
    d = explicit or os.environ.get("MDREG_DATA") or os.path.join(repo or ".", "..", "shared", "data")
    d = os.path.abspath(d)
    if not os.path.isdir(os.path.join(d, "kinect")):
        raise BuildError(f"no Kinect data in {d} (set MDREG_DATA or --data)")
    return d


def scene_plan(data):
    """[(scene, ingest arguments)] for every Kinect frame (synthesised B, exact ground truth) and
    the consecutive grabber pairs (captured B, estimated ground truth)."""
    grabber = sorted(glob.glob(os.path.join(data, "kinect", "grabber_sequences", "pcd", "*.pcd")))
    milk = os.path.join(data, "kinect", "milk_cartoon_all_small_clorox.pcd")
    mosd = sorted(
        glob.glob(os.path.join(data, "mosd", "*.pcd")), key=lambda p: (len(os.path.basename(p)), os.path.basename(p))
    )
    if not grabber or not os.path.exists(milk):
        raise BuildError(
            f"{data}: expected kinect/milk_cartoon_all_small_clorox.pcd and kinect/grabber_sequences/pcd/*.pcd"
        )
    synth = ["--synthesize-b", "kinect", "--seed", "1"]
    plan = [("milk", ["--a", milk, *synth])]
    for i, f in enumerate(grabber, start=1):
        plan.append((f"grabber-{i}", ["--a", f, *synth, "--intrinsics", GRABBER_INTRINSICS]))
    for f in mosd:
        plan.append((f"mosd-{os.path.splitext(os.path.basename(f))[0]}", ["--a", f, *synth]))
    for i in range(len(grabber) - 1):
        plan.append(
            (
                f"grabber-pair-{i + 1}-{i + 2}",
                ["--a", grabber[i], "--b", grabber[i + 1], "--intrinsics", GRABBER_INTRINSICS],
            )
        )
    return plan


def check_plan(data):
    """Noise-free pairs (B is the same file as A) for the harness check."""
    grabber = sorted(glob.glob(os.path.join(data, "kinect", "grabber_sequences", "pcd", "*.pcd")))
    milk = os.path.join(data, "kinect", "milk_cartoon_all_small_clorox.pcd")
    return [
        ("milk-clean", ["--a", milk, "--b", milk]),
        ("grabber-1-clean", ["--a", grabber[0], "--b", grabber[0], "--intrinsics", GRABBER_INTRINSICS]),
    ]


def _run(cmd, log):
    print("$ " + " ".join(cmd), file=log, flush=True)
    proc = subprocess.run(cmd, capture_output=True, text=True)
    log.write(proc.stdout + proc.stderr)
    log.flush()
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()[-500:]}")


def view_args(yaw, pitch, tz, random_n, max_angle, max_translation, seed):
    """mdreg-dataset view's arguments for a yaw x pitch x tz grid (comma lists, degrees and metres)
    plus random_n seeded random poses (none when 0)."""
    out = []
    for flag, values in (("--yaw", yaw), ("--pitch", pitch), ("--tz", tz)):
        if values:
            out.append(f"{flag}=" + ",".join(f"{v:g}" for v in values))
    if random_n:
        out += [
            "--random",
            str(random_n),
            "--max-angle",
            f"{max_angle:g}",
            "--max-translation",
            f"{max_translation:g}",
            "--seed",
            str(seed),
        ]
    return out


def build(
    binary,
    catalogue_path,
    plan,
    rotations=None,
    max_rotation=60.0,
    rotation_res=5.0,
    log_path=None,
    scenes=None,
    rotate=True,
    views=None,
    view_threads=1,
):
    """Creates catalogue_path (replacing it) with the planned scenes and their samples: rotated
    ones (unless rotate is False) and, when views is a list of view_args, view samples."""
    if not os.access(binary, os.X_OK):
        raise BuildError(f"{binary} not found or not executable (build mdreg-dataset, or --bin)")
    if scenes:
        plan = [p for p in plan if p[0] in set(scenes)]
        if not plan:
            raise BuildError(f"none of the scenes {scenes} is in the plan")
    if os.path.exists(catalogue_path):
        os.remove(catalogue_path)
    os.makedirs(os.path.dirname(os.path.abspath(catalogue_path)), exist_ok=True)
    log = open(log_path, "a") if log_path else sys.stderr
    try:
        for name, args in plan:
            _run([binary, "ingest", "--catalogue", catalogue_path, "--scene", name, *args], log)
        rot = [binary, "rotate", "--catalogue", catalogue_path, "--quiet"] + (
            ["--rotations=" + ",".join(f"{r:g}" for r in rotations)]
            if rotations
            else ["--max-rotation", f"{max_rotation:g}", "--rotation-res", f"{rotation_res:g}"]
        )
        if rotate:
            _run(rot, log)
        if views:
            _run(
                [binary, "view", "--catalogue", catalogue_path, "--quiet", "--threads", str(view_threads), *views], log
            )
    finally:
        if log_path:
            log.close()
    return [p[0] for p in plan]
