"""The whole-image search's cues on cups the luma search is blind to, and its
EdgeDrawing run once per image (targets/cup_rim/search.py, colour.py, full_search.py;
docs/cup-rim.md "How it works" 6 and "Colour"), against the simulator's exact truth.

Scene: the matrix's ``random-5`` look (``sample_look(5)``: an orange cup, BGR 38/82/148,
olive inside, tea, on the plain grey wall at 0.6 of the light, 3 DN noise), four pairs
of the 4 s approach (t = 0, 1.33, 2.67, 4 s), MJPG q95, rendered once per module
(~3 s CPU). Its outer edge is a step of 6-10 DN in luma, 14-26
in the colour channel ``Y + 0.5 (Cr - Cb)``; its inner edge (orange top, olive inside)
0-2 DN in luma and 5-8 in that channel: no single pair shows both edges of the lip.
Before (main at 32ea0ee) every cold start of the matrix's row was "no consistent rim
ellipse in both views" (0 of 16): the luma search found nothing and the colour
channel's circle, one edge of the lip seen, was dropped because only an identified lip
could make a channel the cup's.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from stereodist.bench.rim_matrix import _pipeline, _read_pairs, _rim_entry, render_look
from stereodist.rigio.opencv import read_rig
from stereodist.sim.looks import sample_look
from stereodist.targets.cup_rim import search
from stereodist.targets.cup_rim import target as target_module
from stereodist.targets.cup_rim.search import ImageEdges, arc_ellipses, ellipses

PAIRS, FPS = 4, 0.75
TOL_MM = 1.0  # the matrix's "right circle": centre and radius within 1 mm of the truth
FOUND = (0, 2)  # pairs whose cold start finds the rim (t = 0 and 2.67 s; on the matrix
# row: 6 of 8 cold starts, 7 of 8 with cup-rim:40; none on pairs 26 and 60 without R)


@pytest.fixture(scope="module")
def orange(tmp_path_factory):
    root = render_look(sample_look(5), tmp_path_factory.mktemp("rim_cues"), pairs=PAIRS, fps=FPS)
    truth = json.loads((root / "truth.json").read_text())
    return read_rig(root / "rig_truth.yaml"), _read_pairs(root, "grey"), truth


def _cold(rig, truth, pair, spec="cup-rim"):
    x, y, z = truth["mouth_rest_mm"]
    pipe = _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")
    return pipe.process(pair)


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_a_cold_start_finds_the_orange_rim_on_its_colour_channel_and_is_not_valid(orange, spec):
    """Nothing tracked: the search's circle is the rim (centre and radius within 1 mm,
    the matrix's tolerance), found on the colour channel, DEGRADED (one edge of the lip
    seen, and first sight): the channel is the cup's although its lip is not identified."""
    rig, pairs, truth = orange
    for k in FOUND:
        m = _cold(rig, truth, pairs[k], spec)
        e = _rim_entry(m) or {}
        prim = e.get("primitive") or {}
        assert prim.get("centre_mm") is not None, (k, m["reasons"])
        rim = truth["frames"][k]["rim"]
        dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])))
        dr = abs(float(prim["radius_mm"]) - rim["radius_mm"])
        assert dc <= TOL_MM and dr <= TOL_MM, (k, dc, dr)
        assert m["state"] != "VALID", k
        assert e["extra"].get("channel", "").startswith("colour"), (k, e["extra"])
        assert any(r.startswith("rim: first sight") for r in m["reasons"]), (k, m["reasons"])


def test_the_search_runs_edge_drawing_once_per_image_and_setting(orange, monkeypatch):
    """A cold start that goes through every stage of the search (the pairs, the
    sensitive pass, the one-view seeds, the arcs: the luma finds nothing here) runs
    EdgeDrawing at most once per image and threshold set; before, the sensitive
    detection ran three times per image (ellipse pairs, seeds, arcs)."""
    rig, pairs, truth = orange
    calls: dict[tuple[bytes, bool], int] = {}
    real = search._edge_drawing

    def counted(image, sensitive):
        key = (hashlib.sha1(np.ascontiguousarray(image).tobytes()).digest(), bool(sensitive))
        calls[key] = calls.get(key, 0) + 1
        return real(image, sensitive)

    monkeypatch.setattr(search, "_edge_drawing", counted)
    # (the lip's inner edge in the chroma planes identifies the colour channel's lip
    # early, targets/cup_rim/ring.py ring_in_chroma: without it, every stage runs)
    monkeypatch.setattr(target_module, "ring_in_chroma", lambda ring, *_a: ring)
    m = _cold(rig, truth, pairs[0])
    assert (_rim_entry(m) or {}).get("primitive"), m["reasons"]
    assert calls, "no EdgeDrawing at all"
    assert max(calls.values()) == 1, calls
    # the sensitive pass ran (the defaults found no lip) on the images of three channels
    assert sum(1 for _i, s in calls if s) >= 6, calls


def test_image_edges_gives_the_module_functions_results(orange):
    """One detection shared (ImageEdges) gives exactly what separate detections give:
    the ellipses with either threshold set and the arcs' ellipses."""
    _rig, pairs, _truth = orange
    for k in range(PAIRS):
        g = np.asarray(pairs[k].left)
        im = ImageEdges(g)
        for sensitive in (False, True):
            a, b = ellipses(g, sensitive=sensitive), im.ellipses(sensitive)
            assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        a, b = arc_ellipses(g), im.arcs()
        assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
