"""``write_drinking(first=K)``: only the sequence's end, its images and truth as in the
whole sequence (the rim tests of the approach's last pairs render only those)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.sim import Effects
from stereodist.sim.drinking import DrinkingScene, write_drinking
from stereodist.sources.video import VideoPairSource


def _pairs(paths, decode):
    with VideoPairSource(paths[0], paths[1], decode=decode) as src:
        return [(p.left, p.right) for p in src]


def test_the_end_of_a_sequence_is_its_last_pairs(tmp_path, rig):
    """Pairs 2-3 of a 4-pair sequence written alone: the same truth and, past the first
    pair, the same decoded images as pairs 2-3 of the whole one. A video's first frame
    comes out of OpenCV's MJPG round trip a little differently from the same image later
    in a video (measured here: up to 27 DN on ~13 % of the pixels, 0.35 DN mean), so the
    first pair is held to a 1 DN mean."""
    scene = DrinkingScene(approach_s=0.5)
    kw = dict(scene=scene, rig=rig, effects=Effects.none(), seed=1, workers=1)
    whole = write_drinking(tmp_path / "whole", 4, **kw)
    end = write_drinking(tmp_path / "end", 4, first=2, **kw)
    ta, tb = (json.loads(p.read_text()) for p in (whole[2], end[2]))
    assert tb["n_pairs"] == 2 and tb["frames"] == ta["frames"][2:]
    for decode in ("grey", "bgr"):
        a, b = _pairs(whole, decode), _pairs(end, decode)
        assert len(a) == 4 and len(b) == 2
        for v in range(2):
            assert np.array_equal(a[3][v], b[1][v])
            assert np.abs(a[2][v].astype(float) - b[0][v]).mean() < 1.0
    with pytest.raises(InputError):
        write_drinking(tmp_path / "bad", 4, first=1, faults="drop:right:2", **kw)
