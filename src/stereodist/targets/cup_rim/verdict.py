"""The cup rim's verdict on one fitted circle: the reasons a reading is not VALID.

Pure: from the fit, its edge information, the lip's ring evidence and the halves'
check (Birge's ratio), the flags in the order the target applies them (visibility and
residual, the smooth residual along the rim, the lip's identity, the halves, first
sight). The target (:mod:`stereodist.targets.cup_rim.target`) keeps the state that
feeds it (a suspect lip, the pairs in a row whose halves agree, a confirming pair).
docs/cup-rim.md explains each bound; the values are in
:mod:`stereodist.targets.cup_rim.params`.

SYNOPSIS
    flags, smooth = rim_flags(fit, info, ring, cov6, hv, search="tracked",
                              identified=True, lip_suspect=False, agree=0,
                              confirming=False)
    for state, why in flags:
        obs.flag(state, why)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.rim import RimFit
from stereodist.state import State
from stereodist.targets.cup_rim.edges import systematic_residual_px
from stereodist.targets.cup_rim.params import (
    EDGE_BIAS_PX,
    FIRST_SIGHT,
    GOOD_VISIBLE,
    HALVES_FULL,
    HALVES_MAX,
    HALVES_SUSPECT,
    MAX_GAP_DEG,
    MAX_RESIDUAL_PX,
    MIN_VISIBLE,
    PARTIAL_NEAR_SIGMA_MM,
    PARTIAL_OK_SIGMA_MM,
    SUSPECT_AGREE_PAIRS,
)
from stereodist.targets.cup_rim.ring import RingEvidence

__all__ = ["FAR_HALF", "centre_sigma", "not_one_circle", "partial_rim", "rim_flags"]

#: a tracked lip re-seated on its far half (:meth:`.track.Tracking._far_half`)
FAR_HALF = (
    "rim: the near half's edges are another edge (a print or a rolled lip's front below"
    " the rim?): placed by the far half and the cup's radius, no check between halves"
)


def rim_flags(
    fit: RimFit,
    info: dict[str, Any],
    ring: RingEvidence,
    cov6: NDArray[np.float64],
    hv: float | None,
    *,
    search: str,
    identified: bool,
    lip_suspect: bool,
    agree: int,
    confirming: bool,
    marks: dict[str, Any] | None = None,
) -> tuple[list[tuple[State, str]], float | None]:
    """The flags of one rim reading, in order, and the smooth residual along the rim.

    ARGUMENTS
        fit: the circle fitted to both views' edges.
        info: the edges' information (``visible`` (2,) share per view, ``gap_deg``
            (2,) largest angular gap per view).
        ring: the lip's evidence (its ``reason()`` when the lip is not identified).
        cov6: (6, 6) the fit's covariance after Birge's ratio.
        hv: the halves' Birge ratio, ``None`` when one half is unseen.
        search: ``"full"`` for a whole-image search's circle, else the track's kind.
        identified: whether the fitted edge is known to be the lip's outer one.
        lip_suspect, agree: the cup's halves disagreed once; pairs in a row agreeing since.
        confirming: the pair tracked from a first sight (held to the search's bound).
        marks: if given, ``marks["partial_arc"]`` is set to the fit's centre σ (mm) when
            a partial rim is left VALID by PARTIAL_NEAR_SIGMA_MM only (above
            PARTIAL_OK_SIGMA_MM): the track treats that pair as flagged.

    RETURNED VALUE
        ``(flags, smooth)``: ``flags`` a list of ``(State, reason)``; ``smooth`` the
        smooth residual in px (``None`` when it could not exceed its bound).
    """
    flags: list[tuple[State, str]] = []
    vmin = min(info["visible"])
    gmax = max(info["gap_deg"])
    sig_fit = centre_sigma(cov6)
    partial = partial_rim(info)
    if vmin < MIN_VISIBLE:
        flags.append((State.INVALID, f"rim: only {vmin:.0%} of the rim visible in a view"))
    elif fit.rms_px > MAX_RESIDUAL_PX:
        flags.append((State.INVALID, f"rim: fit residual {fit.rms_px:.2f} px"))
    elif partial and sig_fit > PARTIAL_NEAR_SIGMA_MM:
        # (the fit's own σ: what a partial rim leaves undetermined; the systematic
        # floor added after it is the same for a whole rim)
        flags.append(
            (
                State.DEGRADED,
                f"rim: {vmin:.0%} of the rim visible (gap {gmax:.0f}°), centre σ {sig_fit:.2f} mm",
            )
        )
    elif partial and sig_fit > PARTIAL_OK_SIGMA_MM:
        # a partial rim near the lips (docs/cup-rim.md, "Flags"): VALID, its σ covers it
        if marks is not None:
            marks["partial_arc"] = round(sig_fit, 3)
    smooth = _smooth(fit)
    if smooth is not None and smooth > EDGE_BIAS_PX:
        # (the covariance allows EDGE_BIAS_PX of systematic edge error: beyond it
        # the edges are not one circle, σ does not cover the reading)
        flags.append(
            (
                State.DEGRADED,
                f"rim: the edges are not one circle: {smooth:.2f} px of smooth residual along"
                f" the rim (σ allows {EDGE_BIAS_PX:g})",
            )
        )
    if not identified:
        flags.append((State.DEGRADED, f"rim: {ring.reason()}"))
    elif info.get("far_half") and "coaxial" not in info:
        # (a far-half circle whose near half's edges are one circle on its axis below
        # it, :mod:`.rolled`, has its check: the halves' bound below)
        flags.append((State.DEGRADED, FAR_HALF))
    elif hv is None:
        flags.append((State.DEGRADED, "rim: one half of the rim unseen: the fit has no check"))
    elif hv > (
        HALVES_SUSPECT
        if lip_suspect
        else (HALVES_FULL if search == "full" or confirming else HALVES_MAX)
    ):
        # (a whole-image search's circle has no track behind it: a stricter bound;
        # a true cup seen from one pair shows up to ~4, the glazed and 75 %-full
        # white cups 4.4 and 4.1 when tracked, a paper cup or a band 3-5)
        flags.append(
            (
                State.DEGRADED,
                f"rim: the near and far halves of the rim disagree ({np.sqrt(hv):.1f}σ):"
                " not one flat circle (a rolled or see-through lip?)",
            )
        )
    elif lip_suspect and agree < SUSPECT_AGREE_PAIRS:
        flags.append(
            (
                State.DEGRADED,
                f"rim: this cup's near and far halves disagreed: {agree} of"
                f" {SUSPECT_AGREE_PAIRS} pairs in a row agree since (a rolled or see-through lip?)",
            )
        )
    if search == "full":
        # no track behind it: the next pair, tracked from this circle and passing
        # every check again, confirms it (docs/cup-rim.md, "First sight")
        flags.append((State.DEGRADED, FIRST_SIGHT))
    return flags, smooth


def partial_rim(info: dict[str, Any]) -> bool:
    """Whether the edges' ``info`` (``visible`` (2,) share per view, ``gap_deg`` (2,)
    largest angular gap per view) is a partial rim: under GOOD_VISIBLE seen in a view,
    or a gap over MAX_GAP_DEG. Its centre is then held to PARTIAL_OK_SIGMA_MM
    (PARTIAL_NEAR_SIGMA_MM near the lips) by :func:`rim_flags`.

    >>> partial_rim({"visible": (0.9, 0.55), "gap_deg": (20.0, 40.0)})
    True
    >>> partial_rim({"visible": (0.9, 0.8), "gap_deg": (20.0, 40.0)})
    False
    """
    return min(info["visible"]) < GOOD_VISIBLE or max(info["gap_deg"]) > MAX_GAP_DEG


def centre_sigma(cov6: NDArray, k: float = 1.0) -> float:
    """The centre's σ in mm: the square root of the trace of ``cov6``'s (3, 3) centre
    block (mm²), grown by the variance ratio ``k`` (≥ 0)."""
    return math.sqrt(max(float(cov6[0, 0] + cov6[1, 1] + cov6[2, 2]) * k, 0.0))


def not_one_circle(fit: RimFit) -> bool:
    """Whether the fit's edges are not one circle: their residual smooth along the rim
    (:func:`.edges.systematic_residual_px`) above the systematic edge error the
    covariance allows (``EDGE_BIAS_PX``), the test of :func:`rim_flags`' "the edges are
    not one circle" (docs/cup-rim.md, "How it works" 9)."""
    smooth = _smooth(fit)
    return smooth is not None and smooth > EDGE_BIAS_PX


def _smooth(fit: RimFit) -> float | None:
    """:func:`.edges.systematic_residual_px` above ``EDGE_BIAS_PX`` of ``fit``, the last
    fit's kept (the track, the target and the verdict ask it of the same fit)."""
    global _smooth_last
    last = _smooth_last
    if last is not None and last[0] is fit:
        return last[1]
    smooth = systematic_residual_px(fit, only_above=EDGE_BIAS_PX)
    _smooth_last = (fit, smooth)
    return smooth


_smooth_last: tuple[RimFit, float | None] | None = None
