"""Fixtures shared by the reference runs: seeded poses, the same as tests/eval/protocols_test.cpp builds."""

import numpy as np


def rot(axis, deg):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    a = np.deg2rad(deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def T(R, t):
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


MASK = (1 << 64) - 1


class SplitMix64:
    """splitmix64 (Steele et al. 2014): the same stream in Python and in tests/eval/protocols_test.cpp."""

    def __init__(self, seed):
        self.s = seed & MASK

    def next(self):
        self.s = (self.s + 0x9E3779B97F4A7C15) & MASK
        z = self.s
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return z ^ (z >> 31)

    def uniform(self, lo, hi):
        return lo + (hi - lo) * ((self.next() >> 11) * (1.0 / 9007199254740992.0))


def pose_pairs(seed=24, n=30):
    """(scene, T_gt, T_est or None): scenes s0..s2 of 14, 10 and 6 pairs; every 7th pair failed."""
    g = SplitMix64(seed)
    out = []
    for i in range(n):
        scene = "s0" if i < 14 else ("s1" if i < 24 else "s2")
        ax = [g.uniform(-1, 1) for _ in range(3)]
        ang = g.uniform(5, 40)
        t = [g.uniform(-0.4, 0.4) for _ in range(3)]
        Tg = T(rot(ax, ang), t)
        ex = [g.uniform(-1, 1) for _ in range(3)]
        eang = g.uniform(0, 1) ** 2 * 12
        et = [g.uniform(-1, 1) * g.uniform(0, 0.05) for _ in range(3)]
        Te = T(rot(ex, eang) @ Tg[:3, :3], Tg[:3, 3] + np.array(et))
        out.append((scene, Tg, None if i % 7 == 3 else Te))
    return out


def correspondences(i, n=25):
    """Ground-truth correspondences of pair i (target frame, metres): n points from seed 100 + i."""
    g = SplitMix64(100 + i)
    pts = []
    for _ in range(n):
        x = g.uniform(-2.0, 2.0)
        y = g.uniform(-1.5, 1.5)
        z = g.uniform(1.0, 5.0)
        pts.append([x, y, z])
    return np.array(pts)


def match_distances(i, n=40):
    """|T_gt a - b| of pair i's mutual matches (metres): n draws from seed 200 + i, pair 5 without a match."""
    if i == 5:
        return np.zeros(0)
    g = SplitMix64(200 + i)
    scale = g.uniform(0.1, 1.5)
    return np.array([g.uniform(0.0, 1.0) * scale for _ in range(n)])


def hpatches_pair(i, n=30, dim=8):
    """Pair i of the hpatches fixture (seed 300 + i): A's and B's keypoints (float32 pixels), unit
    float32 descriptors and the homography H_b_from_a. B's keypoint k is A's k moved by H plus up to
    8 px of noise per axis, its descriptor A's plus up to 0.3 per component, so that some nearest
    neighbours are wrong and some not mutual. Pair 7 has no keypoint in B (no match)."""
    g = SplitMix64(300 + i)
    H = np.array(
        [
            [1 + g.uniform(-0.05, 0.05), g.uniform(-0.05, 0.05), g.uniform(-20, 20)],
            [g.uniform(-0.05, 0.05), 1 + g.uniform(-0.05, 0.05), g.uniform(-20, 20)],
            [g.uniform(-1e-4, 1e-4), g.uniform(-1e-4, 1e-4), 1.0],
        ]
    )
    ka = np.array([[g.uniform(0, 640), g.uniform(0, 480)] for _ in range(n)], dtype=np.float32)
    da = np.array([[g.uniform(0, 1) for _ in range(dim)] for _ in range(n)])
    kb, db = [], []
    for k in range(n):
        p = H @ np.array([float(ka[k, 0]), float(ka[k, 1]), 1.0])
        x = p[0] / p[2] + g.uniform(-8, 8)
        y = p[1] / p[2] + g.uniform(-8, 8)
        kb.append([x, y])
        db.append([da[k, c] + g.uniform(-0.3, 0.3) for c in range(dim)])
    da = da / np.linalg.norm(da, axis=1, keepdims=True)
    db = np.array(db)
    db = db / np.linalg.norm(db, axis=1, keepdims=True)
    kb = np.array(kb, dtype=np.float32)
    if i == 7:
        kb, db = kb[:0], db[:0]
    return ka, da.astype(np.float32), kb, db.astype(np.float32), H


def overlap_3dmatch(i):
    """Pair i's overlap for 3dmatch's split: the boundaries on every 6th pair (0.3, a 3DMatch pair, and
    0.1, a 3DLoMatch pair), else a draw in [0, 0.9) from seed 300 + i."""
    if i % 6 == 0:
        return 0.3
    if i % 6 == 1:
        return 0.1
    return SplitMix64(300 + i).uniform(0.0, 0.9)


def splits_3dmatch(n=30):
    """{split: pair indices}: 3DMatch the pairs with overlap >= 0.3 (the toolbox's getGtInfoLog.m),
    3DLoMatch those with 0.1 <= overlap < 0.3 (Predator's configs/indoor/3DLoMatch.pkl: 10-30 %)."""
    ov = [overlap_3dmatch(i) for i in range(n)]
    return {
        "3dmatch": [i for i in range(n) if ov[i] >= 0.3],
        "3dlomatch": [i for i in range(n) if 0.1 <= ov[i] < 0.3],
    }
