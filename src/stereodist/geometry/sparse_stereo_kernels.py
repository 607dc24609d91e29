"""Compiled kernels of :mod:`stereodist.geometry.sparse_stereo` (:mod:`stereodist.jit`):
point rectification, its Jacobians, triangulation with covariances.

Kept apart from the Python code that calls them: numba's on-disk cache is keyed by
this file's modification time. Checked against OpenCV (``cv2.undistortPoints``,
``cv2.reprojectImageTo3D``'s Q) and numpy references in
tests/geometry/test_sparse_stereo.py.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.lens_kernels import undistort_point_k
from stereodist.jit import kernel

__all__ = [
    "JACOBIAN_GRID_PX",
    "grid_jacobian_k",
    "rectify_k",
    "rectify_point_k",
    "triangulate_cov_k",
    "triangulate_k",
]

# Grid (px) on which rectification Jacobians are evaluated for the error propagation
# (the grid point nearest each pixel: grid_jacobian_k).
JACOBIAN_GRID_PX = 4.0


@kernel
def rectify_point_k(u: float, v: float, rp: NDArray[np.float64], max_iter: int, eps: float):
    """One raw pixel ``(u, v)`` -> its rectified pixel ``(x, y)``: the algorithm of
    ``cv2.undistortPoints(px, K, dist, R=R, P=P, criteria=(COUNT | EPS, max_iter,
    eps))``, compiled.

    ``rp``: (46,) the view's packed parameters
    (:func:`stereodist.geometry.sparse_stereo.pack_view`): the camera's lens vector
    (37,) (:func:`stereodist.geometry.lens_kernels.lens_vector`) and ``RR = P[:, :3] @
    R`` (row-major).

    OpenCV's iteration (:func:`stereodist.geometry.lens_kernels.undistort_point_k`),
    then ``RR`` and the perspective division. tests/geometry/test_sparse_stereo.py
    checks it against cv2.undistortPoints (1e-12 px).
    """
    RR = rp[37:46]
    x, y = undistort_point_k(u, v, rp, max_iter, eps)
    xx = RR[0] * x + RR[1] * y + RR[2]
    yy = RR[3] * x + RR[4] * y + RR[5]
    ww = 1.0 / (RR[6] * x + RR[7] * y + RR[8])
    return xx * ww, yy * ww


@kernel
def rectify_k(
    px: NDArray[np.float64], rp: NDArray[np.float64], max_iter: int, eps: float
) -> NDArray[np.float64]:
    """(N, 2) raw pixels -> (N, 2) rectified pixels (:func:`rectify_point_k`)."""
    out = np.empty((px.shape[0], 2))
    for i in range(px.shape[0]):
        out[i, 0], out[i, 1] = rectify_point_k(px[i, 0], px[i, 1], rp, max_iter, eps)
    return out


@kernel
def grid_jacobian_k(
    u: float, v: float, rp: NDArray[np.float64], max_iter: int, eps: float, J: NDArray[np.float64]
) -> None:
    """``J`` (2, 2) = d(rectified)/d(raw) at the grid point (``JACOBIAN_GRID_PX``) nearest
    the raw pixel ``(u, v)``: :meth:`stereodist.geometry.sparse_stereo.SparseStereo.rectify_jacobians` there (central
    differences, h = 0.5 px): the Jacobian changes by < 1 % over 4 px, far below what
    matters for a σ, and a grid point's Jacobian is the same number pair after pair."""
    g = JACOBIAN_GRID_PX
    h = 0.5
    gx = np.rint(u / g) * g  # (half to even, as Python's round)
    gy = np.rint(v / g) * g
    ax, ay = rectify_point_k(gx + h, gy + 0.0, rp, max_iter, eps)
    bx, by = rectify_point_k(gx - h, gy + 0.0, rp, max_iter, eps)
    cx, cy = rectify_point_k(gx + 0.0, gy + h, rp, max_iter, eps)
    dx, dy = rectify_point_k(gx + 0.0, gy - h, rp, max_iter, eps)
    J[0, 0] = (ax - bx) / (2 * h)
    J[1, 0] = (ay - by) / (2 * h)
    J[0, 1] = (cx - dx) / (2 * h)
    J[1, 1] = (cy - dy) / (2 * h)


