"""SuperGlue's pose error and AUC on the fixture (reference: models/utils.py at ddcf11f)."""

import os, sys, numpy as np

REF = os.environ.get("MDREG_REF", "/tmp/ref")
import stubs, fixture

np.trapz = np.trapezoid  # numpy 2 renamed it (same function)
sys.path.insert(0, os.path.join(REF, "superglue"))
from models.utils import compute_pose_error, pose_auc

errs = []
for scene, Tg, Te in fixture.pose_pairs():
    if Te is None:
        err_t, err_R = np.inf, np.inf  # match_pairs.py: a failure
    else:
        err_t, err_R = compute_pose_error(Tg, Te[:3, :3], Te[:3, 3])
    errs.append(np.maximum(err_t, err_R))  # match_pairs.py
np.set_printoptions(precision=17)
print("errors", repr([float(e) for e in errs]))
print("auc", repr([float(a) for a in pose_auc(errs, [5, 10, 20])]))
edge = [5.0, 10.0, 0.5, np.inf, 20.0, 7.25, 5.0]
print("auc_edge", repr([float(a) for a in pose_auc(edge, [5, 10, 20])]))
# A translation nearly reversed (angle_t folded to 180 - a): pair 0's truth, t_est = -0.9 t_gt.
_, Tg, _ = fixture.pose_pairs()[0]
Te = fixture.T(Tg[:3, :3], -0.9 * Tg[:3, 3])
print("reversed", repr(float(np.maximum(*compute_pose_error(Tg, Te[:3, :3], Te[:3, 3])))))
