"""The one error definition used for every method: signed, wrapped to (-180, 180] degrees."""

import math

import numpy as np


def wrap_deg(angle_deg):
    """Wraps an angle (deg) to (-180, 180]; 180 stays 180 and -180 becomes 180."""
    return angle_deg - 360.0 * math.ceil((angle_deg - 180.0) / 360.0)


def signed_error_deg(computed_deg, reference_deg):
    """computed - reference, wrapped to (-180, 180]."""
    return wrap_deg(computed_deg - reference_deg)


def angle_from_h_deg(H_sample_from_a):
    """Rotation about the optical axis read from a homography, atan2(H10, H00) of H / H22."""
    H = np.asarray(H_sample_from_a, dtype=np.float64)
    if H.shape != (3, 3) or not np.all(np.isfinite(H)) or H[2, 2] == 0:
        raise ValueError("not a finite 3x3 homography with H[2,2] != 0")
    H = H / H[2, 2]
    return math.degrees(math.atan2(H[1, 0], H[0, 0]))


def angle_from_t_deg(T_sample_from_a):
    """Rotation about the camera z axis read from a rigid transform, atan2(R10, R00)."""
    T = np.asarray(T_sample_from_a, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("not a finite 4x4 transform")
    return math.degrees(math.atan2(T[1, 0], T[0, 0]))
