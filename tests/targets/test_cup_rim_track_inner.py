"""The tracked lip placed from its inner edge (targets/cup_rim/track.py ``_track``: a lip
whose outer edge was too faint for the profiles is tracked by its inner edge first),
against the simulator's truth.

Scene: the matrix's ``grey`` look (a grey cup as dim as the 90 DN wall: its lip's outer
edge is 4-6 DN on the back arc, under the profiles' 12 DN step; its inner edge against
the coffee 18-38 DN), the drinking approach's first 36 pairs at 15 fps (81.5 -> ~45 mm
from the lips), MJPG q95 through the ``video:`` source, rendered once per module
(~12 s CPU).

Before: the whole-image search found the lip from pair 15 on (its outer edge placed from
the inner one, first sight), and the pair tracked from it laid the outer edge's profiles
at 12 DN: none found, or the shaded front's arc alone (a fit drifting 1-7 mm off,
DEGRADED), so the track was lost and searched again on almost every pair: 0 of these 36
pairs VALID (1 of 61 over the approach). Now the inner edge is tracked and the outer one
placed from it, as the search did: VALID from pair 17 on.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereodist.geometry.rim import RimFit
from stereodist.targets.cup_rim.model import CupModel
from stereodist.targets.cup_rim.ring import RingEvidence
from stereodist.targets.cup_rim.target import CupRimTarget
from tests.targets.rim_rows import valid_right

PAIRS = 36


@pytest.fixture(scope="module")
def grey(approaches):
    return approaches.rows("grey", PAIRS)


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_the_grey_cup_is_tracked_by_its_inner_edge_valid_and_right(grey, spec):
    """VALID on at least 14 of the 36 pairs with and without the radius (measured: 18 and
    17, pairs 17-35; main 0 and 9), every VALID reading within 0.5 mm and 4σ of the true
    distance and its circle's centre within 1 mm of the true rim's (measured: <= 0.12
    mm, <= 0.55σ)."""
    valid = valid_right(grey[spec])
    assert valid >= 14, "".join(m["state"][0] for m, _, _ in grey[spec])


def test_an_outer_edge_placed_from_the_inner_has_the_edges_radius():
    """The inner edge is fitted with no radius prior, so the outer circle placed from it
    carries none: its radius against the cup (``data_radius``) is the fit's own. With
    the learnt cup's prior taken off a fit that never had it, a 40.0 mm circle read as
    43.0 mm ± 0.97 (on the grey cup's track: 87 and 224 mm, the track refused as
    "not this cup's rim")."""
    t = CupRimTarget()
    t.model = CupModel(39.8, 0.25, wall_mm=3.5, source="learnt")
    assert t._prior() == (39.8, 0.25)
    cov6 = np.diag([0.01] * 5 + [0.19**2])
    fit = RimFit(
        centre=np.array([0.0, 0.0, 300.0]),
        normal=np.array([0.0, 0.0, -1.0]),
        radius=36.5,
        cov6=cov6,
        residuals_px=(np.zeros(3), np.zeros(3)),
        theta=(np.zeros(3), np.zeros(3)),
        sigma_edge_px=0.1,
        rms_px=0.1,
        iterations=1,
    )
    ring = RingEvidence(
        kind="ring", outer_mm=3.5, inner_mm=0.0, wall_mm=3.5, here_mm=0.0, edges=(),
        rim_dn=np.full(2, np.nan), polarity=None, back_seen=(0.0, 0.0), present=None,
        outer_at=None, inner_polarity=None, lines=(48, 48),
    )  # fmt: skip
    cand = t._outer_from_inner(fit, {"halves": None}, ring)
    assert cand.fit.radius == pytest.approx(40.0)
    r, s = cand.data_radius
    assert r == pytest.approx(40.0, abs=1e-9)
    assert s == pytest.approx(math.hypot(0.19, 0.15), rel=1e-6)
