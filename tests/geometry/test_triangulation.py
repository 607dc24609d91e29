"""Triangulation: Q path vs sparse path vs a slow ray-midpoint reference, against exact truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.geometry.triangulation import (
    points_from_disparity,
    rectification_of,
    rectify_points,
    triangulate,
    triangulate_midpoint,
)
from stereodist.rig import Camera, Rectification, StereoRig


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    """A seed-like rig made by hand: f≈350, strong barrel (monotonic out to a normalised
    radius of 2.4, beyond the sensor's corners), sub-degree misalignment."""
    KL = np.array([[351.0, 0, 322.0], [0, 350.2, 236.5], [0, 0, 1]])
    KR = np.array([[347.5, 0, 317.0], [0, 347.9, 243.0], [0, 0, 1]])
    left = Camera(
        K=KL, dist=np.array([-0.26, 0.055, 0.0008, -0.0004, -0.003]), image_size=(640, 480)
    )
    right = Camera(
        K=KR, dist=np.array([-0.25, 0.05, -0.0006, 0.0005, -0.0025]), image_size=(640, 480)
    )
    R = cv2.Rodrigues(np.array([0.006, -0.009, 0.004]))[0]
    return StereoRig(left=left, right=right, R=R, T=np.array([-56.0, 0.6, -0.9]))


@pytest.fixture(scope="module")
def scene(rig: StereoRig):
    """Random 3D points 60–250 mm away that both cameras see, with exact raw pixels."""
    rng = np.random.default_rng(1)
    X = rng.uniform([-60, -45, 60], [60, 45, 250], size=(400, 3))
    qL = rig.left.project(X)
    qR = rig.right.project(X @ rig.R.T + rig.T)
    w, h = rig.image_size
    inside = np.all((qL > 0) & (qL < [w - 1, h - 1]) & (qR > 0) & (qR < [w - 1, h - 1]), axis=1)
    return X[inside], qL[inside], qR[inside]


def test_sparse_path_recovers_truth(rig, scene) -> None:
    X, qL, qR = scene
    assert len(X) > 150
    res = triangulate(rig, qL, qR)
    assert res.valid.all()
    # exact projections in, exact points out: the only error is the iterative
    # undistortion (~1e-9 px) -> far below 1e-6 mm at these depths
    np.testing.assert_allclose(res.points_L, X, atol=1e-6)
    assert np.asarray(res).shape == X.shape  # the (N, 3) view of notes/api.md
    np.testing.assert_allclose(res.vertical_px, 0.0, atol=1e-7)
    assert (res.disparity_px > 0).all()


def test_q_path_on_remapped_coordinates_agrees_with_sparse_path(rig, scene) -> None:
    """The seed's path: rectified pixels (here: exact, from the 3D truth through R1 and
    P1/P2), disparity, Q. Must agree with the sparse path to numerical precision."""
    X, qL, qR = scene
    rect = rectification_of(rig)
    # rectified pixels directly from the 3D truth (projection by P1/P2 of R1 X / R2 X_R)
    XL_rect = X @ rect.R1.T
    pl = XL_rect @ rect.P1[:, :3].T + rect.P1[:, 3]
    pl = pl[:, :2] / pl[:, 2:]
    pr = XL_rect @ rect.P2[:, :3].T + rect.P2[:, 3]  # P2 acts on the rectified frame L'
    pr = pr[:, :2] / pr[:, 2:]
    # rectify_points maps raw pixels to the same rectified pixels
    np.testing.assert_allclose(rectify_points(qL, rig.left, rect.R1, rect.P1), pl, atol=1e-7)
    np.testing.assert_allclose(rectify_points(qR, rig.right, rect.R2, rect.P2), pr, atol=1e-7)
    X_q = points_from_disparity(rect.Q, pl, pl[:, 0] - pr[:, 0]) @ rect.R1
    X_sparse = triangulate(rig, qL, qR).points_L
    np.testing.assert_allclose(X_q, X_sparse, atol=1e-8)


def test_rectify_points_matches_opencv_remap_maps(rig) -> None:
    """OpenCV's own rectification maps (used to remap whole images) send the rectified
    pixel that rectify_points computes back to the raw pixel it came from. Tolerance
    0.01 px: bilinear interpolation of the smooth map between grid nodes."""
    rect = rectification_of(rig)
    w, h = rig.image_size
    m1, m2 = cv2.initUndistortRectifyMap(
        rig.left.K, rig.left.dist, rect.R1, rect.P1, (w, h), cv2.CV_32FC1
    )
    q = np.array([[120.3, 95.7], [320.0, 240.0], [530.6, 410.2], [60.2, 300.9]])
    r = rectify_points(q, rig.left, rect.R1, rect.P1)
    back = np.column_stack(
        [
            cv2.remap(m, r[:, :1].astype(np.float32), r[:, 1:].astype(np.float32), cv2.INTER_LINEAR)
            for m in (m1, m2)
        ]
    ).reshape(-1, 2)
    np.testing.assert_allclose(back, q, atol=0.01)


def test_slow_reference_agrees(rig, scene) -> None:
    X, qL, qR = scene
    np.testing.assert_allclose(triangulate_midpoint(rig, qL, qR), X, atol=1e-6)
    # with noisy pixels the two estimators differ only a little (both consistent):
    # 0.1 px noise at <= 250 mm moves points by < ~1 mm, the two agree far better
    rng = np.random.default_rng(2)
    nL = qL + rng.normal(0, 0.1, qL.shape)
    nR = qR + rng.normal(0, 0.1, qR.shape)
    a = triangulate(rig, nL, nR).points_L
    b = triangulate_midpoint(rig, nL, nR)
    assert np.abs(a - b).max() < 0.3
    assert np.abs(a - X).max() < 3.0


def test_attached_rectification_with_crop_and_scale_gives_same_points(rig, scene) -> None:
    X, qL, qR = scene
    r0 = rectification_of(rig)
    # a different (scaled, shifted) output image: P and Q change, 3D must not
    S = np.diag([0.5, 0.5, 1.0])
    S[0, 2], S[1, 2] = -20.0, 7.0
    P1, P2 = S @ r0.P1, S @ r0.P2
    # build Q consistent with P1/P2 by hand (cv2's own Q for a scaled image)
    f, cx, cy = P1[0, 0], P1[0, 2], P1[1, 2]
    Tx = P2[0, 3] / P2[0, 0]
    Q = np.array([[1, 0, 0, -cx], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, -1 / Tx, 0]])
    r1 = Rectification(R1=r0.R1, R2=r0.R2, P1=P1, P2=P2, Q=Q, image_size=(320, 240), scale=0.5)
    res = triangulate(rig.with_rectification(r1), qL, qR)
    np.testing.assert_allclose(res.points_L, X, atol=1e-6)
    np.testing.assert_allclose(res.disparity_px, 0.5 * triangulate(rig, qL, qR).disparity_px)


