"""The lip's two edges merged in the image (grey3): where the lip's image is narrower
than NARROW_LIP_PX, the edge found there is neither of its edges for sure.

Near the lips the rim's far side is seen edge-on: the lip (3.5 mm) spans ~2.7 px, and
with the face behind it (brighter than the rim top, the rim top brighter than the
cup's inside) both its edges step the same way. The profile's one edge there lands on
the inner edge, the outer one or between them (grey, pairs 49-60: 0.6 px per mm of the
rim's plane on the mouth's side against 1.8-2.8 on the near side). A fit that takes
them is not one circle and its halves disagree (0.25-0.85 mm off). :func:`lip_width_px`
measures that width per edge point; :func:`narrow_mask` drops those edges.

>>> import numpy as np
>>> P = np.array([[500.0, 0, 320, 0], [0, 500, 240, 0], [0, 0, 1, 0]])
>>> from stereodist.geometry.rim import StackedViews
>>> c, n = np.array([0.0, 0, 200]), np.array([0.0, 0.0, -1.0])
>>> th = np.linspace(0, 2 * np.pi, 8, endpoint=False)
>>> X = c + 40 * np.stack([np.cos(th), np.sin(th), 0 * th], 1)
>>> u = X[:, :2] / X[:, 2:] * 500 + [320, 240]
>>> sv = StackedViews.from_views([(u, np.zeros_like(u), P)])
>>> np.round(lip_width_px(sv, c, n, 40.0, 3.5), 2)  # (a circle face on: 3.5 mm at 200 mm)
array([8.75, 8.75, 8.75, 8.75, 8.75, 8.75, 8.75, 8.75])
>>> bool(narrow_mask(sv, c, n, 40.0, 3.5).all()), narrow_mask(sv, c, n, 40.0, 0.4) is None
(True, True)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.rim import StackedViews, plane_basis, ray_angles

__all__ = ["NARROW_LIP_PX", "NARROW_SHARE_MAX", "RESOLVED_LIP_PX", "lip_width_px", "narrow_mask"]

#: the lip's image narrower than this (px, between its inner and outer edge): its
#: edges merge in one profile's step
NARROW_LIP_PX = 3.0
#: at most this share of a fit's edges dropped so (the far side near the lips: grey
#: 15-30 %)
NARROW_SHARE_MAX = 0.35
#: the lip resolved elsewhere: its image at least this wide (px) on a quarter of the
#: edges (grey near the lips 7.3-8.7 px; a clear cup's 1.2-2 mm lip 3.1-5.0, a paper
#: cup's 0.4 mm less: a thin lip narrow all round, whose one edge is both of its edges)
RESOLVED_LIP_PX = 6.0


def lip_width_px(
    sv: StackedViews, c: NDArray, n: NDArray, r_outer: float, wall: float
) -> NDArray[np.float64]:
    """(M,) per edge point of ``sv``: the image distance (px, its view) between the
    lip's outer edge (radius ``r_outer``) and inner edge (``r_outer - wall``) of the
    circle (c, n) at that point's angle."""
    a, b = plane_basis(n)
    out = np.empty(len(sv.u))
    for v in range(sv.nv):
        sel = sv.view == v
        if not sel.any():
            continue
        P = sv.Ps[v]
        th = ray_angles(P, sv.u[sel], c, n)
        d = np.cos(th)[:, None] * a + np.sin(th)[:, None] * b
        q = []
        for rho in (r_outer, r_outer - wall):
            X = c + rho * d
            h = X @ P[:, :3].T + P[:, 3]
            q.append(h[:, :2] / h[:, 2:3])
        out[sel] = np.hypot(*(q[0] - q[1]).T)
    return out


def narrow_mask(
    sv: StackedViews, c: NDArray, n: NDArray, r_outer: float, wall: float
) -> NDArray[np.bool_] | None:
    """(M,) True where the edge point is kept: the lip's image there at least
    NARROW_LIP_PX wide (:func:`lip_width_px`; NaN angles dropped); None when the lip is
    not resolved elsewhere (under RESOLVED_LIP_PX on three quarters of the edges) or
    more than NARROW_SHARE_MAX of the edges would be dropped."""
    w = lip_width_px(sv, c, n, r_outer, wall)
    ok = np.isfinite(w)
    if not ok.any() or np.percentile(w[ok], 75) < RESOLVED_LIP_PX:
        return None
    keep = ok & (w >= NARROW_LIP_PX)
    if (~keep).sum() > NARROW_SHARE_MAX * len(keep):
        return None
    return keep
