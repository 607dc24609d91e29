"""The ring analysis over a track's pairs, for a lip whose outer edge is fainter than
one pair's steps (docs/cup-rim.md "How it works" 2): :class:`LipHistory`, the
:class:`.ring.RingHistory` the cup-rim target keeps.

A grey cup as dim as the wall behind it (the matrix's ``grey``: rim BGR 94/97/99 on the
90 DN wall) shows its lip's inner edge against the coffee clearly (~11 DN) and its outer
edge at ~2 DN: on one pair the ring analysis sees that step on 8-19 % of its lines (the
noise of the level differences 0.8-1.1 DN), under the 20 % a partner edge needs; over
six pairs the noise halves (0.45-0.5 DN) but the steps' floor (:data:`.ring.MIN_STEP_DN`,
4 DN) stays, and the averaged step of 2.1-2.5 DN is under it on every line (support
0-2 %). So the track held the inner edge as one edge of the lip (DEGRADED, ~2.8 mm off)
for 15 pairs. Two changes over :class:`.ring.RingHistory`:

* the averaged samples are analysed again with a floor of :data:`WEAK_OUTER_DN` when
  they do not show the lip at the usual one, and that is kept only when it shows the lip
  with the hypothesis on its **inner** edge and the outer edge outside it (the partner
  sought outward: a weak edge inside a clear one is never taken for its inner edge);
* the samples of other radii are kept (a track that moved to the outer circle for a
  pair and back to the inner edge finds its inner edge's earlier pairs still there; the
  base class kept only the last radius').

SYNOPSIS
    hist = LipHistory(6, 0.5)
    hist.next_pair()
    ring = hist.evidence(left, right, rr, fit, ring_evidence(...), wall_hint)
"""

from __future__ import annotations

from typing import Any

from stereodist.targets.cup_rim.edges import RimRig
from stereodist.targets.cup_rim.params import SETTLE_MM
from stereodist.targets.cup_rim.ring import RingEvidence, RingHistory, ring_evidence

__all__ = ["WEAK_OUTER_DN", "LipHistory"]

WEAK_OUTER_DN = 2.5
"""The steps' floor of the averaged samples' second analysis (:class:`LipHistory`): 5x
the averaged level differences' noise on the grey cup (0.45-0.5 DN), under its outer
edge's 2.1-2.5 DN mean step at the line's peak."""


class LipHistory(RingHistory):
    """:class:`.ring.RingHistory` with a weak outer edge sought in the averaged samples
    and the samples of other radii kept (module docstring)."""

    def __init__(self, pairs: int, radius_mm: float, weak_dn: float = WEAK_OUTER_DN) -> None:
        super().__init__(pairs, radius_mm)
        self.weak_dn = float(weak_dn)

    def evidence(
        self, left, right, rr: RimRig, fit: Any, ring: RingEvidence, wall_hint: float | None
    ) -> RingEvidence:
        """As :meth:`.ring.RingHistory.evidence`; the averaged samples analysed again with
        the floor ``weak_dn`` when they show no lip, kept if the fit is the lip's inner
        edge (within SETTLE_MM) and the outer edge lies outside it."""
        n, r = self._n, float(fit.radius)
        recent = [h for h in self._hist if n - h[0] < self.pairs]
        hist = [h for h in recent if abs(h[1] - r) <= self.radius_mm][-(self.pairs - 1) :]
        out = ring
        if ring.kind in ("single", "none") and len(hist) >= self.pairs - 1:
            earlier = [h[2] for h in hist]
            c, nn, rad = fit.centre, fit.normal, fit.radius
            avg = ring_evidence(left, right, rr, c, nn, rad, wall_hint=wall_hint, earlier=earlier)
            if avg.kind != "ring":
                low = ring_evidence(
                    left, right, rr, c, nn, rad,
                    wall_hint=wall_hint, earlier=earlier, min_step_dn=self.weak_dn,
                )  # fmt: skip
                if (
                    low.kind == "ring"
                    and (low.outer_mm or 0.0) > SETTLE_MM
                    and abs(low.inner_mm or 0.0) <= SETTLE_MM
                ):
                    avg = low
            if avg.kind == "ring":
                out = RingEvidence(
                    **{**avg.__dict__, "info": {**avg.info, "averaged": len(hist) + 1}}
                )
        if not hist or hist[-1][0] != n:
            hist.append((n, r, ring.info["profiles"]))
        others = [h for h in recent if abs(h[1] - r) > self.radius_mm]
        self._hist = sorted(others + hist[-(self.pairs - 1) :], key=lambda h: h[0])
        return out
