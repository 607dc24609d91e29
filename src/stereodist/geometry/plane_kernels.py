"""The plane basis: two unit vectors spanning the plane orthogonal to a normal.

One home for the construction every module needs once it has a normal (a rim's circle
points, a disc's cut through its cone, the point nearest a circle's axis, the cup's
in-plane axis of the clearance, the viewers' rings): Gram-Schmidt of the coordinate axis
``x`` (``y`` when the normal is within ~26° of ``x``) against the normal, then the
cross product. Compiled (:func:`stereodist.jit.kernel`) so kernels can call it; from
numpy code it is one call (cheaper than the five numpy operations it replaces, and the
same IEEE operations: bit-identical to ``a - (a @ n) n`` over ``np.linalg.norm``).
Checked against that readable reference in tests/geometry/test_plane_kernels.py.

SYNOPSIS
    >>> import numpy as np
    >>> a, b = plane_basis_k(np.array([0.0, 0.0, 1.0]))
    >>> a.tolist(), b.tolist()
    ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import kernel

__all__ = ["plane_basis_k"]


@kernel
def plane_basis_k(n: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors ``a``, ``b`` (3,) with ``a × b = n`` spanning the plane ⊥ ``n``.

    ARGUMENTS
        n: (3,) float64 unit normal (not normalised here).

    RETURNED VALUE
        ``(a (3,), b (3,))``: ``a`` the unit part of ``h = (1, 0, 0)`` orthogonal to
        ``n`` (``h = (0, 1, 0)`` when ``|n_x| >= 0.9``), ``b = n × a``.
    """
    h = np.zeros(3)
    if abs(n[0]) < 0.9:
        h[0] = 1.0
    else:
        h[1] = 1.0
    hn = h[0] * n[0] + h[1] * n[1] + h[2] * n[2]
    a = h - hn * n
    a /= np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    b = np.empty(3)
    b[0] = n[1] * a[2] - n[2] * a[1]
    b[1] = n[2] * a[0] - n[0] * a[2]
    b[2] = n[0] * a[1] - n[1] * a[0]
    return a, b
