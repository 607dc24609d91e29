"""A colour lip whose luma shows marks on the rim's top (colour.py
``luma_within_lip``), against the simulator's truth.

Scene: the matrix's ``red`` look (a red glazed mug, bull-nosed: its outer edge 0-4 DN in
luma, measured on the colour channel), the drinking approach's first 40 pairs at 15 fps,
MJPG q95 through the ``video:`` source, rendered once per module (~12 s CPU).

Before: on pairs 37-39 (and 22, 29, 30, 35, 39 with ``:40``) the luma's ring analysis of
the colour lip's circle showed the lip's inner edge (-3.8 mm, ~44 DN) and a shading
step 1.2-1.4 mm inside the rim (~6 DN), its weak outer edge at the colour fit a rival:
``many``, and the reading was DEGRADED (``the colour's lip is not the luma's``) though
every luma edge lies on the colour's lip. Now those pairs are VALID; the track is the
same (the pair still counts as flagged for it).
"""

from __future__ import annotations

import pytest

from stereodist.bench.rim_matrix import approach_rows
from tests.targets.rim_rows import valid_right

PAIRS = 40


@pytest.fixture(scope="module")
def red(tmp_path_factory):
    return approach_rows("red", tmp_path_factory.mktemp("rim_red"), pairs=PAIRS)


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_a_red_lip_with_luma_marks_on_its_top_is_valid_and_right(red, spec):
    """VALID on at least 34 of the 40 pairs with and without the radius (measured: 35
    and 35; main 32 and 31), every VALID reading within 0.5 mm and 4σ of the true
    distance and its circle's centre within 1 mm of the true rim's (measured: <= 0.31
    mm, <= 1.7σ)."""
    valid = valid_right(red[spec])
    assert valid >= 34, "".join(m["state"][0] for m, _, _ in red[spec])
