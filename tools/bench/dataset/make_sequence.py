"""A long synthetic TUM RGB-D sequence for the scale benchmark (tools/bench/dataset/scale.sh), made
from a real one: its frames played forwards and backwards (so neighbouring frames stay neighbours),
30 frames a second, each frame's ground-truth pose that of its source frame (the nearest
ground-truth sample to the source's depth timestamp).

No two output frames are the same PNGs: pass r (0, 1, ...) of the source adds r depth units
(0.2 mm each at the TUM factor of 5000) to every valid depth pixel. Otherwise catalogue frames,
which are identified by their content (dataset/SCHEMA.md "Frames"), would be stored once per
source frame and the bytes per frame would be the source's, not the sequence's. The colour PNGs
are links to one copy of the source's (inside the output directory, so import-tum reads them).

Usage: python make_sequence.py --source DIR --out DIR --frames N
"""

import argparse
import bisect
import os
import sys

import numpy as np
from PIL import Image


def read_list(path):
    rows = []
    with open(path) as f:
        for line in f:
            if line.strip() and not line.startswith("#"):
                rows.append(line.split())
    return rows


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--source", required=True, help="a TUM-layout sequence (rgb.txt, depth.txt, groundtruth.txt)")
    p.add_argument("--out", required=True, help="directory to create")
    p.add_argument("--frames", type=int, required=True, help="frames to write")
    a = p.parse_args()
    src = os.path.abspath(a.source)
    rgb = read_list(os.path.join(src, "rgb.txt"))
    depth = read_list(os.path.join(src, "depth.txt"))
    gt = read_list(os.path.join(src, "groundtruth.txt"))
    n = min(len(rgb), len(depth))
    if n < 2 or a.frames < 2:
        sys.exit(f"{src}: need at least 2 frames, and --frames >= 2")
    gt_t = [float(r[0]) for r in gt]

    def pose(i):  # the ground-truth sample nearest the source frame's depth timestamp
        t = float(depth[i][0])
        k = bisect.bisect_left(gt_t, t)
        k = min((j for j in (k - 1, k) if 0 <= j < len(gt)), key=lambda j: abs(gt_t[j] - t))
        return gt[k][1:8]

    os.makedirs(os.path.join(a.out, "depth"))
    os.makedirs(os.path.join(a.out, "rgb"))
    os.makedirs(os.path.join(a.out, "source_rgb"))
    for i in range(n):
        name = f"{i:05d}.png"
        with open(os.path.join(src, rgb[i][1]), "rb") as f, open(os.path.join(a.out, "source_rgb", name), "wb") as g:
            g.write(f.read())
    period = 2 * (n - 1)
    lines_rgb, lines_depth, lines_gt = ["# colour"], ["# depth"], ["# timestamp tx ty tz qx qy qz qw"]
    for k in range(a.frames):
        r = k // (n - 1)  # pass number: forwards, backwards, forwards, ...
        phase = k % period
        i = phase if phase < n else period - phase
        d = np.asarray(Image.open(os.path.join(src, depth[i][1])), dtype=np.uint16)
        shifted = np.where(d > 0, np.minimum(d.astype(np.uint32) + r, 65535), 0).astype(np.uint16)
        t = f"{1000 + k / 30:.6f}"
        Image.fromarray(shifted).save(os.path.join(a.out, "depth", f"{k:06d}.png"), compress_level=1)
        os.symlink(os.path.join("..", "source_rgb", f"{i:05d}.png"), os.path.join(a.out, "rgb", f"{k:06d}.png"))
        lines_rgb.append(f"{t} rgb/{k:06d}.png")
        lines_depth.append(f"{t} depth/{k:06d}.png")
        lines_gt.append(t + " " + " ".join(pose(i)))
        if k % 500 == 0:
            print(f"make_sequence: {k} / {a.frames} frames", file=sys.stderr, flush=True)
    for name, lines in (("rgb.txt", lines_rgb), ("depth.txt", lines_depth), ("groundtruth.txt", lines_gt)):
        with open(os.path.join(a.out, name), "w") as f:
            f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
