"""The cup rim's whole-image search (docs/cup-rim.md "How it works", 6), the part of
:class:`.target.CupRimTarget` that finds the rim with nothing tracked: EdgeDrawing's
ellipse pairs of both views (:mod:`.search`), each fitted and settled on the lip's outer
edge; the sensitive pass; one view's ellipse seeded alone; the pick among candidates.
A mixin: the tracking, the lip's structure and the observation are the target's."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.conic import (
    circle_centre_on_cone,
    conic_matrix,
    disc_normals,
    fit_ellipse,
)
from stereodist.geometry.rim import RimFit, camera_centre, conic_pose
from stereodist.geometry.rim_kernels import circle_points_k, raw_pixels_k
from stereodist.targets.cup_rim.edges import (
    curve_normals,
    edges_views,
    ellipse_curve,
    n_profiles,
    predicted_curves,
)
from stereodist.targets.cup_rim.params import (
    ED_BAND_PX,
    FLAT_FALLBACK_SHARE,
    FULL_MIN_VISIBLE,
    GOOD_VISIBLE,
    HALVES_FULL,
    MAX_PAIRS_SENSITIVE,
    MAX_PAIRS_TRIED,
    MAX_RESIDUAL_PX,
    MIN_VISIBLE,
    OUTER_SEARCH,
    SEED_ELLIPSES,
    SEED_POINTS,
    SEED_RADII_MM,
    SETTLE_MM,
    WEAK_CONTRAST_DN,
    WEAK_K_NOISE,
)
from stereodist.targets.cup_rim.ring import ring_evidence
from stereodist.targets.cup_rim.search import ImageEdges, ellipse_pairs
from stereodist.targets.cup_rim.verdict import not_one_circle

FAINT_MIN_VISIBLE = 0.25  # a circle seen less than this is not given a weak step (_faint)
FAINT_MOVE_MM = 1.0  # ... nor kept if its weak-step refit moved further than this

LOST_NEAR_MM = 3.0  # a lost track's lip: a candidate's centre this close to the track's ...
LOST_NORMAL_DEG = 10.0  # ... and its normal within this (FullSearch._continued)

BELOW_MM = 8.0  # a circle this far down another's axis (more than a lip's width) ...
BELOW_NORMAL_DEG = 10.0  # ... parallel to it ...
BELOW_SHARE = 0.05  # ... and not larger by more than this share: under it (_below)

SAME_RIM_SHARE = 0.1  # candidates' centres this close (share of the radius): one rim's fits

__all__ = ["FullSearch"]


def _gradient(cache: dict[int, NDArray[np.float32]], images, side: int) -> NDArray[np.float32]:
    """The image gradient's magnitude (Sobel, float32) of ``images[side]``, computed once
    per search (``cache``): the one-view seeds score their scales in it."""
    if side not in cache:
        img = images[side]
        g = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        g = g.astype(np.float32)
        cache[side] = cv2.magnitude(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))
    return cache[side]


def _below(c: Any, d: Any) -> bool:
    """Is candidate ``c``'s circle on ``d``'s axis, below it (further from the camera,
    by more than BELOW_MM) and no larger than ``d``'s by BELOW_SHARE: the liquid's
    surface or the cup's base under the rim (the camera looks into the cup)? Their
    normals within BELOW_NORMAL_DEG, ``c``'s centre within SAME_RIM_SHARE of ``d``'s
    radius of ``d``'s axis."""
    fc, fd = c.fit, d.fit
    n = np.asarray(fd.normal, np.float64)
    if abs(float(fc.normal @ n)) < np.cos(np.radians(BELOW_NORMAL_DEG)):
        return False
    if float(n @ fd.centre) > 0:  # the normal toward the camera (L''s origin)
        n = -n
    dv = np.asarray(fd.centre - fc.centre, np.float64)
    up = float(dv @ n)
    lateral = float(np.linalg.norm(dv - up * n))
    return (
        up > BELOW_MM
        and lateral <= SAME_RIM_SHARE * float(fd.radius)
        and float(fc.radius) <= (1.0 + BELOW_SHARE) * float(fd.radius)
    )


