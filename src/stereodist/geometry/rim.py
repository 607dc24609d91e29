"""A 3D circle (a cup's rim) from its edge points in two rectified views.

Pure functions on arrays. The working frame is the rectified left frame ``L'``
(``x_L' = R1 @ x_L``) of a Bouguet rectification: both rectified cameras share its
orientation, the left one projects with ``P1`` and the right one with ``P2`` (3, 4),
so the right camera's centre is ``(-P2[0, 3] / P2[0, 0], 0, 0)`` in ``L'``.

Two steps:

1. :func:`conic_pose`: the initial pose from the two conics. Each view's edge points
   (rectified = undistorted pixels) give an exact conic of the circle's image; its
   cone yields two candidate plane normals per view (:func:`disc_normals`); the pair of
   candidates that agree across the views is the normal; the image of the circle's
   centre in each view is the pole of the plane's vanishing line (``C⁻¹ n``), and
   those two true centre images (not the ellipse centres) are triangulated. The radius
   is the median distance from that centre of the left edge rays cut with the plane.
2. :func:`fit_circle_two_views`: the joint fit of (centre, normal, radius) that
   minimises the reprojection error of every edge point of both views, measured in
   *raw* pixels along the edge's profile direction: for a raw edge point ``e`` with
   unit profile direction ``m`` (raw px) the residual is ``mᵀ (proj_raw(X) - e)``, and
   to first order ``= gᵀ (proj_rect(X) - u)`` with ``u`` the rectified edge point and
   ``g = Dᵀ m``, ``D = d raw / d rect`` at ``u``. Each edge point keeps the angle
   ``θ`` of its circle point (the edge ray cut with the current plane, updated every
   iteration); a residual along the profile is blind to ``θ`` to first order.
   Gauss-Newton with Levenberg damping on 6 parameters: centre (3), a rotation of
   the normal about the two in-plane axes (2), radius (1); an optional radius prior
   ``R ± σ_R`` adds one residual. The covariance is ``σ² (JᵀJ)⁻¹`` with ``σ`` the
   edge noise (from the residuals, with a floor), mapped to the (7, 7) covariance over
   (centre, normal, radius) that :class:`~stereodist.geometry.primitives.Circle3D`
   carries.

Degenerate input (too few points, a conic that is not an ellipse, a plane seen
edge-on) returns None; no exception in the hot path. The joint fit, the circle points
and the covariance mapping are compiled kernels (:mod:`stereodist.jit`; ``_fit_k``,
``_circle_points_k``, ``_circle_cov7_k``: one call per fit instead of ~30 numpy calls
per evaluation), checked against the numpy implementation they replaced in
tests/geometry/test_rim_jit.py; :func:`warm_kernels` compiles them.

SYNOPSIS
    >>> import numpy as np
    >>> P1 = np.array([[350.0, 0, 320, 0], [0, 350, 240, 0], [0, 0, 1, 0]])
    >>> P2 = P1.copy(); P2[0, 3] = -350.0 * 60
    >>> c, n, r = np.array([5.0, 10, 150]), np.array([0, -np.sin(0.5), -np.cos(0.5)]), 40.0
    >>> X = circle_points(c, n, r, np.linspace(0, 2 * np.pi, 90, endpoint=False))
    >>> uL, uR = project_rect(P1, X), project_rect(P2, X)
    >>> pose = conic_pose(uL, uR, P1, P2)
    >>> np.round(pose[0], 6).tolist(), round(pose[2], 6)
    ([5.0, 10.0, 150.0], 40.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.conic import disc_normals, fit_ellipse
from stereodist.geometry.conic import warm_kernels as conic_warm_kernels
from stereodist.jit import kernel, warm

__all__ = [
    "RimFit",
    "StackedViews",
    "arc_inflation",
    "circle_cov7",
    "circle_points",
    "conic_pose",
    "fit_circle_two_views",
    "plane_basis",
    "project_rect",
    "ray_angles",
    "warm_kernels",
]

# Smallest edge noise (raw px, along the profile) the covariance assumes: the edge
# locator's own error on noise-free renders (measured: docs/cup-rim.md).
EDGE_SIGMA_FLOOR_PX = 0.03


def plane_basis(n: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors ``a``, ``b`` with ``a × b = n`` spanning the plane ⊥ ``n`` (3,)."""
    n = np.asarray(n, np.float64)
    return _basis_k(n / np.linalg.norm(n))


