"""The tracked lip re-seated on its far half (issue 17; docs/cup-rim.md "How it works"
5): on the photo-printed white cup (a bull-nosed rim, the photo 6 mm below it) the lip's
outer step on the near half loses its contrast as the cup comes closer (the rim's
rounded front and the wall below it shaded alike) and the old track drifted onto the
edge below it, 1-3.3 mm off by pair 24 (refused, DEGRADED, then lost). The far half
(the background behind the outer edge) fitted alone with the cup's radius holds it.

The render (30 pairs of the matrix's approach) is made once per session in a temporary
directory (about a minute)."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.bench.rim_matrix import approach_rows
from tests.targets.rim_rows import CENTRE_MM, OFF_MM, OFF_SIGMA, rim_extra

PAIRS = 30


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rim_photo")
    return approach_rows("photo-print", folder, pairs=PAIRS, specs=("cup-rim",))["cup-rim"]


def test_the_track_stays_on_a_printed_cups_rim(photo):
    """Every circle the track reports is within 1 mm of the true rim's centre (measured:
    <= 0.59 mm; main 1.04-3.31 mm on pairs 19-28, then lost), VALID on at least 18 of
    the 30 pairs (measured 20, main 16), each within 0.5 mm and 4σ of the true distance."""
    valid = 0
    for m, prim, fr in photo:
        assert prim, (fr["index"], m["reasons"])
        dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], fr["rim"]["centre_mm"])))
        assert dc <= CENTRE_MM, (fr["index"], dc)
        if m["state"] == "VALID":
            valid += 1
            err = abs(m["distance_mm"] - fr["distance_mm"])
            assert err <= OFF_MM and err <= OFF_SIGMA * m["sigma_mm"], (fr["index"], err)
    assert valid >= 18, "".join(m["state"][0] for m, _, _ in photo)


def test_a_lip_placed_by_its_far_half_is_never_valid(photo):
    """The re-seated pairs (measured: 6 of 30) say so and are DEGRADED: the far half
    alone has no check between halves."""
    from stereodist.targets.cup_rim.verdict import FAR_HALF

    seated = [m for m, _, _ in photo if FAR_HALF in m["reasons"]]
    assert len(seated) >= 3
    assert all(m["state"] == "DEGRADED" for m in seated)


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rim_paper_print")
    return approach_rows("paper-print", folder, pairs=36, specs=("cup-rim",))["cup-rim"]


@pytest.mark.parametrize("look", ["photo", "paper"])
def test_a_far_half_checked_by_its_near_half_may_be_valid(look, request):
    """A re-seated lip whose near half's edges are one circle on the far circle's axis,
    below it (the print's top or the rolled front: cup_rim/rolled.py), has its check
    between halves again: VALID when nothing else is flagged (measured: photo-print
    pairs 16, 18, 20 of 30; paper-print 32, 33, 35 of 36; main: none), each within
    0.5 mm and 4σ of the true distance (measured <= 0.12 mm, <= 1.1σ). The pairs whose
    near half does not check it keep the far-half reason."""
    from stereodist.targets.cup_rim.verdict import FAR_HALF

    rows = request.getfixturevalue(look)
    checked = [(m, fr) for m, _, fr in rows if rim_extra(m).get("far_half") == "coaxial"]
    valid = [(m, fr) for m, fr in checked if m["state"] == "VALID"]
    assert len(valid) >= 2, [fr["index"] for _, fr in checked]
    for m, fr in valid:
        err = abs(m["distance_mm"] - fr["distance_mm"])
        assert err <= OFF_MM and err <= OFF_SIGMA * m["sigma_mm"], (fr["index"], err)
        assert FAR_HALF not in m["reasons"]
    alone = [m for m, _, _ in rows if rim_extra(m).get("far_half") == "alone"]
    assert all(FAR_HALF in m["reasons"] and m["state"] != "VALID" for m in alone)