class FullSearch:
    """The whole-image search of :class:`.target.CupRimTarget` (a mixin: it uses the
    target's ``_edges``, ``_fit``, ``_refine``, ``_settle``, ``_plausible`` and
    ``_searching``)."""

    # (the target's, typed here for the checker)
    _searching: bool
    _wall: float | None
    _flat_cache: tuple | None
    _edges: Callable[..., Any]
    _fit: Callable[..., Any]
    _refine: Callable[..., Any]
    _settle: Callable[..., Any]
    _plausible: Callable[..., str | None]
    _fitting_inner: bool
    _since_ring: int
    _outer_from_inner: Callable[..., Any]
    _halves: Callable[..., Any]
    _unmerged_edges: Callable[..., Any]
    _lost: tuple | None
    _ring_hist: Any

    def _search(self, left, right, stereo, rr, cold: bool = False) -> Any:
        """:meth:`_full_search` with the fits free of a learnt cup's prior; ``cold``:
        nothing tracked (a cold start, a lost track), the search held to sound lips
        (:meth:`_sound`)."""
        self._searching = True
        try:
            return self._full_search(left, right, stereo, rr, cold)
        finally:
            self._searching = False

    def _full_search(self, left, right, stereo, rr, cold: bool = False):
        """EdgeDrawing ellipse pairs (:func:`.search.ellipse_pairs`), each fitted and
        settled on the lip's outer edge; the rim is the best of those (:meth:`_pick`)."""
        dr = getattr(stereo, "disparity_px_range", (1.0, 1e9))
        # EdgeDrawing once per image and threshold set, whatever asks for it below
        views = (ImageEdges(left), ImageEdges(right))
        grads: dict[int, NDArray[np.float32]] = {}
        cands: list[Any] = []
        tried: list[NDArray] = []
        # EdgeDrawing's defaults first; its sensitive pass when they gave no lip
        for sensitive, most in ((False, MAX_PAIRS_TRIED), (True, MAX_PAIRS_SENSITIVE)):
            n = 0
            for el, er in ellipse_pairs(*views, rr, dr, sensitive=sensitive):
                key = np.concatenate([el[:2], er[:2]])
                if any(np.abs(key - k).max() < 3.0 for k in tried):
                    continue  # (the same pair as before)
                tried.append(key)
                n += 1
                if n > most:
                    break
                cand = self._try_pair(left, right, stereo, rr, el, er)
                if cand is None:
                    continue
                cands.append(cand)
                if cand.identified and self._plausible(*cand.data_radius) is None:
                    if min(cand.info["visible"]) >= GOOD_VISIBLE and (
                        not cold or self._sound(cand)
                    ):
                        # the lip, identified, well seen, sound: no need to try more (a
                        # fit mixing the lip with a print's edge is not: the next pairs
                        # may hold the lip's own circle, :meth:`_pick`)
                        return cand
            if any(c.identified and self._plausible(*c.data_radius) is None for c in cands):
                break
        if not any(c.identified and self._plausible(*c.data_radius) is None for c in cands):
            # one view's ellipse with no partner in the other: seed from that view
            for side in (0, 1):
                grad = _gradient(grads, (left, right), 1 - side)
                es = views[side].ellipses(sensitive=True)
                es = sorted(es, key=lambda e: -max(e[2], e[3], e[4]))
                for e in es[:SEED_ELLIPSES]:
                    cand = self._try_seed(left, right, stereo, rr, e, side, grad)
                    if cand is not None:
                        cands.append(cand)
                        if cand.identified and self._plausible(*cand.data_radius) is None:
                            return self._pick(cands, cold)
            # no closed ellipse is the lip (near the lips the far arc merges with the
            # face's outline): ellipses fitted to each view's longest edge arcs, seeded
            for side in (0, 1):
                grad = _gradient(grads, (left, right), 1 - side)
                for e in views[side].arcs():
                    cand = self._try_seed(left, right, stereo, rr, e, side, grad)
                    if cand is not None:
                        cands.append(cand)
                        if cand.identified and self._plausible(*cand.data_radius) is None:
                            return self._pick(cands, cold)
        return self._pick(cands, cold)

    def _pick(self, cands: list[Any], cold: bool = False) -> Any:
        """The rim among candidates: of those seen at least FULL_MIN_VISIBLE in both
        views (a full search takes no half circle: with the rim hidden by a hand or out
        of a view it would find the cup's base, the front half of a circle of the rim's
        radius; a lip whose two edges are seen, not a base, needs MIN_VISIBLE), the
        plausible ones (:meth:`_plausible`) first, the identified ones (the lip's two
        edges, or the cup model) first, then the largest (the liquid's
        edge is smaller); of circles as large (within 5 %: a cup's base is a circle of
        the rim's radius too) the one seen most completely, or, within 0.15, the
        nearest."""
        good = [
            c
            for c in cands
            if min(c.info["visible"]) >= (MIN_VISIBLE if c.identity == "ring" else FULL_MIN_VISIBLE)
        ]
        if not good:
            return self._continued(cands)
        ok = [c for c in good if self._plausible(*c.data_radius) is None]
        pool = ok or good
        ident = [c for c in pool if c.identified]
        pool = ident or pool
        if cold:
            sound = [c for c in pool if self._sound(c)]
            pool = sound or pool
        pool = [c for c in pool if not any(_below(c, d) for d in pool)] or pool
        rmax = max(c.fit.radius for c in pool)
        big = [c for c in pool if c.fit.radius >= 0.95 * rmax]
        vmax = max(min(c.info["visible"]) for c in big)
        seen = [c for c in big if min(c.info["visible"]) >= vmax - 0.15]
        near = min(seen, key=lambda c: float(c.fit.centre[2]))
        # two fits of that one rim (within SAME_RIM_SHARE of its radius): the tighter
        same = [
            c
            for c in seen
            if float(np.linalg.norm(c.fit.centre - near.fit.centre))
            <= SAME_RIM_SHARE * float(near.fit.radius)
        ]
        return min(same, key=lambda c: float(c.fit.rms_px)) if cold else near

    def _continued(self, cands: list[Any]) -> Any:
        """A lost track's lip (``_lost``: the track's last circle): of the identified
        candidates seen on MIN_VISIBLE of the rim in both views (under the pick's
        FULL_MIN_VISIBLE), the one most seen whose centre is within LOST_NEAR_MM of the
        track's and normal within LOST_NORMAL_DEG (the lip where the track left it, not
        a cup's base: that is the rim's radius too, but a cup's height away); None
        without a track or such a candidate."""
        lost = self._lost
        if lost is None:
            return None
        c0, n0, _r0 = lost
        near = [
            c
            for c in cands
            if c.identified
            and min(c.info["visible"]) >= MIN_VISIBLE
            and float(np.linalg.norm(c.fit.centre - c0)) <= LOST_NEAR_MM
            and abs(float(c.fit.normal @ n0)) >= np.cos(np.radians(LOST_NORMAL_DEG))
            and self._plausible(*c.data_radius) is None
        ]
        if not near:
            return None
        best = max(near, key=lambda c: min(c.info["visible"]))
        best.info["continued"] = True
        return best

    def _sound(self, cand: Any) -> bool:
        """A candidate whose checks a first sight is held to pass: its edges one circle
        (:func:`.verdict.not_one_circle`) and its near and far halves agreeing within
        HALVES_FULL (:meth:`_halves`; both halves seen)."""
        if not_one_circle(cand.fit):
            return False
        h = self._halves(cand)
        return h is not None and h[0] <= HALVES_FULL

    def _try_pair(self, left, right, stereo, rr, el, er):
        curves = []
        for e in (el, er):
            a, b = (e[2], e[2]) if e[2] > 0 else (e[3], e[4])
            q = ellipse_curve(e, n_profiles(np.pi * (a + b)))
            curves.append((q, curve_normals(q)))
        sv, _raw = self._edges(left, right, rr, curves, ED_BAND_PX, None, None, None)
        if min(sv.sizes) < 12:
            return None
        n_left = sv.sizes[0]
        init = conic_pose(sv.u[:n_left], sv.u[n_left:], stereo.rect.P1, stereo.rect.P2)
        if init is None:
            return None
        return self._from_init(left, right, stereo, rr, sv, init)

    def _try_seed(self, left, right, stereo, rr, e, side: int, grad):
        """One view's ellipse ``e`` (view ``side``) whose partner the other view's
        EdgeDrawing missed (a dark cup, a dim room): its edges' cone gives the circle up
        to its scale (two candidate normals); each scale of a plausible cup
        (SEED_RADII_MM) is projected into the other view and scored by the image
        gradient ``grad`` (that view's) along it; the best starts the joint fit."""
        a_, b_ = (e[2], e[2]) if e[2] > 0 else (e[3], e[4])
        q = ellipse_curve(e, n_profiles(np.pi * (a_ + b_)))
        empty = (np.zeros((0, 2)), np.zeros((0, 2)))
        mine = (q, curve_normals(q))
        curves = [mine, empty] if side == 0 else [empty, mine]
        sv, _raw = self._edges(left, right, rr, curves, ED_BAND_PX, None, None, None)
        if sv.sizes[side] < FLAT_FALLBACK_SHARE * len(q):
            # (the target's fallback compares both views' edges, and the other view
            # has none here: no side checked flat, as it would do with two views; near
            # contact the far arc borders the face, the front arc the cup's own wall)
            flat0 = np.zeros(len(q), np.int8)
            sv0, raw0 = self._edges(left, right, rr, curves, ED_BAND_PX, None, None, flat0)
            if sv0.sizes[side] > sv.sizes[side]:
                sv, _raw = sv0, raw0
        if sv.sizes[side] < 12:
            return None
        P = rr.Ps[side]
        u = sv.u[sv.view == side]
        xn = np.stack([(u[:, 0] - P[0, 2]) / P[0, 0], (u[:, 1] - P[1, 2]) / P[1, 1]], 1)
        try:
            C = conic_matrix(fit_ellipse(xn))
        except (ValueError, np.linalg.LinAlgError):
            return None
        normals = disc_normals(C)
        if not np.all(np.isfinite(normals)):
            return None
        origin = camera_centre(P)
        th = np.arange(SEED_POINTS) * (2 * np.pi / SEED_POINTS)
        best, init = -1.0, None
        for n in normals:
            for r in SEED_RADII_MM:
                try:
                    c = circle_centre_on_cone(C, n, r)
                except np.linalg.LinAlgError:
                    break
                if not np.all(np.isfinite(c)):
                    continue
                c = c + origin
                X = circle_points_k(c, n, float(r), th)
                qo = raw_pixels_k(X, rr.cams)[1 - side]
                ok = np.all(np.isfinite(qo), axis=1)
                if ok.sum() < 0.7 * SEED_POINTS:
                    continue
                qo = qo[ok].astype(np.float32)
                vals = cv2.remap(grad, qo[:, 0:1], qo[:, 1:2], cv2.INTER_LINEAR)
                score = float(np.mean(vals)) * ok.mean()
                if score > best:
                    best, init = score, (c, n, float(r))
        if init is None:
            return None
        c, n, r = init
        th, curves = predicted_curves(rr, c, n, r)
        sv, _raw = self._edges(left, right, rr, curves, ED_BAND_PX, None, None, None)
        if min(sv.sizes) < 12:
            return None
        return self._from_init(left, right, stereo, rr, sv, init)

    def _from_init(self, left, right, stereo, rr, sv, init):
        """A full search's candidate from a start (centre, normal, radius) and the edge
        points ``sv`` around it: fitted, refined, moved outward if it was an inner
        edge, settled by the ring (:meth:`_settle`)."""
        fit = self._fit(sv, init)
        # a loose first test: the band around EdgeDrawing's ellipse may hold two edges
        # (the rim's inner and outer one); the refinements settle on one
        if fit is None or fit.rms_px > 3.0:
            return None
        out = None
        for _ in range(3):
            out = self._refine(left, right, rr, (fit.centre, fit.normal, fit.radius))
            if out is None or out[0].rms_px <= MAX_RESIDUAL_PX:
                break
            fit = out[0]
        if out is None or out[0].rms_px > 1.0:
            return None
        # the inner edge of the rim (or the liquid's) was found? (a rough fit too: the
        # rim's inner edge is not one circle in the image, its front is hidden)
        for _ in range(2):
            outer = self._outer(left, right, stereo, rr, out[0])
            if outer is None:
                break
            out = outer
        if out[0].rms_px > MAX_RESIDUAL_PX:
            return None
        cand = self._settle(left, right, rr, out[0], out[1])
        if cand is None or cand.fit.rms_px > MAX_RESIDUAL_PX:
            return None
        polished = self._polish(left, right, rr, cand)
        if polished is None:
            polished = self._faint(left, right, rr, cand)
        return cand if polished is None else polished

    def _faint(self, left, right, rr, cand):
        """A circle the ring could not place (no lip seen: a dim room, a dark rim's
        edges a few DN high) seen on too little of the rim for :meth:`_pick` (<
        FULL_MIN_VISIBLE in a view): its profiles laid again with each arc's polarity
        and a weak step (WEAK_CONTRAST_DN, or WEAK_K_NOISE x the ring's step noise),
        settled again; the result if it is now seen on FULL_MIN_VISIBLE of the rim in
        both views (or identified) with a usable fit and stayed where it was (within
        FAINT_MOVE_MM), else None. It stays unidentified unless the ring now sees the
        lip: DEGRADED, and a track from it looks for the lip again."""
        if cand.identified or min(cand.info["visible"]) >= FULL_MIN_VISIBLE:
            return None
        if min(cand.info["visible"]) < FAINT_MIN_VISIBLE:
            return None
        f = cand.fit
        noise = max(cand.ring.info.get("noise", (0.0, 0.0)))
        weak = max(WEAK_CONTRAST_DN, WEAK_K_NOISE * noise)
        pol = cand.info.get("polarity")
        out = self._refine(left, right, rr, (f.centre, f.normal, f.radius), pol, contrast=weak)
        if out is None or out[0].rms_px > MAX_RESIDUAL_PX:
            return None
        if np.linalg.norm(out[0].centre - f.centre) > FAINT_MOVE_MM:
            return None
        if abs(out[0].radius - f.radius) > FAINT_MOVE_MM:
            return None
        new = self._settle(left, right, rr, out[0], out[1])
        if new is None or new.fit.rms_px > MAX_RESIDUAL_PX:
            return None
        need = MIN_VISIBLE if new.identity == "ring" else FULL_MIN_VISIBLE
        if min(new.info["visible"]) < need:
            return None
        return new

    def _polish(self, left, right, rr, cand):
        """A lip the ring identified but whose fit is poor (seen on < GOOD_VISIBLE of
        the rim in a view, or its edges not one circle, :func:`.edges.
        systematic_residual_px`): the profiles laid again as a track would lay them
        from this circle (the lip's width known: the rim's top checked flat inside;
        each arc's polarity), with a weak step where they still miss it (a dim room, a
        grey cup: the ring saw the edge), settled again; kept if the ring still sees the
        lip with the fit on its outer edge and it is better seen or one circle where it
        was not. Still mixed (a print or a band just below a white lip's front, whose
        own step there is faint) or too little seen: the outer edge placed from the
        lip's inner edge (:meth:`_outer_via_inner`) if that is one circle. None when
        nothing better was found. (The search's first profiles know neither the width
        nor the polarity: they check the outside flat, which the face behind the far
        arc near contact and the wall's shading in front fail.)"""
        if cand.identity != "ring" or cand.ring.wall_mm is None:
            return None
        if min(cand.info["visible"]) >= GOOD_VISIBLE and not not_one_circle(cand.fit):
            return None
        wall = float(cand.ring.wall_mm)
        f = cand.fit
        circle = (f.centre, f.normal, f.radius)
        saved = (self._wall, self._flat_cache)
        self._wall = wall
        best = None
        try:
            out = self._refine(left, right, rr, circle, cand.ring.polarity)
            if out is None or min(out[1]["visible"]) < GOOD_VISIBLE:
                noise = max(cand.ring.info.get("noise", (0.0, 0.0)))
                weak = max(WEAK_CONTRAST_DN, WEAK_K_NOISE * noise)
                out2 = self._refine(left, right, rr, circle, cand.ring.polarity, contrast=weak)
                if out2 is not None and (out is None or out2[1]["edges"] > out[1]["edges"]):
                    out = out2
            if out is not None and out[0].rms_px <= MAX_RESIDUAL_PX:
                new = self._settle(left, right, rr, out[0], out[1])
                if new is not None and new.identity == "ring" and new.fit.rms_px <= MAX_RESIDUAL_PX:
                    vis, vis2 = min(cand.info["visible"]), min(new.info["visible"])
                    if vis2 > vis or (
                        not_one_circle(f)
                        and not not_one_circle(new.fit)
                        and vis2 >= min(vis, GOOD_VISIBLE)
                    ):
                        best = new
            cur = best or cand
            if (
                min(cur.info["visible"]) < MIN_VISIBLE or not_one_circle(cur.fit)
            ) and cand.ring.inner_polarity is not None:
                via = self._outer_via_inner(left, right, rr, circle, wall, cand.ring.inner_polarity)
                if via is not None and not not_one_circle(via.fit):
                    best = via
        finally:
            self._wall, self._flat_cache = saved
        return best

    def _outer_via_inner(
        self,
        left,
        right,
        rr,
        predicted,
        w: float,
        inner_polarity,
        tracked: bool = False,
        min_visible: float = GOOD_VISIBLE,
    ) -> Any:
        """The lip's outer edge placed from its inner edge (:meth:`_track_inner`, and
        the whole-image search's lip whose outer edge is faint or mixed with a print's):
        the circle ``w`` mm inside ``predicted`` (centre, normal, outer radius) fitted
        with the inner edge's polarity per arc (``inner_polarity``, per view) and no
        radius prior, confirmed by the ring analysis (the lip, this fit on its inner
        edge), then :meth:`_outer_from_inner`; None when any of it fails. ``tracked``:
        the track's pair (its ring analysis then counts as the lip's structure)."""
        c, n, r = predicted
        self._fitting_inner = True  # (the cup's radius is not this edge's: no prior)
        try:
            inner = self._refine(left, right, rr, (c, n, r - w), inner_polarity)
        finally:
            self._fitting_inner = False
        if tracked and inner is not None:
            # (near the lips the lip's two edges merge on its far side: grey3, .narrow)
            inner = self._unmerged_edges(inner, w, True)
        if inner is None or inner[0].rms_px > MAX_RESIDUAL_PX:
            return None
        if min(inner[1]["visible"]) < min_visible:
            return None
        fit, info = inner
        ring = ring_evidence(left, right, rr, fit.centre, fit.normal, fit.radius, wall_hint=w)
        if tracked:
            # the track's earlier pairs at this edge (a faint outer edge, seen over
            # several: :class:`.history.LipHistory`)
            ring = self._ring_hist.evidence(left, right, rr, fit, ring, w)
            self._since_ring = 0
        # the ring analysis must see the lip with this fit on its inner edge
        if ring.kind != "ring" or ring.inner_mm is None or abs(ring.inner_mm) > SETTLE_MM:
            return None
        return self._outer_from_inner(fit, info, ring)

    def _outer(self, left, right, stereo, rr, fit: RimFit):
        """A concentric circle just outside ``fit`` (within OUTER_SEARCH of its
        radius, in the same plane), seen in both views with a good fit, or None:
        the rim is the outermost edge of the cup's top, and EdgeDrawing may have
        closed an ellipse on the inner edge only (the rim's outer edge in front borders
        the cup's own wall, a weak step). A first guess: the ring analysis
        (:meth:`_settle`) decides."""
        c, n, r = fit.centre, fit.normal, fit.radius
        z = max(float(c[2]), 1.0)
        half_px = 0.5 * OUTER_SEARCH * r * stereo.f_px / z - 1.0  # from r + 2 px outward
        if half_px < 2.0:
            return None
        r_mid = r * (1.0 + 0.5 * OUTER_SEARCH) + z / stereo.f_px
        th, curves = predicted_curves(rr, c, n, r_mid)
        sv, _raw = edges_views(left, right, rr, curves, half_px)
        m = len(th)
        if min(sv.sizes) < 0.25 * m:
            return None
        f2 = self._fit(sv, (c, n, r_mid))
        if f2 is None or f2.rms_px > 2 * MAX_RESIDUAL_PX or not (r * 1.02 < f2.radius < r * 1.3):
            return None
        if abs(float(f2.normal @ n)) < np.cos(np.radians(10.0)):
            return None
        if np.linalg.norm(f2.centre - c) > 0.15 * r:
            return None
        out = None
        for _ in range(2):
            out = self._refine(left, right, rr, (f2.centre, f2.normal, f2.radius))
            if out is None:
                return None
            f2 = out[0]
        if out is None or out[0].rms_px > MAX_RESIDUAL_PX or min(out[1]["visible"]) < 0.4:
            return None
        return out
