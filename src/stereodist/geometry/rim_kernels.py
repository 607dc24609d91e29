"""Compiled kernels of the 3D rim circle: the joint fit, its outlier pass, the
covariance, and the projection of rim points into both raw views.

Each is a :func:`stereodist.jit.kernel` (numba; its cache is keyed by this file),
called by :mod:`stereodist.geometry.rim` (the readable wrappers, shapes documented
there) and by the cup-rim target; each is checked against a plain numpy reference
in the tests (``tests/geometry/test_rim_jit.py``: the fit, the basis, the circle
points; ``tests/targets/test_cup_rim_jit.py``: the outlier pass and the lens
projection, against ``cv2.projectPoints``).

Frames: ``L'`` (the rectified left frame of a Bouguet rectification,
``x_L' = R1 @ x_L``) unless said; ``Ps`` (V, 3, 4) the rectified projections; a
rig's ``cams`` tuple is ``(R1 (3, 3), R (3, 3), T (3,), lens_left (37,),
lens_right (37,))`` (the lens vectors of
:func:`stereodist.geometry.lens_kernels.lens_vector`).
"""

from __future__ import annotations

import numpy as np

from stereodist.geometry.lens_kernels import project_normalised_k
from stereodist.geometry.plane_kernels import plane_basis_k as basis_k  # (its callers' name)
from stereodist.jit import kernel

__all__ = [
    "ARC_BIAS_PX",
    "ARC_BINS",
    "EDGE_CORRELATION",
    "EDGE_SIGMA_FLOOR_PX",
    "arc_inflation_k",
    "basis_k",
    "cholesky_k",
    "cholesky_solve_k",
    "circle_cov7_k",
    "circle_points_k",
    "circle_to_frame_l_k",
    "fit_k",
    "fit_outliers_k",
    "fit_ring_k",
    "fit_ring_outliers_k",
    "halves_k",
    "jtj_k",
    "project_into_k",
    "raw_pixels_k",
    "residuals_jac_k",
    "ring_residuals_jac_k",
    "rotate_k",
]

# Smallest edge noise (raw px, along the profile) the covariance assumes: the edge
# locator's own error on noise-free renders (measured: docs/cup-rim.md).
EDGE_SIGMA_FLOOR_PX = 0.03
# Neighbouring profiles ~2-3 px apart share pixels through bilinear sampling and blur:
# the fit's variance is inflated by this factor (checked by the Monte Carlo coverage
# test, tests/targets/test_cup_rim.py).
EDGE_CORRELATION = 2.0
# The covariance is inflated further when the residuals are shared along arcs of the
# rim (arc_inflation_k over this many arcs per view)
ARC_BINS = 12
ARC_BIAS_PX = 0.12  # an arc whose residuals' mean exceeds this (and 3.5 σ/√k) is dropped


# ------------------------------------------------------------------------- the fit
# The joint fit's per-pair work (residuals, Jacobian, Levenberg steps, covariance) as
# one compiled call: in numpy it was ~30 small calls per evaluation.


@kernel
def circle_points_k(c, n, r, th):
    """(N, 3) points of the circle (c (3,), unit n (3,), r) at angles th (N,)."""
    a, b = basis_k(n)
    out = np.empty((len(th), 3))
    for i in range(len(th)):
        ct = r * np.cos(th[i])
        st = r * np.sin(th[i])
        for k in range(3):
            out[i, k] = c[k] + ct * a[k] + st * b[k]
    return out


@kernel
def rotate_k(n, w):
    """``n`` (3,) rotated by the rotation vector ``w`` (3,) (Rodrigues)."""
    t = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if t < 1e-15:
        return n.copy()
    k = w / t
    kn = k[0] * n[0] + k[1] * n[1] + k[2] * n[2]
    ct, st = np.cos(t), np.sin(t)
    x = np.empty(3)
    x[0] = k[1] * n[2] - k[2] * n[1]
    x[1] = k[2] * n[0] - k[0] * n[2]
    x[2] = k[0] * n[1] - k[1] * n[0]
    return n * ct + x * st + k * kn * (1 - ct)


