"""Clearance scenes: approaches that bring the chin or the nose nearest, a hand in between.

Composed from the drinking scene's objects (``sim.drinking``, ``sim.cup``,
``sim.face``: used through their public API, not changed):

- **The still face** (:func:`still_face_jobs`): the head at its rest pose, no cup, the
  drinking rig's effects; optionally drifting (``drift_mm_s``, for the motion refusal
  of ``teach face``). The truth is the head pose.
- **Approaches** (:data:`APPROACHES`): ``DrinkingScene`` variants whose cup ends on
  the lower lip (``lips``: the default scene), low on the chin (``chin``) or under the
  nose (``nose``), the head still (the taught face is then the face).
- **A hand** (:class:`HandPass`): a skin-textured card (80 x 100 mm, a hand's palm)
  half-way between the cup's and the face's nearest points, facing the cameras,
  sliding in from the wearer's side over ``slide_pairs`` pairs.

- **A jaw opening** (:class:`JawOpening`): during an approach the mouth opens (the jaw
  rotates down and back about its hinge, ``sim.jaw.JawFace``: the lower lip and the chin
  move, the lips part by up to ~20 mm at the midline over ``open_s``), stays open for
  ``hold_s`` and closes again; the face then no longer matches the one taught.

**Truth** per pair (:func:`clearance_truth`): the exact clearance between the cup's
rim circle + outer wall (``geometry.clearance``'s model, the wall the cup's height) and
the face's ellipsoid (moved by the jaw, and the mouth's inside when it is open), by a
dense sampling of the face in texels (1 texel, then 0.1 and
0.005 texel around the minimum: < 0.01 mm), the nearest face point, its texel and part
(:data:`PART_TEXELS`: the lip box hand-marked on the photo, ``sim.face.LIP_BOX_TEXEL``,
and the nose and chin boxes above and below it, in the face's own frame), and per hand
how much of it is in the corridor, seen by both cameras, and how near that part comes
to the rim (:func:`hand_in_corridor`).

SYNOPSIS
    >>> from stereodist.sim.clearance import APPROACHES, part_of_texel
    >>> sorted(APPROACHES), part_of_texel(223.0, 145.5), part_of_texel(223.0, 125.0)
    (['chin', 'lips', 'nose'], 'lips', 'nose')
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypedDict

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.clearance import cup_distances
from stereodist.rig import StereoRig
from stereodist.sim.animated import (
    frame_seed,
    open_mjpg_writer,
    render_in_order,
    write_frame_pairs,
)
from stereodist.sim.drinking import DrinkingScene, build_state, state_truth
from stereodist.sim.effects import Effects
from stereodist.sim.face import LIP_BOX_TEXEL, LIP_POINTS_TEXEL, FaceSurface
from stereodist.sim.jaw import JawFace
from stereodist.sim.render import VISIBLE, point_states, render_image
from stereodist.sim.rigs import seed_rig
from stereodist.sim.scene import TexturedPlane


class StillHead(TypedDict):
    """DrinkingScene options of a head that does not move."""

    head_motion_mm: tuple[float, float, float]
    head_motion_deg: tuple[float, float, float]


STILL: StillHead = {"head_motion_mm": (0.0, 0.0, 0.0), "head_motion_deg": (0.0, 0.0, 0.0)}

APPROACHES: dict[str, dict[str, Any]] = {
    "lips": {**STILL},
    "chin": {**STILL, "contact_texel": (223.0, 163.0), "tilt_end_deg": 15.0},
    "nose": {**STILL, "contact_texel": (223.0, 128.0), "tilt_end_deg": 45.0},
}
"""DrinkingScene options of each approach (module docstring)."""

_MOUTH_U, _MOUTH_V = LIP_POINTS_TEXEL["mouth"]
_TEXEL_MM = 1.3


class PartTexels(TypedDict):
    """The lip box (u0, v0, u1, v1) and the nose's and chin's half widths (texels)."""

    lips: tuple[float, float, float, float]
    nose_half_width: float
    chin_half_width: float


PART_TEXELS: PartTexels = {
    "lips": LIP_BOX_TEXEL,
    "nose_half_width": 25.0 / _TEXEL_MM,
    "chin_half_width": 37.0 / _TEXEL_MM,
}
"""The face parts on the astronaut photo: the lip box (u0, v0, u1, v1) and the half
widths (texels) of the nose (above it) and chin (below it) boxes about the mouth."""

FACE_TEXELS = (150.0, 85.0, 300.0, 215.0)
"""(u0, v0, u1, v1): the face region searched for the nearest point (texels)."""


def part_of_texel(u: float, v: float) -> str:
    """The face part (``lips``, ``nose``, ``chin``, ``cheek``) of photo texel (u, v)."""
    u0, v0, u1, v1 = PART_TEXELS["lips"]
    if u0 <= u <= u1 and v0 <= v <= v1:
        return "lips"
    du = abs(u - _MOUTH_U)
    if v < v0 and du <= PART_TEXELS["nose_half_width"]:
        return "nose"
    if v > v1 and du <= PART_TEXELS["chin_half_width"]:
        return "chin"
    return "cheek"


def clearance_truth(
    face: FaceSurface | JawFace,
    head_pose: tuple[NDArray, NDArray],
    centre: NDArray,
    normal: NDArray,
    radius: float,
    wall_mm: float,
) -> dict[str, Any]:
    """The exact clearance between the cup and the face (module docstring): JSON-ready
    ``{"distance_mm", "face_point_mm", "cup_point_mm", "texel", "part"}``."""
    R, t = (np.asarray(a, np.float64) for a in head_pose)

    def dist(uv: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        P = face.texel_to_face(uv) @ R.T + t
        ok = np.all(np.isfinite(P), axis=1)
        d = np.full(len(P), np.inf)
        q = np.full((len(P), 3), np.nan)
        if ok.any():
            d[ok], q[ok] = cup_distances(P[ok], centre, normal, radius, wall_mm)
        return d, P, q

    u0, v0, u1, v1 = FACE_TEXELS
    uu, vv = np.meshgrid(np.arange(u0, u1, 1.0), np.arange(v0, v1, 1.0))
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    d, _, _ = dist(uv)
    best = uv[int(np.argmin(d))]
    for span, step in ((2.0, 0.1), (0.15, 0.005)):
        g = np.arange(-span, span + step / 2, step)
        uu, vv = np.meshgrid(best[0] + g, best[1] + g)
        uv = np.column_stack([uu.ravel(), vv.ravel()])
        d, P, q = dist(uv)
        k = int(np.argmin(d))
        best = uv[k]
    out = {
        "distance_mm": float(d[k]),
        "face_point_mm": [float(v) for v in P[k]],
        "cup_point_mm": [float(v) for v in q[k]],
        "texel": [float(v) for v in best],
        "part": part_of_texel(float(best[0]), float(best[1])),
    }
    if isinstance(face, JawFace) and face.open_deg > 0:
        # the mouth's inside (sampled every 0.25 mm: its flat floor, nearest at most
        # 0.2 mm off): nearer than the skin only for a cup in the opening
        C = face.cavity_points(0.25) @ R.T + t
        if len(C):
            dc, qc = cup_distances(C, centre, normal, radius, wall_mm)
            j = int(np.argmin(dc))
            if dc[j] < out["distance_mm"]:
                out.update(
                    distance_mm=float(dc[j]),
                    face_point_mm=[float(v) for v in C[j]],
                    cup_point_mm=[float(v) for v in qc[j]],
                    texel=None,
                    part="lips",
                )
    return out


def skin_texture(seed: int, size: tuple[int, int] = (200, 160)) -> NDArray[np.uint8]:
    """(h, w, 3) BGR skin in shadow with a fine mottled texture (seeded)."""
    rng = np.random.default_rng(seed)
    w, h = size
    n = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 1.2)
    n /= max(float(n.std()), 1e-6)
    base = np.array([80.0, 105.0, 150.0])  # BGR
    img = base[None, None, :] * (1.0 + 0.22 * n[..., None])
    return np.clip(img, 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class HandPass:
    """A hand sliding between the cup and the face (module docstring).

    start: the pair it starts entering (at ``slide_mm`` to the side); it reaches the
    line between the cup and the face at ``start + slide_pairs`` and stays there until
    ``stop`` (exclusive; None: to the end). fraction: where between the cup's and the
    face's nearest points its plane sits (0 the cup, 1 the face).
    """

    start: int
    slide_pairs: int = 6
    stop: int | None = None
    slide_mm: float = 110.0
    fraction: float = 0.5
    size_mm: tuple[float, float] = (80.0, 100.0)
    seed: int = 5

    def offset_mm(self, index: int) -> float | None:
        """Sideways offset of the hand's centre from the line at pair ``index`` (mm), or
        None when there is no hand."""
        if index < self.start or (self.stop is not None and index >= self.stop):
            return None
        u = min((index - self.start) / max(self.slide_pairs, 1), 1.0)
        return self.slide_mm * (1.0 - u)


def hand_pose(
    cup_point: NDArray, face_point: NDArray, side_L: NDArray, hp: HandPass, offset: float
) -> tuple[NDArray, NDArray]:
    """The hand card's Pose: its centre ``fraction`` of the way from the cup's nearest
    point to the face's, moved ``offset`` mm along ``side_L``; its plane facing the
    left camera (a palm held across the corridor, seen from above), the long side
    across ``side_L``."""
    a = np.asarray(cup_point, np.float64)
    b = np.asarray(face_point, np.float64)
    m = a + hp.fraction * (b - a)
    z = m / np.linalg.norm(m)  # the card's normal: along the left camera's ray
    x = np.asarray(side_L, np.float64) - (np.asarray(side_L) @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    w, h = hp.size_mm
    return R, m + offset * x - R @ np.array([w / 2, h / 2, 0.0])


def hand_in_corridor(
    rig: StereoRig,
    scene: list,
    hand: TexturedPlane,
    pose: tuple[NDArray, NDArray],
    cup_point: NDArray,
    face_point: NDArray,
    radius_mm: float,
    rim: tuple[NDArray, NDArray, float] | None = None,
) -> tuple[float, float | None]:
    """The hand's area (mm²) inside the corridor (the capsule of ``radius_mm`` about the
    segment from the cup's nearest point to the face's) and seen in both views, and
    the smallest distance (mm) of that part to the rim circle ``rim`` (centre, normal,
    radius; None: not computed, or no such part)."""
    w, h = hand.size_mm
    step = 1.0
    uu, vv = np.meshgrid(np.arange(step / 2, w, step), np.arange(step / 2, h, step))
    P = np.column_stack([uu.ravel(), vv.ravel(), np.zeros(uu.size)]) @ pose[0].T + pose[1]
    a, b = np.asarray(cup_point), np.asarray(face_point)
    ab = b - a
    t = np.clip(((P - a) @ ab) / max(float(ab @ ab), 1e-12), 0, 1)
    P = P[np.linalg.norm(P - (a + t[:, None] * ab), axis=1) <= radius_mm]
    if len(P) == 0:
        return 0.0, None
    sl, sr = point_states(rig, scene, P)
    seen = P[(sl == VISIBLE) & (sr == VISIBLE)]
    if len(seen) == 0 or rim is None:
        return float(len(seen)) * step * step, None
    d, _ = cup_distances(seen, rim[0], rim[1], rim[2], 0.0)
    return float(len(seen)) * step * step, float(np.min(np.abs(d)))


@dataclass(frozen=True)
class JawOpening:
    """The mouth opening during an approach: from ``start_s`` the jaw rotates to
    ``open_deg`` over ``open_s`` (eased), stays open ``hold_s``, closes over
    ``close_s`` (``sim.jaw.JawFace``; 14°: the lips ~20 mm apart at the midline)."""

    start_s: float = 1.0
    open_s: float = 1.0
    hold_s: float = 0.5
    close_s: float = 1.0
    open_deg: float = 14.0

    def __post_init__(self) -> None:
        if not (self.open_s > 0 and self.close_s > 0 and self.hold_s >= 0):
            raise InputError("JawOpening: open_s, close_s must be > 0 and hold_s >= 0")
        if not 0 < self.open_deg <= 35:
            raise InputError(f"JawOpening: open_deg must be in (0, 35], got {self.open_deg}")

    def angle_deg(self, t_s: float) -> float:
        """The jaw's rotation at ``t_s`` (deg)."""
        u = t_s - self.start_s
        if u <= 0:
            return 0.0
        if u < self.open_s:
            return self.open_deg * 0.5 * (1 - np.cos(np.pi * u / self.open_s))
        u -= self.open_s
        if u < self.hold_s:
            return self.open_deg
        u -= self.hold_s
        if u < self.close_s:
            return self.open_deg * 0.5 * (1 + np.cos(np.pi * u / self.close_s))
        return 0.0


