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
edge-on) returns None; no exception in the hot path.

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
from itertools import pairwise

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.conic import disc_normals, fit_ellipse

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
]

# Smallest edge noise (raw px, along the profile) the covariance assumes: the edge
# locator's own error on noise-free renders (measured: docs/cup-rim.md).
EDGE_SIGMA_FLOOR_PX = 0.03


def plane_basis(n: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors ``a``, ``b`` with ``a × b = n`` spanning the plane ⊥ ``n`` (3,)."""
    n = np.asarray(n, np.float64)
    return _basis(n / np.linalg.norm(n))


def circle_points(
    centre: ArrayLike, normal: ArrayLike, radius: float, theta: ArrayLike
) -> NDArray[np.float64]:
    """(N, 3) points ``c + r (cos θ a + sin θ b)`` of a 3D circle at angles ``θ`` (N,)
    (``a``, ``b`` from :func:`plane_basis`)."""
    a, b = plane_basis(normal)
    th = np.asarray(theta, np.float64)
    return (
        np.asarray(centre, np.float64)
        + radius * np.cos(th)[:, None] * a
        + radius * np.sin(th)[:, None] * b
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


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross product of two (3,) vectors (np.cross costs ~20x more at this size)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _basis(n: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    h = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = h - (h @ n) * n
    a /= np.sqrt(a @ a)
    return a, _cross(n, a)


def _rotate(n: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """``n`` rotated by the rotation vector ``w`` (Rodrigues)."""
    t = float(np.sqrt(w @ w))
    if t < 1e-15:
        return n
    k = w / t
    return n * np.cos(t) + _cross(k, n) * np.sin(t) + k * (k @ n) * (1 - np.cos(t))


def _residuals_jac(sv, c, n, r, want_jac: bool):
    """Residuals (M,), Jacobian (M, 6) (or None) and in-plane unit directions (M, 3) of
    the edge points' circle points, all views stacked: ``sv`` from :func:`_stack_views`
    (per point its rectified pixel ``u``, residual gradient ``g``, view index, camera
    centre ``C`` and ray ``d``; per view the projection's (3, 3) part, stacked
    ``A (3, 3 V)``; per point the projection's 4th column ``P4`` and the constant parts
    of the Jacobian ``gᵀ P[:2, :3]`` and ``P[2, :3]``)."""
    u, g, rows, C, d, A, P4, gP, P2r, nv = sv
    a, b = _basis(n)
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


class StackedViews:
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
            Cs.append(np.broadcast_to(_camera_centre(P), (m, 3)))
            ds.append(_rays(P, u))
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

    def subset(self, keep: NDArray[np.bool_]) -> StackedViews:
        """The points where ``keep`` (M,) is True, in the same views."""
        out = object.__new__(StackedViews)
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


def _stack_views(views) -> tuple[tuple, list[int]]:
    """The per-point arrays :func:`_residuals_jac` needs, and the views' sizes."""
    sv = views if isinstance(views, StackedViews) else StackedViews(views)
    return sv.arrays(), sv.sizes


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
    a, b = _basis(np.asarray(normal, np.float64) / np.linalg.norm(normal))
    R = np.eye(3) if rotation is None else np.asarray(rotation, np.float64)
    G = np.zeros((7, 6))
    G[:3, :3] = R
    G[3:6, 3] = -(R @ b)  # d n / d(rotation about a) = a × n
    G[3:6, 4] = R @ a  # d n / d(rotation about b) = b × n
    G[6, 5] = 1.0
    C = G @ np.asarray(cov6, np.float64) @ G.T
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
    sv, sizes = _stack_views(views)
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
    rv, J, w_all, (a, b) = _residuals_jac(sv, c, n, r, True)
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
            n2 = _rotate(n, d[3] * a + d[4] * b)
            r2 = r + float(d[5])
            rv2, J2, w2, ab2 = _residuals_jac(sv, c2, n2, r2, True)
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
    return RimFit(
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
