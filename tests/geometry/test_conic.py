"""Pure conic geometry: ellipse fit and conic round trips; circles seen in perspective,
against exactly projected 3D circles (pinhole and a distorted stereo rig)."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.geometry.conic import (
    centre_image,
    circle_centre_on_cone,
    conic_matrix,
    disc_conic,
    disc_normals,
    ellipse_conic,
    fit_ellipse,
    true_centre_pixels,
)


def _circle_points(centre, normal, radius, n=60):
    n_ = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.array([1.0, 0, 0]) if abs(n_[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(n_, a)
    u /= np.linalg.norm(u)
    v = np.cross(n_, u)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return centre + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


class TestFitEllipse:
    def test_recovers_random_ellipses(self):
        rng = np.random.default_rng(0)
        for _ in range(20):
            cx, cy = rng.uniform(-200, 600, 2)
            a, b = sorted(rng.uniform(2, 80, 2), reverse=True)
            ang = rng.uniform(0, np.pi)
            t = rng.uniform(0, 2 * np.pi, 30)
            c, s = np.cos(ang), np.sin(ang)
            pts = np.stack(
                [
                    cx + a * np.cos(t) * c - b * np.sin(t) * s,
                    cy + a * np.cos(t) * s + b * np.sin(t) * c,
                ],
                1,
            )
            M = conic_matrix(fit_ellipse(pts))
            E = ellipse_conic(cx, cy, a, b, ang)
            M = M / np.linalg.norm(M) * np.sign(M[2, 2] * E[2, 2])
            # exact points: the fit is exact up to rounding (normalised coordinates)
            np.testing.assert_allclose(M, E, atol=1e-8)

    def test_degenerate_input_gives_nan(self):
        assert np.isnan(fit_ellipse(np.zeros((4, 2)))).all()
        assert np.isnan(fit_ellipse(np.stack([np.arange(10.0), 2 * np.arange(10.0)], 1))).all()


class TestCircleInPerspective:
    CENTRE = np.array([12.0, -8.0, 140.0])
    NORMAL = _unit([0.3, -0.5, -0.8])  # towards the camera (n_z < 0)
    RADIUS = 40.0

    def _cone(self):
        X = _circle_points(self.CENTRE, self.NORMAL, self.RADIUS)
        uv = X[:, :2] / X[:, 2:]
        return conic_matrix(fit_ellipse(uv))

    def test_one_of_the_two_normals_is_the_plane(self):
        cand = disc_normals(self._cone())
        assert cand.shape == (2, 3) and (cand[:, 2] < 0).all()
        assert np.min(np.linalg.norm(cand - self.NORMAL, axis=1)) < 1e-7

    def test_centre_image_is_the_true_centre_not_the_ellipse_centre(self):
        C = self._cone()
        u = centre_image(C, self.NORMAL)
        np.testing.assert_allclose(u, self.CENTRE[:2] / self.CENTRE[2], atol=1e-10)
        ell_centre = -np.linalg.solve(C[:2, :2], C[:2, 2])
        assert np.linalg.norm(ell_centre - u) > 1e-3  # ~0.35 px at f = 350

    def test_centre_on_cone_from_the_radius(self):
        c = circle_centre_on_cone(self._cone(), self.NORMAL, self.RADIUS)
        np.testing.assert_allclose(c, self.CENTRE, atol=1e-6)


def test_true_centre_pixels_through_a_distorted_rig():
    from stereodist.sim import seed_rig

    rig = seed_rig(variant=1)  # strong barrel distortion
    centre, normal = np.array([20.0, 10.0, 130.0]), _unit([0.2, -0.4, -0.9])
    X = _circle_points(centre, normal, 4.0, n=80)
    qL = rig.left.project(X)
    qR = rig.right.project(X @ rig.R.T + rig.T)
    out = true_centre_pixels(rig, qL, qR)
    assert out is not None
    pL, pR, n = out
    # exact outlines: exact centre pixels and normal, up to the undistortion's 1e-7 px
    np.testing.assert_allclose(pL, rig.left.project(centre[None])[0], atol=1e-5)
    np.testing.assert_allclose(pR, rig.right.project((rig.R @ centre + rig.T)[None])[0], atol=1e-5)
    assert np.linalg.norm(n - normal) < 1e-5
    assert (
        disc_conic(qL[:4], rig.left).shape == (3, 3)
        and np.isnan(disc_conic(qL[:4], rig.left)).all()
    )


@pytest.mark.parametrize("radius", [4.0, 40.0])
def test_centre_on_cone_scales_with_the_radius(radius):
    C = TestCircleInPerspective()._cone()
    c = circle_centre_on_cone(C, TestCircleInPerspective.NORMAL, radius)
    np.testing.assert_allclose(c, TestCircleInPerspective.CENTRE * radius / 40.0, atol=1e-6)