@dataclass(frozen=True)
class ClearanceJob:
    """Everything needed to render pair ``index`` (picklable)."""

    scene: DrinkingScene
    rig: StereoRig
    index: int
    fps: float
    effects: Effects
    seed: int
    hand: HandPass | None = None
    corridor_mm: float = 20.0
    no_cup: bool = False
    drift_mm_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    jaw: JawOpening | None = None

    @property
    def t_s(self) -> float:
        return self.index / self.fps


def _state(job: ClearanceJob) -> tuple[list, dict[str, Any]]:
    """The renderable scene of a job and its truth."""
    st = build_state(job.scene, job.t_s, rig=job.rig, index=job.index)
    R_H, t_H = st.head
    t_H = t_H + np.asarray(job.drift_mm_s) * job.t_s
    face: FaceSurface | JawFace = job.scene.face
    angle = job.jaw.angle_deg(job.t_s) if job.jaw is not None else 0.0
    if angle > 0:
        face = JawFace(open_deg=float(angle), face=job.scene.face)
    if job.no_cup:
        return [(face, (R_H, t_H))], {
            "index": job.index,
            "t_s": job.t_s,
            "head_pose": {"R": R_H.tolist(), "t_mm": t_H.tolist()},
        }
    objects = [(face, (R_H, t_H)), *st.scene[1:]]
    st = dataclasses.replace(st, head=(R_H, t_H), scene=objects)
    truth = {"index": job.index, **state_truth(job.rig, job.scene, st)}
    rim = truth["rim"]
    c, n, r = (np.array(rim["centre_mm"]), np.array(rim["normal"]), rim["radius_mm"])
    wall = float(st.cup.height_mm)
    truth["wall_mm"] = wall
    truth["clearance"] = clearance_truth(face, (R_H, t_H), c, n, r, wall)
    truth["jaw"] = None
    if isinstance(face, JawFace):
        lo = face.lip_points()["lower_lip"] - job.scene.face.lip_points()["lower_lip"]
        truth["jaw"] = {
            "open_deg": face.open_deg,
            "gap_mm": face.gap_mm(),
            "lower_lip_moved_mm": float(np.linalg.norm(lo)),
        }
    truth["hand"] = None
    if job.hand is not None:
        off = job.hand.offset_mm(job.index)
        if off is not None:
            cl = truth["clearance"]
            tex = TexturedPlane(skin_texture(job.hand.seed), size_mm=job.hand.size_mm, name="hand")
            side = -R_H[:, 0]  # from the wearer's right (the photo's left)
            pose = hand_pose(cl["cup_point_mm"], cl["face_point_mm"], side, job.hand, off)
            objects.append((tex, pose))
            area, d_rim = hand_in_corridor(
                job.rig, objects, tex, pose, cl["cup_point_mm"], cl["face_point_mm"],
                job.corridor_mm, (c, n, r),
            )  # fmt: skip
            truth["hand"] = {"offset_mm": off, "corridor_area_mm2": area, "rim_mm": d_rim}
    return objects, truth


