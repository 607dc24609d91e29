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
from stereodist.jit import kernel, warm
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
    to unit norm, or NaNs when no ellipse fits. (The compiled :func:`_hf_fit`, on
    coordinates centred and scaled to unit rms.)
    """
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 5:
        return np.full(6, np.nan)
    out = _conic6(np.ascontiguousarray(p), np.ones(p.shape[0], np.bool_))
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
        (3, 3) symmetric ``C`` (unit Frobenius norm, negative inside) with
        ``[u, v, 1] C [u, v, 1]ᵀ = 0`` for normalised coordinates (u, v) = (x/z, y/z)
        of the outline; the viewing cone of the disc is ``Xᵀ C X = 0``. Lens
        distortion is removed exactly (OpenCV's iterative undistortion, compiled:
        :func:`_undistort_k`), so ``C`` is the exact perspective image of a circle.
        NaNs when no ellipse fits.
    """
    q = _points(edge_px)
    if q.shape[0] < 5:
        return np.full((3, 3), np.nan)
    return _disc_conic_k(q, camera_vector(camera), _UNDISTORT_ITER)


def disc_normals(C: ArrayLike) -> NDArray[np.float64]:
    """The two unit normals of planes that cut the cone ``Xᵀ C X = 0`` in a circle.

    ARGUMENTS
        C: (3, 3) cone / normalised-image conic of a disc (:func:`disc_conic`).

    RETURNED VALUE
        (2, 3) unit normals in the camera frame, oriented towards the camera
        (``n_z < 0``). The true plane is one of the two; a second view tells which
        (:func:`true_centre_pixels`). For a disc facing the camera they coincide.
        NaNs for a degenerate cone.
    """
    C = np.ascontiguousarray(C, np.float64).reshape(3, 3)
    if not np.isfinite(C).all():
        return np.full((2, 3), np.nan)
    n, ok = _normals_k(C)
    return n if ok else np.full((2, 3), np.nan)


def _points(a: ArrayLike) -> NDArray[np.float64]:
    """(N, 2) C-contiguous float64 of a point array (no copy when it already is)."""
    q = np.asarray(a, np.float64)
    if q.ndim != 2 or q.shape[-1] != 2 or not q.flags.c_contiguous:
        q = np.ascontiguousarray(q.reshape(-1, 2))
    return q


_UNDISTORT_ITER = int(FAST_UNDISTORT_CRITERIA[1])
_CAM_CACHE: dict[int, tuple[Camera, NDArray[np.float64]]] = {}


def camera_vector(camera: Camera) -> NDArray[np.float64]:
    """(37,) float64 of ``camera`` for the kernels (cached per camera object): fx, fy,
    cx, cy, the 14 OpenCV distortion coefficients (zero-padded), a sensor-tilt flag,
    the tilt matrix and its inverse (row-major; OpenCV's
    ``computeTiltProjectionMatrix`` of tauX = k[12], tauY = k[13])."""
    hit = _CAM_CACHE.get(id(camera))
    if hit is not None and hit[0] is camera:
        return hit[1]
    v = np.zeros(_CAM_LEN)
    K = camera.K
    v[0:4] = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    d = np.asarray(camera.dist, np.float64).ravel()
    v[4 : 4 + d.size] = d
    tilt = np.eye(3)
    itilt = np.eye(3)
    if d.size == 14 and (d[12] != 0 or d[13] != 0):
        tilt, itilt = _tilt_matrices(float(d[12]), float(d[13]))
        v[18] = 1.0
    v[19:28] = tilt.ravel()
    v[28:37] = itilt.ravel()
    v.setflags(write=False)
    if len(_CAM_CACHE) > 64:
        _CAM_CACHE.clear()
    _CAM_CACHE[id(camera)] = (camera, v)
    return v


