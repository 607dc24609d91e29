"""View parameters (ROS camera_calibration's X, Y, size, skew) and the coverage summary.

Corners come from exact projections of board poses through a seed-like rig (the
simulator's pose generator and camera model, no rendering needed): the "good" capture
is the simulator's own diverse calibration poses, the degenerate ones are built so
that one thing is missing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereodist.boards import CharucoBoard, Chessboard
from stereodist.calib.quality import (
    PairQuality,
    coverage_grid,
    coverage_summary,
    outer_corners,
    view_quality,
)
from stereodist.sim import calibration_poses, pose_facing, seed_rig

BOARD = Chessboard(inner=(9, 6), square_mm=10.0)


def _pair(rig, pose, board=BOARD, sharpness=0.4, name="") -> PairQuality | None:
    R, t = pose
    X = board.object_points() @ np.asarray(R).T + np.asarray(t)
    qL = rig.left.project(X)
    qR = rig.right.project(X @ rig.R.T + rig.T)
    w, h = rig.image_size
    inside = [np.all(np.isfinite(q)) and np.all((q > 0) & (q < [w - 1, h - 1])) for q in (qL, qR)]
    if not all(inside):
        return None
    ids = np.arange(board.n_corners)
    return PairQuality(
        view_quality(qL, ids, board, (w, h), sharpness=sharpness),
        view_quality(qR, ids, board, (w, h), sharpness=sharpness),
        name=name,
    )


@pytest.fixture(scope="module")
def rig():
    return seed_rig()


def test_x_y_size_skew_follow_ros_definitions() -> None:
    # an axis-aligned 240 x 150 px grid centred at (320, 225) in a 640x480 image
    i, j = np.meshgrid(np.arange(9), np.arange(6))
    c = np.stack([200 + 30.0 * i.ravel(), 150 + 30.0 * j.ravel()], axis=1)
    q = view_quality(c, np.arange(54), BOARD, (640, 480))
    border = math.sqrt(240 * 150)
    assert q.x == pytest.approx((320 - border / 2) / (640 - border), abs=1e-12)
    assert q.y == pytest.approx((225 - border / 2) / (480 - border), abs=1e-12)
    assert q.size == pytest.approx(math.sqrt(240 * 150 / (640 * 480)), abs=1e-12)
    assert q.skew == pytest.approx(0.0, abs=1e-12)
    # shear the grid: the angle at the top-right corner becomes 90 deg - 10 deg
    sh = math.tan(math.radians(10))
    c2 = c.copy()
    c2[:, 0] += sh * (c[:, 1] - 150)
    q2 = view_quality(c2, np.arange(54), BOARD, (640, 480))
    assert q2.skew == pytest.approx(2 * math.radians(10), abs=1e-9)
    assert q2.size == pytest.approx(q.size, abs=1e-12)  # shear keeps the area


def test_partial_charuco_outline_is_extrapolated(rig) -> None:
    board = CharucoBoard(squares=(10, 7), square_mm=10, marker_mm=7)
    R, t = pose_facing([5.0, 3.0, 150.0], tilt_x_deg=20, tilt_y_deg=-15, anchor_obj=(50, 35))
    X = board.object_points() @ R.T + t
    K = rig.left.K
    q = (X / X[:, 2:]) @ K.T  # pinhole: the plane-to-image map is an exact homography
    q = q[:, :2]
    keep = np.arange(board.n_corners)[q[:, 0] < 330]  # the right part is "out of view"
    full = outer_corners(q, np.arange(board.n_corners), board)
    part = outer_corners(q[keep], keep, board)
    np.testing.assert_allclose(part, full, atol=1e-6)
    v = view_quality(q[keep], keep, board, (640, 480))
    assert not v.complete and v.n_corners == keep.size


def test_good_capture_has_nothing_missing(rig) -> None:
    poses = calibration_poses(rig, BOARD, n=40, seed=3)
    pairs = [p for p in (_pair(rig, pose) for pose in poses) if p is not None]
    assert len(pairs) >= 35
    s = coverage_summary(pairs)
    assert s["pairs"] == len(pairs) and s["complete_pairs"] == len(pairs)
    text = " ".join(s["missing"])
    for phrase in ("tilt", "closer", "farther", "more views", "vary the distance", "blurred"):
        assert phrase not in text, s["missing"]
    # a whole board at the far-left of the left image is outside the right camera's
    # view: that edge is a note about stereo, not something the user failed to do
    assert not any("left edge of the left image" in m for m in s["missing"])
    assert s["progress"]["x"] > 0.8 and s["progress"]["skew"] == 1.0


def test_frontal_centred_capture_asks_for_tilt_edges_and_distance(rig) -> None:
    pairs = [
        _pair(rig, pose_facing([dx, dy, 150.0], anchor_obj=(50, 35)))
        for dx in (-5, 0, 5)
        for dy in (-5, 0, 5)
    ]
    s = coverage_summary([p for p in pairs if p is not None] * 2)
    text = " ".join(s["missing"])
    assert "tilt the board more" in text
    assert "cover the top edge of the left image" in text
    assert "cover the bottom edge of the right image" in text
    assert "vary the distance" in text
    assert not s["ok"]


def test_far_only_and_near_only(rig) -> None:
    far = [_pair(rig, pose_facing([x, y, 400.0], tilt_y_deg=t, anchor_obj=(50, 35)))
           for x in (-120, 0, 100) for y in (-90, 0, 90) for t in (-40, 0, 40)]  # fmt: skip
    s = coverage_summary([p for p in far if p is not None])
    assert any(m.startswith("closer views") for m in s["missing"]), s["missing"]
    near = [_pair(rig, pose_facing([x, 0.0, 85.0], tilt_y_deg=t, anchor_obj=(50, 35)))
            for x in (20, 30, 40) for t in (-30, 0, 30)]  # fmt: skip
    s = coverage_summary([p for p in near if p is not None] * 2)
    assert any(m.startswith("farther views") for m in s["missing"]), s["missing"]


def test_blur_count_and_few_views(rig) -> None:
    poses = calibration_poses(rig, BOARD, n=10, seed=1)
    pairs = [_pair(rig, p, sharpness=0.1 if k < 3 else 0.4) for k, p in enumerate(poses)]
    pairs = [p for p in pairs if p is not None]
    s = coverage_summary(pairs)
    assert s["blurred_pairs"] == sum(p.sharpness < 0.15 for p in pairs) > 0
    assert any("more views" in m for m in s["missing"])
    assert coverage_summary([])["missing"][0].startswith("no board views")


def test_coverage_grid_counts_views_per_cell(rig) -> None:
    p = _pair(rig, pose_facing([0.0, 0.0, 200.0], anchor_obj=(50, 35)))
    g = coverage_grid([p.left, p.left, p.right], shape=(8, 6))
    assert g.shape == (6, 8) and g.max() == 1.0
    # the board at 20 cm covers the centre cells, never the corners
    assert g[2:4, 3:5].min() > 0 and g[0, 0] == 0 and g[-1, -1] == 0


def test_summary_from_detection_objects(rig) -> None:
    from stereodist.calib.detect import Detection

    p = _pair(rig, pose_facing([0.0, 0.0, 150.0], anchor_obj=(50, 35)))
    dets = [
        Detection(corners=v.corners, ids=np.arange(54), image_size=(640, 480), complete=True,
                  sharpness=0.5)
        for v in (p.left, p.right)
    ]  # fmt: skip
    s = coverage_summary([tuple(dets)], board=BOARD)
    assert s["pairs"] == 1
    assert s["ranges"]["x"][0] == pytest.approx(min(p.left.x, p.right.x))
