"""The cup-rim target: tracking, the whole-image search, which edge is the rim, the
cup model, the observation and its flags (the package docstring,
:mod:`stereodist.targets.cup_rim`, describes the method)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.lens_kernels import lens_vector
from stereodist.geometry.primitives import Circle3D, warm_primitive_kernels
from stereodist.geometry.rectify_table_kernels import table_lookup_k
from stereodist.geometry.rim import (
    RimFit,
    StackedViews,
    data_radius,
    fit_circle_robust,
    plane_basis,
    ray_angles,
    warm_kernels,
)
from stereodist.geometry.rim_kernels import (
    circle_to_frame_l_k,
    fit_outliers_k,
    raw_pixels_k,
)
from stereodist.jit import warm
from stereodist.state import State
from stereodist.targets.base import Observation, register
from stereodist.targets.cup_rim.colour import COLOUR_EDGE_BIAS_PX, ColourChannel
from stereodist.targets.cup_rim.edges import (
    MIN_CONTRAST_DN,
    RimRig,
    curve_normals,
    edges_views,
    predicted_curves,
    rim_info,
    rim_rig,
)
from stereodist.targets.cup_rim.edges_kernels import POLARITY_BINS, shift_k
from stereodist.targets.cup_rim.full_search import FullSearch
from stereodist.targets.cup_rim.history import LipHistory
from stereodist.targets.cup_rim.model import CupLearner, CupModel, implausible, load_cup_model
from stereodist.targets.cup_rim.params import (
    EDGE_BIAS_PX,
    FIRST_SIGHT,
    FLAT_FALLBACK_SHARE,
    FLAT_KNOWN,
    GOOD_VISIBLE,
    GUIDE_BAND_PX,
    GUIDE_MM,
    GUIDE_SHARE,
    HALVES_GROSS,
    HALVES_SUSPECT,
    INSIDE_FLAT_MIN_PX,
    LEARNT_PRIOR_FLOOR_MM,
    MAX_RESIDUAL_PX,
    MIN_VISIBLE,
    MODEL_ID_SHARE,
    NAME,
    OUTER_FROM_INNER_SIGMA_MM,
    RADIUS_PRIOR_SIGMA_MM,
    REFINE_BAND_PX,
    RESEARCH_EVERY,
    RING_AVERAGE_PAIRS,
    RING_AVERAGE_RADIUS_MM,
    RING_EVERY,
    SETTLE_MM,
    TRACK_BAND_PX,
    WEAK_CONTRAST_DN,
    WEAK_K_NOISE,
)
from stereodist.targets.cup_rim.research import keeps_track
from stereodist.targets.cup_rim.ring import (
    W_MAX_MM,
    W_MIN_MM,
    RingEvidence,
    ring_evidence,
    ring_in_chroma,
    warm_ring_kernels,
)
from stereodist.targets.cup_rim.stack import LipStack, with_wall
from stereodist.targets.cup_rim.track import Candidate, Tracking
from stereodist.targets.cup_rim.verdict import not_one_circle, rim_flags

__all__ = ["CupRimTarget", "warm_cup_rim_kernels"]


# ----------------------------------------------------------------------------- target
@register(
    NAME,
    syntax="cup-rim[:R|:CUP.json]",
    help="a cup's rim without a marker (R: its outer radius in mm, or a taught cup file)",
)
class CupRimTarget(Tracking, ColourChannel, FullSearch):
    """The markerless cup rim (see the package docstring).

    ARGUMENTS
        radius_mm: the rim's outer radius if known (``cup-rim:R``: the cup seen must
            be within :data:`.model.SPEC_GATE_MM` of it; then a prior of
            ±``radius_sigma_mm``).
        radius_sigma_mm: that prior's 1-σ (mm).
        model: a taught cup (:func:`.model.load_cup_model`) instead of ``radius_mm``.
        name: the primitive's name.
    """

    kind = NAME
    #: the edges are found on grey (BGR input is converted per ROI): the live runner
    #: may decode only the JPEG's luma (docs/cup-rim.md, "Speed")
    image_needs: ClassVar[str] = "grey"

    def __init__(
        self,
        radius_mm: float | None = None,
        *,
        radius_sigma_mm: float = RADIUS_PRIOR_SIGMA_MM,
        model: CupModel | None = None,
        name: str = NAME,
    ) -> None:
        if radius_mm is not None and not (np.isfinite(radius_mm) and 2.0 <= radius_mm <= 200.0):
            raise InputError(f"cup-rim: radius must be 2-200 mm, got {radius_mm}")
        if not radius_sigma_mm > 0:
            raise InputError(f"cup-rim: radius σ must be positive, got {radius_sigma_mm}")
        if radius_mm is not None and model is not None:
            raise InputError("cup-rim: give the radius or a cup file, not both")
        if radius_mm is not None:
            model = CupModel.from_radius(float(radius_mm), sigma_mm=float(radius_sigma_mm))
        self.given: CupModel | None = model  # what the user said (spec or file)
        self.model: CupModel | None = model  # what the target holds (given, or learnt)
        self.learner = CupLearner()
        self.names = (name,)
        self._name = name
        self._last: tuple[NDArray, NDArray, float] | None = None  # (c', n', r) in L'
        self._prev: NDArray | None = None
        self._polarity: tuple[NDArray[np.int8], NDArray[np.int8]] | None = None
        self._n_prof: int | None = None  # profiles per view of the last pair
        self._shift = TRACK_BAND_PX  # last prediction error (px)
        self._searching = False  # in a whole-image search (see _prior)
        self._frames: tuple[Any, Any] | None = None  # this pair's raw frames (see _settle)
        self._fitting_inner = False  # fitting the lip's inner edge (see _track_inner)
        self._unidentified = 0  # pairs tracked on a circle not identified as the lip
        self._mixed = 0  # pairs in a row tracked on a lip whose edges are not one circle
        self._lip_suspect = False  # this cup's halves disagreed grossly once
        self._agree = 0  # pairs in a row since, whose halves agreed (within HALVES_SUSPECT)
        self._since_ring = 0  # tracked pairs since the last ring analysis
        self._last_ring: RingEvidence | None = None
        self._last_identified = False
        self._flat_cache: tuple | None = None  # the last profiles' flat sides
        self._halves_last: tuple | None = None  # the last halves' check
        self._wall: float | None = None  # the lip's width on the last pair (mm)
        self._last_search: str | None = None  # the last pair's search (track/full)
        self._via_inner = False
        self._from_inner = False
        self._lost: tuple[NDArray, NDArray, float] | None = None  # a lost track's circle
        #: the ring analysis' samples of the track's last pairs (see _settle)
        self._ring_hist = LipHistory(RING_AVERAGE_PAIRS, RING_AVERAGE_RADIUS_MM)
        #: the one-edge pairs' samples of the track, stacked (:mod:`.stack`: the wall)
        self._lip_stack = LipStack()
        #: the rim top's grey level per view on the last pair (NaN: not measured)
        self.last_rim_dn: tuple[float, float] = (float("nan"), float("nan"))
        #: the channel this cup is measured on: 0 the luma, +1 / -1 a colour channel
        #: (:mod:`.colour`), and the pairs in a row on it without an identified lip
        self._colour = 0
        self._colour_miss = 0
        warm_cup_rim_kernels()

    @property
    def radius_mm(self) -> float | None:
        """The radius the user gave (``cup-rim:R`` or a cup file), else None."""
        return None if self.given is None else self.given.radius_mm

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> CupRimTarget:
        """``cup-rim``, ``cup-rim:R`` (R in mm) or ``cup-rim:CUP.json`` (a taught cup).
        Raises InputError."""
        if arg is None or not arg.strip():
            return cls()
        a = arg.strip()
        if a.lower().endswith(".json"):
            return cls(model=load_cup_model(a))
        try:
            r = float(a)
        except ValueError as exc:
            raise InputError(
                f"cup-rim:{arg}: expected the rim's outer radius in mm or a cup file (.json)"
            ) from exc
        return cls(r)

    def reset(self) -> None:
        """Forget the track (the cup model is kept: :meth:`forget_cup` drops it)."""
        self._last = None
        self._wall = None
        self._last_ring = None
        self._last_identified = False
        self._since_ring = 0
        self._prev = None
        self._polarity = None
        self._n_prof = None
        self._shift = TRACK_BAND_PX
        self._ring_hist.clear()
        self._lip_stack.clear()
        self._last_search = None

    def forget_cup(self) -> None:
        """Drop a learnt cup (the given one stays) and learn again."""
        self.model = self.given
        self.learner = CupLearner()
        self._lip_suspect = False
        self._agree = 0

    # -------------------------------------------------------------------- locate
    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: Any
    ) -> list[Observation]:
        """One observation of the rim (see the package docstring)."""
        rr = rim_rig(stereo)
        frames = (left, right)  # as given: their colour, if the channel needs it
        self._frames = frames  # (the ring's chroma planes, when one edge is seen)
        left, right = self._channel_views(left, right)
        cand = None
        search = "track"
        self._ring_hist.next_pair()
        if self._last is not None:
            cand = self._track(left, right, stereo, rr)
            if cand is None:
                cand = self._inner_fallback(left, right, rr)
        if cand is not None and not cand.identified:
            # tracking a circle not known to be a lip's outer edge (the face's outline,
            # a ring in the background, a lip seen with one edge): look for the lip
            # over the whole image every few pairs
            self._unidentified += 1
            if self._unidentified % RESEARCH_EVERY == 0:
                other = self._search_channels(frames, left, right, stereo, rr)
                if other is not None and other.identified and not keeps_track(cand, other):
                    cand, search = other, "full"
                    self._prev = None
        # a tracked lip whose edges are not one circle (an arc on a print's edge: the
        # track drifts with it): a whole-image search every few pairs, kept if one circle
        mixed = cand is not None and cand.identified and not_one_circle(cand.fit)
        self._mixed = self._mixed + 1 if mixed else 0
        if self._mixed and self._mixed % RESEARCH_EVERY == 0:
            other = self._search_channels(frames, left, right, stereo, rr)
            if other is not None and other.identified and not not_one_circle(other.fit):
                cand, search = other, "full"
                self._prev = None
        if cand is None:
            search = "full"
            # a lost track: the whole-image search may take the lip seen on less of the
            # rim where the track left it (FullSearch._pick, ``_lost``)
            self._lost = self._last
            self._prev = None
            try:
                cand = self._search_channels(frames, left, right, stereo, rr, spare=True)
            finally:
                self._lost = None
            if cand is not None and cand.info.get("continued"):
                search = "track"
                cand = self._learnt_continued(cand)  # (a given cup: .learnt)
        self._colour_seen(cand, frames)
        if cand is None or cand.identified:
            self._unidentified = 0
        if cand is None:
            self.reset()
            obs = Observation(name=self._name, kind=NAME, note="rim: not found")
            obs.extra.update(search=search, visible_left=0.0, visible_right=0.0)
            obs.flag(State.INVALID, "rim: no consistent rim ellipse in both views")
            return [obs]
        refusal = self._refusal(cand, search)
        if refusal is not None:
            self.reset()
            return [self._refused(cand, refusal, search)]
        fit, info = cand.fit, cand.info
        if self._last is not None:
            self._prev = self._last[0]
        self._last = (fit.centre, fit.normal, fit.radius)
        pol = cand.ring.polarity if cand.ring.polarity is not None else info["polarity"]
        self._polarity = pol
        if cand.ring.wall_mm is not None:
            self._wall = cand.ring.wall_mm
        elif self.model is not None and self.model.wall_mm is not None:
            self._wall = self.model.wall_mm
        self._n_prof = info["n_profiles"]
        self.last_rim_dn = (float(cand.ring.rim_dn[0]), float(cand.ring.rim_dn[1]))
        # the pair tracked from a first sight confirms it: the search's bound on the halves
        confirming = search == "track" and self._last_search == "full"
        self._last_search = search
        obs = self._observation(cand, stereo, search, confirming)
        if self._colour:
            self._colour_note(obs, cand, frames, rr)
        self._learn(cand, obs)
        if cand.identity == "single" and search == "track":
            dec = self._lip_stack.add(cand.fit.radius, cand.sigma_r, cand.ring)
            if dec is not None:
                self.model = with_wall(self.model, self._lip_stack, dec)
        self._last_ring = cand.ring
        self._last_identified = cand.identified and not any(
            st == State.INVALID for st, _ in obs.flags
        )
        # a lip placed from its inner edge (the outer one too faint) and nothing flagged:
        # the next pair tracks the inner edge first (the outer one's profiles would
        # find an arc of it, the shaded front, and drift)
        flagged = _flagged(obs)
        self._from_inner = bool(info.get("outer_from_inner"))
        self._via_inner = self._from_inner and not flagged
        if flagged:
            self._since_ring = RING_EVERY  # anything flagged: the next pair is analysed
        return [obs]

    # -------------------------------------------------------------------- the cup
    def _plausible(self, r: float, sigma_r: float) -> str | None:
        """Why a circle of radius ``r`` is not the cup (:func:`.model.implausible`)."""
        return implausible(self.model, r, sigma_r)

    def _refusal(self, cand: Candidate, search: str) -> str | None:
        """Why ``cand`` is not this cup's rim (and is not measured), or None. A lip of
        another radius found by a whole-image search while the cup was only learnt is
        a new cup: the learnt one is dropped (never a slow drift)."""
        why = self._plausible(*cand.data_radius)
        if (
            why is not None
            and search == "full"
            and self.model is not None
            and self.model.source == "learnt"
            and cand.identity == "ring"
        ):
            self.forget_cup()
            return self._plausible(*data_radius(cand.fit, cand.prior))
        if why is not None and self._inner_of_given(cand):
            return None
        return why

    def _inner_of_given(self, cand: Candidate) -> bool:
        """One edge of a lip (``single``) inside the given cup's radius by a lip's
        width (W_MIN_MM-W_MAX_MM): maybe its inner edge, whose outer partner is too
        faint for one pair (a grey rim on a grey wall). Tracked, not refused: DEGRADED
        as one edge, and the ring over several pairs (:class:`.history.LipHistory`)
        may see the lip."""
        m = self.model
        if m is None or m.source != "spec" or cand.identity != "single":
            return False
        d = float(m.radius_mm) - float(cand.data_radius[0])
        return W_MIN_MM <= d <= W_MAX_MM

    def _refused(self, cand: Candidate, why: str, search: str) -> Observation:
        obs = Observation(name=self._name, kind=NAME, note=why)
        obs.extra.update(
            search=search,
            visible_left=0.0,
            visible_right=0.0,
            radius_mm=round(float(cand.data_radius[0]), 3),
            lip=cand.identity,
        )
        obs.flag(State.INVALID, why)
        return obs

    def _learn(self, cand: Candidate, obs: Observation) -> None:
        """A confident pair (the lip's two edges seen, nothing flagged) teaches the
        cup: its radius when none is given, its wall and look in any case."""
        if cand.identity != "ring" or _flagged(obs):
            return
        m = self.model
        if m is not None and m.source == "learnt":
            return
        if m is not None and m.wall_mm is not None:
            return
        self.learner.add(cand.fit.radius, cand.sigma_r, cand.ring.wall_mm, tuple(cand.ring.rim_dn))
        learnt = self.learner.model()
        if learnt is None:
            return
        if m is None:
            self.model = learnt
        else:  # a given radius: keep it, learn the wall
            self.model = CupModel(
                m.radius_mm,
                m.radius_sigma_mm,
                wall_mm=learnt.wall_mm,
                wall_sigma_mm=learnt.wall_sigma_mm,
                rim_dn=learnt.rim_dn,
                source=m.source,
                gate_floor_mm=m.gate_floor_mm,
                info={**m.info, "wall_learnt": True},
            )

    def _prior(self) -> tuple[float, float] | None:
        """The radius prior of the fits: the given cup's; a learnt cup's only while its
        track is held (a whole-image search fits the edges alone: it may be a new cup)."""
        m = self.model
        if m is None or (m.source == "learnt" and self._searching) or self._fitting_inner:
            return None
        if m.source == "spec":
            return (m.radius_mm, m.radius_sigma_mm)
        return (m.radius_mm, max(m.radius_sigma_mm, LEARNT_PRIOR_FLOOR_MM))

    # -------------------------------------------------------------------- internals
    def _project_raw(self, stereo: Any, Xp: NDArray[np.float64]):
        """L' points (N, 3) -> raw (N, 2) left, right pixels (NaN behind a camera)."""
        return raw_pixels_k(np.ascontiguousarray(Xp, np.float64), rim_rig(stereo).cams)

    def _fit(self, sv: StackedViews, init):
        """Fit, drop outliers (an occluder's edge, a specular blob, whole arcs whose
        edges are all shifted), fit again (:func:`fit_circle_robust`). Returns the fit
        or None."""
        return fit_circle_robust(sv, init, radius_prior=self._prior())

    def _flat_sides(self, rr, c, n, r, th, curves, wall):
        """Per profile (both views stacked) the side checked flat beyond the edge: the
        lip known (``wall`` mm), the rim's top inside (-1) where its image is at least
        INSIDE_FLAT_MIN_PX wide, else neither (0): outside the outer edge is the
        background or the wall, either may be textured or printed; unknown: outside
        (+1)."""
        n_all = len(curves[0][0]) + len(curves[1][0])
        if wall is None:
            return np.ones(n_all, np.int8)
        key = (len(curves[0][0]), len(curves[1][0]), round(float(wall), 3))
        cached = self._flat_cache
        if cached is not None and cached[0] == key and self._since_ring > 0:
            return cached[1]  # (the rim's image changes little between analyses)
        _th, inner = predicted_curves(rr, c, n, r - wall, m=len(th))
        out = np.zeros(n_all, np.int8)
        i = 0
        for (q, m), (qi, _mi) in zip(curves, inner, strict=True):
            w_px = -np.einsum("ij,ij->i", qi - q, m)
            out[i : i + len(q)] = np.where(w_px >= INSIDE_FLAT_MIN_PX, FLAT_KNOWN, 0)
            i += len(q)
        self._flat_cache = (key, out)
        return out

    def _edges(self, left, right, rr, curves, band, polarity, th, flat, contrast=MIN_CONTRAST_DN):
        """:func:`.edges.edges_views` with the flat sides ``flat`` (None: outside);
        where a view then keeps less than half its profiles' edges, again without the
        check (inside: the rim's top is not flat, a bull-nose glaze, a rolled lip;
        outside: a shadow beside the cup, a textured background)."""
        if flat is None:
            flat = np.ones(len(curves[0][0]) + len(curves[1][0]), np.int8)
        sv, raw = edges_views(left, right, rr, curves, band, polarity, th, flat, contrast)
        if (flat != 0).any():
            n = [len(curves[0][0]), len(curves[1][0])]
            if any(k < FLAT_FALLBACK_SHARE * m for k, m in zip(sv.sizes, n, strict=True) if m):
                flat0 = np.zeros_like(flat)
                sv2, raw2 = edges_views(
                    left, right, rr, curves, band, polarity, th, flat0, contrast
                )
                if min(sv2.sizes) > min(sv.sizes):
                    return sv2, raw2
        return sv, raw

    def _refine(self, left, right, rr, circle, polarity=None, contrast=MIN_CONTRAST_DN):
        """Profiles around a circle (c, n, r) (±REFINE_BAND_PX; asking each arc for
        ``polarity`` (per view (POLARITY_BINS,)) if given; steps of at least
        ``contrast`` DN), then the final fit."""
        c, n, r = circle
        th, curves = predicted_curves(rr, c, n, r)
        flat = self._flat_sides(rr, c, n, r, th, curves, self._wall_known())
        sv, raw = self._edges(left, right, rr, curves, REFINE_BAND_PX, polarity, th, flat, contrast)
        if min(sv.sizes) < 6:
            return None
        fit2 = self._fit(sv, (c, n, r))
        if fit2 is None:
            return None
        info = rim_info(fit2, raw, th)
        info["edges_used"] = (sv, raw, th)
        return fit2, info

    def _settle(self, left, right, rr, fit: RimFit, info) -> Candidate | None:
        """Which edge ``fit`` is (:func:`.ring.ring_evidence`); moved to the outer
        edge (refitted there) when the ring or the cup model says it is another."""
        ring = ring_evidence(
            left, right, rr, fit.centre, fit.normal, fit.radius, wall_hint=self._wall_known()
        )
        if not self._searching:  # (a whole-image search has no track: no earlier pairs)
            ring = self._ring_hist.evidence(left, right, rr, fit, ring, self._wall_known())
        if ring.kind == "single" and self._frames is not None:
            # the lip's other edge in colour (a rim top of its inside's luma)
            ring = ring_in_chroma(ring, self._frames, rr, fit.centre, fit.normal, fit.radius)
        move = None
        if ring.kind == "ring" and abs(ring.outer_mm or 0.0) > SETTLE_MM:
            move = ring.outer_mm
        elif ring.kind != "ring" and self._is_inner(fit):
            move = self.model.wall_mm  # type: ignore[union-attr]
        if move is not None:
            inner_fit, inner_info, inner_ring = fit, info, ring
            out = None
            circle = (fit.centre, fit.normal, fit.radius + move)
            pol = ring.polarity if ring.kind == "ring" else None
            # a weak outer edge (a grey rim against a grey wall) is sought with a lower
            # step: the ring said where it is
            weak = max(WEAK_CONTRAST_DN, WEAK_K_NOISE * max(ring.info.get("noise", (0, 0))))
            for _ in range(2):
                out = self._refine(left, right, rr, circle, pol)
                if out is None or min(out[1]["visible"]) < GOOD_VISIBLE:
                    out2 = self._refine(left, right, rr, circle, pol, contrast=weak)
                    if out2 is not None and (out is None or out2[1]["edges"] > out[1]["edges"]):
                        out = out2
                if out is None:
                    break
                circle = (out[0].centre, out[0].normal, out[0].radius)
            if out is None or min(out[1]["visible"]) < MIN_VISIBLE:
                # the outer edge too faint for the profiles (a grey or red rim against a
                # wall of its grey): the lip's ring, with its inner edge fitted and both
                # edges seen by the ring analysis, places it
                if inner_ring.kind != "ring" or inner_ring.inner_mm is None:
                    return None
                if abs(inner_ring.inner_mm) > SETTLE_MM:
                    return None
                return self._outer_from_inner(inner_fit, inner_info, inner_ring)
            fit, info = out
            ring = ring_evidence(
                left, right, rr, fit.centre, fit.normal, fit.radius, wall_hint=self._wall_known()
            )
            if ring.kind == "ring" and abs(ring.outer_mm or 0.0) > SETTLE_MM:
                return None
        guided = self._guided(left, right, rr, fit, ring)
        if guided is not None:
            ring2 = ring_evidence(
                left, right, rr, guided[0].centre, guided[0].normal, guided[0].radius,
                wall_hint=self._wall_known(),
            )  # fmt: skip
            # (kept only if the ring still sees the outer edge there)
            if ring2.kind == "ring" and abs(ring2.outer_mm or 0.0) <= SETTLE_MM:
                (fit, info), ring = guided, ring2
        masked = self._mask_by_ring(fit, info, ring)
        if masked is not None:
            fit, info = masked
        identity = self._identity(fit, ring)
        return Candidate(fit, info, ring, identity, self._prior())

    def _guided(self, left, right, rr, fit: RimFit, ring: RingEvidence):
        """Where the ring's outer edge, line by line (:attr:`.ring.RingEvidence.outer_at`:
        the first step outward from the rim's top), is not on the fitted circle (the
        fit took a band printed below the rim on an arc, a rolled lip's underside, a
        highlight), the profiles are laid on those positions (±GUIDE_BAND_PX) and the
        fit repeated; None when the fit is on them."""
        if ring.outer_at is None or (ring.outer_mm is None and ring.kind == "ring"):
            return None
        ref = ring.outer_mm if ring.outer_mm is not None else (ring.here_mm or 0.0)
        off = False
        for d in ring.outer_at:
            ok = np.isfinite(d)
            if ok.sum() >= 8 and np.mean(np.abs(d[ok] - ref) > GUIDE_MM) >= GUIDE_SHARE:
                off = True
        if not off:
            return None
        c, n, r = fit.centre, fit.normal, fit.radius
        th, curves = predicted_curves(rr, c, n, r)
        a, b = plane_basis(n)
        u = np.cos(th)[:, None] * a + np.sin(th)[:, None] * b
        line = RingEvidence.line_of(th, len(ring.outer_at[0]))
        guided = []
        for v, (_q, m) in enumerate(curves):
            d = ring.outer_at[v][line]
            X = c + (r + np.where(np.isfinite(d), d, np.nan))[:, None] * u
            qv = raw_pixels_k(np.ascontiguousarray(X), rr.cams)[v]
            guided.append((qv, m))
        flat = self._flat_sides(rr, c, n, r, th, curves, ring.wall_mm or self._wall_known())
        sv, raw = self._edges(left, right, rr, guided, GUIDE_BAND_PX, ring.polarity, th, flat)
        if min(sv.sizes) < 12:
            return None
        fit2 = self._fit(sv, (c, n, r + ref))
        if fit2 is None or fit2.rms_px > MAX_RESIDUAL_PX:
            return None
        info = rim_info(fit2, raw, th)
        info["edges_used"] = (sv, raw, th)
        info["guided"] = True
        return fit2, info

    def _outer_from_inner(self, fit: RimFit, info, ring: RingEvidence) -> Candidate:
        """The lip's outer edge from its fitted inner edge and the width the ring
        analysis measured between them: the circle of radius r + w in the inner edge's
        plane, the radius' variance grown by the width's (OUTER_FROM_INNER_SIGMA_MM:
        the ring's 0.2 mm samples)."""
        w = float(ring.wall_mm or 0.0)  # (a ring: its wall is known)
        cov6 = fit.cov6.copy()
        cov6[5, 5] += OUTER_FROM_INNER_SIGMA_MM**2
        outer = RimFit(
            centre=fit.centre,
            normal=fit.normal,
            radius=float(fit.radius + w),
            cov6=cov6,
            residuals_px=fit.residuals_px,
            theta=fit.theta,
            sigma_edge_px=fit.sigma_edge_px,
            rms_px=fit.rms_px,
            iterations=fit.iterations,
        )
        ring2 = RingEvidence(
            kind="ring", outer_mm=0.0, inner_mm=-w, wall_mm=w, here_mm=0.0,
            edges=ring.edges, rim_dn=ring.rim_dn, polarity=ring.polarity,
            back_seen=ring.back_seen, present=None, outer_at=None,
            inner_polarity=ring.inner_polarity, lines=ring.lines,
            info={**ring.info, "outer_from_inner": True},
        )  # fmt: skip
        info2 = {**info, "outer_from_inner": True}
        info2.pop("centre_raw", None)
        if "halves" not in info2:
            info2["halves"] = self._inner_halves(fit, info, ring)
        # (the inner edge was fitted with no radius prior: its radius is the edges' own)
        return Candidate(outer, info2, ring2, "ring", None)

    def _mask_by_ring(self, fit: RimFit, info, ring: RingEvidence):
        """Both views together: an edge the fit used on a radial line where that view
        shows no step at the lip's outer edge (:attr:`.ring.RingEvidence.present`) is
        another edge (a band printed below the rim, a rolled lip's lower side, a
        highlight): those are dropped and the fit repeated (None: nothing to drop)."""
        used = info.get("edges_used")
        if ring.present is None or used is None or ring.kind not in ("ring", "single"):
            return None
        if abs(ring.here_mm or 0.0) > SETTLE_MM:
            return None
        sv, raw, th = used
        keep = np.ones(len(sv.u), bool)
        for v in range(sv.nv):
            sel = sv.view == v
            th_v = ray_angles(sv.Ps[v], sv.u[sel], fit.centre, fit.normal)
            keep[sel] = ring.present[v][ring.line_of(th_v)]
        dropped = int((~keep).sum())
        if dropped <= max(2, 0.03 * len(keep)):
            return None
        sub = sv.subset(keep)
        if min(sub.sizes) < 12:
            return None
        fit2 = self._fit(sub, (fit.centre, fit.normal, fit.radius))
        if fit2 is None:
            return None
        info2 = rim_info(fit2, raw, th)
        info2["masked_edges"] = dropped
        info2["edges_used"] = (sub, raw, th)
        return fit2, info2

    def _wall_known(self) -> float | None:
        """The lip's width when the edge tracked is known to be its outer one (the
        last pair's ring, or the cup model), else None."""
        if self._wall is not None:
            return self._wall
        m = self.model
        return None if m is None else m.wall_mm

    def _is_inner(self, fit: RimFit) -> bool:
        m = self.model
        r, s = data_radius(fit, self._prior())
        return m is not None and m.wall_mm is not None and m.is_inner_edge(r, s)

    def _identity(self, fit: RimFit, ring: RingEvidence) -> str:
        if ring.kind == "ring":
            # the lip's two edges seen, and the fit on the outer one
            return "ring" if abs(ring.outer_mm or 0.0) <= SETTLE_MM else "many"
        m = self.model
        if m is not None and m.wall_mm is not None:
            r, s = data_radius(fit, self._prior())
            if abs(r - m.radius_mm) <= min(m.gate_mm(s), MODEL_ID_SHARE * m.wall_mm):
                return "model"
        return ring.kind

    def _observation(
        self, cand: Candidate, stereo, search: str, confirming: bool = False
    ) -> Observation:
        fit, info, ring = cand.fit, cand.info, cand.ring
        rr = rim_rig(stereo)
        # σ that covers the model: when the near and far halves of the rim tell
        # circles further apart than their σ, σ grows by that ratio (Birge's)
        # (on every pair, the ones the cup model carried too: at 6 fps a clear cup's
        # halves went from agreeing to 4σ apart within 8 pairs)
        halves = info["halves"] if "halves" in info else self._halves(cand)
        self._halves_last = halves
        hv = None if halves is None else halves[0]
        cov6 = fit.cov6 * max(1.0, hv) if hv is not None else fit.cov6
        if hv is not None and hv > HALVES_GROSS:
            self._lip_suspect = True  # this cup's lip is not one flat circle
            self._agree = 0
        elif self._lip_suspect:
            # a suspect lip is trusted again only after SUSPECT_AGREE_PAIRS pairs in a row
            # whose halves agree (a clear cup's halves agree now and then by chance)
            self._agree = self._agree + 1 if hv is not None and hv <= HALVES_SUSPECT else 0
        cL, nL, cov7, rl, rrect, sigma_px, _sig_c = circle_to_frame_l_k(
            fit.centre, fit.normal, fit.cov6, rr.cams[0], rr.Ps, stereo.f_px,
            stereo.baseline_mm, COLOUR_EDGE_BIAS_PX if self._colour else EDGE_BIAS_PX,
        )  # fmt: skip
        if hv is not None and hv > 1.0:
            # Birge's ratio on the whole covariance, the systematic edge floor included:
            # the halves tell circles further apart than the edge noise allows, an error
            # of the model the floor was meant to cover (a clear cup's lip: 0.3-0.4 mm
            # off at 4σ of the floor alone with the halves at 3-7)
            cov7 = cov7 * hv
            sigma_px = sigma_px * np.sqrt(hv)
        circle = Circle3D(centre=cL, normal=nL, radius=float(fit.radius), cov=cov7)
        ql, qr = info.get("centre_raw") or self._project_raw(stereo, fit.centre[None])
        obs = Observation(
            name=self._name,
            kind=NAME,
            left_px=ql[0],
            right_px=qr[0],
            rect_left=rl,
            rect_right=rrect,
            circle=circle,
            sigma_px=float(sigma_px),
        )
        vl, vr = info["visible"]
        m = self.model
        obs.extra.update(
            visible_left=round(float(vl), 3),
            visible_right=round(float(vr), 3),
            gap_deg_left=round(float(info["gap_deg"][0]), 1),
            gap_deg_right=round(float(info["gap_deg"][1]), 1),
            residual_px=round(float(fit.rms_px), 4),
            sigma_edge_px=round(float(fit.sigma_edge_px), 4),
            radius_mm=round(float(fit.radius), 3),
            edges=info["edges"],
            search=search,
            lip=cand.identity,
            halves=None if hv is None else round(hv, 2),
            wall_mm=None if ring.wall_mm is None else round(float(ring.wall_mm), 2),
            cup=None if m is None else m.source,
            cup_radius_mm=None if m is None else round(float(m.radius_mm), 2),
        )
        flags, smooth = rim_flags(
            fit, info, ring, cov6, hv, search=search, identified=cand.identified,
            lip_suspect=self._lip_suspect, agree=self._agree, confirming=confirming,
            marks=obs.extra,
        )  # fmt: skip
        obs.extra["systematic_px"] = None if smooth is None else round(smooth, 3)
        if info.get("unmerged"):  # (edges dropped where the lip's two merge: .narrow)
            obs.extra["unmerged"] = info["unmerged"]
        if info.get("far_half"):  # (placed by its far half: the track treats it as flagged)
            obs.extra["far_half"] = "coaxial" if "coaxial" in info else "alone"
        if "learnt_radius" in info:  # (a given cup's rim decided by its learnt radius)
            obs.extra["learnt_radius"] = info["learnt_radius"]
        for state, why in flags:
            obs.flag(state, why)
        return obs


def _flagged(obs: Observation) -> bool:
    """Flagged for what the pair's evidence says (first sight says nothing about it: a
    whole-image search's pair is analysed and teaches the cup as any other); a colour
    lip whose luma shows marks on its top (``luma_marks``, :func:`.colour.luma_within_lip`)
    counts as flagged for the track, its reading unflagged; so does a lip placed by its
    far half (``far_half``: the next pair is analysed as after a flagged one)."""
    return (
        any(why != FIRST_SIGHT for _, why in obs.flags)
        or "luma_marks" in obs.extra
        or "partial_arc" in obs.extra  # (a partial rim VALID by its σ: verdict.rim_flags)
        or "far_half" in obs.extra
    )


def warm_cup_rim_kernels() -> None:
    """Compile the target's kernels (:func:`stereodist.jit.warm`) on a small synthetic
    pair, a bright square's outline tracked (called when a target is built, before a
    source starts; later processes load numba's cache)."""
    global _warm_done
    warm_kernels()
    if _warm_done:
        return
    from types import SimpleNamespace

    K = np.array([[300.0, 0, 40], [0, 300, 30], [0, 0, 1]])
    d = np.zeros(14)
    d[0] = -0.3
    lens = np.array(lens_vector(SimpleNamespace(K=K, dist=d)))
    cams = (np.eye(3), np.eye(3), np.array([-60.0, 0, 0]), lens, lens)
    P = np.array([[300.0, 0, 40, 0], [0, 300, 30, 0], [0, 0, 1, 0]])
    P2 = P.copy()
    P2[0, 3] = -300.0 * 60
    flat = np.zeros((86 * 66, 2))
    tabs = (flat, flat, np.array([-3.0, -3, 66, 86]), np.array([-3.0, -3, 66, 86]))
    rr = RimRig(tables=None, cams=cams, Ps=np.stack([P, P2]), tabs=tabs)
    img = np.zeros((60, 80), np.uint8)
    img[20:40, 30:50] = 200
    polarity = (np.ones(POLARITY_BINS, np.int8),) * 2
    c, n = np.array([0.0, 0, 600]), np.array([0.0, 0, -1])
    th, curves = predicted_curves(rr, c, n, 20.0)
    sv, raw = edges_views(img, img, rr, curves, 4.0, polarity, th)
    warm(fit_outliers_k, sv.u, sv.g, sv.view, sv.Ps, c, n, 20.0, True, 20.0, 0.5)
    fit = fit_circle_robust(sv, (c, n, 20.0))
    if fit is not None:
        rim_info(fit, raw, th)
    ring_evidence(img, img, rr, c, n, 20.0)
    ok = raw[0][1]
    warm(shift_k, c, n, 20.0, th, cams, *curves[0], *curves[1], ok, ok)
    warm(table_lookup_k, flat, 86, -3.0, -3.0, np.zeros((1, 2)))
    warm(raw_pixels_k, np.zeros((1, 3)), cams)
    warm(circle_to_frame_l_k, c, n, np.eye(6), np.eye(3), rr.Ps, 300.0, 60.0, EDGE_BIAS_PX)
    curve_normals(curves[0][0])
    warm_ring_kernels()
    warm_primitive_kernels()  # (the distance of the rim to a point)
    _warm_done = True


_warm_done = False
