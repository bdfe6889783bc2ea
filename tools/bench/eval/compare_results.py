#!/usr/bin/env python3
"""Are two mdreg-eval results directories bit-identical? Every row column of results.h5 but the wall
times, the estimated T and H, and details_json without its timing keys; exit 1 on any difference.

    tools/bench/eval/compare_results.py RESULTS_A RESULTS_B

Used to show that a redesign changes no result (e.g. before/after, or --threads 1 against 2).
"""

import json
import sys

import h5py
import numpy as np

TIMING = {"seconds", "sample_seconds"}


def strip(o):
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items() if "seconds" not in k and k not in ("prepare3d",)}
    if isinstance(o, list):
        return [strip(v) for v in o]
    return o


def load(d):
    f = h5py.File(d + "/results.h5", "r")
    rows = {k: f["rows"][k][()] for k in f["rows"]}
    return rows


a, b = load(sys.argv[1]), load(sys.argv[2])
bad = 0
keys = sorted(set(a) | set(b))
for k in keys:
    if k in TIMING:
        continue
    if k not in a or k not in b:
        print("column only in one:", k)
        bad += 1
        continue
    x, y = a[k], b[k]
    if k == "details_json":
        for i, (p, q) in enumerate(zip(x, y)):
            if strip(json.loads(p)) != strip(json.loads(q)):
                print("details differ at row", i)
                bad += 1
                if bad > 5:
                    break
        continue
    if x.shape != y.shape:
        print(k, "shape", x.shape, y.shape)
        bad += 1
        continue
    if x.dtype.kind == "f":
        same = np.array_equal(x, y, equal_nan=True)
    else:
        same = np.array_equal(x, y)
    if not same:
        idx = np.argwhere(~((x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind == "f" else (x != y)))
        print("column", k, "differs;", len(idx), "entries, first", idx[:3].tolist())
        bad += 1
n = len(a["measure"])
print(
    f"{n} rows compared, {len(keys)} columns; {'IDENTICAL' if not bad else str(bad) + ' differences'} (timings excluded)"
)
sys.exit(1 if bad else 0)
