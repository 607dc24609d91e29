"""Pure conic geometry: ellipse fitting, conic matrices, and circles seen in perspective.

A circle in 3D seen by a pinhole camera is an exact conic on the normalised image
plane (after lens distortion is removed): ``[u, v, 1] C [u, v, 1]ᵀ = 0``, and the
viewing cone of the circle is ``Xᵀ C X = 0`` in the camera frame. From ``C`` alone:

- :func:`disc_normals`: the two unit normals of planes that cut the cone in a circle
  (a two-fold ambiguity; a second view, or a prior, decides);
- :func:`centre_image`: the image of the circle's true centre for a given normal, the
  pole of the plane's vanishing line ``C⁻¹ n`` (not the ellipse's centre);
- :func:`circle_centre_on_cone`: the 3D centre for a normal and a known radius (the
  cone fixes everything but the scale; the radius fixes the scale);
- :func:`true_centre_pixels`: both views' centre pixels and the normal from two
  outlines (the red discs, the cup's rim).

Conventions (docs/conventions.md): pixels (x, y) with pixel centres at integers,
normalised coordinates ``(x/z, y/z)``, camera frames with z forward, mm. Conics as
(6,) ``(A, B, C, D, E, F)`` of ``A x² + B x y + C y² + D x + E y + F = 0`` or as their
(3, 3) symmetric matrices (:func:`conic_matrix`). Degenerate input (fewer than 5
points, no ellipse fits, a singular conic) gives NaNs or raises
``numpy.linalg.LinAlgError`` as each function says.

SYNOPSIS
    >>> import numpy as np
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> pts = np.stack([3 + 2 * np.cos(t), -1 + np.sin(t)], 1)
    >>> M = conic_matrix(fit_ellipse(pts))
    >>> bool(np.allclose(M / M[0, 0], conic_matrix([1, 0, 4, -6, 8, 9]), atol=1e-9))
    True
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.triangulation import FAST_UNDISTORT_CRITERIA
from stereodist.rig import Camera, StereoRig

__all__ = [
    "centre_image",
    "circle_centre_on_cone",
    "conic_matrix",
    "disc_conic",
    "disc_normals",
    "ellipse_conic",
    "fit_ellipse",
    "project_normalised",
    "true_centre_pixels",
]


# ----------------------------------------------------------------------------- ellipse fit
def fit_ellipse(points: ArrayLike) -> NDArray[np.float64]:
    """Direct least-squares ellipse fit (Fitzgibbon; Halir & Flusser's stable form).

    points: (N, 2), N >= 5. Returns the conic (6,) ``(A, B, C, D, E, F)`` of
    ``A x² + B x y + C y² + D x + E y + F = 0`` in the input coordinates, normalised
    to unit norm, or NaNs when no ellipse fits.
    """
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 5:
        return np.full(6, np.nan)
    n = p.shape[0]
    m = p.sum(axis=0) / n
    d = p - m
    s = float(np.sqrt(np.vdot(d, d) / n)) or 1.0
    d *= 1.0 / s
    x, y = d[:, 0], d[:, 1]
    # design matrix [x², xy, y², x, y, 1]: one product gives S1, S2, S3
    Dm = np.empty((n, 6))
    Dm[:, 0] = x * x
    Dm[:, 1] = x * y
    Dm[:, 2] = y * y
    Dm[:, 3:5] = d
    Dm[:, 5] = 1.0
    S = Dm.T @ Dm
    S1, S2 = S[:3, :3], S[:3, 3:]
    # 3x3 linear algebra through OpenCV (LU inverse, Hessenberg-QR eigenvectors, both
    # in double): the same results as numpy.linalg at a fifth of the call overhead
    ok, S3i = cv2.invert(S[3:, 3:].copy())
    if not ok:
        return np.full(6, np.nan)
    T = -(S3i @ S2.T)
    M = S1 + S2 @ T
    M = np.array([M[2] / 2, -M[1], M[0] / 2])
    _w, vr = cv2.eigenNonSymmetric(M)  # eigenvectors as rows
    cond = 4 * vr[:, 0] * vr[:, 2] - vr[:, 1] ** 2
    idx = np.flatnonzero(cond > 0)
    if idx.size == 0:
        return np.full(6, np.nan)
    a1 = vr[idx[0]]
    A, B, C = a1.tolist()
    D, E, F = (T @ a1).tolist()
    # undo the normalisation x' = (x - m) / s
    mx, my = m.tolist()
    A2, B2, C2 = A / s**2, B / s**2, C / s**2
    D2_ = D / s - 2 * A2 * mx - B2 * my
    E2_ = E / s - 2 * C2 * my - B2 * mx
    F2_ = A2 * mx**2 + B2 * mx * my + C2 * my**2 - D / s * mx - E / s * my + F
    out = np.array([A2, B2, C2, D2_, E2_, F2_])
    return out / np.sqrt(np.dot(out, out))


def conic_matrix(c: ArrayLike) -> NDArray[np.float64]:
    """(3, 3) symmetric matrix ``M`` of the conic (6,) ``(A, B, C, D, E, F)``, so that
    ``[x, y, 1] M [x, y, 1]ᵀ = A x² + B x y + C y² + D x + E y + F``.

    >>> conic_matrix([1.0, 0, 1, 0, 0, -4]).tolist()   # the circle x² + y² = 4
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -4.0]]
    """
    A, B, C, D, E, F = np.asarray(c, np.float64).reshape(6).tolist()
    return np.array([[A, B / 2, D / 2], [B / 2, C, E / 2], [D / 2, E / 2, F]])


def ellipse_conic(
    cx: float, cy: float, a: float, b: float, angle_rad: float
) -> NDArray[np.float64]:
    """(3, 3) conic matrix of the ellipse with centre (cx, cy), semi-axes a, b and the
    a axis at ``angle_rad`` from +x (unit Frobenius norm, ``M[2, 2] < 0``: negative
    inside).

    >>> M = ellipse_conic(2.0, 1.0, 3.0, 1.0, 0.0)
    >>> abs(round(float(np.array([5.0, 1, 1]) @ M @ np.array([5.0, 1, 1])), 12))   # on it
    0.0
    """
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.array([[c, -s], [s, c]])
    Q = R @ np.diag([1.0 / a**2, 1.0 / b**2]) @ R.T
    t = np.array([cx, cy])
    M = np.zeros((3, 3))
    M[:2, :2] = Q
    M[:2, 2] = M[2, :2] = -Q @ t
    M[2, 2] = t @ Q @ t - 1.0
    return M / np.linalg.norm(M)


# ----------------------------------------------------------------------------- circles in 3D
def disc_conic(edge_px: ArrayLike, camera: Camera) -> NDArray[np.float64]:
    """The conic of a disc's outline on the normalised image plane of ``camera``.

    ARGUMENTS
        edge_px: (N, 2) raw (distorted) pixels on the disc's outline, N >= 5.
        camera: the camera that saw them.

    RETURNED VALUE
        (3, 3) symmetric ``C`` with ``[u, v, 1] C [u, v, 1]ᵀ = 0`` for normalised
        coordinates (u, v) = (x/z, y/z) of the outline; the viewing cone of the disc
        is ``Xᵀ C X = 0``. Lens distortion is removed exactly (iterative undistortion),
        so ``C`` is the exact perspective image of a circle. NaNs when no ellipse fits.
    """
    q = np.asarray(edge_px, np.float64).reshape(-1, 1, 2)
    if q.shape[0] < 5:
        return np.full((3, 3), np.nan)
    n = cv2.undistortPoints(q, camera.K, camera.dist, criteria=FAST_UNDISTORT_CRITERIA)
    C = _fast_ellipse_conic(n.reshape(-1, 2))
    return C if C is not None else conic_matrix(fit_ellipse(n.reshape(-1, 2)))


def _fast_ellipse_conic(p: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """(3, 3) conic matrix (unit Frobenius norm, negative inside) of the direct
    least-squares ellipse through (N, 2) points, or None when OpenCV finds none.

    The same fit as :func:`fit_ellipse` (Fitzgibbon's direct fit) through
    ``cv2.fitEllipseDirect`` at a fraction of the numpy call overhead: the points are
    centred and scaled to unit rms first, so OpenCV's float32 interface (points in,
    centre, axes and angle out) keeps ~1e-7 of the ellipse's size (measured against
    :func:`fit_ellipse` on disc outlines: conic matrices agree to ~1e-7 of their norm,
    centre pixels to < 1e-5 px, tests/geometry/test_conic.py).
    """
    n = p.shape[0]
    m = p.sum(axis=0) / n
    d = p - m
    s = float(np.sqrt(np.vdot(d, d) / n))
    if not s > 0:
        return None
    try:
        (ex, ey), (w, h), ang = cv2.fitEllipseDirect((d * (1.0 / s)).astype(np.float32))
    except cv2.error:
        return None
    if not (w > 0 and h > 0 and np.isfinite(w) and np.isfinite(h) and np.isfinite(ex + ey)):
        return None
    return ellipse_conic_fast(ex * s + m[0], ey * s + m[1], 0.5 * w * s, 0.5 * h * s, ang)


def ellipse_conic_fast(cx: float, cy: float, a: float, b: float, angle_deg: float) -> NDArray:
    """:func:`ellipse_conic` of (cx, cy, a, b) with the a axis at ``angle_deg`` degrees,
    computed on Python floats (one small array at the end): (3, 3), unit Frobenius
    norm, negative inside."""
    t = np.radians(float(angle_deg))
    c, s = float(np.cos(t)), float(np.sin(t))
    ia, ib = 1.0 / (float(a) * float(a)), 1.0 / (float(b) * float(b))
    qxx = c * c * ia + s * s * ib
    qxy = c * s * (ia - ib)
    qyy = s * s * ia + c * c * ib
    cx, cy = float(cx), float(cy)
    dx = -(qxx * cx + qxy * cy)
    dy = -(qxy * cx + qyy * cy)
    f = qxx * cx * cx + 2.0 * qxy * cx * cy + qyy * cy * cy - 1.0
    nrm = (qxx * qxx + 2.0 * qxy * qxy + qyy * qyy + 2.0 * dx * dx + 2.0 * dy * dy + f * f) ** 0.5
    k = 1.0 / nrm
    return np.array(
        [[qxx * k, qxy * k, dx * k], [qxy * k, qyy * k, dy * k], [dx * k, dy * k, f * k]]
    )


def disc_normals(C: ArrayLike) -> NDArray[np.float64]:
    """The two unit normals of planes that cut the cone ``Xᵀ C X = 0`` in a circle.

    ARGUMENTS
        C: (3, 3) cone / normalised-image conic of a disc (:func:`disc_conic`).

    RETURNED VALUE
        (2, 3) unit normals in the camera frame, oriented towards the camera
        (``n_z < 0``). The true plane is one of the two; a second view tells which
        (:func:`true_centre_pixels`). For a disc facing the camera they coincide.
    """
    n = _normals(C)
    return np.full((2, 3), np.nan) if n is None else np.array(n)


def _normals(C: ArrayLike) -> list[list[float]] | None:
    """:func:`disc_normals` as two Python lists (None where it gives NaNs): one
    ``cv2.eigen`` and float arithmetic (the per-call overhead of a dozen small numpy
    operations was most of its cost)."""
    ok, wd, Vr = cv2.eigen(np.ascontiguousarray(C, np.float64))
    if not ok:  # symmetric (Jacobi): eigenvalues descending, vectors as rows
        return None
    w = wd.ravel().tolist()
    V = Vr.tolist()
    if (w[0] > 0) + (w[1] > 0) + (w[2] > 0) == 1:  # make two eigenvalues positive
        w = [-w[0], -w[1], -w[2]]
    else:
        w, V = w[::-1], V[::-1]
    # w ascending: w[0] < 0 < w[1] <= w[2]; name them l3 < 0 < l2 <= l1
    l3, l2, l1 = w
    e3, e1 = V[0], V[2]
    a = math.sqrt(max(l1 - l2, 0.0) / (l1 - l3))
    b = math.sqrt(max(l2 - l3, 0.0) / (l1 - l3))
    out = []
    for sa in (a, -a):
        v = [sa * e1[k] + b * e3[k] for k in range(3)]
        nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if not nv > 0:
            return None
        sg = -1.0 / nv if v[2] > 0 else 1.0 / nv
        out.append([v[0] * sg, v[1] * sg, v[2] * sg])
    return out


def centre_image(C: ArrayLike, n: ArrayLike) -> NDArray[np.float64]:
    """Normalised image (u, v) (2,) of the centre of the circle with cone ``C`` (3, 3) on
    a plane with normal ``n`` (3,): the pole of the plane's vanishing line, ``C⁻¹ n``
    (camera frame). Raises ``numpy.linalg.LinAlgError`` for a singular conic.

    Not the centre of the image ellipse: perspective moves the ellipse's centre
    towards the near side of a tilted circle."""
    C = np.ascontiguousarray(C, np.float64)
    n = np.asarray(n, np.float64)
    ok, c = cv2.solve(C, n.reshape(3, 1), flags=cv2.DECOMP_LU)
    if not ok:
        raise np.linalg.LinAlgError("singular disc conic")
    c = c.ravel()
    return c[:2] / c[2]


_ZERO3 = np.zeros(3)


def project_normalised(camera: Camera, uv: ArrayLike) -> NDArray[np.float64]:
    """(2,) raw (distorted) pixel of the normalised image point (u, v) (2,) of ``camera``
    (z = 1: in front, so ``Camera.project``'s behind-the-camera test is not needed)."""
    uv = np.asarray(uv, np.float64).reshape(2)
    q, _ = cv2.projectPoints(
        np.array([[[uv[0], uv[1], 1.0]]]), _ZERO3, _ZERO3, camera.K, camera.dist
    )
    return q.reshape(2)


def true_centre_pixels(
    rig: StereoRig, edge_left: ArrayLike, edge_right: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """Pixels of a disc's true centre in both raw images, from its two outlines.

    SYNOPSIS
        qL, qR, n_L = true_centre_pixels(rig, circle_l.edge_px, circle_r.edge_px)

    ARGUMENTS
        rig: the calibrated rig. edge_left, edge_right: (N, 2) raw outline pixels of
        the same disc in the left and right image (e.g. :attr:`stereodist.targets.circles.Circle.edge_px`).

    RETURNED VALUE
        (qL (2,), qR (2,), n_L (3,)): the projections of the disc's 3D centre into the
        raw left and right image, and the disc's unit normal in frame L (towards the
        cameras). The two-fold normal ambiguity of each view is resolved by choosing
        the pair of candidates that agree best once the right one is rotated into L;
        the chosen normal is the mean of that pair. None when a conic is degenerate.
    """
    CL = disc_conic(edge_left, rig.left)
    CR = disc_conic(edge_right, rig.right)
    if not (np.isfinite(CL).all() and np.isfinite(CR).all()):
        return None
    nL = _normals(CL)
    nR = _normals(CR)
    if nL is None or nR is None:
        return None
    # float arithmetic on lists from here: a handful of 3-vectors (the per-call
    # overhead of numpy on them was most of the cost)
    R = rig.R.tolist()
    nRL = [[sum(v[i] * R[i][k] for i in range(3)) for k in range(3)] for v in nR]  # Rᵀ n
    best, i, j = -math.inf, 0, 0
    for a in range(2):
        for b in range(2):
            d = sum(nL[a][k] * nRL[b][k] for k in range(3))
            if d > best:
                best, i, j = d, a, b
    n = [nL[i][k] + nRL[j][k] for k in range(3)]
    nn = math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    if not nn > 0:
        return None
    n = [v / nn for v in n]
    nRv = [sum(R[k][i] * n[i] for i in range(3)) for k in range(3)]  # R n
    uL = _pole(CL.tolist(), n)
    uR = _pole(CR.tolist(), nRv)
    if uL is None or uR is None:
        return None
    qL = project_normalised(rig.left, uL)
    qR = project_normalised(rig.right, uR)
    if not (np.isfinite(qL).all() and np.isfinite(qR).all()):
        return None
    return qL, qR, np.array(n)


def _pole(C: list[list[float]], n: list[float]) -> tuple[float, float] | None:
    """:func:`centre_image` on lists: ``C⁻¹ n`` through the adjugate of the symmetric
    (3, 3) ``C`` (the scale of ``C⁻¹`` cancels in the division by the third
    coordinate); None for a singular conic."""
    (a, b, d), (_, c, e), (_, _, f) = C
    A00, A01, A02 = c * f - e * e, d * e - b * f, b * e - c * d
    A11, A12, A22 = a * f - d * d, b * d - a * e, a * c - b * b
    det = a * A00 + b * A01 + d * A02
    if not (det != 0 and math.isfinite(det)):
        return None
    x = A00 * n[0] + A01 * n[1] + A02 * n[2]
    y = A01 * n[0] + A11 * n[1] + A12 * n[2]
    z = A02 * n[0] + A12 * n[1] + A22 * n[2]
    if z == 0:
        return None
    return x / z, y / z


def circle_centre_on_cone(C: ArrayLike, n: ArrayLike, radius: float) -> NDArray[np.float64]:
    """3D centre (3,) in the camera frame of the circle of ``radius`` on the cone
    ``Xᵀ C X = 0`` (3, 3) whose plane has unit normal ``n`` (3,) (one of
    :func:`disc_normals`).

    SYNOPSIS
        c = circle_centre_on_cone(disc_conic(edge_px, camera), n, 40.0)   # mm

    The centre lies on the ray of :func:`centre_image`; the planes ``n·X = const``
    cut the cone in circles whose radius grows linearly with the distance, so one
    cut at unit depth along that ray, scaled by ``radius`` over its radius, gives the
    centre. Raises ``numpy.linalg.LinAlgError`` for a singular conic; NaNs when the
    plane does not cut the cone in a closed curve.
    """
    C = np.asarray(C, np.float64)
    n = np.asarray(n, np.float64) / np.linalg.norm(n)
    u = centre_image(C, n)
    c1 = np.array([u[0], u[1], 1.0])  # a point on the centre's ray, at z = 1
    # an in-plane unit direction w (w·n = 0); the cut circle's point c1 + t w on the cone
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    w = a - (a @ n) * n
    w /= np.linalg.norm(w)
    qa, qb, qc = w @ C @ w, 2.0 * (c1 @ C @ w), c1 @ C @ c1
    disc = qb * qb - 4 * qa * qc
    if not (qa != 0 and disc > 0):
        return np.full(3, np.nan)
    r1 = 0.5 * abs(np.sqrt(disc) / qa)  # half the chord through the centre: the radius
    return c1 * (float(radius) / r1)
