"""How far the mouth is open: the inner-lip gap measured in the images, and the
open / closed state with hysteresis.

The landmark model's inner-lip points (FaceMesh 13 and 14) follow a mouth that opens
only partly: on rendered openings of 20-40 mm they fall 6-36 mm short (its lower
inner lip stays inside the opening). So the gap is measured in the image
(:func:`opening_edges`): along the mouth's midline (from the upper lip's outer edge,
landmark 0, towards the lower one, landmark 17, and on past it), the colour profile
is classified lip-or-skin against *opening* (much darker than the upper lip:
the mouth cavity; or brighter and much less saturated than it: teeth); the run of opening that holds
the model's inner-lip midpoint is the gap, its ends the inner edges of the two lips
(each refined to the steepest change of luminance within 5 % of the mouth's width:
the lip's edge, which a blur widens around but does not move; sub-pixel; a run that
ends dark ends at a rise, dark to lip). Runs a few samples apart are one (a blurred
band between teeth and cavity), unless the band between them is brighter than both
ends (``LIP_BUMP``): a lower lip's lit inner rim before its darker body is lip, not
opening. A closed mouth leaves a thin dark
line (a gap of a pixel or two), or none (the model's own gap then). An opening not
followed by a lower lip (:func:`measure_opening`: a cup's rim at the lips and its dark
inside below) is ``"hidden"``: the state is then unknown, not open. No lip colour past
the model's upper lip point on a coloured face, and brighter than the skin (the point
sits in a wide opening, on the teeth), is ``"unclear"``: unknown too.

The reading of the profile is one compiled call
(:func:`stereodist.targets.face_open_kernels.opening_profile_k`; 0.1 ms per view, the
numpy it replaced 0.6 ms, the same states and edges: tests/targets/
test_face_open_kernels.py); the two ``cv2.remap`` calls that sample it stay here.

The state (:class:`MouthState`): ``open`` at a gap of ``open_mm`` or more, ``closed``
at ``closed_mm`` or less, unchanged in between (hysteresis); unknown (None) on a pair
without a gap, and forgotten after ``forget_pairs`` such pairs.

SYNOPSIS
    >>> s = MouthState(open_mm=8.0, closed_mm=5.0)
    >>> [s.update(g) for g in (2.0, 6.5, 9.0, 6.5, 4.0, None)]
    ['closed', 'closed', 'open', 'open', 'closed', None]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.targets.face_open_kernels import (
    GREY_LIP_WINDOW,
    LIP_SKIN_SAT,
    NONE,
    PHOTO_LIP_SKIN_SAT,
    STATES,
    UNCLEAR,
    opening_profile_k,
)

LM_UPPER_OUTER, LM_UPPER_INNER, LM_LOWER_INNER, LM_LOWER_OUTER = 0, 13, 14, 17
LM_CORNERS = (61, 291)
_ACROSS = np.arange(-2.0, 2.5, 1.0)[None, :, None]  # samples across the midline (px)


@dataclass
class MouthState:
    """Open / closed with hysteresis (module docstring)."""

    open_mm: float = 8.0
    closed_mm: float = 5.0
    forget_pairs: int = 15
    state: str | None = None
    unseen: int = 0

    def __post_init__(self) -> None:
        # the target that keeps this state measures openings: compile the kernel now,
        # before a source starts (stereodist.jit)
        from stereodist.targets.face_open_kernels import warm_kernels

        warm_kernels()

    def update(self, gap_mm: float | None) -> str | None:
        """The state after a pair's gap (None: no reading; the state is then unknown
        for this pair, and forgotten after ``forget_pairs`` of them)."""
        if gap_mm is None:
            self.unseen += 1
            if self.unseen > self.forget_pairs:
                self.state = None
            return None
        self.unseen = 0
        if gap_mm >= self.open_mm:
            self.state = "open"
        elif gap_mm <= self.closed_mm:
            self.state = "closed"
        elif self.state is None:
            self.state = "open" if gap_mm >= 0.5 * (self.open_mm + self.closed_mm) else "closed"
        return self.state


@dataclass(frozen=True)
class Opening:
    """What the midline profile shows (:func:`measure_opening`).

    ``state``: ``"open"`` (``upper``, ``lower``: the two lips' inner edges, raw pixels
    (2,)), ``"none"`` (no opening: a closed mouth without a dark line, or no lip colour
    to compare with) or ``"hidden"`` (an opening whose lower edge is not followed by a
    lower lip: something in front of the lower lip, e.g. a cup's rim and its dark
    inside; the mouth's state is then unknown) or ``"unclear"`` (no lip colour where
    the upper lip should be on a coloured face: the model's upper lip point is in the
    opening, on the teeth; unknown too).
    """

    state: str
    upper: NDArray[np.float64] | None = None
    lower: NDArray[np.float64] | None = None


def opening_edges(
    image: NDArray[np.uint8],
    landmarks: NDArray[np.float64],
    *,
    lip_skin_sat: float = PHOTO_LIP_SKIN_SAT,
    grey_lip_window: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The inner edges of the upper and the lower lip on the mouth's midline, raw
    pixels ``(upper (2,), lower (2,))``, or None (no lip colour to compare with, or
    no opening: a closed mouth without a dark line). The lower lip is not checked
    (:func:`measure_opening` does): for a photo known to show a face. The upper lip's
    colour is told from the skin with ``lip_skin_sat`` and a grey photo's with
    ``grey_lip_window`` (:func:`measure_opening`; the defaults,
    :data:`~stereodist.targets.face_open_kernels.PHOTO_LIP_SKIN_SAT` and 0, are what
    the face generator's truth is found with: the reading's tuning does not move it).

    ARGUMENTS
        image: (H, W, 3) BGR raw view. landmarks: (468, 2) the model's points in it.
    """
    o = measure_opening(
        image,
        landmarks,
        check_lower_lip=False,
        lip_skin_sat=lip_skin_sat,
        grey_lip_window=grey_lip_window,
    )
    if o.upper is None or o.lower is None:
        return None
    return o.upper, o.lower


