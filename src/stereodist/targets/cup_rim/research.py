"""Whether a whole-image re-search's lip replaces an unidentified track (grey2, 25 Dec).

A grey cup's lip (the matrix's ``grey``) is tracked on its inner edge, one edge, for its
first pairs; the re-search every ``RESEARCH_EVERY`` unidentified pairs may see the lip's
outer circle on half the rim (its outer edge ~2 DN) as a ring whose edges are not one
circle (DEGRADED). Taking it loses the inner-edge track and its history's samples: the
next pair's track loses that faint circle and the search falls back to the inner edge.
:func:`keeps_track` keeps the tracked inner edge then. (A lost track whose last lip was
placed from its inner edge is tracked by that edge first: ``Tracking._inner_fallback``.)

SYNOPSIS
    if other.identified and not keeps_track(cand, other):
        cand = other
"""

from __future__ import annotations

import numpy as np

from stereodist.targets.cup_rim.track import Candidate
from stereodist.targets.cup_rim.verdict import not_one_circle

__all__ = ["CONCENTRIC_MM", "keeps_track"]

CONCENTRIC_MM = 3.0
"""How far apart the two circles' centres may be for the track to be the same lip's
inner edge (a lip's wall is 3-6 mm; the centres of its two edges agree to < 1 mm)."""


def keeps_track(cand: Candidate, other: Candidate) -> bool:
    """Whether the tracked, unidentified ``cand`` is kept over the re-search's ``other``:
    ``other`` a lip whose edges are not one circle (:func:`.verdict.not_one_circle`) and
    ``cand`` a smaller circle about the same centre (the same lip's inner edge)."""
    if cand.identified or not not_one_circle(other.fit):
        return False
    gap = float(np.linalg.norm(np.asarray(other.fit.centre) - np.asarray(cand.fit.centre)))
    return gap <= CONCENTRIC_MM and float(cand.fit.radius) < float(other.fit.radius)