@kernel
def triangulate_k(
    rl: NDArray[np.float64], rr: NDArray[np.float64], K5T: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N, 2) rectified left and right pixels -> (N, 3) points: the homogeneous point
    ``[x_L', y_L', x_R', y_R', 1] @ K5T`` (:class:`~stereodist.geometry.sparse_stereo.SparseStereo`'s (5, 4) matrix),
    divided by its last coordinate (zero disparity: infinities or NaN)."""
    n = rl.shape[0]
    X = np.empty((n, 3))
    for i in range(n):
        a, b, c, d = rl[i, 0], rl[i, 1], rr[i, 0], rr[i, 1]
        w = a * K5T[0, 3] + b * K5T[1, 3] + c * K5T[2, 3] + d * K5T[3, 3] + K5T[4, 3]
        for j in range(3):
            X[i, j] = (
                a * K5T[0, j] + b * K5T[1, j] + c * K5T[2, j] + d * K5T[3, j] + K5T[4, j]
            ) / w
    return X


@kernel
def triangulate_cov_k(
    raw_l: NDArray[np.float64],
    raw_r: NDArray[np.float64],
    rl: NDArray[np.float64],
    rr: NDArray[np.float64],
    s2: NDArray[np.float64],
    consts: NDArray[np.float64],
    max_iter: int,
    eps: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points and their covariances (:meth:`stereodist.geometry.sparse_stereo.SparseStereo.triangulate_with_covariance`).

    ARGUMENTS
        raw_l, raw_r: (N, 2) raw pixels; rl, rr: (N, 2) their rectified pixels. s2:
        (N,) pixel variances (px²). consts: (124,) :class:`~stereodist.geometry.sparse_stereo.SparseStereo`'s constants
        packed: K5T (5, 4), RQ (3, 3), q3 (3,), then each view's rectification
        parameters (46,) (:func:`rectify_point_k`). max_iter, eps: the undistortion's
        criteria.

    RETURNED VALUE
        ``(X (N, 3), C (N, 3, 3))``: :func:`triangulate_k`'s points, and
        ``s2 (G_L G_Lᵀ + G_R G_Rᵀ)`` with ``G_V = M_V J_V`` (the covariance method's
        docstring), J_V at the grid point nearest the raw pixel (:func:`grid_jacobian_k`).
    """
    K5T = consts[0:20].reshape(5, 4)
    RQ = consts[20:29].reshape(3, 3)
    q3 = consts[29:32]
    rpl = consts[32:78]
    rpr = consts[78:124]
    n = rl.shape[0]
    X = triangulate_k(rl, rr, K5T)
    C = np.empty((n, 3, 3))
    ML = np.empty((3, 2))
    MR = np.empty((3, 2))
    GL = np.empty((3, 2))
    GR = np.empty((3, 2))
    JL = np.empty((2, 2))
    JR = np.empty((2, 2))
    for i in range(n):
        grid_jacobian_k(raw_l[i, 0], raw_l[i, 1], rpl, max_iter, eps, JL)
        grid_jacobian_k(raw_r[i, 0], raw_r[i, 1], rpr, max_iter, eps, JR)
        a, b, c, d = rl[i, 0], rl[i, 1], rr[i, 0], rr[i, 1]
        w = a * K5T[0, 3] + b * K5T[1, 3] + c * K5T[2, 3] + d * K5T[3, 3] + K5T[4, 3]
        for r in range(3):
            # B = dX_L / d(x, y, d) = (R1ᵀ Q[:3, :3] - X_L Q[3, :3]) / w
            b0 = (RQ[r, 0] - X[i, r] * q3[0]) / w
            b1 = (RQ[r, 1] - X[i, r] * q3[1]) / w
            b2 = (RQ[r, 2] - X[i, r] * q3[2]) / w
            ML[r, 0] = b0 + b2
            ML[r, 1] = 0.5 * b1
            MR[r, 0] = -b2
            MR[r, 1] = ML[r, 1]
        for r in range(3):
            for k in range(2):
                GL[r, k] = ML[r, 0] * JL[0, k] + ML[r, 1] * JL[1, k]
                GR[r, k] = MR[r, 0] * JR[0, k] + MR[r, 1] * JR[1, k]
        for r in range(3):
            for k in range(3):
                v = GL[r, 0] * GL[k, 0] + GL[r, 1] * GL[k, 1]
                v += GR[r, 0] * GR[k, 0] + GR[r, 1] * GR[k, 1]
                C[i, r, k] = v * s2[i]
    return X, C
