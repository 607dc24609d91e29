"""The mouth from face landmarks in both views: ``--targets face-mouth``.

MediaPipe's own models (Apache-2.0, installed by ``stereodist models install``, see
:mod:`stereodist.models`) run in OpenCV (:mod:`stereodist.targets.face_landmarks`):

1. **Face crop, tracked** (:mod:`stereodist.targets.face_track`): each view carries
   the crop of the last pair's landmarks (the detector only without one, or when the
   face presence on it drops); a view whose face did not change since the model last
   ran on it (its pixels inside the face, block-averaged) reuses that run.
2. **Landmarks** (468 points) in each raw view; the eight lip points :data:`MOUTH`
   (outer and inner midline, outer and inner corners).
3. **Depth from the images, not the model** (:mod:`stereodist.targets.face_depth`).
   Each lip point's disparity is measured by NCC along its rectified row, both ways;
   so are 30 reference points on the face around the mouth. The mouth centre is
   where the lips meet: the mean of the inner midline lip points :data:`MOUTH_CENTRE`.
4. **Visibility by depth continuity.** The landmark model invents lips under
   occlusion (a cup in front still gives 0.99 face presence). A smooth surface is
   fitted to the reference points' matched disparities; a lip point is *seen* when its
   match is good (NCC peak >= ``min_ncc``) and its depth is within ``tol_mm`` of that
   surface; matched from both views, the two must agree (``LR_TOL_PX`` or 3 σ);
   matched from one view only, its peak must reach ``ONE_VIEW_NCC``. Fewer than ``min_visible`` of the lip points seen, or a face around the
   mouth that is not one smooth surface: ``(DEGRADED, "mouth:<name>: lips not
   visible ...")``.
5. **Each lip point's σ is its method's.** Seen: the matched disparity, σ
   ``sigma_ncc_px``. Not seen, face surface known: the surface's depth at the point,
   σ ``RELIEF_MM`` (how far real lips stand off a smooth surface through the face
   around them) with the fit's own rms. Neither: the landmarks' disparity corrected by
   the median matched-minus-landmark offset of the reference points, σ their measured
   spread. The mouth centre's depth σ is the mean of its two points' (their errors
   are not independent). Its lateral σ: where on the face the model puts the mouth, a
   per-view ``SIGMA0_CROP_PX + SIGMA_YAW_CROP_PX sin²(yaw)`` pixels of the 192 px crop
   scaled to the image, as a displacement along the face's surface.
6. **Tilt and yaw** of the face against the viewing direction of the mouth from the
   rig's midline (the midpoint of the two optical centres), from the fitted surface's
   normal at the mouth.
7. **The mouth's state**: ``mouth_open_mm``, the inner-lip gap measured in both
   images (:mod:`stereodist.targets.face_open`; each view's edges cut with the face's
   tangent plane at the mouth); the two views must agree (``GAP_AGREE_MM`` or 3 σ),
   else it is unknown (``extra["gap_from"]``: ``views disagree ...``); with no opening
   in either view the landmarks' own gap (13-14), σ ``GAP_SIGMA_CROP_PX`` crop pixels
   per view (:func:`_mouth_gap`); the tangent plane's pitch error in the σ; and
   ``open`` / ``closed`` with hysteresis (open at >= ``OPEN_MM``, closed at <=
   ``CLOSED_MM``, else unchanged; unknown while the lips are not seen). They are
   top-level fields of the measurement message (``Observation.message``).

Flags (reason prefix ``mouth:``): ``mouth:<name>: lips not visible (...)``. A face not
found in a view gives no observation (``note`` says which view). ``extra`` carries the
face presence per view, the tilt and yaw, the share of lip points seen, how each lip
point's depth was found, the lip points' depth against the surface, the surface's
rms, the crop size and the lip points (mm).

SYNOPSIS
    >>> len(MOUTH), MOUTH_CENTRE, OPEN_MM > CLOSED_MM
    (8, (13, 14), True)
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from stereodist.targets.base import DEGRADED, ImageNeeds, Observation, register
from stereodist.targets.face_depth import (
    FAR,
    NEAR,
    REFERENCE,
    SLANT_CLIP,
    Continuity,
    RectMaps,
    continuity,
    match_points,
    surface_slope,
)
from stereodist.targets.face_landmarks import LM_SIZE, FaceCrop, FaceModels
from stereodist.targets.face_open import (
    MouthState,
    gap_on_plane,
    gap_pitch_sigma,
    measure_opening,
)
from stereodist.targets.face_small import median
from stereodist.targets.face_track import FaceTracker

# Lip landmarks of MediaPipe's FaceMesh: upper/lower lip outer midline (0, 17), inner
# midline (13, 14), outer corners (61, 291), inner corners (78, 308). Symmetric, so
# their mean is on the face's midline between the lips.
MOUTH = (0, 13, 14, 17, 61, 78, 291, 308)
# the mouth centre: where the lips meet, the mean of the inner midline points (13, 14)
# on the face's midline. The mean of all four midline points (0, 13, 14, 17) was the
# centre before 24 Dec: at a steep view (the drinking scene, 56-63°) the model puts
# the lower lip's outer point 17 on the chin (9 px below the lip's edge), which moved
# that centre 4 px down the face, ~5 mm along the line of sight; the inner points
# stayed within 0.1 px of the hand-marked mouth there
MOUTH_CENTRE = (13, 14)
CENTRE_AT = [MOUTH.index(i) for i in MOUTH_CENTRE]  # their positions in MOUTH
LIPS_AND_REFERENCE = np.array(MOUTH + REFERENCE)  # the landmarks matched each pair
INNER = (1, 2)  # positions of 13 (upper inner) and 14 (lower inner) in MOUTH
# the landmark model's per-view error, in pixels of its 192x192 crop:
# SIGMA0_CROP_PX + SIGMA_YAW_CROP_PX * sin(yaw)² (fitted on the accuracy grid, docs/mouth.md)
SIGMA0_CROP_PX = 2.2
SIGMA_YAW_CROP_PX = 14.0
SIGMA_NCC_PX = 0.3  # disparity σ of a stereo-matched lip point (px) ...
# ... and what a slant leaves: SLANT_SIGMA x the disparity's slope (px per px; 0.6 at
# the drinking scene's 60° view) for a patch sampled along the slant (the refined
# pass), UNSLANTED_SIGMA x it for the first pass's square patches (kept where the
# refined surface does not hold together). Measured against the generator's exact
# depth (docs/mouth.md, "The lips' depth σ"): slanted, the mouth centre's points
# 13/14 were at most 0.3 px + 0.76 x the slope off; square, 2.3 px at 0.63 (the
# astronaut on a plane at 55°/-10°, 140 mm), where 2.5 x the slope was set from. A
# slope beyond the patches' slant (face_depth.SLANT_CLIP) adds the square patches' term
# for the rest
SLANT_SIGMA = 1.0
UNSLANTED_SIGMA = 2.5
LR_SLANT = 2.5  # the two views' matches agree within 3 x hypot(σ, LR_SLANT x slope)
RELIEF_MM = 2.5  # depth σ of a lip point taken from the face's surface around the mouth
TOL_MM = 5.0  # a lip point is seen within this of the face's surface (mm)
GAP_SIGMA_PX = 1.0  # per-view σ of the inner-lip gap measured in the image, px
GAP_SIGMA_CROP_PX = 1.5  # ... of the landmarks' gap (no opening seen), crop pixels
GAP_PITCH_RAD = math.radians(4.0)  # the tangent plane's normal: its pitch error's σ
GAP_AGREE_MM = 2.0  # the two views' gaps agree within this (mm) or 3 of their σ
OPEN_MM = 8.0  # the mouth turns "open" at this inner-lip gap or more ...
CLOSED_MM = 5.0  # ... and "closed" at this or less (hysteresis between)
STATE_FORGET_PAIRS = 15  # the state is forgotten after this many pairs without a reading
SEEN_FORGET_PAIRS = 60  # the last seen lips are forgotten after this many pairs
LR_TOL_PX = 1.0  # the two views' matches of a lip point agree within this (px) or 3 σ
ONE_VIEW_NCC = 0.95  # the least NCC peak of a lip point matched from one view only
# the mouth centre's move on the face (against the cheekbones and brows, UPPER, in the
# image) per pair the check believes (mm): the landmark model puts lips on an occluder
# that covers them (a hand 3 mm in front: 6.6-7.0 mm up the face; clean pairs 0.04-4.3)
SHIFT_MM = 5.0
FACE_STEP_MM = 5.0  # the face's depth change per pair the jump check believes
MOUTH_FIELDS = ("mouth_open_mm", "mouth_open_sigma_mm", "mouth_state")


def _radius(scale: float, k: float, lo: int, hi: int) -> int:
    return min(max(round(k * scale), lo), hi)


@register(
    "face-mouth",
    syntax="face-mouth",
    help="the mouth centre from face landmarks in both views (needs 'stereodist models install')",
)
class FaceMouthTarget:
    """Live target: the landmark mouth centre (module docstring).

    ARGUMENTS
        name: target name. models_dir: the model folder (default: the user cache).
        min_presence: face presence below this on a carried crop runs the detector.
        min_visible: share of the lip points the images must confirm.
        min_ncc: the least NCC peak of a match that counts.
        tol_mm: a lip point within this of the face's surface is seen.
        sigma_ncc_px: disparity σ of a matched point. reuse_still: a view whose face
        did not change since the model last ran on it reuses that run
        (:mod:`stereodist.targets.face_track`).
    """

    kind: ClassVar[str] = "face-mouth"
    image_needs: ImageNeeds = "colour"  # MediaPipe's landmarks run on the BGR image

    def __init__(
        self,
        *,
        name: str = "face-mouth",
        models_dir: str | None = None,
        min_presence: float = 0.5,
        min_visible: float = 0.75,
        min_ncc: float = 0.8,
        tol_mm: float = TOL_MM,
        sigma_ncc_px: float = SIGMA_NCC_PX,
        reuse_still: bool = True,
    ) -> None:
        from stereodist.targets.face_fit_kernels import warm_kernels as warm_fit
        from stereodist.targets.face_mouth_kernels import warm_kernels

        self.name = name
        self.names: tuple[str, ...] = (name,)
        self.min_presence = float(min_presence)
        self.tracker = FaceTracker(
            FaceModels(models_dir), min_presence=self.min_presence, reuse_still=reuse_still
        )
        self.min_visible = float(min_visible)
        self.min_ncc = float(min_ncc)
        self.tol_mm = float(tol_mm)
        self.sigma_ncc_px = float(sigma_ncc_px)
        self.stats = self.tracker.stats
        self._maps: RectMaps | None = None
        self._maps_for: Any = None
        # the last pair's face surface (disparity surface, the lips' mean rectified
        # pixel, the landmarks' median lip disparity, the crop's scale), or None
        self._track: tuple[Any, NDArray[np.float64], float, float] | None = None
        # the last pair where the lips were seen: the matched disparities of the lips
        # and the references (left view; NaN: not matched), the crop scale, pairs since
        self._seen: tuple[NDArray[np.float64], float, int] | None = None
        # ... and there the mouth centre's and the UPPER references' landmarks
        # (rectified px, the two views' mean)
        self._seen_px: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self.state = MouthState(
            open_mm=OPEN_MM, closed_mm=CLOSED_MM, forget_pairs=STATE_FORGET_PAIRS
        )
        warm_kernels()
        warm_fit()

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> FaceMouthTarget:
        """``face-mouth`` (no argument); option ``models_dir``."""
        from stereodist.errors import InputError

        if arg:
            raise InputError(f"--targets face-mouth:{arg}: face-mouth takes no argument")
        return cls(models_dir=options.get("models_dir"))

    def reset(self) -> None:
        self.tracker.reset()
        self._track = None
        self._seen = None
        self._seen_px = None

    @property
    def models(self) -> FaceModels:
        """The face models (:class:`~stereodist.targets.face_landmarks.FaceModels`)."""
        return self.tracker.models

    @models.setter
    def models(self, models: FaceModels) -> None:
        self.tracker.models = models

    @property
    def crops(self) -> dict[str, FaceCrop | None]:
        """The face crop each view carries to the next pair (None: none yet)."""
        return dict(self.tracker.crops)

    @property
    def mouth_state(self) -> str | None:
        """The hysteresis state (``"open"``, ``"closed"`` or None) as last updated."""
        return self.state.state

    def _refine(
        self,
        v: _Views,
        guide: Any,
        d_typ: float,
        mm_per_px: float,
        *,
        extra_px: float = 0.0,
    ) -> tuple[Continuity, Any, Any, Any]:
        """Pass 2: the lips and references matched again where ``guide`` (a disparity
        surface) puts them, each patch sampled along its slant
        (:func:`~stereodist.targets.face_depth.match_points`), in a window no wider
        than the visibility tolerance (plus ``extra_px``); the lips also right to left.
        Returns ``(continuity, lips left, lips right or None when the left view saw
        every lip point, references)``."""
        n = len(v.rl)
        pts = np.concatenate([v.rl, v.ref])
        k = len(pts)
        rr = v.rr
        w_on = max(self.tol_mm / mm_per_px + 3.0, 3.0 + 0.05 * d_typ) + extra_px
        # the guide at the lips and references, and at the right lips' left x (each
        # surface call serves both views' points: the same numbers, fewer calls)
        g = guide.predict(np.r_[pts[:, 0], rr[:, 0] + d_typ], np.r_[pts[:, 1], rr[:, 1]])
        xr_l = rr[:, 0] + g[k:]  # right points, left x
        slope = surface_slope(guide, np.r_[pts[:, 0], xr_l], np.r_[pts[:, 1], rr[:, 1]])
        m2 = match_points(
            v.gl, v.gr, v.maps, "left", pts, g[:k],
            radius=v.radius, window_px=w_on, slope=slope[:k],
        )  # fmt: skip
        mA, mR = m2.part(slice(0, n)), m2.part(slice(n, None))
        cont = continuity(mR, mA, mm_per_px=mm_per_px, min_ncc=self.min_ncc)
        # the right view's lip patches too: a lip point hidden from one camera only,
        # and the two views' matches checked against each other (a patch that holds
        # an occluder's edge matches off; the other view's patch, seen past the
        # occluder at another angle, does not agree)
        mB = match_points(
            v.gr, v.gl, v.maps, "right", rr, guide.predict(xr_l, rr[:, 1]),
            radius=v.radius, window_px=w_on, slope=slope[k:],
        )  # fmt: skip
        return cont, mA, mB, mR

    def _off_last_seen(
        self, d_all: NDArray[np.float64], scale: float, mm_per_px: float
    ) -> NDArray[np.float64] | None:
        """Each lip point's matched depth change since the last pair where the lips
        were seen, less the face's own, mm (None: no recent seen pair, or the face's
        size changed > 10 % with its references' disparity in the same ratio: a move). ``d_all``: this pair's matched disparities of the lips
        and the references (NaN: not matched). The face's change: the median change of
        the references above the mouth (FAR, UPPER), else the farther third of all
        references' changes (an occluder is in front: its points' disparity grows)."""
        if self._seen is None:
            return None
        d0, sc0, age = self._seen
        n = len(MOUTH)
        if abs(scale / sc0 - 1) > 0.1:
            # the face's size changed: a move in depth changes the references'
            # disparity likewise (then there is no history to compare with);
            # a crop that changed while the face's disparity did not is the model's
            # reaction to something in front (a hand 20 mm in front at 120 mm after a
            # steady track shrank the crop by 12 %: the check was skipped and the hand
            # read VALID 23.7 mm off)
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = d_all[n:] / d0[n:]
            ratio = ratio[np.isfinite(ratio)]
            # (the same direction and at least half the crop's change, in log ratio:
            # disparity carries the rectification's offset, so not the exact ratio)
            ls = math.log(scale / sc0)
            med = median(ratio) if len(ratio) >= 3 else math.nan
            ld = math.log(med) if med > 0 else ls
            if ld * ls > 0 and abs(ld) >= 0.5 * abs(ls):
                return None
        c = d_all - d0
        ref_c = c[n:]
        upper = ref_c[len(NEAR) :]
        upper = upper[np.isfinite(upper)]
        if len(upper) >= 3:
            face = median(upper)
        else:
            allc = ref_c[np.isfinite(ref_c)]
            if len(allc) < 3:
                return None
            face = float(np.percentile(allc, 33))
        # a face does not jump: more than FACE_STEP_MM per pair is an occluder that
        # covers every reference in view (the face's own change is then taken as 0)
        if abs(face) * mm_per_px > FACE_STEP_MM * (age + 1):
            face = 0.0
        return -(c[:n] - face) * mm_per_px

    def _no_reading(self, o: Observation) -> list[Observation]:
        self._track = None
        self.state.update(None)
        o.message.update(dict.fromkeys(MOUTH_FIELDS))
        return [o]

    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: Any
    ) -> list[Observation]:
        """One observation: the mouth centre with its covariance, or why not."""
        o = Observation(self.name, kind=self.kind)
        # grey once per view (the matches look at luminance only; the still-face test)
        gl, gr = _grey(left), _grey(right)
        tr = self.tracker
        pl, pres_l = tr.landmarks(left, "left", tr.crops["right"], gl)
        pr, pres_r = tr.landmarks(right, "right", tr.crops["left"], gr)
        o.extra["presence"] = [round(pres_l, 3), round(pres_r, 3)]
        if pl is None or pr is None:
            o.note = f"no face in the {'left' if pl is None else 'right'} view"
            return self._no_reading(o)
        rl_all = stereo.rectify_left(pl[LIPS_AND_REFERENCE])
        rr_all = stereo.rectify_right(pr[LIPS_AND_REFERENCE])
        n = len(MOUTH)
        rl, rr = rl_all[:n], rr_all[:n]
        d_lm_all = rl_all[:, 0] - rr_all[:, 0]
        d_lm = d_lm_all[:n]
        if not (np.all(np.isfinite(d_lm)) and np.all(d_lm > 0)):
            o.note = "lip landmarks do not triangulate in front of the rig"
            return self._no_reading(o)
        crops = [c for c in (tr.crops["left"], tr.crops["right"]) if c is not None]
        scale = sum(c.size for c in crops) / len(crops) / LM_SIZE  # raw px per crop px
        if self._maps_for is not stereo:
            self._maps, self._maps_for = RectMaps(stereo), stereo
        maps = self._maps
        assert maps is not None
        f, B = stereo.f_px, stereo.baseline_mm
        r_lip = _radius(scale, 3.0, 5, 12)
        vw = _Views(gl, gr, maps, rl, rr, rl_all[n:], r_lip)
        lip_c = rl.mean(0)
        d_lm_c = median(d_lm)
        cont = mA = mB = mR = None
        last = self._track
        if last is not None and abs(scale / last[3] - 1) < 0.1:
            # tracked: last pair's surface, moved with the lips in the image and in
            # disparity (the landmarks' own change), guides the refined pass at once
            guide = _Moved(last[0], lip_c - last[1], d_lm_c - last[2])
            d_typ = median(guide.predict(rl[:, 0], rl[:, 1]))
            mm_per_px = f * B / max(d_typ, 1e-3) ** 2
            got = self._refine(vw, guide, d_typ, mm_per_px, extra_px=2.0)
            if got[0].continuous:
                cont, mA, mB, mR = got
        if cont is None:
            # pass 1: the lips along a window around the landmarks' disparity (off by up
            # to ~10 crop px: their idea of a face's relief), then the references around
            # the lips' matched disparity (the face around the mouth is within ~15 % of
            # its depth); the first surface
            w_lip = 8.0 + 8.0 * scale
            mA = match_points(gl, gr, maps, "left", rl, d_lm, radius=r_lip, window_px=w_lip)
            good = mA.d[(mA.peak >= self.min_ncc) & np.isfinite(mA.d)]
            d_typ = median(good) if len(good) else median(d_lm)
            mR = match_points(
                gl, gr, maps, "left", rl_all[n:], np.full(len(REFERENCE), d_typ),
                radius=_radius(scale, 2.0, 4, 7), window_px=6.0 + 0.15 * d_typ,
            )  # fmt: skip
            mm_per_px = f * B / max(d_typ, 1e-3) ** 2
            cont = continuity(mR, mA, mm_per_px=mm_per_px, min_ncc=self.min_ncc)
            if cont.surface is not None:
                got = self._refine(vw, cont.surface, d_typ, mm_per_px)
                # the second pass refines the first; where it does not hold together
                # (too few references in view, close up) the first stands. A first
                # surface that does not hold together is refined too: at a steep
                # slant (60° on the drinking scene) the first pass's unslanted patches
                # scatter the references, the slanted ones of the second do not
                if got[0].continuous:
                    cont, mA, mB, mR = got
        assert cont is not None and mA is not None and mR is not None
        self._track = (
            (cont.surface, lip_c, d_lm_c, scale)
            if cont.continuous and cont.surface is not None
            else None
        )
        okA = (mA.peak >= self.min_ncc) & (np.abs(cont.residual_mm) <= self.tol_mm)
        # the surface's disparity at the left lip patches and at the right ones carried
        # to the left view, once for the checks below (None: no surface)
        sA = sB = None
        if cont.surface is not None:
            sA = cont.surface.predict(mA.x, mA.y)
            if mB is not None:
                sB = cont.surface.predict(mB.x + mB.d, mB.y)
        if mB is not None:
            resB = _residual_other_view(mB, sB, mm_per_px)
            okB = (mB.peak >= self.min_ncc) & (np.abs(resB) <= self.tol_mm)
            # both views matched: they must agree once carried to one point along the
            # surface (the disparity less the surface's at each view's patch centre)
            lr = _lr_disagreement(mA, mB, sA, sB)
            o.extra["lips_lr_px"] = np.round(np.nan_to_num(lr, nan=99.0), 2)
            # (within 1.5 px, or 3 of a slanted match's σ: the slant compensation's
            # residual differs between the two views' patches)
            tol = np.full(n, LR_TOL_PX)
            if cont.surface is not None:
                sl = np.hypot(*surface_slope(cont.surface, mA.x, mA.y).T)
                tol = np.maximum(tol, 3.0 * np.hypot(self.sigma_ncc_px, LR_SLANT * sl))
            bad = okA & okB & (np.abs(lr) > tol)
            # a point seen by one view only (the other's patch is occluded: a straw
            # in front of it from that side) needs a clean match of its own: a patch
            # that holds part of the occluder's edge still peaks at 0.85-0.93
            one_a = okA & (mB.peak < self.min_ncc) & (mA.peak < ONE_VIEW_NCC)
            one_b = okB & (mA.peak < self.min_ncc) & (mB.peak < ONE_VIEW_NCC)
            okA, okB = okA & ~bad & ~one_a, okB & ~bad & ~one_b
        else:
            okB = np.zeros(n, bool)
        ok = (okA | okB) & cont.continuous
        # the lips seen before: an occluder that arrives in front of the lips and the
        # ring around them makes this pair's surface its own, but the lips' matched
        # depth jumps by its gap while the face above the mouth stays
        ref_ok = np.isfinite(mR.d) & (mR.peak >= self.min_ncc)
        d_lips = _lips_now(mA, mB, okA, okB, sA, sB)
        d_all = np.concatenate([d_lips, np.where(ref_ok, mR.d, np.nan)])
        jump = self._off_last_seen(d_all, scale, mm_per_px)
        if jump is not None:
            ok &= ~(np.abs(jump) > self.tol_mm)  # a point not matched now stays as it is
            o.extra["lips_jump_mm"] = np.round(np.nan_to_num(jump, nan=99.0), 1)
        # where the landmarks put the mouth on the face against the last seen pair: a
        # hand within tol_mm of the lips passes the depth checks, but the model puts
        # its lips on the hand's texture (3 mm in front, qian at 180 and 120 mm: 6.6-7
        # mm up the face, read VALID 10.4 and 11.0 mm off)
        mid_px = 0.5 * (rl_all + rr_all)
        cen_px, up_px = mid_px[CENTRE_AT].mean(0), mid_px[n + len(NEAR) + len(FAR) :]
        shift, moved = None, False
        # (not across a move in depth, where the jump check has no history either: the
        # references' parallax against the lips moved the mouth by more at 250 -> 80 mm
        # and cost 19 of the coverage bench's 186 VALID readings)
        if jump is not None and self._seen_px is not None and self._seen is not None:
            shift = _mouth_shift_px(*self._seen_px, cen_px, up_px) * B / max(d_typ, 1e-3)
            o.extra["mouth_shift_mm"] = round(shift, 2)
            moved = shift > SHIFT_MM * (self._seen[2] + 1)
            if moved:
                ok[:] = False
        share = float(ok.mean())
        seen = share >= self.min_visible
        if seen:
            self._seen_px = (cen_px, up_px)
            keep = d_all
            if self._seen is not None:  # points not matched now keep their last value
                keep = np.where(np.isfinite(keep), keep, self._seen[0])
            self._seen = (keep, scale, 0)
        elif self._seen is not None:
            d0, sc0, age = self._seen
            self._seen = (d0, sc0, age + 1) if age < SEEN_FORGET_PAIRS else None
        # each lip point's disparity and its σ by the method that produced it
        ref_ok = np.isfinite(mR.d) & (mR.peak >= self.min_ncc)
        off = mR.d[ref_ok] - d_lm_all[n:][ref_ok]
        if len(off) >= 3:
            off_med = median(off)
            off_sig = max(1.4826 * median(np.abs(off - off_med)), 1.0 * scale)
        else:
            off_med, off_sig = 0.0, 6.0 * scale
        # a lip point is placed at the mean of the two views' landmarks, in the left
        # view ``x = (x_left + x_right + d(x)) / 2`` with ``d(x)`` the disparity there:
        # a match (made at one view's landmark) is carried there along the surface's
        # slope, a few fixed-point steps (the slope is well below 1)
        ym = 0.5 * (rl[:, 1] + rr[:, 1])
        surf = cont.surface if cont.continuous else None
        dA = np.where(okA, mA.d, np.nan)
        dB = np.where(okB, mB.d, np.nan) if mB is not None else np.full(n, np.nan)
        d_match = np.where(okA & okB, 0.5 * (dA + dB), np.where(okA, dA, dB))
        d_surf = np.full(n, np.nan)
        xm = 0.5 * (rl[:, 0] + rr[:, 0] + np.where(ok, d_match, d_lm))
        if surf is not None and sA is not None:  # (the surface of sA, sB; sA: with it)
            sB_at = np.zeros(n) if sB is None else sB
            for _ in range(3):
                at = surf.predict(xm, ym)
                cA, cB = dA + at - sA, dB + at - sB_at
                d_match = np.where(okA & okB, 0.5 * (cA + cB), np.where(okA, cA, cB))
                d_surf = at
                xm = 0.5 * (rl[:, 0] + rr[:, 0] + np.where(ok, d_match, d_surf))
        d = np.empty(n)
        sig = np.empty(n)
        how = np.empty(n, dtype=object)
        g = surface_slope(surf, xm, ym) if surf is not None else np.zeros((n, 2))
        slope = np.hypot(*g.T)
        # (the refined pass matched both views with slanted patches, cut at SLANT_CLIP;
        # the first, kept where the refined surface did not hold together, square ones)
        if mB is not None:
            sl_px = np.hypot(SLANT_SIGMA * slope, UNSLANTED_SIGMA * np.hypot(
                *np.clip(np.abs(g) - SLANT_CLIP, 0.0, None).T))  # fmt: skip
        else:
            sl_px = UNSLANTED_SIGMA * slope
        for i in range(n):
            if ok[i]:
                # a steep slant leaves some bias after the compensation: σ grows with it
                sig_i = math.hypot(self.sigma_ncc_px, sl_px[i])
                d[i], sig[i], how[i] = d_match[i], sig_i, "match"
            elif surf is not None:
                d[i] = float(d_surf[i])
                rms_mm = surf.rms_px * mm_per_px
                sig[i] = math.hypot(RELIEF_MM, rms_mm) / mm_per_px
                how[i] = "surface"
            else:
                d[i], sig[i], how[i] = d_lm[i] + off_med, off_sig, "landmarks"
        if not seen:
            why = "" if cont.continuous else "; the face around the mouth is not one surface"
            if moved:
                why += f"; the mouth moved {shift:.1f} mm on the face since the lips were seen"
            o.flag(
                DEGRADED,
                f"mouth:{self.name}: lips not visible ({int(ok.sum())} of {n} lip points on"
                f" the face's surface{why}): occluded?",
            )
        xl = 0.5 * (rl[:, 0] + rr[:, 0] + d)
        X = stereo.triangulate(np.stack([xl, ym], 1), np.stack([xl - d, ym], 1))
        mouth = X[CENTRE_AT].mean(0)
        from stereodist.targets.face_landmarks import project_rectified

        cl, cr = project_rectified(stereo, mouth)
        normal = _surface_normal(stereo, cont, cl)
        if normal is None:
            normal = _plane_normal(X)
        if normal @ mouth > 0:
            normal = -normal  # toward the rig
        view = _view_direction(stereo, mouth)
        tilt = math.acos(min(abs(float(normal @ view)), 1.0))
        yaw = _yaw(normal, view)
        sigma_lm = scale * (SIGMA0_CROP_PX + SIGMA_YAW_CROP_PX * math.sin(yaw) ** 2)
        sigma_d = float(sig[CENTRE_AT].mean())
        o.rect_left, o.rect_right = cl, cr
        o.left_px = stereo.unrectify(cl, side="left")
        o.right_px = stereo.unrectify(cr, side="right")
        o.xyz_mm = mouth
        o.cov_mm = mouth_covariance(stereo, mouth, normal, sigma_lm, sigma_d)
        o.sigma_px = float(sigma_lm)
        o.extra.update(lip_plane(stereo, mouth, normal, sigma_d))
        # the mouth's state: the inner-lip gap, measured in both images (face_open),
        # on the face's tangent plane at the mouth
        gap = gap_sigma = None
        o.extra["gap_from"] = None
        # the gap needs the lips' outer edges and corners seen (a wide-open mouth's
        # inner-lip points sit on the dark, untextured opening: they rarely match)
        outer = [i for i in range(n) if i not in INNER]
        if seen or (cont.continuous and ok[outer].mean() >= 0.66):
            gap, gap_sigma, o.extra["gap_from"], o.extra["gap_views_mm"] = _mouth_gap(
                stereo, left, right, pl, pr, mouth, normal, scale
            )
        state = self.state.update(gap)
        o.message.update(
            {
                "mouth_open_mm": None if gap is None else round(gap, 2),
                "mouth_open_sigma_mm": None if gap_sigma is None else round(gap_sigma, 2),
                "mouth_state": state,
            }
        )
        hows = how.tolist()
        counts = {m: hows.count(m) for m in ("match", "surface", "landmarks")}
        o.extra.update(
            {
                "tilt_deg": round(math.degrees(tilt), 1),
                "yaw_deg": round(math.degrees(yaw), 1),
                "lips_confirmed": round(share, 2),
                "lip_depth_from": counts,
                "lips_off_surface_mm": np.round(np.nan_to_num(cont.residual_mm, nan=99.0), 1),
                "surface_inliers": round(cont.inlier_share, 2),
                "surface_rms_mm": (
                    None if cont.surface is None else round(cont.surface.rms_px * mm_per_px, 2)
                ),
                "crop_px": round(scale * LM_SIZE, 1),
                "mouth_landmarks_mm": np.round(X, 2).tolist(),
            }
        )
        return [o]


class _Views:
    """What the refined matching needs of one pair: grey views, maps, the lips' and
    the references' rectified pixels (left; the lips' right), the patch radius."""

    def __init__(self, gl: Any, gr: Any, maps: RectMaps, rl: Any, rr: Any, ref: Any, radius: int):
        self.gl, self.gr, self.maps = gl, gr, maps
        self.rl, self.rr, self.ref, self.radius = rl, rr, ref, radius


class _Moved:
    """A disparity surface moved by ``shift`` (2,) px in the image and ``dd`` px in
    disparity (the last pair's surface where the face is now)."""

    def __init__(self, surface: Any, shift: NDArray[np.float64], dd: float) -> None:
        self.surface, self.shift, self.dd = surface, shift, dd

    def predict(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.surface.predict(x - self.shift[0], y - self.shift[1]) + self.dd


def _grey(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """(H, W) luminance of a BGR view (a grey view as it is)."""
    import cv2

    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def _mouth_gap(
    stereo: Any,
    left: NDArray[np.uint8],
    right: NDArray[np.uint8],
    pl: NDArray[np.float64],
    pr: NDArray[np.float64],
    mouth: NDArray[np.float64],
    normal: NDArray[np.float64],
    scale: float,
) -> tuple[float | None, float | None, str, dict[str, float | str]]:
    """The inner-lip gap (mm), its σ (mm), where it came from, and each view's reading
    (``{"left": mm or "none"/"hidden", ...}``).

    Measured in both images (:func:`~stereodist.targets.face_open.measure_opening`),
    each view's edges cut with the face's tangent plane at the mouth. Both views see
    an opening: they must agree within ``GAP_AGREE_MM`` or 3 of their combined σ, the
    gap their mean, its σ the larger view's (``GAP_SIGMA_PX``) ⊕ the plane's: the gap's
    change when the normal turns by ``GAP_PITCH_RAD`` about the axis across the mouth
    (:func:`~stereodist.targets.face_open.gap_pitch_sigma`; on the generator's open
    mouths the surface normal's pitch at the mouth is off by 3.0° rms, 7.7° at worst,
    the mouth centre 10-23 mm above a wide opening's middle: up to 4 mm on 40 mm at
    20° tilt); else it is unknown (``views disagree``: over the generator's open
    mouths 11 of the 20 readings more than 2 mm off disagreed, and 14 of 71 within).
    One view only sees an opening: unknown too. A view whose opening has no lower lip after it (a cup's rim
    at the lips): unknown (``lower lip not seen``). Neither: the landmarks' own gap
    (13-14; a closed mouth without a dark line), σ ``GAP_SIGMA_CROP_PX`` crop px per
    view, when it is a closed mouth's (``CLOSED_MM`` or less), else unknown.
    """
    views = {"left": (left, pl), "right": (right, pr)}
    got: dict[str, tuple[float, float]] = {}
    each: dict[str, float | str] = {}
    ups, los = {}, {}
    for side, (img, lm) in views.items():
        e = measure_opening(img, lm)
        if e.state == "open" and e.upper is not None and e.lower is not None:
            g, per_px = gap_on_plane(stereo, {side: e.upper}, {side: e.lower}, mouth, normal)
            got[side] = (g, GAP_SIGMA_PX * per_px)
            ups[side], los[side] = e.upper, e.lower
            each[side] = round(g, 2)
        else:
            each[side] = e.state
    hidden = [v for v in views if each[v] == "hidden"]
    if hidden:
        # an opening without a lower lip below it (a cup's rim at the lips and its
        # dark inside): the mouth's state is not known, not "open"
        return None, None, f"lower lip not seen ({hidden[0]})", each
    unclear = [v for v in views if each[v] == "unclear"]
    if unclear:
        # no lip colour where the upper lip should be (the model's point on the teeth)
        return None, None, f"upper lip not told from the teeth ({unclear[0]})", each
    if len(got) == 2:
        (gl, sl), (gr, sr) = got["left"], got["right"]
        if abs(gl - gr) <= max(GAP_AGREE_MM, 3.0 * math.hypot(sl, sr)):
            s_plane = gap_pitch_sigma(stereo, ups, los, mouth, normal, GAP_PITCH_RAD)
            return 0.5 * (gl + gr), math.hypot(max(sl, sr), s_plane), "image (both views)", each
        return None, None, f"views disagree (left {gl:.1f} mm, right {gr:.1f} mm)", each
    if len(got) == 1:
        # (a thin line in one view only was taken as closed: the astronaut opened
        # 20 mm at 100 mm read 4.3 mm "closed" that way)
        side, (g, _) = next(iter(got.items()))
        return None, None, f"views disagree ({g:.1f} mm in the {side} view only)", each
    up = {"left": pl[MOUTH[INNER[0]]], "right": pr[MOUTH[INNER[0]]]}
    lo = {"left": pl[MOUTH[INNER[1]]], "right": pr[MOUTH[INNER[1]]]}
    g, per_px = gap_on_plane(stereo, up, lo, mouth, normal)
    if g > CLOSED_MM:
        # the model's inner-lip points lag an opening (6-36 mm short of 20-40 mm): more
        # than a closed mouth's gap from them is no measurement (the astronaut opened
        # 30 mm at 100 mm, no opening found in either view, read 5.5 mm that way)
        return None, None, f"no opening seen; the landmarks' gap {g:.1f} mm", each
    return g, GAP_SIGMA_CROP_PX * scale * per_px / math.sqrt(2), "landmarks", each


def _mouth_shift_px(
    c0: NDArray[np.float64],
    up0: NDArray[np.float64],
    c1: NDArray[np.float64],
    up1: NDArray[np.float64],
) -> float:
    """How far (px) the mouth centre ``c1`` (2,) is from where ``c0`` (2,) is carried
    by the move and scaling that takes the reference pixels ``up0`` (N, 2) to ``up1``
    (N, 2) (their centroids and rms spread)."""
    a, b = up0.mean(0), up1.mean(0)
    s0 = float(np.sqrt(((up0 - a) ** 2).sum()))
    sc = float(np.sqrt(((up1 - b) ** 2).sum())) / max(s0, 1e-9)
    return float(np.hypot(*(c1 - (b + sc * (c0 - a)))))


def _residual_other_view(m: Any, sB: Any, mm_per_px: float) -> NDArray[np.float64]:
    """Depth of right-view lip matches against the surface (fitted in left rectified
    pixels; ``sB`` (K,): its disparity at the right patch centres ``x`` carried to
    ``x + d`` in the left view, or None without a surface: NaN)."""
    if sB is None:
        return np.full(len(m.d), np.nan)
    return -(m.d - sB) * mm_per_px


def _lr_disagreement(mA: Any, mB: Any, sA: Any, sB: Any) -> NDArray[np.float64]:
    """(K,) left-to-right minus right-to-left matched disparity of the same lip points
    (px), each less the surface's disparity at its own patch centre (``sA``, ``sB``
    (K,), None without a surface; the two patches sit at each view's landmark, a few
    px apart on a slanted face); NaN where either is not matched."""
    dA, dB = mA.d, mB.d
    if sA is None or sB is None:
        return dA - dB
    return (dA - sA) - (dB - sB)


def _lips_now(
    mA: Any, mB: Any, okA: NDArray[np.bool_], okB: NDArray[np.bool_], sA: Any, sB: Any
) -> NDArray[np.float64]:
    """(K,) each lip point's matched disparity this pair, for the jump check and the
    history (at the left patch, px): the left-to-right match where it counts, else the
    right-to-left match where that counts, carried to the left patch along the surface
    (less the surface's disparity at its own patch centre ``sB``, plus at the left one
    ``sA``; None: no surface), else NaN. Without the right view's, a point seen by the right view only escaped the jump
    check: a straw 10 mm in front at 250 mm (qian, after 5 clean pairs) read VALID
    9.6 mm off when its inner upper lip point's left match fell 5.1 mm off the surface
    (not counted, so not checked) and its right match 4 mm (counted)."""
    d = np.where(okA, mA.d, np.nan)
    if mB is None:
        return d
    dB = mB.d
    if sA is not None and sB is not None:
        dB = dB - sB + sA
    return np.where(okA, d, np.where(okB, dB, np.nan))


def _view_direction(stereo: Any, X: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3,) unit direction from the rig's midline (the midpoint of the two optical
    centres, frame L) to ``X``."""
    rig = stereo.rig
    mid = 0.5 * (-rig.R.T @ np.asarray(rig.T, np.float64).reshape(3))
    v = X - mid
    return v / np.linalg.norm(v)


def _surface_normal(
    stereo: Any, cont: Continuity, c: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """Unit normal of the fitted face surface (frame L) at the rectified left pixel
    ``c`` (2,), from three surface points around it; None without a surface."""
    if cont.surface is None or not cont.continuous:
        return None
    h = 15.0
    xs = np.array([c[0], c[0] + h, c[0]])
    ys = np.array([c[1], c[1], c[1] + h])
    dd = cont.surface.predict(xs, ys)
    if not np.all(np.isfinite(dd)) or np.any(dd <= 0):
        return None
    P = stereo.triangulate(np.stack([xs, ys], 1), np.stack([xs - dd, ys], 1))
    nrm = _cross(P[1] - P[0], P[2] - P[0])
    ln = float(np.linalg.norm(nrm))
    return nrm / ln if ln > 0 else None


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``np.cross`` of two (3,) vectors, the same products and differences (without
    its ~20 µs of broadcasting)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _yaw(normal: NDArray[np.float64], view: NDArray[np.float64]) -> float:
    """The face's turn (rad, unsigned) against the line of sight ``view`` about the
    vertical (y) axis: the angle between the two directions projected on x-z."""
    a = math.atan2(float(normal[0]), float(normal[2]))
    b = math.atan2(float(view[0]), float(view[2]))
    d = abs((a - b + math.pi / 2) % math.pi - math.pi / 2)
    return d


def _plane_normal(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit normal of the least-squares plane through (N, 3) points."""
    _, _, vt = np.linalg.svd(points - points.mean(0))
    return vt[2]


def lip_plane(
    stereo: Any, X: NDArray[np.float64], normal: NDArray[np.float64], sigma_d_px: float
) -> dict[str, Any]:
    """The lips' tangent plane for ``check=face``'s line-of-sight test
    (:func:`stereodist.targets.fixed.cross_check`): ``{"lip_normal": (3,) unit normal
    toward the rig, "lip_depth_sigma_mm": the σ of the plane's depth along the line of
    sight}``. The plane passes through the mouth centre ``X`` (frame L, mm), whose depth
    is the lips' matched disparity (σ ``sigma_d_px``), not the landmarks' (where on the
    face the model puts the mouth moves ``X`` *in* the plane, not off it)."""
    Z = float(X[2])
    s_dep = sigma_d_px * Z * Z / (stereo.f_px * stereo.baseline_mm)
    return {"lip_normal": np.round(normal, 5), "lip_depth_sigma_mm": round(float(s_dep), 3)}


def mouth_covariance(
    stereo: Any,
    X: NDArray[np.float64],
    normal: NDArray[np.float64] | None,
    sigma_lm_px: float,
    sigma_d_px: float,
) -> NDArray[np.float64]:
    """(3, 3) covariance of the mouth centre (mm²).

    Two independent parts: where on the face the model puts the mouth (σ
    ``sigma_lm_px`` per view, a displacement *along the face surface*: the tangent plane
    of ``normal``, or the image plane when unknown; along the axis where the surface
    recedes from the line of sight a pixel covers ``1 / cos(tilt)`` more), and the
    disparity measured there (σ ``sigma_d_px``, along the line of sight).
    """
    f, B = stereo.f_px, stereo.baseline_mm
    Z = float(X[2])
    v = X / np.linalg.norm(X)
    n = normal if normal is not None else v
    # the tangent plane's axis along which the surface recedes (the line of sight's
    # shadow on it) and the one across: a pixel covers Z / f mm across, 1 / cos(tilt)
    # of that along the receding axis
    t1 = v - (v @ n) * n
    if np.linalg.norm(t1) < 1e-6:
        t1 = np.cross(n, [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = _cross(n, t1)
    cos_t = max(abs(float(n @ v)), 0.2)
    s_across = sigma_lm_px * Z / f
    s_along = s_across / cos_t
    s_dep = sigma_d_px * Z * Z / (f * B)
    return (
        s_along**2 * np.outer(t1, t1) + s_across**2 * np.outer(t2, t2) + s_dep**2 * np.outer(v, v)
    )
