"""mdreg.metrics, the bound metrics module (eval/include/mdreg/metrics.hpp): the protocols' reference
numbers through Python (tests/eval/protocols_test.cpp holds them all, with how they were made), and
strict input checks."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "eval" / "reference"))
import fixture  # noqa: E402  the conformance fixture, made the same way as in protocols_test.cpp

import mdreg.metrics as metrics  # noqa: E402


def test_protocols_are_listed_with_their_reference_and_columns():
    by = {p["name"]: p for p in metrics.protocols()}
    assert list(by) == ["mdreg", "auc", "imc", "3dmatch"] and metrics.version == 2
    assert "ddcf11f42e7e0732a0c4607648f9448ea8d73590" in by["auc"]["reference"]
    assert by["auc"]["parameters"]["thresholds_deg"] == [5.0, 10.0, 20.0]
    assert by["3dmatch"]["columns"][0] == "rr" and "maa_10deg" in by["imc"]["columns"]


def test_superglue_errors_and_auc_match_the_reference():
    pairs = fixture.pose_pairs()
    errors = [metrics.superglue_pose_error_deg(Te, Tg) if Te is not None else np.inf for _, Tg, Te in pairs]
    assert errors[0] == pytest.approx(10.298185975816656, abs=1e-9)
    assert metrics.pose_auc(errors, [5, 10, 20]) == pytest.approx(
        [0.21348121490952976, 0.4401387384313581, 0.6537529420184567], abs=1e-9
    )
    assert metrics.pose_auc([5.0, 10.0, 0.5, np.inf, 20.0, 7.25, 5.0], [5, 10, 20]) == pytest.approx(
        [0.1357142857142857, 0.3696428571428571, 0.5517857142857143], abs=1e-9
    )


def test_imc_and_3dmatch_match_the_reference():
    pairs = fixture.pose_pairs()
    records = []
    for i, (scene, Tg, Te) in enumerate(pairs):
        rec = {"scene": scene, "ok": Te is not None, "pose": Te is not None, "overlap": 0.05 if i % 5 == 2 else 0.5}
        if Te is not None:
            rec["imc_error_deg"] = metrics.imc_pose_error_deg(Te, Tg)
            info = metrics.information_matrix(fixture.correspondences(i))
            rec["info_error_m2"] = metrics.information_error_m2(Te, Tg, info)
        records.append(rec)
    imc = metrics.summarize("imc", records)
    assert imc["maa_5deg"] == pytest.approx(0.20363636363636364, abs=1e-9)
    assert imc["maa_10deg"] == pytest.approx(0.43954545454545463, abs=1e-9)
    assert metrics.summarize("3dmatch", records)["rr"] == pytest.approx(0.8396825396825397, abs=1e-9)
    # The boundary: exactly 0.2^2 registers (<=).
    off = np.eye(4)
    off[0, 3] = 0.2
    p = metrics.information_error_m2(off, np.eye(4), metrics.information_matrix(fixture.correspondences(98, 1)))
    assert p == 0.2**2
    assert metrics.summarize("3dmatch", [{"scene": "e", "ok": True, "pose": True, "info_error_m2": p}])["rr"] == 1.0


def test_bad_inputs_are_refused_naming_what_is_wrong():
    with pytest.raises(ValueError, match="unknown metrics protocol 'kitti'.*mdreg, auc, imc, 3dmatch"):
        metrics.summarize("kitti", [])
    with pytest.raises(ValueError, match=r"pairs\[0\]: unknown key 'rre'"):
        metrics.summarize("mdreg", [{"rre": 1.0}])
    with pytest.raises(ValueError, match=r"pairs\[0\]\['modality'\]"):
        metrics.summarize("mdreg", [{"modality": "4d"}])
    with pytest.raises(Exception, match="T_est"):
        metrics.imc_pose_error_deg(np.eye(3), np.eye(4))
    with pytest.raises(Exception, match="correspondences"):
        metrics.information_matrix(np.zeros((4, 2)))
