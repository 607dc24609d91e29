"""The two red circles as a target kind (``--targets red-circles``, alias ``red-circle``).

Detection and matching are ``stereodist.targets.circles`` (subpixel ellipse fit,
perspective-correct centres, epipolar matching); this module adds what a video
stream needs: tracking (each circle is refined directly from its ellipse predicted
by constant velocity, :func:`~stereodist.targets.circles.track_red_circle`, no red
mask or blob stage), a search in a small window around the predicted position when
that fails (the whole image only when a circle was not seen on the previous pair or
is not in its window), and stable names
``red-circle-1`` / ``red-circle-2`` (numbered left to right in the left image when
first seen, then kept by proximity to the last position while tracked).

Colour on a :class:`~stereodist.ycbcr.LumaImage` (an MJPG stream on the
default install: the luma decoded, colour only on request, at the cost of a second
decode of the frame): a tracked disc's centre is tested for red on every
:data:`COLOUR_EVERY`-th pair of each view (the two views staggered, so one of them is
colour-checked every ``COLOUR_EVERY // 2`` pairs), and on the other pairs its luma at
the centre (the mean of the 3x3 pixels) must stay within :data:`LUMA_TOLERANCE_DN` of
its value at the last colour check, else the colour is tested on that pair. Searches
(window, whole image) always use colour. On BGR images and JPEG planes colour costs
nothing and every tracked disc is tested on every pair, as before.

Each circle is reported as a *point* (its true centre, triangulated by the pipeline
from the two raw pixels of its projection); the disc's normal is not a primitive the
distance needs. ``sigma_px`` of an observation is the larger of the two views' centre
σ (the ellipse fit's residuals, floored at
:data:`~stereodist.targets.circles.CENTRE_SIGMA_FLOOR_PX`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.targets.base import ImageNeeds, Observation, register
from stereodist.targets.circles import (
    Circle,
    find_red_circles,
    is_red_at,
    match_circles,
    track_red_circle,
    true_centre_pixels,
    warm_kernels,
)
from stereodist.ycbcr import colour_is_cheap, luma_plane

if TYPE_CHECKING:
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.rig import StereoRig

NAMES = ("red-circle-1", "red-circle-2")

#: a tracked disc's colour is tested on one pair in this many per view when colour costs
#: a decode (:class:`~stereodist.ycbcr.LumaImage`; the module docstring)
COLOUR_EVERY = 8
#: on the other pairs the 3x3 mean luma at its centre may differ from the value at the
#: last colour check by this much (DN) before the colour is tested anyway: a red disc
#: (luma ~90 for BGR (40, 40, 200)) against a dark (~40) or a white (~230) one; the
#: animated video's discs move within 4 DN between pairs (docs/live.md)
LUMA_TOLERANCE_DN = 20.0


@register(
    "red-circles",
    syntax="red-circles",
    help="the two red discs (red-circle-1, red-circle-2, numbered left to right)",
    aliases=("red-circle",),
    points=2,
)
class RedCirclePair:
    """Target yielding the two red circles' true centres.

    ARGUMENTS
        roi_scale: the search window around a circle's last position has half-size
            ``roi_scale * radius + roi_pad`` px.
        roi_pad: see roi_scale (px); the disc may move that far between two pairs.
        depth_range_mm: plausible depths for matching (wider than the safety range so
            that an implausible disparity is reported as such, not as "one view").
        perspective_correction: use the true projected centre of each disc
            (:func:`~stereodist.targets.circles.true_centre_pixels`) instead of the
            fitted ellipse's centre.
        track: refine a tracked circle directly from its predicted ellipse
            (:func:`~stereodist.targets.circles.track_red_circle`: no red mask, no
            blob stage; ~30 % less detection time) before searching its window.
        find_options: passed to :func:`~stereodist.targets.circles.find_red_circles`.
    """

    kind: ClassVar[str] = "red-circles"
    # luma for the edge fit, colour only near the discs (redness): the JPEG's planes
    # are enough (stereodist.ycbcr; any BGR image works too)
    image_needs: ImageNeeds = "ycbcr"

    def __init__(
        self,
        *,
        roi_scale: float = 1.6,
        roi_pad: float = 10.0,
        depth_range_mm: tuple[float, float] = (30.0, 600.0),
        perspective_correction: bool = True,
        track: bool = True,
        **find_options: Any,
    ) -> None:
        self.names = NAMES
        self.roi_scale = float(roi_scale)
        self.roi_pad = float(roi_pad)
        self.depth_range_mm = depth_range_mm
        self.perspective_correction = perspective_correction
        self.find_options = {"initial": "blobs", **find_options}
        self._last: dict[str, list[Circle] | None] = {"left": None, "right": None}
        self.track = bool(track)
        self._track_options = {
            k: v
            for k, v in self.find_options.items()
            if k
            in ("min_radius_px", "max_radius_px", "min_redness", "min_score", "refine_iterations")
        }
        self._vel: dict[str, list[tuple[float, float]] | None] = {"left": None, "right": None}
        self.stats = {
            "roi_searches": 0,
            "full_searches": 0,
            "tracked": 0,
            "colour_checks": 0,
            "luma_checks": 0,
        }
        # colour on demand (LumaImage): the luma at each tracked disc's centre at its
        # last colour check, by name order as _last; pairs seen, for the schedule
        self._luma_ref: dict[str, list[float | None] | None] = {"left": None, "right": None}
        self._luma_new: dict[str, dict[int, float]] = {"left": {}, "right": {}}
        self._pairs = 0
        self._red_options = {k: v for k, v in self.find_options.items() if k in ("min_redness",)}
        self._rig_for: SparseStereo | None = None
        self._rig: StereoRig | None = None
        # the compiled refinement and true-centre kernels, before a source starts
        warm_kernels()

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> RedCirclePair:
        """``red-circles`` (no argument). ``options``: ``perspective_correction``
        (bool) is used, others are ignored."""
        if arg:
            raise InputError(f"--targets: red-circles takes no argument, got {arg!r}")
        kw = {k: options[k] for k in ("perspective_correction",) if k in options}
        return cls(**kw)

    def _rig_with_rectification(self, stereo: SparseStereo) -> StereoRig:
        """``stereo.rig`` carrying ``stereo``'s rectification, so that matching does not
        recompute it (``cv2.stereoRectify``, ~0.1 ms) on every pair; built once per
        ``stereo``."""
        if self._rig_for is not stereo:
            rig = stereo.rig
            rect = getattr(stereo, "rect", None)
            if rig.rectification is None and rect is not None:
                rig = rig.with_rectification(rect)
            self._rig_for, self._rig = stereo, rig
        assert self._rig is not None  # set with _rig_for
        return self._rig

    def reset(self) -> None:
        self._last = {"left": None, "right": None}
        self._vel = {"left": None, "right": None}
        self._luma_ref = {"left": None, "right": None}

    def _colour_due(self, side: str) -> bool:
        """Is this pair one of the view's colour checks (one in :data:`COLOUR_EVERY`,
        the right view half a period after the left)?"""
        phase = 0 if side == "left" else COLOUR_EVERY // 2
        return (self._pairs - phase) % COLOUR_EVERY == 0

    def _luma_ok(self, plane: NDArray[np.uint8], c: Circle, ref: float | None) -> float | None:
        """The 3x3 mean luma at ``c``'s centre when it is within
        :data:`LUMA_TOLERANCE_DN` of ``ref``; None when not (or no ``ref``)."""
        y = _centre_luma(plane, c)
        self.stats["luma_checks"] += 1
        return y if ref is not None and abs(y - ref) <= LUMA_TOLERANCE_DN else None

    def _roi(self, x: float, y: float, radius: float) -> tuple[int, int, int, int]:
        h = self.roi_scale * max(radius, 2.0) + self.roi_pad
        x0, y0 = math.floor(x - h), math.floor(y - h)
        n = math.ceil(2 * h) + 1
        return x0, y0, n, n

    def _find(self, image: NDArray[np.uint8], side: str) -> list[Circle]:
        """The circles of one view: each tracked circle refined from its predicted
        ellipse (constant velocity over the last two pairs) in a window around it;
        a window search (blob guess) when that fails; the whole image when a circle
        is not in its window or none was tracked."""
        last = self._last[side]
        # colour on demand (LumaImage): the luma at the discs' centres, colour on the
        # schedule or when the luma moved (module docstring); else colour every pair
        plane = None if colour_is_cheap(image) else luma_plane(image)
        luma_new = self._luma_new[side]
        luma_new.clear()
        if last is not None:
            vel = self._vel[side] or [(0.0, 0.0)] * len(last)
            refs = self._luma_ref[side] or [None] * len(last)
            colour_now = plane is None or self._colour_due(side)
            found: list[Circle] = []
            for c, (vx, vy), ref in zip(last, vel, refs, strict=True):
                self.stats["roi_searches"] += 1
                px, py = c.x + vx, c.y + vy
                roi = self._roi(px, py, c.radius)
                k = None
                if self.track:
                    a, b = c.axes if c.axes[0] > 0 else (c.radius, c.radius)
                    guess = (px, py, a, b, math.radians(c.angle_deg))
                    k = track_red_circle(
                        image, guess, roi=roi, check_colour=colour_now, **self._track_options
                    )
                    # a disc does not change size much between two pairs
                    if k is not None and abs(k.radius - c.radius) > 0.25 * c.radius + 1.0:
                        k = None
                    if k is not None and plane is not None:
                        y = _centre_luma(plane, k) if colour_now else self._luma_ok(plane, k, ref)
                        if y is None:  # the luma moved: test the colour on this pair
                            self.stats["colour_checks"] += 1
                            if is_red_at(image, round(k.x), round(k.y), **self._red_options):
                                y = _centre_luma(plane, k)
                            else:
                                k = None
                        elif colour_now:
                            self.stats["colour_checks"] += 1
                        else:
                            y = ref  # the reference stays that of the last colour check
                        if k is not None:
                            luma_new[id(k)] = y  # type: ignore[assignment]
                if k is None:
                    cands = find_red_circles(image, roi=roi, **self.find_options)
                    if not cands:
                        found = []
                        break
                    k = min(cands, key=lambda q: (q.x - px) ** 2 + (q.y - py) ** 2)
                    if plane is not None:  # found with colour
                        luma_new[id(k)] = _centre_luma(plane, k)
                else:
                    self.stats["tracked"] += 1
                found.append(k)
            if len(found) == len(last) and len({(round(f.x), round(f.y)) for f in found}) == len(
                found
            ):
                return found
        self.stats["full_searches"] += 1
        found = find_red_circles(image, **self.find_options)
        if plane is not None:  # found with colour
            luma_new.clear()
            luma_new.update({id(k): _centre_luma(plane, k) for k in found})
        return found

    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: SparseStereo
    ) -> list[Observation]:
        """Two observations, ``red-circle-1`` and ``red-circle-2``."""
        self._pairs += 1
        rig = self._rig_with_rectification(stereo)
        cl = self._find(left, "left")
        cr = self._find(right, "right")
        matches, _reasons = match_circles(rig, cl, cr, depth_range_mm=self.depth_range_mm)
        obs = {n: Observation(n, kind=self.kind) for n in NAMES}
        prev = self._last["left"]
        # name the matched circles: by proximity to the last left positions, else left to right
        matched = sorted(matches, key=lambda m: cl[m.left].x)
        if prev is not None and len(prev) == 2 and matched:
            order = []
            for m in matched:
                c = cl[m.left]
                d = [(c.x - p.x) ** 2 + (c.y - p.y) ** 2 for p in prev]
                order.append(min(range(len(d)), key=d.__getitem__))  # the first nearest
            if len(set(order)) != len(order):
                order = list(range(len(matched)))
        else:
            order = list(range(len(matched)))
        if len(matched) > 2:  # more than two red discs: cannot tell which two are meant
            for n in NAMES:
                obs[n].ambiguous = True
                obs[n].note = f"{len(matched)} red discs matched, expected 2"
            self.reset()
            return [obs[n] for n in NAMES]
        used_l = {m.left for m in matched}
        used_r = {m.right for m in matched}
        new_last: dict[str, list[Circle | None]] = {"left": [None, None], "right": [None, None]}
        for k, m in zip(order, matched, strict=True):
            o = obs[NAMES[k]]
            a, b = cl[m.left], cr[m.right]
            qL, qR = a.centre, b.centre
            if self.perspective_correction and len(a.edge_px) >= 5 and len(b.edge_px) >= 5:
                tc = true_centre_pixels(rig, a.edge_px, b.edge_px)
                if tc is not None:
                    qL, qR = tc[0], tc[1]
            o.left_px, o.right_px = np.asarray(qL, float), np.asarray(qR, float)
            o.sigma_px = float(max(a.sigma_px, b.sigma_px))
            new_last["left"][k] = a
            new_last["right"][k] = b
        # unmatched circles: one view only
        free_names = [n for i, n in enumerate(NAMES) if new_last["left"][i] is None]
        singles = [("left", c) for i, c in enumerate(cl) if i not in used_l] + [
            ("right", c) for j, c in enumerate(cr) if j not in used_r
        ]
        for n, (side, c) in zip(free_names, singles, strict=False):
            if side == "left":
                obs[n].left_px = c.centre
            else:
                obs[n].right_px = c.centre
            obs[n].note = f"seen in the {side} image only"
        if all(v is not None for v in new_last["left"]):  # both named: the right side too
            full = {s: [c for c in new_last[s] if c is not None] for s in ("left", "right")}
            for side in ("left", "right"):
                old = self._last[side]
                self._vel[side] = (
                    [(n.x - o.x, n.y - o.y) for n, o in zip(full[side], old, strict=True)]
                    if old is not None and len(old) == len(full[side])
                    else None
                )
            self._last = {"left": full["left"], "right": full["right"]}
            for side in ("left", "right"):
                got = self._luma_new[side]
                refs = [got.get(id(c)) for c in full[side]]
                self._luma_ref[side] = refs if got else None
        else:
            self.reset()
        return [obs[n] for n in NAMES]


def _centre_luma(plane: NDArray[np.uint8], c: Circle) -> float:
    """Mean of the 3x3 luma pixels around ``c``'s rounded centre (clipped to the image)."""
    ix, iy = round(c.x), round(c.y)
    h, w = plane.shape
    patch = plane[max(iy - 1, 0) : min(iy + 2, h), max(ix - 1, 0) : min(ix + 2, w)]
    return float(patch.mean()) if patch.size else 0.0