def circle_points(
    centre: ArrayLike, normal: ArrayLike, radius: float, theta: ArrayLike
) -> NDArray[np.float64]:
    """(N, 3) points ``c + r (cos θ a + sin θ b)`` of a 3D circle at angles ``θ`` (N,)
    (``a``, ``b`` from :func:`plane_basis`)."""
    n = np.asarray(normal, np.float64)
    th = np.ascontiguousarray(theta, np.float64).reshape(-1)
    return _circle_points_k(
        np.asarray(centre, np.float64), n / np.linalg.norm(n), float(radius), th
    )


def project_rect(P: ArrayLike, X: ArrayLike) -> NDArray[np.float64]:
    """(N, 3) points in ``L'`` -> (N, 2) pixels of the rectified camera ``P`` (3, 4)."""
    P = np.asarray(P, np.float64)
    X = np.asarray(X, np.float64)
    h = X @ P[:, :3].T + P[:, 3]
    return h[:, :2] / h[:, 2:3]


def _camera_centre(P: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([-P[0, 3] / P[0, 0], -P[1, 3] / P[1, 1], 0.0])


def _rays(P: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    d = np.empty((len(u), 3))
    d[:, 0] = (u[:, 0] - P[0, 2]) / P[0, 0]
    d[:, 1] = (u[:, 1] - P[1, 2]) / P[1, 1]
    d[:, 2] = 1.0
    return d


def ray_angles(
    P: ArrayLike, u: ArrayLike, centre: ArrayLike, normal: ArrayLike
) -> NDArray[np.float64]:
    """Angles θ (N,) (basis of :func:`plane_basis`) where the rays of rectified pixels
    ``u`` (N, 2) of camera ``P`` cut the circle's plane; NaN for rays parallel to it."""
    P = np.asarray(P, np.float64)
    c = np.asarray(centre, np.float64)
    n = np.asarray(normal, np.float64)
    a, b = plane_basis(n)
    C = _camera_centre(P)
    d = _rays(P, np.asarray(u, np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((c - C) @ n) / (d @ n)
    v = C + s[:, None] * d - c
    return np.arctan2(v @ b, v @ a)


def _conic(u: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) conic of rectified points ``u`` on the normalised plane of camera ``P``."""
    q = np.empty_like(u)
    q[:, 0] = (u[:, 0] - P[0, 2]) / P[0, 0]
    q[:, 1] = (u[:, 1] - P[1, 2]) / P[1, 1]
    A, B, C, D, E, F = fit_ellipse(q)
    return np.array([[A, B / 2, D / 2], [B / 2, C, E / 2], [D / 2, E / 2, F]])


def conic_pose(
    u_left: ArrayLike, u_right: ArrayLike, P1: ArrayLike, P2: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
    """Initial 3D circle from its two conics (see the module docstring, step 1).

    ARGUMENTS
        u_left, u_right: (N, 2), (M, 2) rectified pixels on the circle's outline
            (N, M >= 5; any arc, but a short arc gives a poor start).
        P1, P2: (3, 4) rectified projections.

    RETURNED VALUE
        (centre (3,), unit normal (3,) towards the cameras, radius) in ``L'`` (mm), or
        None when a conic is not an ellipse or the centre is not in front.
    """
    uL = np.asarray(u_left, np.float64).reshape(-1, 2)
    uR = np.asarray(u_right, np.float64).reshape(-1, 2)
    P1 = np.asarray(P1, np.float64)
    P2 = np.asarray(P2, np.float64)
    if len(uL) < 5 or len(uR) < 5:
        return None
    CL, CR = _conic(uL, P1), _conic(uR, P2)
    if not (np.all(np.isfinite(CL)) and np.all(np.isfinite(CR))):
        return None
    nL, nR = disc_normals(CL), disc_normals(CR)
    if not (np.all(np.isfinite(nL)) and np.all(np.isfinite(nR))):
        return None
    dots = nL @ nR.T
    i, j = np.unravel_index(np.argmax(dots), dots.shape)
    n = nL[i] + nR[j]
    n /= np.linalg.norm(n)
    cents = []
    for C, P in ((CL, P1), (CR, P2)):
        ok, x = cv2.solve(C, n.reshape(3, 1), flags=cv2.DECOMP_LU)
        if not ok or abs(x[2, 0]) < 1e-15:
            return None
        x = x.ravel() / x[2, 0]
        cents.append(np.array([P[0, 0] * x[0] + P[0, 2], P[1, 1] * x[1] + P[1, 2]]))
    (xl, yl), (xr, yr) = cents
    disp = xl - xr + (P2[0, 2] - P1[0, 2])
    f = P1[0, 0]
    bx = -P2[0, 3] / P2[0, 0]  # right camera centre x in L' (the baseline, mm)
    if not disp > 0:
        return None
    Z = f * bx / disp
    y = 0.5 * (yl + yr)
    c = np.array([(xl - P1[0, 2]) * Z / f, (y - P1[1, 2]) * Z / P1[1, 1], Z])
    th = ray_angles(P1, uL, c, n)
    if not np.all(np.isfinite(th)):
        return None
    C0 = _camera_centre(P1)
    d = _rays(P1, uL)
    s = ((c - C0) @ n) / (d @ n)
    r = float(np.median(np.linalg.norm(C0 + s[:, None] * d - c, axis=1)))
    if n @ c > 0:
        n = -n
    return c, n, r


@dataclass(frozen=True)
class RimFit:
    """Result of :func:`fit_circle_two_views` (frame ``L'``, mm).

    centre (3,), normal (3,) (unit, towards the cameras), radius; cov6 (6, 6) over
    (centre, rotation of the normal about ``a`` and ``b``, radius) and cov7 (7, 7) over
    (centre, normal, radius); residuals_px: per view (M_v,) raw-px residuals along the
    profiles; theta: per view (M_v,) angles of the edge points on the circle;
    sigma_edge_px: the edge noise the covariance assumes; rms_px: the residuals' rms;
    iterations: Gauss-Newton steps taken.
    """

    centre: NDArray[np.float64]
    normal: NDArray[np.float64]
    radius: float
    cov6: NDArray[np.float64]
    residuals_px: tuple[NDArray[np.float64], ...]
    theta: tuple[NDArray[np.float64], ...]
    sigma_edge_px: float
    rms_px: float
    iterations: int

    @property
    def cov7(self) -> NDArray[np.float64]:
        """(7, 7) covariance over (centre, normal, radius) in ``L'`` (computed on use:
        most fits of a pair are intermediate)."""
        return circle_cov7(self.cov6, self.normal)


# ------------------------------------------------------------------ compiled kernels
# The joint fit's per-pair work (residuals, Jacobian, Levenberg steps, covariance) as
# one compiled call (stereodist.jit): in numpy it was ~30 small calls per evaluation.


@kernel
def _basis_k(n):
    """(a, b) of :func:`plane_basis` for a unit ``n`` (3,)."""
    h = np.zeros(3)
    if abs(n[0]) < 0.9:
        h[0] = 1.0
    else:
        h[1] = 1.0
    hn = h[0] * n[0] + h[1] * n[1] + h[2] * n[2]
    a = h - hn * n
    a /= np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    b = np.empty(3)
    b[0] = n[1] * a[2] - n[2] * a[1]
    b[1] = n[2] * a[0] - n[0] * a[2]
    b[2] = n[0] * a[1] - n[1] * a[0]
    return a, b


@kernel
def _circle_points_k(c, n, r, th):
    """(N, 3) points of the circle (c (3,), unit n (3,), r) at angles th (N,)."""
    a, b = _basis_k(n)
    out = np.empty((len(th), 3))
    for i in range(len(th)):
        ct = r * np.cos(th[i])
        st = r * np.sin(th[i])
        for k in range(3):
            out[i, k] = c[k] + ct * a[k] + st * b[k]
    return out


@kernel
def _rotate_k(n, w):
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
def _cholesky_k(A):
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
def _cholesky_solve_k(L, b):
    """x (k,) of ``L Lᵀ x = b`` with ``L`` from :func:`_cholesky_k`."""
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
def _residuals_jac_k(u, g, view, Ps, c, n, r, J):
    """Residuals (M,) and in-plane unit directions (M, 3) of the edge points' circle
    points, the Jacobian (M, 6) written into ``J`` (see :func:`fit_circle_two_views`):
    ``u``, ``g`` (M, 2), ``view`` (M,) the view of each point, ``Ps`` (V, 3, 4)."""
    m = len(u)
    rv = np.empty(m)
    w = np.empty((m, 3))
    a, b = _basis_k(n)
    cn = c[0] * n[0] + c[1] * n[1] + c[2] * n[2]
    for i in range(m):
        P = Ps[view[i]]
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
        w[i, 0], w[i, 1], w[i, 2] = w0, w1, w2
        X0, X1, X2 = c[0] + r * w0, c[1] + r * w1, c[2] + r * w2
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
        rg = r * (gX0 * n[0] + gX1 * n[1] + gX2 * n[2])
        J[i, 3] = rg * (w0 * b[0] + w1 * b[1] + w2 * b[2])
        J[i, 4] = rg * -(w0 * a[0] + w1 * a[1] + w2 * a[2])
        J[i, 5] = gX0 * w0 + gX1 * w1 + gX2 * w2
    return rv, w


@kernel
def _jtj_k(J, rv):
    """(JᵀJ (6, 6), Jᵀrv (6,))."""
    H = np.zeros((6, 6))
    gr = np.zeros(6)
    for i in range(J.shape[0]):
        for p in range(6):
            jp = J[i, p]
            gr[p] += jp * rv[i]
            for q in range(p, 6):
                H[p, q] += jp * J[i, q]
    for p in range(6):
        for q in range(p):
            H[p, q] = H[q, p]
    return H, gr


@kernel
def _arc_inflation_k(rv, th, view, nv, sigma, bins):
    """:func:`arc_inflation` of stacked views (``view`` (M,) the view of each point)."""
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
def _fit_k(
    u, g, view, Ps, c0, n0, r0, has_prior, rp, sr, iterations, floor, correlation, tol, arc_bins
):
    """The joint fit (:func:`fit_circle_two_views`) on stacked views. Returns (ok,
    centre (3,), normal (3,), radius, cov6 (6, 6), residuals (M,), angles (M,),
    σ_edge, rms, iterations)."""
    m = len(u)
    nv = Ps.shape[0]
    cov6 = np.zeros((6, 6))
    c = c0.copy()
    n = n0 / np.sqrt(n0[0] * n0[0] + n0[1] * n0[1] + n0[2] * n0[2])
    if n[0] * c[0] + n[1] * c[1] + n[2] * c[2] > 0:  # towards the cameras
        n = -n
    r = r0
    lam = 1e-6
    it = 0
    J = np.empty((m, 6))
    J2 = np.empty((m, 6))
    rv, w = _residuals_jac_k(u, g, view, Ps, c, n, r, J)
    a, b = _basis_k(n)
    ss = rv @ rv
    dof = max(m - 6, 1)
    sig = max(np.sqrt(ss / dof), floor)
    w_prior = 1.0 / sr**2 if has_prior else 0.0
    cost = ss / sig**2 + (((r - rp) / sr) ** 2 if has_prior else 0.0)
    d = np.zeros(6)
    for it in range(1, iterations + 1):
        s2 = sig**2
        H, grad = _jtj_k(J, rv)
        H /= s2
        grad /= s2
        if has_prior:
            H[5, 5] += w_prior
            grad[5] += (r - rp) * w_prior
        accepted = False
        for _ in range(8):
            A = H.copy()
            for k in range(6):
                A[k, k] += lam * (H[k, k] + 1e-12)
            L, ok = _cholesky_k(A)
            if not ok:
                return False, c, n, r, cov6, rv, rv, 0.0, 0.0, it
            d = _cholesky_solve_k(L, -grad)
            # converged: the step is tiny, or it would lower χ² by < 1e-3
            if np.abs(d).max() < tol or 0.5 * (d @ (H @ d)) < 1e-3:
                break
            c2 = c + d[:3]
            n2 = _rotate_k(n, d[3] * a + d[4] * b)
            r2 = r + d[5]
            rv2, w2 = _residuals_jac_k(u, g, view, Ps, c2, n2, r2, J2)
            ss2 = rv2 @ rv2
            cost2 = ss2 / s2 + (((r2 - rp) / sr) ** 2 if has_prior else 0.0)
            if cost2 <= cost * (1 + 1e-12):
                accepted = True
                c, n, r = c2, n2, r2
                rv, w, ss = rv2, w2, ss2
                J, J2 = J2, J
                a, b = _basis_k(n)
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
            w[i, 0] * b[0] + w[i, 1] * b[1] + w[i, 2] * b[2],
            w[i, 0] * a[0] + w[i, 1] * a[1] + w[i, 2] * a[2],
        )
    if not (c[2] > 0 and r > 0):
        return False, c, n, r, cov6, rv, th, 0.0, 0.0, it
    rms = np.sqrt(ss / m)
    sig = max(np.sqrt(ss / dof), floor)
    vif = correlation
    if arc_bins > 0:
        vif = max(vif, _arc_inflation_k(rv, th, view, nv, sig, arc_bins))
    H, _ = _jtj_k(J, rv)
    H /= sig**2 * vif
    if has_prior:
        H[5, 5] += w_prior
    L, ok = _cholesky_k(H)
    if not ok:
        return False, c, n, r, cov6, rv, th, 0.0, 0.0, it
    e = np.zeros(6)
    for k in range(6):
        e[k] = 1.0
        cov6[:, k] = _cholesky_solve_k(L, e)
        e[k] = 0.0
    if not np.all(np.isfinite(cov6)):
        return False, c, n, r, cov6, rv, th, 0.0, 0.0, it
    return True, c, n, r, cov6, rv, th, sig * np.sqrt(vif), rms, it


class StackedViews:
    """The edge points of several views stacked as :func:`fit_circle_two_views` needs
    them (built once; :meth:`subset` for a refit without some points).

    ARGUMENTS
        views: per view ``(u (M, 2), g (M, 2), P (3, 4))`` as for
            :func:`fit_circle_two_views`.

    Attributes: ``u``, ``g`` (M, 2) stacked, ``view`` (M,) the view of each point,
    ``Ps`` (V, 3, 4), ``nv`` = V, ``sizes`` (points per view).
    """

    def __init__(self, views) -> None:
        us, gs, idx, Ps = [], [], [], []
        for k, (u, g, P) in enumerate(views):
            u = np.asarray(u, np.float64).reshape(-1, 2)
            us.append(u)
            gs.append(np.asarray(g, np.float64).reshape(-1, 2))
            Ps.append(np.asarray(P, np.float64))
            idx.append(np.full(len(u), k, np.intp))
        self.nv = len(views)
        self.Ps = np.ascontiguousarray(np.stack(Ps))
        self.sizes = [len(u) for u in us]
        self.view = np.concatenate(idx)
        self.u = np.ascontiguousarray(np.concatenate(us))
        self.g = np.ascontiguousarray(np.concatenate(gs))

    @classmethod
    def stacked(
        cls,
        u: NDArray[np.float64],
        g: NDArray[np.float64],
        view: NDArray[np.intp],
        Ps: NDArray[np.float64],
        sizes: list[int],
    ) -> StackedViews:
        """From arrays already stacked (``view`` sorted; ``sizes`` its counts)."""
        out = object.__new__(cls)
        out.u, out.g, out.view, out.Ps, out.sizes = u, g, view, Ps, sizes
        out.nv = len(Ps)
        return out

    def subset(self, keep: NDArray[np.bool_]) -> StackedViews:
        """The points where ``keep`` (M,) is True, in the same views."""
        view = self.view[keep]
        sizes = [int(k) for k in np.bincount(view, minlength=self.nv)]
        return StackedViews.stacked(self.u[keep], self.g[keep], view, self.Ps, sizes)


def _fit_result(sizes: list[int], out) -> RimFit | None:
    """The :class:`RimFit` of :func:`_fit_k`'s output on stacked views of ``sizes``
    points each (None if it failed)."""
    ok, c, n, r, cov6, rv, th, sig, rms, it = out
    if not ok:
        return None
    res, thetas, i = [], [], 0
    for k in sizes:
        res.append(rv[i : i + k])
        thetas.append(th[i : i + k])
        i += k
    return RimFit(
        centre=c,
        normal=n,
        radius=float(r),
        cov6=cov6,
        residuals_px=tuple(res),
        theta=tuple(thetas),
        sigma_edge_px=float(sig),
        rms_px=float(rms),
        iterations=int(it),
    )


def arc_inflation(
    residuals: tuple[NDArray[np.float64], ...],
    thetas: tuple[NDArray[np.float64], ...],
    sigma: float,
    *,
    bins: int = 12,
) -> float:
    """Variance inflation factor of errors correlated along the rim.

    The residuals of each view are grouped in ``bins`` arcs by their angle; with
    independent errors of σ the mean of an arc of ``k`` points has variance ``σ² / k``,
    so ``mean_k(k · mean²) / σ²`` is ~1; an arc whose edges are all shifted (a textured
    background, a shadow) makes it larger, by about the number of points the shift is
    shared by. Returns that ratio (≥ 1) over the arcs with ≥ 3 points.
    """
    num, cnt = 0.0, 0
    for rv, th in zip(residuals, thetas, strict=True):
        if len(rv) == 0:
            continue
        b = (np.floor(np.mod(th, 2 * np.pi) / (2 * np.pi) * bins)).astype(np.intp) % bins
        k = np.bincount(b, minlength=bins).astype(np.float64)
        ssum = np.bincount(b, weights=rv, minlength=bins)
        use = k >= 3
        num += float(np.sum(ssum[use] ** 2 / k[use]))
        cnt += int(use.sum())
    if cnt == 0 or sigma <= 0:
        return 1.0
    return max(1.0, num / cnt / sigma**2)


def circle_cov7(
    cov6: ArrayLike, normal: ArrayLike, rotation: ArrayLike | None = None
) -> NDArray[np.float64]:
    """(7, 7) covariance over (centre, normal, radius) from the (6, 6) one over
    (centre, rotation about ``a``, rotation about ``b``, radius), ``a``, ``b`` from
    :func:`plane_basis` of ``normal``; ``rotation`` (3, 3) maps the result into
    another frame (``R1.T`` for frame L)."""
    n = np.asarray(normal, np.float64)
    R = np.eye(3) if rotation is None else np.ascontiguousarray(rotation, np.float64)
    return _circle_cov7_k(np.ascontiguousarray(cov6, np.float64), n / np.linalg.norm(n), R)


@kernel
def _circle_cov7_k(cov6, n, R):
    """:func:`circle_cov7` of a unit normal ``n`` (3,) and a rotation ``R`` (3, 3)."""
    a, b = _basis_k(n)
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


def fit_circle_two_views(
    views: list[tuple[ArrayLike, ArrayLike, ArrayLike]] | StackedViews,
    init: tuple[ArrayLike, ArrayLike, float],
    *,
    radius_prior: tuple[float, float] | None = None,
    iterations: int = 10,
    sigma_floor_px: float = EDGE_SIGMA_FLOOR_PX,
    correlation: float = 1.0,
    step_tol: float = 1e-5,
    arc_bins: int | None = None,
) -> RimFit | None:
    """Joint fit of a 3D circle to edge points in two (or more) rectified views.

    ARGUMENTS
        views: per view ``(u (M, 2) rectified edge pixels, g (M, 2) residual gradients
            (raw px per rectified px along each profile, see the module docstring),
            P (3, 4) rectified projection)``, or those stacked (:class:`StackedViews`).
        init: (centre (3,), normal (3,), radius) in ``L'`` (:func:`conic_pose`).
        radius_prior: (R, σ_R) mm, or None.
        iterations: at most this many Gauss-Newton steps (stops when every
            parameter's step is below ``step_tol``, mm / rad).
        sigma_floor_px: smallest edge noise assumed (raw px).
        correlation: variance inflation for correlated neighbouring edge points
            (1: independent).
        arc_bins: if given, the inflation is at least :func:`arc_inflation` over that
            many arcs per view (errors shared along an arc: the rim against a
            textured face, a shadow), so σ stays honest when they do not average out.

    RETURNED VALUE
        :class:`RimFit`, or None (fewer than 6 points, a singular system, a circle
        behind the cameras).
    """
    sv = views if isinstance(views, StackedViews) else StackedViews(views)
    if len(sv.u) < 6:
        return None
    r0, sr = (
        (0.0, 1.0) if radius_prior is None else (float(radius_prior[0]), float(radius_prior[1]))
    )
    c0 = np.asarray(init[0], np.float64)
    n0 = np.asarray(init[1], np.float64)
    out = _fit_k(
        sv.u,
        sv.g,
        sv.view,
        sv.Ps,
        c0,
        n0,
        float(init[2]),
        radius_prior is not None,
        r0,
        sr,
        int(iterations),
        float(sigma_floor_px),
        float(correlation),
        float(step_tol),
        int(arc_bins or 0),
    )
    return _fit_result(sv.sizes, out)


def warm_kernels() -> None:
    """Compile this module's kernels now (:func:`stereodist.jit.warm`; the target
    calls it when it is built, before a source starts), with those of
    :mod:`stereodist.geometry.conic` that the starting pose uses."""
    conic_warm_kernels()
    c, n = np.array([0.0, 0.0, 150.0]), np.array([0.0, 0.0, -1.0])
    warm(_basis_k, n)
    warm(_circle_cov7_k, np.eye(6), n, np.eye(3))
    warm(_circle_points_k, c, n, 40.0, np.zeros(3))
    P = np.array([[350.0, 0, 320, 0], [0, 350, 240, 0], [0, 0, 1, 0]])
    u = np.array([[320.0 + 90 * np.cos(t), 240.0 + 90 * np.sin(t)] for t in np.arange(8)])
    sv = StackedViews([(u, np.ones((8, 2)), P)])
    warm(_fit_k, sv.u, sv.g, sv.view, sv.Ps, c, n, 40.0, True, 40.0, 0.5, 2, 0.03, 1.0, 1e-5, 12)
