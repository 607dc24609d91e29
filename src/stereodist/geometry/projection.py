"""Projection and undistortion of points through OpenCV's camera model.

Thin, shape-normalising wrappers around ``cv2.projectPoints`` and
``cv2.undistortPoints``. OpenCV 5 returns ``(N, 1, 2)`` from these; ours always
return arrays of the input's leading shape with a last axis of 2 or 3.

SYNOPSIS
    >>> import numpy as np
    >>> K = np.array([[350.0, 0, 320], [0, 350, 240], [0, 0, 1]])
    >>> q = project(np.array([[10.0, 0, 100]]), K, np.zeros(5))
    >>> q.round(3).tolist()
    [[355.0, 240.0]]
    >>> undistort(q, K, np.zeros(5)).round(6).tolist()   # normalised coordinates
    [[0.1, 0.0]]
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

# Undistortion is an iterative inversion of the distortion polynomial. OpenCV's default
# (5 iterations) leaves errors of ~0.1 px at the corners of a strong barrel lens; this
# converges to ~1e-9 px everywhere on the sensor of the seed's camera.
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)


def _as_points(a: ArrayLike, dim: int, name: str) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise ValueError(f"{name}: expected an array of shape (..., {dim}), got {arr.shape}")
    return arr


def project(
    points: ArrayLike,
    K: ArrayLike,
    dist: ArrayLike,
    *,
    rvec: ArrayLike | None = None,
    tvec: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Project 3D points to distorted pixels.

    ARGUMENTS
        points: (..., 3) points in mm, in the frame of ``rvec, tvec`` (the camera
            frame when both are None).
        K: (3, 3) intrinsics; dist: (n,) OpenCV distortion coefficients.
        rvec, tvec: optional (3,) Rodrigues rotation and translation that map the
            points into the camera frame (``x_cam = R(rvec) @ x + tvec``).

    RETURNED VALUE
        (..., 2) pixel coordinates (x, y). Points at or behind the camera (z <= 0)
        give NaN.
    """
    p = _as_points(points, 3, "points")
    flat = p.reshape(-1, 3)
    rv = np.zeros(3) if rvec is None else np.asarray(rvec, np.float64).reshape(3)
    tv = np.zeros(3) if tvec is None else np.asarray(tvec, np.float64).reshape(3)
    if flat.shape[0] == 0:
        return np.zeros((*p.shape[:-1], 2))
    q, _ = cv2.projectPoints(
        flat.reshape(-1, 1, 3),
        rv,
        tv,
        np.asarray(K, np.float64),
        np.asarray(dist, np.float64).ravel(),
    )
    q = q.reshape(-1, 2)
    Rm = cv2.Rodrigues(rv)[0]
    z = flat @ Rm[2] + tv[2]
    q[z <= 0] = np.nan
    return q.reshape(*p.shape[:-1], 2)


def undistort(
    pixels: ArrayLike,
    K: ArrayLike,
    dist: ArrayLike,
    *,
    R: ArrayLike | None = None,
    P: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Remove lens distortion from pixels (the sparse inverse of :func:`project`).

    ARGUMENTS
        pixels: (..., 2) distorted pixel coordinates (x, y).
        K, dist: the camera's intrinsics and distortion.
        R: optional (3, 3) rotation applied after undistortion (a rectification R1/R2).
        P: optional (3, 3) or (3, 4) new projection; without it the result is in
            normalised coordinates (x/z, y/z).

    RETURNED VALUE
        (..., 2) undistorted coordinates: pixels of ``P`` if given, else normalised.
    """
    q = _as_points(pixels, 2, "pixels")
    flat = q.reshape(-1, 1, 2)
    if flat.shape[0] == 0:
        return np.zeros_like(q)
    out = cv2.undistortPoints(
        flat,
        np.asarray(K, np.float64),
        np.asarray(dist, np.float64).ravel(),
        R=None if R is None else np.asarray(R, np.float64),
        P=None if P is None else np.asarray(P, np.float64),
        criteria=UNDISTORT_CRITERIA,
    )
    return out.reshape(q.shape)


def pixel_rays(pixels: ArrayLike, K: ArrayLike, dist: ArrayLike) -> NDArray[np.float64]:
    """Unit viewing rays, in the camera frame, of distorted pixels.

    ARGUMENTS
        pixels: (..., 2) pixel coordinates; K, dist: the camera.

    RETURNED VALUE
        (..., 3) unit vectors with z > 0.
    """
    n = undistort(pixels, K, dist)
    v = np.concatenate([n, np.ones((*n.shape[:-1], 1))], axis=-1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