def render_clearance_frame(job: ClearanceJob) -> tuple[NDArray, NDArray, dict[str, Any]]:
    """``(left, right, truth)`` of one job (module docstring)."""
    objects, truth = _state(job)
    seed = frame_seed(job.seed, job.index)
    left = render_image(job.rig, objects, "left", effects=job.effects, seed=seed)
    right = render_image(job.rig, objects, "right", effects=job.effects, seed=seed)
    return left, right, truth


def clearance_jobs(
    n_pairs: int,
    *,
    approach: str = "lips",
    rig: StereoRig | None = None,
    fps: float = 15.0,
    effects: Effects | None = None,
    seed: int = 0,
    hand: HandPass | None = None,
    corridor_mm: float = 20.0,
    first: int = 0,
    scene_options: dict[str, Any] | None = None,
    jaw: JawOpening | None = None,
) -> list[ClearanceJob]:
    """Jobs of ``n_pairs`` pairs of an approach (``APPROACHES``), from pair ``first``;
    ``jaw``: the mouth opens during it."""
    if approach not in APPROACHES:
        raise InputError(f"approach must be one of {sorted(APPROACHES)}, got {approach!r}")
    if n_pairs < 1 or not fps > 0:
        raise InputError("n_pairs must be >= 1 and fps > 0")
    scene = DrinkingScene(**{**APPROACHES[approach], **(scene_options or {})})
    rig = rig or seed_rig()
    eff = effects if effects is not None else Effects()
    return [
        ClearanceJob(scene, rig, first + i, float(fps), eff, int(seed), hand, corridor_mm, jaw=jaw)
        for i in range(n_pairs)
    ]


