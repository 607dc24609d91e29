"""The lip's other edge in colour (targets/cup_rim/ring.py ``ring_across``,
``ring_in_chroma``; target.py ``_settle``) against the simulator's truth, and why a
given radius alone cannot decide one edge.

Scene: the matrix's ``random-5`` look (``sim.looks.sample_look(5)``: a brown cup, BGR
37/82/148, rim top 40/87/163, a teal inside 28/128/126 with tea, a 4.87 mm wall, 60 %
of the light, 3.1 DN noise, 0.9 px blur, plain background), the drinking approach's
first 24 pairs at 15 fps, MJPG q95 through the ``video:`` source (~10 s CPU). The rim
top and the inside have the same luma: at the true rim the lip's inner edge is a step
of 0.5-1 DN in luma (and none in the warm colour channel the cup is tracked on), of
5-8 DN in Cr (per line, at 1.2-1.5 DN of noise). Before: every pair one edge seen,
"inner or outer edge undecidable", 0 of 61 VALID with and without ``cup-rim:40``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from stereodist.bench.drinking import RimSheet
from stereodist.bench.rim_matrix import _pipeline
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.rigio.opencv import read_rig
from stereodist.sim import Effects, pose_facing, render_pair, seed_rig
from stereodist.targets.cup_rim import CupRimTarget, rim_rig
from stereodist.targets.cup_rim.colour import colour_channel
from stereodist.targets.cup_rim.ring import (
    SUPPORT_MIN,
    RingEdge,
    RingEvidence,
    ring_across,
    ring_evidence,
    ring_in_chroma,
)

PAIRS = 24
WALL_MM = 4.873  # the look's wall (sim.looks.sample_look(5))
OFF_MM, OFF_SIGMA = 0.5, 4.0  # issue 17's bound on a VALID reading


def _single(d_mm: float = 0.0) -> RingEvidence:
    e = RingEdge(d_mm, 0.5, 8.0, 1)
    return RingEvidence(
        kind="single", outer_mm=None, inner_mm=None, wall_mm=None, here_mm=d_mm,
        edges=(e,), rim_dn=np.full(2, np.nan), polarity=None, back_seen=(0.0, 0.0),
        present=None, outer_at=None, inner_polarity=None, lines=(48, 48),
    )  # fmt: skip


def _other(*edges: tuple[float, float]) -> RingEvidence:
    ev = _single()
    return RingEvidence(
        **{**ev.__dict__, "kind": "many", "edges": tuple(RingEdge(d, s, 9.0, -1) for d, s in edges)}
    )


def test_one_edge_with_a_clear_partner_inside_in_another_channel_is_the_outer_one():
    """A partner 1.2-8 mm inside, clear (support >= SUPPORT_MIN): the lip, the edge seen
    its outer one and the wall their distance; a partner too weak, none, or any edge
    1.2 mm or more outside the one seen (it may then be the inner edge): unchanged."""
    ring = ring_across(_single(0.2), [("Cr", _other((-4.6, 0.42), (0.6, 0.4)))])
    assert ring.kind == "ring" and ring.outer_mm == 0.2 and ring.info["across"] == "Cr"
    assert ring.inner_mm == -4.6 and abs(ring.wall_mm - 4.8) < 1e-9
    for others in (
        [("Cr", _other((-4.6, SUPPORT_MIN - 0.05)))],  # too weak
        [("Cr", _other((-0.6, 0.5)))],  # the same edge (chroma's blur), not a partner
        [("Cb", _other((-4.6, 0.5))), ("Cr", _other((3.7, 0.4)))],  # one outside
        [("Cr", _other((-9.0, 0.5)))],  # beyond the widest lip
        [],
    ):
        assert ring_across(_single(0.2), others).kind == "single", others


@pytest.fixture(scope="module")
def look(approaches):
    pairs, truth, root = approaches.pairs("random-5", PAIRS)
    return pairs, truth, read_rig(root / "rig_truth.yaml")


def test_the_inner_edge_is_in_the_chroma_where_the_channel_shows_one_edge(look):
    """At the true rim (every 4th pair), the warm colour channel shows one edge of the
    plane, on the true rim (within 0.2 mm); with the chroma planes the lip: its outer
    edge that one, its width the wall's within 0.4 mm (two 0.2 mm samples of each edge
    and the chroma's 4:2:0 blur; measured 4.6-5.2 over the approach)."""
    pairs, truth, rig = look
    rr = rim_rig(_pipeline(rig, "cup-rim,fixed:0,0,100").stereo)
    R1 = rr.cams[0]
    for k in range(0, PAIRS, 4):
        rim = truth["frames"][k]["rim"]
        c, n = R1 @ np.asarray(rim["centre_mm"]), R1 @ np.asarray(rim["normal"])
        n = n if n[2] < 0 else -n
        p = pairs[k]
        ev = ring_evidence(colour_channel(p.left, 1), colour_channel(p.right, 1), rr, c, n, 40.0)
        assert ev.kind == "single" and abs(ev.here_mm) <= 0.2, (k, ev.kind, ev.edges)
        both = ring_in_chroma(ev, (p.left, p.right), rr, c, n, 40.0)
        assert both.kind == "ring" and both.outer_mm == ev.here_mm, (k, both.kind)
        assert abs(both.wall_mm - WALL_MM) <= 0.4, (k, both.wall_mm)