@kernel
def cholesky_k(A):
    """(L with 1/L_ii on the diagonal, ok) of a symmetric (k, k) ``A`` (OpenCV's
    ``DECOMP_CHOLESKY``: not positive definite when a pivot is below DBL_EPSILON)."""
    m = A.shape[0]
    L = np.zeros((m, m))
    for i in range(m):
        for j in range(i):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * L[j, j]
        s = A[i, i]
        for k in range(i):
            s -= L[i, k] * L[i, k]
        if not s >= 2.220446049250313e-16:
            return L, False
        L[i, i] = 1.0 / np.sqrt(s)
    return L, True


@kernel
def cholesky_solve_k(L, b):
    """x (k,) of ``L Lᵀ x = b`` with ``L`` from :func:`cholesky_k`."""
    m = len(b)
    y = np.empty(m)
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s * L[i, i]
    x = np.empty(m)
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            s -= L[k, i] * x[k]
        x[i] = s * L[i, i]
    return x


@kernel
def residuals_jac_k(u, g, view, Ps, c, n, r, J):
    """Residuals (M,) and in-plane unit directions (M, 3) of the edge points' circle
    points, the Jacobian (M, 6) written into ``J`` (see
    :func:`stereodist.geometry.rim.fit_circle_two_views`): ``u``, ``g`` (M, 2),
    ``view`` (M,) the view of each point, ``Ps`` (V, 3, 4)."""
    return ring_residuals_jac_k(u, g, view, np.zeros(len(u), np.intp), Ps, c, n, r, 0.0, J)


@kernel
def ring_residuals_jac_k(u, g, view, kind, Ps, c, n, r, w, J):
    """:func:`residuals_jac_k` of two concentric circles of one plane, radii ``r``
    (points of ``kind`` 0: the lip's outer edge) and ``r - w`` (``kind`` 1: its inner
    edge); ``J`` (M, 6) or (M, 7) (the 7th column: d / d w)."""
    m = len(u)
    npar = J.shape[1]
    rv = np.empty(m)
    wd = np.empty((m, 3))
    a, b = basis_k(n)
    cn = c[0] * n[0] + c[1] * n[1] + c[2] * n[2]
    for i in range(m):
        P = Ps[view[i]]
        ri = r - w * kind[i]
        C0 = -P[0, 3] / P[0, 0]
        C1 = -P[1, 3] / P[1, 1]
        d0 = (u[i, 0] - P[0, 2]) / P[0, 0]
        d1 = (u[i, 1] - P[1, 2]) / P[1, 1]
        dn = d0 * n[0] + d1 * n[1] + n[2]
        if abs(dn) <= 1e-12:
            dn = 1e-12
        s = (cn - (C0 * n[0] + C1 * n[1])) / dn
        v0 = C0 - c[0] + s * d0
        v1 = C1 - c[1] + s * d1
        v2 = -c[2] + s
        ln = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if ln <= 0:
            ln = 1.0
        w0, w1, w2 = v0 / ln, v1 / ln, v2 / ln
        wd[i, 0], wd[i, 1], wd[i, 2] = w0, w1, w2
        X0, X1, X2 = c[0] + ri * w0, c[1] + ri * w1, c[2] + ri * w2
        h0 = X0 * P[0, 0] + X1 * P[0, 1] + X2 * P[0, 2] + P[0, 3]
        h1 = X0 * P[1, 0] + X1 * P[1, 1] + X2 * P[1, 2] + P[1, 3]
        h2 = X0 * P[2, 0] + X1 * P[2, 1] + X2 * P[2, 2] + P[2, 3]
        p0, p1 = h0 / h2, h1 / h2
        g0, g1 = g[i, 0], g[i, 1]
        rv[i] = g0 * (p0 - u[i, 0]) + g1 * (p1 - u[i, 1])
        # dp/dX = (P[:2, :3] - p ⊗ P[2, :3]) / h_z; the row gᵀ dp/dX
        gz = g0 * p0 + g1 * p1
        gX0 = (g0 * P[0, 0] + g1 * P[1, 0] - gz * P[2, 0]) / h2
        gX1 = (g0 * P[0, 1] + g1 * P[1, 1] - gz * P[2, 1]) / h2
        gX2 = (g0 * P[0, 2] + g1 * P[1, 2] - gz * P[2, 2]) / h2
        J[i, 0], J[i, 1], J[i, 2] = gX0, gX1, gX2
        # rotations about a and b: dX = r sinθ n and -r cosθ n
        rg = ri * (gX0 * n[0] + gX1 * n[1] + gX2 * n[2])
        J[i, 3] = rg * (w0 * b[0] + w1 * b[1] + w2 * b[2])
        J[i, 4] = rg * -(w0 * a[0] + w1 * a[1] + w2 * a[2])
        J[i, 5] = gX0 * w0 + gX1 * w1 + gX2 * w2
        if npar > 6:
            J[i, 6] = -kind[i] * J[i, 5]
    return rv, wd


