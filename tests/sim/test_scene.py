"""Scene objects: poses, ChArUco boards and ArUco markers rendered and detected."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.boards import CharucoBoard, aruco_dictionary
from stereodist.errors import InputError
from stereodist.sim import (
    CharucoTarget,
    DiscSheet,
    Effects,
    TexturedPlane,
    aruco_marker_plane,
    pose_facing,
    render_pair,
)


def test_pose_facing_places_the_anchor_and_tilts_as_documented():
    R, t = pose_facing((10.0, -5.0, 150.0), anchor_obj=(20.0, 30.0))
    np.testing.assert_allclose(R, np.eye(3))
    np.testing.assert_allclose(R @ [20.0, 30.0, 0.0] + t, [10.0, -5.0, 150.0])
    # positive tilt_x: the top edge (object -y) comes closer
    R, t = pose_facing((0.0, 0.0, 150.0), tilt_x_deg=30.0)
    assert (R @ [0.0, -10.0, 0.0] + t)[2] < 150.0
    # positive tilt_y: the right edge (object +x) comes closer
    R, t = pose_facing((0.0, 0.0, 150.0), tilt_y_deg=30.0)
    assert (R @ [10.0, 0.0, 0.0] + t)[2] < 150.0
    R, _ = pose_facing((0, 0, 1), tilt_x_deg=12, tilt_y_deg=-20, roll_deg=33)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.degrees(np.arccos(R[2, 2])) == pytest.approx(np.hypot(12, 20), abs=1.0)


@pytest.fixture(scope="module")
def charuco_board():
    return CharucoBoard(squares=(10, 7), square_mm=10.0, marker_mm=7.0)


@pytest.fixture(scope="module")
def charuco_renders(rig, charuco_board, pose_at_pixel):
    target = CharucoTarget(charuco_board)
    poses = {
        "centre": pose_at_pixel(rig, (320, 240), 150, tilt_x_deg=20),
        "cut": pose_at_pixel(rig, (70, 110), 130, tilt_y_deg=-20, roll_deg=10),
    }
    return {k: render_pair(rig, [(target, p)], effects=Effects.none()) for k, p in poses.items()}


def test_charuco_corners_detected_match_truth(charuco_board, charuco_renders, saddle_refine):
    # CharucoDetector's own refinement window reaches the markers, which sit only
    # 1.5 mm from each corner, so near the distorted edges its corners are off by up
    # to ~0.5-0.75 px: we only require max <= 1.0 px of them. Re-refined with a 5x5
    # cornerSubPix window they agree to RMS <= 0.12, max <= 0.25 px (cornerSubPix's
    # pixel locking, up to ~0.08 px per axis on a sharp image; measured 0.094 / 0.17).
    # The saddle estimator (conftest) on the board in the middle of the image shows
    # the truth itself is good to RMS <= 0.03, max <= 0.08 px (measured 0.021 /
    # 0.072; the markers 3.5 px from each corner reach its blurred window, which a
    # plain chessboard does not); a misregistered board would show there. The
    # renders are noise-free, so these figures are deterministic.
    det = cv2.aruco.CharucoDetector(charuco_board.cv_board())
    n_found = 0
    for name, pair in charuco_renders.items():
        t = pair.truth["board"]
        for img, px, vis in (
            (pair.left, t.px_left, t.in_left),
            (pair.right, t.px_right, t.in_right),
        ):
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            corners, ids, _, _ = det.detectBoard(gray)
            if ids is None:
                continue
            ids = ids.ravel()
            corners = corners.reshape(-1, 2)
            assert vis[ids].all()  # only visible corners are detected
            assert np.linalg.norm(corners - px[ids], axis=1).max() <= 1.0
            c5 = cv2.cornerSubPix(
                gray, corners.astype(np.float32), (2, 2), (-1, -1), (3, 100, 1e-5)
            )
            e = np.linalg.norm(c5 - px[ids], axis=1)
            assert np.sqrt((e**2).mean()) <= 0.12 and e.max() <= 0.25
            n_found += len(ids)
            if name == "centre":
                s = np.linalg.norm(saddle_refine(gray, corners) - px[ids], axis=1)
                assert np.sqrt((s**2).mean()) <= 0.03 and s.max() <= 0.08
    assert n_found > 100


def test_charuco_partly_out_of_view_has_partial_visibility(charuco_renders):
    t = charuco_renders["cut"].truth["board"]
    assert 0 < t.in_left.sum() < 54  # cut by the image border: a ChArUco use case
    assert t.ids.tolist() == list(range(54))


def test_aruco_marker_plane_is_detected_at_its_truth(rig, pose_at_pixel):
    # The live scene's cup marker. ArUco corners (contour + subpixel refinement)
    # are good to ~0.1-0.3 px; tolerance 0.5 px, and the id must be right.
    marker = aruco_marker_plane(7, size_mm=20.0, name="cup")
    pose = pose_at_pixel(rig, (300, 260), 140, tilt_y_deg=25)
    pose = (pose[0], pose[0] @ np.array([50.0 - 15.0, 35.0 - 15.0, 0.0]) + pose[1])  # centre it
    pair = render_pair(rig, [(marker, pose)], effects=Effects())
    t = pair.truth["cup"]
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(aruco_dictionary("4x4_50"), params)
    for img, px in ((pair.left, t.px_left), (pair.right, t.px_right)):
        corners, ids, _ = det.detectMarkers(img)
        assert ids is not None and ids.ravel().tolist() == [7]
        c = np.asarray(corners[0]).reshape(4, 2)
        assert np.abs(c - px[:4]).max() < 0.5
        np.testing.assert_allclose(px[4], px[:4].mean(axis=0), atol=1.5)  # centre ~ mean


def test_scene_object_validation():
    with pytest.raises(InputError, match="centres_mm"):
        DiscSheet(np.zeros((0, 2)))
    with pytest.raises(InputError, match="uint8"):
        TexturedPlane(np.zeros((4, 4)), size_mm=(10.0, 10.0))
    with pytest.raises(InputError, match="size_mm"):
        TexturedPlane(np.zeros((4, 4), np.uint8), size_mm=(0.0, 10.0))


def test_disc_pair_scenes_keep_both_discs_in_view(rig):
    from stereodist.sim.discs import disc_pair_scenes

    scenes, info = disc_pair_scenes(rig, n=12, seed=3)
    assert {i["tilt_deg"] for i in info} == {0.0, 30.0}
    for scene, inf in zip(scenes, info, strict=True):
        sheet, pose = scene[0]
        X = np.c_[sheet.centres_mm, np.zeros(2)] @ pose[0].T + pose[1]
        assert np.linalg.norm(X[0] - X[1]) == pytest.approx(inf["distance_mm"])
        assert 80 <= inf["depth_mm"] <= 200 * 1.1**8
