"""The compiled red-circle kernels against plain numpy references written here.

The references are the numpy implementation the kernels replaced (targets/circles.py
and geometry/conic.py before the kernels), copied: radial profiles, 50 % crossings,
outlier-rejecting direct ellipse fit, re-centring passes; undistortion, conic fit,
normals, pole, projection. Each runs with two back ends:

- ``exact``: bilinear sampling and the ellipse fit in float64 numpy (``np.linalg.eig``);
  the kernels must agree with it to rounding (1e-9 px: the same arithmetic in another
  order);
- ``opencv``: what the numpy code called (``cv2.remap`` on float32 maps and profiles,
  ``cv2.fitEllipseDirect`` on float32 points with float32 results); agreement to
  ~1e-5 px (float32 rounding of 20-60 px coordinates: 2-4e-6 px, amplified by the
  fit), so the algorithm, its decisions and edge points are the same.

Accuracy against the simulator's truth is tested in test_circles.py and test_conic.py.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from stereodist.geometry import conic
from stereodist.geometry.lens_kernels import lens_vector, project_normalised_k, undistort_exact_k
from stereodist.geometry.triangulation import FAST_UNDISTORT_CRITERIA
from stereodist.rig import Camera
from stereodist.targets.circles import (
    CENTRE_SIGMA_FLOOR_PX,
    TRACK_RECENTRE_PX,
    refine_circle,
    track_red_circle,
)

# ------------------------------------------------------------------ numpy references
N_S = 25
K_LEVEL = 4


def _sample_exact(gray, mx, my):
    """Bilinear samples of ``gray`` at float64 maps, border replicated."""
    h, w = gray.shape
    fx, fy = np.floor(mx), np.floor(my)
    ax, ay = mx - fx, my - fy
    ix0, iy0 = fx.astype(int), fy.astype(int)
    ix1, iy1 = np.clip(ix0 + 1, 0, w - 1), np.clip(iy0 + 1, 0, h - 1)
    ix0, iy0 = np.clip(ix0, 0, w - 1), np.clip(iy0, 0, h - 1)
    g = gray.astype(np.float64)
    return (1 - ay) * ((1 - ax) * g[iy0, ix0] + ax * g[iy0, ix1]) + ay * (
        (1 - ax) * g[iy1, ix0] + ax * g[iy1, ix1]
    )


def _sample_opencv(gray, mx, my):
    return cv2.remap(
        gray.astype(np.float32),
        mx.astype(np.float32),
        my.astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)


def _ref_edge_points(gray, guess, min_contrast, sample):
    cx, cy, ea, eb, phi = guess
    h, w = gray.shape
    n_rays = min(max(int(math.pi * (ea + eb)), 24), 256)
    th = np.arange(n_rays) * (2 * np.pi / n_rays)
    ct, st = np.cos(th), np.sin(th)
    ia, ib = 1.0 / (ea * ea), 1.0 / (eb * eb)
    k = 0.5 * (ia - ib)
    r_th = ((k * math.cos(2 * phi)) * np.cos(2 * th) + (k * math.sin(2 * phi)) * np.sin(2 * th)
            + 0.5 * (ia + ib)) ** -0.5  # fmt: skip
    idx = np.arange(N_S, dtype=np.float64)
    if 0.45 * r_th.min() >= 2.5:
        t = np.multiply.outer(r_th, 0.55 + (0.9 / (N_S - 1)) * idx)
        step = r_th * (0.9 / (N_S - 1))
    else:
        half = np.minimum(np.maximum(2.5, 0.45 * r_th), 0.85 * r_th)
        step = 2 * half / (N_S - 1)
        t = (r_th - half)[:, None] + step[:, None] * idx[None, :]
    mx = t * ct[:, None] + cx
    my = t * st[:, None] + cy
    prof = sample(gray, mx, my)
    ok = ((mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)).all(axis=1)
    inner = prof[:, :K_LEVEL].mean(axis=1)
    outer = prof[:, -K_LEVEL:].mean(axis=1)
    contrast = outer - inner
    sign = np.sign(np.median(contrast))
    if sign == 0:
        return np.zeros((0, 2)), n_rays
    ok &= contrast * sign >= min_contrast
    sgn = (prof - (0.5 * (inner + outer))[:, None]) * sign
    cross = (sgn[:, :-1] < 0) & (sgn[:, 1:] >= 0)
    dist = np.abs(np.arange(N_S - 1) + 0.5 - (N_S - 1) / 2)
    j = np.argmin(np.where(cross, dist, np.inf), axis=1)
    rows = np.arange(n_rays)
    ok &= cross[rows, j]
    s0, s1 = sgn[rows, j], sgn[rows, j + 1]
    den = s0 - s1
    frac = np.divide(s0, den, out=np.zeros_like(den), where=den != 0)
    tc = t[rows, j] + frac * step
    ok &= np.isfinite(tc)
    return np.stack([cx + ct[ok] * tc[ok], cy + st[ok] * tc[ok]], 1), n_rays


def _ref_fit_exact(p):
    """Halir & Flusser on centred, unit-rms points, np.linalg.eig; (cx, cy, a, b, phi)."""
    m = p.mean(axis=0)
    d = p - m
    s = np.sqrt((d * d).sum() / len(p))
    x, y = d[:, 0] / s, d[:, 1] / s
    D1 = np.stack([x * x, x * y, y * y], 1)
    D2 = np.stack([x, y, np.ones_like(x)], 1)
    S1, S2, S3 = D1.T @ D1, D1.T @ D2, D2.T @ D2
    T = -np.linalg.inv(S3) @ S2.T
    M = S1 + S2 @ T
    M = np.array([M[2] / 2, -M[1], M[0] / 2])
    _w, V = np.linalg.eig(M)
    cond = 4 * V[0] * V[2] - V[1] ** 2
    a1 = np.real(V[:, np.flatnonzero(cond > 0)[0]])
    A, B, C = a1
    D, E, F = T @ a1
    if A + C < 0:
        A, B, C, D, E, F = -A, -B, -C, -D, -E, -F
    det = 4 * A * C - B * B
    xc, yc = (B * E - 2 * C * D) / det, (B * D - 2 * A * E) / det
    f0 = F + 0.5 * (D * xc + E * yc)
    lam = np.linalg.eigvalsh(np.array([[A, B / 2], [B / 2, C]]))
    a, b = np.sqrt(-f0 / lam[0]) * s, np.sqrt(-f0 / lam[1]) * s
    phi = (0.5 * math.atan2(B, A - C) + 0.5 * math.pi) % math.pi
    return xc * s + m[0], yc * s + m[1], a, b, phi


def _ref_fit_opencv(p):
    mx, my = p.mean(axis=0)
    (ex, ey), (w, h), ang = cv2.fitEllipseDirect((p - (mx, my)).astype(np.float32))
    if w >= h:
        return ex + mx, ey + my, 0.5 * w, 0.5 * h, math.radians(ang)
    return ex + mx, ey + my, 0.5 * h, 0.5 * w, math.radians(ang + 90.0)


def _ref_sampson(e, p):
    cx, cy, a, b, phi = e
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = p[:, 0] - cx, p[:, 1] - cy
    u, v = (c * dx + s * dy) / (a * a), (c * dy - s * dx) / (b * b)
    return np.abs((u * u * a * a + v * v * b * b - 1.0) / (2 * np.sqrt(u * u + v * v)))


def _ref_refine(gray, guess, iterations, backend, min_contrast=15.0):
    """The numpy refine_circle: (x, y, a, b, phi, score, sigma, edge) or None."""
    sample, fit = backend
    g = tuple(float(v) for v in guess)
    best = None
    for _ in range(max(1, iterations)):
        cx, cy, ea = g[:3]
        pts, n_rays = _ref_edge_points(gray, g, min_contrast, sample)
        n_min = max(8, n_rays // 2)
        if pts.shape[0] < n_min:
            return best
        keep = np.ones(len(pts), bool)
        for _ in range(3):
            ell = fit(pts[keep])
            ares = _ref_sampson(ell, pts)
            sig = 1.4826 * np.median(ares[keep]) + 1e-4
            new = ares < max(3.5 * sig, 0.05)
            if new.sum() < n_min:
                return best
            same = np.array_equal(new, keep)
            keep = new
            if same:
                break
        ex, ey, a, b, phi = ell
        if not (b > 0.2 * a and math.hypot(ex - cx, ey - cy) < max(ea, 2.0)):
            return best
        n_in = int(keep.sum())
        res = ares[keep]
        sig_edge = math.sqrt(float(res @ res) / max(n_in - 5, 1))
        sig_c = math.hypot(sig_edge * math.sqrt(4.0 / n_in), CENTRE_SIGMA_FLOOR_PX)
        best = (ex, ey, a, b, phi % math.pi, n_in / n_rays, sig_c, pts[keep])
        g = (ex, ey, a, b, phi)
    return best


EXACT = (_sample_exact, _ref_fit_exact)
OPENCV = (_sample_opencv, _ref_fit_opencv)


def _check(c, ref, tol):
    assert c is not None and ref is not None
    x, y, a, b, phi, score, sig, edge = ref
    assert c.edge_px.shape == edge.shape  # the same profiles gave edge points
    np.testing.assert_allclose(c.edge_px, edge, rtol=0, atol=tol)
    np.testing.assert_allclose([c.x, c.y, *c.axes], [x, y, a, b], rtol=0, atol=tol)
    assert c.score == score
    assert c.sigma_px == pytest.approx(sig, rel=max(tol, 1e-9) * 100)
    # the angle matters modulo 180° only, and not at all for a circle
    if a - b > 0.05:
        dphi = (math.radians(c.angle_deg) - phi + math.pi / 2) % math.pi - math.pi / 2
        assert abs(dphi) < 1e-6 if tol < 1e-6 else 1e-3


def _ellipse_image(cx, cy, a, b, phi, size=(90, 80), noise=2.0, seed=0):
    """A dark ellipse on white, 8x8 area-sampled, blurred, noisy (uint8 luminance)."""
    ss = 8
    W, H = size
    off = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(W)[:, None] + off).ravel()
    ys = (np.arange(H)[:, None] + off).ravel()
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = xs[None, :] - cx, ys[:, None] - cy
    inside = ((c * dx + s * dy) / a) ** 2 + ((c * dy - s * dx) / b) ** 2 < 1
    cov = inside.reshape(H, ss, W, ss).mean(axis=(1, 3))
    img = cv2.GaussianBlur(220.0 - 150.0 * cov, (0, 0), 0.7)
    img += np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


CASES = [  # (cx, cy, a, b, phi, guess offset): circles and tilted discs, r = 3-25 px
    (40.3, 38.7, 7.0, 7.0, 0.0, 0.5),
    (45.1, 40.2, 12.0, 7.5, 0.7, 1.0),
    (44.6, 39.9, 25.0, 18.0, 2.2, 2.0),
    (41.2, 37.4, 4.0, 3.2, 1.3, 0.3),
    (20.5, 40.3, 14.0, 11.0, 0.2, 0.8),  # rays leave the image on the left
]


class TestRefineKernel:
    @pytest.mark.parametrize("case", CASES)
    @pytest.mark.parametrize("iterations", [1, 2])
    def test_agrees_with_the_numpy_reference(self, case, iterations) -> None:
        cx, cy, a, b, phi, off = case
        img = _ellipse_image(cx, cy, a, b, phi, seed=int(10 * a))
        guess = (cx + off, cy - 0.5 * off, 1.08 * a, 0.95 * b, phi + 0.05)
        c = refine_circle(img, guess, iterations=iterations)
        # float64 reference: the same arithmetic in another order (1e-9 px)
        _check(c, _ref_refine(img, guess, iterations, EXACT), 1e-9)
        # float32 cv2.remap and cv2.fitEllipseDirect: the same decisions, 1e-4 px
        _check(c, _ref_refine(img, guess, iterations, OPENCV), 1e-4)
        # and the truth: noise 2 DN, a few hundredths of a pixel (measured <= 0.02 px;
        # 0.056 px for the 4 x 3.2 px ellipse after one pass from 0.3 px off)
        assert math.hypot(c.x - cx, c.y - cy) < (0.1 if a < 5 else 0.05)

    def test_float32_luminance_and_no_disc(self) -> None:
        img = _ellipse_image(40.3, 38.7, 9.0, 8.0, 0.4, seed=3)
        guess = (40.0, 39.0, 9.0, 8.0, 0.4)
        c8, c32 = refine_circle(img, guess), refine_circle(img.astype(np.float32), guess)
        assert (c8.x, c8.y) == (c32.x, c32.y)
        assert refine_circle(np.full((80, 90), 200, np.uint8), guess) is None
        assert _ref_refine(np.full((80, 90), 200, np.uint8), guess, 2, EXACT) is None

    @pytest.mark.parametrize("off", [0.1, 0.6, 2.0])  # none, one, two more passes
    def test_tracking_recentres_like_the_numpy_code(self, render_disc, off) -> None:
        cx, cy, r = 80.37, 60.81, 9.0
        img = render_disc(cx, cy, r, seed=4)
        guess = (cx + off, cy - 0.3 * off, r, 0.97 * r, 0.3)
        x0, y0 = round(cx) - 26, round(cy) - 26
        roi = (x0, y0, 53, 53)
        c = track_red_circle(img, guess, roi=roi)
        # the numpy tracking: one pass from the guess on the window's grey, then one
        # (moved > TRACK_RECENTRE_PX) or two (moved > 0.1 radius) more from the fit
        gray = cv2.cvtColor(img[y0 : y0 + 53, x0 : x0 + 53], cv2.COLOR_BGR2GRAY)
        g = (guess[0] - x0, guess[1] - y0, *guess[2:])
        ref = _ref_refine(gray, g, 1, EXACT)
        moved = math.hypot(ref[0] - g[0], ref[1] - g[1])
        if moved > TRACK_RECENTRE_PX:
            more = 2 if moved > 0.1 * math.sqrt(ref[2] * ref[3]) else 1
            ref = _ref_refine(gray, ref[:5], more, EXACT) or ref
        x, y, a, b, phi, score, sig, edge = ref
        ref = (x + x0, y + y0, a, b, phi, score, sig, edge + np.array([x0, y0]))
        _check(c, ref, 1e-9)
        assert math.hypot(c.x - cx, c.y - cy) < 0.03


# --------------------------------------------------------------- true centre reference
def _ref_conic(uv):
    """Unit-norm conic matrix (negative inside) of the float64 direct fit."""
    ex, ey, a, b, phi = _ref_fit_exact(uv)
    return conic.ellipse_conic(ex, ey, a, b, phi)


def _ref_normals(C):
    w, V = np.linalg.eigh(C)  # ascending, vectors as columns
    if (w > 0).sum() == 1:
        w, V = -w[::-1], V[:, ::-1]
    l3, l2, l1 = w
    e3, e1 = V[:, 0], V[:, 2]
    a = math.sqrt(max(l1 - l2, 0.0) / (l1 - l3))
    b = math.sqrt(max(l2 - l3, 0.0) / (l1 - l3))
    out = []
    for sa in (a, -a):
        v = sa * e1 + b * e3
        out.append(v / np.linalg.norm(v) * (-1 if v[2] > 0 else 1))
    return out


def _ref_true_centre(rig, eL, eR):
    def undistort(q, cam):
        n = cv2.undistortPoints(
            q.reshape(-1, 1, 2), cam.K, cam.dist, criteria=FAST_UNDISTORT_CRITERIA
        )
        return n.reshape(-1, 2)

    def project(cam, u):
        q, _ = cv2.projectPoints(np.array([[u[0], u[1], 1.0]]), np.zeros(3), np.zeros(3),
                                 cam.K, cam.dist)  # fmt: skip
        return q.reshape(2)

    CL, CR = _ref_conic(undistort(eL, rig.left)), _ref_conic(undistort(eR, rig.right))
    nL, nR = _ref_normals(CL), _ref_normals(CR)
    nRL = [rig.R.T @ v for v in nR]
    _d, i, j = max((nL[i] @ nRL[j], i, j) for i in range(2) for j in range(2))
    n = nL[i] + nRL[j]
    n /= np.linalg.norm(n)
    uL, uR = np.linalg.solve(CL, n), np.linalg.solve(CR, rig.R @ n)
    return project(rig.left, uL[:2] / uL[2]), project(rig.right, uR[:2] / uR[2]), n


def _outline(rig, centre, normal, radius=4.0, n=60, noise=0.0, seed=0):
    nv = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(nv, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(nv, u)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    X = np.asarray(centre) + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
    rng = np.random.default_rng(seed)
    qL = rig.left.project(X) + rng.normal(0, noise, (n, 2))
    qR = rig.right.project(X @ rig.R.T + rig.T) + rng.normal(0, noise, (n, 2))
    return qL, qR, rig.left.project(np.asarray(centre, float)[None])[0]


class TestTrueCentreKernel:
    @pytest.mark.parametrize(
        "centre, normal",
        [((0, 0, 100), (0, 0, -1)), ((45, 32, 80), (0.3, -0.2, -0.9)), ((-55, -25, 120), (0.6, 0.1, -0.8))],
    )  # fmt: skip
    @pytest.mark.parametrize("noise", [0.0, 0.03])
    def test_agrees_with_the_numpy_reference(self, true_rig, centre, normal, noise) -> None:
        qL, qR, truth = _outline(true_rig, centre, normal, n=50, noise=noise, seed=len(centre))
        pL, pR, n = conic.true_centre_pixels(true_rig, qL, qR)
        rL, rR, rn = _ref_true_centre(true_rig, qL, qR)
        # same undistortion (to 1e-15), same fit in float64: 1e-9 px; a disc facing
        # the camera has two nearly equal eigenvalues l1 ~ l2, and the normals'
        # sqrt(l1 - l2) turns rounding (1e-16) into ~1e-8: 4e-9 px measured
        tol = 2e-8 if normal == (0, 0, -1) else 1e-9
        np.testing.assert_allclose(pL, rL, rtol=0, atol=tol)
        np.testing.assert_allclose(pR, rR, rtol=0, atol=tol)
        np.testing.assert_allclose(n, rn, rtol=0, atol=tol * 10)
        if noise == 0:  # exact outlines: the truth, up to the undistortion's 1e-9 px
            np.testing.assert_allclose(pL, truth, atol=1e-6)

    def test_fit_ellipse_is_the_reference_fit(self) -> None:
        rng = np.random.default_rng(5)
        for _ in range(10):
            t = rng.uniform(0, 2 * np.pi, 40)
            a, b, phi = rng.uniform(5, 30), rng.uniform(2, 5), rng.uniform(0, np.pi)
            c, s = math.cos(phi), math.sin(phi)
            p = np.stack([300 + a * np.cos(t) * c - b * np.sin(t) * s,
                          200 + a * np.cos(t) * s + b * np.sin(t) * c], 1)  # fmt: skip
            p += rng.normal(0, 0.05, p.shape)
            M = conic.conic_matrix(conic.fit_ellipse(p))
            E = _ref_conic(p)
            M = M / np.linalg.norm(M) * np.sign(M[0, 0] * E[0, 0])
            # conic matrices of 300 px coordinates: entries down to 1e-6 of the norm
            np.testing.assert_allclose(M, E, rtol=0, atol=1e-12)

    @pytest.mark.parametrize("n_coef", [5, 8, 12, 14])
    def test_distortion_models_as_opencv(self, n_coef) -> None:
        d = np.array([-0.28, 0.09, 6e-4, -4e-4, -0.012, 0.02, 0.004, 0.001,
                      1e-3, -5e-4, 7e-4, 2e-4, 0.01, -0.02])[:n_coef]  # fmt: skip
        K = np.array([[360.0, 0.3, 322.1], [0, 358.0, 241.7], [0, 0, 1]])
        cam = Camera(K=K, dist=d, image_size=(640, 480))
        v = lens_vector(cam)
        rng = np.random.default_rng(n_coef)
        q = np.stack([rng.uniform(0, 640, 300), rng.uniform(0, 480, 300)], 1)
        ours = undistort_exact_k(q, v, 40)
        cv = cv2.undistortPoints(q.reshape(-1, 1, 2), K, d, criteria=FAST_UNDISTORT_CRITERIA)
        cv = cv.reshape(-1, 2)
        # where the iteration converges (OpenCV's reprojection within 1e-6 px; the
        # model's inverse can diverge far outside the calibrated field), the same
        # fixed point
        back, _ = cv2.projectPoints(np.c_[cv, np.ones(len(cv))], np.zeros(3), np.zeros(3), K, d)
        err_cv = np.abs(back.reshape(-1, 2) - q).max(axis=1)
        ours_back, _ = cv2.projectPoints(
            np.c_[ours, np.ones(len(ours))], np.zeros(3), np.zeros(3), K, d
        )
        err_ours = np.abs(ours_back.reshape(-1, 2) - q).max(axis=1)
        # where OpenCV's 40 steps converged (reprojection < 1e-10 px), the same fixed
        # point (1e-12 = 4e-10 px: at the corners of the strong lens, r² ~ 1.4, the
        # distortion's slope is small, so 1e-10 px of reprojection leaves 3e-13)
        conv = err_cv < 1e-10
        assert conv.mean() > 0.5
        np.testing.assert_allclose(ours[conv], cv[conv], rtol=0, atol=1e-12)
        # where they did not quite (up to 1e-3 px left, the corners of a strong lens;
        # the model's inverse can diverge far outside the calibrated field), the
        # kernel is at the fixed point itself (or, where Newton's steps do not converge
        # either, where OpenCV's steps end)
        near = err_cv < 1e-3
        assert near.mean() > 0.8
        assert (err_ours[near] <= err_cv[near] + 1e-9).all()
        assert (err_ours[near] < 1e-9).mean() > 0.97
        # projection: OpenCV's projectPoints on the same normalised points
        pr = np.array([project_normalised_k(v, *u) for u in cv])
        np.testing.assert_allclose(pr, back.reshape(-1, 2), rtol=0, atol=1e-9)
