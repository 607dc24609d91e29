"""Issue 17's "Done when" on a CI-sized piece of the cup-rim matrix (docs/cup-rim.md).

The matrix (``stereodist.bench.rim_matrix``, the simulator's appearance generator
``sim.looks``) renders the drinking scene's clean approach for a cup look and measures
it through the real path: MJPG videos, the ``video:`` source with grey decoding, the
whole ``MeasurementPipeline`` with ``cup-rim[:R],fixed:MOUTH``, every reading against
the exact truth. Here: four looks that broke the old detector (a busy background that
made it fit the lip's inner edge, a red band printed below the rim that pulled it, a
dark navy mug it was blind to, a clear plastic cup), with and without ``:R``, 16 pairs
at 6 fps (the first 2.5 s of the approach: the rim from 81 mm to ~20 mm of the lips,
the cup tilting toward the face) and 3 cold starts (a new pipeline on one pair) each;
the clear cup, whose refracting walls take ~8 s of CPU a pair to render (the opaque
looks ~1 s), over the same 2.5 s at half the rate (8 pairs at 3 fps); renders cached
per module (~110 s CPU). The whole matrix's figures (28 looks and random
ones, 61 pairs, 8 cold starts per row) are in docs/cup-rim.md
(``scripts/bench/rim_matrix.py``).

Tolerances: the issue's. A VALID reading off by more than 0.5 mm or by more than 4σ is
a failure on any look (the clear one included); VALID on at least 80 % of the pairs of
an opaque look; the whole-image search right (centre and radius within 1 mm) on at
least 90 % of the opaque looks' cold starts.
"""

from __future__ import annotations

import pytest

from stereodist.bench.rim_matrix import _pipeline, _read_pairs, measure_look, render_look
from stereodist.live.runner import auto_decode

OPAQUE = ("white-busy", "red-band", "navy")
LOOKS = (*OPAQUE, "clear")
PAIRS = 16
FPS = 6.0
CLEAR_PAIRS, CLEAR_FPS = 8, 3.0  # the same 2.5 s of the approach
COLD = 3


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    from stereodist.rigio.opencv import read_rig

    cache = tmp_path_factory.mktemp("rim_matrix_ci")
    out = {}
    for look in LOOKS:
        n, fps = (CLEAR_PAIRS, CLEAR_FPS) if look == "clear" else (PAIRS, FPS)
        root = render_look(look, cache, pairs=n, fps=fps, workers=2)
        rig = read_rig(root / "rig_truth.yaml")
        pairs = _read_pairs(root, auto_decode(_pipeline(rig, "cup-rim,fixed:0,0,100")))
        for known in (False, True):
            out[look, known] = measure_look(
                root, radius_known=known, cold_starts=COLD, pairs_cache=pairs
            )
    return out


@pytest.mark.parametrize("known", [False, True], ids=["cup-rim", "cup-rim:R"])
@pytest.mark.parametrize("look", LOOKS)
def test_no_valid_reading_is_wrong(rows, look, known):
    """No VALID reading off by more than 0.5 mm or 4σ (also on the clear cup)."""
    r = rows[look, known]
    bad = [
        (k, round(p[1], 3), round(p[2], 3))
        for k, p in enumerate(r["per_pair"])
        if p[0] == "VALID" and (abs(p[1]) > 0.5 or abs(p[1]) > 4 * p[2])
    ]
    assert not bad, (look, r["targets"], bad, r["states"])


@pytest.mark.parametrize("known", [False, True], ids=["cup-rim", "cup-rim:R"])
@pytest.mark.parametrize("look", OPAQUE)
def test_opaque_cups_are_measured(rows, look, known):
    """VALID on at least 80 % of the approach after its first pair (a whole-image
    search's first sight, DEGRADED until the next pair confirms it: one pair of the
    session, 1/16 of this short piece, 1/61 of the matrix's approach), the radius of
    the VALID readings the outer rim's (not the inner edge 3.5 mm inside: within
    0.2 mm of 40)."""
    r = rows[look, known]
    after = r["states"][1:]
    assert r["states"][0] == "D", r["states"]
    assert after.count("V") >= 0.8 * len(after), (look, r["targets"], r["states"], r["reasons"])
    assert abs(r["radius_mm"] - r["true_radius_mm"]) < 0.2, r["radius_mm"]


def test_whole_image_search_finds_the_rim(rows):
    """Cold starts (a new pipeline on one pair, 3 per row spread over the approach):
    right on at least 90 % of the opaque looks' ones, and never VALID when wrong."""
    cold = [rows[look, known] for look in OPAQUE for known in (False, True)]
    right = sum(r["cold_right"] for r in cold)
    total = sum(r["cold_starts"] for r in cold)
    assert right >= 0.9 * total, [(r["look"], r["cold_right"], r["cold_frames"]) for r in cold]
    assert all(r["cold_wrong_valid"] == 0 for r in rows.values())
