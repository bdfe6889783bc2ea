"""A small TUM RGB-D sequence made from real Kinect PCD frames (tests/python/test_frames.py and
tests/dataset/dataset_writers_test.sh): frames 0.1 s apart (colour 5 ms after depth), depth in
units of 1/5000 m, ground truth at 100 Hz moving 1 mm a step.

As a program: python tum_sequence.py OUT_DIR PCD...
"""

import sys
from pathlib import Path

import numpy as np
from PIL import Image

import mdreg

FACTOR = 5000.0


def make_sequence(root, pcds):
    """Writes the sequence; returns each frame's (rgb, depth units) arrays."""
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb, depth, sources = ["# colour"], ["# depth"], []
    for k, pcd in enumerate(pcds):
        f = mdreg.load_pcd(pcd)
        z = f.xyz[..., 2]
        units = np.where(np.isfinite(z), np.round(np.nan_to_num(z) * FACTOR), 0).astype(np.uint16)
        Image.fromarray(f.rgb).save(root / "rgb" / f"{k}.png")
        Image.fromarray(units).save(root / "depth" / f"{k}.png")
        t = 100.0 + 0.1 * k
        rgb.append(f"{t + 0.005:.6f} rgb/{k}.png")
        depth.append(f"{t:.6f} depth/{k}.png")
        sources.append((f.rgb, units))
    (root / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (root / "depth.txt").write_text("\n".join(depth) + "\n")
    gt = [f"{99.9 + 0.01 * i:.6f} {0.001 * i:.6f} 0 0 0 0 0 1" for i in range(10 * len(pcds) + 30)]
    (root / "groundtruth.txt").write_text("# ground truth\n" + "\n".join(gt) + "\n")
    return sources


if __name__ == "__main__":
    make_sequence(Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]])