def _tilt_matrices(tau_x: float, tau_y: float) -> tuple[NDArray, NDArray]:
    """OpenCV's ``computeTiltProjectionMatrix``: (3, 3) tilt matrix and its inverse."""
    cx, sx, cy, sy = math.cos(tau_x), math.sin(tau_x), math.cos(tau_y), math.sin(tau_y)
    rot_x = np.array([[1, 0, 0], [0, cx, sx], [0, -sx, cx]])
    rot_y = np.array([[cy, 0, -sy], [0, 1, 0], [sy, 0, cy]])
    rxy = rot_y @ rot_x
    proj_z = np.array([[rxy[2, 2], 0, -rxy[0, 2]], [0, rxy[2, 2], -rxy[1, 2]], [0, 0, 1]])
    inv = 1.0 / rxy[2, 2]
    inv_proj_z = np.array([[inv, 0, inv * rxy[0, 2]], [0, inv, inv * rxy[1, 2]], [0, 0, 1]])
    return proj_z @ rxy, rxy.T @ inv_proj_z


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


def project_normalised(camera: Camera, uv: ArrayLike) -> NDArray[np.float64]:
    """(2,) raw (distorted) pixel of the normalised image point (u, v) (2,) of ``camera``
    (z = 1: in front; OpenCV's ``projectPoints`` model, compiled: :func:`_project_k`)."""
    u, v = np.asarray(uv, np.float64).reshape(2).tolist()
    return np.array(_project_k(camera_vector(camera), u, v))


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

    One compiled call (:func:`_true_centre_k`): both outlines undistorted
    (:func:`disc_conic`), the conics' normals (:func:`disc_normals`), the poles
    (:func:`centre_image`) and their projections (:func:`project_normalised`).
    """
    out = _true_centre_k(
        _points(edge_left),
        _points(edge_right),
        camera_vector(rig.left),
        camera_vector(rig.right),
        _rotation(rig),
        _UNDISTORT_ITER,
    )
    if out[0] != 1.0:
        return None
    return out[1:3], out[3:5], out[5:8]


_ROT_CACHE: dict[int, tuple[StereoRig, NDArray[np.float64]]] = {}


def _rotation(rig: StereoRig) -> NDArray[np.float64]:
    """``rig.R`` as a C-contiguous (3, 3) float64 (cached per rig object)."""
    hit = _ROT_CACHE.get(id(rig))
    if hit is not None and hit[0] is rig:
        return hit[1]
    R = np.ascontiguousarray(rig.R, np.float64)
    if len(_ROT_CACHE) > 64:
        _ROT_CACHE.clear()
    _ROT_CACHE[id(rig)] = (rig, R)
    return R


def warm_kernels() -> None:
    """Compile (or load from the cache) this module's kernels now (:func:`stereodist.jit.warm`):
    call from the code that builds a target using them, before a source starts."""
    K = np.array([[350.0, 0, 320], [0, 350, 240], [0, 0, 1]])
    cam0 = Camera(K=K, dist=np.array([-0.2, 0.05, 0, 0, 0]), image_size=(640, 480))
    rig = StereoRig(left=cam0, right=cam0, R=np.eye(3), T=np.array([-60.0, 0, 0]))
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    q = np.ascontiguousarray(np.stack([320 + 8 * np.cos(t), 240 + 6 * np.sin(t)], 1))
    cam = camera_vector(rig.left)
    warm(_true_centre_k, q, q, cam, camera_vector(rig.right), _rotation(rig), _UNDISTORT_ITER)
    warm(_disc_conic_k, q, cam, _UNDISTORT_ITER)
    warm(_conic6, q, np.ones(q.shape[0], np.bool_))
    warm(_normals_k, np.diag([1.0, 1.0, -1.0]))
    warm(_project_k, cam, 0.1, 0.1)


# ----------------------------------------------------------------------------- kernels
# The per-disc work (undistort ~60 edge points, fit a conic, two normals, the pole,
# one projection) is a few hundred small operations: compiled as one call per disc
# (stereodist.jit). The helpers below are compiled functions too; the Python functions
# of this module call them.


@kernel
def _hf_fit(p: NDArray, keep: NDArray) -> tuple:
    """Fitzgibbon's direct least-squares ellipse fit in Halir & Flusser's stable form,
    on the points ``p[keep]`` ((N, 2), (N,) bool), in coordinates centred on their
    mean and scaled to unit rms distance.

    Returns (ok, mx, my, s, A, B, C, D, E, F): the mean, the scale and the conic
    ``A x'² + B x'y' + C y'² + D x' + E y' + F = 0`` of x' = (x - mx) / s,
    y' = (y - my) / s; ok False (and NaNs) when fewer than 5 points or no ellipse fits.
    """
    nan = np.nan
    n = 0
    sx = 0.0
    sy = 0.0
    for i in range(p.shape[0]):
        if keep[i]:
            n += 1
            sx += p[i, 0]
            sy += p[i, 1]
    if n < 5:
        return False, nan, nan, nan, nan, nan, nan, nan, nan, nan
    mx = sx / n
    my = sy / n
    ss = 0.0
    for i in range(p.shape[0]):
        if keep[i]:
            dx = p[i, 0] - mx
            dy = p[i, 1] - my
            ss += dx * dx + dy * dy
    s = math.sqrt(ss / n)
    if not s > 0:
        s = 1.0
    inv = 1.0 / s
    # the moments of the design matrix [x², xy, y², x, y, 1] (Dᵀ D)
    x4 = x3y = x2y2 = xy3 = y4 = 0.0
    x3 = x2y = xy2 = y3 = 0.0
    x2 = xy = y2 = x1 = y1 = 0.0
    for i in range(p.shape[0]):
        if keep[i]:
            x = (p[i, 0] - mx) * inv
            y = (p[i, 1] - my) * inv
            xx, xy_, yy = x * x, x * y, y * y
            x4 += xx * xx
            x3y += xx * xy_
            x2y2 += xx * yy
            xy3 += xy_ * yy
            y4 += yy * yy
            x3 += xx * x
            x2y += xx * y
            xy2 += x * yy
            y3 += yy * y
            x2 += xx
            xy += xy_
            y2 += yy
            x1 += x
            y1 += y
    S1 = np.array([[x4, x3y, x2y2], [x3y, x2y2, xy3], [x2y2, xy3, y4]])
    S2 = np.array([[x3, x2y, x2], [x2y, xy2, xy], [xy2, y3, y2]])
    S3 = np.array([[x2, xy, x1], [xy, y2, y1], [x1, y1, float(n)]])
    S3i, ok = _inv3(S3)
    if not ok:
        return False, nan, nan, nan, nan, nan, nan, nan, nan, nan
    T = -(S3i @ S2.T)
    M = S1 + S2 @ T
    Mp = np.empty((3, 3))
    for k in range(3):
        Mp[0, k] = 0.5 * M[2, k]
        Mp[1, k] = -M[1, k]
        Mp[2, k] = 0.5 * M[0, k]
    lam = _eig3_real(Mp)
    for e in range(3):
        v, okv = _eigvec3(Mp, lam[e])
        if okv and 4.0 * v[0] * v[2] - v[1] * v[1] > 0:
            D = T[0, 0] * v[0] + T[0, 1] * v[1] + T[0, 2] * v[2]
            E = T[1, 0] * v[0] + T[1, 1] * v[1] + T[1, 2] * v[2]
            F = T[2, 0] * v[0] + T[2, 1] * v[1] + T[2, 2] * v[2]
            return True, mx, my, s, v[0], v[1], v[2], D, E, F
    return False, nan, nan, nan, nan, nan, nan, nan, nan, nan


@kernel
def _inv3(A: NDArray) -> tuple:
    """(inverse of the (3, 3) ``A`` by its adjugate, ok); ok False when singular."""
    a, b, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    out = np.empty((3, 3))
    if not (det != 0 and math.isfinite(det)):
        return out, False
    k = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = c00 * k, (c * h - b * i) * k, (b * f - c * e) * k
    out[1, 0], out[1, 1], out[1, 2] = c01 * k, (a * i - c * g) * k, (c * d - a * f) * k
    out[2, 0], out[2, 1], out[2, 2] = c02 * k, (b * g - a * h) * k, (a * e - b * d) * k
    return out, True


@kernel
def _eig3_real(A: NDArray) -> NDArray:
    """(3,) the eigenvalues of the (3, 3) ``A`` (real when ``A`` is similar to a
    symmetric matrix, as the direct fit's ``C⁻¹ M``), descending: the roots of the
    characteristic cubic (trigonometric form; the real parts when rounding makes two
    roots complex)."""
    tr = A[0, 0] + A[1, 1] + A[2, 2]
    c1 = (
        A[0, 0] * A[1, 1]
        - A[0, 1] * A[1, 0]
        + A[0, 0] * A[2, 2]
        - A[0, 2] * A[2, 0]
        + A[1, 1] * A[2, 2]
        - A[1, 2] * A[2, 1]
    )
    det = (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )
    # λ³ + a λ² + b λ + c = 0
    a, b, c = -tr, c1, -det
    Q = (a * a - 3.0 * b) / 9.0
    R = (2.0 * a * a * a - 9.0 * a * b + 27.0 * c) / 54.0
    out = np.empty(3)
    if Q > 0 and R * R < Q * Q * Q:
        sq = math.sqrt(Q)
        th = math.acos(min(max(R / (sq * Q), -1.0), 1.0))
        out[0] = -2.0 * sq * math.cos(th / 3.0) - a / 3.0
        out[1] = -2.0 * sq * math.cos((th + 2.0 * math.pi) / 3.0) - a / 3.0
        out[2] = -2.0 * sq * math.cos((th - 2.0 * math.pi) / 3.0) - a / 3.0
    else:
        u = -math.copysign(1.0, R) * (abs(R) + math.sqrt(max(R * R - Q * Q * Q, 0.0))) ** (1 / 3)
        v = Q / u if u != 0 else 0.0
        out[0] = (u + v) - a / 3.0
        out[1] = out[2] = -0.5 * (u + v) - a / 3.0
    # descending
    if out[0] < out[1]:
        out[0], out[1] = out[1], out[0]
    if out[1] < out[2]:
        out[1], out[2] = out[2], out[1]
    if out[0] < out[1]:
        out[0], out[1] = out[1], out[0]
    return out


@kernel
def _eigvec3(A: NDArray, lam: float) -> tuple:
    """(unit eigenvector (3,) of the (3, 3) ``A`` for its simple eigenvalue ``lam``, ok):
    the longest cross product of two rows of ``A - lam I``."""
    r = A.copy()
    for k in range(3):
        r[k, k] -= lam
    best = np.zeros(3)
    bn = 0.0
    for i, j in ((0, 1), (0, 2), (1, 2)):
        x = r[i, 1] * r[j, 2] - r[i, 2] * r[j, 1]
        y = r[i, 2] * r[j, 0] - r[i, 0] * r[j, 2]
        z = r[i, 0] * r[j, 1] - r[i, 1] * r[j, 0]
        nn = x * x + y * y + z * z
        if nn > bn:
            bn = nn
            best[0], best[1], best[2] = x, y, z
    if not (bn > 0 and math.isfinite(bn)):
        return best, False
    k = 1.0 / math.sqrt(bn)
    best *= k
    return best, True


@kernel
def _conic6(p: NDArray, keep: NDArray) -> NDArray:
    """(6,) conic ``(A, B, C, D, E, F)`` of the direct fit through ``p[keep]`` in
    ``p``'s coordinates (not normalised); NaNs when no ellipse fits."""
    ok, mx, my, s, A, B, C, D, E, F = _hf_fit(p, keep)
    out = np.full(6, np.nan)
    if not ok:
        return out
    # undo the normalisation x' = (x - m) / s
    is2 = 1.0 / (s * s)
    A2, B2, C2 = A * is2, B * is2, C * is2
    out[0], out[1], out[2] = A2, B2, C2
    out[3] = D / s - 2 * A2 * mx - B2 * my
    out[4] = E / s - 2 * C2 * my - B2 * mx
    out[5] = A2 * mx * mx + B2 * mx * my + C2 * my * my - D / s * mx - E / s * my + F
    return out


@kernel
def _conic_of(p: NDArray, keep: NDArray) -> NDArray:
    """(3, 3) conic matrix (unit Frobenius norm, negative inside) of the direct fit
    through ``p[keep]`` in ``p``'s coordinates; NaNs when no ellipse fits."""
    c6 = _conic6(p, keep)
    M = np.full((3, 3), np.nan)
    if not np.isfinite(c6).all():
        return M
    A2, B2, C2, D2, E2, F2 = c6[0], c6[1], c6[2], c6[3], c6[4], c6[5]
    M[0, 0], M[0, 1], M[0, 2] = A2, 0.5 * B2, 0.5 * D2
    M[1, 0], M[1, 1], M[1, 2] = 0.5 * B2, C2, 0.5 * E2
    M[2, 0], M[2, 1], M[2, 2] = 0.5 * D2, 0.5 * E2, F2
    nrm = 0.0
    for i in range(3):
        for j in range(3):
            nrm += M[i, j] * M[i, j]
    k = 1.0 / math.sqrt(nrm)
    if A2 + C2 < 0:  # an ellipse: A, C of one sign; negative inside
        k = -k
    M *= k
    return M


@kernel
def _jacobi3(C: NDArray) -> tuple:
    """(eigenvalues (3,) ascending, eigenvectors (3, 3) as rows) of the symmetric
    (3, 3) ``C`` (cyclic Jacobi rotations to machine precision)."""
    A = C.copy()
    V = np.eye(3)
    for _sweep in range(60):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        dg = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if not off > 1e-36 * dg:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = A[p, q]
            if apq == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * apq)
            t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # A <- Jᵀ A J
                akp, akq = A[k, p], A[k, q]
                A[k, p] = c * akp - s * akq
                A[k, q] = s * akp + c * akq
            for k in range(3):
                apk, aqk = A[p, k], A[q, k]
                A[p, k] = c * apk - s * aqk
                A[q, k] = s * apk + c * aqk
            for k in range(3):  # eigenvectors as columns of V
                vkp, vkq = V[k, p], V[k, q]
                V[k, p] = c * vkp - s * vkq
                V[k, q] = s * vkp + c * vkq
    w = np.array([A[0, 0], A[1, 1], A[2, 2]])
    order = np.argsort(w)
    wo = np.empty(3)
    Vo = np.empty((3, 3))
    for r in range(3):
        wo[r] = w[order[r]]
        for k in range(3):
            Vo[r, k] = V[k, order[r]]
    return wo, Vo


