"""3D primitives a target yields, and the distance between two of them with its σ.

A target reports either a **point** (a (3,) position) or a **circle** (centre (3,), unit
normal (3,), radius), each with its covariance in the rig frame L (mm; the circle's is
(7, 7) over ``(centre, normal, radius)``; the normal's block is singular along the
normal itself, which is fine for propagation). The distance of a point to a circle is
the distance to the circle's nearest point (what a lip touches on a cup's rim). The
distance between two circles is not defined here (no target pair needs it).

σ is propagated to first order: ``sigma² = g_a C_a g_aᵀ + g_b C_b g_bᵀ`` with ``g`` the
gradient of the distance with respect to each primitive's parameters (the two
primitives come from independent measurements).

SYNOPSIS
    >>> import numpy as np
    >>> c = Circle3D(np.zeros(3), np.array([0.0, 0.0, 1.0]), 40.0, np.eye(7) * 1e-4)
    >>> p = Point3D(np.array([40.0, 0.0, 10.0]), np.eye(3) * 1e-4)
    >>> d, s = primitive_distance(p, c)
    >>> round(d, 6)
    10.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.plane_kernels import plane_basis_k
from stereodist.geometry.primitives_kernels import point_circle_gradient_k
from stereodist.jit import warm


@dataclass(frozen=True)
class Point3D:
    """A 3D point in frame L (mm) and its (3, 3) covariance (mm²)."""

    xyz: NDArray[np.float64]
    cov: NDArray[np.float64]

    @property
    def kind(self) -> str:
        return "point"


@dataclass(frozen=True)
class Circle3D:
    """A 3D circle in frame L: centre (3,) mm, unit normal (3,), radius mm, and the
    (7, 7) covariance of ``(centre, normal, radius)``."""

    centre: NDArray[np.float64]
    normal: NDArray[np.float64]
    radius: float
    cov: NDArray[np.float64]

    @property
    def kind(self) -> str:
        return "circle"

    def params(self) -> NDArray[np.float64]:
        """(7,) ``(centre, normal, radius)``."""
        return np.concatenate([self.centre, self.normal, [self.radius]])


Primitive = Point3D | Circle3D


def point_circle_distance(
    p: ArrayLike, centre: ArrayLike, normal: ArrayLike, radius: float
) -> tuple[float, NDArray[np.float64]]:
    """Distance from point ``p`` (3,) to the nearest point of a circle.

    The nearest point is ``centre + radius * u`` with ``u`` the unit in-plane direction
    of ``p - centre``; for ``p`` on the axis every rim point is equally near and the
    distance is ``sqrt(h² + r²)`` (h the height above the plane).

    RETURNED VALUE
        (distance mm, nearest point (3,) mm).
    """
    p = np.asarray(p, np.float64)
    c = np.asarray(centre, np.float64)
    n = np.asarray(normal, np.float64)
    n = n / np.linalg.norm(n)
    v = p - c
    h = float(v @ n)
    w = v - h * n
    rho = float(np.linalg.norm(w))
    if rho < 1e-12:  # on the axis: pick any in-plane direction
        rho_u = plane_basis_k(n)[0]
    else:
        rho_u = w / rho
    q = c + float(radius) * rho_u
    return float(np.linalg.norm(p - q)), q


def _point_circle_distances(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distances for (K, 10) rows ``(p, centre, normal, radius)``, vectorised (the
    same formula as :func:`point_circle_distance`, off the axis)."""
    p, c, n, r = x[:, 0:3], x[:, 3:6], x[:, 6:9], x[:, 9:10]
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    v = p - c
    w = v - np.sum(v * n, axis=1, keepdims=True) * n
    rho = np.linalg.norm(w, axis=1, keepdims=True)
    q = c + r * w / np.maximum(rho, 1e-300)
    return np.linalg.norm(p - q, axis=1)


# central-difference steps over (p, centre, normal, radius): mm, mm, unit, mm
_STEPS = np.array([1e-4] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-4])
_PERTURB = np.concatenate([np.diag(_STEPS), -np.diag(_STEPS)])  # (20, 10)


def _point_circle_gradient(
    p: NDArray[np.float64], circle: Circle3D
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gradient of the point-circle distance w.r.t. ``p`` (3,) and the circle's
    ``(centre, normal, radius)`` (7,): central differences, all 20 evaluations in one
    array pass (on the axis, where the nearest point is not unique, the per-call
    formula's choice of direction is used)."""
    x0 = np.concatenate([p, circle.params()])
    X = x0 + _PERTURB
    n = circle.normal / np.linalg.norm(circle.normal)
    v = p - circle.centre
    if np.linalg.norm(v - (v @ n) * n) < 1e-3:  # within a µm of the axis: per-call formula
        f = np.array([point_circle_distance(x[0:3], x[3:6], x[6:9], x[9])[0] for x in X])
    else:
        f = _point_circle_distances(X)
    g = (f[:10] - f[10:]) / (2 * _STEPS)
    return g[:3], g[3:]


def _f64(a: ArrayLike) -> NDArray[np.float64]:
    """``a`` as a C-contiguous writeable float64 array (the kernels' compiled type)."""
    if (
        type(a) is np.ndarray
        and a.dtype == np.float64
        and a.flags.c_contiguous
        and a.flags.writeable
    ):
        return a
    return np.array(a, np.float64, order="C")


def warm_primitive_kernels() -> None:
    """Compile (or load) the distance kernel now (before a source starts)."""
    warm(point_circle_gradient_k, np.zeros(3), np.ones(3), np.ones(3), 1.0, _PERTURB, _STEPS)


def primitive_distance(a: Primitive, b: Primitive) -> tuple[float, float]:
    """Distance between two primitives (point-point or point-circle) and its 1-σ (mm).

    Raises ValueError for two circles.
    """
    if isinstance(a, Circle3D) and isinstance(b, Point3D):
        a, b = b, a
    if isinstance(a, Point3D) and isinstance(b, Point3D):
        diff = a.xyz - b.xyz
        d = float(np.linalg.norm(diff))
        g = diff / max(d, 1e-12)
        var = float(g @ (a.cov + b.cov) @ g)
        return d, float(np.sqrt(max(var, 0.0)))
    if isinstance(a, Point3D) and isinstance(b, Circle3D):
        # point_circle_distance and _point_circle_gradient in one compiled call (the
        # same numbers: tests/geometry/test_primitives_kernels.py)
        d, gp, gc = point_circle_gradient_k(
            _f64(a.xyz), _f64(b.centre), _f64(b.normal), float(b.radius), _PERTURB, _STEPS
        )
        var = float(gp @ a.cov @ gp + gc @ b.cov @ gc)
        return d, float(np.sqrt(max(var, 0.0)))
    raise ValueError("the distance between two circles is not defined")
