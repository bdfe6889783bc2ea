#!/usr/bin/env python3
"""Where a mdreg-eval run's time goes: per-sample medians (and p90) of each stage, from the timings
results.h5 records in details_json, for one or more results directories side by side.

    tools/bench/eval/stages.py RESULTS [RESULTS ...]

Stages: the sample's wall time; the sample side's 3D chain (prepare3d: voxel grid, normals,
keypoints, each descriptor, total); each 2D descriptor's features on the sample; each measure's
own seconds; MDv+'s ICP refinement. The model side (once per scene) is not in these figures.
"""

import json
import sys

import h5py
import numpy as np


def stages(path):
    f = h5py.File(path + "/results.h5", "r")
    r = f["rows"]
    measure = [m.decode() for m in r["measure"][()]]
    sample = [f"{a.decode()}/{b.decode()}" for a, b in zip(r["scene"][()], r["sample"][()])]
    details = [json.loads(d) for d in r["details_json"][()]]
    seconds = r["seconds"][()]
    out = {}

    def add(name, value):
        if value is not None and np.isfinite(value):
            out.setdefault(name, []).append(float(value))

    seen = set()
    for i, m in enumerate(measure):
        if sample[i] not in seen:
            seen.add(sample[i])
            add("sample (wall)", r["sample_seconds"][i])
        d = details[i]
        if m == "FPFH":
            for k, v in (d.get("prepare3d") or {}).items():
                add(f"3D {k}", v)
        if "features_seconds_b" in d:
            add(f"2D {m} features", d["features_seconds_b"])
        if m == "MDv+":
            add("MDv+ ICP refinement", (d.get("refinement") or {}).get("seconds"))
        add(f"measure {m}", seconds[i])
    return out


def main():
    runs = [(p, stages(p)) for p in sys.argv[1:]]
    if not runs:
        raise SystemExit(__doc__)
    names = []
    for _, s in runs:
        names += [n for n in s if n not in names]
    head = "| stage | " + " | ".join(f"{p} median / p90 (s)" for p, _ in runs) + " |"
    print(head)
    print("|---" * (len(runs) + 1) + "|")
    for n in names:
        cells = []
        for _, s in runs:
            v = s.get(n)
            cells.append("-" if not v else f"{np.median(v):.3f} / {np.percentile(v, 90):.3f}")
        print(f"| {n} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
