"""Numpy-only descriptor plugins for the plugin tests (imported by the batch workers by module name).

harris_rings: Harris corners with a rotation-invariant descriptor (mean and spread of the intensity on
rings around the corner); local_shape: a rotation-invariant 3D descriptor (neighbour counts and the
eigenvalues of the neighbourhood's scatter at four radii). Neither is meant to be good, only real.
"""

import fcntl
import os
import time

import numpy as np

RADII_PX = np.arange(2, 12, dtype=np.float32)  # ring radii (px)
RING_SAMPLES = 24


def _box(a, r):
    """Sum over a (2r+1)^2 window (zero outside), through a summed-area table."""
    s = np.pad(a, ((r + 1, r), (r + 1, r))).cumsum(0).cumsum(1)
    n = 2 * r + 1
    return s[n:, n:] - s[:-n, n:] - s[n:, :-n] + s[:-n, :-n]


def _bilinear(img, x, y):
    h, w = img.shape
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    return (
        (1 - fx) * (1 - fy) * img[y0, x0]
        + fx * (1 - fy) * img[y0, x0 + 1]
        + (1 - fx) * fy * img[y0 + 1, x0]
        + fx * fy * img[y0 + 1, x0 + 1]
    )


def harris_rings(rgb, mask):
    gray = rgb.astype(np.float32).mean(axis=2)
    gy, gx = np.gradient(gray)
    sxx, syy, sxy = _box(gx * gx, 2), _box(gy * gy, 2), _box(gx * gy, 2)
    response = sxx * syy - sxy * sxy - 0.04 * (sxx + syy) ** 2
    border = int(RADII_PX[-1]) + 2
    valid = mask.copy()
    valid[:border], valid[-border:], valid[:, :border], valid[:, -border:] = False, False, False, False
    # Non-maximum suppression in a 7x7 window.
    pad = np.pad(response, 3, constant_values=-np.inf)
    local_max = np.ones_like(valid)
    for dy in range(7):
        for dx in range(7):
            local_max &= response >= pad[dy : dy + response.shape[0], dx : dx + response.shape[1]]
    ys, xs = np.nonzero(valid & local_max & (response > 0))
    order = np.argsort(-response[ys, xs], kind="stable")[:600]
    ys, xs = ys[order].astype(np.float32), xs[order].astype(np.float32)
    angles = np.linspace(0, 2 * np.pi, RING_SAMPLES, endpoint=False, dtype=np.float32)
    desc = []
    for r in RADII_PX:
        px = xs[:, None] + r * np.cos(angles)[None, :]
        py = ys[:, None] + r * np.sin(angles)[None, :]
        ring = _bilinear(gray, px, py)
        desc += [ring.mean(axis=1), ring.std(axis=1)]
    desc = np.stack(desc, axis=1)
    desc -= desc.mean(axis=1, keepdims=True)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True) + 1e-6
    return np.stack([xs, ys], axis=1).astype(np.float32), desc.astype(np.float32)


def local_shape(xyz, rgb, keypoints):
    pts = xyz[::3, ::3].reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    out = np.full((len(keypoints), 16), np.nan, dtype=np.float32)
    for i, k in enumerate(keypoints):
        d = np.linalg.norm(pts - k, axis=1)
        row = []
        for radius in (0.02, 0.04, 0.06, 0.08):
            near = pts[d < radius]
            if len(near) < 5:
                break
            ev = np.linalg.eigvalsh(np.cov((near - near.mean(axis=0)).T))
            row += [np.log(len(near))] + list(np.sqrt(np.maximum(ev, 0)) / radius)
        if len(row) == 16:
            out[i] = row
    return out


def raises(rgb, mask):
    raise ValueError("this plugin always fails")


def wrong_shape(rgb, mask):
    return np.zeros((10, 3), np.float32), np.zeros((10, 8), np.float32)


def wrong_dtype(rgb, mask):
    return np.zeros((10, 2), np.float64), np.zeros((10, 8), np.float32)


def nan_keypoints(rgb, mask):
    kp = np.full((4, 2), 100, np.float32)
    kp[2, 0] = np.nan
    return kp, np.ones((4, 8), np.float32)


def wrong_rows_3d(xyz, rgb, keypoints):
    return np.zeros((len(keypoints) + 1, 4), np.float32)


# Plugins that take their process down or never return (tests/python/test_plugin_isolation.py): each
# costs only its own rows, as it runs in a worker process of its own.
def segfaults(rgb, mask):
    import ctypes

    ctypes.string_at(0)  # reads address 0: SIGSEGV


def exits(rgb, mask):
    os._exit(0)


def hangs(rgb, mask):
    time.sleep(3600)


def segfaults_3d(xyz, rgb, keypoints):
    import ctypes

    ctypes.string_at(0)


def hangs_from_third_call(rgb, mask):
    """harris_rings, but from its third call on (call 1: scene A, 2: the first sample) it hangs; the
    calls are counted in the file $MDREG_TEST_CALLS."""
    path = os.environ["MDREG_TEST_CALLS"]
    with open(path, "a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        f.write("x")
        f.seek(0)
        calls = len(f.read())
    if calls >= 3:
        time.sleep(3600)
    return harris_rings(rgb, mask)
