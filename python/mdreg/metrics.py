"""The registration metrics and the field's evaluation protocols (eval/METRICS.md).

The C++ module ``mdreg/metrics.hpp``, bound: mdreg-eval, ``batch``, ``score`` and the peers
harness score with the same code. Poses are 4 x 4 ``T_sample_from_a`` arrays, angles in degrees,
lengths in metres; ``protocols()`` lists each protocol's reference, parameters and columns, and
``summarize(name, pairs)`` computes a protocol's columns over dicts with PairRecord's fields.
``score_estimates`` scores estimates made outside mdreg (with the matches they were fitted from) by
the code that scores mdreg's own measures (``mdreg/score.hpp``), and ``pair_record`` turns a scored
row into the dict ``summarize`` takes.
"""

import math
from typing import Any, Dict, List, Mapping, Sequence

from ._core import metrics as _metrics
from .errors import Error

version = _metrics.version
rotation_error_deg = _metrics.rotation_error_deg
translation_error_m = _metrics.translation_error_m
point_rmse_m = _metrics.point_rmse_m
superglue_pose_error_deg = _metrics.superglue_pose_error_deg
imc_pose_error_deg = _metrics.imc_pose_error_deg
information_matrix = _metrics.information_matrix
information_error_m2 = _metrics.information_error_m2
pose_auc = _metrics.pose_auc
imc_accuracy = _metrics.imc_accuracy
fraction_within = _metrics.fraction_within
fraction_below = _metrics.fraction_below
registration_recall = _metrics.registration_recall
rotation_accuracy_10deg = _metrics.rotation_accuracy_10deg
match_accuracy = _metrics.match_accuracy
inlier_ratio = _metrics.inlier_ratio
protocols = _metrics.protocols
summarize = _metrics.summarize
score_estimates = _metrics.score_estimates

# PairRecord's number fields (None or NaN where a pair has none), as summarize reads them.
PAIR_NUMBER_FIELDS = (
    "overlap",
    "rre_deg",
    "rte_m",
    "rmse_m",
    "superglue_error_deg",
    "imc_error_deg",
    "info_error_m2",
    "ir_mutual",
    "ir_gt",
)
MODALITIES = ("2d", "3d", "other")


def _number(v: Any) -> float:
    return math.nan if v is None or v == "" else float(v)


def pair_record(row: Mapping[str, Any], scene: str, modality: str) -> Dict[str, Any]:
    """The PairRecord dict of one scored pair: ``row`` holds ``ok`` (or ``status == "ok"``),
    ``has_pose`` (missing: an ok row's estimate is a pose, as on every 6-DoF sample),
    PAIR_NUMBER_FIELDS (missing: NaN), ``bestk_fraction_px``, and the curves ``mma_mutual_px`` and
    ``ir_mutual_tau1`` (missing or all NaN: none)."""
    if modality not in MODALITIES:
        raise Error(f"pair_record: modality '{modality}', expected one of {', '.join(MODALITIES)}")
    ok = bool(row["ok"]) if "ok" in row else row.get("status") == "ok"
    rec: Dict[str, Any] = {
        "scene": str(scene),
        "modality": modality,
        "ok": ok,
        "pose": ok and bool(row.get("has_pose", True)),
    }
    for k in PAIR_NUMBER_FIELDS:
        rec[k] = _number(row.get(k))
    rec["bestk_fraction_px"] = [float(v) for v in (row.get("bestk_fraction_px") or [])]
    for name in ("mma_mutual_px", "ir_mutual_tau1"):
        curve = row.get(name)
        curve = [] if curve is None else [float(v) for v in curve]
        rec[name] = [] if all(math.isnan(v) for v in curve) else curve  # all NaN: none
    return rec


def check_protocols(names: Sequence[str]) -> List[str]:
    """``names`` as given, each a known protocol and none twice (empty: all); else mdreg.Error naming them."""
    known = [p["name"] for p in protocols()]
    for i, n in enumerate(names):
        if n not in known:
            raise Error(f"--protocol: unknown metrics protocol '{n}' (expected one of: {', '.join(known)})")
        if n in names[:i]:
            raise Error(f"--protocol: '{n}' given twice")
    return list(names) or known


__all__ = [name for name in dir() if not name.startswith("_")]