def test_degenerate_disparity_is_nan_and_flagged(rig, scene) -> None:
    _, qL, qR = scene
    # swap left/right of the first point: negative disparity; zero disparity by hand
    rect = rectification_of(rig)
    xy = np.array([[300.0, 200.0], [300.0, 200.0], [300.0, 200.0], [300.0, 200.0]])
    d = np.array([10.0, 0.0, -5.0, np.nan])
    P = points_from_disparity(rect.Q, xy, d)
    assert np.isfinite(P[0]).all()
    assert np.isnan(P[1:]).all()
    res = triangulate(rig, np.vstack([qL[:3], qR[:1]]), np.vstack([qR[:3], qL[:1]]))
    assert res.valid.tolist() == [True, True, True, False]
    assert np.isnan(res.points_L[3]).all()
    assert res.disparity_px[3] < 0


def test_shapes_and_empty_input(rig) -> None:
    res = triangulate(rig, np.zeros((0, 2)), np.zeros((0, 2)))
    assert res.points_L.shape == (0, 3) and res.valid.shape == (0,)
    with pytest.raises(ValueError, match=r"px_left: expected shape \(N, 2\)"):
        triangulate(rig, np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="differ in shape"):
        triangulate(rig, np.zeros((3, 2)), np.zeros((2, 2)))


@pytest.mark.parametrize("variant", [None, 1, 4, 7])
def test_fast_undistort_criteria_converged(variant) -> None:
    """The hot path's 40 iterations agree with projection's 200 to < 1e-7 px over the
    whole sensor of seed-like rigs (the strongest barrel the simulator makes)."""
    from stereodist.geometry.projection import UNDISTORT_CRITERIA
    from stereodist.geometry.triangulation import FAST_UNDISTORT_CRITERIA
    from stereodist.sim import seed_rig

    cam = seed_rig(variant=variant).left
    yy, xx = np.mgrid[0:480:8, 0:640:8]
    q = np.c_[xx.ravel(), yy.ravel()].astype(np.float64).reshape(-1, 1, 2)
    a = cv2.undistortPoints(q, cam.K, cam.dist, criteria=UNDISTORT_CRITERIA)
    b = cv2.undistortPoints(q, cam.K, cam.dist, criteria=FAST_UNDISTORT_CRITERIA)
    assert np.abs(a - b).max() * cam.fx < 1e-7


def test_vertical_mismatch_reveals_a_flexed_rig(rig, scene) -> None:
    """If the right camera tilts by 0.2° about the baseline after calibration, the
    matched points no longer share a rectified row: |y_l' - y_r'| ≈ f · 0.0035 rad
    ≈ 1.2 px, while it is ~0 for the rig as calibrated (the live safety check)."""
    X, qL, _ = scene
    flex = cv2.Rodrigues(np.array([np.radians(0.2), 0.0, 0.0]))[0]
    flexed = rig.replace(R=flex @ rig.R)
    qR_flexed = flexed.right.project(X @ flexed.R.T + flexed.T)
    v = triangulate(rig, qL, qR_flexed).vertical_px
    assert 0.9 < np.median(np.abs(v)) < 1.6


def test_simulator_truth_round_trip() -> None:
    """The simulator's exact projections of its true disc centres triangulate back to
    its true 3D points (both paths; tolerance 1e-6 mm: undistortion converges to
    ~1e-9 px, and the simulator projects with the same OpenCV model)."""
    from stereodist.sim import DiscSheet, Effects, pose_facing, render_pair, seed_rig

    rig = seed_rig(variant=2)
    sheet = DiscSheet(np.array([[0.0, 0.0], [40.0, 0.0], [0.0, 30.0], [40.0, 30.0]]))
    pose = pose_facing([20.0, -5.0, 110.0], tilt_x_deg=20, tilt_y_deg=-25, anchor_obj=(20, 15))
    t = render_pair(rig, [(sheet, pose)], effects=Effects.none()).truth["discs"]
    assert t.in_left.all() and t.in_right.all()
    res = triangulate(rig, t.px_left, t.px_right)
    np.testing.assert_allclose(res.points_L, t.points_L, atol=1e-6)
    np.testing.assert_allclose(
        triangulate_midpoint(rig, t.px_left, t.px_right), t.points_L, atol=1e-6
    )
    rect = rectification_of(rig)
    X_q = points_from_disparity(rect.Q, res.left_rect, res.disparity_px) @ rect.R1
    np.testing.assert_allclose(X_q, t.points_L, atol=1e-6)
