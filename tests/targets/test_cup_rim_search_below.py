"""The whole-image search's pick and a lost track's lip (targets/cup_rim/full_search.py
``_below``, ``FullSearch._continued``), against the simulator's exact truth.

Scenes: the matrix's ``grey`` look (a grey cup as dim as the 90 DN wall: its lip's
outer edge is ~2 DN, the inner edge against the coffee ~11 DN, the coffee's surface a
clear circle 34 mm down the cup's axis), the approach at 2.5 fps (5 pairs, 80 -> 55 mm
from the lips, ~2 s CPU); and ``white-dark`` (a white cup at a quarter of the light),
the approach's first 53 pairs at 15 fps (~20 s CPU), MJPG q95.

Before (main 4988e4b): the grey cold start on pair 0 took the coffee's surface (a 36.7
mm circle 34 mm below the rim, seen on more of it than the lip's inner edge), and the
track held it for 13 pairs (26 mm off); the white-dark track was lost at pair 51 (its
outer edge seen on 28 % of the rim in the left view) and the whole-image search refused
the lip it found there (the cup model's radius, seen on 30-39 %: under the 50 % a search
asks with nothing tracked): INVALID on every pair 51-60.
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from stereodist.bench.rim_matrix import (
    _pipeline,
    _read_pairs,
    _rim_entry,
    render_look,
)
from stereodist.rigio.opencv import read_rig
from stereodist.targets.cup_rim.full_search import _below
from tests.targets.rim_rows import valid_right


def _cand(centre, normal, radius):
    n = np.asarray(normal, float)
    fit = SimpleNamespace(centre=np.asarray(centre, float), normal=n / np.linalg.norm(n),
                          radius=float(radius))  # fmt: skip
    return SimpleNamespace(fit=fit)


def test_a_circle_down_another_s_axis_is_below_it():
    """The camera at the origin looks into a cup whose opening faces it: the liquid's
    surface 34 mm down the axis (further from the camera) is below the rim's inner
    edge, not the other way round; a circle beside it, tilted, or much larger is not."""
    n = np.array([0.0, -0.53, -0.85])  # toward the camera (from a centre at +z)
    rim = _cand([0.0, 0.0, 300.0], n, 36.4)
    coffee = _cand(np.array([0.0, 0.0, 300.0]) - 34.0 * n, -n, 36.7)  # (either sign)
    assert _below(coffee, rim)
    assert not _below(rim, coffee)
    beside = _cand(np.array([20.0, 0.0, 300.0]) - 34.0 * n, n, 36.7)
    assert not _below(beside, rim)
    tilted = _cand(np.array([0.0, 0.0, 300.0]) - 34.0 * n, [0.3, -0.53, -0.85], 36.7)
    assert not _below(tilted, rim)
    larger = _cand(np.array([0.0, 0.0, 300.0]) - 34.0 * n, n, 40.0)
    assert not _below(larger, rim)
    lip = _cand(np.array([0.0, 0.0, 300.0]) - 3.0 * n, n, 36.7)  # within a lip's width
    assert not _below(lip, rim)


@pytest.fixture(scope="module")
def grey(tmp_path_factory):
    root = render_look("grey", tmp_path_factory.mktemp("rim_grey_cold"), pairs=5, fps=2.5)
    truth = json.loads((root / "truth.json").read_text())
    return read_rig(root / "rig_truth.yaml"), _read_pairs(root, "grey"), truth


def test_the_grey_cold_start_takes_the_lip_not_the_coffee(grey):
    """Each pair a new pipeline: the search's circle lies in the rim's plane (centre
    within 1.5 mm of the true rim's: the lip's inner edge, one edge seen, 36.3-36.5 mm;
    measured <= 0.9 mm), never the coffee's surface 34 mm below, and is not VALID (one
    edge of the lip: inner or outer undecidable)."""
    rig, pairs, truth = grey
    x, y, z = truth["mouth_rest_mm"]
    for k in range(len(pairs)):
        pipe = _pipeline(rig, f"cup-rim,fixed:{x:.4f},{y:.4f},{z:.4f}")
        m = pipe.process(pairs[k])
        prim = (_rim_entry(m) or {}).get("primitive") or {}
        assert prim.get("centre_mm") is not None, (k, m["reasons"])
        rim = truth["frames"][k]["rim"]
        dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])))
        assert dc <= 1.5, (k, dc, prim["radius_mm"])
        assert m["state"] != "VALID", k


@pytest.fixture(scope="module")
def white_dark(approaches):
    return approaches.rows("white-dark", 53, specs=("cup-rim",))["cup-rim"]


def test_a_lost_track_s_lip_is_taken_where_the_track_left_it(white_dark):
    """Pair 51: the track lost, the search's lip near the track's last circle (the cup
    model's radius, seen on 30-39 % of the rim) is taken as the track's: VALID and
    right (measured -0.19 mm, 1.9σ); pairs 52 on: circles 0.65-1.44 mm off the rim (the
    far arc against the face), DEGRADED (partial, not one circle), none VALID. Every
    VALID reading of the 53 pairs within 0.5 mm and 4σ; VALID on 45 (main 44)."""
    valid = valid_right(white_dark, centre=False)
    states = "".join(m["state"][0] for m, _, _ in white_dark)
    assert states[51] == "V", states
    assert valid >= 45, states
