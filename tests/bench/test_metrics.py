"""eval/METRICS.md (metrics_version 1) as the peers compute it, on hand-computed cases."""

import math

import numpy as np
import pytest

from bench_helpers import ry, rz
from peers_lib import metrics


def _T(R=None, t=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return T


def _rx(angle_deg):
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def test_rre_is_the_geodesic_angle_of_r_est_transposed_r_gt():
    assert metrics.rre_deg(_T(), _T(rz(30.0))) == pytest.approx(30.0)
    assert metrics.rre_deg(_T(rz(30.0)), _T(rz(-12.0))) == pytest.approx(42.0)
    # Rx(90)^T Ry(90) has trace 0: acos(-1/2) = 120 deg, not the 90 + 90 of the axis angles
    assert metrics.rre_deg(_T(_rx(90.0)), _T(ry(90.0))) == pytest.approx(120.0)
    assert metrics.rre_deg(_T(), _T(rz(180.0))) == pytest.approx(180.0)
    # a trace just above 3 (rounding) is clamped: 0, not NaN
    assert metrics.rre_deg(_T(np.eye(3) * (1 + 1e-12)), _T()) == 0.0
    # translation does not enter RRE
    assert metrics.rre_deg(_T(t=(1, 2, 3)), _T()) == 0.0


def test_rte_is_the_norm_of_the_translation_difference():
    assert metrics.rte_m(_T(t=(0.1, 0, 0)), _T(t=(0.1, 0.03, 0.04))) == pytest.approx(0.05)
    assert metrics.rte_m(_T(rz(40.0)), _T()) == 0.0  # rotation does not enter RTE


def test_rmse_is_over_a_points_under_the_estimate_against_the_ground_truth():
    pts = np.array([[1.0, 0, 0], [0, 0, 2.0]])
    # a pure translation error moves every point by it
    assert metrics.rmse_m(pts, _T(), _T(t=(0, 0, 0.1))) == pytest.approx(0.1)
    # Rz(90) moves (1,0,0) to (0,1,0): squared 2; (0,0,2) is on the axis: 0 -> sqrt(2/2) = 1
    assert metrics.rmse_m(pts, _T(rz(90.0)), _T()) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="no valid point"):
        metrics.rmse_m(np.zeros((0, 3)), _T(), _T())


def test_view_angle_and_refusals():
    assert metrics.view_angle_deg(_T(rz(25.0), (0.3, 0, 0))) == pytest.approx(25.0)
    assert metrics.view_angle_deg(_T(ry(-30.0))) == pytest.approx(30.0)
    with pytest.raises(ValueError, match="T_est"):
        metrics.rre_deg(np.full((4, 4), np.nan), _T())
    with pytest.raises(ValueError, match="T_gt"):
        metrics.rte_m(_T(), np.eye(3))


def _r(rre, rte, rmse, status="ok"):
    return {"status": status, "rre_deg": rre, "rte_m": rte, "rmse_m": rmse}


def test_summary_counts_failures_as_wrong_and_keeps_the_threshold_rules():
    rows = [
        _r(0.5, 0.01, 0.01),
        _r(1.0, 0.02, 0.19),  # exactly on 1 deg / 2 cm: inclusive, counts
        _r(3.5, 0.25, 0.2),  # RMSE exactly 0.2: strict, does not count
        _r(math.nan, math.nan, math.nan, status="failed"),
    ]
    s = metrics.pose_summary(rows)
    assert s["pairs"] == 4 and s["failures"] == 1
    assert s["mean_rre_deg"] == pytest.approx(5.0 / 3)
    assert s["median_rre_deg"] == pytest.approx(1.0)
    assert s["max_rre_deg"] == pytest.approx(3.5)
    assert s["mean_rte_m"] == pytest.approx(0.28 / 3)
    assert s["rr_1deg_2cm"] == pytest.approx(2 / 4)
    assert s["rr_15deg_30cm"] == pytest.approx(3 / 4)
    assert s["rr_rmse_20cm"] == pytest.approx(2 / 4)
    # t = 1, 2, 3: 2 of 4 within; t = 4 .. 10: 3 of 4 -> (3 * 0.5 + 7 * 0.75) / 10
    assert s["maa_rot_10deg"] == pytest.approx(0.675)


def test_summary_of_an_ok_row_without_numbers_is_a_failure_and_empty_is_nan():
    s = metrics.pose_summary([_r(0.1, 0.001, 0.001), _r(math.nan, 0.0, 0.0)])
    assert s["failures"] == 1 and s["rr_1deg_2cm"] == 0.5 and s["maa_rot_10deg"] == 0.5
    e = metrics.pose_summary([])
    assert e["pairs"] == 0 and math.isnan(e["mean_rre_deg"]) and math.isnan(e["rr_1deg_2cm"])


def test_ir_gt_2d_projects_a_through_the_ground_truth():
    K = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]])
    T = _T(t=(0.1, 0, 0))  # (0, 0, 1) -> (0.1, 0, 1) -> u = 525 * 0.1 + 320 = 372.5, v = 240
    a = np.array([[0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0], [0, 0, -2.0]])
    b = np.array(
        [
            [372.5, 240.0],
            [375.5, 240.0],  # on it; exactly 3 px away (inclusive)
            [372.5, 243.01],
            [320.0, 240.0],
        ]
    )  # 3.01 px away; a point behind the camera
    assert metrics.ir_gt_2d(a, b, T, K) == pytest.approx(0.5)
    assert math.isnan(metrics.ir_gt_2d(np.zeros((0, 3)), np.zeros((0, 2)), T, K))
    with pytest.raises(ValueError, match="2 points of A against 1"):
        metrics.ir_gt_2d(a[:2], b[:1], T, K)
