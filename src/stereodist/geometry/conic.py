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

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.conic_kernels import (
    conic6,
    disc_conic_k,
    normals_k,
    true_centre_k,
)
from stereodist.geometry.lens_kernels import lens_vector, project_normalised_k
from stereodist.geometry.plane_kernels import plane_basis_k
from stereodist.geometry.triangulation import FAST_UNDISTORT_CRITERIA
from stereodist.jit import warm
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
    to unit norm, or NaNs when no ellipse fits. (The compiled :func:`hf_fit`, on
    coordinates centred and scaled to unit rms.)
    """
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 5:
        return np.full(6, np.nan)
    out = conic6(np.ascontiguousarray(p), np.ones(p.shape[0], np.bool_))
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
        :func:`~stereodist.geometry.lens_kernels.undistort_exact_k`), so ``C`` is the exact perspective image of a circle.
        NaNs when no ellipse fits.
    """
    q = _points(edge_px)
    if q.shape[0] < 5:
        return np.full((3, 3), np.nan)
    return disc_conic_k(q, lens_vector(camera), _UNDISTORT_ITER)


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
    n, ok = normals_k(C)
    return n if ok else np.full((2, 3), np.nan)


def _points(a: ArrayLike) -> NDArray[np.float64]:
    """(N, 2) C-contiguous float64 of a point array (no copy when it already is)."""
    q = np.asarray(a, np.float64)
    if q.ndim != 2 or q.shape[-1] != 2 or not q.flags.c_contiguous:
        q = np.ascontiguousarray(q.reshape(-1, 2))
    return q


_UNDISTORT_ITER = int(FAST_UNDISTORT_CRITERIA[1])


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
    (z = 1: in front; OpenCV's ``projectPoints`` model, compiled: ``lens_kernels.project_normalised_k``)."""
    u, v = np.asarray(uv, np.float64).reshape(2).tolist()
    return np.array(project_normalised_k(lens_vector(camera), u, v))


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

    One compiled call (:func:`true_centre_k`): both outlines undistorted
    (:func:`disc_conic`), the conics' normals (:func:`disc_normals`), the poles
    (:func:`centre_image`) and their projections (:func:`project_normalised`).
    """
    out = true_centre_k(
        _points(edge_left),
        _points(edge_right),
        lens_vector(rig.left),
        lens_vector(rig.right),
        rig.R,
        _UNDISTORT_ITER,
    )
    if out[0] != 1.0:
        return None
    return out[1:3], out[3:5], out[5:8]


def warm_kernels() -> None:
    """Compile (or load from the cache) this module's kernels now (:func:`stereodist.jit.warm`):
    call from the code that builds a target using them, before a source starts."""
    K = np.array([[350.0, 0, 320], [0, 350, 240], [0, 0, 1]])
    cam0 = Camera(K=K, dist=np.array([-0.2, 0.05, 0, 0, 0]), image_size=(640, 480))
    rig = StereoRig(left=cam0, right=cam0, R=np.eye(3), T=np.array([-60.0, 0, 0]))
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    q = np.ascontiguousarray(np.stack([320 + 8 * np.cos(t), 240 + 6 * np.sin(t)], 1))
    cam = lens_vector(rig.left)
    warm(true_centre_k, q, q, cam, lens_vector(rig.right), rig.R, _UNDISTORT_ITER)
    warm(disc_conic_k, q, cam, _UNDISTORT_ITER)
    warm(conic6, q, np.ones(q.shape[0], np.bool_))
    warm(normals_k, np.diag([1.0, 1.0, -1.0]))
    warm(project_normalised_k, cam, 0.1, 0.1)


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
    w = plane_basis_k(n)[0]
    qa, qb, qc = w @ C @ w, 2.0 * (c1 @ C @ w), c1 @ C @ c1
    disc = qb * qb - 4 * qa * qc
    if not (qa != 0 and disc > 0):
        return np.full(3, np.nan)
    r1 = 0.5 * abs(np.sqrt(disc) / qa)  # half the chord through the centre: the radius
    return c1 * (float(radius) / r1)
