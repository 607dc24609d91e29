"""Colour evidence for the rim: an edge channel for cups whose rim has no luma contrast.

The rim is measured on one channel of the image. For most cups that is the luma (a
white, navy, black or skin-coloured cup stands out in grey against the background and
the lip's two edges are steps of the luma). A cup whose colour has the background's
grey level (a red glazed mug, BGR 50/45/180: luma 86 DN against the plain wall's 90) has
an outer edge of 0-4 DN in luma, but a step of ~65 DN in the JPEG's red-difference
chroma. The **colour channel** of this module is one grey image per view:

    C = clip(Y + s * COLOUR_GAIN * (Cr - Cb), 0, 255)          (uint8, (H, W))

the luma plus the warm-cool chroma difference (Cr - Cb: red, orange, skin, brown
positive; blue, navy, green negative), signed ``s = +1`` or ``-1``. Where the luma has
contrast it keeps it (the chroma is added, not substituted: the lip's inner edge
against a white inside is a luma step and stays one); where it has none, the chroma
step is the edge. Which channel a cup is measured on is **chosen from the evidence,
per cup**, by the target (``CupRimTarget``, docs/cup-rim.md "Colour"): the luma unless
a whole-image search there finds no identified lip (both edges of the ring seen in
both views, the ring analysis of :mod:`.ring`) and one in a colour channel does; the
choice is then held while the track holds (a learnt appearance, not a per-scene
setting), and dropped after :data:`COLOUR_MISSES` pairs in a row without an identified
lip in it.

A **last resort** (:data:`LAST_RESORT`): when no channel found any circle, the search
tries the frame's blue (:data:`BLUE`: B of the frame, smoothed, at mid-grey), where a
dim blue cup against a textured background shows its outer edge 2-4x its luma step
(``random-2``). It is not looked at on any pair where another channel found a circle.

Chroma comes from the frame (:func:`stereodist.ycbcr.chroma_full`): a grey frame from
MJPG packets keeps its packet and its chroma is decoded only when this module asks
(the source then decodes luma and chroma together while the target demands colour,
:class:`stereodist.ycbcr.ColourDemand`: one decode per frame); JPEG planes and BGR
images have it already. The chroma planes are half the luma's resolution (4:2:0) and
upsampled bilinearly: a chroma edge is blurred over ~2 px, which the edge locator's
area window (±2.25 px) spans.

SYNOPSIS
    >>> import numpy as np
    >>> bgr = np.zeros((8, 8, 3), np.uint8); bgr[:, :4] = (50, 45, 180); bgr[:, 4:] = 90
    >>> c = colour_channel(bgr, -1)
    >>> int(c[0, 7]) - int(c[0, 0]) > 40          # grey vs red: a step of ~47 DN in C
    True
    >>> y = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    >>> abs(int(y[0, 7]) - int(y[0, 0])) < 8      # and ~4 DN in luma
    True
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.state import State
from stereodist.targets.cup_rim.params import GOOD_VISIBLE, MIN_VISIBLE, SETTLE_MM
from stereodist.targets.cup_rim.ring import (
    PEAK_SEP_MM,
    SUPPORT_PARTNER,
    W_MAX_MM,
    RingEvidence,
    ring_evidence,
)
from stereodist.ycbcr import GreyFrame, LumaImage, chroma_full

__all__ = [
    "BLUE",
    "BLUE_GAIN",
    "BLUE_SMOOTH_PX",
    "CHANNEL_MARGIN",
    "CHANNEL_NAMES",
    "COLOUR_EDGE_BIAS_PX",
    "COLOUR_GAIN",
    "COLOUR_MISSES",
    "COLOUR_SIGNS",
    "LAST_RESORT",
    "ColourChannel",
    "colour_channel",
    "demand_colour",
    "has_colour",
    "luma_within_lip",
    "plain_grey",
]

COLOUR_GAIN = 0.5
"""Weight of the chroma difference (Cr - Cb) against the luma in the colour channel.
On the red glazed mug (rim BGR 50/45/180: Y 86, Cr - Cb +87) with ``s = -1``: the rim's
top 43 DN against the wall's 90 and the white inside's 219, and the shading between the
rim's top and the outer wall (Y 86 vs 76) kept as 43 vs 32 DN; at gain 1 both were
~0 (the luma and the chroma cancel on that red: Y - (Cr - Cb) = -1) and the front arc's
outer edge was lost (a fit 0.3 mm off, biased to the back arc)."""

COLOUR_EDGE_BIAS_PX = 0.30
"""The systematic edge error the covariance allows on a colour channel (the luma's
:data:`.params.EDGE_BIAS_PX` is 0.15): the chroma planes have half the luma's
resolution (4:2:0) and JPEG quantizes them more coarsely, so a chroma edge's position
errs up to twice as far. Measured on the red glazed mug (issue 17's matrix, ``red``):
its colour-channel rim 0.05-0.14 mm (0.1-0.3 px) large in radius, distances 0.15-0.32
mm short; with the luma's floor that was up to 4.1σ."""

COLOUR_SIGNS = (1, -1)
"""The colour channels tried, in order (``s`` above): warm cups first."""

BLUE = 2
"""The blue channel's code (``_colour`` of the target, :func:`colour_channel`'s
``sign``): the frame's blue ``Y + BLUE_GAIN * (Cb - 128)`` (the B of its BGR decode),
smoothed (:data:`BLUE_SMOOTH_PX`), its mean moved to 128. Searched last, only when no
other channel found a circle (:data:`LAST_RESORT`)."""

BLUE_GAIN = 1.772
"""Cb's weight in the blue channel (JFIF: B = Y + 1.772 (Cb - 128)). On a dim blue-violet
cup against gravel (the matrix's ``random-2``: BGR 219/136/110 at a third of the light),
at the true rim, line by line: the lip's outer edge +1 to +3 DN in luma, +5 to +12 in
the blue (line-to-line spread 2.3-3.1 and 5-5.6 DN); EdgeDrawing closes the rim's
ellipse in no view in luma or the colour channels, in both views in the blue on the
early pairs (docs/rim-matrix.md, rimblue)."""

BLUE_SMOOTH_PX = 1.0
"""The blue channel's Gaussian smoothing (σ, px): Cb carries JPEG's coarser chroma noise,
amplified 1.77x. ``random-2``'s cold starts on every third pair (21): the raw blue 3
right and 1 wrong; smoothed with σ 1 px, at mid-grey, 10 right and none wrong (at the
blue's own level, 0-80 DN, 8 right and 3 wrong, 1.3-1.7 mm off; σ 1.5 px or a 2x
stretch took the lip's inner edge, 2.5 mm small, on some). A symmetric blur does not
move a step edge: the right ones' radii within 0.15 mm of the truth."""

CHANNEL_NAMES = {0: "luma", 1: "colour+", -1: "colour-", BLUE: "blue"}
"""A reading's ``extra["channel"]`` per channel code."""

LAST_RESORT = (BLUE,)
"""Channels searched only when the luma and :data:`COLOUR_SIGNS` found no circle at all
(not even an unidentified one, any channel): nothing changes, and nothing is computed,
for a cup another channel shows. Their circle is kept only if the ring analysis sees an
edge of the lip's plane at it (one edge or the lip; not ``none``): ``random-2``'s cold
starts of the matrix gave 3 + 3 right and 2 + 1 wrong (1.8-2.3 mm off, DEGRADED, all
``none``) without that; with it 2 + 2 right and none wrong."""

CHANNEL_MARGIN = 0.1
"""How much more of the rim (share of it, in the worse view) another channel's lip must
show to replace a partly seen one of the current channel in a whole-image search."""

COLOUR_MISSES = 8
"""Pairs in a row measured on a colour channel without an identified lip after which
the cup is measured on the luma again."""

OUTSIDE_CENTRE_MM = 1.5  # another channel's lip this close to the best one's centre ...
OUTSIDE_NORMAL_DEG = 10.0  # ... and normal, larger by 0.5 mm to this share of its radius,
OUTSIDE_SHARE = 0.15  # ... is the cup's outer edge (:func:`outside_lip`)


def colour_channel(image: Any, sign: int) -> NDArray[np.uint8] | None:
    """(H, W) uint8 colour channel ``clip(Y + sign * COLOUR_GAIN * (Cr - Cb))`` of a raw
    frame (module docstring; ``sign`` :data:`BLUE`: the blue channel), or None when the
    frame has no colour (a plain grey array). ``image``: a
    :class:`~stereodist.ycbcr.GreyFrame` (its chroma decoded from its packet if not
    yet), JPEG planes, or (H, W, 3) BGR."""
    ycc = chroma_full(image)
    if ycc is None:
        return None
    y, cb, cr = ycc
    if sign == BLUE:
        c = cv2.addWeighted(cb, BLUE_GAIN, y, 1.0, -128.0 * BLUE_GAIN)
        c = cv2.GaussianBlur(c, (0, 0), BLUE_SMOOTH_PX)
        # (its mean at mid-grey: a dim frame's blue is 0-80 DN, its darks clipped at 0)
        return np.clip(c + (128.5 - cv2.mean(c)[0]), 0.0, 255.0).astype(np.uint8)
    c = cv2.addWeighted(cr, sign * COLOUR_GAIN, cb, -sign * COLOUR_GAIN, 0.0)
    c = cv2.add(c, y)
    return np.clip(c + 0.5, 0.0, 255.0).astype(np.uint8)


def has_colour(image: Any) -> bool:
    """Can :func:`colour_channel` be asked of this frame (without decoding it)?"""
    if isinstance(image, GreyFrame):
        return image.chroma is not None or image.packet is not None
    if isinstance(image, LumaImage):
        return image.packet is not None
    a = np.asarray(image)
    return a.ndim == 3 and a.shape[2] == 3 and getattr(image, "planes", 1) is not None


def plain_grey(image: Any) -> Any:
    """A :class:`~stereodist.ycbcr.GreyFrame` as a plain (H, W) ndarray view (the
    compiled kernels and OpenCV see the type they were warmed with); anything else as
    given."""
    if isinstance(image, GreyFrame):
        return image.view(np.ndarray)
    return image


def demand_colour(image: Any, on: bool) -> None:
    """Tell the frame's source (its :class:`~stereodist.ycbcr.ColourDemand`) whether
    the coming frames will be read in colour (then it decodes luma and chroma together)."""
    d = getattr(image, "demand", None)
    if d is not None and d.colour != on:
        d.colour = on


def outside_lip(a: Any, b: Any) -> bool:
    """Is candidate ``a``'s circle concentric with ``b``'s (centres within
    OUTSIDE_CENTRE_MM, normals within OUTSIDE_NORMAL_DEG) and larger by more than
    :data:`.params.SETTLE_MM` but less than OUTSIDE_SHARE of ``b``'s radius: ``b``'s
    lip seen inside the cup's outer edge (another channel's lip, the same cup)?"""
    fa, fb = a.fit, b.fit
    if float(np.linalg.norm(fa.centre - fb.centre)) > OUTSIDE_CENTRE_MM:
        return False
    if abs(float(fa.normal @ fb.normal)) < np.cos(np.radians(OUTSIDE_NORMAL_DEG)):
        return False
    d = float(fa.radius - fb.radius)
    return bool(SETTLE_MM < d < OUTSIDE_SHARE * float(fb.radius))


def _support_peaks(ring: RingEvidence, lo_mm: float, hi_mm: float) -> list[float]:
    """The radii (mm from the hypothesis) in ``(lo_mm, hi_mm]`` where the ring
    analysis' support (``ring.info["support"]``, both views' share of lines with a step)
    has a local maximum (over ±PEAK_SEP_MM) of at least SUPPORT_PARTNER: the weak
    concentric edges the analysis did not list (a red lip's outer edge in the luma)."""
    sup = ring.info.get("support")
    if sup is None:
        return []
    step, d_lo = float(ring.info["step_mm"]), float(ring.info["d_lo"])
    sep = max(round(PEAK_SEP_MM / step), 1)
    out = []
    for j in range(len(sup)):
        d = d_lo + j * step
        if not (lo_mm < d <= hi_mm) or sup[j] < SUPPORT_PARTNER:
            continue
        if sup[j] >= sup[max(j - sep, 0) : j + sep + 1].max():
            out.append(d)
    return out


def luma_within_lip(luma: RingEvidence, lip: RingEvidence) -> bool:
    """Do the luma's concentric edges (``luma``: its ring analysis of a colour lip's
    circle, ``many``) lie on the colour's lip (``lip``: the colour channel's ring, the
    fit its outer edge): the luma's innermost edge the lip's inner edge (within
    SETTLE_MM), every other edge between the two, a weak luma edge (a support peak)
    at the lip's outer edge and none outside it (up to W_MAX_MM)? Then the luma's
    extra edges are marks on the rim's top (the red glazed mug's bull-nose: a
    shading step 1.2-1.4 mm inside the rim's outer edge, whose own luma step is 5-6
    DN) and the luma does not tell another outer edge: it agrees with the colour.

    >>> import numpy as np
    >>> from stereodist.targets.cup_rim.ring import RingEdge
    >>> def ev(kind, edges, outer=None, inner=None, sup=None):
    ...     info = {} if sup is None else {"support": sup, "step_mm": 0.2, "d_lo": -9.0}
    ...     return RingEvidence(kind, outer, inner, None, None, tuple(edges),
    ...                         np.full(2, np.nan), None, (0, 0), None, None, None,
    ...                         (48, 48), info)
    >>> lip = ev("ring", [], outer=0.0, inner=-3.8)
    >>> sup = np.zeros(91); sup[[26, 38, 45]] = (0.8, 0.4, 0.3)   # -3.8, -1.4, 0.0 mm
    >>> luma = ev("many", [RingEdge(-3.8, 0.8, 43, -1), RingEdge(-1.4, 0.4, 6, -1)], sup=sup)
    >>> luma_within_lip(luma, lip)
    True
    >>> sup[52] = 0.3                                    # a weak edge 1.4 mm outside
    >>> luma_within_lip(luma, lip)
    False
    """
    if lip.kind != "ring" or lip.outer_mm is None or lip.inner_mm is None or not luma.edges:
        return False
    o, i = float(lip.outer_mm), float(lip.inner_mm)
    ds = [e.d_mm for e in luma.edges]
    if abs(min(ds) - i) > SETTLE_MM or max(ds) > o + SETTLE_MM:
        return False
    if not _support_peaks(luma, o - SETTLE_MM - 1e-9, o + SETTLE_MM):
        return False
    return not _support_peaks(luma, o + SETTLE_MM, o + W_MAX_MM)


def _better(other: Any, best: Any, other_sound: bool, best_sound: bool) -> bool:
    """Does another channel's lip ``other`` replace ``best``: a sound one (its edges
    one circle, its halves agreeing: ``FullSearch._sound``) before one that is not,
    else the one seen on more of the rim by CHANNEL_MARGIN."""
    if other_sound != best_sound:
        return other_sound
    return min(other.info["visible"]) > min(best.info["visible"]) + CHANNEL_MARGIN


class ColourChannel:
    """The choice of the channel a cup is measured on (module docstring), a mixin of
    the cup-rim target: ``_colour`` (0 the luma, +1 / -1 a colour channel) and
    ``_colour_miss`` are set in its ``__init__``."""

    _colour: int
    _colour_miss: int
    _polarity: Any
    _ring_hist: Any
    _search: Callable[..., Any]
    _plausible: Callable[..., str | None]
    _sound: Callable[..., bool]

    def _channel_views(self, left, right):
        """The images this pair is measured on: the luma (as given; a grey frame as a
        plain array), or this cup's colour channel (:func:`.colour.colour_channel`)
        when it was chosen and the frames have colour (else back to the luma)."""
        if self._colour:
            cl = colour_channel(left, self._colour)
            cr = colour_channel(right, self._colour) if cl is not None else None
            if cl is not None and cr is not None:
                return cl, cr
            self._set_channel(0)
        return plain_grey(left), plain_grey(right)

    def _usable(self, cand: Any) -> bool:
        """A whole-image search's candidate that settles the channel: an identified,
        plausible lip (this cup's, when one is known)."""
        return (
            cand is not None
            and cand.identified
            and self._plausible(*cand.data_radius) is None
            and min(cand.info["visible"]) >= MIN_VISIBLE
        )

    def _search_channels(self, frames, left, right, stereo, rr, spare: bool = False) -> Any:
        """The whole-image search on this pair's channel (``left``, ``right``); when it
        gives no identified, plausible lip seen on :data:`.params.GOOD_VISIBLE` of the
        rim in both views and the frames have colour, on the other channels too (luma,
        then the colour ones): the best of those lips (the most of the rim seen, by a
        margin of :data:`CHANNEL_MARGIN`; a well-seen one ends the trial) becomes this
        cup's channel (learnt appearance: docs/cup-rim.md "Colour"); none: this
        channel's result as before, or, with ``spare`` (the search whose result is
        measured: nothing tracked, or the track lost) when this channel found no
        circle at all, the best plausible circle of another channel (:meth:`_spare`;
        not identified, so DEGRADED), whose channel becomes the cup's: an orange cup
        whose inner edge no single pair shows (``random-5``) is tracked there and its
        lip may be identified over several pairs (the ring's average, docs/cup-rim.md
        "How it works" 2). (A search while a circle is tracked, the target's look for
        the lip every few pairs, changes the channel only for an identified lip.)
        Two channels' lips of one cup, concentric (:func:`outside_lip`): the inner one
        is never taken (a shading step on a bull-nosed top, not the outer edge); with
        ``spare`` (a cold start) a well-seen colour lip does not end the trial, the
        remaining colour channel is searched too and its lip outside the best one
        replaces it (the rim is the outermost edge of the cup's top: the red glazed
        mug's colour+ lip is 1.2 mm inside the rim, its colour- lip the rim)."""
        cand = self._search(left, right, stereo, rr, spare)
        if not (has_colour(frames[0]) and has_colour(frames[1])):
            return cand
        best = cand if self._usable(cand) else None
        if best is not None and min(best.info["visible"]) >= GOOD_VISIBLE:
            return cand
        best_ch = self._colour
        # nothing at all on this channel: another channel's plausible circle, even one
        # the ring does not identify (one edge of the lip seen: DEGRADED, and the track
        # from it, on that channel, looks for the lip's other edge over several pairs)
        spare_c, spare_ch = None, self._colour
        lips = [] if best is None else [best]  # the identified lips seen, any channel
        for ch in (0, *COLOUR_SIGNS, *LAST_RESORT):
            if ch == self._colour:
                continue
            if ch in LAST_RESORT and (cand is not None or best is not None or spare_c is not None):
                break  # (a last resort: only when no channel found a circle)
            if ch == 0:
                views = plain_grey(frames[0]), plain_grey(frames[1])
            else:
                views = colour_channel(frames[0], ch), colour_channel(frames[1], ch)
                if views[0] is None or views[1] is None:
                    continue
            other = self._search(views[0], views[1], stereo, rr, spare)
            if ch in LAST_RESORT and other is not None and other.ring.kind == "none":
                other = None  # (a last resort's circle must show an edge of the lip's plane)
            if not self._usable(other):
                if spare and cand is None and self._spare(other, spare_c, stereo):
                    spare_c, spare_ch = other, ch
                continue
            seen = min(other.info["visible"])
            if any(outside_lip(lip, other) for lip in lips):
                continue  # inside another channel's lip of this cup: not its outer edge
            lips.append(other)
            if spare and best is not None and outside_lip(other, best):
                # the same cup's lip, larger: the rim is the outermost edge of the cup's
                # top (a bull-nosed red rim: colour+ shows a shading step 1.2 mm inside)
                best, best_ch = other, ch
                continue
            if best is None or (
                _better(other, best, self._sound(other), self._sound(best))
                if spare
                else _better(other, best, True, True)
            ):
                best, best_ch = other, ch
                if seen >= GOOD_VISIBLE and (ch == 0 or not spare):
                    break
        if best is None:
            if spare_c is not None:
                self._set_channel(spare_ch)
                return spare_c
            return cand
        self._set_channel(best_ch)
        return best

    def _spare(self, other: Any, spare: Any, stereo: Any) -> bool:
        """Is ``other`` (a whole-image search's candidate on another channel, not an
        identified lip) a better stand-in than ``spare`` when this channel found no
        circle: a plausible one (a cup's radius, in the working depth range: a ring of
        a busy background 470 mm away is not a cup), seen on more of the rim?"""
        if other is None or self._plausible(*other.data_radius) is not None:
            return False
        z = float(other.fit.centre[2])
        lo, hi = getattr(stereo, "disparity_px_range", (0.0, np.inf))
        if not (z > 0 and lo <= stereo.f_px * stereo.baseline_mm / z <= hi):
            return False
        return spare is None or min(other.info["visible"]) > min(spare.info["visible"])

    def _set_channel(self, ch: int) -> None:
        if ch != self._colour:
            self._colour = ch
            self._ring_hist.clear()  # (samples of another channel)
            self._polarity = None
        self._colour_miss = 0

    def _colour_seen(self, cand: Any, frames) -> None:
        """A colour channel not giving an identified lip for COLOUR_MISSES pairs in a
        row is dropped (the luma again); the frames' source is told whether colour is
        wanted on the next ones."""
        if self._colour:
            if cand is not None and cand.identified:
                self._colour_miss = 0
            else:
                self._colour_miss += 1
                if self._colour_miss >= COLOUR_MISSES:
                    self._set_channel(0)
        if self._colour or getattr(frames[0], "demand", None) is not None:
            demand_colour(frames[0], bool(self._colour))

    def _colour_note(self, obs: Any, cand: Any, frames, rr) -> None:
        """A reading measured on a colour channel says so (``extra["channel"]``); on
        the pairs whose lip structure was analysed in colour (``lip: ring``) the luma's
        ring analysis of the same circle must not contradict it: a luma lip whose
        outer edge is elsewhere (more than SETTLE_MM from the colour fit) makes the
        reading DEGRADED (``rim: colour and luma disagree ...``): the two channels
        tell two rims, and which is the cup's is not known; so does a luma showing
        several concentric edges there (``many``) unless they all lie on the colour's
        lip (:func:`luma_within_lip`: marks on the rim's top; the reading then stands,
        ``extra["luma_marks"]``, and the track treats the pair as flagged)."""
        obs.extra["channel"] = CHANNEL_NAMES[self._colour]
        if cand.identity != "ring":
            return
        fit = cand.fit
        ring = ring_evidence(
            plain_grey(frames[0]), plain_grey(frames[1]), rr, fit.centre, fit.normal, fit.radius
        )
        if ring.kind == "many" and luma_within_lip(ring, cand.ring):
            # the luma's extra edges lie on the lip's top: the reading stands, the
            # track treats the pair as a flagged one (the next pair analysed, nothing
            # learnt from it: target._flagged)
            obs.extra["luma_marks"] = [round(e.d_mm, 1) for e in ring.edges]
        elif ring.kind == "many":
            obs.flag(
                State.DEGRADED,
                "rim: the colour's lip is not the luma's: the luma shows"
                f" {len(ring.edges)} concentric edges there (which is the cup's outer edge"
                " is unknown)",
            )
        elif ring.kind == "ring" and abs(ring.outer_mm or 0.0) > SETTLE_MM:
            obs.flag(
                State.DEGRADED,
                f"rim: colour and luma disagree on the lip's outer edge (luma's"
                f" {ring.outer_mm:+.1f} mm from the colour fit): which is the cup's is unknown",
            )
