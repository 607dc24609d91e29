"""The cup rim's tracking (docs/cup-rim.md "How it works" 5), the part of
:class:`.target.CupRimTarget` that follows a found rim from pair to pair: the last
circle moved by its velocity, profiles across its projection, the fit, the lip's
structure every few pairs (the cup model naming the edge in between), the lip's inner
edge when the outer one is too faint, and the halves' check. A mixin: the search, the
lip's structure (``_settle``), the fits and the observation are the target's.

:class:`Candidate` is a fitted circle with what is known of it (which edge it is).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.rim import RimFit, StackedViews, data_radius
from stereodist.geometry.rim_kernels import halves_k, residuals_jac_k
from stereodist.targets.cup_rim.edges import predicted_curves, rim_info
from stereodist.targets.cup_rim.edges_kernels import shift_k
from stereodist.targets.cup_rim.flicker import holds, polished
from stereodist.targets.cup_rim.learnt import LearntRadius
from stereodist.targets.cup_rim.model import CupModel
from stereodist.targets.cup_rim.narrow import narrow_mask
from stereodist.targets.cup_rim.params import (
    FAR_HALF_RADIUS_MM,
    GOOD_VISIBLE,
    HALF_MIN_POINTS,
    HALVES_MAX,
    HALVES_SUSPECT,
    MAX_RESIDUAL_PX,
    MIN_VISIBLE,
    MODEL_ID_SHARE,
    REFINE_SHIFT_PX,
    RING_EVERY,
    TRACK_BAND_MIN_PX,
    TRACK_BAND_PX,
    WHOLE_FROM_FAR_VISIBLE,
)
from stereodist.targets.cup_rim.ring import RingEvidence
from stereodist.targets.cup_rim.rolled import COAXIAL_EDGE_PX, coaxial_ok, near_check
from stereodist.targets.cup_rim.verdict import not_one_circle

__all__ = ["Candidate", "Tracking", "near_half"]


@dataclass
class Candidate:
    """A fitted circle with what is known of it: ``identity`` ``ring`` (the lip's two
    edges seen, this the outer), ``model`` (one edge, the cup model's outer radius),
    ``single`` / ``many`` / ``none`` (:class:`.ring.RingEvidence` kinds: not
    identified)."""

    fit: RimFit
    info: dict[str, Any]
    ring: RingEvidence
    identity: str
    prior: tuple[float, float] | None = None

    @property
    def identified(self) -> bool:
        return self.identity in ("ring", "model")

    @property
    def sigma_r(self) -> float:
        return float(np.sqrt(max(self.fit.cov6[5, 5], 0.0)))

    @property
    def data_radius(self) -> tuple[float, float]:
        """(radius, σ) the edges alone say: the fit without its radius prior (for a
        Gaussian the prior adds its precision to the radius' marginal one, so the
        data's estimate is recovered exactly to first order). A check of the radius
        against the cup must use these: a strong prior pulls the fitted radius toward
        R, the edges do not."""
        return data_radius(self.fit, self.prior)


class Tracking(LearntRadius):
    """The tracking of :class:`.target.CupRimTarget` (a mixin: it uses the target's
    ``_edges``, ``_fit``, ``_refine``, ``_settle``, ``_polish``, ``_outer_via_inner``,
    ``_flat_sides``, ``_wall_known`` and ``_prior`` and its track state; a given cup's
    learnt radius: :class:`.learnt.LearntRadius`)."""

    # (the target's, typed here for the checker)
    model: CupModel | None
    _last: tuple[NDArray, NDArray, float] | None
    _prev: NDArray | None
    _polarity: tuple[NDArray[np.int8], NDArray[np.int8]] | None
    _n_prof: int | None
    _shift: float
    _fitting_inner: bool
    _lip_suspect: bool
    _since_ring: int
    _last_ring: RingEvidence | None
    _last_identified: bool
    _via_inner: bool
    _from_inner: bool
    _edges: Callable[..., Any]
    _fit: Callable[..., Any]
    _refine: Callable[..., Any]
    _settle: Callable[..., Any]
    _polish: Callable[..., Any]
    _outer_via_inner: Callable[..., Any]
    _flat_sides: Callable[..., Any]
    _wall_known: Callable[[], float | None]
    _prior: Callable[[], tuple[float, float] | None]
    _outer_from_inner: Callable[..., Any]

    def _inner_halves(self, fit: RimFit, info, ring: RingEvidence):
        """The halves' check (:meth:`_halves`) of the lip's fitted inner edge, on its own
        circle, no radius prior: against the outer circle placed from it every edge is a
        wall's width off (the halves read 40-95 for a circle 0.05 mm from the truth)."""
        saved = self._fitting_inner
        self._fitting_inner = True  # (no prior: _prior)
        try:
            return self._halves(Candidate(fit, info, ring, "ring", None))
        finally:
            self._fitting_inner = saved

    def _track(self, left, right, stereo, rr):
        cand = self._track_outer(left, right, stereo, rr)
        if cand is not None and cand.info.get("outer_from_inner"):
            return self._unmerged(cand)
        if cand is None or not self._troubled(cand):
            return cand
        unmerged = self._unmerged(cand)
        if unmerged is not cand:
            return unmerged
        # a given cup's radius as its confident pairs measured it decides the rim's
        # edges (.learnt: paper-print's near half slid onto the print's top)
        alt = self._learnt_edges(cand)
        if alt is not None:
            return alt
        far = self._far_half(cand)
        if far is not None and min(far.info["visible"]) < MIN_VISIBLE:
            # near the lips the far half alone is seen on too little of the rim for a
            # reading (INVALID, and the pairs after it recovering): its circle seats
            # the whole rim's profiles instead (:meth:`_whole_from_far`)
            whole = self._whole_from_far(left, right, rr, far)
            if whole is not None:
                return whole
        return cand if far is None else far

    def _troubled(self, cand: Candidate) -> bool:
        """Whether a tracked lip of a known cup (its radius and wall) shows what a track
        drifting onto another edge below the rim on its near half shows (a print's top,
        a rolled lip's shaded front: the lip's outer step there has no contrast): its
        halves disagree, its edges are not one circle, or its residual is too large.
        (The halves' check is kept in ``cand.info`` for the observation.)"""
        m = self.model
        if m is None or m.wall_mm is None or cand.info.get("outer_from_inner"):
            return False
        if cand.fit.rms_px > MAX_RESIDUAL_PX or not_one_circle(cand.fit):
            return True
        if "halves" not in cand.info:
            cand.info["halves"] = self._halves(cand)
        hv = cand.info["halves"]
        return hv is not None and hv[0] > (HALVES_SUSPECT if self._lip_suspect else HALVES_MAX)

    def _far_half(self, cand: Candidate) -> Candidate | None:
        """The troubled lip (:meth:`_troubled`) re-seated on its far half: the edges on
        the half of the rim away from the cameras (the background behind the lip's
        outer edge there, no print, no shaded front) fitted alone with the cup's
        radius prior, kept when that circle is one circle of the cup's radius; else
        None. Its observation says so (never VALID: it has no halves' check)."""
        used = cand.info.get("edges_used")
        m = self.model
        if used is None or m is None or m.wall_mm is None:
            return None
        sv, raw, th = used
        fit = cand.fit
        far = ~near_half(sv, fit.centre, fit.normal, fit.radius)
        sub = sv.subset(far)
        if min(sub.sizes) < HALF_MIN_POINTS:
            return None
        fit2 = self._fit(sub, (fit.centre, fit.normal, fit.radius))
        if fit2 is None or fit2.rms_px > MAX_RESIDUAL_PX or not_one_circle(fit2):
            return None
        r, s = data_radius(fit2, self._prior())
        if abs(r - m.radius_mm) > min(m.gate_mm(s), MODEL_ID_SHARE * m.wall_mm, FAR_HALF_RADIUS_MM):
            return None
        info = rim_info(fit2, raw, th)
        info["edges_used"] = (sub, raw, th)
        info["halves"] = None
        info["far_half"] = True
        # the check between halves again: the near half's edges one circle on the far
        # circle's axis, below it (rolled.py); its ratio then is the halves' (Birge's)
        chk = near_check(sv.subset(~far), fit2)
        info["near_check"] = chk
        if (
            chk is not None
            and not self._lip_suspect
            and fit2.sigma_edge_px <= COAXIAL_EDGE_PX
            and coaxial_ok(chk, m.wall_mm)
        ):
            # (not a suspect lip, its halves once grossly apart; the far half's edges
            # sharp: a see-through lip's soft far edges shift its centre unseen)
            info["halves"] = (chk.ratio, chk.d4)
            info["coaxial"] = chk
        return Candidate(fit2, info, cand.ring, cand.identity, self._prior())

    def _whole_from_far(self, left, right, rr, far: Candidate) -> Candidate | None:
        """The whole rim's edges sought around the far half's circle (``far``, from
        :meth:`_far_half`: the track's near half was on another edge), kept when they
        are seen on WHOLE_FROM_FAR_VISIBLE of the rim, are one circle of the cup's
        radius (FAR_HALF_RADIUS_MM) and the track would not be troubled on them
        (:meth:`_troubled`); else None (the far half stands). The pair's reading is then
        the whole rim's, with its own checks (the halves' among them): near the lips
        the far half alone is seen on too little of the rim (white-stripes pair 52: 25
        %, INVALID, then two pairs recovering; its whole rim here 64 %, 0.15 mm off)."""
        m = self.model
        if m is None or m.wall_mm is None:
            return None
        f = far.fit
        out = self._refine(left, right, rr, (f.centre, f.normal, f.radius), self._polarity)
        if out is None or min(out[1]["visible"]) < WHOLE_FROM_FAR_VISIBLE:
            return None
        fit, info = out
        r, s = data_radius(fit, self._prior())
        if abs(r - m.radius_mm) > min(m.gate_mm(s), MODEL_ID_SHARE * m.wall_mm, FAR_HALF_RADIUS_MM):
            return None
        cand = Candidate(fit, info, far.ring, far.identity, self._prior())
        if self._troubled(cand):
            return None
        cand.info["from_far_half"] = True
        return cand

    def _unmerged(self, cand: Candidate) -> Candidate:
        """A tracked lip whose edges are not one circle or whose halves disagree, fitted
        again without the edges where the lip's image is narrower than
        :data:`.narrow.NARROW_LIP_PX` (:meth:`_unmerged_edges`); kept when its halves
        then agree, else ``cand``. An inner edge's track (``outer_from_inner``) refits
        the inner edge (no radius prior) and places the outer one from it again."""
        w = self._wall_known()
        if w is None or cand.info.get("edges_used") is None:
            return cand
        if not not_one_circle(cand.fit):
            hv = cand.info.get("halves")
            if hv is None or hv[0] <= HALVES_MAX:
                return cand
        inner = bool(cand.info.get("outer_from_inner"))
        fit = cand.fit
        if inner:
            fit = replace(fit, radius=fit.radius - float(cand.ring.wall_mm or w))
        out = self._unmerged_edges((fit, cand.info), w, inner, force=True)
        if out[0] is fit:
            return cand
        if inner:
            new = self._outer_from_inner(out[0], out[1], cand.ring)
        else:
            new = Candidate(out[0], out[1], cand.ring, cand.identity, self._prior())
            new.info["halves"] = self._halves(new)
        hv = new.info.get("halves")
        if hv is not None and hv[0] > (HALVES_SUSPECT if self._lip_suspect else HALVES_MAX):
            return cand
        return new

    def _unmerged_edges(self, out, w: float, inner: bool, force: bool = False):
        """``out`` = (fit, info) of one edge of the lip (its inner one if ``inner``; the
        lip's width ``w``): when its residual is over
        MAX_RESIDUAL_PX or its edges are not one circle (or ``force``), fitted again
        without the edges where the lip's image is narrower than
        :data:`.narrow.NARROW_LIP_PX` (its two edges merged there: near the lips the far
        side against the face, grey pairs 49-60: 0-2 of 20-40 such edges on the edge
        tracked); that fit ``(fit, info)`` when it is one circle with a residual under
        MAX_RESIDUAL_PX, seen on MIN_VISIBLE of the rim, else ``out``."""
        fit, info = out
        used = info.get("edges_used")
        if used is None:
            return out
        if not force and fit.rms_px <= MAX_RESIDUAL_PX and not not_one_circle(fit):
            return out
        if self._lip_suspect:
            return out  # (a lip whose halves once disagreed grossly: a see-through lip's)
        sv, raw, th = used
        keep = narrow_mask(sv, fit.centre, fit.normal, fit.radius + (w if inner else 0.0), w)
        if keep is None:
            return out  # (a thin lip, narrow all round, or most of it narrow)
        dropped = int((~keep).sum())
        if dropped == 0 or min(np.bincount(sv.view[keep], minlength=sv.nv)) < 12:
            return out
        sub = sv.subset(keep)
        saved = self._fitting_inner
        self._fitting_inner = inner  # (an inner edge: no radius prior)
        try:
            fit2 = self._fit(sub, (fit.centre, fit.normal, fit.radius))
        finally:
            self._fitting_inner = saved
        if fit2 is None or fit2.rms_px > MAX_RESIDUAL_PX or not_one_circle(fit2):
            return out
        info2 = rim_info(fit2, raw, th)
        if min(info2["visible"]) < MIN_VISIBLE:
            return out
        info2["edges_used"] = (sub, raw, th)
        info2["unmerged"] = dropped
        return fit2, info2

    def _predicted(self) -> tuple[Any, Any, float]:
        """The last circle ``(centre, normal, radius)`` moved on at constant velocity."""
        assert self._last is not None  # (called only while a track is held)
        c, n, r = self._last
        if self._prev is not None:
            c = c + (c - self._prev)  # constant velocity
        return c, n, r

    def _inner_fallback(self, left, right, rr) -> Candidate | None:
        """The lost track's lip by its inner edge (grey2): when the last lip was placed
        from its inner edge (``outer_from_inner``) but flagged (a partial arc: the next
        pair tracks its outer circle, too faint for the profiles, and loses it), the
        inner edge tracked as after an unflagged one (:meth:`_track_inner`, seen on
        MIN_VISIBLE of the rim). None when that was not the case or the inner edge is
        not found (the whole-image search then decides, as before). Only on a lost
        pair: the white cup's tracked pairs do not run it."""
        if self._last is None or self._via_inner or not self._from_inner:
            return None
        return self._track_inner(left, right, rr, self._predicted(), MIN_VISIBLE)

    def _track_outer(self, left, right, stereo, rr):
        c, n, r = self._predicted()
        if self._via_inner:
            # the last lip was placed from its inner edge (its outer edge too faint for
            # the profiles: a grey rim on a grey wall): that edge tracked first, seen on
            # MIN_VISIBLE of the rim (the outer edge's profiles find the shaded front's
            # arc alone and drift with it: grey 1 VALID of 61 -> 33)
            got = self._track_inner(left, right, rr, (c, n, r), MIN_VISIBLE)
            if got is not None:
                return got
        # profiles: as many as the last pair's rim image needed (its perimeter changes
        # by a few % per pair); the band: wide enough for the last prediction error
        th, curves = predicted_curves(rr, c, n, r, m=self._n_prof)
        band = float(min(max(3.0 + 2.0 * self._shift, TRACK_BAND_MIN_PX), TRACK_BAND_PX))
        flat = self._flat_sides(rr, c, n, r, th, curves, self._wall_known())
        sv, raw = self._edges(left, right, rr, curves, band, self._polarity, th, flat)
        if min(sv.sizes) < 12:
            return None
        fit = self._fit(sv, (c, n, r))
        if fit is None or fit.rms_px > 4 * MAX_RESIDUAL_PX:
            return None
        # profiles placed within REFINE_SHIFT_PX of the fitted rim find the same edges
        # as profiles placed on it: refine only when the prediction was off
        # (measured along the profiles that found the rim: a shift along the rim, or
        # where the rim is out of the image, moves no edge)
        (ql, ml), (qr, mr) = curves
        shift, cl, cr = shift_k(
            fit.centre, fit.normal, fit.radius, th, rr.cams, ql, ml, qr, mr, raw[0][1], raw[1][1]
        )
        self._shift = shift
        if shift < REFINE_SHIFT_PX:
            out = fit, rim_info(fit, raw, th)
            out[1]["centre_raw"] = cl, cr  # the centre's raw pixels (observation)
            out[1]["edges_used"] = (sv, raw, th)
        else:
            out = self._refine(
                left, right, rr, (fit.centre, fit.normal, fit.radius), self._polarity
            )
        if out is None:
            return None
        if min(out[1]["visible"]) < MIN_VISIBLE:
            # mostly hidden, or only the lip's inner edge seen well; else lost (the
            # full search decides)
            return self._track_inner(left, right, rr, (c, n, r))
        # the lip's structure (the ring analysis, the guided and masked refits, both
        # edges fitted) every RING_EVERY pairs while the cup is known and the track is
        # sound; in between the cup model says which edge this is
        held = self._held_identity(out[0])
        if held is not None and self._since_ring < RING_EVERY - 1:
            cand = Candidate(out[0], out[1], held, "model", self._prior())
            cand.info["halves"] = self._halves(cand)
            hv = cand.info["halves"]
            if hv is None or hv[0] <= HALVES_MAX:
                self._since_ring += 1
                if not holds(cand.fit.cov6, cand.info, hv):
                    # partly seen and loose: the profiles polished (.flicker)
                    better = self._held_polished(left, right, rr, cand)
                    return cand if better is None else better
                return cand
            # the halves disagree: the lip's structure on this pair (a band's or a
            # print's edges on one arc are masked by it; at 6 fps a red band's took
            # the near half 2.6σ off between ring pairs)
            del out[1]["halves"]
        cand = self._settle(left, right, rr, out[0], out[1])
        self._since_ring = 0
        if cand is not None:
            # a lip seen on little of the rim or mixed: polished as the search's is (the
            # width known, each arc's polarity, a weak step), unless that mixes its edges
            polished = self._polish(left, right, rr, cand)
            if polished is not None and (
                not_one_circle(cand.fit) or not not_one_circle(polished.fit)
            ):
                cand = polished
        if cand is None or min(cand.info["visible"]) < MIN_VISIBLE:
            return None
        return cand

    def _held_polished(self, left, right, rr, cand: Candidate) -> Candidate | None:
        """A held pair partly seen and loose, polished (:func:`.flicker.polished`):
        kept when better seen, one circle, of the model's radius, its halves within
        HALVES_MAX; else None."""
        out = polished(self._refine, left, right, rr, cand.fit, cand.ring, cand.info)
        if out is None or self._held_identity(out[0]) is None:
            return None
        new = Candidate(out[0], out[1], cand.ring, "model", self._prior())
        new.info["halves"] = self._halves(new)
        hv = new.info["halves"]
        return new if hv is None or hv[0] <= HALVES_MAX else None

    def _track_inner(
        self, left, right, rr, predicted, min_visible: float = GOOD_VISIBLE
    ) -> Candidate | None:
        """The tracked outer edge too faint on this pair (a dark wall beside a dark
        face): the lip's inner edge, the known wall inside it, fitted (its own polarity,
        no radius prior), confirmed by the ring analysis (the lip, this fit on its inner
        edge) and the outer edge placed from it (:meth:`_outer_from_inner`), or None.
        ``predicted``: the track's (centre, normal, radius) for this pair."""
        w = self._wall_known()
        ring = self._last_ring
        if w is None or ring is None or ring.inner_polarity is None:
            return None
        return self._outer_via_inner(
            left, right, rr, predicted, w, ring.inner_polarity, True, min_visible
        )

    def _held_identity(self, fit: RimFit) -> RingEvidence | None:
        """The last pair's ring when the track may skip this pair's: the cup model
        with its wall is held, the last pair was identified, the lip is not suspect,
        and this fit's radius is the model's outer one (:meth:`_identity`)."""
        ring = self._last_ring
        m = self.model
        if ring is None or m is None or m.wall_mm is None or self._lip_suspect:
            return None
        if not self._last_identified:
            return None
        r, s = data_radius(fit, self._prior())
        if abs(r - m.radius_mm) > min(m.gate_mm(s), MODEL_ID_SHARE * m.wall_mm):
            return None
        return ring

    def _halves(
        self, cand: Candidate, own_prior: bool = False
    ) -> tuple[float, NDArray[np.float64]] | None:
        """Do the rim's near and far halves (toward the camera, where the outer wall and
        what is printed on it or rolled below the lip face it; away from it, where the
        background or the face is behind) tell the same circle? Each half's fit, to
        first order from the joint one (a Gauss-Newton step of its points alone); the
        Mahalanobis distance² of their difference over the sum of their covariances,
        per parameter (~1 when one flat circle explains both: a rolled or a clear lip,
        a band or the face taken for the rim on one side make it large), and that
        difference (6,). None when a half has too few points. The radius prior is the
        target's (:meth:`_prior`), with ``own_prior`` the one ``cand`` was fitted with
        (a given cup's learnt radius: :mod:`.learnt`)."""
        used = cand.info.get("edges_used")
        if used is None:
            return None
        sv = used[0]
        fit = cand.fit
        pr = cand.prior if own_prior else self._prior()
        ok, hv, d = halves_k(
            sv.u, sv.g, sv.view, sv.Ps, fit.centre, fit.normal, fit.radius,
            fit.sigma_edge_px, pr is not None, 1.0 if pr is None else pr[1], HALF_MIN_POINTS,
        )  # fmt: skip
        return (float(hv), d) if ok else None


def near_half(sv: StackedViews, c: NDArray, n: NDArray, r: float) -> NDArray[np.bool_]:
    """(M,) whether each edge point of ``sv`` lies on the near half of the circle
    (c, n, r) as its view's camera sees it (the split of :func:`.rim_kernels.halves_k`:
    its circle point on the camera's side of the centre)."""
    J = np.empty((len(sv.u), 6))
    _rv, wd = residuals_jac_k(sv.u, sv.g, sv.view, sv.Ps, c, n, r, J)
    P = sv.Ps[sv.view]
    cx = -P[:, 0, 3] / P[:, 0, 0]
    cy = -P[:, 1, 3] / P[:, 1, 1]
    return (cx - c[0]) * wd[:, 0] + (cy - c[1]) * wd[:, 1] - c[2] * wd[:, 2] > 0