@kernel
def jtj_k(J, rv):
    """(JᵀJ (P, P), Jᵀrv (P,)) of a Jacobian (M, P)."""
    npar = J.shape[1]
    H = np.zeros((npar, npar))
    gr = np.zeros(npar)
    for i in range(J.shape[0]):
        for p in range(npar):
            jp = J[i, p]
            gr[p] += jp * rv[i]
            for q in range(p, npar):
                H[p, q] += jp * J[i, q]
    for p in range(npar):
        for q in range(p):
            H[p, q] = H[q, p]
    return H, gr


@kernel
def arc_inflation_k(rv, th, view, nv, sigma, bins):
    """:func:`stereodist.geometry.rim.arc_inflation` of stacked views (``view`` (M,)
    the view of each point, or its group: view and edge kind, ``nv`` groups)."""
    k = np.zeros(nv * bins)
    ssum = np.zeros(nv * bins)
    two_pi = 2 * np.pi
    for i in range(len(rv)):
        bi = int(np.floor(np.mod(th[i], two_pi) / two_pi * bins)) % bins + view[i] * bins
        k[bi] += 1.0
        ssum[bi] += rv[i]
    num, cnt = 0.0, 0
    for bi in range(nv * bins):
        if k[bi] >= 3:
            num += ssum[bi] ** 2 / k[bi]
            cnt += 1
    if cnt == 0 or sigma <= 0:
        return 1.0
    return max(1.0, num / cnt / sigma**2)


@kernel
def fit_k(
    u, g, view, Ps, c0, n0, r0, has_prior, rp, sr, iterations, floor, correlation, tol, arc_bins
):
    """The joint fit (:func:`stereodist.geometry.rim.fit_circle_two_views`) on stacked
    views. Returns (ok, centre (3,), normal (3,), radius, cov6 (6, 6), residuals (M,),
    angles (M,), σ_edge, rms, iterations)."""
    out = fit_ring_k(
        u, g, view, np.zeros(len(u), np.intp), 1, Ps, c0, n0, r0, 0.0, 6, has_prior, rp, sr,
        iterations, floor, correlation, tol, arc_bins,
    )  # fmt: skip
    ok, c, n, r, _w, cov, rv, th, sig, rms, it = out
    return ok, c, n, r, cov, rv, th, sig, rms, it


