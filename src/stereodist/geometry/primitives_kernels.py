"""Compiled kernels of :mod:`stereodist.geometry.primitives` (:mod:`stereodist.jit`).

The distance of a point to a circle and its gradient (central differences over the
point and the circle's parameters, 20 evaluations) are ~40 small numpy operations per
pair in :func:`~stereodist.geometry.primitives.primitive_distance`; here one compiled
call. The arithmetic is that of the numpy code operation for operation (3-vector dot
products and norms summed left to right, as numpy sums 3 numbers; no fused
multiply-add: :mod:`stereodist.jit` compiles without fast-math), so the results are
the same numbers bit for bit (tests/geometry/test_primitives_kernels.py checks them
against :func:`~stereodist.geometry.primitives.point_circle_distance` and the numpy
gradient). Kept apart from the Python code: numba's on-disk cache is keyed by this
file.
"""

from __future__ import annotations

import numpy as np

from stereodist.geometry.plane_kernels import plane_basis_k
from stereodist.jit import inline_kernel, kernel

__all__ = ["point_circle_distance_k", "point_circle_gradient_k"]


@kernel
def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@inline_kernel
def _in_plane(p, c, n):
    """The unit normal ``nn`` (3,), the in-plane part ``w`` (3,) of ``p - c`` and its
    length ``rho`` (the same operations, in the same order, as the numpy code)."""
    nl = np.sqrt(_dot3(n, n))
    nn = np.empty(3)
    v = np.empty(3)
    for i in range(3):
        nn[i] = n[i] / nl
        v[i] = p[i] - c[i]
    h = _dot3(v, nn)
    w = np.empty(3)
    for i in range(3):
        w[i] = v[i] - h * nn[i]
    return nn, w, np.sqrt(_dot3(w, w))


@kernel
def point_circle_distance_k(p, c, n, r):
    """Distance from the point ``p`` (3,) to the nearest point of the circle (centre
    ``c`` (3,), normal ``n`` (3,), radius ``r``), as
    :func:`~stereodist.geometry.primitives.point_circle_distance` (on the axis: the
    same in-plane direction).

    RETURNED VALUE
        (distance mm, nearest point (3,) mm).
    """
    nn, w, rho = _in_plane(p, c, n)
    u = np.empty(3)
    if rho < 1e-12:  # on the axis: any in-plane direction (the plane basis' first)
        u[:] = plane_basis_k(nn)[0]
    else:
        for i in range(3):
            u[i] = w[i] / rho
    q = np.empty(3)
    e = np.empty(3)
    for i in range(3):
        q[i] = c[i] + r * u[i]
        e[i] = p[i] - q[i]
    return np.sqrt(_dot3(e, e)), q


@kernel
def point_circle_gradient_k(p, c, n, r, perturb, steps):
    """The distance of :func:`point_circle_distance_k` and its gradient with respect
    to ``p`` (3,) and the circle's ``(centre, normal, radius)`` (7,): central
    differences with the steps ``steps`` (10,) (``perturb`` (20, 10): ``+diag(steps)``
    then ``-diag(steps)``), the 20 evaluations with the vectorised formula of
    ``primitives._point_circle_distances`` (off the axis), or the per-call formula
    within a µm of the axis (where the nearest point is not unique).

    RETURNED VALUE
        (distance mm, gradient over p (3,), gradient over the circle (7,)).
    """
    d, _q = point_circle_distance_k(p, c, n, r)
    x0 = np.empty(10)
    for i in range(3):
        x0[i] = p[i]
        x0[3 + i] = c[i]
        x0[6 + i] = n[i]
    x0[9] = r
    K = perturb.shape[0]
    X = np.empty((K, 10))
    for k in range(K):
        for j in range(10):
            X[k, j] = x0[j] + perturb[k, j]
    f = np.empty(K)
    if _in_plane(p, c, n)[2] < 1e-3:  # within a µm of the axis: the per-call formula
        for k in range(K):
            f[k], _q = point_circle_distance_k(X[k, 0:3], X[k, 3:6], X[k, 6:9], X[k, 9])
    else:
        nk = np.empty(3)
        vk = np.empty(3)
        wk = np.empty(3)
        ek = np.empty(3)
        for k in range(K):
            x = X[k]
            ln = np.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8])
            for i in range(3):
                nk[i] = x[6 + i] / ln
                vk[i] = x[i] - x[3 + i]
            s = vk[0] * nk[0] + vk[1] * nk[1] + vk[2] * nk[2]
            for i in range(3):
                wk[i] = vk[i] - s * nk[i]
            rho = max(np.sqrt(wk[0] * wk[0] + wk[1] * wk[1] + wk[2] * wk[2]), 1e-300)
            for i in range(3):
                ek[i] = x[i] - (x[3 + i] + x[9] * wk[i] / rho)
            f[k] = np.sqrt(ek[0] * ek[0] + ek[1] * ek[1] + ek[2] * ek[2])
    half = K // 2
    g = np.empty(half)
    for j in range(half):
        g[j] = (f[j] - f[half + j]) / (2 * steps[j])
    return d, g[:3].copy(), g[3:].copy()
