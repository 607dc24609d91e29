"""Compiled kernel of the face's disparity surface: the robust quadratic fit of
:func:`stereodist.targets.face_depth.fit_quadratic` in one call.

:func:`fit_quadratic_k` runs the same steps as the numpy function (centred and scaled
coordinates; ordinary least squares; Tukey re-weightings at 4.685 x the robust scale,
1.4826 MAD, at least ``floor_px``; a plane below ``min_quadratic`` points; the
inliers and their rms), as loops: ~15 µs against ~300 µs per call for the numpy
function's few dozen small array operations (``face-mouth`` fits one surface a
pair). The 6 x 6 normal equations are solved by Gaussian elimination with partial
pivoting where numpy calls LAPACK, and the sums run in another order, so the
coefficients agree with numpy's to rounding (~1e-15 relative), not bit for bit;
tests/targets/test_face_fit_kernels.py checks the two on random, outlying and
degenerate point sets.

SYNOPSIS
    >>> import numpy as np
    >>> x, y = np.meshgrid(np.arange(0.0, 100, 20), np.arange(0.0, 100, 20))
    >>> d = 50 + 0.1 * x - 0.05 * y + 1e-3 * x * y
    >>> coef, origin, scale, rms, inl = fit_quadratic_k(
    ...     x.ravel(), y.ravel(), d.ravel(), 0.25, 2, 12, -1.0)
    >>> bool(inl.all()), round(float(coef[0]), 6), origin, rms < 1e-6  # d at the origin
    (True, 53.6, (40.0, 40.0), True)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import kernel, warm


@kernel
def _solve(M: NDArray[np.float64], b: NDArray[np.float64], out: NDArray[np.float64]) -> bool:
    """``out = M^-1 b`` for a small (k, k) ``M`` (Gaussian elimination, partial
    pivoting; ``M`` and ``b`` are overwritten); False when a pivot is exactly 0 (what
    makes LAPACK, hence numpy, raise ``LinAlgError``)."""
    k = len(b)
    for c in range(k):
        p = c
        for r in range(c + 1, k):
            if abs(M[r, c]) > abs(M[p, c]):
                p = r
        if M[p, c] == 0.0:
            return False
        if p != c:
            for j in range(k):
                M[c, j], M[p, j] = M[p, j], M[c, j]
            b[c], b[p] = b[p], b[c]
        for r in range(c + 1, k):
            f = M[r, c] / M[c, c]
            for j in range(c, k):
                M[r, j] -= f * M[c, j]
            b[r] -= f * b[c]
    for c in range(k - 1, -1, -1):
        t = b[c]
        for j in range(c + 1, k):
            t -= M[c, j] * out[j]
        out[c] = t / M[c, c]
    return True


@kernel
def fit_quadratic_k(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    d: NDArray[np.float64],
    floor_px: float,
    passes: int,
    min_quadratic: int,
    inlier_px: float,
) -> tuple[NDArray[np.float64], tuple[float, float], float, float, NDArray[np.bool_]]:
    """Robust least-squares quadratic ``d(x, y)`` (:func:`~stereodist.targets.
    face_depth.fit_quadratic`'s steps).

    ARGUMENTS
        x, y, d: (N,) float64 pixels and disparities, N >= 1. floor_px: the least
        robust scale. passes: Tukey re-weightings after the first solve.
        min_quadratic: fewer points fit a plane (the quadratic terms 0). inlier_px:
        the inliers' tolerance (px), or < 0 for 3 x the robust scale.

    RETURNED VALUE
        ``(coef (6,), (ox, oy), scale, rms_px, inlier (N,))``: the coefficients of
        ``1, u, v, u², uv, v²`` with ``u = (x - ox) / scale``, ``v = (y - oy) /
        scale``; the inliers' rms residual (inf: none) and which points they are:
        the fields of :class:`~stereodist.targets.face_depth.Quadratic`, in order.
    """
    n = len(d)
    ox = 0.0
    oy = 0.0
    for i in range(n):
        ox += x[i]
        oy += y[i]
    ox /= n
    oy /= n
    s = 1.0
    for i in range(n):
        h = math.hypot(x[i] - ox, y[i] - oy)
        if h > s:
            s = h
    A = np.empty((n, 6))
    for i in range(n):
        u = (x[i] - ox) / s
        v = (y[i] - oy) / s
        A[i, 0] = 1.0
        A[i, 1] = u
        A[i, 2] = v
        A[i, 3] = u * u
        A[i, 4] = u * v
        A[i, 5] = v * v
    k = 6 if n >= min_quadratic else 3
    wgt = np.ones(n)
    coef = np.zeros(6)
    sol = np.zeros(k)
    M = np.empty((k, k))
    b = np.empty(k)
    r = np.empty(n)
    scale = floor_px
    for _ in range(passes + 1):
        for a in range(k):
            for c in range(k):
                t = 0.0
                for i in range(n):
                    t += A[i, a] * A[i, c] * wgt[i]
                M[a, c] = t + (1e-9 if a == c else 0.0)
            t = 0.0
            for i in range(n):
                t += A[i, a] * wgt[i] * d[i]
            b[a] = t
        if not _solve(M, b, sol):
            break
        for a in range(k):
            coef[a] = sol[a]
        for i in range(n):
            t = 0.0
            for a in range(k):
                t += A[i, a] * coef[a]
            r[i] = d[i] - t
        med = np.median(r)
        mad = np.median(np.abs(r - med))
        scale = max(1.4826 * mad, floor_px)
        wsum = 0.0
        for i in range(n):
            t = r[i] / (4.685 * scale)
            wgt[i] = (1.0 - t * t) ** 2 if abs(t) < 1.0 else 0.0
            wsum += wgt[i]
        if wsum < 4.0:
            break
    tol = 3.0 * scale if inlier_px < 0.0 else inlier_px
    inl = np.empty(n, np.bool_)
    ss = 0.0
    m = 0
    for i in range(n):
        t = 0.0
        for a in range(6):
            t += A[i, a] * coef[a]
        ri = d[i] - t
        inl[i] = abs(ri) <= tol
        if inl[i]:
            ss += ri * ri
            m += 1
    rms = math.sqrt(ss / m) if m > 0 else math.inf
    return coef, (ox, oy), s, rms, inl


def warm_kernels() -> None:
    """Compile the kernel now (before a source starts: :mod:`stereodist.jit`)."""
    z = np.arange(8.0)
    warm(fit_quadratic_k, z, z[::-1].copy(), z, 0.25, 2, 12, 1.0)
