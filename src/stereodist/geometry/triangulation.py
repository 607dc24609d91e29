"""From matched pixels to 3D points: the seed's Q path and the sparse path.

Two ways to a 3D point, which agree to numerical precision:

- **Q path** (the seed's): a rectified left pixel ``(x, y)`` and its disparity
  ``d = x_left' - x_right'`` give ``Q @ (x, y, d, 1)``, a homogeneous point in the
  rectified left frame ``L'`` (:func:`points_from_disparity`).
- **Sparse path** (the live system's): undistort and rectify *only the detected
  points* with ``cv2.undistortPoints(R, P)`` (:func:`rectify_points`), take their
  disparity, apply Q and rotate back into the unrectified left frame ``L`` with
  ``R1.T`` (:func:`triangulate`). No image is ever remapped.

A slow reference, :func:`triangulate_midpoint`, intersects the two viewing rays
(midpoint of the shortest segment between them) without any rectification; the
tests use it to check the fast path, and :mod:`stereodist.geometry.uncertainty`
uses it to differentiate through calibration parameters.

SYNOPSIS
    >>> import numpy as np
    >>> from stereodist.rig import Camera, StereoRig
    >>> K = np.array([[350.0, 0, 319.5], [0, 350, 239.5], [0, 0, 1]])
    >>> cam = Camera(K=K, dist=np.zeros(5), image_size=(640, 480))
    >>> rig = StereoRig(left=cam, right=cam, R=np.eye(3), T=np.array([-60.0, 0, 0]))
    >>> X = np.array([[10.0, -5.0, 120.0]])
    >>> qL, qR = cam.project(X), cam.project(X + rig.T)
    >>> res = triangulate(rig, qL, qR)
    >>> res.points_L.round(6).tolist(), res.disparity_px.round(3).tolist()
    ([[10.0, -5.0, 120.0]], [175.0])

Conventions (docs/conventions.md): mm; ``x_R = R @ x_L + T``; 3D results are in the
unrectified left frame ``L``; pixels (x, y) with pixel centres at integers.

Degenerate input: a disparity that is not positive (or not finite) has no point in
front of both cameras. Such rows come back as NaN with ``valid[i] = False``; no
exception is raised (this runs in the live system's hot path).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.projection import pixel_rays
from stereodist.geometry.rectification import bouguet
from stereodist.rig import Camera, Rectification, StereoRig

# Iterations of OpenCV's undistortion for the hot path. projection.UNDISTORT_CRITERIA
# (200 iterations, eps 1e-14, which is never reached) costs ~3 ms per 150 points; the
# fixed-point iteration has converged to < 1e-7 px after 20 iterations everywhere on
# the sensor of seed-like rigs (k1 ≈ -0.33), so 40 leaves a wide margin at ~0.35 ms
# (tests/geometry/test_triangulation.py checks the agreement on several rig variants).
FAST_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-14)

__all__ = [
    "FAST_UNDISTORT_CRITERIA",
    "Triangulation",
    "points_from_disparity",
    "rectification_of",
    "rectify_points",
    "triangulate",
    "triangulate_midpoint",
]


def _points2(a: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (2,):
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (N, 2), got {arr.shape}")
    return arr


def rectify_points(
    pixels: ArrayLike, camera: Camera, R: ArrayLike, P: ArrayLike
) -> NDArray[np.float64]:
    """Undistort and rectify distorted pixels (no image remap).

    SYNOPSIS
        qL_rect = rectify_points(qL, rig.left, rect.R1, rect.P1)

    ARGUMENTS
        pixels: (N, 2) distorted pixel coordinates (x, y) in the raw image.
        camera: the camera that saw them (K, dist).
        R: (3, 3) rectifying rotation of that camera (``R1`` or ``R2``).
        P: (3, 4) or (3, 3) projection of the rectified camera (``P1`` or ``P2``).

    RETURNED VALUE
        (N, 2) pixel coordinates in the rectified image; the same pixel a remap with
        ``initUndistortRectifyMap(K, dist, R, P)`` would put the point at. Undistortion
        iterates to ~1e-9 px (``FAST_UNDISTORT_CRITERIA``), not OpenCV's 5 iterations.
    """
    q = _points2(pixels, "pixels")
    if q.shape[0] == 0:
        return np.zeros((0, 2))
    out = cv2.undistortPoints(
        q.reshape(-1, 1, 2),
        camera.K,
        camera.dist,
        R=np.asarray(R, np.float64),
        P=np.asarray(P, np.float64),
        criteria=FAST_UNDISTORT_CRITERIA,
    )
    return out.reshape(-1, 2)


def points_from_disparity(Q: ArrayLike, xy: ArrayLike, disparity: ArrayLike) -> NDArray[np.float64]:
    """The seed's Q path: rectified left pixel + disparity -> 3D in the rectified frame.

    SYNOPSIS
        X_rect = points_from_disparity(rect.Q, qL_rect, qL_rect[:, 0] - qR_rect[:, 0])

    ARGUMENTS
        Q: (4, 4) disparity-to-depth matrix from ``cv2.stereoRectify``.
        xy: (N, 2) rectified left pixel coordinates.
        disparity: (N,) disparities ``x_left' - x_right'`` in px.

    RETURNED VALUE
        (N, 3) points in the rectified left frame ``L'`` (mm). Rows whose disparity
        is not positive or not finite are NaN (no exception). Rotate into ``L`` with
        ``X @ R1`` (that is ``R1.T @ X`` per point).
    """
    xy = _points2(xy, "xy")
    d = np.asarray(disparity, np.float64).reshape(-1)
    if d.shape[0] != xy.shape[0]:
        raise ValueError(f"disparity: expected {xy.shape[0]} values, got {d.shape[0]}")
    Qm = np.asarray(Q, np.float64)
    h = np.column_stack([xy, d, np.ones_like(d)]) @ Qm.T
    with np.errstate(divide="ignore", invalid="ignore"):
        X = h[:, :3] / h[:, 3:4]
    bad = ~(np.isfinite(d) & (d > 0)) | ~np.all(np.isfinite(X), axis=1)
    X[bad] = np.nan
    return X


def rectification_of(rig: StereoRig) -> Rectification:
    """The rig's attached rectification, or Bouguet's (``cv2.stereoRectify``, alpha 0).

    Any rectification gives the same 3D points; attach one to the rig
    (``rig.with_rectification(...)``) to avoid recomputing it (~0.2 ms) per call.
    """
    if rig.rectification is not None:
        return rig.rectification
    return bouguet(rig)


@dataclass(frozen=True)
class Triangulation:
    """Result of :func:`triangulate` (N matched points).

    points_L: (N, 3) mm in the unrectified left frame L; NaN where not valid.
    left_rect, right_rect: (N, 2) rectified pixels of the left/right detections.
    disparity_px: (N,) ``x_left' - x_right'``.
    vertical_px: (N,) epipolar mismatch ``y_left' - y_right'`` (0 for a perfect rig
        and perfect detections; a growing value means the rig flexed or the
        calibration does not fit).
    valid: (N,) bool, False where the disparity is not positive / not finite.

    ``np.asarray(result)`` is ``points_L`` (the ``(N, 3)`` of notes/api.md).
    """

    points_L: NDArray[np.float64]
    left_rect: NDArray[np.float64]
    right_rect: NDArray[np.float64]
    disparity_px: NDArray[np.float64]
    vertical_px: NDArray[np.float64]
    valid: NDArray[np.bool_]

    def __array__(self, dtype=None, copy=None) -> NDArray[np.float64]:
        a = self.points_L if dtype is None else self.points_L.astype(dtype)
        return a.copy() if copy else a


def triangulate(
    rig: StereoRig,
    px_left: ArrayLike,
    px_right: ArrayLike,
    *,
    rectification: Rectification | None = None,
) -> Triangulation:
    """Sparse triangulation of matched raw pixels into the left camera frame.

    SYNOPSIS
        res = triangulate(rig, qL, qR)
        res.points_L      # (N, 3) mm, frame L
        res.vertical_px   # (N,) epipolar mismatch

    ARGUMENTS
        rig: the calibrated rig; its attached rectification is used if present.
        px_left, px_right: (N, 2) raw (distorted) pixels of the same N points.
        rectification: optional override of the rectification to use (Bouguet's,
            i.e. R1/R2 rotations; Hartley's is not supported here).

    RETURNED VALUE
        A :class:`Triangulation`. Points with disparity <= 0 are NaN and flagged
        invalid; no exception is raised for them.
    """
    qL = _points2(px_left, "px_left")
    qR = _points2(px_right, "px_right")
    if qL.shape != qR.shape:
        raise ValueError(f"px_left and px_right differ in shape: {qL.shape} vs {qR.shape}")
    rect = rectification if rectification is not None else rectification_of(rig)
    if rect.method != "bouguet":
        raise ValueError("triangulate needs a Bouguet (rotation) rectification, got hartley")
    rl = rectify_points(qL, rig.left, rect.R1, rect.P1)
    rr = rectify_points(qR, rig.right, rect.R2, rect.P2)
    d = rl[:, 0] - rr[:, 0]
    X_rect = points_from_disparity(rect.Q, rl, d)
    X = X_rect @ rect.R1  # rows: R1.T @ x
    valid = np.all(np.isfinite(X), axis=1)
    return Triangulation(
        points_L=X,
        left_rect=rl,
        right_rect=rr,
        disparity_px=d,
        vertical_px=rl[:, 1] - rr[:, 1],
        valid=valid,
    )


def triangulate_midpoint(
    rig: StereoRig, px_left: ArrayLike, px_right: ArrayLike
) -> NDArray[np.float64]:
    """Slow reference: midpoint of the common perpendicular of the two viewing rays.

    SYNOPSIS
        X = triangulate_midpoint(rig, qL, qR)     # (N, 3) mm, frame L

    ARGUMENTS
        rig: the rig (no rectification used). px_left, px_right: (N, 2) raw pixels.

    RETURNED VALUE
        (N, 3) points in L. Equals :func:`triangulate` for exact correspondences;
        for noisy ones both are consistent estimators but not identical (the Q path
        ignores the vertical mismatch). Parallel rays, or an intersection behind
        either camera, give NaN.
    """
    qL = _points2(px_left, "px_left")
    qR = _points2(px_right, "px_right")
    vL = pixel_rays(qL, rig.left.K, rig.left.dist)  # in L
    vR = pixel_rays(qR, rig.right.K, rig.right.dist) @ rig.R  # R.T @ v: into L
    cR = -rig.R.T @ rig.T  # right camera centre in L
    # the closest points s vL and cR + t vR: least squares of  s vL - t vR = cR
    A = np.stack([vL, -vR], axis=2)  # (N, 3, 2)
    AtA = np.einsum("nki,nkj->nij", A, A)
    Atb = np.einsum("nki,k->ni", A, cR)
    with np.errstate(divide="ignore", invalid="ignore"):
        det = AtA[:, 0, 0] * AtA[:, 1, 1] - AtA[:, 0, 1] ** 2
        s = (AtA[:, 1, 1] * Atb[:, 0] - AtA[:, 0, 1] * Atb[:, 1]) / det
        t = (AtA[:, 0, 0] * Atb[:, 1] - AtA[:, 0, 1] * Atb[:, 0]) / det
    X = 0.5 * (s[:, None] * vL + (cR + t[:, None] * vR))
    bad = ~(np.isfinite(s) & np.isfinite(t) & (s > 0) & (t > 0)) | (np.abs(det) < 1e-15)
    X[bad] = np.nan
    return X
