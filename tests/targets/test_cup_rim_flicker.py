"""The held pairs' rule of the cup rim's track (targets/cup_rim/flicker.py ``holds``;
track.py ``_track_outer``) against the simulator's truth, and one edge with a known
radius but no wall (never decided).

Scene: the matrix's ``random-5`` look (``sim.looks.sample_look(5)``: a brown cup, a
teal inside, a 4.87 mm wall, 60 % of the light, 3.1 DN noise), the drinking approach's
first 42 pairs at 15 fps, MJPG q95 through the ``video:`` source. Its outer edge is
3-5 DN on the front arc: between two ring analyses the track holds the last pair's
identification (``lip: model``, the learnt wall naming the edge) and sees the rim on
37-59 % of its profiles, the centre σ 0.15-0.24 mm: DEGRADED; the next pair (flagged:
the lip's structure analysed, the profiles polished with the lip's width) VALID.
Before (main 2b447ce): pairs 20-41 alternated DEGRADED / VALID (28 and 29 VALID of
42); now such a held pair has its profiles laid again (``flicker.polished``).
"""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.sim import Effects, pose_facing, render_pair, seed_rig
from stereodist.targets.cup_rim import CupRimTarget
from stereodist.targets.cup_rim.flicker import holds
from stereodist.targets.cup_rim.model import LEARNT_GATE_MM, CupModel
from tests.targets.rim_rows import valid_right
from tests.targets.test_cup_rim_chroma_lip import EdgeSheet  # one edge at 40 mm, two cups

PAIRS = 42


def test_a_held_pair_is_analysed_when_the_verdict_would_flag_it_partial():
    """Well seen: held; partly seen (< 60 % or a gap > 150°) with a loose centre (σ >
    0.15 mm, grown by the halves' ratio as the observation's): not held; partly seen
    with a tight centre (the white cup near the lips, VALID): held."""
    cov = np.diag([0.01, 0.01, 0.01, 1e-4, 1e-4, 0.01])  # centre σ 0.173 mm
    seen = {"visible": (0.9, 0.8), "gap_deg": (40.0, 60.0)}
    partial = {"visible": (0.9, 0.45), "gap_deg": (40.0, 120.0)}
    gap = {"visible": (0.9, 0.8), "gap_deg": (40.0, 160.0)}
    assert holds(cov, seen, None)
    assert not holds(cov, partial, None) and not holds(cov, gap, None)
    tight = cov / 2.0  # 0.122 mm
    assert holds(tight, partial, None) and holds(tight, partial, (1.4, None))
    assert not holds(tight, partial, (1.6, None))  # 0.155 mm with the halves' ratio


@pytest.fixture(scope="module")
def brown(approaches):
    return approaches.rows("random-5", PAIRS)


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_the_brown_cups_held_pairs_no_longer_flicker(brown, spec):
    """VALID on at least 37 of the 42 pairs with and without the radius (measured 40
    and 39; main 28 and 29), every VALID reading within 0.5 mm and 4σ of the true
    distance (measured <= 0.13 mm, <= 0.71σ); at most 2 of pairs 20-39 DEGRADED
    (measured 0 and 1; main 11 and 11, every other one "% of the rim visible")."""
    rows = brown[spec]
    states = "".join(m["state"][0] for m, _, _ in rows)
    valid = valid_right(rows, centre=False)
    assert valid >= 37, states
    assert states[20:40].count("D") <= 2, states


def test_one_edge_at_a_known_radius_is_decided_only_by_a_known_wall():
    """A taught cup of 40 mm with no wall: the one edge at 40 mm is not decided (lip
    ``single``, DEGRADED "one edge of the lip seen", never VALID), on the first pair
    and the one tracked from it: the same pixels are a 44 mm cup's inner edge. With
    the cup's wall (4 mm) taught, the edge at 40 mm is that cup's outer one (``model``:
    its inner edge would lie 4 mm inside, where the pixels show none)."""
    stereo = SparseStereo(seed_rig())
    pose = pose_facing((0.0, 10.0, 150.0), tilt_x_deg=20.0)
    a = render_pair(seed_rig(), [(EdgeSheet(radius_mm=40.0), pose)], effects=Effects())
    no_wall = CupModel(40.0, 0.1, source="file", gate_floor_mm=LEARNT_GATE_MM)
    t = CupRimTarget(model=no_wall)
    for _ in range(2):
        [obs] = t.locate(a.left, a.right, stereo)
        assert obs.circle is not None and abs(obs.circle.radius - 40.0) < 0.3
        assert obs.extra["lip"] == "single", obs.extra["lip"]
        assert any(s == "DEGRADED" and "one edge of the lip" in r for s, r in obs.flags)
    walled = CupModel(
        40.0, 0.1, wall_mm=4.0, wall_sigma_mm=0.1, source="file", gate_floor_mm=LEARNT_GATE_MM
    )
    [obs] = CupRimTarget(model=walled).locate(a.left, a.right, stereo)
    assert obs.circle is not None and abs(obs.circle.radius - 40.0) < 0.3
    assert obs.extra["lip"] == "model", obs.extra["lip"]
