"""Fixtures of the simulator tests: rigs, boards, renders made once, reference estimators."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.boards import Chessboard
from stereodist.geometry.projection import undistort
from stereodist.rig import Camera, StereoRig
from stereodist.sim import ChessboardTarget, Effects, pose_facing, render_pair, seed_rig


@pytest.fixture(scope="session")
def rig() -> StereoRig:
    return seed_rig()


@pytest.fixture(scope="session")
def pinhole_rig() -> StereoRig:
    """A distortion-free rig (fx = fy = 350, principal point at the image centre)."""
    K = np.array([[350.0, 0, 319.5], [0, 350.0, 239.5], [0, 0, 1]])
    cam = Camera(K=K, dist=np.zeros(5), image_size=(640, 480))
    return StereoRig(left=cam, right=cam, R=np.eye(3), T=np.array([-60.0, 0, 0]))


@pytest.fixture(scope="session")
def board() -> Chessboard:
    return Chessboard(inner=(9, 6), square_mm=10.0)


def _pose_at_pixel(rig: StereoRig, px, depth_mm, **angles):
    n = undistort(np.array([px], float), rig.left.K, rig.left.dist)[0]
    return pose_facing(np.array([n[0], n[1], 1.0]) * depth_mm, anchor_obj=(50.0, 35.0), **angles)


@pytest.fixture(scope="session")
def pose_at_pixel():
    """pose_at_pixel(rig, (x, y), depth_mm, **angles): a board centred on a left pixel."""
    return _pose_at_pixel


@pytest.fixture(scope="session")
def board_renders(rig, board):
    """Perfect (Effects.none()) renders of the 9x6 board at 5 poses: centre, edges, tilts."""
    poses = [
        _pose_at_pixel(rig, (320, 240), 150, tilt_x_deg=25, roll_deg=10),
        _pose_at_pixel(rig, (200, 150), 170, tilt_y_deg=-30, roll_deg=-5),
        _pose_at_pixel(rig, (430, 320), 160, tilt_x_deg=-20, tilt_y_deg=20, roll_deg=20),
        _pose_at_pixel(rig, (470, 150), 190, tilt_x_deg=30, tilt_y_deg=-15, roll_deg=-25),
        _pose_at_pixel(rig, (320, 240), 120, roll_deg=3),
    ]
    target = ChessboardTarget(board)
    return [render_pair(rig, [(target, p)], effects=Effects.none()) for p in poses]


def _saddle_refine(gray, corners, *, sigma=1.5, radius=2.0, step=0.5, iters=30):
    """Unbiased reference corner refinement (the saddle point of the blurred image).

    An X-junction of two straight edges is point-symmetric about the corner, and a
    Gaussian blur keeps that symmetry. At each iteration the blurred image is
    resampled (cubic spline, exact float coordinates) on a grid centred on the
    current estimate, a quadratic is fitted and the estimate moves to its saddle
    point. At the true corner the samples are symmetric, the linear terms vanish and
    the step is zero, so the fixed point is the corner. cornerSubPix, by contrast,
    resamples a sharp image bilinearly and "locks" toward pixel boundaries by up to
    ~0.08 px (measured on exact analytic images, docs/simulator.md).
    """
    from scipy.ndimage import map_coordinates

    B = cv2.GaussianBlur(np.asarray(gray, np.float64), (0, 0), sigma)
    o = np.arange(-radius, radius + 1e-9, step)
    ox, oy = (a.ravel() for a in np.meshgrid(o, o))
    A = np.stack([np.ones_like(ox), ox, oy, ox * ox, ox * oy, oy * oy], axis=1)
    P = np.linalg.pinv(A)
    c = np.array(corners, np.float64).reshape(-1, 2).copy()
    for _ in range(iters):
        vals = map_coordinates(
            B, [c[:, 1, None] + oy[None], c[:, 0, None] + ox[None]], order=3, mode="nearest"
        )
        _, b, cc, d, e, f = (vals @ P.T).T
        det = 4 * d * f - e * e
        delta = np.stack([(-2 * f * b + e * cc) / det, (e * b - 2 * d * cc) / det], axis=1)
        delta = np.clip(delta, -0.5, 0.5)
        c += delta
        if np.abs(delta).max() < 1e-6:
            break
    return c


@pytest.fixture(scope="session")
def saddle_refine():
    return _saddle_refine


def _detect_chessboard(gray, inner, truth_px):
    """findChessboardCorners, ordered like the truth (OpenCV may start at either end)."""
    ok, c = cv2.findChessboardCorners(gray, inner)
    if not ok:
        return None
    c = c.reshape(-1, 2).astype(np.float64)
    if np.linalg.norm(c[0] - truth_px[0]) > np.linalg.norm(c[-1] - truth_px[0]):
        c = c[::-1].copy()
    return c


@pytest.fixture(scope="session")
def detect_chessboard():
    return _detect_chessboard