@kernel
def _normals_k(C: NDArray) -> tuple:
    """(the two unit normals (2, 3) of :func:`disc_normals`, ok)."""
    w0, V0 = _jacobi3(C)  # ascending
    out = np.full((2, 3), np.nan)
    npos = (w0[0] > 0) + (w0[1] > 0) + (w0[2] > 0)
    w = np.empty(3)
    V = np.empty((3, 3))
    if npos == 1:  # make two eigenvalues positive: negated, still ascending reversed
        for r in range(3):
            w[r] = -w0[2 - r]
            V[r] = V0[2 - r]
    else:
        w[:] = w0
        V[:] = V0
    # w ascending: w[0] < 0 < w[1] <= w[2]; name them l3 < 0 < l2 <= l1
    l3, l2, l1 = w[0], w[1], w[2]
    if not (l1 - l3 != 0):
        return out, False
    a = math.sqrt(max(l1 - l2, 0.0) / (l1 - l3))
    b = math.sqrt(max(l2 - l3, 0.0) / (l1 - l3))
    for m in range(2):
        sa = a if m == 0 else -a
        vx = sa * V[2, 0] + b * V[0, 0]
        vy = sa * V[2, 1] + b * V[0, 1]
        vz = sa * V[2, 2] + b * V[0, 2]
        nv = math.sqrt(vx * vx + vy * vy + vz * vz)
        if not nv > 0:
            return out, False
        sg = -1.0 / nv if vz > 0 else 1.0 / nv
        out[m, 0], out[m, 1], out[m, 2] = vx * sg, vy * sg, vz * sg
    return out, True


