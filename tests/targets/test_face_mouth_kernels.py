"""face_mouth_kernels.ncc_rows against OpenCV's matchTemplate and a numpy parabola,
and face_depth's surface fit and slant-compensated matching against exact disparities."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.targets.face_depth import fit_quadratic
from stereodist.targets.face_mouth_kernels import ncc_rows


def _reference(src: np.ndarray, dst: np.ndarray):
    """The readable reference: OpenCV's TM_CCOEFF_NORMED per patch, the peak, a
    parabola through it (NaN at the strip's ends), the patch's std."""
    off, peak, std = [], [], []
    for p, s in zip(src, dst, strict=True):
        r = cv2.matchTemplate(s, p, cv2.TM_CCOEFF_NORMED)[0].astype(np.float64)
        c = int(np.argmax(r))
        peak.append(r[c])
        std.append(float(p.std()))
        if 0 < c < len(r) - 1:
            den = r[c - 1] - 2 * r[c] + r[c + 1]
            off.append(c + (0.5 * (r[c - 1] - r[c + 1]) / den if den < 0 else 0.0))
        else:
            off.append(np.nan)
    return np.array(off), np.array(peak), np.array(std)


@pytest.mark.parametrize("P, S", [(11, 40), (17, 70), (25, 60)])
def test_ncc_rows_agrees_with_opencv(P, S):
    rng = np.random.default_rng(P)
    K = 12
    src = cv2.GaussianBlur(rng.uniform(0, 255, (K * P, P)).astype(np.float32), (0, 0), 1.0)
    src = src.reshape(K, P, P).copy()
    dst = rng.uniform(0, 255, (K, P, S)).astype(np.float32)
    for k in range(K):  # the patch, shifted by a known fraction, somewhere in the strip
        at = int(rng.integers(1, S - P - 1))
        dst[k, :, at : at + P] = src[k] + rng.normal(0, 3.0, (P, P))
    off, peak, std = ncc_rows(src, dst)
    r_off, r_peak, r_std = _reference(src, dst)
    # OpenCV computes in float32 (its sums differ from ours in the 5th-6th digit)
    np.testing.assert_allclose(peak, r_peak, atol=2e-5)
    np.testing.assert_allclose(off, r_off, atol=2e-3)
    np.testing.assert_allclose(std, r_std, rtol=1e-5)


def test_ncc_rows_flat_patch_and_ends():
    src = np.zeros((2, 5, 5), np.float32)
    src[1] = np.arange(25, dtype=np.float32).reshape(5, 5)
    dst = np.zeros((2, 5, 9), np.float32)
    dst[1, :, :5] = src[1]  # the best match at the strip's first offset: no parabola
    dst[1, :, 5:] = np.random.default_rng(0).uniform(0, 25, (5, 4))
    off, peak, std = ncc_rows(src, dst)
    assert peak[0] == -1.0 and np.isnan(off[0]) and std[0] == 0.0  # flat: no match
    assert peak[1] == pytest.approx(1.0) and np.isnan(off[1])


def test_quadratic_fit_is_exact_and_robust():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(100, 500, 40), rng.uniform(80, 400, 40)

    def d(x, y):
        return 120 - 0.08 * x + 0.05 * y + 2e-5 * x * x - 1e-5 * x * y + 3e-5 * y * y

    z = d(x, y)
    z[:8] += rng.uniform(10, 30, 8)  # an occluder's points, far off the surface
    fit = fit_quadratic(x, y, z)
    assert not fit.inlier[:8].any() and fit.inlier[8:].all()
    xq, yq = rng.uniform(150, 450, 10), rng.uniform(100, 380, 10)
    np.testing.assert_allclose(fit.predict(xq, yq), d(xq, yq), atol=1e-6)
    # few points: a plane (the quadratic terms would extrapolate wildly)
    few = fit_quadratic(x[8:16], y[8:16], 5 + 0.1 * x[8:16] - 0.2 * y[8:16])
    np.testing.assert_allclose(few.coef[3:], 0.0, atol=1e-12)
    np.testing.assert_allclose(few.predict(xq, yq), 5 + 0.1 * xq - 0.2 * yq, atol=1e-9)


def test_map_windows_equal_the_maps_remapped_at_integer_pixels():
    """map_windows_k against its readable reference, the two cv2.remap(INTER_NEAREST)
    of the maps at integer pixels (border -1e6) that RectMaps.blocks ran before:
    windows inside, across the edges and wholly outside."""
    from stereodist.targets.face_mouth_kernels import map_windows_k

    rng = np.random.default_rng(7)
    mx = rng.uniform(-50, 700, (90, 120)).astype(np.float32)
    my = rng.uniform(-50, 500, (90, 120)).astype(np.float32)
    i = np.concatenate([rng.integers(-10, 85, 40), [-20, 95]]).astype(np.int64)
    j = np.concatenate([rng.integers(-10, 115, 40), [130, -30]]).astype(np.int64)
    K = len(i)
    for h, w in ((7, 7), (13, 51)):
        bx = np.empty((K * h, w), np.float32)
        by = np.empty((K * h, w), np.float32)
        map_windows_k(mx, my, i, j, h, w, bx, by)
        qx = (j[:, None, None] + np.arange(w, dtype=np.float32)[None, None, :]).astype(np.float32)
        qy = (i[:, None, None] + np.arange(h, dtype=np.float32)[None, :, None]).astype(np.float32)
        qx = np.broadcast_to(qx, (K, h, w)).reshape(K * h, w)
        qy = np.broadcast_to(qy, (K, h, w)).reshape(K * h, w)
        kw = {"borderMode": cv2.BORDER_CONSTANT, "borderValue": -1e6}
        assert np.array_equal(bx, cv2.remap(mx, qx, qy, cv2.INTER_NEAREST, **kw))
        assert np.array_equal(by, cv2.remap(my, qx, qy, cv2.INTER_NEAREST, **kw))
        assert (bx == -1e6).any() and (bx != -1e6).any()
