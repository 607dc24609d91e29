"""The held pairs of the cup rim's track (:mod:`.track`): a partly seen, loose one is
polished instead of flagged.

Between two ring analyses (every :data:`.params.RING_EVERY` pairs) the track holds
the last pair's identification: the cup model with its wall says the fitted edge is
the outer one (identity ``model``). A held pair whose rim is partly seen (under
:data:`.params.GOOD_VISIBLE` of its profiles in a view, or a gap over
:data:`.params.MAX_GAP_DEG`) with a loose centre (σ over
:data:`.params.PARTIAL_OK_SIGMA_MM`) is DEGRADED (:func:`.verdict.rim_flags`); the
pair after it (anything flagged: the lip's structure analysed, the tracked lip
polished as the search's is) sees more of the rim: VALID. On a look whose outer edge
is faint on an arc (``random-5``: a brown cup, its outer edge 3-5 DN on the front) the
track flickered DEGRADED / VALID for 30 pairs. Such a held pair (:func:`holds` says it
is one) has its profiles laid again about its fit with the held ring's polarity per
arc and a weak step where they miss the rim (:func:`polished`, the polish's first
step); the result is kept when it is better seen, one circle, of the model's radius
and its halves agree, else the held pair stays as it was. The identification is not
touched (the same ring held, no ring analysis), and a pair the verdict would not flag
(well seen, or partly seen with a tight centre: the white cup near the lips) costs
nothing more.

SYNOPSIS
    >>> import numpy as np
    >>> cov = np.diag([0.01, 0.01, 0.01, 1e-4, 1e-4, 0.01])   # centre σ 0.17 mm
    >>> holds(cov, {"visible": (0.9, 0.8), "gap_deg": (40.0, 50.0)}, None)
    True
    >>> holds(cov, {"visible": (0.9, 0.45), "gap_deg": (40.0, 120.0)}, None)
    False
    >>> holds(cov / 4, {"visible": (0.9, 0.45), "gap_deg": (40.0, 120.0)}, None)
    True
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numpy.typing import NDArray

from stereodist.targets.cup_rim.params import (
    GOOD_VISIBLE,
    MAX_RESIDUAL_PX,
    PARTIAL_OK_SIGMA_MM,
    WEAK_CONTRAST_DN,
    WEAK_K_NOISE,
)
from stereodist.targets.cup_rim.verdict import centre_sigma, not_one_circle, partial_rim

__all__ = ["holds", "polished"]


def holds(cov6: NDArray, info: dict[str, Any], hv: tuple[float, Any] | None) -> bool:
    """Whether a tracked fit (its covariance ``cov6`` (6, 6), its edges' ``info``,
    :func:`.edges.rim_info`, and its halves' check ``hv``) may hold the last pair's
    identification: not the partial, loose rim :func:`.verdict.rim_flags` DEGRADES
    (the centre σ from ``cov6`` grown by the halves' ratio, as the observation's)."""
    if not partial_rim(info):
        return True
    k = max(1.0, hv[0]) if hv is not None else 1.0
    return centre_sigma(cov6, k) <= PARTIAL_OK_SIGMA_MM


def polished(
    refine: Callable[..., Any],
    left: NDArray,
    right: NDArray,
    rr: Any,
    fit: Any,
    ring: Any,
    info: dict[str, Any],
) -> tuple[Any, dict[str, Any]] | None:
    """The held pair's profiles laid again around its fit (``refine``: the target's
    ``_refine``, ±REFINE_BAND_PX, each arc's polarity of the held ring), with a weak
    step (WEAK_CONTRAST_DN, or WEAK_K_NOISE x the held ring's step noise) where they
    still miss the rim: ``(fit, info)`` when better seen than ``info`` in its worse
    view, within MAX_RESIDUAL_PX and one circle; else None."""
    circle = (fit.centre, fit.normal, fit.radius)
    out = refine(left, right, rr, circle, ring.polarity)
    if out is None or min(out[1]["visible"]) < GOOD_VISIBLE:
        noise = max(ring.info.get("noise", (0.0, 0.0)))
        weak = max(WEAK_CONTRAST_DN, WEAK_K_NOISE * noise)
        out2 = refine(left, right, rr, circle, ring.polarity, contrast=weak)
        if out2 is not None and (out is None or out2[1]["edges"] > out[1]["edges"]):
            out = out2
    if out is None or out[0].rms_px > MAX_RESIDUAL_PX or not_one_circle(out[0]):
        return None
    if min(out[1]["visible"]) <= min(info["visible"]):
        return None
    return out
