"""The ring analysis over a track's pairs for a faint outer edge (targets/cup_rim/
history.py ``LipHistory``), against the simulator's truth.

Scene: the matrix's ``grey`` look (a grey cup as dim as the 90 DN wall: its lip's outer
edge ~2 DN, its inner edge against the coffee ~11 DN), the drinking approach's first 20
pairs at 15 fps (81.5 -> ~65 mm from the lips), MJPG q95 through the ``video:`` source,
rendered once per module (~7 s CPU).

Before: the track held the lip's inner edge (after the cold start's fix; on main the
coffee's surface) as one edge of the lip, DEGRADED ~2.8 mm off, until pair 15: one pair
shows the outer edge on 8-19 % of the ring's lines (20 % needed), six pairs averaged
show it nowhere above the 4 DN floor (its mean step 2.1-2.5 DN). Now the averaged
samples are analysed at 2.5 DN too and the lip is seen from pair 6: VALID on pairs 6-16.
"""

from __future__ import annotations

import pytest

from tests.targets.rim_rows import valid_right

PAIRS = 20


@pytest.fixture(scope="module")
def grey(approaches):
    return approaches.rows("grey", PAIRS)


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_the_grey_lip_is_seen_over_several_pairs_valid_and_right(grey, spec):
    """VALID on at least 10 of the 20 pairs with and without the radius (measured: 14
    and 14, pairs 6-19; main 2 and 2), every VALID reading within 0.5 mm and 4σ of the
    true distance and its circle's centre within 1 mm of the true rim's (measured:
    <= 0.20 mm, <= 1.4σ); the first 5 pairs (too few to average) not VALID. With
    ``:40`` the inner edge (36.4 mm, one edge seen) is tracked, not refused as "not
    cup-rim:40" (``CupRimTarget._inner_of_given``: a lip's width inside the given
    radius), DEGRADED until the ring over six pairs sees the lip."""
    valid = valid_right(grey[spec])
    states = "".join(m["state"][0] for m, _, _ in grey[spec])
    assert "V" not in states[:5], states
    assert valid >= 10, states
