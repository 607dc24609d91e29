"""``calibration_sigma``: the calibration part of σ for any function of triangulated
points (a distance to a fixed taught point), against ``distance_sigma`` and Monte Carlo."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.geometry.triangulation import triangulate_midpoint
from stereodist.geometry.uncertainty import calibration_sigma, distance_sigma
from stereodist.rig import Camera, StereoRig

SIG = {"fx_left": 0.4, "fx_right": 0.4, "cx_left": 0.3, "tx_mm": 0.05, "rz": 4e-4}


@pytest.fixture(scope="module")
def rig() -> StereoRig:
    K = np.array([[350.0, 0, 320.0], [0, 350.0, 240.0], [0, 0, 1]])
    cam = Camera(K=K, dist=np.array([-0.2, 0.04, 0.0, 0.0, 0.0]), image_size=(640, 480))
    R = cv2.Rodrigues(np.array([0.004, -0.006, 0.002]))[0]
    return StereoRig(left=cam, right=cam, R=R, T=np.array([-58.0, 0.3, -0.5]), sigma=SIG)


def _px(rig, X):
    return rig.left.project(X), rig.right.project(X @ rig.R.T + rig.T)


def test_two_points_agree_with_distance_sigma(rig):
    X = np.array([[-20.0, 10.0, 110.0], [45.0, -5.0, 125.0]])
    qL, qR = _px(rig, X)
    s = calibration_sigma(rig, qL, qR, lambda Y: float(np.linalg.norm(Y[0] - Y[1])))
    assert s == pytest.approx(distance_sigma(rig, qL, qR, 0.0, 0.0).calibration_mm, rel=1e-9)
    assert calibration_sigma(rig.replace(sigma=None), qL, qR, lambda Y: 0.0) == 0.0


def test_distance_to_a_fixed_point_matches_monte_carlo(rig):
    X = np.array([[10.0, 20.0, 140.0]])
    fixed = np.array([0.0, -60.0, 100.0])
    qL, qR = _px(rig, X)
    s = calibration_sigma(rig, qL, qR, lambda Y: float(np.linalg.norm(Y[0] - fixed)))
    rng = np.random.default_rng(4)
    d = []
    for _ in range(600):
        KL, KR = rig.left.K.copy(), rig.right.K.copy()
        KL[0, 0] += rng.normal(0, 0.4)
        KR[0, 0] += rng.normal(0, 0.4)
        KL[0, 2] += rng.normal(0, 0.3)
        om = cv2.Rodrigues(rig.R)[0].ravel() + np.array([0, 0, rng.normal(0, 4e-4)])
        rr = StereoRig(
            left=Camera(K=KL, dist=rig.left.dist, image_size=(640, 480)),
            right=Camera(K=KR, dist=rig.right.dist, image_size=(640, 480)),
            R=cv2.Rodrigues(om)[0],
            T=rig.T + np.array([rng.normal(0, 0.05), 0, 0]),
        )
        d.append(np.linalg.norm(triangulate_midpoint(rr, qL, qR)[0] - fixed))
    # 600 samples: relative standard error of the std ≈ 3 %; linearisation ~1 %
    assert s > 0 and s == pytest.approx(np.std(d), rel=0.1)
