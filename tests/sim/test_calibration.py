"""Calibration sets: pose diversity and coverage, parallel rendering, dataset files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereodist.boards import CharucoBoard
from stereodist.geometry.projection import project
from stereodist.rig import StereoRig
from stereodist.sim import Effects, calibration_poses, render_calibration_set
from stereodist.sim.dataset import read_truth


@pytest.fixture(scope="module")
def poses(rig, board):
    return calibration_poses(rig, board, n=40, seed=0)


def _corners_px(rig, board, pose):
    XL = board.object_points() @ pose[0].T + pose[1]
    return project(XL, rig.left.K, rig.left.dist), project(
        XL @ rig.R.T + rig.T, rig.right.K, rig.right.dist
    )


def test_poses_keep_the_whole_board_in_both_views(rig, board, poses):
    assert len(poses) == 40
    for pose in poses:
        for q in _corners_px(rig, board, pose):
            assert np.isfinite(q).all()
            assert q.min() > 0 and q[:, 0].max() < 639 and q[:, 1].max() < 479


def test_poses_are_diverse_and_cover_the_distorted_edges(rig, board, poses):
    depth = np.array([p[1][2] + p[0][2] @ [50.0, 35.0, 0.0] for p in poses])
    assert depth.min() < 115 and depth.max() > 200  # spans 10-22 cm
    tilt = np.degrees(np.arccos(np.array([p[0][2, 2] for p in poses])))
    assert tilt.max() > 35 and tilt.min() < 15 and np.median(tilt) > 15
    left = np.concatenate([_corners_px(rig, board, p)[0] for p in poses])
    right = np.concatenate([_corners_px(rig, board, p)[1] for p in poses])
    # Corners reach the borders (within 45 px) and the image corners (within 150 px)
    # where distortion is strongest. A full board in both views cannot reach the
    # left image's leftmost ~95 px (the disparity at 22 cm), nor the right
    # image's rightmost, so those are checked in the other camera.
    assert left[:, 0].max() > 600 and left[:, 0].min() < 130
    assert right[:, 0].min() < 45 and right[:, 0].max() > 510
    for q in (left, right):
        assert q[:, 1].min() < 45 and q[:, 1].max() > 435
    for q, xs in ((left, (640,)), (right, (0,))):
        for cx in xs:
            for cy in (0, 480):
                assert np.hypot(q[:, 0] - cx, q[:, 1] - cy).min() < 150
    assert calibration_poses(rig, board, n=40, seed=0)[7][1].tolist() == poses[7][1].tolist()
    assert calibration_poses(rig, board, n=40, seed=1)[7][1].tolist() != poses[7][1].tolist()


def test_partial_view_poses_cut_boards(rig):
    cb = CharucoBoard(squares=(10, 7), square_mm=10.0, marker_mm=7.0)
    poses = calibration_poses(rig, cb, n=20, seed=2, full_view=False)
    seen = []
    for p in poses:
        XL = cb.object_points() @ p[0].T + p[1]
        q = project(XL, rig.left.K, rig.left.dist)
        inside = (q[:, 0] >= 0) & (q[:, 0] < 640) & (q[:, 1] >= 0) & (q[:, 1] < 480)
        seen.append(inside.mean())
    seen = np.array(seen)
    assert (seen < 1).sum() >= 3 and seen.min() >= 0.35


def test_parallel_render_equals_serial_and_boards_are_found(rig, board):
    fx = Effects()
    a = render_calibration_set(rig, board, n=3, seed=4, effects=fx, workers=2)
    b = render_calibration_set(rig, board, n=3, seed=4, effects=fx, workers=1)
    for pa, pb in zip(a.pairs, b.pairs, strict=True):
        assert np.array_equal(pa.left, pb.left) and np.array_equal(pa.right, pb.right)
    assert not np.array_equal(a.pairs[0].left, a.pairs[1].left)
    for pair in a.pairs:  # noisy, blurred, vignetted: still a detectable board
        for img in (pair.left, pair.right):
            ok, _ = cv2.findChessboardCorners(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), board.inner)
            assert ok


def test_write_produces_loadable_dataset(rig, board, tmp_path):
    cs = render_calibration_set(rig, board, n=2, seed=0, workers=1)
    lefts, rights = cs.write(tmp_path / "set")
    assert [p.name for p in lefts] == ["left_00.png", "left_01.png"]
    assert [p.name for p in rights] == ["right_00.png", "right_01.png"]
    assert np.array_equal(cv2.imread(str(lefts[1])), cs.pairs[1].left)
    doc = json.loads((tmp_path / "set" / "truth.json").read_text())
    assert doc["units"] == "mm" and doc["board"]["inner"] == [9, 6]
    obj = doc["pairs"][1]["objects"]["board"]
    np.testing.assert_allclose(obj["px_left"], cs.pairs[1].truth["board"].px_left)
    np.testing.assert_allclose(obj["pose"]["t_mm"], cs.poses[1][1])
    _, truths = read_truth(tmp_path / "set")
    back = truths[1]["board"]
    np.testing.assert_array_equal(back.px_right, cs.pairs[1].truth["board"].px_right)
    np.testing.assert_array_equal(back.in_left, cs.pairs[1].truth["board"].in_left)
    loaded = StereoRig.load(tmp_path / "set" / "rig_truth.yaml")
    np.testing.assert_allclose(loaded.T, rig.T, atol=1e-9)
    np.testing.assert_allclose(loaded.left.dist, rig.left.dist, atol=1e-12)


def test_read_truth_rejects_foreign_files(tmp_path):
    from stereodist.errors import InputError

    with pytest.raises(InputError, match="cannot read"):
        read_truth(tmp_path)
    (tmp_path / "truth.json").write_text('{"schema": "other/1"}')
    with pytest.raises(InputError, match="schema"):
        read_truth(tmp_path)
    (tmp_path / "truth.json").write_text("{")
    with pytest.raises(InputError, match="not valid JSON"):
        read_truth(tmp_path)
