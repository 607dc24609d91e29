"""The lip's two edges merged in the image near the lips (targets/cup_rim/narrow.py,
``Tracking._unmerged``) against the simulator's truth.

Scene: the matrix's ``grey`` look (a grey cup as dim as the wall behind it; its lip's
outer edge is too faint, so the track holds the inner edge and places the outer one
from it), the drinking approach from pair 36 (25 pairs, 24 mm to the lips and closer:
only those are rendered), a cold start there. Near the lips the face is behind the
rim's far side, where the 3.5 mm lip spans ~2.7 px. Both of its edges step the same
way there (inner +22-26 DN, outer +46-61 DN against the face), so the profiles' edges
land on either edge or between them. Before (main 3634533, the same pairs): the fit took
them, its edges were not one circle and its halves disagreed (pairs 49-60: 1 VALID of
12 with and without ``:40``). Now those edges are dropped: 6 and 9.
"""

from __future__ import annotations

import pytest

from stereodist.bench.rim_matrix import approach_rows
from tests.targets.rim_rows import rim_extra, states, valid_right

FIRST = 36  # the approach's pair the test starts at (a cold start)
TAIL = 49 - FIRST  # pairs 49-60 of the approach: the lips near


@pytest.fixture(scope="module")
def grey_end(tmp_path_factory):
    return approach_rows("grey", tmp_path_factory.mktemp("rim_grey3"), first=FIRST)


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_near_the_lips_the_merged_edges_are_dropped_and_the_rim_read(grey_end, spec):
    """At least 4 of pairs 49-60 VALID (measured 6 and 9; before 1 and 1), each within
    0.5 mm and 4σ of the true distance and its circle's centre within 1 mm of the true
    rim's; on at least one of them edges were dropped (``unmerged`` in the extra)."""
    rows = grey_end[spec]
    valid_right(rows)
    seen = states(rows)
    assert seen[TAIL:].count("V") >= 4, seen
    assert any(rim_extra(m).get("unmerged") for m, _, _ in rows[TAIL:] if m["state"] == "VALID")
