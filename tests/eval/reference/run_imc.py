"""IMC's stereo pose error, accuracy and mean over scenes on the fixture (reference at e3c1cbd)."""

import os, sys, numpy as np

REF = os.environ.get("MDREG_REF", "/tmp/ref")
from collections import OrderedDict
import stubs, fixture

sys.path.insert(0, os.path.join(REF, "imc"))
from utils.eval_helper import evaluate_R_t
import utils.pack_helper as ph

pairs = fixture.pose_pairs()
overlap = {i: (0.05 if i % 5 == 2 else 0.5) for i in range(len(pairs))}  # covisibility: every 5th from 2 below 0.1
err = {}
for i, (scene, Tg, Te) in enumerate(pairs):
    if Te is None:
        err[i] = (np.pi, np.pi / 2)  # eval_essential_matrix's failure
    else:
        err[i] = evaluate_R_t(Tg[:3, :3], Tg[:3, 3], Te[:3, :3], Te[:3, 3])
print("pose_error_deg", repr([float(max(q, t) * 180 / np.pi) for q, t in err.values()]))


def run(scene_of, errors, covis):
    """compute_qt_auc per scene at th 0.1 (its loaders replaced by the fixture), then average_stereo_over_scenes."""
    res = OrderedDict()
    scenes = sorted(set(scene_of.values()))
    for s in scenes:
        cur = {}
        keys = [i for i in scene_of if scene_of[i] == s]
        ph.get_data_path = lambda cfg: None
        ph.get_pairs_per_threshold = lambda d: {0.1: None}
        ph.get_stereo_pose_file = lambda cfg, th: th
        ph.load_h5_valid_image = lambda th, dep: OrderedDict(
            (str(i), errors[i]) for i in keys if th is None or covis[i] >= th
        )
        ph.compute_qt_auc(cur, [], None)
        res[s] = {"stereo": {"run_0": {k: v for k, v in cur.items() if k.endswith("_th_0.1")}}}
    res["allseq"] = {"stereo": {"run_avg": OrderedDict()}}
    ph.average_stereo_over_scenes(None, res, 1)
    a = res["allseq"]["stereo"]["run_avg"]
    return (
        float(a["qt_auc_05_th_0.1"]["mean"]),
        float(a["qt_auc_10_th_0.1"]["mean"]),
        {s: res[s]["stereo"]["run_0"]["qt_auc_10_th_0.1"] for s in scenes},
    )


scene_of = {i: p[0] for i, p in enumerate(pairs)}
print("maa5, maa10, per scene", run(scene_of, err, overlap))
# Edge errors at the bins' edges (degrees given exactly: radians * 180 / pi round-trips for these).
edge_deg = [1.0, 2.0, 10.0, 0.5, 9.0, 3.0]
edge = {i: (np.deg2rad(d), 0.0) for i, d in enumerate(edge_deg)}
print("edge back to deg", [float(q * 180.0 / np.pi) for q, _ in edge.values()])
print("edge maa5, maa10", run({i: "e" for i in edge}, edge, {i: 1.0 for i in edge}))
# A perfect estimate (evaluate_R_t's eps decides the error): pair 1's truth as the estimate.
_, Tg, _ = pairs[1]
q, t = evaluate_R_t(Tg[:3, :3], Tg[:3, 3], Tg[:3, :3], Tg[:3, 3])
print("perfect", repr(float(max(q, t) * 180 / np.pi)))
