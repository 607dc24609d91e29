"""The drinking sequence: a cup brought to the wearer's lips, seen by helmet cameras,
with exact truth per frame and injectable faults.

Geometry. The cameras ride on a helmet, in front of the forehead, looking down at the
mouth (the seed rig, ``sim.rigs.seed_rig()``; the left camera is the rig frame L).
The head is a :class:`~stereodist.sim.face.FaceSurface` (the astronaut photo on an
ellipsoid). Its frame H: x to the photo's right, y down, z into the head; at rest the
left camera sits at ``mouth + camera_offset_mm`` (H) and looks at ``mouth +
aim_offset_mm``, the rig's baseline along H's x (default: the mouth ~140 mm from the
cameras, seen from ~40° above, between the two cameras). The head moves slowly in L
(the helmet is not rigid on the head): sinusoidal translations of
``head_motion_mm`` and rotations of ``head_motion_deg`` about a neck pivot (periods
5-9 s). The cup (:class:`~stereodist.sim.cup.Cup`, handle on the wearer's right)
comes from below and in front along ``approach_elevation_deg`` below the horizontal,
its rim's near point moving toward the contact point (the lower lip's inner edge,
``contact_texel``, ``contact_gap_mm`` in front of the surface) from
``start_distance_mm`` away, tilting from ``tilt_start_deg`` to ``tilt_end_deg`` (the
top toward the face); it holds there for ``hold_s`` and goes back. The cup's path is
relative to the moving head (the robot follows the mouth); its liquid stays level
(gravity fixed in L). One cycle: ``approach_s + hold_s + retreat_s``; it repeats.
Time is simulated: frame ``i`` is at ``t = i / fps``.

Truth per pair (:func:`frame_truth`, JSON-ready): ``rim`` (the outer top edge:
``centre_mm``, ``normal``, ``radius_mm`` in L, and per view the ``visible`` /
``occluded`` / ``outside`` shares of 360 samples), ``mouth`` and ``lips`` (3D in L,
exact pixels, whether seen in each view), ``distance_mm`` (mouth to the rim's nearest
point, ``geometry.primitives.point_circle_distance``) with ``nearest_rim_point_mm``,
``distance_rest_mm`` (the same from the mouth's rest position ``mouth_rest_mm``, the
point a ``fixed:`` target would have been taught), ``cup_in_view`` (per view, the share
of cup outline samples inside the image), the phase (``approach_mm``, ``tilt_deg``),
the head and cup poses, and the active faults.

Faults (:class:`DrinkingFault`; frame ranges ``[start, stop)`` in pair indices):

- ``skew:MS:A-B``, ``freeze:SIDE:A-B``, ``stop:SIDE:A-``: as in ``sim.animated``;
- ``hand:SIDE:A-B``: a hand (a dark plane, ``HAND_DISTANCE_MM`` in front of that
  camera on its line of sight to the rim) hides about three quarters of the rim in
  that view only;
- ``leave:SIDE:A-B``: the cup moves sideways (ramping over ``LEAVE_RAMP_FRAMES``) until
  it is entirely outside that camera's image (the other camera still sees it, nearly
  all), and comes back;
- ``drop:SIDE:N``: that camera drops frame ``N`` (a USB camera's lost frame): its video
  has one frame fewer, so from pair ``N`` on that side shows the scene one frame later
  than the other (``left_index``/``right_index``, ``t_left_s``/``t_right_s`` in the
  truth; the truth is the left image's; ``right_truth`` gives the right image's).

SYNOPSIS
    >>> scene = DrinkingScene()
    >>> round(scene.period_s, 2), scene.approach_distance_mm(0.0), scene.approach_distance_mm(4.0)
    (8.5, 80.0, 0.0)
    >>> f = DrinkingFault.parse("drop:right:40")
    >>> f.kind, f.side, f.start, f.stop
    ('drop', 'right', 40, 41)
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.primitives import point_circle_distance
from stereodist.geometry.projection import project
from stereodist.rig import StereoRig
from stereodist.sim.animated import (
    SIDES,
    Fault,
    check_fault_fields,
    frame_seed,
    open_mjpg_writer,
    render_in_order,
    write_frame_pairs,
)
from stereodist.sim.cup import Cup, CupColours, cup_pose, rim_truth
from stereodist.sim.effects import Effects
from stereodist.sim.face import KEYPOINT_NAMES, FaceSurface
from stereodist.sim.lookcup import cup_for
from stereodist.sim.looks import CupLook, backdrop, look_effects, shadow_field
from stereodist.sim.looks import look as look_by_name
from stereodist.sim.render import (
    OUTSIDE,
    VISIBLE,
    finish_image,
    point_states,
    render_image,
    render_radiance,
)
from stereodist.sim.rigs import seed_rig
from stereodist.sim.scene import UniformPlane, pose_facing

FAULT_KINDS = ("skew", "freeze", "stop", "hand", "leave", "drop")
HAND_DISTANCE_MM = 45.0
HAND_COVER = 0.85  # share of the rim image's width the hand covers (~75 % of the rim)
HAND_BGR = (45, 60, 85)  # a dark, skin-toned hand in shadow
LEAVE_RAMP_FRAMES = 6
LEAVE_MARGIN_MM = 3.0
TRUTH_SCHEMA = "stereodist.sim_drinking/1"


def _rodrigues(v: Sequence[float]) -> NDArray[np.float64]:
    return cv2.Rodrigues(np.asarray(v, np.float64).reshape(3, 1))[0]


def _ease(u: float) -> float:
    """Smooth 0 -> 1 on [0, 1] (zero speed at both ends)."""
    u = min(max(u, 0.0), 1.0)
    return 0.5 - 0.5 * math.cos(math.pi * u)


@dataclass(frozen=True)
class DrinkingScene:
    """Configuration of the drinking sequence (keyword-only, validated, frozen).

    Lengths in mm, angles in degrees, times in s; vectors in the head frame H (module
    docstring). ``colours``: ``"ceramic"`` or ``"low_contrast"`` (``CupColours``).
    ``look``: a cup appearance (``sim.looks``: a catalogue name, ``random-N`` or a
    ``CupLook``; None: today's cup, as ``colours`` says); it replaces ``colours``.
    """

    start_distance_mm: float = 80.0
    approach_s: float = 4.0
    hold_s: float = 1.5
    retreat_s: float = 3.0
    tilt_start_deg: float = 0.0
    tilt_end_deg: float = 30.0
    approach_elevation_deg: float = 35.0
    contact_texel: tuple[float, float] = (223.0, 147.6)
    contact_gap_mm: float = 0.5
    camera_offset_mm: tuple[float, float, float] = (-30.0, -110.0, -125.0)
    aim_offset_mm: tuple[float, float, float] = (-30.0, 40.0, -35.0)
    head_motion_mm: tuple[float, float, float] = (1.5, 1.0, 1.5)
    head_motion_deg: tuple[float, float, float] = (1.0, 1.5, 0.5)
    head_periods_s: tuple[float, float, float] = (6.1, 8.3, 5.3)
    neck_pivot_mm: tuple[float, float, float] = (0.0, 90.0, 90.0)
    cup_radius_mm: float = 40.0
    cup_height_mm: float = 90.0
    cup_wall_mm: float = 3.5
    cup_fill: float | None = 0.6
    cup_handle: bool = True
    colours: str = "ceramic"
    look: CupLook | str | None = None

    def __post_init__(self) -> None:
        if self.look is not None:
            object.__setattr__(self, "look", look_by_name(self.look))
        if not 0 < self.start_distance_mm < 500:
            raise InputError(f"start_distance_mm must be in (0, 500), got {self.start_distance_mm}")
        for k in ("approach_s", "retreat_s"):
            if not getattr(self, k) > 0:
                raise InputError(f"{k} must be > 0, got {getattr(self, k)}")
        if not self.hold_s >= 0:
            raise InputError(f"hold_s must be >= 0, got {self.hold_s}")
        if not self.contact_gap_mm >= 0:
            raise InputError(f"contact_gap_mm must be >= 0, got {self.contact_gap_mm}")
        if self.colours not in ("ceramic", "low_contrast"):
            raise InputError(f"colours must be 'ceramic' or 'low_contrast', got {self.colours!r}")
        if any(p <= 0 for p in self.head_periods_s):
            raise InputError(f"head_periods_s must be > 0, got {self.head_periods_s}")
        self.cup  # validates the cup's dimensions  # noqa: B018

    @property
    def period_s(self) -> float:
        """One cycle: approach, hold, retreat (s)."""
        return self.approach_s + self.hold_s + self.retreat_s

    def progress(self, t_s: float) -> float:
        """0 (start, ``start_distance_mm`` away, tilt_start) .. 1 (contact, tilt_end)."""
        t = t_s % self.period_s
        if t < self.approach_s:
            return _ease(t / self.approach_s)
        if t < self.approach_s + self.hold_s:
            return 1.0
        return 1.0 - _ease((t - self.approach_s - self.hold_s) / self.retreat_s)

    def approach_distance_mm(self, t_s: float) -> float:
        """Distance of the rim's near point from the contact point along the path (mm)."""
        return self.start_distance_mm * (1.0 - self.progress(t_s))

    def tilt_deg(self, t_s: float) -> float:
        return self.tilt_start_deg + (self.tilt_end_deg - self.tilt_start_deg) * self.progress(t_s)

    @property
    def face(self) -> FaceSurface:
        return _face()

    @property
    def cup_look(self) -> CupLook | None:
        """``look`` as built (a catalogue name or ``random-N`` became its CupLook)."""
        assert not isinstance(self.look, str)  # resolved in __post_init__
        return self.look

    @property
    def cup(self) -> Cup:
        if self.cup_look is not None:
            return cup_for(
                self.cup_look,
                radius_mm=self.cup_radius_mm,
                height_mm=self.cup_height_mm,
                wall_mm=self.cup_wall_mm,
                fill=self.cup_fill,
                handle=self.cup_handle,
            )
        return Cup(
            radius_mm=self.cup_radius_mm,
            height_mm=self.cup_height_mm,
            wall_mm=self.cup_wall_mm,
            fill=self.cup_fill,
            handle=self.cup_handle,
            colours=getattr(CupColours, self.colours)(),
        )

    # -- poses ----------------------------------------------------------------------

    def rest_head_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(R_L_H, t_L_H)`` of the head at rest (no head motion)."""
        m = self.face.lip_points()["mouth"]
        C = m + np.asarray(self.camera_offset_mm)
        z = m + np.asarray(self.aim_offset_mm) - C
        z /= np.linalg.norm(z)
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R_L_H = np.stack([x, y, z])  # rows: the camera axes in H
        return R_L_H, -R_L_H @ C

    def head_pose(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(R_L_H, t_L_H)`` at ``t_s``: the rest pose moved by the slow head motion."""
        R0, t0 = self.rest_head_pose()
        w = [math.sin(2 * math.pi * t_s / p + k) for k, p in enumerate(self.head_periods_s)]
        d = np.asarray(self.head_motion_mm) * w
        rot = np.deg2rad(self.head_motion_deg) * np.roll(w, 1)
        Rm = _rodrigues(rot)
        p = self.face.lip_points()["mouth"] + np.asarray(self.neck_pivot_mm)
        return R0 @ Rm, R0 @ (p - Rm @ p + d) + t0

    def contact_point_H(self) -> NDArray[np.float64]:
        """Where the rim's near point ends (H): ``contact_gap_mm`` in front of the lower lip."""
        f = self.face
        p = f.texel_to_face(np.asarray(self.contact_texel))
        _, n = f.shade(p[None], np.zeros(1, np.int64))
        out = -n[0] if n[0, 2] > 0 else n[0]  # the outward normal points toward -z
        return p + self.contact_gap_mm * out

    def cup_pose_H(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The cup's Pose in the head frame at ``t_s``."""
        th = math.radians(self.tilt_deg(t_s))
        axis = np.array([0.0, -math.cos(th), math.sin(th)])  # up, top toward the face
        e_near = np.array([0.0, math.sin(th), math.cos(th)])  # rim plane, toward the face
        el = math.radians(self.approach_elevation_deg)
        u_app = np.array([0.0, math.sin(el), -math.cos(el)])  # from below, in front
        near = self.contact_point_H() + self.approach_distance_mm(t_s) * u_app
        centre = near - self.cup_radius_mm * e_near
        base = centre - self.cup_height_mm * axis
        return cup_pose(base, axis, handle_dir_L=(-1.0, 0.0, 0.0))

    def up_L(self) -> NDArray[np.float64]:
        """Gravity's up in L (fixed: the head at rest is upright)."""
        return self.rest_head_pose()[0] @ np.array([0.0, -1.0, 0.0])


@dataclass(frozen=True)
class DrinkingFault:
    """One injected fault, active on pairs ``[start, stop)`` (``stop=None``: to the end).

    Kinds: ``skew`` (``value_ms``), ``freeze``, ``stop`` (as ``sim.animated.Fault``),
    ``hand``, ``leave``, ``drop`` (``stop = start + 1``); all but skew need ``side``.
    """

    kind: str
    start: int
    stop: int | None = None
    side: str | None = None
    value_ms: float | None = None

    def __post_init__(self) -> None:
        check_fault_fields(self, FAULT_KINDS)
        if self.kind == "drop" and self.stop != self.start + 1:
            raise InputError(f"drop fault: one frame (drop:SIDE:N), got {self.start}-{self.stop}")

    def active(self, index: int) -> bool:
        return index >= self.start and (self.stop is None or index < self.stop)

    @classmethod
    def parse(cls, text: str) -> DrinkingFault:
        """``skew:MS:A-B``, ``freeze:SIDE:A-B``, ``stop:SIDE:A-``, ``hand:SIDE:A-B``,
        ``leave:SIDE:A-B``, ``drop:SIDE:N`` (``A-``: to the end)."""
        parts = text.strip().split(":")
        kind = parts[0]
        if kind in ("skew", "freeze", "stop"):
            f = Fault.parse(text)
            return cls(f.kind, f.start, f.stop, side=f.side, value_ms=f.value_ms)
        try:
            if kind == "drop" and len(parts) == 3:
                a, _, b = parts[2].partition("-")
                n = int(a)
                if b and int(b) != n + 1:
                    raise ValueError("a drop is one frame: drop:SIDE:N")
                return cls("drop", n, n + 1, side=parts[1])
            if kind in ("hand", "leave") and len(parts) == 3:
                a, _, b = parts[2].partition("-")
                return cls(kind, int(a), int(b) if b else None, side=parts[1])
        except ValueError as exc:
            raise InputError(f"fault {text!r}: {exc}") from exc
        raise InputError(
            f"fault {text!r}: expected skew:MS:A-B, freeze:SIDE:A-B, stop:SIDE:A-, "
            "hand:SIDE:A-B, leave:SIDE:A-B or drop:SIDE:N"
        )


def parse_drinking_faults(
    text: str | Iterable[DrinkingFault | str] | None,
) -> tuple[DrinkingFault, ...]:
    """Faults from ``"hand:left:30-60+drop:right:90"`` (``+`` separated) or a list."""
    if text is None or text == "":
        return ()
    items = text.split("+") if isinstance(text, str) else list(text)
    return tuple(f if isinstance(f, DrinkingFault) else DrinkingFault.parse(f) for f in items)


def _face() -> FaceSurface:
    global _FACE
    if _FACE is None:
        _FACE = FaceSurface()
    return _FACE


_FACE: FaceSurface | None = None


# -- scene construction ---------------------------------------------------------------


def _cup_outline(cup: Cup) -> NDArray[np.float64]:
    """(M, 3) points of the cup's outline (rim, base circle, handle corners), cup frame."""
    rim, _ = cup.rim_points(72)
    base = rim.copy()
    base[:, 2] = 0.0
    pts = [rim, base]
    if cup.handle:
        for lo, hi in cup._boxes:  # type: ignore[attr-defined]
            c = np.array(
                [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
            )
            pts.append(c)
    return np.concatenate(pts)


def _outline_states(rig: StereoRig, X: NDArray) -> tuple[NDArray, NDArray]:
    """OUTSIDE (2) or not, per point, for both views (no occlusion test)."""
    return point_states(rig, [], X)


def leave_offset_mm(scene: DrinkingScene, rig: StereoRig, side: str, t_s: float) -> float:
    """Smallest sideways shift (mm, along -x of L to leave the right view, +x for the
    left) that puts every cup outline point outside ``side``'s image at ``t_s``, plus
    LEAVE_MARGIN_MM (bisection to 0.1 mm). The other camera, 60 mm to the side, then
    still sees part of the cup (a cup is wider than the baseline: it cannot be wholly
    out of one view and wholly in the other)."""
    sign = -1.0 if side == "right" else 1.0
    k = 0 if side == "left" else 1
    R_H, t_H = scene.head_pose(t_s)
    Rc, tc = scene.cup_pose_H(t_s)
    X0 = _cup_outline(scene.cup) @ (R_H @ Rc).T + (R_H @ tc + t_H)

    def out(shift: float) -> bool:
        X = X0 + np.array([sign * shift, 0.0, 0.0])
        return bool(np.all(_outline_states(rig, X)[k] == OUTSIDE))

    lo, hi = 0.0, 50.0
    while not out(hi):
        hi *= 2
        if hi > 5000:
            raise InputError("leave fault: cannot move the cup out of view")
    while hi - lo > 0.1:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if out(mid) else (mid, hi)
    return hi + LEAVE_MARGIN_MM


def _leave_weight(f: DrinkingFault, index: int) -> float:
    """0 -> 1 over the first LEAVE_RAMP_FRAMES of the fault, back to 0 over its last."""
    r = LEAVE_RAMP_FRAMES
    w = (index - f.start + 1) / r
    if f.stop is not None:
        w = min(w, (f.stop - index) / r)
    return _ease(min(w, 1.0))


@dataclass(frozen=True)
class DrinkingState:
    """Everything placed at one instant: poses in L (mm) and the renderable scene."""

    t_s: float
    head: tuple[NDArray[np.float64], NDArray[np.float64]]
    cup_pose: tuple[NDArray[np.float64], NDArray[np.float64]]
    cup: Cup
    scene: list[tuple[Any, Any]]
    leave_shift_mm: NDArray[np.float64]


def build_state(
    scene: DrinkingScene,
    t_s: float,
    *,
    rig: StereoRig,
    index: int = 0,
    faults: Sequence[DrinkingFault] = (),
    leave_amplitude_mm: dict[str, float] | None = None,
) -> DrinkingState:
    """The drinking scene at ``t_s`` for pair ``index`` with its active faults.

    ``leave_amplitude_mm``: per side, the full sideways shift of a ``leave`` fault
    (default: :func:`leave_offset_mm` at ``t_s``: the cup just out of that view).
    """
    R_H, t_H = scene.head_pose(t_s)
    Rc, tc = scene.cup_pose_H(t_s)
    R_cup, t_cup = R_H @ Rc, R_H @ tc + t_H
    shift = np.zeros(3)
    for f in faults:
        if f.kind == "leave" and f.active(index) and f.side:
            amp = (leave_amplitude_mm or {}).get(f.side)
            if amp is None:
                amp = leave_offset_mm(scene, rig, f.side, t_s)
            sign = -1.0 if f.side == "right" else 1.0
            shift += np.array([sign * amp * _leave_weight(f, index), 0.0, 0.0])
    t_cup = t_cup + shift
    cup = dataclasses.replace(scene.cup, liquid_up=tuple(R_cup.T @ scene.up_L()))
    objects: list[tuple[Any, Any]] = [(scene.face, (R_H, t_H)), (cup, (R_cup, t_cup))]
    for j, f in enumerate(faults):
        if f.kind == "hand" and f.active(index) and f.side:
            objects.append(_hand(rig, cup, (R_cup, t_cup), f.side, j))
    if scene.cup_look is not None:
        bd = backdrop(scene.cup_look)
        if bd is not None:
            objects.append(bd)
    return DrinkingState(t_s, (R_H, t_H), (R_cup, t_cup), cup, objects, shift)


def _hand(rig: StereoRig, cup: Cup, pose, side: str, j: int) -> tuple[Any, Any]:
    """A dark card HAND_DISTANCE_MM in front of camera ``side`` covering the right
    HAND_COVER of the rim image's width (and more than its height): about three
    quarters of the rim's samples are hidden, its left end stays visible."""
    origin = np.zeros(3) if side == "left" else -rig.R.T @ rig.T
    R_cam = np.eye(3) if side == "left" else rig.R  # L -> camera rotation
    rim = cup.rim_points(72)[0] @ pose[0].T + pose[1]
    # rim points on the plane HAND_DISTANCE_MM in front of the camera (camera frame)
    rc = (rim - origin) @ R_cam.T
    on = rc[:, :2] * (HAND_DISTANCE_MM / rc[:, 2:3])
    lo, hi = on.min(axis=0), on.max(axis=0)
    margin = 0.15 * (hi - lo)
    x0 = lo[0] + (1 - HAND_COVER) * (hi[0] - lo[0])  # the rim's left end stays visible
    y0, y1 = lo[1] - margin[1], hi[1] + margin[1]
    x1 = hi[0] + margin[0]
    w, h = x1 - x0, y1 - y0
    plane = UniformPlane((w, h), bgr=HAND_BGR, name=f"hand-{side}-{j}")
    # a plane facing the camera: rotate pose_facing's frame into L
    R_f, t_f = pose_facing((x0, y0, HAND_DISTANCE_MM))  # camera frame, corner at (x0, y0)
    return plane, (R_cam.T @ R_f, R_cam.T @ t_f + origin)


# -- truth ----------------------------------------------------------------------------


def _px(a: NDArray) -> list[float] | None:
    return [float(v) for v in a] if np.all(np.isfinite(a)) else None


def state_truth(
    rig: StereoRig, scene: DrinkingScene, state: DrinkingState, *, rim_samples: bool = False
) -> dict[str, Any]:
    """JSON-ready truth of one instant (module docstring; no frame bookkeeping);
    ``rim_samples``: add the rim's per-sample arrays (``RimTruth.to_dict(samples=True)``)."""
    rim = rim_truth(rig, state.scene)
    R_H, t_H = state.head
    lips_H = scene.face.lip_points()
    names = list(lips_H)
    X = np.stack([lips_H[k] for k in names]) @ R_H.T + t_H
    sl, sr = point_states(rig, state.scene, X)
    pl = project(X, rig.left.K, rig.left.dist)
    pr = project(X @ rig.R.T + rig.T, rig.right.K, rig.right.dist)
    lips = {
        k: {
            "xyz_mm": [float(v) for v in X[i]],
            "left_px": _px(pl[i]),
            "right_px": _px(pr[i]),
            "in_left": bool(sl[i] == VISIBLE),
            "in_right": bool(sr[i] == VISIBLE),
        }
        for i, k in enumerate(names)
    }
    mouth = X[names.index("mouth")]
    dist, nearest = point_circle_distance(mouth, rim.centre_L, rim.normal_L, rim.radius_mm)
    R0, t0 = scene.rest_head_pose()
    mouth_rest = R0 @ lips_H["mouth"] + t0
    dist_rest, _ = point_circle_distance(mouth_rest, rim.centre_L, rim.normal_L, rim.radius_mm)
    outline = _cup_outline(state.cup) @ state.cup_pose[0].T + state.cup_pose[1]
    ol, orr = _outline_states(rig, outline)
    return {
        "t_s": float(state.t_s),
        "rim": rim.to_dict(samples=rim_samples),
        "mouth": lips["mouth"],
        "lips": lips,
        "distance_mm": float(dist),
        "nearest_rim_point_mm": [float(v) for v in nearest],
        "distance_rest_mm": float(dist_rest),
        "cup_in_view": {
            "left": float(np.mean(ol != OUTSIDE)),
            "right": float(np.mean(orr != OUTSIDE)),
        },
        "approach_mm": scene.approach_distance_mm(state.t_s),
        "tilt_deg": scene.tilt_deg(state.t_s),
        "head_pose": {"R": state.head[0].tolist(), "t_mm": state.head[1].tolist()},
        "cup_pose": {"R": state.cup_pose[0].tolist(), "t_mm": state.cup_pose[1].tolist()},
        "leave_shift_mm": state.leave_shift_mm.tolist(),
    }


# -- frames ---------------------------------------------------------------------------


def scene_indices(n_pairs: int, faults: Sequence[DrinkingFault]) -> tuple[list[int], list[int]]:
    """Scene frame shown by each side at pairs ``0..n_pairs-1``: its video skips the
    frames it drops."""
    out = []
    for side in SIDES:
        drops = {f.start for f in faults if f.kind == "drop" and f.side == side}
        frames = [k for k in range(n_pairs + len(drops)) if k not in drops]
        out.append(frames[:n_pairs])
    return out[0], out[1]


@dataclass(frozen=True)
class DrinkingJob:
    """Everything needed to render pair ``index`` (picklable, for worker processes)."""

    scene: DrinkingScene
    rig: StereoRig
    index: int
    left_index: int
    right_index: int
    fps: float
    effects: Effects
    seed: int
    faults: tuple[DrinkingFault, ...] = field(default=())
    leave_amplitude_mm: tuple[tuple[str, float], ...] = ()
    n_scene_frames: int | None = None  # a side past this scene frame has no image
    rim_samples: bool = False  # per-sample rim truth in the frame truth

    @property
    def t_left_s(self) -> float:
        return self.left_index / self.fps

    @property
    def t_right_s(self) -> float:
        skew = sum(
            f.value_ms or 0.0 for f in self.faults if f.kind == "skew" and f.active(self.index)
        )
        return self.right_index / self.fps + skew / 1000.0


def frame_truth(job: DrinkingJob) -> dict[str, Any]:
    """JSON-ready truth of pair ``job.index`` (module docstring)."""
    amp = dict(job.leave_amplitude_mm)
    st = build_state(
        job.scene,
        job.t_left_s,
        rig=job.rig,
        index=job.index,
        faults=job.faults,
        leave_amplitude_mm=amp,
    )
    truth = {
        "index": int(job.index),
        "left_index": int(job.left_index),
        "right_index": int(job.right_index),
        "t_left_s": float(job.t_left_s),
        "t_right_s": float(job.t_right_s),
        **state_truth(job.rig, job.scene, st, rim_samples=job.rim_samples),
        "faults": [asdict(f) for f in job.faults if f.active(job.index)],
    }
    if job.t_right_s != job.t_left_s:
        sr = build_state(
            job.scene,
            job.t_right_s,
            rig=job.rig,
            index=job.index,
            faults=job.faults,
            leave_amplitude_mm=amp,
        )
        rt = state_truth(job.rig, job.scene, sr)
        truth["right_truth"] = {
            k: rt[k] for k in ("t_s", "rim", "mouth", "distance_mm", "cup_in_view")
        }
    return truth


def render_drinking_frame(
    job: DrinkingJob,
) -> tuple[NDArray[np.uint8] | None, NDArray[np.uint8] | None, dict[str, Any]]:
    """Render pair ``job.index``: ``(left, right, truth)``; each side at its own time
    (a dropped frame or a skew), its noise seeded by its scene frame; a side whose
    scene frame is at or past ``job.n_scene_frames`` gives None (its video has ended)."""
    amp = dict(job.leave_amplitude_mm)
    images: list[NDArray[np.uint8] | None] = []
    for side, t, k in (
        ("left", job.t_left_s, job.left_index),
        ("right", job.t_right_s, job.right_index),
    ):
        if job.n_scene_frames is not None and k >= job.n_scene_frames:
            images.append(None)
            continue
        lk = job.scene.cup_look
        if lk is not None and not lk.is_default:
            images.append(_render_look(job, side, t, k, amp))
            continue
        st = build_state(
            job.scene,
            t,
            rig=job.rig,
            index=job.index,
            faults=job.faults,
            leave_amplitude_mm=amp,
        )
        images.append(
            render_image(job.rig, st.scene, side, effects=job.effects, seed=frame_seed(job.seed, k))
        )
    return images[0], images[1], frame_truth(job)


def _render_look(job: DrinkingJob, side: str, t: float, k: int, amp: dict) -> NDArray[np.uint8]:
    """One side's image with the scene's look: its effects (light, noise, blur), its
    uneven light and, for an exposure time, the mean radiance of instants spread over
    it (motion blur; the truth is the exposure's middle)."""
    lk = job.scene.cup_look
    assert lk is not None  # called for a scene with a look
    eff = look_effects(lk, job.effects)
    n = lk.motion_samples if lk.exposure_s > 0 else 1
    times = [t + lk.exposure_s * ((i + 0.5) / n - 0.5) for i in range(n)] if n > 1 else [t]
    acc = None
    for ti in times:
        st = build_state(
            job.scene, ti, rig=job.rig, index=job.index, faults=job.faults, leave_amplitude_mm=amp
        )
        rad = render_radiance(job.rig, st.scene, side, illumination=eff.illumination)
        acc = rad if acc is None else acc + rad
    radiance = acc / np.float32(len(times))  # type: ignore[operator]
    shading = shadow_field(lk, job.rig.left.image_size)
    return finish_image(
        job.rig, radiance, side, effects=eff, seed=frame_seed(job.seed, k), shading=shading
    )


def drinking_jobs(
    n_pairs: int,
    *,
    scene: DrinkingScene | None = None,
    rig: StereoRig | None = None,
    fps: float = 30.0,
    effects: Effects | None = None,
    faults: str | Sequence[DrinkingFault | str] | None = None,
    seed: int = 0,
    n_scene_frames: int | None = None,
    rim_samples: bool = False,
) -> list[DrinkingJob]:
    """The jobs of a sequence of ``n_pairs`` pairs (drops resolved; ``n_scene_frames``:
    frames per camera, see ``DrinkingJob``; ``rim_samples``: per-sample rim truth)."""
    scene = scene or DrinkingScene()
    rig = rig or seed_rig()
    effects = effects if effects is not None else Effects()
    fl = parse_drinking_faults(faults)
    if n_pairs < 1:
        raise InputError(f"n_pairs must be >= 1, got {n_pairs}")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be > 0, got {fps}")
    li, ri = scene_indices(n_pairs, fl)
    # a leave fault's shift is found per frame (leave_offset_mm at that frame's time):
    # the cup is just out of that view on every frame at full weight
    return [
        DrinkingJob(
            scene,
            rig,
            j,
            li[j],
            ri[j],
            float(fps),
            effects,
            int(seed),
            fl,
            n_scene_frames=n_scene_frames,
            rim_samples=rim_samples,
        )
        for j in range(n_pairs)
    ]


def _scene_doc(scene: DrinkingScene) -> dict[str, Any]:
    """The scene for truth.json (no ``look`` key without a look: today's bytes)."""
    doc = asdict(scene)
    if scene.look is None:
        doc.pop("look")
    return doc


def render_drinking(
    jobs: Sequence[DrinkingJob], *, workers: int = 2, progress: bool = False
) -> Iterable[tuple[NDArray[np.uint8], NDArray[np.uint8], dict[str, Any]]]:
    """Render jobs in order, on ``workers`` processes (1: in this process)."""
    from stereodist.sim.render import ray_table

    if jobs:
        ray_table(jobs[0].rig.left), ray_table(jobs[0].rig.right)  # once, before any fork
        _face()
    yield from render_in_order(jobs, render_drinking_frame, workers=workers, progress=progress)


def write_drinking(
    out_dir: str | Path,
    n_frames: int,
    *,
    scene: DrinkingScene | None = None,
    rig: StereoRig | None = None,
    fps: float = 30.0,
    effects: Effects | None = None,
    faults: str | Sequence[DrinkingFault | str] | None = None,
    seed: int = 0,
    quality: int = 95,
    workers: int = 2,
    progress: bool = False,
    rim_samples: bool = False,
    first: int = 0,
) -> tuple[Path, Path, Path]:
    """Render a drinking sequence as two MJPG videos plus per-pair truth.

    Writes ``left.avi``, ``right.avi`` (MJPG at ``fps``), ``truth.json`` and
    ``rig_truth.yaml`` (the true rig, OpenCV FileStorage) into ``out_dir``.
    ``n_frames`` scene frames per camera; a ``drop`` removes one from that side's
    video (so only ``n_pairs = n_frames - drops`` pairs have a frame in both videos;
    the truth lists every index of the longer video, the shorter's frame null there);
    ``freeze`` repeats that side's previous image; ``stop`` must run to the end (that
    video ends); ``skew`` is refused (a video's clock is its frame index). ``first``:
    the videos start at that pair (its images and truth as in the whole sequence, but
    for the MJPG coding of a video's first frame: up to ~30 DN on some % of the pixels,
    < 0.5 DN mean; no faults): a test of the approach's end renders only that.

    RETURNED VALUE
        (left.avi, right.avi, truth.json). ``truth.json``: ``{"schema":
        "stereodist.sim_drinking/1", "fps", "n_frames", "n_pairs", "seed", "quality",
        "scene", "effects", "faults", "rig": "rig_truth.yaml", "mouth_rest_mm",
        "frames": [per pair: frame_truth + "left_frame"/"right_frame": "rendered",
        "frozen" or null past that video's end]}``.
    """
    from stereodist.rigio.opencv import write_rig

    scene = scene or DrinkingScene()
    rig = rig or seed_rig()
    effects = effects if effects is not None else Effects()
    fl = parse_drinking_faults(faults)
    if n_frames < 1:
        raise InputError(f"n_frames must be >= 1, got {n_frames}")
    if not 1 <= quality <= 100:
        raise InputError(f"quality must be 1-100, got {quality}")
    if not 0 <= first < n_frames or (first and fl):
        raise InputError(f"write_drinking: first must be 0-{n_frames - 1}, with no faults")
    for f in fl:
        if f.kind == "skew":
            raise InputError(
                "write_drinking: a skew fault cannot be stored in video files; use a drop"
            )
        if f.kind == "stop" and (f.start == 0 or (f.stop is not None and f.stop < n_frames)):
            raise InputError(
                f"write_drinking: stop:{f.side}:{f.start}-{f.stop or ''} must start after "
                "frame 0 and run to the end (a video cannot pause); use stop:SIDE:START-"
            )
        if f.kind == "drop" and f.start >= n_frames:
            raise InputError(f"write_drinking: drop:{f.side}:{f.start} is past the end")
    n_drops = {s: sum(1 for f in fl if f.kind == "drop" and f.side == s) for s in SIDES}
    n_pairs = n_frames - max(n_drops.values())  # pairs where both videos have a frame
    if n_pairs < 1:
        raise InputError("write_drinking: every frame dropped")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    w, h = rig.left.image_size
    paths = (out / "left.avi", out / "right.avi")
    writers = [open_mjpg_writer(p, fps, (w, h), quality) for p in paths]
    jobs = drinking_jobs(
        n_frames - min(n_drops.values()),
        scene=scene,
        rig=rig,
        fps=fps,
        effects=effects,
        faults=fl,
        seed=seed,
        n_scene_frames=n_frames,
        rim_samples=rim_samples,
    )[first:]
    n_pairs -= first
    frames: list[dict[str, Any]] = []
    try:
        write_frame_pairs(
            render_drinking(jobs, workers=workers, progress=progress), writers, fl, frames
        )
    finally:
        for vw in writers:
            vw.release()
    write_rig(rig, out / "rig_truth.yaml")
    R0, t0 = scene.rest_head_pose()
    doc = {
        "schema": TRUTH_SCHEMA,
        "fps": float(fps),
        "n_frames": int(n_frames),
        "n_pairs": int(n_pairs),
        "seed": int(seed),
        "quality": int(quality),
        "scene": _scene_doc(scene),
        "effects": asdict(look_effects(scene.cup_look, effects) if scene.cup_look else effects),
        "faults": [asdict(f) for f in fl],
        "rig": "rig_truth.yaml",
        "mouth_rest_mm": (R0 @ scene.face.lip_points()["mouth"] + t0).tolist(),
        "lip_names": list(KEYPOINT_NAMES),
        "frames": frames,
    }
    truth_path = out / "truth.json"
    truth_path.write_text(json.dumps(doc, indent=1))
    return paths[0], paths[1], truth_path
