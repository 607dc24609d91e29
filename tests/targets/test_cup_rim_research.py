"""The re-search of an unidentified track (targets/cup_rim/research.py) against the
simulator's truth.

Scene: the matrix's ``grey`` look (a grey cup as dim as the wall behind it: the lip's
inner edge ~11 DN against the coffee, its outer edge ~2 DN), the drinking approach's
first 12 pairs at 15 fps. The track holds the inner edge (one edge, DEGRADED) until the
lip history has five earlier samples of it. Before (trymerge 8123566): pair 3's
whole-image re-search took the lip's outer circle seen on half the rim (not one circle,
DEGRADED), the track lost it on pair 4 and the history restarted: pairs 0-9 DEGRADED
with and without ``:40``. Now the inner-edge track is kept (``keeps_track``) and a lost
lip placed from its inner edge is tracked by that edge (``inner_fallback``).
"""

from __future__ import annotations

import pytest

from tests.targets.rim_rows import states, valid_right

PAIRS = 12


@pytest.fixture(scope="module")
def grey(approaches):
    return approaches.rows("grey", PAIRS)


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_the_grey_cups_lip_is_read_from_pair_six(grey, spec):
    """VALID on at least 4 of pairs 5-11 (measured 6 and 5; before 2 and 2), every VALID
    reading within 0.5 mm and 4σ of the true distance (measured <= 0.25 mm, <= 1.7σ);
    pairs 0-4 (fewer than five earlier samples, no wall known) never VALID."""
    rows = grey[spec]
    valid_right(rows, centre=False)
    seen = states(rows)
    assert "V" not in seen[:5], seen
    assert seen[5:].count("V") >= 4, seen
