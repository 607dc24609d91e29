"""The simulated rigs: physically plausible lens, misalignment, variants."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.geometry.projection import project, undistort
from stereodist.sim import seed_rig
from stereodist.sim.rigs import corner_radius, radial_derivative, radial_monotonic_margin


@pytest.mark.parametrize("variant", [None, *range(12)])
def test_radial_map_is_monotonic_beyond_the_sensor_corners(variant):
    # d r_d / d r > 0 from the centre to 1.1x the corner's undistorted radius: the
    # polynomial never folds, so it describes a possible lens over the whole sensor.
    rig = seed_rig(variant=variant)
    for cam in (rig.left, rig.right):
        rd, ru = corner_radius(cam)
        r = np.linspace(0, 1.1 * ru, 5000)
        assert radial_derivative(cam.dist, r).min() > 0.2
        assert radial_monotonic_margin(cam) > 0.2
        assert 1.0 < rd < ru  # barrel: the corner is pulled in


def test_seed_lens_is_strong_barrel_like_a_2_1mm_lens():
    rig = seed_rig()
    for cam in (rig.left, rig.right):
        assert 345 < cam.fx < 355 and abs(cam.fx - cam.fy) < 2
        k1, k2, p1, p2, _ = cam.dist
        assert -0.4 <= k1 <= -0.3 and k2 > 0 and abs(p1) < 1e-3 and abs(p2) < 1e-3
        _, ru = corner_radius(cam)
        fov_diag_deg = 2 * np.degrees(np.arctan(ru))
        assert 110 < fov_diag_deg < 130  # a 2.1 mm lens on a 1/4" sensor: ~120 deg
        # corners of the sensor: the exact inverse round-trips
        q = np.array([[-0.5, -0.5], [639.5, 479.5], [639.5, -0.5]])
        n = undistort(q, cam.K, cam.dist)
        np.testing.assert_allclose(project(np.c_[n, np.ones(3)], cam.K, cam.dist), q, atol=1e-6)
    assert not np.array_equal(rig.left.K, rig.right.K)


def test_misalignment_is_sub_degree_and_offset_about_a_millimetre():
    for variant in (None, 0, 1, 2, 3):
        rig = seed_rig(variant=variant)
        angle = np.degrees(np.linalg.norm(cv2.Rodrigues(rig.R)[0]))
        assert 0.05 < angle < 1.0
        T = rig.T
        assert T[0] < 0
        assert 0.1 < np.hypot(T[1], T[2]) < 2.5


def test_baseline_default_override_and_variants():
    assert seed_rig().baseline_mm == pytest.approx(60.0)
    assert seed_rig(baseline_mm=55.0).baseline_mm == pytest.approx(55.0)
    bases = [seed_rig(variant=k).baseline_mm for k in range(8)]
    assert all(55.0 <= b <= 60.0 for b in bases) and len(set(bases)) == 8
    fx = [seed_rig(variant=k).left.fx for k in range(8)]
    assert all(340 <= f <= 360 for f in fx)
    a, b = seed_rig(variant=3), seed_rig(variant=3)
    assert np.array_equal(a.left.K, b.left.K) and np.array_equal(a.T, b.T)
    assert not np.array_equal(seed_rig(variant=4).left.dist, a.left.dist)


def test_bad_arguments():
    with pytest.raises(InputError, match="variant"):
        seed_rig(variant=-1)
    with pytest.raises(InputError, match="baseline"):
        seed_rig(baseline_mm=0.0)
