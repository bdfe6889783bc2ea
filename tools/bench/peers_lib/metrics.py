"""The registration metrics of eval/METRICS.md (metrics_version 1), for the peers' 6-DoF estimates.

mdreg computes them in C++ (eval/src/metrics/); this is the same definitions in numpy for the peers,
unit-tested on hand-computed cases in tests/bench/test_metrics.py. Needs numpy only.
"""

import math

import numpy as np

METRICS_VERSION = 1
MAA_THRESHOLDS_DEG = tuple(range(1, 11))  # maa_rot_10deg: t = 1, 2, ..., 10 deg


def _rigid(T, name):
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name}: not a finite 4x4 transform")
    return T


def rotation_angle_deg(R):
    """Geodesic angle of a rotation matrix, acos(clamp((trace R - 1) / 2, -1, 1)), in [0, 180]."""
    c = (float(np.trace(np.asarray(R, dtype=np.float64))) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def rre_deg(T_est, T_gt):
    """Geodesic rotation error: the angle of R_est^T R_gt (degrees)."""
    Te, Tg = _rigid(T_est, "T_est"), _rigid(T_gt, "T_gt")
    return rotation_angle_deg(Te[:3, :3].T @ Tg[:3, :3])


def rte_m(T_est, T_gt):
    """Translation error |t_est - t_gt| (metres)."""
    Te, Tg = _rigid(T_est, "T_est"), _rigid(T_gt, "T_gt")
    return float(np.linalg.norm(Te[:3, 3] - Tg[:3, 3]))


def rmse_m(points_a, T_est, T_gt):
    """True RMSE of A's valid points under T_est against T_gt: sqrt(mean |T_est p - T_gt p|^2)."""
    Te, Tg = _rigid(T_est, "T_est"), _rigid(T_gt, "T_gt")
    p = np.asarray(points_a, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        raise ValueError("rmse_m: no valid point of A")
    d = p @ (Te[:3, :3] - Tg[:3, :3]).T + (Te[:3, 3] - Tg[:3, 3])
    return float(math.sqrt(np.mean(np.sum(d * d, axis=1))))


def view_angle_deg(T_gt):
    """The viewpoint angle of a sample: the geodesic angle of T_gt's rotation (degrees)."""
    return rotation_angle_deg(_rigid(T_gt, "T_gt")[:3, :3])


def _ok(r):
    return r.get("status") == "ok" and all(
        isinstance(r.get(k), (int, float)) and math.isfinite(r[k]) for k in ("rre_deg", "rte_m")
    )


def pose_summary(rows):
    """Per-measure summary of METRICS.md over rows (dicts with status, rre_deg, rte_m, rmse_m).

    Means, medians and maxima are over the pairs with an estimate; the recalls and mAA are over all
    pairs, a failure counting as wrong at every threshold. Thresholds are inclusive except
    rr_rmse_20cm (strict, as 3DMatch). A row with an estimate but no rmse_m fails rr_rmse_20cm.
    """
    n = len(rows)
    ok = [r for r in rows if _ok(r)]
    rre = np.array([r["rre_deg"] for r in ok], dtype=np.float64)
    rte = np.array([r["rte_m"] for r in ok], dtype=np.float64)
    rmse = np.array([r.get("rmse_m", math.nan) for r in ok], dtype=np.float64)
    nan = math.nan

    def frac(k):
        return k / n if n else nan

    out = {
        "pairs": n,
        "failures": n - len(ok),
        "mean_rre_deg": float(rre.mean()) if ok else nan,
        "median_rre_deg": float(np.median(rre)) if ok else nan,
        "max_rre_deg": float(rre.max()) if ok else nan,
        "mean_rte_m": float(rte.mean()) if ok else nan,
        "rr_1deg_2cm": frac(int(np.sum((rre <= 1.0) & (rte <= 0.02)))),
        "rr_15deg_30cm": frac(int(np.sum((rre <= 15.0) & (rte <= 0.30)))),
        "rr_rmse_20cm": frac(int(np.sum(np.isfinite(rmse) & (rmse < 0.2)))),
        "maa_rot_10deg": (float(np.mean([np.sum(rre <= t) / n for t in MAA_THRESHOLDS_DEG])) if n else nan),
    }
    return out


def ir_gt_2d(points_a, points_px_b, T_gt, K, threshold_px=3.0):
    """ir_gt of a 2D measure: the fraction of its correspondences (A's keypoint lifted to
    points_a, the sample's keypoint at points_px_b) whose A point, moved by T_gt and projected with
    K, lands within threshold_px (inclusive) of the sample keypoint; NaN without correspondences.
    A point that lands behind the camera counts as an outlier."""
    Tg = _rigid(T_gt, "T_gt")
    a = np.asarray(points_a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(points_px_b, dtype=np.float64).reshape(-1, 2)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"ir_gt_2d: {a.shape[0]} points of A against {b.shape[0]} of the sample")
    if a.shape[0] == 0:
        return math.nan
    q = a @ Tg[:3, :3].T + Tg[:3, 3]
    K = np.asarray(K, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * q[:, 0] / q[:, 2] + K[0, 2]
        v = K[1, 1] * q[:, 1] / q[:, 2] + K[1, 2]
        d = np.hypot(u - b[:, 0], v - b[:, 1])
    inlier = (q[:, 2] > 0) & np.isfinite(d) & (d <= threshold_px)
    return float(np.mean(inlier))
