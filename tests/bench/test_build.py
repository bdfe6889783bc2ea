"""The benchmark's scene list, on the real shared data (fails, does not skip, when it is missing)."""

import os

import pytest

from peers_lib import build

REPO = os.path.join(os.path.dirname(__file__), "..", "..")


def test_plan_covers_every_kinect_frame_and_the_grabber_pairs():
    data = build.data_dir(None, REPO)  # $MDREG_DATA or ../shared/data; raises when missing
    plan = dict(build.scene_plan(data))
    assert "milk" in plan
    grabber = sorted(os.listdir(os.path.join(data, "kinect", "grabber_sequences", "pcd")))
    mosd = [f for f in os.listdir(os.path.join(data, "mosd")) if f.endswith(".pcd")]
    assert len(plan) == 1 + len(grabber) + len(mosd) + (len(grabber) - 1)
    for i in range(1, len(grabber) + 1):
        args = plan[f"grabber-{i}"]
        assert "--synthesize-b" in args and build.GRABBER_INTRINSICS in args
    pair = plan["grabber-pair-1-2"]
    assert pair[pair.index("--a") + 1].endswith(grabber[0])
    assert pair[pair.index("--b") + 1].endswith(grabber[1])
    assert "--synthesize-b" not in pair
    for f in mosd:
        assert "--synthesize-b" in plan["mosd-" + f[:-4]]


def test_missing_data_is_an_error(tmp_path):
    with pytest.raises(build.BuildError, match="no Kinect data"):
        build.data_dir(str(tmp_path), REPO)
