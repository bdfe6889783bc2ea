"""3DMatch's transformation error and per-scene recall on the fixture: Predator's lib/benchmark.py at 8c78f12
(computeTransformationErr, evaluate_registration); the information matrices from toolbox_info.txt (Octave)."""

import os, sys, numpy as np

REF = os.environ.get("MDREG_REF", "/tmp/ref")
sys.path.insert(0, os.path.join(REF, "site"))
import stubs, fixture

np.int = int  # evaluate_registration's np.int, removed in numpy 1.24 (it was the builtin int)
sys.path.insert(0, os.path.join(REF, "predator"))
from lib.benchmark import computeTransformationErr, evaluate_registration

pairs = fixture.pose_pairs()
infos = np.loadtxt(os.path.join(REF, "toolbox_info.txt")).reshape(-1, 6, 6)
p_all = []
for i, (scene, Tg, Te) in enumerate(pairs):
    p_all.append(float("nan") if Te is None else computeTransformationErr(np.linalg.inv(Tg) @ Te, infos[i]))
print("info_error_m2", repr(p_all))


def recall_per_scene(selected):
    """evaluate_registration per scene over the selected pairs (scenes in name order)."""
    recalls = {}
    for scene in sorted(set(pairs[i][0] for i in selected)):
        idx = [i for i in selected if pairs[i][0] == scene]
        n = 2 * len(idx) + 2
        gt_pairs = np.array([[2 * k, 2 * k + 2, n] for k in range(len(idx))])  # non-consecutive, as the protocol tests
        gt = np.stack([pairs[i][1] for i in idx])
        info = np.stack([infos[i] for i in idx])
        # evaluate_registration uses gt_mask > 0 as "tested": its index 0 is never tested, so a dummy first pair.
        gt_pairs = np.vstack([[0, 1, n], gt_pairs])
        gt = np.concatenate([np.eye(4)[None], gt])
        info = np.concatenate([np.eye(6)[None], info])
        res_idx = [k for k, i in enumerate(idx) if pairs[i][2] is not None]  # a failure: no estimate in the log
        result = np.stack([pairs[idx[k]][2] for k in res_idx])
        result_pairs = gt_pairs[1:][res_idx]
        prec, rec, flags = evaluate_registration(n, result, result_pairs, gt_pairs, gt, info)
        recalls[scene] = rec
    return recalls


recalls = recall_per_scene(range(len(pairs)))
print("recall per scene", recalls, "mean", float(np.mean(list(recalls.values()))))
# The boundary: T_gt = I, the estimate 0.2 m off along x, over 40 points: p == 0.2 ** 2 exactly?
q = fixture.correspondences(99, 40)
G = [np.hstack([np.eye(3), -np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])]) for c in q]
edge_info = sum(g.T @ g for g in G)
Te = np.eye(4)
Te[0, 3] = 0.2
p = computeTransformationErr(np.linalg.inv(np.eye(4)) @ Te, edge_info)
print("edge p", repr(p), p == 0.2**2, p <= 0.2**2)
# The boundary that decides <= from <: one correspondence, the estimate 0.2 m off: p == 0.2 ** 2 exactly.
one = fixture.correspondences(98, 1)
G1 = np.hstack(
    [np.eye(3), -np.array([[0, -one[0][2], one[0][1]], [one[0][2], 0, -one[0][0]], [-one[0][1], one[0][0], 0]])]
)
Te = np.eye(4)
Te[0, 3] = 0.2
p1 = computeTransformationErr(np.linalg.inv(np.eye(4)) @ Te, G1.T @ G1)
_, rec1, _ = evaluate_registration(
    4,
    Te[None],
    np.array([[0, 2, 4]]),
    np.array([[0, 1, 4], [0, 2, 4]]),
    np.stack([np.eye(4), np.eye(4)]),
    np.stack([np.eye(6), G1.T @ G1]),
)
print("boundary p", repr(p1), p1 == 0.2**2, "recall", rec1)
# A rotation error of 150 deg (a quaternion with w < 0 unless its sign is fixed): pair 2, its matrix.
_, Tg, _ = pairs[2]
Te = fixture.T(fixture.rot([0.3, -0.5, 0.8], 150) @ Tg[:3, :3], Tg[:3, 3] + np.array([0.1, -0.05, 0.2]))
print("turned", repr(computeTransformationErr(np.linalg.inv(Tg) @ Te, infos[2])))
Te2 = fixture.T(fixture.rot([-0.3, 0.5, -0.8], 150) @ Tg[:3, :3], Tg[:3, 3] + np.array([0.1, -0.05, 0.2]))
print("turned_back", repr(computeTransformationErr(np.linalg.inv(Tg) @ Te2, infos[2])))
# The split by overlap (fixture.splits_3dmatch): the same recall over each split's pairs alone.
for name, selected in fixture.splits_3dmatch(len(pairs)).items():
    r = recall_per_scene(selected)
    print("split", name, "pairs", len(selected), "recall per scene", r, "mean", repr(float(np.mean(list(r.values())))))
