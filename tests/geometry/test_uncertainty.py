"""Uncertainty propagation: linear σ against Monte Carlo through the real triangulation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.geometry.triangulation import triangulate
from stereodist.geometry.uncertainty import (
    calibration_covariance,
    distance_sigma,
    point_covariances,
)
from stereodist.rig import Camera, StereoRig


@pytest.fixture(scope="module")
def rig() -> StereoRig:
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
def two_points(rig):
    X = np.array([[-20.0, 10.0, 110.0], [45.0, -5.0, 125.0]])
    return X, rig.left.project(X), rig.right.project(X @ rig.R.T + rig.T)


def _dist(rig, qL, qR) -> np.ndarray:
    X = triangulate(rig, qL.reshape(-1, 2), qR.reshape(-1, 2)).points_L.reshape(-1, 2, 3)
    return np.linalg.norm(X[:, 0] - X[:, 1], axis=1)


def test_pixel_sigma_matches_monte_carlo(rig, two_points) -> None:
    _, qL, qR = two_points
    sL, sR = np.array([0.02, 0.05]), np.array([0.03, 0.02])
    s = distance_sigma(rig, qL, qR, sL, sR)
    assert s.calibration_mm == 0.0 and s.total_mm == s.pixel_mm
    rng = np.random.default_rng(0)
    n = 4000
    nL = qL + rng.normal(size=(n, 2, 2)) * sL[None, :, None]
    nR = qR + rng.normal(size=(n, 2, 2)) * sR[None, :, None]
    mc = _dist(rig, nL, nR).std()
    # MC std of 4000 samples has a relative standard error of 1/sqrt(2n) ≈ 1.1 %
    assert s.pixel_mm == pytest.approx(mc, rel=0.05)


def test_point_covariance_matches_monte_carlo(rig, two_points) -> None:
    _, qL, qR = two_points
    C = point_covariances(rig, qL, qR, 0.05, 0.05)
    assert C.shape == (2, 3, 3)
    rng = np.random.default_rng(1)
    n = 4000
    X = triangulate(
        rig,
        np.repeat(qL[:1], n, 0) + rng.normal(0, 0.05, (n, 2)),
        np.repeat(qR[:1], n, 0) + rng.normal(0, 0.05, (n, 2)),
    ).points_L
    mc = np.cov(X.T)
    # depth dominates: compare the diagonal (5 %: MC error ~2 % per variance)
    np.testing.assert_allclose(np.diag(C[0]), np.diag(mc), rtol=0.08)


def test_calibration_sigma_matches_monte_carlo(rig, two_points) -> None:
    """σ from a diagonal rig.sigma vs the spread of distances triangulated with rigs
    whose parameters are drawn from that σ (same pixels)."""
    _, qL, qR = two_points
    sig = {
        "fx_left": 0.4,
        "fx_right": 0.4,
        "cx_left": 0.3,
        "k1_left": 0.002,
        "tx_mm": 0.05,
        "rz": 4e-4,
    }
    r = rig.replace(sigma=sig)
    s = distance_sigma(r, qL, qR, 0.0, 0.0)
    assert s.pixel_mm == 0.0 and s.calibration_mm > 0
    rng = np.random.default_rng(2)
    d = []
    for _ in range(800):
        KL, KR, dl = rig.left.K.copy(), rig.right.K.copy(), rig.left.dist.copy()
        KL[0, 0] += rng.normal(0, 0.4)
        KR[0, 0] += rng.normal(0, 0.4)
        KL[0, 2] += rng.normal(0, 0.3)
        dl[0] += rng.normal(0, 0.002)
        T = rig.T + np.array([rng.normal(0, 0.05), 0, 0])
        om = cv2.Rodrigues(rig.R)[0].ravel() + np.array([0, 0, rng.normal(0, 4e-4)])
        rr = StereoRig(
            left=Camera(K=KL, dist=dl, image_size=(640, 480)),
            right=Camera(K=KR, dist=rig.right.dist, image_size=(640, 480)),
            R=cv2.Rodrigues(om)[0],
            T=T,
        )
        d.append(_dist(rr, qL[None], qR[None])[0])
    # 800 samples: relative standard error of the std ≈ 2.5 %; linearisation adds ~1 %
    assert s.calibration_mm == pytest.approx(np.std(d), rel=0.1)


def test_covariance_from_meta_and_baseline_only(rig, two_points) -> None:
    _, qL, qR = two_points
    assert calibration_covariance(rig) is None
    names = ["tx_mm", "ty_mm"]
    C = np.array([[0.01, 0.0], [0.0, 0.04]])
    r = rig.replace(meta={"covariance": {"names": names, "matrix": C.tolist()}})
    n, M = calibration_covariance(r)
    assert n == names and np.allclose(M, C)
    r2 = rig.replace(meta={"covariance": C.tolist(), "covariance_names": names})  # calib's
    n2, M2 = calibration_covariance(r2)
    assert n2 == names and np.allclose(M2, C)
    # a baseline σ alone scales the distance: σ_d ≈ d σ_B / B
    rb = rig.replace(sigma={"baseline_mm": 0.05})
    s = distance_sigma(rb, qL, qR, 0.0, 0.0)
    d = _dist(rig, qL[None], qR[None])[0]
    assert s.calibration_mm == pytest.approx(d * 0.05 / rig.baseline_mm, rel=0.05)


def test_bad_shapes(rig, two_points) -> None:
    _, qL, qR = two_points
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        distance_sigma(rig, qL[:1], qR[:1], 0.1, 0.1)
    with pytest.raises(ValueError, match="sigma_left"):
        distance_sigma(rig, qL, qR, [0.1, 0.1, 0.1], 0.1)
