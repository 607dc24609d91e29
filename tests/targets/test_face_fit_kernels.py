"""face_fit_kernels.fit_quadratic_k (which face_depth.fit_quadratic calls) against
its readable numpy reference, :func:`reference_fit_quadratic` below (face_depth's
numpy code before the kernel): the same coefficients, inliers and rms to rounding on random
surfaces with outliers, on planes (fewer than 12 points), with a fixed inlier
tolerance, and on degenerate sets (all points on a line, all weights cut)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from stereodist.targets.face_depth import Quadratic, fit_quadratic
from stereodist.targets.face_fit_kernels import fit_quadratic_k


def reference_fit_quadratic(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    d: NDArray[np.float64],
    *,
    floor_px: float = 0.25,
    passes: int = 2,
    min_quadratic: int = 12,
    inlier_px: float | None = None,
) -> Quadratic:
    """:func:`stereodist.targets.face_depth.fit_quadratic` in numpy (readable)."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    d = np.asarray(d, np.float64)
    ox, oy = float(x.mean()), float(y.mean())
    s = max(float(np.hypot(x - ox, y - oy).max()), 1.0)
    u, v = (x - ox) / s, (y - oy) / s
    A = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], -1)
    wgt = np.ones(len(d))
    coef = np.zeros(6)
    scale = floor_px
    k = 6 if len(d) >= min_quadratic else 3
    Ak = A[:, :k]
    for _ in range(passes + 1):
        # weighted normal equations (6 x 6; a tiny ridge keeps a degenerate set solvable)
        M = Ak.T @ (Ak * wgt[:, None]) + 1e-9 * np.eye(k)
        try:
            coef[:k] = np.linalg.solve(M, Ak.T @ (wgt * d))
        except np.linalg.LinAlgError:
            break
        r = d - Ak @ coef[:k]
        scale = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), floor_px)
        t = r / (4.685 * scale)
        wgt = np.where(np.abs(t) < 1, (1 - t * t) ** 2, 0.0)
        if wgt.sum() < 4:
            break
    r = d - A @ coef
    inl = np.abs(r) <= (3 * scale if inlier_px is None else inlier_px)
    rms = float(np.sqrt(np.mean(r[inl] ** 2))) if inl.any() else math.inf
    return Quadratic(coef, (ox, oy), s, rms, inl)


def _both(x, y, d, *, floor_px=0.25, inlier_px=None, passes=2):
    ref = reference_fit_quadratic(x, y, d, floor_px=floor_px, inlier_px=inlier_px, passes=passes)
    got = Quadratic(
        *fit_quadratic_k(x, y, d, floor_px, passes, 12, -1.0 if inlier_px is None else inlier_px)
    )
    return ref, got


def _agree(ref: Quadratic, got: Quadratic) -> None:
    # the 6 x 6 solve and the sums run in another order than LAPACK's and numpy's:
    # equal to rounding (the coefficients are O(1-100) px)
    np.testing.assert_allclose(got.coef, ref.coef, rtol=1e-9, atol=1e-9)
    assert got.origin == pytest.approx(ref.origin, abs=1e-12)
    assert got.scale == pytest.approx(ref.scale, abs=1e-12)
    np.testing.assert_array_equal(got.inlier, ref.inlier)
    assert got.rms_px == pytest.approx(ref.rms_px, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("n", [6, 8, 11, 12, 20, 37])
def test_fit_agrees_with_numpy_on_noisy_surfaces_with_outliers(n):
    rng = np.random.default_rng(n)
    for trial in range(40):
        x = rng.uniform(200, 420, n)
        y = rng.uniform(150, 330, n)
        c = rng.normal(0, [1, 0.1, 0.1, 1e-3, 1e-3, 1e-3])
        d = 60 + c[1] * x + c[2] * y + c[3] * (x - 300) ** 2 + c[4] * (x - 300) * (y - 240)
        d += c[5] * (y - 240) ** 2 + rng.normal(0, 0.3, n)
        out = rng.random(n) < 0.2  # an occluder's points, a few px in front
        d[out] += rng.uniform(2, 15, out.sum())
        inlier_px = None if trial % 2 else 1.2
        _agree(*_both(x, y, d, floor_px=0.4, inlier_px=inlier_px))


def test_fit_recovers_an_exact_quadratic():
    x, y = np.meshgrid(np.arange(0.0, 100, 10), np.arange(0.0, 100, 10))
    x, y = x.ravel(), y.ravel()
    d = 50 + 0.1 * x - 0.05 * y + 1e-3 * x * y - 2e-4 * y * y
    ref, got = _both(x, y, d)
    _agree(ref, got)
    np.testing.assert_allclose(got.predict(x, y), d, atol=1e-9)
    assert got.inlier.all() and got.rms_px < 1e-6  # (the 1e-9 ridge)


def test_fit_degenerate_sets_agree():
    # points on one line: the ridge keeps the normal equations solvable
    x = np.linspace(0, 50, 15)
    ref, got = _both(x, 2 * x + 1, 30 + 0.2 * x)
    np.testing.assert_allclose(got.predict(x, 2 * x + 1), ref.predict(x, 2 * x + 1), atol=1e-6)
    np.testing.assert_array_equal(got.inlier, ref.inlier)
    # one point far off, five on a plane: a plane fit (fewer than 12 points)
    x = np.array([0.0, 10, 20, 0, 10, 20])
    y = np.array([0.0, 0, 0, 10, 10, 10])
    d = 40 + 0.1 * x
    d[5] += 30
    _agree(*_both(x, y, d))
    # identical points, constant disparity
    _agree(*_both(np.full(9, 5.0), np.full(9, 7.0), np.full(9, 33.0)))


def test_the_public_fit_is_the_kernel():
    rng = np.random.default_rng(7)
    x, y = rng.uniform(200, 420, 30), rng.uniform(150, 330, 30)
    d = 60 + 0.1 * x - 0.05 * y + rng.normal(0, 0.3, 30)
    pub = fit_quadratic(x, y, d, floor_px=0.4, inlier_px=1.2)
    got = Quadratic(*fit_quadratic_k(x, y, d, 0.4, 2, 12, 1.2))
    np.testing.assert_array_equal(pub.coef, got.coef)
    np.testing.assert_array_equal(pub.inlier, got.inlier)
    assert pub.rms_px == got.rms_px
    _agree(reference_fit_quadratic(x, y, d, floor_px=0.4, inlier_px=1.2), pub)
