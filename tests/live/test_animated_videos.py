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


def test_closing_speed_and_time_to_contact_against_the_truth(anim_videos, run_cli):
    """The scene's objects approach the mouth at a known constant speed (20 mm/s), so
    the true distance between the two discs shrinks at a constant rate (the frames'
    true distances give it by differences; the motion does not reverse within the
    clip) and the true time to contact is distance / rate."""
    root = anim_videos
    truth = _truth(root)
    msgs = run_cli(
        "--source",
        f"video:{root / 'left.avi'},{root / 'right.avi'}",
        "--calib",
        str(root / "rig.yaml"),
    )
    d = np.array([t["distance_mm"] for t in truth])
    rate = float(-(d[-1] - d[0]) / (len(d) - 1) * 30.0)  # fps 30
    assert np.allclose(-np.diff(d) * 30.0, rate, rtol=1e-3)  # constant: a straight approach
    known = [m for m in msgs if m["closing_speed_mm_s"] is not None]
    # after each (re)start the speed is known from the second pair: 3 + 2 + 2 + ... pairs
    assert len(known) >= 7
    for m in known:
        assert m["state"] != "INVALID"
        c, sc = m["closing_speed_mm_s"], m["closing_speed_sigma_mm_s"]
        # 3σ: the filter's σ under its white-acceleration model (1000 mm/s², a real
        # hand's); this motion has none, so the bound is loose, never tight
        assert abs(c - rate) <= 3 * sc, (m["frame"], c, sc, rate)
        if m["time_to_contact_s"] is not None:
            t_true = truth[m["frame"]]["distance_mm"] / rate
            assert abs(m["time_to_contact_s"] - t_true) <= 3 * m["time_to_contact_sigma_s"]
    # the speed is estimated, not a prior: after 3+ pairs of one run within 10 mm/s
    late = [m for m in known if m["frame"] in (3, 15, 16, 17)]
    assert late and all(abs(m["closing_speed_mm_s"] - rate) < 10.0 for m in late), late
    for m in msgs:
        if m["state"] == "INVALID":
            assert m["closing_speed_mm_s"] is None and m["time_to_contact_s"] is None
