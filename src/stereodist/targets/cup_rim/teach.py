"""Teaching a cup: its outer rim radius, its wall and its look from a few seconds of
pairs (``stereodist teach cup``), written as a cup file for ``cup-rim:CUP.json``.

The cup is held (or stands) in view of both cameras, its top visible. Every pair is
measured by the cup-rim target without a cup model; a pair counts when the lip's two
edges are seen (:mod:`.ring`: the outer edge is then known for what it is) and the
reading is not flagged. The radius is the median of those pairs' radii; its σ
combines their spread (of the median of n: 1.25 σ/√n) and the fits' own σ (their
median: a systematic part that does not average out), floored at 0.05 mm. The wall
is the median lip width. Refused (:class:`CupTeachRefused`, one line) with fewer than
``min_pairs`` such pairs or a spread above :data:`MAX_SPREAD_MM` (two cups, or a
wrong edge on some pairs).

SYNOPSIS
    model = teach_cup(pairs, SparseStereo(rig))          # pairs: [(left, right), ...]
    write_cup_model(model, "cup.json")
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import TargetError
from stereodist.targets.cup_rim.model import (
    LEARNT_GATE_MM,
    PLAUSIBLE_RADIUS_MM,
    CupModel,
    median_spread,
    wall_estimate,
)
from stereodist.targets.cup_rim.target import CupRimTarget

__all__ = ["MAX_SPREAD_MM", "MIN_PAIRS", "CupTeachRefused", "teach_cup"]

MIN_PAIRS = 10
MAX_SPREAD_MM = 0.4


class CupTeachRefused(TargetError):
    """The cup's lip was not seen well enough, or not consistently, to teach it."""


def teach_cup(
    pairs: Iterable[tuple[NDArray[np.uint8], NDArray[np.uint8]]],
    stereo: Any,
    *,
    min_pairs: int = MIN_PAIRS,
    plausible_mm: tuple[float, float] = PLAUSIBLE_RADIUS_MM,
) -> CupModel:
    """The taught cup of ``pairs`` (raw left, right images) on ``stereo``
    (:class:`~stereodist.geometry.sparse_stereo.SparseStereo`) (module docstring). Raises
    :class:`CupTeachRefused`."""
    target = CupRimTarget()
    radii, sigmas, walls, dns = [], [], [], []
    seen = 0
    whys: dict[str, int] = {}
    for left, right in pairs:
        seen += 1
        target.forget_cup()  # each pair on its own: no model steers it
        [obs] = target.locate(left, right, stereo)
        if obs.circle is None or obs.flags or obs.extra.get("lip") != "ring":
            why = obs.flags[0][1] if obs.flags else "the lip's two edges not seen"
            whys[why] = whys.get(why, 0) + 1
            continue
        radii.append(float(obs.circle.radius))
        sigmas.append(float(np.sqrt(max(obs.circle.cov[6, 6], 0.0))))
        if obs.extra.get("wall_mm") is not None:
            walls.append(float(obs.extra["wall_mm"]))
        dns.append(target.last_rim_dn)
    n = len(radii)
    if n < min_pairs:
        worst = max(whys, key=lambda k: whys[k]) if whys else ""
        extra = f" (most often: {worst}, {whys[worst]} pairs)" if worst else ""
        raise CupTeachRefused(
            f"the cup's lip (both its edges) was measured on {n} of {seen} pairs, need"
            f" {min_pairs}: hold the cup so that both cameras see its whole top{extra}"
        )
    med, spread = median_spread(radii)
    if spread > MAX_SPREAD_MM:
        raise CupTeachRefused(
            f"the rim's radius varied by {spread:.2f} mm (robust σ) over {n} pairs (limit"
            f" {MAX_SPREAD_MM:g}): two cups, or an edge mistaken on some pairs; teach again"
        )
    lo, hi = plausible_mm
    if not lo <= med <= hi:
        raise CupTeachRefused(
            f"the circle seen has a {med:.1f} mm radius: not a cup ({lo:g}-{hi:g} mm)"
        )
    sigma = max(float(np.hypot(1.25 * spread / np.sqrt(n), np.median(sigmas))), 0.05)
    wall, wall_sigma = wall_estimate(walls)
    dn = [d for d in dns if d is not None and np.all(np.isfinite(d))]
    return CupModel(
        med,
        sigma,
        wall_mm=wall,
        wall_sigma_mm=wall_sigma,
        rim_dn=None if not dn else _pair(np.median(np.array(dn), axis=0)),
        source="file",
        gate_floor_mm=LEARNT_GATE_MM,
        info={"pairs_used": n, "pairs_seen": seen, "spread_mm": round(spread, 4)},
    )


def _pair(v: np.ndarray) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))
