"""Issue 5 "Done when" on the animated scene's videos (SOURCES' ``write_videos``):
three faults in one clip, red circles and the cup-to-mouth distance, against the truth."""

from __future__ import annotations

import json

import numpy as np

from tests.live.conftest import ANIM_FRAMES


def _truth(root):
    return json.loads((root / "truth.json").read_text())["frames"]


def _states(msgs):
    return "".join(m["state"][0] for m in msgs)


def test_three_faults_in_one_clip_red_circles(anim_videos, run_cli):
    root = anim_videos
    msgs = run_cli(
        "--source",
        f"video:{root / 'left.avi'},{root / 'right.avi'}",
        "--calib",
        str(root / "rig.yaml"),
    )
    by = {m["frame"]: m for m in msgs}
    assert sorted(by) == list(range(ANIM_FRAMES))
    # frozen left on 4-5, occluded disc 10-11, right video ends after 17; each INVALID on
    # its first pair with its reason, then 2 DEGRADED "recovering" pairs, then VALID
    assert _states(msgs) == "VVVVIIDDVVIIDDVVVVIIII", [(m["frame"], m["reasons"]) for m in msgs]
    assert by[4]["reasons"][0].startswith("frozen:left")
    assert by[10]["reasons"][0].startswith("one-view:red-circle-2")
    assert by[18]["reasons"][0].startswith("stopped:right")
    truth = _truth(root)
    errs = [
        abs(m["distance_mm"] - truth[m["frame"]]["distance_mm"])
        for m in msgs
        if m["state"] == "VALID"
    ]
    assert max(errs) < 0.3, errs  # the bound for every VALID reading


def test_cup_to_mouth_on_the_same_clip(anim_videos, run_cli):
    root = anim_videos
    truth = _truth(root)
    x, y = truth[0]["targets"]["mouth"]["left_px"]
    msgs = run_cli(
        "--source",
        f"video:{root / 'left.avi'},{root / 'right.avi'}",
        "--calib",
        str(root / "rig.yaml"),
        "--targets",
        f"marker:7,point:{x:.3f},{y:.3f}",
    )
    by = {m["frame"]: m for m in msgs}
    assert by[4]["state"] == "INVALID" and by[4]["reasons"][0].startswith("frozen:left")
    assert by[18]["state"] == "INVALID"
    valid = [m for m in msgs if m["state"] == "VALID"]
    assert len(valid) >= 10
    errs = np.array(
        [abs(m["distance_mm"] - truth[m["frame"]]["distances_mm"]["marker:7|mouth"]) for m in valid]
    )
    assert errs.max() < 1.0, errs  # the bound for any VALID reading
