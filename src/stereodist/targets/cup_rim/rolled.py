"""The near half of a lip re-seated on its far half (:meth:`.track.Tracking._far_half`),
checked against that circle under the rolled-front model (docs/cup-rim.md "How it
works" 5).

When the lip's outer step has no contrast on the near half (a bull-nosed rim's shaded
front and the wall below it shading alike, a rolled lip's bead, a print's top edge),
the track's profiles there find another edge **below** the rim: on the cup's outer
wall, so a circle coaxial with the rim (the same normal, the centre on the rim's axis
``h`` mm below it) of about the cup's radius. The far half (the background behind the
lip's outer edge) places the rim; the near half's edges, fitted alone as a free
circle, then check it: under the model the two circles share their axis, so the
difference of their in-plane centres (2) and of their normals (2) is zero to within
their covariances, and the near circle lies below the far one (``h`` >= 0) within the
wall's reach of its radius. A far-half circle that is tilted or shifted in its plane
(the errors the near half can see) fails the check; its centre along the axis and its
radius are the far half's and the radius prior's alone (those the near half cannot
check: ``h`` and the near radius take them).

SYNOPSIS
    chk = coaxial_check(near_fit, far_fit)
    chk.ratio  # χ² per parameter of the 4 axis differences (~1 when coaxial)
    chk.h_mm   # how far below the far circle the near one lies (mm)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.rim import RimFit, StackedViews, fit_circle_robust
from stereodist.targets.cup_rim.params import HALF_MIN_POINTS, HALVES_MAX, MAX_RESIDUAL_PX

__all__ = [
    "COAXIAL_DEPTH_MM",
    "COAXIAL_MAX",
    "Coaxial",
    "coaxial_check",
    "coaxial_ok",
    "near_check",
]

#: the near half's circle against the far half's: their axis' difference (χ² per
#: parameter) of a check that holds (the halves' bound of a VALID reading)
COAXIAL_MAX = HALVES_MAX
#: how far below the rim the near half's other edge may lie (a bull-nose's shaded
#: front, a rolled lip's bead, a print's top: measured 0.1-2.5 mm)
COAXIAL_DEPTH_MM = 3.0
#: the far half's edge noise (px) of a check that holds: a far half alone, its radius
#: the prior's, turns a bias of its edges into a shift of the centre that the near half
#: does not see (a see-through lip's soft edges: the clear cup's far circles 0.3-0.5 mm
#: off at 0.12-0.19 px, their near halves coaxial with them; the printed cups' sound
#: far halves 0.05-0.09 px)
COAXIAL_EDGE_PX = 0.1


@dataclass(frozen=True)
class Coaxial:
    """The near half's circle against the far half's: ``ratio`` the Mahalanobis
    distance² per parameter of their in-plane centres' and normals' difference (4),
    ``h_mm`` the near circle's centre below the far one's along its normal (mm, > 0:
    below, away from the cameras), ``dr_mm`` its radius less the far one's, ``d4`` the
    difference (in-plane centre mm (2), normal (2)), ``sd4`` its σ per component."""

    ratio: float
    h_mm: float
    dr_mm: float
    d4: NDArray[np.float64]
    sd4: NDArray[np.float64] | None = None


def _plane_basis(n: NDArray[np.float64]) -> NDArray[np.float64]:
    """(2, 3) two unit vectors spanning the plane normal to the unit vector ``n``.

    >>> B = _plane_basis(np.array([0.0, 0.0, 1.0]))
    >>> np.allclose(B @ B.T, np.eye(2)), np.allclose(B @ [0.0, 0.0, 1.0], 0.0)
    (True, True)
    """
    t = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, t)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(n, e1)])


def coaxial_check(near: RimFit, far: RimFit) -> Coaxial | None:
    """Do the near half's circle ``near`` and the far half's ``far`` share their axis?
    (module docstring). None when their covariance is singular.

    >>> from stereodist.geometry.rim import RimFit
    >>> def fit(c, n, r, s):
    ...     cov = np.diag([s * s] * 3 + [1e-4, 1e-4, s * s])
    ...     return RimFit(np.array(c, float), np.array(n, float) / np.linalg.norm(n), r,
    ...                   cov, (), (), 0.1, 0.1, 3)
    >>> far = fit([0, 0, 100], [0, 0, 1], 40.0, 0.05)
    >>> ok = coaxial_check(fit([0.02, 0, 98.5], [0, 0, 1], 40.1, 0.05), far)
    >>> round(ok.h_mm, 2), round(ok.dr_mm, 2), ok.ratio < 1
    (1.5, 0.1, True)
    >>> coaxial_check(fit([0.5, 0, 98.5], [0, 0, 1], 40.1, 0.05), far).ratio > 9
    True
    """
    n = far.normal / np.linalg.norm(far.normal)
    B = _plane_basis(n)
    dc = near.centre - far.centre
    dn = near.normal / np.linalg.norm(near.normal) - n
    d4 = np.concatenate([B @ dc, B @ dn])
    # the linear map (4, 7) from (centre, normal, radius) to d4, both fits' cov7 summed
    A = np.zeros((4, 7))
    A[0:2, 0:3] = B
    A[2:4, 3:6] = B
    S = A @ (near.cov7 + far.cov7) @ A.T
    try:
        m2 = float(d4 @ np.linalg.solve(0.5 * (S + S.T), d4))
    except np.linalg.LinAlgError:
        return None
    return Coaxial(
        ratio=m2 / 4.0,
        h_mm=float(-(dc @ n)),
        dr_mm=float(near.radius - far.radius),
        d4=d4,
        sd4=np.sqrt(np.maximum(np.diag(S), 0.0)),
    )


def near_check(near_sv: StackedViews, far: RimFit) -> Coaxial | None:
    """The near half's edges ``near_sv`` fitted alone (a free circle: no radius prior,
    from the far circle) and checked against the far half's circle ``far``
    (:func:`coaxial_check`); None when too few edges, no fit, or a fit that is not one
    circle (its residual above ``MAX_RESIDUAL_PX``)."""
    if min(near_sv.sizes) < HALF_MIN_POINTS:
        return None
    fit = fit_circle_robust(near_sv, (far.centre, far.normal, far.radius))
    if fit is None or fit.rms_px > MAX_RESIDUAL_PX:
        return None
    return coaxial_check(fit, far)


def coaxial_ok(chk: Coaxial | None, wall_mm: float | None) -> bool:
    """Whether the near half under the model explains the far half's circle: the two
    circles coaxial within ``COAXIAL_MAX`` (χ² per parameter), the near one below the
    far one by 0 to ``COAXIAL_DEPTH_MM``, its radius within the cup's wall
    (``wall_mm``) of the far one's.

    >>> good = Coaxial(1.5, 0.8, 0.1, np.zeros(4))
    >>> coaxial_ok(good, 3.5), coaxial_ok(Coaxial(1.1, -0.3, 0.0, np.zeros(4)), 3.5)
    (True, False)
    >>> coaxial_ok(None, 3.5), coaxial_ok(good, None)
    (False, False)
    """
    if chk is None or wall_mm is None:
        return False
    return (
        chk.ratio <= COAXIAL_MAX
        and 0.0 <= chk.h_mm <= COAXIAL_DEPTH_MM
        and abs(chk.dr_mm) <= wall_mm
    )