def still_face_jobs(
    n_pairs: int,
    *,
    rig: StereoRig | None = None,
    fps: float = 15.0,
    effects: Effects | None = None,
    seed: int = 0,
    drift_mm_s: Sequence[float] = (0.0, 0.0, 0.0),
) -> list[ClearanceJob]:
    """Jobs of the still face without a cup (``drift_mm_s``: the head moving in L)."""
    scene = DrinkingScene(**STILL)
    rig = rig or seed_rig()
    eff = effects if effects is not None else Effects()
    dx, dy, dz = (float(v) for v in drift_mm_s)
    d = (dx, dy, dz)
    return [
        ClearanceJob(scene, rig, i, float(fps), eff, int(seed), no_cup=True, drift_mm_s=d)
        for i in range(n_pairs)
    ]


def render_clearance(
    jobs: Sequence[ClearanceJob], *, workers: int = 1, progress: bool = False
) -> Iterable[tuple[NDArray, NDArray, dict[str, Any]]]:
    """Render jobs in order (``workers`` processes)."""
    from stereodist.sim.render import ray_table

    if jobs:
        ray_table(jobs[0].rig.left), ray_table(jobs[0].rig.right)
        jobs[0].scene.face  # noqa: B018  (the photo, before any fork)
    yield from render_in_order(jobs, render_clearance_frame, workers=workers, progress=progress)


