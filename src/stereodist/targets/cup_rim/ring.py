"""The lip as it is: which concentric edge of a cup's top is the outer one.

A cup's top seen from above is a ring: outside, the cup's outer wall (where it faces
the camera: the *front* arc) or the background (the *back* arc, where the wall is
hidden); the rim's top, an annulus ``w`` wide (the wall's thickness, 1-8 mm) in the
rim's plane; inside, the inner wall (back arc) or the liquid and the far wall (front
arc). The lip touches the **outer** edge. Its outer and inner edges are the only two
circles of that plane concentric with the rim; every other circle a cup shows (a band
printed on the wall, the liquid's line on the inner wall, the base, a ring in the
background, the face's contours) lies off that plane.

:func:`ring_evidence` tests a hypothesised circle (a fit to *some* edge) that way: it
samples both raw views along :data:`RING_LINES` radial lines of the hypothesis' plane
(:mod:`.ring_kernels`), finds the steps along each, and keeps the radii where both
views show a step on many lines at the *same* radius (an edge of the plane,
concentric: on a 3D circle of the plane, the two views agree; off the plane they do
not, and a non-concentric curve is at a different radius on each line). Two such edges
``W_MIN_MM``-``W_MAX_MM`` apart are the lip: the outer one is the rim, whichever edge
the hypothesis was fitted to and whatever the contrast of either; one edge alone
cannot say whether it is the outer or the inner one (unless a chroma plane shows the
other, :func:`ring_in_chroma`, or the cup's radius *and wall* are known, :mod:`.model`:
a radius alone is also the inner radius of a larger cup); more than two make the lip
ambiguous.

Polarity is measured per arc (it may differ around the rim: a white rim is darker than
a white wall's shaded front and brighter than a dark background behind), as is the
rim top's level in each view, and the share of the back arc (where the outer edge is
the cup's silhouette) where the outer edge is seen.

SYNOPSIS
    ev = ring_evidence(left, right, rim_rig(stereo), fit.centre, fit.normal, fit.radius)
    ev.kind, ev.outer_mm, ev.wall_mm       # ('ring', 3.5, 3.5): the fit was the inner edge
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import warm
from stereodist.targets.cup_rim.edges import RimRig, remap_roi
from stereodist.targets.cup_rim.edges_kernels import POLARITY_BINS
from stereodist.targets.cup_rim.ring_kernels import (
    bins_sign_k,
    edge_levels_k,
    outer_steps_k,
    radial_maps_k,
    ring_steps_k,
    rival_steps_k,
    steps_near_k,
)
from stereodist.ycbcr import chroma_full

__all__ = [
    "MIN_STEP_LOW_DN",
    "RING_LINES",
    "RING_SPAN_MM",
    "RING_STEP_MM",
    "SUPPORT_MIN",
    "W_MAX_MM",
    "W_MIN_MM",
    "RingEdge",
    "RingEvidence",
    "RingHistory",
    "ring_across",
    "ring_evidence",
    "ring_in_chroma",
    "warm_ring_kernels",
]

RING_LINES = 48  # radial lines around the hypothesis
RING_SPAN_MM = (-9.0, 9.0)  # their span about its radius (the other edge may be either side)
RING_STEP_MM = 0.2  # samples along a line
STEP_HALF = 2  # a step's levels are taken this many samples either side (±0.4 mm)
MIN_STEP_DN = 4.0  # smallest level difference of a step line by line at an edge found
MIN_STEP_LOW_DN = 2.5  # ... of the steps sought around the circle (an edge of the plane) ...
STEP_K_NOISE = 4.0  # ... and in units of the differences' noise (binds above 0.63 DN)
PRESENT_K_NOISE = 3.0  # a line shows the outer edge: a step there of this many noise σ
RIVAL_WINDOW_PX = 4.0  # ... and no other step outside it within this (the locator's window)
RIVAL_GAP = 3  # samples (0.6 mm) from the edge where a rival step may start
RIVAL_SHARE = 0.3  # a rival: at least this share of the edge's step
LEVEL_NEAR_MM, LEVEL_FAR_MM = 0.6, 1.0  # an edge's two levels are taken this far either side
RIDGE_SHARE = 0.3  # ... and differ by this share of its step at least (else a line, a ridge)
OUTER_REACH = 0.4  # line by line, the outer edge is sought this share of the lip's width away
S_REF_PX_PER_MM = 1.5  # lines at least this fine have full weight
SUPPORT_MIN = 0.35  # a concentric edge of the plane: steps there on this share of lines
SUPPORT_PARTNER = 0.2  # ... the lip's outer edge outside a clear one: this share
PARTNER_PROMINENCE = 4.0  # ... and this many times the support around it
RIVAL_OUT_MM = 2.5  # such a weak edge this close outside the outer one: the lip is ambiguous
W_MIN_MM = 1.2  # the lip's width (the wall's thickness, a paper cup's rolled lip) ...
W_MAX_MM = 8.0  # ... between these
PEAK_SEP_MM = 0.8  # two edges closer than this are one


@dataclass(frozen=True)
class RingEdge:
    """One edge of the plane concentric with the hypothesis: ``d_mm`` its radius minus
    the hypothesis', ``support`` (the smaller of both views' share of lines with a step
    there), ``energy`` (the mean |step|, DN), ``polarity`` (+1 brighter outwards, -1
    darker, 0 mixed)."""

    d_mm: float
    support: float
    energy: float
    polarity: int


@dataclass(frozen=True)
class RingEvidence:
    """What the ring analysis found about a hypothesised circle (module docstring).

    kind: ``"ring"`` (the lip's two edges), ``"single"`` (one edge of the plane),
    ``"many"`` (more than two within the lip's widths: ambiguous), ``"none"`` (no
    concentric edge of the plane: the hypothesis is not a cup's top).
    outer_mm: the outer edge's radius minus the hypothesis' (None unless ``ring``);
    inner_mm: the inner edge's; wall_mm: their distance; here_mm: the edge nearest
    the hypothesis (``single``: the one edge). edges: every concentric edge found.
    rim_dn: (2,) the rim top's level per view (between the two edges; NaN unless
    ``ring``); polarity: per view (POLARITY_BINS,) int8 of the outer edge (or the
    single edge) per arc, for the tracking's profiles; back_seen: per view the share
    of the back arc's lines where that edge is seen (the cup's silhouette); lines:
    usable lines per view.
    """

    kind: str
    outer_mm: float | None
    inner_mm: float | None
    wall_mm: float | None
    here_mm: float | None
    edges: tuple[RingEdge, ...]
    rim_dn: NDArray[np.float64]
    polarity: tuple[NDArray[np.int8], NDArray[np.int8]] | None
    back_seen: tuple[float, float]
    present: tuple[NDArray[np.bool_], NDArray[np.bool_]] | None
    outer_at: tuple[NDArray[np.float64], NDArray[np.float64]] | None
    inner_polarity: tuple[NDArray[np.int8], NDArray[np.int8]] | None
    lines: tuple[int, int]
    info: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def line_of(theta: NDArray[np.float64], lines: int = RING_LINES) -> NDArray[np.intp]:
        """The radial line nearest each angle ``theta`` (the fit's and the profiles'
        angles: the same plane basis)."""
        return np.rint(np.mod(theta, 2 * np.pi) / (2 * np.pi) * lines).astype(np.intp) % lines

    def reason(self) -> str:
        """Why this is not a confirmed lip (for a ``rim:`` flag), or ''."""
        if self.kind == "ring":
            return ""
        if self.kind == "single":
            return "one edge of the lip seen: inner or outer edge undecidable"
        if self.kind == "many":
            ds = ", ".join(f"{e.d_mm:+.1f}" for e in self.edges)
            return f"the lip is ambiguous: {len(self.edges)} concentric edges ({ds} mm)"
        return "no edge of the lip's plane around the circle"


def warm_ring_kernels() -> None:
    """Compile (or load) the kernels of the ring analysis that a warm-up pair may not
    reach (a step's levels, the per-arc signs)."""
    warm(edge_levels_k, np.zeros((2, 12), np.float32), np.ones(2, bool), 6, 3, 5)
    warm(bins_sign_k, np.zeros(4, np.intp), np.zeros(4), POLARITY_BINS)


def _bins_sign(bins: NDArray[np.intp], sgn: NDArray[np.float64]) -> NDArray[np.int8]:
    """(POLARITY_BINS,) the clear sign (+1 / -1; 0 mixed or none) of the steps ``sgn``
    (lines,) per arc (``bins``: each line's arc)."""
    return bins_sign_k(bins, sgn, POLARITY_BINS)


def _floor(s: NDArray[np.float64], j: int, sep: int) -> float:
    """The support's level around ``j`` (the median 2-4 separations either side,
    floored at 0.02): a weak peak must stand out of it."""
    lo = s[max(j - 4 * sep, 0) : max(j - 2 * sep, 0)]
    hi = s[j + 2 * sep : j + 4 * sep]
    both = np.concatenate([lo, hi])
    return max(float(np.median(both)) if both.size else 0.0, 0.02)


def _peaks(s: NDArray[np.float64], sep: int, floor: float) -> list[int]:
    """Indices of local maxima of ``s`` >= ``floor``, the largest first, none within
    ``sep`` of a larger one."""
    order = np.argsort(-s)
    taken: list[int] = []
    for j in order:
        if s[j] < floor:
            break
        if all(abs(int(j) - t) > sep for t in taken):
            taken.append(int(j))
    return taken


def ring_evidence(
    left: NDArray[np.uint8],
    right: NDArray[np.uint8],
    rr: RimRig,
    centre: NDArray[np.float64],
    normal: NDArray[np.float64],
    radius: float,
    *,
    lines: int = RING_LINES,
    wall_hint: float | None = None,
    earlier: list | None = None,
    min_step_dn: float = MIN_STEP_DN,
) -> RingEvidence:
    """The ring analysis of the circle (centre (3,), normal (3,), radius) of ``L'``
    (module docstring) on raw images ``left``, ``right`` (grey or BGR); ``wall_hint``:
    the lip's width (mm) when known from before (the cup model), used line by line
    when this pair shows one edge only; ``earlier``: the samples of earlier pairs of
    the same track, each ``info["profiles"]`` of their evidence (per view ``(prof
    (K, J) float32, usable (K,))``, the same lines of the same circle's plane, as the
    track carried it), averaged with this pair's (a weak edge in a noisy, dim image:
    the noise falls as √N, the lip does not move in its own plane); ``min_step_dn``: the
    smallest step (MIN_STEP_DN unless a caller of averaged samples asks less)."""
    d_lo, d_hi = RING_SPAN_MM
    n_rho = round((d_hi - d_lo) / RING_STEP_MM) + 1
    step = (d_hi - d_lo) / (n_rho - 1)
    h, w = left.shape[:2]
    c = np.ascontiguousarray(centre, np.float64)
    nn = np.asarray(normal, np.float64)
    nn = np.ascontiguousarray(nn / np.linalg.norm(nn))
    maps, scale, inside, front, theta = radial_maps_k(
        c, nn, float(radius), d_lo, d_hi, lines, n_rho, rr.cams, w, h
    )
    profs, res = [], []
    own = []
    for v, img in enumerate((left, right)):
        prof = remap_roi(img, maps[v, 0], maps[v, 1])
        usable = inside[v] & (scale[v] > 0.3)
        own.append((prof, usable))
        if earlier:
            stack = [prof] + [e[v][0] for e in earlier if e[v][0].shape == prof.shape]
            for e in earlier:
                if e[v][0].shape == prof.shape:
                    usable = usable & e[v][1]
            prof = np.mean(np.stack(stack), axis=0).astype(np.float32)
        profs.append((prof, usable))
        res.append(
            ring_steps_k(
                prof,
                usable,
                scale[v],
                step,
                STEP_HALF,
                min(MIN_STEP_LOW_DN, min_step_dn),
                STEP_K_NOISE,
                S_REF_PX_PER_MM,
            )
        )
    sup = np.minimum(res[0][0], res[1][0])
    n_lines = (int(profs[0][1].sum()), int(profs[1][1].sum()))
    sep = round(PEAK_SEP_MM / step)
    js = _peaks(sup, sep, SUPPORT_MIN) if min(n_lines) >= lines // 4 else []
    if len(js) == 1:
        # one clear edge: its partner outside it may be weak (a grey or red rim against
        # a wall of its grey: the lip's outer edge): a lesser peak 1.2-8 mm further out.
        # (Not inside: a weak circle there, the liquid's line or a shading, would make
        # the clear inner edge look like an outer one)
        w_lo, w_hi = round(W_MIN_MM / step), round(W_MAX_MM / step)
        j1 = js[0]
        cands = [
            j
            for j in _peaks(sup, sep, SUPPORT_PARTNER)
            if w_lo <= j - j1 <= w_hi and sup[j] >= PARTNER_PROMINENCE * _floor(sup, j, sep)
        ]
        if cands:
            js.append(max(cands, key=lambda j: sup[j]))
    edges = []
    near_lo, near_hi = round(LEVEL_NEAR_MM / step), round(LEVEL_FAR_MM / step)
    kept = []
    for j in sorted(js):
        sg = res[0][2][j] + res[1][2][j]
        en = 0.5 * (res[0][1][j] + res[1][1][j])
        pol = int(np.sign(sg)) if abs(sg) >= 0.3 * en * sup[j] else 0
        # an edge separates two levels; a highlight line or a thin print line has the
        # same level on both sides (a ridge): the levels 0.6-1.0 mm either side
        levels = [
            lv
            for prof, usable in profs
            if (lv := edge_levels_k(prof, usable, j, near_lo, near_hi)) >= 0.0
        ]
        if levels and max(levels) < RIDGE_SHARE * en:
            continue
        kept.append(j)
        edges.append(RingEdge(d_lo + j * step, float(sup[j]), float(en), pol))
    js = kept
    j_of = {e.d_mm: j for e, j in zip(edges, sorted(js), strict=True)}
    here = min(edges, key=lambda e: abs(e.d_mm)) if edges else None
    kind, outer, inner = "none", None, None
    # the outer edge: the outermost edge of the plane with another one 1.2-8 mm inside
    # it (the lip's inner edge; a glaze's highlight line or a bull-nose' shading may
    # add one between them: the lip then spans to the innermost); an edge just outside
    # it (closer than the lip's width), as well seen, makes the outer edge ambiguous
    with_partner = [e for e in edges if any(W_MIN_MM <= e.d_mm - f.d_mm <= W_MAX_MM for f in edges)]
    if with_partner:
        outer = max(with_partner, key=lambda e: e.d_mm)
        inner = min(
            (f for f in edges if W_MIN_MM <= outer.d_mm - f.d_mm <= W_MAX_MM),
            key=lambda e: e.d_mm,
        )
        rival = [
            e
            for e in edges
            if 0 < e.d_mm - outer.d_mm <= W_MAX_MM and e.support >= 0.6 * outer.support
        ]
        # a weaker edge of the plane just outside the outer one (a highlight's flank or
        # a print line taken for the outer edge, the real one weak beyond it): ambiguous
        jo = round((outer.d_mm - d_lo) / step)
        for j in _peaks(sup, sep, SUPPORT_PARTNER):
            if sep < j - jo <= round(RIVAL_OUT_MM / step) and sup[j] >= PARTNER_PROMINENCE * _floor(
                sup, j, sep
            ):
                rival.append(RingEdge(d_lo + j * step, float(sup[j]), 0.0, 0))
        kind = "many" if rival else "ring"
        if rival:
            outer = inner = None
    elif len(edges) == 1:
        kind = "single"
    elif len(edges) > 1:
        kind = "many"
    rim_dn = np.full(2, np.nan)
    pol_bins = None
    back = (0.0, 0.0)
    present = None
    outer_at = None
    inner_pol = None
    ref = outer if outer is not None else (here if kind == "single" else None)
    if ref is not None:
        j0 = j_of[ref.d_mm]
        pol_bins_v, backs, presents, outer_ats, inner_pol_v = [], [], [], [], []
        wall = None if outer is None or inner is None else outer.d_mm - inner.d_mm
        bins = (np.floor(theta / (2 * np.pi) * POLARITY_BINS).astype(np.intp)) % POLARITY_BINS
        for v in range(2):
            prof, usable = profs[v]
            sgn, _at = steps_near_k(prof, usable, STEP_HALF, j0, 2, min_step_dn)
            thr = max(min_step_dn, PRESENT_K_NOISE * res[v][4])
            near, _ = steps_near_k(prof, usable, STEP_HALF, j0, 1, thr)
            # the outer edge line by line: the first step outward from the rim top,
            # within 0.4 of the lip's width of the edge found around the circle
            w_ = wall if wall is not None else (wall_hint or W_MIN_MM)
            reach = round(OUTER_REACH * w_ / step)
            at = outer_steps_k(prof, usable, STEP_HALF, j0 - reach, j0 + reach, thr, ref.polarity)
            outer_ats.append(d_lo + at * step)
            # a print, a band or a rolled lip's underside just outside the outer edge,
            # within the edge locator's window (~3.5 px), biases it on that line
            win = np.ceil(RIVAL_WINDOW_PX / np.maximum(scale[v], 0.3) / step).astype(np.int64)
            rival = rival_steps_k(prof, usable, STEP_HALF, j0, RIVAL_GAP, win, thr, np.abs(near))
            presents.append((near != 0) & ~rival)
            pol_bins_v.append(_bins_sign(bins, sgn))
            if inner is not None:
                si, _ = steps_near_k(prof, usable, STEP_HALF, j_of[inner.d_mm], 2, min_step_dn)
                inner_pol_v.append(_bins_sign(bins, si))
            bk = usable & ~front[v]
            backs.append(float(np.mean(sgn[bk] != 0)) if bk.any() else 0.0)
            if inner is not None:
                ji, jo = j_of[inner.d_mm], j0
                mid = prof[usable, ji + sep : max(jo - sep, ji + sep + 1)]
                if mid.size:
                    rim_dn[v] = float(np.median(mid))
        pol_bins = (pol_bins_v[0], pol_bins_v[1])
        back = (backs[0], backs[1])
        present = (presents[0], presents[1])
        outer_at = (outer_ats[0], outer_ats[1])
        if inner_pol_v:
            inner_pol = (inner_pol_v[0], inner_pol_v[1])
    return RingEvidence(
        kind=kind,
        outer_mm=None if outer is None else outer.d_mm,
        inner_mm=None if inner is None else inner.d_mm,
        wall_mm=None if outer is None or inner is None else outer.d_mm - inner.d_mm,
        here_mm=None if here is None else here.d_mm,
        edges=tuple(edges),
        rim_dn=rim_dn,
        polarity=pol_bins,
        back_seen=back,
        present=present,
        outer_at=outer_at,
        inner_polarity=inner_pol,
        lines=n_lines,
        info={
            "support": sup,
            "step_mm": step,
            "d_lo": d_lo,
            "noise": (res[0][4], res[1][4]),
            "profiles": (own[0], own[1]),
        },
    )


CHROMA_PLANES = ((1, "Cb"), (2, "Cr"))  # the planes of chroma_full's (Y, Cb, Cr) tried


def ring_across(ring: RingEvidence, others: list[tuple[str, RingEvidence]]) -> RingEvidence:
    """``ring`` (one edge of the plane seen in the channel measured, ``single``) with
    the lip's other edge from other channels of the same pair (``others``: (name,
    evidence) of the same circle, the same radial lines: a chroma plane, where a cup's
    rim top and its inside differ in colour but not in luma): the edge seen is the
    outer one when another channel shows a clear edge of the plane (support >=
    :data:`SUPPORT_MIN`) :data:`W_MIN_MM`-:data:`W_MAX_MM` inside it and none shows an
    edge :data:`W_MIN_MM` or more outside it (it could then be the inner edge). The
    same evidence as a ring in one channel: two concentric edges of the plane, each
    seen in both views on a third of the lines or more, the outer one outermost.
    Returns ``ring`` unchanged when that is not so; else a ``ring`` evidence, the
    partner's channel in ``info["across"]`` (its rim-top level unknown: NaN)."""
    if ring.kind != "single" or ring.here_mm is None:
        return ring
    here = float(ring.here_mm)
    partners = []
    for name, ev in others:
        for e in ev.edges:
            dd = e.d_mm - here
            if dd >= W_MIN_MM:
                return ring  # an edge outside: the one seen may be the inner edge
            if W_MIN_MM <= -dd <= W_MAX_MM and e.support >= SUPPORT_MIN:
                partners.append((name, e))
    if not partners:
        return ring
    name, inner = max(partners, key=lambda p: p[1].support)
    return RingEvidence(
        **{
            **ring.__dict__,
            "kind": "ring",
            "outer_mm": here,
            "inner_mm": inner.d_mm,
            "wall_mm": here - inner.d_mm,
            "edges": tuple(sorted((*ring.edges, inner), key=lambda e: e.d_mm)),
            "info": {**ring.info, "across": name},
        }
    )


def ring_in_chroma(
    ring: RingEvidence,
    frames: tuple[Any, Any],
    rr: RimRig,
    centre: NDArray[np.float64],
    normal: NDArray[np.float64],
    radius: float,
) -> RingEvidence:
    """:func:`ring_across` with the chroma planes (Cb, Cr) of the raw ``frames`` (left,
    right; :func:`stereodist.ycbcr.chroma_full`: a grey frame's chroma decoded from its
    packet) when ``ring`` is ``single``; ``ring`` unchanged when it is not or the frames
    have no colour. The edge fitted and measured stays the channel's own: the chroma
    planes (half resolution, blurred over ~2 px) only say that the lip's inner edge is
    there, inside it (random-5 of the matrix: a brown cup whose rim top has the luma of
    its teal inside, the inner edge 0.5-1 DN in luma, 5-8 DN in Cr at 1.2-1.5 DN of
    noise)."""
    if ring.kind != "single" or ring.here_mm is None:
        return ring
    yl, yr = chroma_full(frames[0]), chroma_full(frames[1])
    if yl is None or yr is None:
        return ring
    others = []
    for i, name in CHROMA_PLANES:
        ev = ring_evidence(yl[i], yr[i], rr, centre, normal, radius)  # type: ignore[arg-type]
        others.append((name, ev))
    return ring_across(ring, others)


class RingHistory:
    """The ring analysis over several pairs of one track (docs/cup-rim.md, "How it
    works" 2): the samples of the track's last ``pairs - 1`` pairs, averaged with a
    pair's own when that pair alone shows one edge of the lip or none (a dim, noisy
    image: the lip's other edge a few DN high, the noise 2 DN; over 6 pairs the noise
    halves and the inner edge of a white cup at a quarter of the light is seen on
    38-85 % of the lines, on 14-34 % alone). Only samples of consecutive pairs around
    a circle of the same radius (within ``radius_mm``) are averaged: the same radial
    lines of the same tracked circle's plane, on which the lip does not move.

    SYNOPSIS
        hist = RingHistory(6, 0.5)
        hist.next_pair()                       # once per pair located
        ring = hist.evidence(left, right, rr, fit, ring_evidence(...), wall_hint)
        hist.clear()                           # the track lost
    """

    def __init__(self, pairs: int, radius_mm: float) -> None:
        self.pairs = int(pairs)
        self.radius_mm = float(radius_mm)
        self._n = 0
        self._hist: list[tuple[int, float, Any]] = []

    def next_pair(self) -> None:
        self._n += 1

    def clear(self) -> None:
        self._hist = []

    def evidence(
        self, left, right, rr: RimRig, fit: Any, ring: RingEvidence, wall_hint: float | None
    ) -> RingEvidence:
        """``ring`` (this pair's analysis of ``fit``, a RimFit), or when it is
        ``single`` or ``none`` and the last ``pairs - 1`` pairs of this track were
        analysed at this radius, the analysis with their samples averaged in if it
        shows the lip (``ring``; ``info["averaged"]``: the pairs). Stores this pair's
        samples."""
        n, r = self._n, float(fit.radius)
        hist = [h for h in self._hist if n - h[0] < self.pairs and abs(h[1] - r) <= self.radius_mm]
        out = ring
        if ring.kind in ("single", "none") and len(hist) >= self.pairs - 1:
            avg = ring_evidence(
                left, right, rr, fit.centre, fit.normal, fit.radius,
                wall_hint=wall_hint, earlier=[h[2] for h in hist],
            )  # fmt: skip
            if avg.kind == "ring":
                out = RingEvidence(
                    **{**avg.__dict__, "info": {**avg.info, "averaged": len(hist) + 1}}
                )
        if not hist or hist[-1][0] != n:
            hist.append((n, r, ring.info["profiles"]))
        self._hist = hist[-(self.pairs - 1) :]
        return out
