#!/usr/bin/env python3
"""Which part of each measure's rotation error is the ground truth's own (eval/FUSION.md,
"Refinement on real motion"): the mean products of the per-pair rotation error vectors
log(R_gt^T R) of every two measures, over the pairs all of them estimated.

If the measures' own errors were independent, every off-diagonal entry would be the ground
truth's error variance; entries above it are errors two measures share.

usage: errcov.py CATALOGUE.h5 RESULTS.h5 [--measures SURF,SIFT,...]
"""

import argparse
import os
import sys

import h5py
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from peers_lib import catalogue  # noqa: E402 (tools/bench on the path first)


def rotation_log_deg(R):
    """The rotation vector of R (deg); R orthonormal."""
    c = np.clip((np.trace(R) - 1) / 2, -1, 1)
    th = np.arccos(c)
    if th < 1e-12:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) * th / (2 * np.sin(th))
    return np.degrees(w)


def text(values):
    return [v.decode() if isinstance(v, bytes) else str(v) for v in values]


def ground_truth(path, scenes):
    """{scene: T_b_from_a} from the catalogue. Version 3 keeps scenes in part files behind external
    links, which a reader must check before following (dataset/SCHEMA.md): mdreg.Catalogue does."""
    with h5py.File(path, "r") as c:
        version = int(c.attrs.get("schema_version", 1))
    if version < 3:
        try:
            with catalogue.open_h5(path) as c:  # links and external storage refused first
                return {s: np.array(c["scenes"][s]["T_b_from_a"]) for s in scenes}
        except catalogue.CatalogueError as e:
            sys.exit(f"errcov.py: {e}")
    import mdreg

    try:
        with mdreg.Catalogue(path) as c:
            return {s: c.scene(s).T_b_from_a for s in scenes}
    except mdreg.Error as e:
        sys.exit(f"errcov.py: {e}")


def main(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("catalogue")
    p.add_argument("results")
    p.add_argument("--measures", default="SURF,SIFT,ORB,BRISK,MD2dR,MDv+,SHOT1344,SHOT352,FPFH")
    a = p.parse_args(argv)
    measures = list(dict.fromkeys(m for m in a.measures.split(",") if m))
    if len(measures) < 2:
        sys.exit(f"errcov.py: --measures '{a.measures}': name at least two measures")
    with h5py.File(a.results, "r") as f:
        rows = f["rows"]
        measure, scene, status = text(rows["measure"][:]), text(rows["scene"][:]), text(rows["status"][:])
        T = rows["T_sample_from_a"][:]
    gt = ground_truth(a.catalogue, sorted(set(scene)))
    err = {m: {} for m in measures}
    for i, m in enumerate(measure):
        if m in err and status[i] == "ok":
            err[m][scene[i]] = rotation_log_deg(gt[scene[i]][:3, :3].T @ T[i][:3, :3])
    missing = [m for m in measures if not err[m]]
    if missing:
        sys.exit(f"errcov.py: {a.results}: no ok rows for {', '.join(missing)}")
    common = sorted(set.intersection(*[set(e) for e in err.values()]))
    M = np.array([[np.mean([err[x][s] @ err[y][s] for s in common]) for y in measures] for x in measures])
    print(f"mean products of rotation error vectors (deg^2) over {len(common)} pairs")
    print(" " * 10 + "".join(f"{m:>10}" for m in measures))
    for i, x in enumerate(measures):
        print(f"{x:<10}" + "".join(f"{M[i, j]:10.4f}" for j in range(len(measures))))
    off = M[~np.eye(len(measures), dtype=bool)]
    print(f"median off-diagonal {np.median(off):.4f} deg^2 (rms {np.sqrt(np.median(off)):.3f} deg)")


if __name__ == "__main__":
    main(sys.argv[1:])