def write_videos(
    out_dir: str | Path,
    jobs: Sequence[ClearanceJob],
    *,
    quality: int = 95,
    workers: int = 1,
    progress: bool = False,
) -> tuple[Path, Path, list[dict[str, Any]]]:
    """Render ``jobs`` into ``left.avi`` / ``right.avi`` (MJPG at the jobs' fps) in
    ``out_dir``, with ``rig_truth.yaml`` (the true rig); returns the two paths and the
    per-pair truths."""
    from stereodist.rigio.opencv import write_rig

    if not jobs:
        raise InputError("write_videos: no jobs")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rig = jobs[0].rig
    paths = (out / "left.avi", out / "right.avi")
    ws = [open_mjpg_writer(p, jobs[0].fps, rig.left.image_size, quality) for p in paths]
    truths: list[dict[str, Any]] = []
    try:
        write_frame_pairs(
            render_clearance(jobs, workers=workers, progress=progress), ws, (), truths
        )
    finally:
        for w in ws:
            w.release()
    write_rig(rig, out / "rig_truth.yaml")
    return paths[0], paths[1], truths


def rest_mouth_mm(scene: DrinkingScene | None = None) -> NDArray[np.float64]:
    """The mouth at the head's rest pose, frame L (what ``teach mouth`` teaches)."""
    sc = scene or DrinkingScene(**STILL)
    R, t = sc.rest_head_pose()
    return R @ sc.face.lip_points()["mouth"] + t


def rim_of(truth: dict[str, Any]) -> tuple[NDArray, NDArray, float]:
    """(centre, normal, radius) of a frame truth's rim."""
    r = truth["rim"]
    return np.array(r["centre_mm"]), np.array(r["normal"]), float(r["radius_mm"])


__all__ = [
    "APPROACHES",
    "FACE_TEXELS",
    "PART_TEXELS",
    "ClearanceJob",
    "HandPass",
    "JawOpening",
    "clearance_jobs",
    "clearance_truth",
    "hand_in_corridor",
    "hand_pose",
    "part_of_texel",
    "render_clearance",
    "render_clearance_frame",
    "rest_mouth_mm",
    "rim_of",
    "skin_texture",
    "still_face_jobs",
    "write_videos",
]
