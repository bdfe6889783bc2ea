#!/usr/bin/env python3
"""The cost of a Python descriptor plugin per sample, against the same work without Python.

    python tools/bench/python/bench_plugin.py --catalogue CAT.h5 [--samples N] [--repeat R]

Three ways, each on the same samples with `mdreg._core.Evaluator` (1 thread, model side cached):
  sift        measures=SIFT                      the baseline
  null        measures=SIFT,null                 + a plugin returning no keypoints: the pure
                                                   overhead of a call (image and mask to numpy, GIL,
                                                   checks)
  fixed500    measures=SIFT,fixed500             + a plugin returning 500 keypoints x 64 float32 it
                                                   computed once: the call plus converting, checking,
                                                   matching and fitting what it returns
Prints the median seconds per sample of each, the differences, and the plugin measure's own seconds
(the call with its conversions and checks, plus matching and fit), as a Markdown table.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO / "python"))

import mdreg  # noqa: E402
from mdreg import _core  # noqa: E402

_rng = np.random.default_rng(1)
_FIXED = (_rng.uniform(20, 600, size=(500, 2)).astype(np.float32), _rng.normal(size=(500, 64)).astype(np.float32))


def null(rgb, mask):
    return np.zeros((0, 2), np.float32), np.zeros((0, 8), np.float32)


def fixed500(rgb, mask):
    return _FIXED


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--catalogue", required=True)
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    mdreg.register_descriptor2d("null", null)
    mdreg.register_descriptor2d("fixed500", fixed500)
    cat = _core.NativeCatalogue(args.catalogue)
    ids = [f"{s.scene}/{s.name}" for s in cat.samples()][: args.samples]
    medians, own = {}, {}
    for way, measures in (("sift", "SIFT"), ("null", "SIFT,null"), ("fixed500", "SIFT,fixed500")):
        ev = _core.Evaluator(_core.EvalOptions(run_measures=measures), 1)
        ev.evaluate_sample(cat, ids[0])  # the model side, once
        times, plugin_seconds = [], []
        for _ in range(args.repeat):
            for sid in ids:
                t0 = time.perf_counter()
                r = ev.evaluate_sample(cat, sid)
                times.append(time.perf_counter() - t0)
                if way != "sift":
                    plugin_seconds.append(r.measure(way).seconds)  # its call, matching and fit
        medians[way] = statistics.median(times)
        own[way] = statistics.median(plugin_seconds) if plugin_seconds else float("nan")
    print(f"{len(ids)} samples x {args.repeat}, 1 thread, median seconds per sample\n")
    print("| way | s/sample | minus sift | the plugin measure's own seconds |\n|---|---|---|---|")
    for way, t in medians.items():
        print(f"| {way} | {t:.4f} | {t - medians['sift']:+.4f} | {own[way]:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