def measure_opening(
    image: NDArray[np.uint8],
    landmarks: NDArray[np.float64],
    *,
    check_lower_lip: bool = True,
    lip_skin_sat: float = LIP_SKIN_SAT,
    grey_lip_window: float = GREY_LIP_WINDOW,
) -> Opening:
    """The opening between the lips on the mouth's midline (:class:`Opening`).

    With ``check_lower_lip`` the opening's lower edge must be followed by a lower lip:
    the samples just past it (``LOWER_LIP_SHARE`` of the mouth's width) red like the
    face around the mouth (the skin above the upper lip and the upper lip: at least
    ``LIP_RED_SHARE`` of their red excess, at most ``LIP_Y_MAX`` times their
    luminance). A cup's rim at the lips with its dark inside below is an "opening"
    with a white or grey edge after it: ``"hidden"``, not ``"open"``. A grey photo
    (the face's red excess below ``GREY_RED``) cannot tell a cup from a lip this way.

    ARGUMENTS
        image: (H, W, 3) BGR raw view. landmarks: (468, 2) the model's points in it.
    """
    p0 = landmarks[LM_UPPER_OUTER]
    p13 = landmarks[LM_UPPER_INNER]
    p14 = landmarks[LM_LOWER_INNER]
    p17 = landmarks[LM_LOWER_OUTER]
    width = float(np.linalg.norm(landmarks[LM_CORNERS[1]] - landmarks[LM_CORNERS[0]]))
    none = Opening("none")
    if not width > 4:
        return none
    u = p17 - p0
    ln = float(np.linalg.norm(u))
    if ln < 1e-3:
        return none
    u /= ln
    nrm = np.array([-u[1], u[0]])
    t13 = float((p13 - p0) @ u)
    t_mid = float((0.5 * (p13 + p14) - p0) @ u)
    # from just above the upper lip's outer edge down past the lower lip, one pixel a step
    t = np.arange(-0.1 * ln, ln + 1.2 * width, 1.0)
    P = p0 + t[:, None, None] * u + _ACROSS * nrm
    mx = P[..., 0].astype(np.float32)
    my = P[..., 1].astype(np.float32)
    samples = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    # the skin above the upper lip's outer edge (the lower lip's check compares with it)
    s_ = np.arange(0.1 * ln, 0.3 * ln + 1.0, 1.0)
    Ps = p0 - s_[:, None] * u
    skin = cv2.remap(
        image, Ps[:, 0:1].astype(np.float32), Ps[:, 1:2].astype(np.float32),
        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE,
    )  # fmt: skip
    code, ta, tb = opening_profile_k(
        samples, mx, my, image.shape[1], image.shape[0], t,
        skin.reshape(-1, 3).astype(np.float64), width, t13, t_mid, check_lower_lip,
        lip_skin_sat, grey_lip_window,
    )  # fmt: skip
    if code == NONE:
        return none
    if code == UNCLEAR:
        return Opening("unclear")
    return Opening(STATES[code], p0 + ta * u, p0 + tb * u)