@kernel
def _pole_k(C: NDArray, nx: float, ny: float, nz: float) -> tuple:
    """(u, v, ok): :func:`centre_image`, ``C⁻¹ n`` through the adjugate of the
    symmetric (3, 3) ``C`` (its scale cancels in the division by the third coordinate)."""
    a, b, d = C[0, 0], C[0, 1], C[0, 2]
    c, e, f = C[1, 1], C[1, 2], C[2, 2]
    A00, A01, A02 = c * f - e * e, d * e - b * f, b * e - c * d
    A11, A12, A22 = a * f - d * d, b * d - a * e, a * c - b * b
    det = a * A00 + b * A01 + d * A02
    if not (det != 0 and math.isfinite(det)):
        return np.nan, np.nan, False
    x = A00 * nx + A01 * ny + A02 * nz
    y = A01 * nx + A11 * ny + A12 * nz
    z = A02 * nx + A12 * ny + A22 * nz
    if z == 0:
        return np.nan, np.nan, False
    return x / z, y / z, True


# a camera as one float64 vector for the kernels: fx, fy, cx, cy, k[0..13] (OpenCV's
# order, zero-padded), tilt flag, the sensor-tilt matrix and its inverse (row-major)
_CAM_LEN = 37


@kernel
def _project_k(cam: NDArray, x: float, y: float) -> tuple:
    """(px, py): the raw pixel of the normalised point (x, y) (z = 1) through the
    camera vector ``cam`` (OpenCV's projectPoints model: radial, rational, tangential,
    thin prism, sensor tilt)."""
    k = cam[4:18]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    a1 = 2 * x * y
    a2 = r2 + 2 * x * x
    a3 = r2 + 2 * y * y
    cdist = 1 + k[0] * r2 + k[1] * r4 + k[4] * r6
    icdist2 = 1.0 / (1 + k[5] * r2 + k[6] * r4 + k[7] * r6)
    xd = x * cdist * icdist2 + k[2] * a1 + k[3] * a2 + k[8] * r2 + k[9] * r4
    yd = y * cdist * icdist2 + k[2] * a3 + k[3] * a1 + k[10] * r2 + k[11] * r4
    if cam[18] != 0:
        t = cam[19:28]
        vx = t[0] * xd + t[1] * yd + t[2]
        vy = t[3] * xd + t[4] * yd + t[5]
        vz = t[6] * xd + t[7] * yd + t[8]
        ip = 1.0 / vz if vz != 0 else 1.0
        xd, yd = ip * vx, ip * vy
    return xd * cam[0] + cam[2], yd * cam[1] + cam[3]


