"""Frame encodings measured on real TUM frames (issue 25, item 2): bytes per stored frame and the
time to write and read it, for the filters plain h5py has (deflate level, shuffle) and chunk shapes.

Usage: python tools/bench/dataset/encoding.py [--root DIR] [--frames N]
The frames are built as `mdreg-dataset import-tum` builds them (dataset/src/tum.cpp LoadFrame):
rgb uint8 H x W x 3, xyz float32 metres (NaN invalid) from depth / depth_factor and the intrinsics.
Also measured, for reference only: the source depth as uint16 (not stored: readers and the schema
say xyz float32, SCHEMA.md).
"""

import argparse
import os
import tempfile
import time

import h5py
import numpy as np
from PIL import Image


def frames(root, n, k=(517.3, 516.5, 318.6, 255.3), depth_factor=5000.0):
    fx, fy, cx, cy = k
    names = []
    with open(os.path.join(root, "depth.txt")) as f:
        depth = [line.split()[1] for line in f if line.strip() and not line.startswith("#")]
    with open(os.path.join(root, "rgb.txt")) as f:
        rgb = [line.split()[1] for line in f if line.strip() and not line.startswith("#")]
    step = max(1, len(depth) // n)
    for i in range(0, min(len(depth), len(rgb)), step)[:n]:
        names.append((rgb[i], depth[i]))
    out = []
    for r, d in names:
        c = np.asarray(Image.open(os.path.join(root, r)).convert("RGB"), dtype=np.uint8)
        z16 = np.asarray(Image.open(os.path.join(root, d)), dtype=np.uint16)
        h, w = z16.shape
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        z = z16 / depth_factor
        xyz = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=-1).astype(np.float32)
        xyz[z16 == 0] = np.nan
        out.append((c, xyz, z16))
    return out


def measure(data, name, make, chunk, level, shuffle):
    with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR")) as tmp:
        path = os.path.join(tmp, "f.h5")
        t0 = time.perf_counter()
        with h5py.File(path, "w", libver=("earliest", "v108")) as f:
            for i, frame in enumerate(data):
                a = make(frame)
                ch = chunk(a.shape)
                f.create_dataset(
                    str(i),
                    data=a,
                    chunks=ch,
                    compression="gzip" if level else None,
                    compression_opts=level or None,
                    shuffle=shuffle,
                )
        write = (time.perf_counter() - t0) / len(data)
        size = os.path.getsize(path) / len(data)
        t0 = time.perf_counter()
        with h5py.File(path, "r") as f:
            for i in range(len(data)):
                f[str(i)][()]
        read = (time.perf_counter() - t0) / len(data)
    print(f"{name:<44} {size / 1e6:7.3f} MB {write * 1e3:7.1f} ms {read * 1e3:7.1f} ms", flush=True)
    return size


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--root", default="/work/devsets/tum-fr1rpy")
    p.add_argument("--frames", type=int, default=8)
    a = p.parse_args()
    data = frames(a.root, a.frames)
    h, w = data[0][2].shape
    print(f"{len(data)} frames {w}x{h} from {a.root}; per frame: stored bytes, write, read")
    print(f"{'encoding':<44} {'size':>10} {'write':>10} {'read':>10}")
    rows = lambda r: lambda s: (min(r, s[0]),) + s[1:]  # noqa: E731
    whole = lambda s: s  # noqa: E731
    planar = lambda r: lambda s: (min(r, s[0]), s[1], 1)  # noqa: E731
    rgb = lambda f: f[0]  # noqa: E731
    xyz = lambda f: f[1]  # noqa: E731
    for level in (1, 4, 6, 9):
        measure(data, f"rgb  rows 120 deflate {level}", rgb, rows(120), level, False)
    measure(data, "rgb  rows 120 deflate 1 shuffle (today)", rgb, rows(120), 1, True)
    measure(data, "rgb  whole deflate 4", rgb, whole, 4, False)
    measure(data, "rgb  planar 120 rows deflate 4", rgb, planar(120), 4, False)
    measure(data, "xyz  uncompressed", xyz, rows(120), 0, False)
    for level in (1, 4, 6, 9):
        measure(data, f"xyz  rows 120 deflate {level} shuffle", xyz, rows(120), level, True)
    measure(data, "xyz  rows 120 deflate 4 no shuffle", xyz, rows(120), 4, False)
    measure(data, "xyz  whole deflate 4 shuffle", xyz, whole, 4, True)
    for level in (1, 4, 6):
        measure(data, f"xyz  planar 120 rows deflate {level} shuffle", xyz, planar(120), level, True)
    measure(data, "xyz  planar 480 rows deflate 4 shuffle", xyz, planar(480), 4, True)
    for level in (1, 4, 9):
        measure(data, f"depth uint16 rows 120 deflate {level} shuffle (ref.)", lambda f: f[2], rows(120), level, True)


if __name__ == "__main__":
    main()
