"""The lip's radial profiles stacked over a track: which edge one seen edge is, and the
wall, from many pairs.

When a track holds one edge of the lip (the ring analysis, :mod:`.ring`, says
``single``: the other edge under 4x the noise on most radial lines of a pair, or of
the six pairs :class:`.ring.RingHistory` averages), the cup's structure still lies at
the same place in the rim's own coordinates on every pair: the tracked edge at 0, the
rim top, the lip's other edge a wall's width inside (or outside) it. The background,
the liquid's line and the inner wall's shading do not: the cup moves and tilts in front
of the background, and the liquid stays level while the cup tilts. :class:`LipStack`
keeps the ring's samples (each pair's ``info["profiles"]``: per view the (lines,
samples) levels along the radial lines about the tracked circle) of the track's last
:data:`STACK_PAIRS` one-edge pairs, averages them pair by pair and line by line
(:func:`signature`: per view the mean signed step at each radius over every usable
line, and its standard error from the lines' spread), and decides (:func:`decide`) when
the stack shows **one** more edge of the plane at the same radius in both views,
:data:`.ring.W_MIN_MM`-:data:`.ring.W_MAX_MM` inside the tracked one, standing out of
everything else in the span: the tracked edge is then the outer one and the distance
is the wall. The wall, learnt so (with the track's radius when no cup is known), lets
the cup model decide the later pairs' one edge (``lip: model``, :mod:`.model`).

Measured on the matrix's navy-dim-busy (navy mug, a third of the light, 3 DN noise,
busy background): the inner edge is +1.1-1.5 DN, ~1.2x the line-to-line noise of one
pair and ~3x over 20-30 pairs per line (under the ring's 4x and its 2.5 DN floor),
but the mean over the 42-48 lines of each view is 3-7 standard errors on one pair
and 5-8 over 10-20 pairs, the only structure inside the tracked edge, at 3.2-3.6 mm
(true 3.5); docs/rim-matrix.md "rimstack".

SYNOPSIS
    st = LipStack()
    wall = st.add(fit.radius, sigma_r, ring)      # a ``single`` ring of a tracked pair
    if wall is not None: ...                      # the tracked edge is the outer one
    st.clear()                                    # the track lost
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.targets.cup_rim.model import (
    LEARN_MAX_SPREAD_MM,
    LEARNT_GATE_MM,
    CupModel,
    learnt_radius,
)
from stereodist.targets.cup_rim.ring import RING_SPAN_MM, RING_STEP_MM, W_MAX_MM, W_MIN_MM

__all__ = [
    "STACK_MIN_PAIRS",
    "STACK_PAIRS",
    "STACK_Z",
    "LipStack",
    "StackDecision",
    "decide",
    "signature",
    "with_wall",
]

STACK_PAIRS = 20  # one-edge pairs of a track stacked (the last ones)
STACK_MIN_PAIRS = 10  # ... at least these before a decision
STACK_RADIUS_MM = 0.5  # ... of circles of the same radius (within this)
STACK_Z = 6.0  # the partner edge: this many standard errors of the mean in both views
STACK_PROMINENCE = 2.0  # ... and this many times anything else in the span
STACK_AGREE_MM = 0.4  # ... at the same radius in both views (within this)
STACK_EDGE_MM = 0.8  # the span's structure is taken this far from the partner edge
STACK_HALF = 2  # a step's levels this many samples either side (as the ring's)
STACK_WALL_SIGMA_MM = 0.2  # the stacked wall's σ in the cup model


@dataclass(frozen=True)
class StackDecision:
    """What the stack says: ``wall_mm`` (the partner edge's distance inside the tracked
    one, mm), ``z`` (its standard errors, the lesser view), ``prominence`` (its step
    over the span's largest other structure, the lesser view), ``pairs`` stacked."""

    wall_mm: float
    z: float
    prominence: float
    pairs: int


def signature(
    profiles: list[tuple[NDArray[np.float32], NDArray[np.bool_]]],
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """The stacked radial signature of one view: ``profiles`` the (prof (K, J), usable
    (K,)) of several pairs (the same lines of the same circle's plane); returns (mean
    signed step (J,) over the lines usable on every pair, DN, + brighter outwards, NaN
    at the ends; its standard error (J,); the lines used)."""
    us: NDArray[np.bool_] = np.logical_and.reduce([u for _, u in profiles])
    prof: NDArray[np.float64] = np.mean(
        np.stack([p for p, _ in profiles]), axis=0, dtype=np.float64
    )
    h = STACK_HALF
    J = prof.shape[1]
    m = np.full(J, np.nan)
    se = np.full(J, np.nan)
    n = int(us.sum())
    if n < 2:
        return m, se, n
    d = prof[us, 2 * h :] - prof[us, : -2 * h]
    m[h:-h] = d.mean(axis=0)
    se[h:-h] = d.std(axis=0, ddof=1) / np.sqrt(n)
    return m, se, n


def decide(
    views: list[tuple[NDArray[np.float64], NDArray[np.float64], int]],
    pairs: int,
    *,
    d_lo: float = RING_SPAN_MM[0],
    step: float = RING_STEP_MM,
) -> StackDecision | None:
    """The tracked edge (at 0) is the lip's outer one when both views' signatures
    (:func:`signature`) have their largest peak of the step :data:`.ring.W_MIN_MM`-
    :data:`.ring.W_MAX_MM` inside it at the same radius (:data:`STACK_AGREE_MM`), of
    the same sign, at least :data:`STACK_Z` standard errors and :data:`STACK_PROMINENCE`
    times every other peak of the span (W_MIN-W_MAX either side of the tracked edge,
    :data:`STACK_EDGE_MM` away from the partner: anything outside the tracked edge too,
    where the outer edge of a tracked inner one would be); None otherwise.

    >>> J = 91; m = np.zeros(J); se = np.full(J, 0.1)
    >>> m[45] = 10.0; m[28] = 1.2                      # the edge at 0, one 3.4 mm inside
    >>> decide([(m, se, 48), (m, se, 48)], 20).wall_mm
    3.4
    >>> m2 = m.copy(); m2[62] = 0.9                    # and one 3.4 mm outside: undecided
    >>> decide([(m2, se, 48), (m2, se, 48)], 20) is None
    True
    """
    found = []
    for m, se, _n in views:
        J = m.shape[0]
        d = d_lo + np.arange(J) * step
        a = np.abs(np.nan_to_num(m))
        # local peaks of the step (a strong edge's flank is not one)
        peak = np.zeros(J, bool)
        peak[1:-1] = (a[1:-1] >= a[:-2]) & (a[1:-1] >= a[2:]) & (a[1:-1] > 0)
        inside = peak & (d >= -W_MAX_MM) & (d <= -W_MIN_MM)
        if not inside.any():
            return None
        j = int(np.flatnonzero(inside)[np.argmax(a[inside])])
        if not (np.isfinite(se[j]) and se[j] > 0) or a[j] < STACK_Z * se[j]:
            return None
        span = peak & (np.abs(d) <= W_MAX_MM) & (np.abs(d) >= W_MIN_MM)
        span &= np.abs(d - d[j]) > STACK_EDGE_MM
        other = float(a[span].max()) if span.any() else 0.0
        prom = a[j] / max(other, 1e-9)
        if prom < STACK_PROMINENCE:
            return None
        # the peak's radius to a fraction of a sample (a parabola through three)
        off = 0.0
        if 0 < j < J - 1:
            y0, y1, y2 = a[j - 1], a[j], a[j + 1]
            den = y0 - 2 * y1 + y2
            if den < 0:
                off = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
        found.append((d[j] + off * step, float(np.sign(m[j])), a[j] / se[j], prom))
    (d0, s0, z0, p0), (d1, s1, z1, p1) = found
    if s0 != s1 or abs(d0 - d1) > STACK_AGREE_MM:
        return None
    return StackDecision(
        round(float(-0.5 * (d0 + d1)), 2), float(min(z0, z1)), float(min(p0, p1)), pairs
    )


class LipStack:
    """The ring's samples of a track's one-edge pairs, stacked (module docstring)."""

    def __init__(self, pairs: int = STACK_PAIRS, min_pairs: int = STACK_MIN_PAIRS) -> None:
        self.pairs = int(pairs)
        self.min_pairs = int(min_pairs)
        self._samples: list[tuple[float, float, Any]] = []
        self._last: Any = None
        self.decision: StackDecision | None = None

    def clear(self) -> None:
        self._samples = []
        self._last = None

    def radii(self) -> tuple[list[float], list[float]]:
        """The stacked pairs' radii and their σ (mm)."""
        return [s[0] for s in self._samples], [s[1] for s in self._samples]

    def add(self, radius_mm: float, sigma_mm: float, ring: Any) -> StackDecision | None:
        """Stack a tracked pair's ``ring`` (a :class:`.ring.RingEvidence` of kind
        ``single``, its samples in ``info["profiles"]``) about a circle of ``radius_mm``
        (σ ``sigma_mm``); the decision (:func:`decide`) once :attr:`min_pairs` of the
        same radius are stacked, else None. A ring already stacked (a held one) is not
        stacked again; a circle of another radius starts the stack anew."""
        prof = ring.info.get("profiles") if ring.kind == "single" else None
        if prof is None or ring is self._last:
            return None
        self._last = ring
        r = float(radius_mm)
        if self._samples and abs(r - float(np.median([s[0] for s in self._samples]))) > (
            STACK_RADIUS_MM
        ):
            self._samples = []
        shape = prof[0][0].shape
        self._samples = [s for s in self._samples if s[2][0][0].shape == shape]
        self._samples.append((r, float(sigma_mm), prof))
        self._samples = self._samples[-self.pairs :]
        if len(self._samples) < self.min_pairs:
            return None
        views = [signature([s[2][v] for s in self._samples]) for v in range(2)]
        self.decision = decide(views, len(self._samples))
        return self.decision


def with_wall(model: CupModel | None, stack: LipStack, dec: StackDecision) -> CupModel | None:
    """The cup model once the stack decided (``dec``): a given radius (``cup-rim:R``)
    with the stack's wall; without one, the stacked pairs' radius (their median; σ from
    their spread, as :class:`.model.CupLearner`) with it (:func:`.model.learnt_radius`); ``model`` unchanged when it
    knows a wall already or the radii spread more than a learnt cup's may."""
    if model is not None and model.wall_mm is not None:
        return model
    info = {"wall_stacked": dec.pairs, "z": round(dec.z, 1)}
    if model is not None:
        return replace(
            model, wall_mm=dec.wall_mm, wall_sigma_mm=STACK_WALL_SIGMA_MM,
            info={**model.info, **info},
        )  # fmt: skip
    med, sigma, spread = learnt_radius(*stack.radii())
    if spread > LEARN_MAX_SPREAD_MM:
        return model
    return CupModel(
        med,
        sigma,
        wall_mm=dec.wall_mm,
        wall_sigma_mm=STACK_WALL_SIGMA_MM,
        source="learnt",
        gate_floor_mm=LEARNT_GATE_MM,
        info={"pairs": dec.pairs, "spread_mm": round(spread, 4), **info},
    )
