"""The compiled point-circle distance and its gradient
(:mod:`stereodist.geometry.primitives_kernels`) against the numpy code of
:mod:`stereodist.geometry.primitives` (the reference: the same numbers bit for bit, so
the pipeline's messages do not change) and against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.geometry.primitives import (
    _PERTURB,
    _STEPS,
    Circle3D,
    Point3D,
    _point_circle_gradient,
    point_circle_distance,
    primitive_distance,
)
from stereodist.geometry.primitives_kernels import (
    point_circle_distance_k,
    point_circle_gradient_k,
)


def _cases(rng: np.random.Generator, k: int):
    """Random points and circles like the drinking scene's (mouth 5-200 mm from a
    25-50 mm rim, any tilt), and the points on or within a µm of the axis."""
    for i in range(k):
        n = rng.normal(size=3)
        n *= rng.uniform(0.5, 2.0) / np.linalg.norm(n)  # (not unit: both normalise)
        c = rng.normal(size=3) * 50 + [0, 0, 150]
        r = float(rng.uniform(25, 50))
        if i % 10 == 0:  # on the axis, or within 1e-4 mm of it
            p = c + n * rng.uniform(-80, 80) + (0 if i % 20 == 0 else rng.normal(size=3) * 1e-4)
        else:
            p = c + rng.normal(size=3) * 80
        yield p, c, n, r


def test_distance_and_gradient_are_the_numpy_code_bit_for_bit():
    rng = np.random.default_rng(7)
    for p, c, n, r in _cases(rng, 3000):
        d_ref, q_ref = point_circle_distance(p, c, n, r)
        d, q = point_circle_distance_k(p, c, n, r)
        assert d == d_ref
        np.testing.assert_array_equal(q, q_ref)
        circle = Circle3D(centre=c, normal=n, radius=r, cov=np.eye(7))
        gp_ref, gc_ref = _point_circle_gradient(p, circle)
        d2, gp, gc = point_circle_gradient_k(p, c, n, r, _PERTURB, _STEPS)
        assert d2 == d_ref
        np.testing.assert_array_equal(gp, gp_ref)
        np.testing.assert_array_equal(gc, gc_ref)


def test_distance_and_gradient_closed_forms():
    """A point at height h above the plane, at in-plane distance ρ from the centre of
    a circle of radius r: distance sqrt(h² + (ρ - r)²), its gradient over the point
    the unit vector from the nearest rim point, over the radius -(ρ - r) / d; on the
    axis sqrt(h² + r²)."""
    c, n, r = np.array([1.0, -2.0, 150.0]), np.array([0.0, 0.0, 1.0]), 38.0
    for rho, h in ((50.0, 10.0), (20.0, -5.0), (38.0, 30.0), (80.0, 0.5)):
        p = c + np.array([rho, 0.0, h])
        d, q = point_circle_distance_k(p, c, n, r)
        want = np.hypot(h, rho - r)
        assert d == pytest.approx(want, abs=1e-12)
        np.testing.assert_allclose(q, c + np.array([r, 0.0, 0.0]), atol=1e-12)
        d2, gp, gc = point_circle_gradient_k(p, c, n, r, _PERTURB, _STEPS)
        assert d2 == d
        np.testing.assert_allclose(gp, [(rho - r) / want, 0.0, h / want], atol=1e-6)
        assert gc[6] == pytest.approx(-(rho - r) / want, abs=1e-6)
        np.testing.assert_allclose(gc[:3], -gp, atol=1e-6)  # moving the circle = moving p back
    d, _q = point_circle_distance_k(c + np.array([0, 0, 25.0]), c, n, r)
    assert d == pytest.approx(np.hypot(25.0, r), abs=1e-12)


def test_primitive_distance_sigma_matches_a_monte_carlo():
    """σ of the point-circle distance (the kernel's gradient, first order) against the
    spread of the distance over 20000 draws of the point and the circle."""
    rng = np.random.default_rng(1)
    c, n, r = np.array([5.0, 10.0, 160.0]), np.array([0.0, -0.6, -0.8]), 38.0
    p = np.array([30.0, -50.0, 158.0])
    Cp = np.diag([0.04, 0.09, 0.25])
    A = rng.normal(size=(7, 7)) * 0.05
    Cc = A @ A.T + np.diag([0.01, 0.01, 0.04, 1e-5, 1e-5, 1e-5, 0.01])
    Cc[3:6, :] = Cc[:, 3:6] = 0.0
    Cc[3:6, 3:6] = np.diag([1e-5, 1e-5, 1e-5])
    d, s = primitive_distance(Point3D(p, Cp), Circle3D(centre=c, normal=n, radius=r, cov=Cc))
    P = rng.multivariate_normal(p, Cp, 20000)
    X = rng.multivariate_normal(np.concatenate([c, n, [r]]), Cc, 20000)
    ds = [point_circle_distance(pi, x[:3], x[3:6], x[6])[0] for pi, x in zip(P, X, strict=True)]
    assert d == pytest.approx(point_circle_distance(p, c, n, r)[0], abs=0)
    # (20000 draws: the sample σ within ~1 %; first order within a few % here)
    assert s == pytest.approx(float(np.std(ds)), rel=0.05)