@kernel
def fit_ring_k(
    u, g, view, kind, nk, Ps, c0, n0, r0, w0, npar, has_prior, rp, sr, iterations, floor,
    correlation, tol, arc_bins,
):  # fmt: skip
    """The joint fit of a circle (``npar`` 6: centre, the normal's two rotations,
    radius) or of the lip's two concentric circles of one plane (``npar`` 7: also the
    width ``w``: points of ``kind`` 1 are on the circle of radius r - w; ``nk`` = 2):
    Gauss-Newton with Levenberg damping on the raw-px residuals along the profiles,
    an optional prior ``rp`` ± ``sr`` on the (outer) radius, the covariance from
    σ² (JᵀJ)⁻¹ (σ the edge noise, floored, inflated by ``correlation`` and by errors
    shared along arcs, per view and edge kind). Returns (ok, centre (3,), normal (3,),
    radius, w, cov (npar, npar), residuals (M,), angles (M,), σ_edge, rms,
    iterations)."""
    m = len(u)
    nv = Ps.shape[0]
    grp = np.empty(m, np.intp)
    for i in range(m):
        grp[i] = view[i] + nv * kind[i]
    cov = np.zeros((npar, npar))
    c = c0.copy()
    n = n0 / np.sqrt(n0[0] * n0[0] + n0[1] * n0[1] + n0[2] * n0[2])
    if n[0] * c[0] + n[1] * c[1] + n[2] * c[2] > 0:  # towards the cameras
        n = -n
    r = r0
    w = w0
    lam = 1e-6
    it = 0
    J = np.empty((m, npar))
    J2 = np.empty((m, npar))
    rv, wd = ring_residuals_jac_k(u, g, view, kind, Ps, c, n, r, w, J)
    a, b = basis_k(n)
    ss = rv @ rv
    dof = max(m - npar, 1)
    sig = max(np.sqrt(ss / dof), floor)
    w_prior = 1.0 / sr**2 if has_prior else 0.0
    cost = ss / sig**2 + (((r - rp) / sr) ** 2 if has_prior else 0.0)
    d = np.zeros(npar)
    for it in range(1, iterations + 1):
        s2 = sig**2
        H, grad = jtj_k(J, rv)
        H /= s2
        grad /= s2
        if has_prior:
            H[5, 5] += w_prior
            grad[5] += (r - rp) * w_prior
        accepted = False
        for _ in range(8):
            A = H.copy()
            for k in range(npar):
                A[k, k] += lam * (H[k, k] + 1e-12)
            L, ok = cholesky_k(A)
            if not ok:
                return False, c, n, r, w, cov, rv, rv, 0.0, 0.0, it
            d = cholesky_solve_k(L, -grad)
            # converged: the step is tiny, or it would lower χ² by < 1e-3
            if np.abs(d).max() < tol or 0.5 * (d @ (H @ d)) < 1e-3:
                break
            c2 = c + d[:3]
            n2 = rotate_k(n, d[3] * a + d[4] * b)
            r2 = r + d[5]
            w2 = w + d[6] if npar > 6 else w
            rv2, wd2 = ring_residuals_jac_k(u, g, view, kind, Ps, c2, n2, r2, w2, J2)
            ss2 = rv2 @ rv2
            cost2 = ss2 / s2 + (((r2 - rp) / sr) ** 2 if has_prior else 0.0)
            if cost2 <= cost * (1 + 1e-12):
                accepted = True
                c, n, r, w = c2, n2, r2, w2
                rv, wd, ss = rv2, wd2, ss2
                J, J2 = J2, J
                a, b = basis_k(n)
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        if not accepted:
            break
        sig = max(np.sqrt(ss / dof), floor)
        cost = ss / sig**2 + (((r - rp) / sr) ** 2 if has_prior else 0.0)
        if np.abs(d).max() < tol:
            break
    th = np.empty(m)
    for i in range(m):
        th[i] = np.arctan2(
            wd[i, 0] * b[0] + wd[i, 1] * b[1] + wd[i, 2] * b[2],
            wd[i, 0] * a[0] + wd[i, 1] * a[1] + wd[i, 2] * a[2],
        )
    if not (c[2] > 0 and r > 0):
        return False, c, n, r, w, cov, rv, th, 0.0, 0.0, it
    rms = np.sqrt(ss / m)
    sig = max(np.sqrt(ss / dof), floor)
    vif = correlation
    if arc_bins > 0:
        vif = max(vif, arc_inflation_k(rv, th, grp, nv * nk, sig, arc_bins))
    H, _ = jtj_k(J, rv)
    H /= sig**2 * vif
    if has_prior:
        H[5, 5] += w_prior
    L, ok = cholesky_k(H)
    if not ok:
        return False, c, n, r, w, cov, rv, th, 0.0, 0.0, it
    e = np.zeros(npar)
    for k in range(npar):
        e[k] = 1.0
        cov[:, k] = cholesky_solve_k(L, e)
        e[k] = 0.0
    if not np.all(np.isfinite(cov)):
        return False, c, n, r, w, cov, rv, th, 0.0, 0.0, it
    return True, c, n, r, w, cov, rv, th, sig * np.sqrt(vif), rms, it


