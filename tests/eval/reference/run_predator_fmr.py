"""3DMatch's IR and FMR per scene, then the mean over scenes, on the fixture's match distances:
Predator's lib/benchmark_utils.py fmr_wrt_inlier_ratio and fmr_wrt_distance at 8c78f12 (FMR at
tau2 = 0.01 .. 0.20, and at tau1 = 0.01 .. 0.20 m; both divide by 8, 3DMatch's scene count, so their
values are rescaled by 8 / 3 here), and the IR lines of
scripts/evaluate_predator.py benchmark_predator (106-113, executed as they stand) on inlier ratios
(dist < 0.1).mean() as get_inlier_ratio computes them. A pair without a match has IR 0 (ours; the
reference never meets one, its np.mean of nothing would be NaN): the fixture's pair 5."""

import os, sys, types, numpy as np

REF = os.environ.get("MDREG_REF", "/tmp/ref")
sys.path.insert(0, os.path.join(REF, "site"))
import stubs, fixture

for name in ["scipy", "scipy.spatial", "scipy.spatial.transform", "open3d", "yaml", "tqdm"]:
    sys.modules.setdefault(name, types.ModuleType(name))
sys.modules["scipy.spatial.transform"].Rotation = None
sys.modules["tqdm"].tqdm = None
sys.path.insert(0, os.path.join(REF, "predator"))
from lib.benchmark_utils import fmr_wrt_distance, fmr_wrt_inlier_ratio

pairs = fixture.pose_pairs()
data = np.empty(len(pairs), dtype=object)
for i in range(len(pairs)):
    d = fixture.match_distances(i)
    data[i] = d if len(d) else np.array([np.inf])  # IR 0 for no match
split = [[0, 14], [14, 24], [24, 30]]
fmr = [v * 8 / 3 / 100 for v in fmr_wrt_inlier_ratio(data, split, distance_threshold=0.1)]
print("fmr_tau2_0.05", repr(fmr[4]))
print("fmr_tau2_grid", repr(fmr))
print("fmr_tau1_grid", repr([v * 8 / 3 / 100 for v in fmr_wrt_distance(data, split, inlier_ratio_threshold=0.05)]))
results = {
    "w_mutual": {"inlier_ratios": [float((data[i] < 0.1).mean()) for i in range(len(pairs))]},
    "wo_mutual": {"inlier_ratios": []},
}
lines = open(os.path.join(REF, "predator_evaluate_lines.py")).read()
inlier_ratio_threshold = 0.05
key = "w_mutual"
inliers, fmrs = [], []
exec(lines)  # the loop over split of evaluate_predator.py (lines 109-113)
print("ir", repr(float(np.mean(inliers))), "fmr", repr(float(np.mean(fmrs))))
# The split by overlap (fixture.splits_3dmatch): the same IR and FMR lines over each split's pairs,
# its scenes the runs of consecutive pairs of one scene (the fixture's pairs are in scene order).
for name, selected in fixture.splits_3dmatch(len(pairs)).items():
    results["w_mutual"]["inlier_ratios"] = [float((data[i] < 0.1).mean()) for i in selected]
    scenes = [pairs[i][0] for i in selected]
    split = [[scenes.index(s), len(scenes) - scenes[::-1].index(s)] for s in sorted(set(scenes))]
    inliers, fmrs = [], []
    exec(lines)
    print("split", name, "ir", repr(float(np.mean(inliers))), "fmr", repr(float(np.mean(fmrs))))