def gap_on_plane(
    stereo: object,
    upper: dict[str, NDArray[np.float64]],
    lower: dict[str, NDArray[np.float64]],
    plane_point: NDArray[np.float64],
    normal: NDArray[np.float64],
) -> tuple[float, float]:
    """The inner-lip gap (mm) from the two lips' inner edges in one or both raw views
    (``upper = {"left": px (2,), "right": px (2,)}``, ``lower`` likewise): each view's
    edges' rays cut with the face's tangent plane, the views' gaps averaged.

    RETURNED VALUE
        ``(gap_mm, mm_per_px)``: the gap, and how many mm on the plane one pixel of
        the (first) view covers there (for its σ).
    """
    out = []
    per_px = math.nan
    for side in upper:
        pts = np.array([upper[side], lower[side]])
        X = _rays_on_plane(stereo, pts, side, plane_point, normal)
        out.append(float(np.linalg.norm(X[1] - X[0])))
        if math.isnan(per_px):
            X1 = _rays_on_plane(stereo, pts + np.array([0.0, 1.0]), side, plane_point, normal)
            per_px = float(np.linalg.norm(X1[0] - X[0]))
    return float(np.mean(out)), per_px


def _rays_on_plane(
    stereo: object,
    px: NDArray[np.float64],
    side: str,
    plane_point: NDArray[np.float64],
    normal: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(N, 3) where the rays of raw pixels (N, 2) of one view meet a plane (frame L)."""
    centre, d_L = _rays(stereo, px, side)
    s = ((plane_point - centre) @ normal) / (d_L @ normal)
    return centre + s[:, None] * d_L


def _rays(
    stereo: object, px: NDArray[np.float64], side: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The rays of raw pixels (N, 2) of one view: the camera's centre (3,) and the
    rays' directions (N, 3), frame L."""
    r = stereo.rect  # type: ignore[attr-defined]
    rig = stereo.rig  # type: ignore[attr-defined]
    if side == "left":
        q = stereo.rectify_left(px)  # type: ignore[attr-defined]
        P, Rr, centre = r.P1, r.R1, np.zeros(3)
    else:
        q = stereo.rectify_right(px)  # type: ignore[attr-defined]
        P, Rr = r.P2, r.R2
        centre = -rig.R.T @ np.asarray(rig.T, np.float64).reshape(3)
    f, cx, cy = float(P[0, 0]), float(P[0, 2]), float(P[1, 2])
    d_cam = np.stack([(q[:, 0] - cx) / f, (q[:, 1] - cy) / f, np.ones(len(q))], 1)
    # rectified camera frame -> that camera's frame (Rr.T) -> L
    d_L = d_cam @ Rr if side == "left" else (d_cam @ Rr) @ rig.R
    return centre, d_L


def gap_pitch_sigma(
    stereo: object,
    upper: dict[str, NDArray[np.float64]],
    lower: dict[str, NDArray[np.float64]],
    plane_point: NDArray[np.float64],
    normal: NDArray[np.float64],
    pitch_rad: float,
) -> float:
    """How much the gap of :func:`gap_on_plane` changes (mm) when the plane's normal
    is off by ``pitch_rad`` in the direction that matters: turned about the axis across
    the mouth (the normal x the gap's direction on the plane), both ways, the larger
    change (the views' mean gap each time). Its share of the gap grows with the tilt,
    with the lever from ``plane_point`` to the opening and with the view's perspective.
    """
    rays = [
        _rays(stereo, np.array([upper[side], lower[side]]), side) for side in upper
    ]  # (the rays do not depend on the plane: undistorted once)

    def gap(n: NDArray[np.float64]) -> float:
        out = []
        for c, d in rays:
            X = c + (((plane_point - c) @ n) / (d @ n))[:, None] * d
            out.append(float(np.linalg.norm(X[1] - X[0])))
        return float(np.mean(out))

    c, d = rays[0]
    X = c + (((plane_point - c) @ normal) / (d @ normal))[:, None] * d
    axis = np.cross(normal, X[1] - X[0])
    na = float(np.linalg.norm(axis))
    if not na > 1e-9:
        return 0.0
    axis /= na
    g0 = gap(normal)
    # Rodrigues: the normal turned by +-pitch about the axis (normal to it)
    turned = (
        normal * math.cos(a) + np.cross(axis, normal) * math.sin(a) for a in (pitch_rad, -pitch_rad)
    )
    return max(abs(gap(n2) - g0) for n2 in turned)
