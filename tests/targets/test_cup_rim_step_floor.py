"""The ring's noise-relative step floor (targets/cup_rim/ring.py ``MIN_STEP_LOW_DN``:
the steps around the circle at least max(2.5 DN, 4σ of the differences); was an
absolute 4 DN) against the simulator's truth.

Scene: the matrix's ``grey`` look (a grey cup as dim as the 90 DN wall, no noise added:
the differences' noise 0.4-0.7 DN), the drinking approach's first 17 pairs at 15 fps,
MJPG q95 through the ``video:`` source (~6 s CPU). Its lip's outer edge is a step of
2.1-2.7 DN per radial line (3.5-4.5σ), under the old floor; its inner edge against the
coffee 10-12 DN. Before, the ring around the inner edge saw one edge on pairs 0-15 (the
outer one on 2 of them) and the track was DEGRADED `one edge of the lip seen` until
pair 17.
"""

from __future__ import annotations

import numpy as np
import pytest

import stereodist.targets.cup_rim.ring as ring_module
from stereodist.bench.rim_matrix import _pipeline
from stereodist.rigio.opencv import read_rig
from stereodist.targets.cup_rim import rim_rig
from stereodist.targets.cup_rim.ring import ring_evidence

PAIRS = 17
WALL_MM = 3.5  # the look's wall (sim.looks: the default cup)
OFF_MM, OFF_SIGMA = 0.5, 4.0  # issue 17's bound on a VALID reading


@pytest.fixture(scope="module")
def look(approaches):
    pairs, truth, root = approaches.pairs("grey", PAIRS)
    return pairs, truth, read_rig(root / "rig_truth.yaml")


def _rings(look, floor: float, monkeypatch) -> list:
    pairs, truth, rig = look
    monkeypatch.setattr(ring_module, "MIN_STEP_LOW_DN", floor)
    rr = rim_rig(_pipeline(rig, "cup-rim,fixed:0,0,100").stereo)
    R1 = rr.cams[0]
    out = []
    for k in range(10, PAIRS):
        rim = truth["frames"][k]["rim"]
        c, n = R1 @ np.asarray(rim["centre_mm"]), R1 @ np.asarray(rim["normal"])
        n = n if n[2] < 0 else -n
        out.append(ring_evidence(pairs[k].left, pairs[k].right, rr, c, n, 40.0 - WALL_MM))
    return out


def test_the_faint_outer_edge_is_seen_over_a_noise_relative_floor(look, monkeypatch):
    """Around the true inner edge on pairs 10-16: the lip (``ring``) on at least 6 of
    the 7, its outer edge the true one (+3.5 mm, within one 0.2 mm sample; measured 7,
    +3.4-3.6); with the old 4 DN floor at most 3 (measured 3)."""
    rings = _rings(look, ring_module.MIN_STEP_LOW_DN, monkeypatch)
    found = [r for r in rings if r.kind == "ring"]
    assert len(found) >= 6, [r.kind for r in rings]
    assert all(abs(r.outer_mm - WALL_MM) <= 0.2 for r in found), [r.outer_mm for r in found]
    old = _rings(look, 4.0, monkeypatch)
    assert sum(r.kind == "ring" for r in old) <= 3, [r.kind for r in old]


def test_the_grey_cup_is_valid_earlier_and_right(look):
    """Through the real path (``cup-rim``): VALID on at least 5 of the 17 pairs
    (measured 7, pairs 10-16; main 0), every VALID reading within 0.5 mm and 4σ of the
    true distance (measured <= 0.17 mm)."""
    pairs, truth, rig = look
    x, y, z = truth["mouth_rest_mm"]
    pipe = _pipeline(rig, f"cup-rim,fixed:{x:.4f},{y:.4f},{z:.4f}")
    states = ""
    for k, p in enumerate(pairs):
        m = pipe.process(p)
        states += m["state"][0]
        if m["state"] == "VALID":
            err = abs(m["distance_mm"] - truth["frames"][k]["distance_mm"])
            assert err <= OFF_MM and err <= OFF_SIGMA * m["sigma_mm"], (k, err)
    assert states.count("V") >= 5, states
