"""The cup rim's whole-image search (targets/cup_rim/full_search.py, search.py) on cold
starts, against the simulator's exact truth (docs/cup-rim.md, "How it works" 6).

Scene: the matrix's ``navy-white-inside`` look (a navy mug, white inside: near the lips
its navy outer edge borders the dark face and the wall's shading, the white inside's
edge is the clear one), the whole approach at 2.5 fps (11 pairs, 80 mm to contact),
MJPG q95, rendered once per module (~4 s CPU). Before (main at 9b25748): 8 of the 11
cold starts found the rim with ``cup-rim`` and with ``cup-rim:40``, none on pairs 7, 9
and 10 (4-13 mm from the lips): the lip was identified there but seen on < 30 % of the
rim in a view, so the search's pick refused it.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereodist.bench.rim_matrix import _pipeline, _read_pairs, _rim_entry, render_look
from stereodist.rigio.opencv import read_rig
from stereodist.targets.cup_rim.search import MIN_AXIS_PX, arc_ellipses

PAIRS, FPS = 11, 2.5
TOL_MM = 1.0  # the matrix's "right circle": centre and radius within 1 mm of the truth


@pytest.fixture(scope="module")
def navy(tmp_path_factory):
    root = render_look(
        "navy-white-inside", tmp_path_factory.mktemp("rim_search"), pairs=PAIRS, fps=FPS
    )
    truth = json.loads((root / "truth.json").read_text())
    return root, read_rig(root / "rig_truth.yaml"), _read_pairs(root, "grey"), truth


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_every_cold_start_finds_the_navy_rim_and_none_is_valid(navy, spec):
    """Each pair a new pipeline (nothing tracked): the search's circle is the rim
    (centre and radius within 1 mm: the matrix's tolerance) on all 11 pairs, the near-
    contact ones included (the lip polished as a track lays its profiles, or placed from
    its inner edge), and DEGRADED on its own pair (first sight: no cold start is VALID)."""
    _root, rig, pairs, truth = navy
    x, y, z = truth["mouth_rest_mm"]
    for k in range(PAIRS):
        pipe = _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")
        m = pipe.process(pairs[k])
        prim = (_rim_entry(m) or {}).get("primitive") or {}
        assert prim.get("centre_mm") is not None, (k, m["reasons"])
        rim = truth["frames"][k]["rim"]
        dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])))
        dr = abs(float(prim["radius_mm"]) - rim["radius_mm"])
        assert dc <= TOL_MM and dr <= TOL_MM, (k, dc, dr)
        assert m["state"] != "VALID", k
        assert any(r.startswith("rim: first sight") for r in m["reasons"]), (k, m["reasons"])


def test_arc_ellipses_recovers_an_ellipse_from_its_front_arc():
    """An image showing only the front half of an ellipse's outline (what a rim near the
    lips leaves EdgeDrawing when the far half merges with the face): the ellipse fitted
    to that one arc has the true centre within 2.5 px and semi-axes within 3 px (a
    clean 1 px step, algebraic fit of ~300 edge pixels: the seed only needs the rim
    within its ±5 px band); short arcs and small curves are not proposed."""
    img = np.full((480, 640), 60, np.uint8)
    cx, cy, a, b, ang = 320.0, 200.0, 110.0, 40.0, 4.0
    mask = np.zeros((480, 640), np.float32)
    cv2.ellipse(mask, ((cx, cy), (2 * a, 2 * b), ang), 1.0, -1, cv2.LINE_AA)
    # the inside's contrast fades out toward the top (3.5 DN/px: below EdgeDrawing's
    # gradient threshold): only the front arc is an edge
    rows = np.arange(480, dtype=np.float32)[:, None]
    fade = np.clip((rows - (cy - 40.0)) / 40.0, 0.0, 1.0)
    img = np.rint(60.0 + 140.0 * mask * fade).astype(np.uint8)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    found = arc_ellipses(img)
    assert found, "no arc ellipse"
    best = min(found, key=lambda e: np.hypot(e[0] - cx, e[1] - cy))
    axes = sorted(best[3:5])
    assert np.hypot(best[0] - cx, best[1] - cy) <= 2.5, best
    assert abs(axes[1] - a) <= 3.0 and abs(axes[0] - b) <= 3.0, best
    assert all(min(e[3], e[4]) >= MIN_AXIS_PX for e in found)
    assert arc_ellipses(np.full((480, 640), 60, np.uint8)) == []


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """The matrix's ``paper`` look (a white paper cup, 0.4 mm wall, 1.8 mm rolled lip),
    its approach's first 27 pairs at 15 fps (the matrix's frames, noise seeded per
    frame: pair 26 is the matrix's), MJPG q95 (~10 s CPU)."""
    root = render_look("paper", tmp_path_factory.mktemp("rim_paper"), pairs=27)
    truth = json.loads((root / "truth.json").read_text())
    return read_rig(root / "rig_truth.yaml"), _read_pairs(root, "grey"), truth


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_a_first_lip_whose_halves_disagree_does_not_end_the_search(paper, spec):
    """The paper cup's pair 26: the search's first well-seen identified lip is a fit
    1.15 mm off the rim (one circle, 0.23 px residual, but its near and far halves at
    2.1-2.6σ, above a first sight's bound), and it ended the search (main at 670d737:
    that circle, DEGRADED). Now a well-seen lip ends it only when sound
    (``FullSearch._sound``: one circle, halves within HALVES_FULL), the pick prefers a
    sound lip (and of two fits of one rim the tighter): the cold start's circle is the
    rim (measured 0.03 mm, radius 0.02 mm off), DEGRADED (first sight)."""
    rig, pairs, truth = paper
    x, y, z = truth["mouth_rest_mm"]
    pipe = _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")
    m = pipe.process(pairs[26])
    prim = (_rim_entry(m) or {}).get("primitive") or {}
    assert prim.get("centre_mm") is not None, m["reasons"]
    rim = truth["frames"][26]["rim"]
    dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])))
    dr = abs(float(prim["radius_mm"]) - rim["radius_mm"])
    assert dc <= 0.3 and dr <= 0.3, (dc, dr)
    assert m["state"] == "DEGRADED"
    assert any(r.startswith("rim: first sight") for r in m["reasons"]), m["reasons"]
