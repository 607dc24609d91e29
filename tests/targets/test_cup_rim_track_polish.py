"""The tracked lip polished as the whole-image search's is (targets/cup_rim/target.py
``_track``: :meth:`.full_search.FullSearch._polish` on the track's settled lip), against
the simulator's truth.

Scene: the matrix's ``white-checker`` look (a white cup in front of a checkerboard:
behind the rim's far arc the white squares leave the lip's outer edge no step), the
drinking approach's first 16 pairs at 15 fps (81.5 -> ~70 mm from the lips), MJPG q95
through the ``video:`` source, rendered once per module (~8 s CPU).

Before: the track laid its profiles with the outer side checked flat and found the lip
on 32-59 % of the rim; with the lip's centre σ at 0.15-0.30 mm those pairs were
DEGRADED (`rim: N% of the rim visible ...`) with circles 0.06-0.46 mm from the truth
and distances within 0.18 mm (0.8σ): 6 of the 16 pairs VALID (pairs 2-5, 10, 14).
The search polished the same lip (the lip's width known, the rim's top checked flat
inside, each arc's polarity, a weak step) and saw more of it; the track now does too.
"""

from __future__ import annotations

import pytest

from stereodist.bench.rim_matrix import approach_rows
from tests.targets.rim_rows import valid_right

PAIRS = 16


@pytest.fixture(scope="module")
def checker(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rim_checker")
    return approach_rows("white-checker", folder, pairs=PAIRS, specs=("cup-rim",))["cup-rim"]


def test_the_tracked_lip_behind_a_checkerboard_is_valid_and_right(checker):
    """VALID on at least 10 of the 16 pairs (measured: 11, pairs 2-5, 8 and 10-15; the
    old track 6: the first sight, its confirming pair and the partial arcs are
    DEGRADED), every VALID reading within 0.5 mm and 4σ of the true distance and its
    circle's centre within 1 mm of the true rim's (measured: ≤ 0.34 mm, ≤ 1.9σ)."""
    valid = valid_right(checker)
    assert valid >= 10, [m["state"] for m, _, _ in checker]
