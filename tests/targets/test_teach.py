"""teach_point: robust centre, outliers, motion refusal, σ of the mean under slow tremor."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.sim import seed_rig
from stereodist.targets.teach import TeachRefused, calibration_point_covariance, teach_point

P0 = np.array([4.0, 45.0, 135.0])
ZERO = np.zeros((1, 3, 3))


def _ar1(n: int, rho: float, sigma: float, rng) -> np.ndarray:
    """(n, 3) stationary AR(1) noise of marginal σ ``sigma``."""
    e = rng.normal(0, sigma * np.sqrt(1 - rho**2), (n, 3))
    x = np.empty((n, 3))
    x[0] = rng.normal(0, sigma, 3)
    for i in range(1, n):
        x[i] = rho * x[i - 1] + e[i]
    return x


def test_sigma_of_the_mean_covers_correlated_tremor():
    """Over 400 trials of slow tremor (lag-1 correlation 0.8, σ 0.2 mm, 60 pairs), the
    error of the mean is within 2σ on ≥ 90 % of the axes (a Gaussian: 95 %; the n_eff
    correction is first order, so allow 5 points). Without the correction only ~55 %
    would be (σ too small by sqrt((1+ρ)/(1-ρ)) = 3)."""
    rng = np.random.default_rng(7)
    inside = []
    for _ in range(400):
        X = P0 + _ar1(60, 0.8, 0.2, rng)
        r = teach_point(X, np.repeat(ZERO, 60, axis=0))
        inside.append(np.abs(r.xyz_mm - P0) <= 2 * np.sqrt(np.diag(r.cov_mm)))
    share = float(np.mean(inside))
    assert share >= 0.90, share


def test_pixel_part_is_not_averaged_away():
    rng = np.random.default_rng(1)
    X = P0 + rng.normal(0, 0.01, (50, 3))
    C = np.tile(np.diag([0.03, 0.03, 0.1]) ** 2, (50, 1, 1))
    r = teach_point(X, C)
    # the pixel covariance itself (not /50) dominates the tiny scatter
    assert np.sqrt(r.cov_mm[2, 2]) == pytest.approx(0.1, rel=0.05)
    assert r.sigma_parts_mm["pixel"] == pytest.approx(0.1, rel=1e-6)
    cal = np.eye(3) * 0.2**2
    r2 = teach_point(X, C, calibration_cov_mm=cal)
    assert np.allclose(r2.cov_mm - r.cov_mm, cal)


def test_glitches_are_dropped_and_too_many_refuse():
    rng = np.random.default_rng(2)
    X = P0 + rng.normal(0, 0.1, (40, 3))
    X[[5, 17, 30]] += [0.0, 0.0, 12.0]  # three mis-detections 12 mm off
    r = teach_point(X, np.repeat(ZERO, 40, axis=0))
    assert r.pairs_rejected == 3 and r.pairs_used == 37
    assert np.linalg.norm(r.xyz_mm - P0) < 0.1  # 0.1/sqrt(37) σ: far inside
    X[::3] += [0.0, 0.0, 12.0]  # a third of them: refused
    with pytest.raises(TeachRefused, match="from the median"):
        teach_point(X, np.repeat(ZERO, 40, axis=0))


def test_motion_is_refused_with_a_reason():
    rng = np.random.default_rng(3)
    n = 45
    slow = P0 + np.linspace(0, 1, n)[:, None] * [0.0, 0.0, 1.6] + rng.normal(0, 0.05, (n, 3))
    with pytest.raises(TeachRefused, match=r"drifted 1\.\d+ mm"):
        teach_point(slow, np.repeat(ZERO, n, axis=0))
    shaky = P0 + rng.normal(0, 1.0, (n, 3))
    with pytest.raises(TeachRefused, match="the target moved"):
        teach_point(shaky, np.repeat(ZERO, n, axis=0))
    with pytest.raises(TeachRefused, match="on 5 pair"):
        teach_point(P0 + np.zeros((5, 3)), np.repeat(ZERO, 5, axis=0))


def test_calibration_part_follows_the_rig_sigma():
    """A baseline σ of 0.1 mm on a 60 mm baseline moves a point at 135 mm depth by
    ~0.1 * 135 / 60 = 0.225 mm in depth (depth ∝ baseline), hardly at all sideways."""
    rig = seed_rig()
    assert calibration_point_covariance(rig, [321.0, 350.0], [180.0, 350.0]) is None
    from dataclasses import replace

    rig_s = replace(rig, sigma={"baseline_mm": 0.1})
    X = np.array([0.0, 0.0, 135.0])
    qL = rig.left.project(X[None])[0]
    qR = rig.right.project((rig.R @ X + rig.T)[None])[0]
    C = calibration_point_covariance(rig_s, qL, qR)
    assert np.sqrt(C[2, 2]) == pytest.approx(0.1 * 135 / np.linalg.norm(rig.T), rel=0.05)
    assert C[0, 0] < 0.02**2
