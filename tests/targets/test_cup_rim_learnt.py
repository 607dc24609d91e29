"""A given cup's learnt radius deciding the rim's edges (issue 17; cup_rim/learnt.py):
with ``cup-rim:40`` the radius enters the fits as 40 ± 0.5 mm, looser than the radius
the track's confident pairs measured (±0.1 mm). Where a tracked fit drifts onto edges
beside the rim (its edges not one circle, the track troubled) the edges the learnt
radius' fit keeps are fitted again with R's prior; before, such a pair was re-seated on
its far half (DEGRADED, no check between halves).

The black cup's first 13 pairs of the matrix's approach (the same frames as the
matrix's 61-pair render; about 45 s on a loaded machine): at pair 12 the ``:40``
track's fit took edges off the rim (40.23 mm, not one circle)."""

from __future__ import annotations

import pytest

from stereodist.bench.rim_matrix import approach_rows
from tests.targets.rim_rows import rim_extra, states, valid_right

PAIRS = 13


@pytest.fixture(scope="module")
def black(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rim_black_learnt")
    return approach_rows("black", folder, pairs=PAIRS, specs=("cup-rim:40",))["cup-rim:40"]


def test_a_troubled_given_cups_rim_is_decided_by_its_learnt_radius(black):
    """Pair 12 is re-fitted on the edges the learnt radius keeps (``learnt_radius``
    ``edges`` in the rim's extras) and VALID (measured 0.04 mm, 0.3σ; main: DEGRADED,
    placed by its far half); at least 12 of the 13 pairs VALID (main 11), every VALID
    reading within 0.5 mm and 4σ of the true distance, its centre within 1 mm."""
    m12 = black[12][0]
    assert m12["state"] == "VALID", m12["reasons"]
    assert rim_extra(m12).get("learnt_radius") == "edges"
    assert valid_right(black) >= 12, states(black)