@kernel
def circle_cov7_k(cov6, n, R):
    """:func:`stereodist.geometry.rim.circle_cov7` of a unit normal ``n`` (3,) and a rotation ``R`` (3, 3)."""
    a, b = basis_k(n)
    G = np.zeros((7, 6))
    for i in range(3):
        for j in range(3):
            G[i, j] = R[i, j]
        # d n / d(rotation about a) = a × n = -b; about b: b × n = a
        G[3 + i, 3] = -(R[i, 0] * b[0] + R[i, 1] * b[1] + R[i, 2] * b[2])
        G[3 + i, 4] = R[i, 0] * a[0] + R[i, 1] * a[1] + R[i, 2] * a[2]
    G[6, 5] = 1.0
    C = G @ cov6 @ G.T
    return 0.5 * (C + C.T)


@kernel
def fit_outliers_k(u, g, view, Ps, c0, n0, r0, has_prior, rp, sr):
    """The target's fit of stacked edge points (``fit_circle_two_views``' kernel):
    fit, drop outliers (> max(3.5 MAD σ, 0.3 px)) and whole arcs whose edges are all
    shifted (the rim against a textured face or a lip: errors that do not average
    out), and fit again from the first fit when an arc went or more than a few points
    of a view (a lone outlier among ~200 moves the fit by < 0.1 σ). Returns (the fit's
    output, the points per view it used (V,))."""
    out, sizes, _keep = fit_ring_outliers_k(
        u, g, view, np.zeros(len(u), np.intp), 1, Ps, c0, n0, r0, 0.0, 6, has_prior, rp, sr
    )
    ok, c, n, r, _w, cov, rv, th, sig, rms, it = out
    return (ok, c, n, r, cov, rv, th, sig, rms, it), sizes


@kernel
def fit_ring_outliers_k(u, g, view, kind, nk, Ps, c0, n0, r0, w0, npar, has_prior, rp, sr):
    """:func:`fit_outliers_k` of :func:`fit_ring_k` (arcs per view and edge kind).
    Returns (the fit's output, the points per view it used (V,), which points (M,))."""
    nv = Ps.shape[0]
    out = fit_ring_k(
        u, g, view, kind, nk, Ps, c0, n0, r0, w0, npar, has_prior, rp, sr, 10,
        EDGE_SIGMA_FLOOR_PX, EDGE_CORRELATION, 1e-4, ARC_BINS,
    )  # fmt: skip
    sizes = np.zeros(nv, np.intp)
    for i in range(len(view)):
        sizes[view[i]] += 1
    every = np.ones(len(view), np.bool_)
    if not out[0]:
        return out, sizes, every
    res, th = out[6], out[7]
    m = len(res)
    mad = 1.4826 * np.median(np.abs(res))
    thr = max(3.5 * mad, 0.3)
    keep = np.abs(res) < thr
    ng = nv * nk
    nb = ARC_BINS * ng
    cnt = np.zeros(nb)
    tot = np.zeros(nb)
    b = np.empty(m, np.intp)
    two_pi = 2 * np.pi
    for i in range(m):
        b[i] = int(np.floor(np.mod(th[i], two_pi) / two_pi * ARC_BINS)) % ARC_BINS
        b[i] += (view[i] + nv * kind[i]) * ARC_BINS
        if keep[i]:
            cnt[b[i]] += 1.0
            tot[b[i]] += res[i]
    bad_arc = np.zeros(nb, np.bool_)
    any_bad = False
    for k in range(nb):
        mean = tot[k] / max(cnt[k], 1.0)
        lim = max(ARC_BIAS_PX, 3.5 * mad / np.sqrt(max(cnt[k], 1.0)))
        bad_arc[k] = cnt[k] >= 3 and abs(mean) > lim
        any_bad = any_bad or bad_arc[k]
    dropped = np.zeros(nv, np.intp)
    for i in range(m):
        if bad_arc[b[i]]:
            keep[i] = False
        if not keep[i]:
            dropped[view[i]] += 1
    changed = any_bad
    for k in range(nv):
        changed = changed or dropped[k] > max(2.0, 0.02 * sizes[k])
    if not changed:
        return out, sizes, every
    idx = np.flatnonzero(keep)
    out2 = fit_ring_k(
        u[idx], g[idx], view[idx], kind[idx], nk, Ps, out[1], out[2], out[3], out[4], npar,
        has_prior, rp, sr, 10, EDGE_SIGMA_FLOOR_PX, EDGE_CORRELATION, 1e-5, ARC_BINS,
    )  # fmt: skip
    if not out2[0]:
        return out, sizes, every
    return out2, sizes - dropped, keep


