"""The lip seen over several pairs (targets/cup_rim/ring.py ``earlier``, target.py
``_ring_over_pairs``) on the matrix's darkest white cup, against the simulator's truth.

Scene: the cup-rim matrix's ``white-dark`` look (``sim.looks``: the white cup at a
quarter of the light, 4 DN of noise, 1 px of blur), the drinking approach's first 14
pairs at 15 fps (81.5 -> ~76 mm from the lips), MJPG q95 through the ``video:`` source,
rendered once per module (~10 s CPU). On one pair the lip's inner edge (the white rim
top against the white inner wall, a few DN) is seen on < 35 % of the ring's lines: the
ring sees one edge and the reading is DEGRADED (`one edge of the lip seen`, never a
guess); averaged over 6 pairs of the track the noise halves and the inner edge stands
out (docs/cup-rim.md, "How it works" 2).
"""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.bench.rim_matrix import _pipeline, measure_look
from stereodist.rigio.opencv import read_rig
from stereodist.targets.cup_rim import rim_rig
from stereodist.targets.cup_rim.params import RING_AVERAGE_PAIRS
from stereodist.targets.cup_rim.ring import ring_evidence

PAIRS = 14
WALL_MM = 3.5  # the look's wall (sim.looks: the default cup)


@pytest.fixture(scope="module")
def look(approaches):
    pairs, truth, root = approaches.pairs("white-dark", PAIRS)
    return root, read_rig(root / "rig_truth.yaml"), pairs, truth


def _truth_circle(stereo, frame):
    """The true rim in the target's frame L' (the rectified left camera's)."""
    R1 = rim_rig(stereo).cams[0]
    rim = frame["rim"]
    c, n = R1 @ np.asarray(rim["centre_mm"]), R1 @ np.asarray(rim["normal"])
    return c, (n if n[2] < 0 else -n), float(rim["radius_mm"])


def test_the_lip_over_six_pairs_is_seen_where_one_pair_sees_one_edge(look):
    """Around the true rim: one pair alone shows one edge (``single``) on most pairs;
    with the 5 pairs before it averaged in, the lip (``ring``): its outer edge on the
    true rim (within one 0.2 mm sample) and its width the wall's (within 0.4 mm: two
    samples of each edge)."""
    _root, rig, pairs, truth = look
    stereo = _pipeline(rig, "cup-rim,fixed:0,0,100").stereo
    rr = rim_rig(stereo)
    own, hist, averaged = [], [], []
    for k in range(PAIRS):
        c, n, r = _truth_circle(stereo, truth["frames"][k])
        ev = ring_evidence(pairs[k].left, pairs[k].right, rr, c, n, r)
        own.append(ev.kind)
        if len(hist) >= RING_AVERAGE_PAIRS - 1:
            avg = ring_evidence(
                pairs[k].left,
                pairs[k].right,
                rr,
                c,
                n,
                r,
                earlier=hist[-(RING_AVERAGE_PAIRS - 1) :],
            )
            averaged.append(avg)
        hist.append(ev.info["profiles"])
    assert own.count("single") >= 0.7 * PAIRS, own
    assert averaged and all(a.kind == "ring" for a in averaged), [a.kind for a in averaged]
    for a in averaged:
        assert abs(a.outer_mm) <= 0.2 and abs(a.wall_mm - WALL_MM) <= 0.4, (a.outer_mm, a.wall_mm)


def test_the_dim_cup_is_valid_once_the_lip_is_seen_and_never_wrong(look):
    """Through the real path (the matrix's measure_look: MJPG, the ``video:`` source,
    the pipeline, cup-rim and the true mouth): no VALID reading off by more than
    0.5 mm or 4σ (the issue's bound), and VALID on at least 4 of the 14 pairs (measured
    6: pairs 6-10 and 13, the lip seen over the track; before the averaging, 0: every
    pair `one edge of the lip seen`); the VALID readings are of the identified lip."""
    root, _rig, pairs, _truth = look
    row = measure_look(root, radius_known=False, cold_starts=0, pairs_cache=pairs)
    valid = [p for p in row["per_pair"] if p[0] == "VALID"]
    bad = [p[:3] for p in valid if abs(p[1]) > 0.5 or abs(p[1]) > 4 * p[2]]
    assert not bad, bad
    assert len(valid) >= 4, row["states"]
    assert all(p[5] in ("ring", "model") for p in valid), [p[5] for p in valid]
