"""A cold start on a bull-nosed mug printed with a photo (the matrix's ``photo-print``
look), and the smooth-residual check (targets/cup_rim/edges.py
``systematic_residual_px``) against the simulator's truth and constructed residuals.

Before: 2 of the matrix's 496 cold starts were VALID with a wrong circle, both this
look (pair 34: centre 1.7 mm off), and the pair tracked from such a first sight was
VALID too (2.8 mm off). The mug's white rounded rim shows no step on its front arc;
the photo's top edge 6 mm below is the strongest one there; a fit mixing the back's
silhouette with it passes the ring and the halves (docs/cup-rim.md, "First sight").
Scene: the approach's first 2.3 s at 3 fps (8 pairs: 81.5 -> ~40 mm, the tilt growing
to 17°), MJPG q95, rendered once per module (~6 s CPU).
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from stereodist.bench.rim_matrix import _pipeline, _read_pairs, _rim_entry, render_look
from stereodist.rigio.opencv import read_rig
from stereodist.targets.cup_rim.edges import systematic_residual_px
from stereodist.targets.cup_rim.params import EDGE_BIAS_PX

PAIRS, FPS = 8, 3.0
TOL_MM = 1.0  # the matrix's "right circle": centre and radius within 1 mm


@pytest.fixture(scope="module")
def look(tmp_path_factory):
    root = render_look("photo-print", tmp_path_factory.mktemp("rim_print"), pairs=PAIRS, fps=FPS)
    return root, read_rig(root / "rig_truth.yaml"), _read_pairs(root, "grey")


def test_no_cold_start_nor_the_pair_after_is_valid_with_a_wrong_circle(look):
    """Every pair a cold start (a new pipeline, ``cup-rim`` and the true mouth) and the
    pair after it (tracked from that first sight): no VALID reading whose circle is
    more than 1 mm off (centre or radius) or whose distance is off by more than 0.5 mm
    or 4σ; the wrong circles are really found here (measured: pairs 4-7, 1.1-2.9 mm
    off) and DEGRADED with the smooth-residual reason (0.17-0.35 px, σ allows 0.15)."""
    root, rig, pairs = look
    truth = json.loads((root / "truth.json").read_text())
    x, y, z = truth["mouth_rest_mm"]
    wrong = []
    for k in range(PAIRS):
        pipe = _pipeline(rig, f"cup-rim,fixed:{x:.4f},{y:.4f},{z:.4f}")
        for j in (k, k + 1)[: 2 if k + 1 < PAIRS else 1]:
            m = pipe.process(pairs[j])
            prim = (_rim_entry(m) or {}).get("primitive") or {}
            if prim.get("centre_mm") is None:
                continue
            rim = truth["frames"][j]["rim"]
            dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])))
            off = dc > TOL_MM or abs(prim["radius_mm"] - rim["radius_mm"]) > TOL_MM
            if m["state"] == "VALID":
                assert not off, (k, j, dc, prim["radius_mm"])
                err = abs(m["distance_mm"] - truth["frames"][j]["distance_mm"])
                assert err <= min(0.5, 4 * m["sigma_mm"]), (k, j, err, m["sigma_mm"])
            if off and j == k:
                wrong.append(m["reasons"])
    assert len(wrong) >= 3, wrong
    assert all(any("the edges are not one circle" in r for r in rs) for rs in wrong), wrong


def _fit(res, theta):
    return SimpleNamespace(residuals_px=(np.asarray(res),), theta=(np.asarray(theta),))


def test_smooth_residual_separates_a_misfit_from_edge_noise():
    """Constructed residuals on 200 edges around the rim: white noise of 0.05-0.4 px
    (a clean to a dark, noisy image) gives < 0.05 px of smooth residual (noise left
    in a 7-edge mean: σ/√7, removed); noise plus a misfit on half the rim (a bump of
    0.4 px, what a fit mixing two curves leaves: measured 0.17-0.35 px on photo-print)
    gives its rms (0.20) within 0.05 px, above the bound (the covariance's systematic
    floor, 0.15 px); ``only_above`` skips only what cannot exceed it."""
    rng = np.random.default_rng(3)
    th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    bump = np.where(th < np.pi, 0.4 * np.sin(th), 0.0)
    for s in (0.05, 0.1, 0.2, 0.4):
        noise = rng.normal(0, s, th.size)
        assert systematic_residual_px(_fit(noise, th)) < 0.05, s
        got = systematic_residual_px(_fit(noise + bump, th))
        want = float(np.sqrt(np.mean(bump**2)))
        assert abs(got - want) < 0.05, (s, got, want)
        # the shortcut (a bound from sum(r²)) never hides a value above its bound ...
        assert systematic_residual_px(_fit(noise + bump, th), only_above=EDGE_BIAS_PX) == got
        # ... and skips the clean rim's (noise 0.05-0.1 px: the bound is below 0.15)
        if s <= 0.1:
            assert systematic_residual_px(_fit(noise, th), only_above=EDGE_BIAS_PX) is None
    assert want > EDGE_BIAS_PX
    # (shuffled order: the edges are sorted by their angle first)
    perm = rng.permutation(th.size)
    assert systematic_residual_px(_fit(bump[perm], th[perm])) == pytest.approx(want, abs=0.02)