def _run(look, spec: str) -> list[tuple[str, float | None, float | None]]:
    pairs, truth, rig = look
    x, y, z = truth["mouth_rest_mm"]
    pipe = _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")
    out = []
    for k, p in enumerate(pairs):
        m = pipe.process(p)
        err = (
            None
            if m["distance_mm"] is None
            else m["distance_mm"] - truth["frames"][k]["distance_mm"]
        )
        out.append((m["state"], err, m["sigma_mm"]))
    return out


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_the_brown_cup_is_valid_and_right(look, spec):
    """Through the real path: VALID on at least 16 of the 24 pairs (measured 21 and 21;
    main 0: "one edge of the lip seen"), every VALID reading within 0.5 mm and 4σ of
    the true distance (measured <= 0.14 mm)."""
    rows = _run(look, spec)
    valid = [(e, s) for st, e, s in rows if st == "VALID"]
    assert len(valid) >= 16, "".join(st[0] for st, _, _ in rows)
    for e, s in valid:
        assert abs(e) <= OFF_MM and abs(e) <= OFF_SIGMA * s, (e, s)


def test_a_radius_given_as_the_lips_inner_one_is_refused(look):
    """``cup-rim:35.1`` (the true cup's inner radius, 40 - 4.87): the lip seen is the
    outer edge at 40 mm, not that cup: never VALID."""
    rows = _run(look, "cup-rim:35.1")
    assert not [r for r in rows if r[0] == "VALID"], rows


@dataclass(frozen=True)
class EdgeSheet(RimSheet):
    """A planar cup top with one edge of the plane at 40 mm, 70 DN outside, 200 inside
    (the liquid 60 DN from 28 mm): ``radius_mm`` 40, the rim top (40 - 4 mm) of the
    inside's grey (the edge is the outer one), or ``radius_mm`` 44, a 4 mm rim top of
    the surround's grey (the edge is the inner one). Both have the same albedo."""

    def albedo(self, uv):
        r = np.hypot(uv[:, 0], uv[:, 1])
        out = np.full(len(uv), 70.0, np.float32)
        out[r < 40.0] = 200.0
        out[r < 28.0] = 60.0
        return out


def test_one_edge_and_a_radius_alone_are_two_cups_in_the_same_pixels():
    """Why ``cup-rim:R`` alone cannot make one edge VALID: a 40 mm cup whose rim top
    has its inside's grey and a 44 mm cup (4 mm wall) whose rim top has the surround's
    grey make the same pair; ``cup-rim:40`` is right for the first and the inner radius
    of the second (a VALID reading there: 4 mm off in radius, the wrong R absorbed).
    The pixels cannot tell them apart, so both are refused as the issue asks: DEGRADED
    ``one edge of the lip seen`` on the first pair and the one tracked from it, never
    VALID. (A taught or learnt wall decides it: the cup model's own measurement of
    that cup, tests/targets/test_cup_rim_ring.py; the chroma's partner edge above.)"""
    stereo = SparseStereo(seed_rig())
    pose = pose_facing((0.0, 10.0, 150.0), tilt_x_deg=20.0)
    a = render_pair(seed_rig(), [(EdgeSheet(radius_mm=40.0), pose)], effects=Effects())
    b = render_pair(
        seed_rig(),
        [(EdgeSheet(radius_mm=44.0, margin=60.0 / 44.0), pose)],
        effects=Effects(),
    )
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    t = CupRimTarget(radius_mm=40.0)
    for _ in range(2):
        [obs] = t.locate(a.left, a.right, stereo)
        assert obs.circle is not None and abs(obs.circle.radius - 40.0) < 0.3
        assert obs.extra["lip"] == "single", obs.extra["lip"]
        assert any(s == "DEGRADED" and "one edge of the lip" in r for s, r in obs.flags)
