"""Compiled kernels of :mod:`stereodist.geometry.clearance` (:mod:`stereodist.jit`).

:func:`cup_distances_k` is the per-pair inner loop of the clearance: the signed
distance of every taught face point (~10⁴) to the cup (rim circle + outer wall), the
formula of ``geometry.clearance``'s module docstring. Checked against a readable
numpy reference in tests/geometry/test_clearance.py.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.plane_kernels import plane_basis_k
from stereodist.jit import kernel


@kernel
def cup_distances_k(
    P: NDArray[np.float64],
    c: NDArray[np.float64],
    n: NDArray[np.float64],
    r: float,
    wall: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Signed distances of points to the cup and their nearest cup points.

    ARGUMENTS
        P: (N, 3) points (mm). c: (3,) rim centre. n: (3,) unit rim normal (out of
        the opening). r: rim radius (mm). wall: the outer wall's height below the rim
        plane (mm, >= 0).

    RETURNED VALUE
        ``(d (N,), Q (N, 3))``: the distance of ``(ρ, h)`` (distance from the axis,
        height over the rim plane) to the segment ``ρ = r, -wall <= h <= 0``, negative
        inside the cylinder below the rim plane; Q the nearest cup point (on the axis,
        ``ρ = 0``, the direction of the rim's first in-plane axis is taken).
    """
    m = P.shape[0]
    d = np.empty(m)
    Q = np.empty((m, 3))
    # a fixed in-plane unit vector for points on the axis
    e = plane_basis_k(n)[0]
    e0, e1, e2 = e[0], e[1], e[2]
    for i in range(m):
        vx = P[i, 0] - c[0]
        vy = P[i, 1] - c[1]
        vz = P[i, 2] - c[2]
        h = vx * n[0] + vy * n[1] + vz * n[2]
        wx = vx - h * n[0]
        wy = vy - h * n[1]
        wz = vz - h * n[2]
        rho = math.sqrt(wx * wx + wy * wy + wz * wz)
        if rho > 1e-12:
            ux = wx / rho
            uy = wy / rho
            uz = wz / rho
        else:
            ux = e0
            uy = e1
            uz = e2
        hc = min(max(h, -wall), 0.0)
        dr = rho - r
        dh = h - hc
        dist = math.sqrt(dr * dr + dh * dh)
        if rho < r and h < 0.0 and h > -wall:
            dist = -(r - rho)
        d[i] = dist
        Q[i, 0] = c[0] + hc * n[0] + r * ux
        Q[i, 1] = c[1] + hc * n[1] + r * uy
        Q[i, 2] = c[2] + hc * n[2] + r * uz
    return d, Q


@kernel
def nearest_k(d: NDArray[np.float64], keep: NDArray[np.bool_]) -> int:
    """Index of the smallest ``d`` among ``keep`` (-1 when none)."""
    best = -1
    bv = np.inf
    for i in range(d.shape[0]):
        if keep[i] and d[i] < bv:
            bv = d[i]
            best = i
    return best
