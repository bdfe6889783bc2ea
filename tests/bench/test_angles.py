import math

import numpy as np
import pytest

from peers_lib.angles import angle_from_h_deg, angle_from_t_deg, signed_error_deg, wrap_deg


@pytest.mark.parametrize(
    "angle, wrapped",
    [
        (0.0, 0.0),
        (180.0, 180.0),
        (-180.0, 180.0),
        (190.0, -170.0),
        (-190.0, 170.0),
        (540.0, 180.0),
        (-540.0, 180.0),
        (359.5, -0.5),
        (-359.5, 0.5),
        (720.25, 0.25),
        (179.999, 179.999),
    ],
)
def test_wrap_deg_maps_into_half_open_interval(angle, wrapped):
    assert wrap_deg(angle) == pytest.approx(wrapped, abs=1e-9)


def test_signed_error_keeps_the_sign_and_wraps():
    assert signed_error_deg(30.5, 30.0) == pytest.approx(0.5)
    assert signed_error_deg(29.5, 30.0) == pytest.approx(-0.5)
    # across the +-180 seam: 179 vs -179 is 2 deg apart, not 358
    assert signed_error_deg(-179.0, 179.0) == pytest.approx(2.0)
    assert signed_error_deg(179.0, -179.0) == pytest.approx(-2.0)


def _rz(angle_deg):
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("angle", [-170.0, -90.0, -12.5, 0.0, 5.0, 30.0, 60.0, 135.0])
def test_angles_from_h_and_t_of_a_rotation_about_the_optical_axis(angle):
    K = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]])
    H = K @ _rz(angle) @ np.linalg.inv(K)
    assert angle_from_h_deg(3.7 * H) == pytest.approx(angle, abs=1e-9)  # scale of H is irrelevant
    T = np.eye(4)
    T[:3, :3] = _rz(angle)
    T[:3, 3] = [0.1, -0.2, 0.3]
    assert angle_from_t_deg(T) == pytest.approx(angle, abs=1e-9)


def test_positive_angle_turns_x_towards_y():
    # SCHEMA.md: positive angles turn +x towards +y.
    T = np.eye(4)
    T[:3, :3] = _rz(10.0)
    assert (T[:3, :3] @ [1, 0, 0])[1] > 0
    assert angle_from_t_deg(T) > 0


def test_degenerate_inputs_are_refused():
    with pytest.raises(ValueError):
        angle_from_h_deg(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        angle_from_h_deg(np.full((3, 3), np.nan))
    with pytest.raises(ValueError):
        angle_from_t_deg(np.eye(3))
