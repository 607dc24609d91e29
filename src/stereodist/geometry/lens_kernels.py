"""The lens model of :class:`stereodist.rig.Camera` (OpenCV's) for compiled kernels.

One implementation of the distortion polynomial and of OpenCV's undistortion step,
used by every kernel that projects or undistorts points (point rectification in
:mod:`stereodist.geometry.sparse_stereo_kernels`, the discs' true centres in
:mod:`stereodist.geometry.conic_kernels`, the cup rim's projection in
:mod:`stereodist.geometry.rim_kernels`), and the two undistortion loops around the
step: :func:`undistort_point_k` (OpenCV's, stopping at a reprojection error: what
``cv2.undistortPoints`` gives, to 1e-12 px; point rectification) and
:func:`undistort_exact_k` (started at the exact inverse by Newton's method, stopping
where the iterate repeats: the distortion's exact inverse; the discs' conics).
Checked against OpenCV in tests/geometry/test_sparse_stereo.py and
tests/targets/test_circles_kernels.py (``TestTrueCentreKernel.test_distortion_models_as_opencv``).

A camera is passed to kernels as one float64 vector (:func:`lens_vector`, (37,)):

====== =====================================================================
index  content
====== =====================================================================
0:4    fx, fy, cx, cy (pixels; the skew of K is ignored, as OpenCV's
       projectPoints/undistortPoints do)
4:18   the 14 distortion coefficients in OpenCV's order, zero-padded
       (k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 τx τy)
18:27  the tilted-sensor matrix (row-major; the identity without tilt)
27:36  its inverse (row-major)
36     1.0 when the sensor is tilted (τx or τy non-zero), else 0.0
====== =====================================================================

Normalised coordinates are (x, y) = (X/Z, Y/Z) in the camera frame; pixels (x, y)
as everywhere (docs/conventions.md).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import inline_kernel, kernel

LENS_LEN = 37
_CACHE: dict[int, tuple[Any, NDArray[np.float64]]] = {}


def tilt_matrices(tau_x: float, tau_y: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """OpenCV's ``computeTiltProjectionMatrix``: the (3, 3) tilted-sensor matrix and its
    inverse (the identity twice for a sensor without tilt)."""
    if tau_x == 0.0 and tau_y == 0.0:
        return np.eye(3), np.eye(3)
    cx, sx, cy, sy = math.cos(tau_x), math.sin(tau_x), math.cos(tau_y), math.sin(tau_y)
    rot_x = np.array([[1.0, 0, 0], [0, cx, sx], [0, -sx, cx]])
    rot_y = np.array([[cy, 0, -sy], [0, 1.0, 0], [sy, 0, cy]])
    rxy = rot_y @ rot_x
    proj_z = np.array([[rxy[2, 2], 0, -rxy[0, 2]], [0, rxy[2, 2], -rxy[1, 2]], [0, 0, 1.0]])
    inv_proj_z = np.array(
        [
            [1.0 / rxy[2, 2], 0, rxy[0, 2] / rxy[2, 2]],
            [0, 1.0 / rxy[2, 2], rxy[1, 2] / rxy[2, 2]],
            [0, 0, 1.0],
        ]
    )
    return proj_z @ rxy, rxy.T @ inv_proj_z


def lens_vector(camera: Any) -> NDArray[np.float64]:
    """(37,) read-only float64 vector of ``camera`` (a :class:`~stereodist.rig.Camera`:
    ``K`` (3, 3), ``dist`` (5/8/12/14,)) in the layout of this module's docstring;
    cached per camera object."""
    hit = _CACHE.get(id(camera))
    if hit is not None and hit[0] is camera:
        return hit[1]
    v = np.zeros(LENS_LEN)
    K = np.asarray(camera.K, np.float64)
    v[0:4] = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    d = np.asarray(camera.dist, np.float64).ravel()
    v[4 : 4 + d.size] = d
    tilt, itilt = tilt_matrices(float(v[16]), float(v[17]))
    v[18:27] = tilt.ravel()
    v[27:36] = itilt.ravel()
    v[36] = 1.0 if (v[16] != 0.0 or v[17] != 0.0) else 0.0
    v.setflags(write=False)
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[id(camera)] = (camera, v)
    return v


@kernel
def distort(k: NDArray[np.float64], x: float, y: float) -> tuple[float, float]:
    """(xd, yd): the normalised point (x, y) through OpenCV's distortion polynomial
    (radial k1 k2 k3, rational k4 k5 k6, tangential p1 p2, thin prism s1..s4) with the
    coefficients ``k`` (14,) — before the sensor tilt and the intrinsics."""
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    a1 = 2.0 * x * y
    a2 = r2 + 2.0 * x * x
    a3 = r2 + 2.0 * y * y
    cdist = 1.0 + k[0] * r2 + k[1] * r4 + k[4] * r6
    icdist2 = 1.0 / (1.0 + k[5] * r2 + k[6] * r4 + k[7] * r6)
    xd = x * cdist * icdist2 + k[2] * a1 + k[3] * a2 + k[8] * r2 + k[9] * r4
    yd = y * cdist * icdist2 + k[2] * a3 + k[3] * a1 + k[10] * r2 + k[11] * r4
    return xd, yd


@kernel
def homography(t: NDArray[np.float64], x: float, y: float) -> tuple[float, float]:
    """(x', y'): the point (x, y) through the (9,) row-major 3x3 matrix ``t`` with the
    perspective division (a zero third coordinate divides by 1, as OpenCV does)."""
    vx = t[0] * x + t[1] * y + t[2]
    vy = t[3] * x + t[4] * y + t[5]
    vz = t[6] * x + t[7] * y + t[8]
    ip = 1.0 / vz if vz != 0.0 else 1.0
    return ip * vx, ip * vy


@kernel
def undistort_step(
    k: NDArray[np.float64], x: float, y: float, x0: float, y0: float
) -> tuple[float, float, bool]:
    """(x', y', ok): one step of OpenCV's ``undistortPoints`` fixed-point iteration
    ``x' = (x0 - delta(x)) / radial(x)`` from the estimate (x, y) for the distorted
    normalised point (x0, y0); ok False (and (x, y) unchanged) where the radial factor
    is negative (the model does not invert there)."""
    r2 = x * x + y * y
    icdist = (1.0 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2) / (
        1.0 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2
    )
    if icdist < 0.0:
        return x, y, False
    dx = 2.0 * k[2] * x * y + k[3] * (r2 + 2.0 * x * x) + k[8] * r2 + k[9] * r2 * r2
    dy = k[2] * (r2 + 2.0 * y * y) + 2.0 * k[3] * x * y + k[10] * r2 + k[11] * r2 * r2
    return (x0 - dx) * icdist, (y0 - dy) * icdist, True


@kernel
def project_normalised_k(lens: NDArray[np.float64], x: float, y: float) -> tuple[float, float]:
    """(u, v): the raw pixel of the normalised point (x, y) (z = 1) through the lens
    vector ``lens`` (37,) (OpenCV's projectPoints model: distortion, sensor tilt,
    intrinsics)."""
    xd, yd = distort(lens[4:18], x, y)
    if lens[36] != 0.0:
        xd, yd = homography(lens[18:27], xd, yd)
    return xd * lens[0] + lens[2], yd * lens[1] + lens[3]


@inline_kernel
def undistort_point_k(
    u: float, v: float, lens: NDArray[np.float64], max_iter: int, eps: float
) -> tuple[float, float]:
    """(x, y): the normalised point of the raw pixel ``(u, v)`` by OpenCV's
    ``cv2.undistortPoints(px, K, dist, criteria=(COUNT | EPS, max_iter, eps))``
    iteration, compiled (``lens``: the camera's lens vector, its first 37 values used).

    The same iteration as OpenCV's: undo the tilt, then ``x = (x0 - delta(x)) *
    icdist(x)`` (:func:`undistort_step`) until the reprojection error is below ``eps``
    px or ``max_iter`` iterations; the normalised pixel when the radial factor turns
    negative. :func:`stereodist.geometry.sparse_stereo_kernels.rectify_point_k` adds
    R and P; tests/geometry/test_sparse_stereo.py checks them against
    cv2.undistortPoints (1e-12 px).
    """
    fx, fy, cx, cy = lens[0], lens[1], lens[2], lens[3]
    k = lens[4:18]
    T = lens[18:27]
    ifx = 1.0 / fx
    ify = 1.0 / fy
    x, y = homography(lens[27:36], (u - cx) * ifx, (v - cy) * ify)
    x0 = x
    y0 = y
    error = np.inf
    j = 0
    while j < max_iter and not error < eps:
        j += 1
        x, y, ok = undistort_step(k, x, y, x0, y0)
        if not ok:  # the model does not invert here: the normalised pixel
            x = (u - cx) * ifx
            y = (v - cy) * ify
            break
        # the reprojection error of this estimate (px)
        xd, yd = distort(k, x, y)
        xd0, yd0 = homography(T, xd, yd)
        ex = xd0 * fx + cx - u
        ey = yd0 * fy + cy - v
        error = math.sqrt(ex * ex + ey * ey)
    return x, y


@kernel
def newton_inverse_k(x0: float, y0: float, k: NDArray) -> tuple:
    """(x, y, ok): the normalised point whose distortion (radial, rational,
    tangential, thin prism; coefficients ``k`` (14,)) is (x0, y0), by Newton's method
    from (x0, y0) (quadratic convergence: 3-5 steps to rounding); ok False when it
    does not converge in 8 steps."""
    x, y = x0, y0
    for _it in range(8):
        r2 = x * x + y * y
        cd = 1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2
        den = 1 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2
        dcd = k[0] + (2 * k[1] + 3 * k[4] * r2) * r2
        dden = k[5] + (2 * k[6] + 3 * k[7] * r2) * r2
        if not (den != 0 and cd / den > 0):
            return x0, y0, False
        R = cd / den
        dR = (dcd * den - cd * dden) / (den * den)
        px = k[8] + 2 * k[9] * r2
        py = k[10] + 2 * k[11] * r2
        fx = x * R + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x) + (k[8] + k[9] * r2) * r2 - x0
        fy = y * R + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y + (k[10] + k[11] * r2) * r2 - y0
        j00 = R + 2 * x * x * dR + 2 * k[2] * y + 6 * k[3] * x + 2 * x * px
        j01 = 2 * x * y * dR + 2 * k[2] * x + 2 * k[3] * y + 2 * y * px
        j10 = 2 * x * y * dR + 2 * k[2] * x + 2 * k[3] * y + 2 * x * py
        j11 = R + 2 * y * y * dR + 6 * k[2] * y + 2 * k[3] * x + 2 * y * py
        det = j00 * j11 - j01 * j10
        if not (det != 0 and math.isfinite(det)):
            return x0, y0, False
        dx = (j11 * fx - j01 * fy) / det
        dy = (j00 * fy - j10 * fx) / det
        x -= dx
        y -= dy
        if abs(dx) + abs(dy) <= 1e-15 * (1.0 + abs(x) + abs(y)):
            return x, y, True
    return x0, y0, False


@kernel
def undistort_exact_k(q: NDArray, cam: NDArray, max_iter: int) -> NDArray:
    """(N, 2) normalised coordinates of the (N, 2) raw pixels ``q``: OpenCV's iterative
    ``undistortPoints`` (its fixed-point iteration, at most ``max_iter`` steps).

    The iteration's fixed point is the exact inverse of the distortion, which
    Newton's method (:func:`newton_inverse_k`) reaches in a few steps; the fixed-point
    steps then start there and stop once an iterate repeats (exactly, or alternating
    between two neighbouring floats), where more steps would not change it. Where
    OpenCV's ``max_iter`` steps converge this is its result to rounding (1e-16);
    where Newton fails (far outside the calibrated field, where the model's inverse
    is not unique) the steps start from the distorted point, as OpenCV's."""
    fx, fy, cx, cy = cam[0], cam[1], cam[2], cam[3]
    k = cam[4:18]
    ifx, ify = 1.0 / fx, 1.0 / fy
    tilt = cam[36] != 0
    it = cam[27:36]
    out = np.empty((q.shape[0], 2))
    for i in range(q.shape[0]):
        u, v = q[i, 0], q[i, 1]
        x = (u - cx) * ifx
        y = (v - cy) * ify
        if tilt:
            x, y = homography(it, x, y)
        x0, y0 = x, y
        x, y, _ok = newton_inverse_k(x0, y0, k)
        xp, yp = np.nan, np.nan  # the iterate before the last
        for _j in range(max_iter):
            xn, yn, ok = undistort_step(k, x, y, x0, y0)
            if not ok:
                x = (u - cx) * ifx
                y = (v - cy) * ify
                break
            if (xn == x and yn == y) or (xn == xp and yn == yp):
                break
            xp, yp = x, y
            x, y = xn, yn
        out[i, 0] = x
        out[i, 1] = y
    return out
