"""The whole-image search's last resort, the frame's blue (targets/cup_rim/colour.py
``BLUE``, ``LAST_RESORT``; docs/cup-rim.md "Colour"), against the simulator's truth.

Scene: the matrix's ``random-2`` look (``sample_look(2)``: a blue-violet cup, BGR
219/136/110, rim top 235/145/116, a 2.5 mm wall, water, on a gravel photo, a third of
the light, 2.4 DN noise, 1.2 px blur), the first three pairs of the 4 s approach at 1.5
fps (t = 0, 0.67, 1.33 s), MJPG q95 (~2 s CPU to render). At the true rim (docs/rim-matrix.md,
rimblue) the lip's outer edge is a step of 1-3 DN in luma and 5-12 DN in the blue (at a
line-to-line spread of 2-3 and 5 DN), its inner edge 2-3 DN in luma at 1.4-1.6 DN (2-7 in
the blue at 3-5): EdgeDrawing closes no ellipse on the rim in both views in luma or in
the colour channels, in the blue it does on the early pairs. Before (main 2b447ce) every cold
start of the matrix's row was "no consistent rim ellipse in both views" (0 of 16).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereodist.bench.rim_matrix import _pipeline, _read_pairs, _rim_entry, render_look
from stereodist.rigio.opencv import read_rig
from stereodist.sim.looks import sample_look
from stereodist.targets.cup_rim import colour
from stereodist.targets.cup_rim.colour import BLUE, colour_channel

PAIRS, FPS = 3, 1.5
TOL_MM = 1.0  # the matrix's "right circle": centre and radius within 1 mm of the truth
FOUND = (0, 1)  # pairs whose cold start finds the rim (t = 0 and 0.67 s; measured 0.13-0.21
# mm off in centre, 0.01-0.10 in radius; t = 1.33 s finds none. On the matrix's 61
# pairs: 10 of the 11 pairs 0, 3, .. 30, none from 33 on: the outer edge in the blue
# falls from 12 to 5 DN as the cup nears the face)


@pytest.fixture(scope="module")
def blue_cup(tmp_path_factory):
    root = render_look(sample_look(2), tmp_path_factory.mktemp("rim_blue"), pairs=PAIRS, fps=FPS)
    truth = json.loads((root / "truth.json").read_text())
    return read_rig(root / "rig_truth.yaml"), _read_pairs(root, "grey"), truth


def _pipe(rig, truth, spec="cup-rim"):
    x, y, z = truth["mouth_rest_mm"]
    return _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")


def _off(m: dict, rim: dict) -> tuple[float, float] | None:
    prim = (_rim_entry(m) or {}).get("primitive") or {}
    if prim.get("centre_mm") is None:
        return None
    dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])))
    return dc, abs(float(prim["radius_mm"]) - rim["radius_mm"])


def test_the_blue_channel_is_the_frames_blue_smoothed_at_mid_grey():
    """``colour_channel(frame, BLUE)``: the B of the frame (JFIF, Y + 1.772 (Cb - 128)),
    smoothed, its mean at 128: a blue cup against a grey of its luma is a step of ~60 DN
    there and of ~4 in the luma."""
    bgr = np.zeros((40, 40, 3), np.uint8)
    bgr[:, :20] = (219, 136, 110)  # the cup's blue-violet, full light
    bgr[:, 20:] = 140  # a grey of about its luma (137)
    c = colour_channel(bgr, BLUE).astype(float)
    assert abs(c.mean() - 128.0) < 1.0
    assert c[20, 5] - c[20, 35] > 60.0
    y = bgr @ np.array([0.114, 0.587, 0.299])
    assert abs(y[20, 5] - y[20, 35]) < 5.0
    assert colour_channel(np.zeros((8, 8), np.uint8), BLUE) is None  # no colour: none


@pytest.mark.parametrize("spec", ["cup-rim", "cup-rim:40"])
def test_a_cold_start_finds_the_blue_rim_in_the_blue_and_is_not_valid(blue_cup, spec):
    """Nothing tracked: the search's circle is the rim (centre and radius within 1 mm),
    found in the blue channel, not VALID (first sight, and one edge of the lip seen at
    most); the pair tracked after it is not VALID either or, if it is, within the
    issue's 0.5 mm and 4σ."""
    rig, pairs, truth = blue_cup
    for k in FOUND:
        pipe = _pipe(rig, truth, spec)
        m = pipe.process(pairs[k])
        off = _off(m, truth["frames"][k]["rim"])
        assert off is not None, (k, m["reasons"])
        assert off[0] <= TOL_MM and off[1] <= TOL_MM, (k, off)
        assert m["state"] != "VALID", k
        assert (_rim_entry(m) or {})["extra"].get("channel") == "blue", k
        m2 = pipe.process(pairs[k + 1])
        if m2["state"] == "VALID":
            err = abs(m2["distance_mm"] - truth["frames"][k + 1]["distance_mm"])
            assert err <= 0.5 and err <= 4.0 * m2["sigma_mm"], (k, err)


@pytest.fixture(scope="module")
def white_cup(tmp_path_factory):
    root = render_look("white", tmp_path_factory.mktemp("rim_white"), pairs=2, fps=0.5)
    truth = json.loads((root / "truth.json").read_text())
    return read_rig(root / "rig_truth.yaml"), _read_pairs(root, "grey"), truth


def test_the_blue_is_not_looked_at_where_another_channel_finds_the_cup(
    white_cup, blue_cup, monkeypatch
):
    """A last resort: the white cup's cold start and tracked pair never ask for the blue
    channel (its lip is found in luma); the blue cup's cold start does (nothing in luma or
    the colour channels)."""
    asked: list[int] = []
    real = colour.colour_channel

    def counted(image, sign):
        asked.append(sign)
        return real(image, sign)

    monkeypatch.setattr(colour, "colour_channel", counted)
    rig, pairs, truth = white_cup
    pipe = _pipe(rig, truth)
    for p in pairs:
        pipe.process(p)
    assert BLUE not in asked, asked
    rig, pairs, truth = blue_cup
    _pipe(rig, truth).process(pairs[0])
    assert BLUE in asked
