"""The lip's profiles stacked over a track (targets/cup_rim/stack.py): which edge one
seen edge is, and the wall, from the track's one-edge pairs, against the simulator's
truth.

Scene: the matrix's ``navy-dim-busy`` look (a navy mug, a third of the light, 3 DN
noise, a busy background; the default 3.5 mm wall), the drinking approach's first 26
pairs at 15 fps, MJPG q95 through the ``video:`` source. The track holds the lip's outer
edge from the first pair, seen alone (``single``): the inner edge is +1.1-1.5 DN, 1.2x
the line-to-line noise of one pair. Before (main 7f553c5) every pair of the 61 was
DEGRADED or INVALID (0 VALID with and without ``cup-rim:40``); the stack of the first
10 one-edge pairs shows the inner edge 3.3 mm inside the tracked one at ~8 standard
errors, and the learnt wall names the edge on the later pairs (``lip: model``).
"""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.bench.rim_matrix import approach_rows
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.sim import Effects, pose_facing, render_pair, seed_rig
from stereodist.targets.cup_rim import CupRimTarget
from stereodist.targets.cup_rim.model import CupModel
from stereodist.targets.cup_rim.stack import (
    STACK_MIN_PAIRS,
    LipStack,
    StackDecision,
    decide,
    with_wall,
)
from tests.targets.rim_rows import rim_extra, states, valid_right
from tests.targets.test_cup_rim_chroma_lip import EdgeSheet  # one edge at 40 mm

PAIRS = 26
J = 91  # the ring's samples along a line (-9 .. +9 mm, 0.2 mm)


def _view(peaks: dict[int, float], se: float = 0.1):
    m = np.zeros(J)
    for j, v in peaks.items():
        m[j] = v
    return m, np.full(J, se), 48


def test_the_stack_decides_only_one_partner_inside_in_both_views():
    """The edge at 0 (sample 45) with a step 3.4 mm inside (sample 28) in both views:
    the outer edge, wall 3.4; the partner outside (a tracked inner edge), in one view
    only, at different radii in the two views, of opposite signs, or under 6 standard
    errors: no decision."""
    inside = _view({45: 10.0, 28: 1.2})
    assert decide([inside, inside], 10).wall_mm == pytest.approx(3.4)
    outside = _view({45: 10.0, 62: 1.2})
    assert decide([outside, outside], 10) is None
    assert decide([inside, _view({45: 10.0})], 10) is None
    assert decide([inside, _view({45: 10.0, 22: 1.2})], 10) is None
    assert decide([inside, _view({45: 10.0, 28: -1.2})], 10) is None
    assert decide([_view({45: 10.0, 28: 0.5}), _view({45: 10.0, 28: 0.5})], 10) is None
    both = _view({45: 10.0, 28: 1.2, 62: 0.9})
    assert decide([both, both], 10) is None


def test_one_edge_alone_is_never_decided_by_the_stack():
    """A cup top with one edge of the plane at 40 mm (a 40 mm cup or a 44 mm one with a
    4 mm wall: the same pixels), tracked over 14 pairs (two poses in turn, noise-free:
    the stack's standard errors small): every pair stays ``single`` (DEGRADED, never
    VALID); the stack finds no partner edge and no cup is learnt."""
    stereo = SparseStereo(seed_rig())
    poses = [pose_facing((0.0, 10.0, 150.0 - z), tilt_x_deg=20.0 + z) for z in (0.0, 1.0)]
    sheets = [
        render_pair(seed_rig(), [(EdgeSheet(radius_mm=40.0), p)], effects=Effects()) for p in poses
    ]
    t = CupRimTarget()
    for k in range(STACK_MIN_PAIRS + 4):
        a = sheets[k % 2]
        [obs] = t.locate(a.left, a.right, stereo)
        assert obs.circle is not None and abs(obs.circle.radius - 40.0) < 0.3
        assert obs.extra["lip"] == "single", (k, obs.extra["lip"])
        assert any(s == "DEGRADED" and "one edge of the lip" in r for s, r in obs.flags)
    assert t.model is None


def test_the_stacked_wall_goes_to_the_cup_model():
    """A given radius keeps its R and gains the wall; no cup known: the stacked pairs'
    median radius with the wall, learnt; a model with a wall already: unchanged."""
    st = LipStack()
    st._samples = [(40.0 + 0.01 * k, 0.1, None) for k in range(10)]
    dec = StackDecision(3.4, 8.0, 3.0, 10)
    given = with_wall(CupModel.from_radius(40.0), st, dec)
    assert given is not None and given.source == "spec"
    assert (given.radius_mm, given.wall_mm) == (40.0, 3.4)
    learnt = with_wall(None, st, dec)
    assert learnt is not None and learnt.source == "learnt" and learnt.wall_mm == 3.4
    assert abs(learnt.radius_mm - 40.045) < 1e-9
    walled = CupModel(40.0, 0.1, wall_mm=4.0, source="file")
    assert with_wall(walled, st, dec) is walled


@pytest.fixture(scope="module")
def navy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rim_ndb")
    return approach_rows("navy-dim-busy", tmp, pairs=PAIRS, specs=("cup-rim",))["cup-rim"]


def test_the_dim_navy_mugs_wall_is_learnt_from_the_stack(navy):
    """VALID on at least 4 of the 26 pairs (measured 6; main 0; ``cup-rim:40`` over the
    61 pairs 0 -> 26, docs/rim-matrix.md), every VALID reading within 0.5 mm and 4σ of
    the true distance and its centre within 1 mm (measured <= 0.13 mm, <= 0.7σ); none
    before the stack's first decision (pair 10: the first 10 one-edge pairs), the edge
    named by the learnt wall after it."""
    rows = navy
    st = states(rows)
    assert valid_right(rows) >= 4, st
    assert "V" not in st[:STACK_MIN_PAIRS], st
    lips = [rim_extra(m).get("lip") for m, _, _ in rows]
    assert all(lp == "single" for lp in lips[:STACK_MIN_PAIRS]), lips
    assert lips[-5:].count("model") >= 4, lips