@kernel
def _inverse_k(H):
    """(the inverse of a symmetric positive definite (k, k) ``H``, ok)."""
    m = H.shape[0]
    out = np.zeros((m, m))
    L, ok = cholesky_k(H)
    if not ok:
        return out, False
    e = np.zeros(m)
    for k in range(m):
        e[k] = 1.0
        out[:, k] = cholesky_solve_k(L, e)
        e[k] = 0.0
    return out, True


@kernel
def halves_k(u, g, view, Ps, c, n, r, sig, has_prior, sr, min_points):
    """Do the near and far halves of a fitted circle (c, n, r) tell the same circle?
    The points (``u``, ``g``, ``view``; outliers beyond max(3.5 MAD σ, 0.3 px) left
    out) are split by the side of the centre their circle point lies on as seen from
    their view's camera (toward it: the near half); each half's fit is, to first
    order, one Gauss-Newton step of its points alone from the joint fit (σ ``sig``,
    the radius prior ``sr`` if ``has_prior``). Returns (ok (both halves have
    ``min_points``), their difference's Mahalanobis distance² over the sum of their
    covariances per parameter (~1 when one circle explains both), the difference
    (6,))."""
    m = len(u)
    J = np.empty((m, 6))
    kind = np.zeros(m, np.intp)
    rv, wd = ring_residuals_jac_k(u, g, view, kind, Ps, c, n, r, 0.0, J)
    d6 = np.zeros(6)
    mad = 1.4826 * np.median(np.abs(rv))
    thr = max(3.5 * mad, 0.3)
    s2 = max(sig, 1e-3) ** 2
    steps = np.zeros((2, 6))
    covs = np.zeros((2, 6, 6))
    # both halves in one pass over the points (each half's sums in the points' order;
    # JᵀJ's upper triangle, mirrored: the same products, so the same numbers)
    Hs = np.zeros((2, 6, 6))
    grs = np.zeros((2, 6))
    cnts = np.zeros(2, np.intp)
    for i in range(m):
        if not abs(rv[i]) < thr:
            continue
        P = Ps[view[i]]
        C0 = -P[0, 3] / P[0, 0]
        C1 = -P[1, 3] / P[1, 1]
        near = (C0 - c[0]) * wd[i, 0] + (C1 - c[1]) * wd[i, 1] - c[2] * wd[i, 2] > 0
        h = 0 if near else 1
        cnts[h] += 1
        for p in range(6):
            jp = J[i, p]
            grs[h, p] += jp * rv[i] / s2
            for q in range(p, 6):
                Hs[h, p, q] += jp * J[i, q] / s2
    for h in range(2):
        if cnts[h] < min_points:
            return False, 0.0, d6
    for h in range(2):
        H = Hs[h]
        for p in range(6):
            for q in range(p):
                H[p, q] = H[q, p]
        gr = grs[h]
        if has_prior:
            H[5, 5] += 1.0 / sr**2
        Hi, ok = _inverse_k(H)
        if not ok:
            return False, 0.0, d6
        covs[h] = Hi
        for p in range(6):
            acc = 0.0
            for q in range(6):
                acc -= Hi[p, q] * gr[q]
            steps[h, p] = acc
    for p in range(6):
        d6[p] = steps[0, p] - steps[1, p]
    S = covs[0] + covs[1]
    Si, ok = _inverse_k(0.5 * (S + S.T))
    if not ok:
        return False, 0.0, d6
    m2 = 0.0
    for p in range(6):
        for q in range(6):
            m2 += d6[p] * Si[p, q] * d6[q]
    return True, m2 / 6.0, d6