@kernel
def _undistort_k(q: NDArray, cam: NDArray, max_iter: int) -> NDArray:
    """(N, 2) normalised coordinates of the (N, 2) raw pixels ``q``: OpenCV's iterative
    ``undistortPoints`` (the same fixed-point iteration, ``max_iter`` steps; it stops
    early once an iterate repeats exactly, where the remaining steps would not change
    it)."""
    fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
    k = cam[4:18]
    ifx, ify = 1.0 / fx, 1.0 / fy
    tilt = cam[18] != 0
    it = cam[28:37]
    out = np.empty((q.shape[0], 2))
    for i in range(q.shape[0]):
        u, v = q[i, 0], q[i, 1]
        x = (u - cx) * ifx
        y = (v - cy) * ify
        if tilt:
            vx = it[0] * x + it[1] * y + it[2]
            vy = it[3] * x + it[4] * y + it[5]
            vz = it[6] * x + it[7] * y + it[8]
            ip = 1.0 / vz if vz != 0 else 1.0
            x, y = ip * vx, ip * vy
        x0, y0 = x, y
        for _j in range(max_iter):
            r2 = x * x + y * y
            icdist = (1 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2) / (
                1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2
            )
            if icdist < 0:
                x = (u - cx) * ifx
                y = (v - cy) * ify
                break
            dx = 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x) + k[8] * r2 + k[9] * r2 * r2
            dy = k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y + k[10] * r2 + k[11] * r2 * r2
            xn = (x0 - dx) * icdist
            yn = (y0 - dy) * icdist
            if xn == x and yn == y:
                break
            x, y = xn, yn
        out[i, 0] = x
        out[i, 1] = y
    return out


