"""geometry/rim.py's compiled joint fit against the numpy implementation it replaced.

The reference below is that implementation (stereodist before the numba kernels,
commit d203620), copied verbatim but for names: the kernel must give the same fit
(same iterations, centre, normal, radius, covariance, residuals) to rounding, and the
fit itself is checked against the exact truth of synthetic views in test_rim.py.
"""

from __future__ import annotations

from itertools import pairwise

import cv2
import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.rim import (
    EDGE_SIGMA_FLOOR_PX,
    StackedViews,
    arc_inflation,
    camera_centre,
    circle_points,
    fit_circle_two_views,
    pixel_rays,
    plane_basis,
    ray_angles,
)
from tests.geometry.test_rim import C0, N0, P1, P2, R0, _normal, _views


# ----------------------------------------------------------------- the numpy reference
def _ref_cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross product of two (3,) vectors (np.cross costs ~20x more at this size)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _ref_basis(n: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    h = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = h - (h @ n) * n
    a /= np.sqrt(a @ a)
    return a, _ref_cross(n, a)


def _ref_rotate(n: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """``n`` rotated by the rotation vector ``w`` (Rodrigues)."""
    t = float(np.sqrt(w @ w))
    if t < 1e-15:
        return n
    k = w / t
    return n * np.cos(t) + _ref_cross(k, n) * np.sin(t) + k * (k @ n) * (1 - np.cos(t))


def _ref_residuals_jac(sv, c, n, r, want_jac: bool):
    """Residuals (M,), Jacobian (M, 6) (or None) and in-plane unit directions (M, 3) of
    the edge points' circle points, all views stacked: ``sv`` from :func:`_stack_views`
    (per point its rectified pixel ``u``, residual gradient ``g``, view index, camera
    centre ``C`` and ray ``d``; per view the projection's (3, 3) part, stacked
    ``A (3, 3 V)``; per point the projection's 4th column ``P4`` and the constant parts
    of the Jacobian ``gᵀ P[:2, :3]`` and ``P[2, :3]``)."""
    u, g, rows, C, d, A, P4, gP, P2r, nv = sv
    a, b = _ref_basis(n)
    dn = d @ n
    dn[np.abs(dn) <= 1e-12] = 1e-12
    s = (c @ n - C @ n) / dn
    v = C - c
    v += s[:, None] * d
    ln = np.sqrt(np.einsum("ij,ij->i", v, v))
    ln[ln <= 0] = 1.0
    w = v / ln[:, None]
    X = c + r * w
    # h = P_view[:, :3] X + P_view[:, 3] of each point's own view
    h = (X @ A).reshape(len(u), nv, 3)[rows] + P4 if nv > 1 else X @ A + P4
    p = h[:, :2] / h[:, 2:3]
    rv = np.einsum("ij,ij->i", g, p - u)
    if not want_jac:
        return rv, None, w, (a, b)
    # dp/dX = (P[:2, :3] - p ⊗ P[2, :3]) / h_z ; row vector gᵀ dp/dX: (M, 3)
    gz = np.einsum("ij,ij->i", g, p)
    gX = gP - gz[:, None] * P2r
    gX /= h[:, 2:3]
    J = np.empty((len(u), 6))
    J[:, :3] = gX
    # rotations about a and b: dX = r sinθ n and -r cosθ n
    J[:, 3:5] = (r * (gX @ n))[:, None] * (w @ np.array([b, -a]).T)
    J[:, 5] = np.einsum("ij,ij->i", gX, w)
    return rv, J, w, (a, b)


class RefStackedViews:
    """The edge points of several views stacked as :func:`fit_circle_two_views` needs
    them (built once; :meth:`subset` for a refit without some points).

    ARGUMENTS
        views: per view ``(u (M, 2), g (M, 2), P (3, 4))`` as for
            :func:`fit_circle_two_views`.
    """

    def __init__(self, views) -> None:
        us, gs, Cs, ds, P4s, gPs, P2s, idx, As, sizes = [], [], [], [], [], [], [], [], [], []
        for k, (u, g, P) in enumerate(views):
            u = np.asarray(u, np.float64).reshape(-1, 2)
            g = np.asarray(g, np.float64).reshape(-1, 2)
            P = np.asarray(P, np.float64)
            m = len(u)
            us.append(u)
            gs.append(g)
            Cs.append(np.broadcast_to(camera_centre(P), (m, 3)))
            ds.append(pixel_rays(P, u))
            P4s.append(np.broadcast_to(P[:, 3], (m, 3)))
            gPs.append(g @ P[:2, :3])
            P2s.append(np.broadcast_to(P[2, :3], (m, 3)))
            idx.append(np.full(m, k, np.intp))
            As.append(P[:, :3].T)
            sizes.append(m)
        self.nv = len(views)
        self.A = np.hstack(As)  # (3, 3 V): X @ A = every view's P[:, :3] X
        self.sizes = sizes
        self.view = np.concatenate(idx)
        cat = [np.concatenate(x) for x in (us, gs, Cs, ds, P4s, gPs, P2s)]
        self.u, self.g, self.C, self.d, self.P4, self.gP, self.P2r = cat

    def subset(self, keep: NDArray[np.bool_]) -> RefStackedViews:
        """The points where ``keep`` (M,) is True, in the same views."""
        out = object.__new__(RefStackedViews)
        out.nv, out.A = self.nv, self.A
        out.view = self.view[keep]
        out.sizes = [int(k) for k in np.bincount(out.view, minlength=self.nv)]
        for name in ("u", "g", "C", "d", "P4", "gP", "P2r"):
            setattr(out, name, getattr(self, name)[keep])
        return out

    def arrays(self) -> tuple:
        """The tuple :func:`_residuals_jac` takes."""
        rows = np.arange(len(self.u)), self.view
        return (self.u, self.g, rows, self.C, self.d, self.A, self.P4, self.gP, self.P2r, self.nv)


def _ref_stack_views(views) -> tuple[tuple, list[int]]:
    """The per-point arrays :func:`_residuals_jac` needs, and the views' sizes."""
    sv = views if isinstance(views, RefStackedViews) else RefStackedViews(views)
    return sv.arrays(), sv.sizes


def ref_fit_circle_two_views(
    views,
    init: tuple[ArrayLike, ArrayLike, float],
    *,
    radius_prior: tuple[float, float] | None = None,
    iterations: int = 10,
    sigma_floor_px: float = EDGE_SIGMA_FLOOR_PX,
    correlation: float = 1.0,
    step_tol: float = 1e-5,
    arc_bins: int | None = None,
) -> dict | None:
    """The numpy implementation (d203620), its docstring left out."""
    sv, sizes = _ref_stack_views(views)
    m = sum(sizes)
    if m < 6:
        return None
    bounds = [0]
    for k in sizes:
        bounds.append(bounds[-1] + k)
    c = np.asarray(init[0], np.float64).copy()
    n = np.asarray(init[1], np.float64).copy()
    n /= np.linalg.norm(n)
    if n @ c > 0:  # towards the cameras; the rotation updates keep that side
        n = -n
    r = float(init[2])
    lam = 1e-6
    it = 0
    rv, J, w_all, (a, b) = _ref_residuals_jac(sv, c, n, r, True)
    ss = float(rv @ rv)
    sig = max(np.sqrt(ss / max(m - 6, 1)), sigma_floor_px)
    if radius_prior is not None:
        r0, sr = radius_prior
        w_prior = 1.0 / sr**2
    cost = ss / sig**2 + (0.0 if radius_prior is None else ((r - r0) / sr) ** 2)
    for it in range(1, iterations + 1):  # noqa: B007
        s2 = sig**2
        H = J.T @ J
        H /= s2
        grad = J.T @ rv
        grad /= s2
        if radius_prior is not None:
            H[5, 5] += w_prior
            grad[5] += (r - r0) * w_prior
        hd = H.diagonal() + 1e-12
        step = None
        for _ in range(8):
            A = H.copy()
            A.flat[::7] += lam * hd
            ok, d = cv2.solve(A, -grad.reshape(6, 1), flags=cv2.DECOMP_CHOLESKY)
            if not ok:
                return None
            d = d.ravel()
            # converged: the step is tiny, or it would lower χ² by < 1e-3 (it moves the
            # parameters by a few hundredths of their σ)
            if np.abs(d).max() < step_tol or 0.5 * float(d @ H @ d) < 1e-3:
                break
            c2 = c + d[:3]
            n2 = _ref_rotate(n, d[3] * a + d[4] * b)
            r2 = r + float(d[5])
            rv2, J2, w2, ab2 = _ref_residuals_jac(sv, c2, n2, r2, True)
            ss2 = float(rv2 @ rv2)
            cost2 = ss2 / s2 + (0.0 if radius_prior is None else ((r2 - r0) / sr) ** 2)
            if cost2 <= cost * (1 + 1e-12):
                step = d
                c, n, r = c2, n2, r2
                rv, J, w_all, (a, b), ss = rv2, J2, w2, ab2, ss2
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        if step is None:
            break
        sig = max(np.sqrt(ss / max(m - 6, 1)), sigma_floor_px)
        cost = ss / sig**2 + (0.0 if radius_prior is None else ((r - r0) / sr) ** 2)
        if np.abs(step).max() < step_tol:
            break
    if not (c[2] > 0 and r > 0):
        return None
    rms = float(np.sqrt(ss / m))
    sig = max(float(np.sqrt(ss / max(m - 6, 1))), sigma_floor_px)
    th_all = np.arctan2(w_all @ b, w_all @ a)
    res = tuple(rv[i:j] for i, j in pairwise(bounds))
    thetas = tuple(th_all[i:j] for i, j in pairwise(bounds))
    vif = correlation
    if arc_bins:
        vif = max(vif, arc_inflation(res, thetas, sig, bins=arc_bins))
    H = J.T @ J
    H /= sig**2 * vif
    if radius_prior is not None:
        H[5, 5] += w_prior
    ok, cov6 = cv2.invert(H, flags=cv2.DECOMP_CHOLESKY)
    if not ok or not np.isfinite(cov6).all():
        return None
    return dict(
        centre=c,
        normal=n,
        radius=r,
        cov6=cov6,
        residuals_px=res,
        theta=thetas,
        sigma_edge_px=float(sig * np.sqrt(vif)),
        rms_px=rms,
        iterations=it,
    )


# ---------------------------------------------------------------------------- tests
def _lens_views(seed: int, *, m: int = 90, noise_px: float = 0.15, tilt: float = 25.0):
    """Views like the target's: points of a partial arc, noisy, with profile gradients
    ``g`` that are not the exact image normals (a raw -> rectified Jacobian)."""
    rng = np.random.default_rng(seed)
    views = _views(C0, _normal(tilt), R0, noise_px=noise_px, m=m, seed=seed)
    out = []
    for u, g, P in views:
        D = np.eye(2) + rng.normal(0, 0.05, (2, 2))
        out.append((u, g @ D, P))
    return out


CASES = [
    dict(),
    dict(radius_prior=(R0 + 0.3, 0.5)),
    dict(correlation=2.0, arc_bins=12),
    dict(correlation=2.0, arc_bins=12, radius_prior=(R0, 0.5), step_tol=1e-4),
    dict(iterations=3, step_tol=1e-3),
]


@pytest.mark.parametrize("case", range(len(CASES)))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_fit_is_the_numpy_fit(case, seed):
    """Same fit as the numpy implementation from a start 2 mm / 3° / 1 mm off: every
    number to 1e-9 (mm, rad, px; only the order of sums differs, ~1e-13), the same
    iterations; and within 4 σ of the truth (a sanity check: test_rim.py has the
    statistics)."""
    kw = CASES[case]
    views = _lens_views(seed)
    init = (C0 + np.array([2.0, -1.0, 1.5]), _normal(28.0), R0 + 1.0)
    ref = ref_fit_circle_two_views(views, init, **kw)
    new = fit_circle_two_views(StackedViews.from_views(views), init, **kw)
    assert ref is not None and new is not None
    assert new.iterations == ref["iterations"]
    np.testing.assert_allclose(new.centre, ref["centre"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(new.normal, ref["normal"], rtol=0, atol=1e-9)
    assert new.radius == pytest.approx(ref["radius"], abs=1e-9)
    np.testing.assert_allclose(new.cov6, ref["cov6"], rtol=1e-7, atol=1e-12)
    for a, b in zip(new.residuals_px, ref["residuals_px"], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    for a, b in zip(new.theta, ref["theta"], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert new.sigma_edge_px == pytest.approx(ref["sigma_edge_px"], rel=1e-9)
    assert new.rms_px == pytest.approx(ref["rms_px"], rel=1e-9)
    if kw.get("iterations", 10) >= 10:
        sig = np.sqrt(np.diag(new.cov6[:3, :3]))
        assert np.all(np.abs(new.centre - C0) < 4 * sig + 1e-6)


def test_kernel_fit_fails_where_the_numpy_fit_fails():
    """Degenerate input: fewer than 6 points, and every point at one pixel (a
    singular system) -> None from both."""
    views = _lens_views(0, m=2)
    assert fit_circle_two_views(views, (C0, N0, R0)) is None
    assert ref_fit_circle_two_views(views, (C0, N0, R0)) is None
    u = np.full((40, 2), 320.0)
    g = np.tile([1.0, 0.0], (40, 1))
    same = [(u, g, P1), (u, g, P2)]
    assert ref_fit_circle_two_views(same, (C0, N0, R0)) is None
    assert fit_circle_two_views(same, (C0, N0, R0)) is None


def test_circle_points_and_basis():
    """The compiled circle points are the formula's (c + r (cos θ a + sin θ b)), a and
    b orthonormal, to 1e-12 mm."""
    th = np.linspace(0, 2 * np.pi, 17)
    for n in (N0, np.array([0.95, 0.1, -0.3]), -N0):
        a, b = plane_basis(n)
        nn = n / np.linalg.norm(n)
        np.testing.assert_allclose(np.cross(a, b), nn, atol=1e-12)
        X = circle_points(C0, n, R0, th)
        ref = C0 + R0 * np.cos(th)[:, None] * a + R0 * np.sin(th)[:, None] * b
        np.testing.assert_allclose(X, ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(X - C0, axis=1), R0, atol=1e-12)


# ------------------------------------------------- the lip's fit kind and the halves
def test_two_concentric_circles_fit_the_lips_width():
    """``fit_ring_k`` with 7 parameters on the two edges of a lip (outer radius 40,
    inner 36.5: a 3.5 mm wall) seen with 0.1 px noise: centre within 4σ, the outer
    radius and the width within 4σ and 0.05 mm, from a start 1 mm / 2° / 0.5 mm off."""
    from stereodist.geometry.rim_kernels import fit_ring_k

    outer = _views(C0, N0, R0, noise_px=0.1, seed=3)
    inner = _views(C0, N0, R0 - 3.5, noise_px=0.1, seed=4)
    us, gs, vs, ks = [], [], [], []
    for v in range(2):
        for k, views in ((0, outer), (1, inner)):
            u, g, _P = views[v]
            us.append(u)
            gs.append(g)
            vs.append(np.full(len(u), v, np.intp))
            ks.append(np.full(len(u), k, np.intp))
    Ps = np.ascontiguousarray(np.stack([P1, P2]))
    out = fit_ring_k(
        np.concatenate(us), np.concatenate(gs), np.concatenate(vs), np.concatenate(ks), 2, Ps,
        C0 + np.array([1.0, 0.0, 0.5]), _normal(27.0), R0 + 0.5, 3.0, 7, False, 0.0, 1.0,
        20, 0.03, 1.0, 1e-6, 0,
    )  # fmt: skip
    ok, c, _n, r, w, cov, *_ = out
    assert ok
    sig = np.sqrt(np.diag(cov))
    assert np.all(np.abs(c - C0) < 4 * sig[:3] + 1e-9), (c - C0, sig[:3])
    assert abs(r - R0) < min(4 * sig[5], 0.05) and abs(w - 3.5) < min(4 * sig[6], 0.05), (r, w)


def _ref_halves(views, c, n, r, sig, sr=None):
    """The numpy reference of ``halves_k``: each half's Gauss-Newton step alone from
    the joint solution, their difference's Mahalanobis distance² per parameter."""
    sv = StackedViews.from_views(views)
    m = len(sv.u)
    J = np.empty((m, 6))
    from stereodist.geometry.rim_kernels import residuals_jac_k

    rv, wd = residuals_jac_k(sv.u, sv.g, sv.view, sv.Ps, c, n, r, J)
    ok = np.abs(rv) < max(3.5 * 1.4826 * np.median(np.abs(rv)), 0.3)
    C = np.stack([camera_centre(P) for P in sv.Ps])[sv.view]
    near = np.einsum("ij,ij->i", C - c, wd) > 0
    steps, covs = [], []
    for half in (near & ok, ~near & ok):
        H = J[half].T @ J[half] / sig**2
        if sr is not None:
            H[5, 5] += 1 / sr**2
        Hi = np.linalg.inv(H)
        steps.append(-Hi @ (J[half].T @ rv[half] / sig**2))
        covs.append(Hi)
    d = steps[0] - steps[1]
    return float(d @ np.linalg.solve(covs[0] + covs[1], d)) / 6, d


@pytest.mark.parametrize("tilted_half", [False, True])
def test_halves_check_is_the_numpy_one_and_sees_two_circles(tilted_half):
    """``halves_k`` against its numpy reference (1e-9 relative), on one circle (the
    statistic ~1: below 3) and on a circle whose far half is the rim's and whose near
    half is a circle 1 mm lower (a rolled lip's underside seen on one side: above 9)."""
    from stereodist.geometry.rim_kernels import halves_k

    fit_views = _lens_views(5, noise_px=0.1)
    if tilted_half:
        low = _views(C0 - 1.0 * N0, N0, R0, noise_px=0.1, m=90, seed=6)
        mixed = []
        a_, b_ = plane_basis(N0)
        for (u, g, P), (u2, g2, _P) in zip(fit_views, low, strict=True):
            # the near half (its in-plane direction toward the view's camera) from the
            # lower circle, the far half from the rim's
            Cv = camera_centre(P)

            def near(uu, PP=P, Cv=Cv):
                th = ray_angles(PP, uu, C0, N0)
                w = np.cos(th)[:, None] * a_ + np.sin(th)[:, None] * b_
                return (Cv - C0) @ w.T > 0

            mixed.append(
                (
                    np.concatenate([u[~near(u)], u2[near(u2)]]),
                    np.concatenate([g[~near(u)], g2[near(u2)]]),
                    P,
                )
            )
        fit_views = mixed
    fit = fit_circle_two_views(fit_views, (C0, N0, R0))
    sv = StackedViews.from_views(fit_views)
    ok, hv, d = halves_k(
        sv.u, sv.g, sv.view, sv.Ps, fit.centre, fit.normal, fit.radius, fit.sigma_edge_px,
        False, 1.0, 12,
    )  # fmt: skip
    ref_hv, ref_d = _ref_halves(fit_views, fit.centre, fit.normal, fit.radius, fit.sigma_edge_px)
    assert ok
    assert hv == pytest.approx(ref_hv, rel=1e-9)
    np.testing.assert_allclose(d, ref_d, rtol=1e-9, atol=1e-12)
    assert (hv > 9) if tilted_half else (hv < 3), hv


def _two_pass_halves(u, g, view, Ps, c, n, r, sig, has_prior, sr, min_points):
    """``halves_k`` as written before its one-pass form (each half a pass over the
    points, the whole JᵀJ summed), in plain Python floats: the reference of the
    one-pass kernel's numbers bit for bit."""
    from stereodist.geometry.rim_kernels import cholesky_k, cholesky_solve_k, ring_residuals_jac_k

    def inverse(H):
        L, ok = cholesky_k(H)
        out = np.zeros((6, 6))
        for k in range(6):
            e = np.zeros(6)
            e[k] = 1.0
            out[:, k] = cholesky_solve_k(L, e)
        return out, ok

    m = len(u)
    J = np.empty((m, 6))
    rv, wd = ring_residuals_jac_k(u, g, view, np.zeros(m, np.intp), Ps, c, n, r, 0.0, J)
    thr = max(3.5 * (1.4826 * np.median(np.abs(rv))), 0.3)
    s2 = max(sig, 1e-3) ** 2
    steps, covs = np.zeros((2, 6)), np.zeros((2, 6, 6))
    for h in range(2):
        H, gr, cnt = np.zeros((6, 6)), np.zeros(6), 0
        for i in range(m):
            if not abs(rv[i]) < thr:
                continue
            P = Ps[view[i]]
            C0_, C1_ = -P[0, 3] / P[0, 0], -P[1, 3] / P[1, 1]
            near = (C0_ - c[0]) * wd[i, 0] + (C1_ - c[1]) * wd[i, 1] - c[2] * wd[i, 2] > 0
            if near != (h == 0):
                continue
            cnt += 1
            for p in range(6):
                gr[p] += J[i, p] * rv[i] / s2
                for q in range(6):
                    H[p, q] += J[i, p] * J[i, q] / s2
        if cnt < min_points:
            return False, 0.0, np.zeros(6)
        if has_prior:
            H[5, 5] += 1.0 / sr**2
        Hi, ok = inverse(H)
        if not ok:
            return False, 0.0, np.zeros(6)
        covs[h] = Hi
        for p in range(6):
            acc = 0.0
            for q in range(6):
                acc -= Hi[p, q] * gr[q]
            steps[h, p] = acc
    d6 = steps[0] - steps[1]
    S = covs[0] + covs[1]
    Si, ok = inverse(0.5 * (S + S.T))
    if not ok:
        return False, 0.0, d6
    m2 = 0.0
    for p in range(6):
        for q in range(6):
            m2 += d6[p] * Si[p, q] * d6[q]
    return True, m2 / 6.0, d6


@pytest.mark.parametrize("seed", [5, 8])
def test_halves_check_one_pass_is_the_two_pass_numbers(seed):
    """The one-pass halves' check gives the two-pass form's numbers bit for bit
    (with and without the radius prior; and refuses as it did when a half has too
    few points)."""
    from stereodist.geometry.rim_kernels import halves_k

    views = _lens_views(seed, noise_px=0.1)
    fit = fit_circle_two_views(views, (C0, N0, R0))
    sv = StackedViews.from_views(views)
    for has_prior, sr, mp in ((False, 1.0, 12), (True, 0.3, 12), (False, 1.0, 10**6)):
        args = (sv.u, sv.g, sv.view, sv.Ps, fit.centre, fit.normal, fit.radius)
        new = halves_k(*args, fit.sigma_edge_px, has_prior, sr, mp)
        ref = _two_pass_halves(*args, fit.sigma_edge_px, has_prior, sr, mp)
        assert new[0] == ref[0] and new[1] == ref[1], (new[:2], ref[:2])
        np.testing.assert_array_equal(new[2], ref[2])
        assert new[0] == (mp < 10**6)