@kernel
def circle_to_frame_l_k(c, n, cov6, R1, Ps, f, b, bias):
    """The observation's numbers from a fit in L' (centre c (3,), normal n (3,),
    cov6 (6, 6)): (centre (3,) and normal (3,) in frame L, the (7, 7) covariance
    over (centre, normal, radius) in frame L with the floor of the edge locator's
    systematic error added, the centre's rectified pixels (2,) in each view, the
    centre's lateral σ in px, its 3D σ in mm).

    The floor: an edge bias of ``bias`` px (the target's EDGE_BIAS_PX) that does not average out
    over the rim (a thin rim whose inner edge is within the level window, a weak
    step against the cup's own wall) moves the centre by ``b Z / f`` sideways and
    ``b Z² / (f B)`` in depth and the radius by ``b Z / f``. Measured on the
    simulator's ray-cast cup (docs/cup-rim.md): without it the centre's σ was 1.5-2x
    too small at 200-250 mm."""
    R1T = np.ascontiguousarray(R1.T)
    cL = R1T @ c
    nL = R1T @ n
    nn = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    cov7 = circle_cov7_k(cov6, nn, R1T)
    z = max(c[2], 1.0)
    lat = bias * z / f
    dep = bias * z * z / (f * b)
    D = np.zeros((3, 3))
    D[0, 0] = lat * lat
    D[1, 1] = lat * lat
    D[2, 2] = dep * dep
    cov7[:3, :3] += R1T @ D @ R1T.T
    cov7[6, 6] += lat * lat
    rect = np.empty((2, 2))
    for v in range(2):
        P = Ps[v]
        h0 = P[0, 0] * c[0] + P[0, 1] * c[1] + P[0, 2] * c[2] + P[0, 3]
        h1 = P[1, 0] * c[0] + P[1, 1] * c[1] + P[1, 2] * c[2] + P[1, 3]
        h2 = P[2, 0] * c[0] + P[2, 1] * c[1] + P[2, 2] * c[2] + P[2, 3]
        rect[v, 0] = h0 / h2
        rect[v, 1] = h1 / h2
    s_c = np.sqrt(max(cov7[0, 0] + cov7[1, 1], 0.0) / 2)
    sig_c = np.sqrt(max(cov7[0, 0] + cov7[1, 1] + cov7[2, 2], 0.0))
    return cL, nL, cov7, rect[0].copy(), rect[1].copy(), f * s_c / max(c[2], 1e-9), sig_c


# ----------------------------------------------------------------------- projection
@kernel
def project_into_k(X, lens, out, row):
    """Distorted pixels of points ``X`` (N, 3) of a camera's frame into ``out[row:row
    + N]`` (NaN at or behind the camera): ``cv2.projectPoints``' model (rvec = tvec =
    0) through the camera's lens vector ``lens`` (37,)
    (:func:`stereodist.geometry.lens_kernels.lens_vector`)."""
    for i in range(X.shape[0]):
        Z = X[i, 2]
        if not Z > 0:
            out[row + i, 0] = np.nan
            out[row + i, 1] = np.nan
            continue
        z = 1.0 / Z
        out[row + i, 0], out[row + i, 1] = project_normalised_k(lens, X[i, 0] * z, X[i, 1] * z)


@kernel
def raw_pixels_k(Xp, cams):
    """L' points (N, 3) -> raw pixels (N, 2) left, (N, 2) right (NaN behind a camera);
    ``cams`` the rig's tuple (module docstring)."""
    R1, R, T, lens_l, lens_r = cams
    n = Xp.shape[0]
    XL = np.empty((n, 3))
    XR = np.empty((n, 3))
    for i in range(n):
        for j in range(3):  # x_L = R1ᵀ x'
            XL[i, j] = Xp[i, 0] * R1[0, j] + Xp[i, 1] * R1[1, j] + Xp[i, 2] * R1[2, j]
        for j in range(3):
            XR[i, j] = XL[i, 0] * R[j, 0] + XL[i, 1] * R[j, 1] + XL[i, 2] * R[j, 2] + T[j]
    ql = np.empty((n, 2))
    qr = np.empty((n, 2))
    project_into_k(XL, lens_l, ql, 0)
    project_into_k(XR, lens_r, qr, 0)
    return ql, qr