@kernel
def _disc_conic_k(q: NDArray, cam: NDArray, max_iter: int) -> NDArray:
    """:func:`disc_conic` on a camera vector: (3, 3), NaNs when no ellipse fits."""
    if q.shape[0] < 5:
        return np.full((3, 3), np.nan)
    u = _undistort_k(q, cam, max_iter)
    return _conic_of(u, np.ones(q.shape[0], np.bool_))


@kernel
def _true_centre_k(
    eL: NDArray, eR: NDArray, camL: NDArray, camR: NDArray, R: NDArray, max_iter: int
) -> NDArray:
    """(8,): ok (1 or 0), qL (2), qR (2), n_L (3) of :func:`true_centre_pixels`."""
    out = np.full(8, np.nan)
    out[0] = 0.0
    CL = _disc_conic_k(eL, camL, max_iter)
    CR = _disc_conic_k(eR, camR, max_iter)
    if not (np.isfinite(CL).all() and np.isfinite(CR).all()):
        return out
    nL, okL = _normals_k(CL)
    nR, okR = _normals_k(CR)
    if not (okL and okR):
        return out
    # the pair of candidates that agree best once the right one is rotated into L (Rᵀ n)
    nRL = nR @ R
    best, bi, bj = -np.inf, 0, 0
    for a in range(2):
        for b in range(2):
            d = nL[a, 0] * nRL[b, 0] + nL[a, 1] * nRL[b, 1] + nL[a, 2] * nRL[b, 2]
            if d > best:
                best, bi, bj = d, a, b
    n0 = nL[bi, 0] + nRL[bj, 0]
    n1 = nL[bi, 1] + nRL[bj, 1]
    n2 = nL[bi, 2] + nRL[bj, 2]
    nn = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    if not nn > 0:
        return out
    n0, n1, n2 = n0 / nn, n1 / nn, n2 / nn
    m0 = R[0, 0] * n0 + R[0, 1] * n1 + R[0, 2] * n2  # R n
    m1 = R[1, 0] * n0 + R[1, 1] * n1 + R[1, 2] * n2
    m2 = R[2, 0] * n0 + R[2, 1] * n1 + R[2, 2] * n2
    uLx, uLy, ok1 = _pole_k(CL, n0, n1, n2)
    uRx, uRy, ok2 = _pole_k(CR, m0, m1, m2)
    if not (ok1 and ok2):
        return out
    qLx, qLy = _project_k(camL, uLx, uLy)
    qRx, qRy = _project_k(camR, uRx, uRy)
    if not (
        math.isfinite(qLx) and math.isfinite(qLy) and math.isfinite(qRx) and math.isfinite(qRy)
    ):
        return out
    out[0] = 1.0
    out[1], out[2], out[3], out[4] = qLx, qLy, qRx, qRy
    out[5], out[6], out[7] = n0, n1, n2
    return out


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
