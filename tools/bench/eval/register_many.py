#!/usr/bin/env python3
"""One frame against many: mdreg.Registrar with A prepared once against separate mdreg.register
calls, on the same pairs; prints both times and checks that the poses are the same bits.

    tools/bench/eval/register_many.py CATALOGUE [--count 20] [--measures all] [--threads 2]

Both ways run pair by pair, interleaved. A is the first scene's A; the Bs are the B frames of the first COUNT scenes in catalogue order
(on an import-tum catalogue with --pairs-gap 1: A = frame 0 against frames 1..COUNT, a keyframe
against the sequence that follows it).
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "python"))
import mdreg  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("catalogue")
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--measures", default="all")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args()
    if args.count < 1:
        p.error("--count must be at least 1")
    cat = mdreg.Catalogue(args.catalogue)
    scenes = cat.scenes()[: args.count]
    if len(scenes) < args.count:
        p.error(f"{args.catalogue} has {len(scenes)} scenes, fewer than --count {args.count}")
    a = cat.load_scene(scenes[0]).a
    bs = [cat.load_scene(s).b for s in scenes]
    print(
        f"register_many: {args.catalogue}, A = {scenes[0]}/A against {len(bs)} B frames, "
        f"measures {args.measures}, {args.threads} thread(s), seed {args.seed}",
        flush=True,
    )
    # Interleaved, pair by pair, so that a change of the machine's load hits both ways alike.
    t0 = time.perf_counter()
    reg = mdreg.Registrar(measures=args.measures, threads=args.threads, seed=args.seed)
    model = reg.prepare(a)
    t_prepared = time.perf_counter() - t0
    t_separate = 0.0
    prepared, separate = [], []
    for i, b in enumerate(bs):
        t0 = time.perf_counter()
        prepared.append(reg.register(model, b))
        t1 = time.perf_counter()
        separate.append(mdreg.register(a, b, measures=args.measures, threads=args.threads, seed=args.seed))
        t2 = time.perf_counter()
        t_prepared += t1 - t0
        t_separate += t2 - t1
        rate = (i + 1) / (t_prepared + t_separate)
        eta = (len(bs) - i - 1) / rate
        print(
            f"\r  {i + 1}/{len(bs)} pairs, {rate:.2f} pairs/s both ways, ETA {eta:.0f} s",
            end="",
            file=sys.stderr,
            flush=True,
        )
    print("", file=sys.stderr)
    same = all(np.array_equal(x.T_b_from_a, y.T_b_from_a, equal_nan=True) for x, y in zip(prepared, separate))
    ok = sum(r.ok for r in prepared)
    print(f"| {len(bs)} pairs | total s | s per pair |")
    print("|---|---|---|")
    print(f"| A prepared once (Registrar) | {t_prepared:.2f} | {t_prepared / len(bs):.3f} |")
    print(f"| separate mdreg.register calls | {t_separate:.2f} | {t_separate / len(bs):.3f} |")
    print(
        f"speed-up {t_separate / t_prepared:.2f}x; A's preparation {model.seconds:.3f} s; {ok}/{len(bs)} registered; "
        f"poses {'bit-identical' if same else 'DIFFER'}"
    )
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
