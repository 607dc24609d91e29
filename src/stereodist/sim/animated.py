"""An animated scene for the live system: a cup with a marker and two red discs moving
toward a fixed "mouth" point, with exact truth per frame, and injectable faults.

The scene (all positions in the left camera frame L, mm; see docs/conventions.md):

- ``mouth``: a fixed textured patch (seeded random blobs, for NCC point tracking) centred
  on the goal point ``goal_mm``; its keypoint is its centre.
- ``red-circle-1``, ``red-circle-2``: two red discs (radius 4 mm, on small paper sheets),
  left and right of the mouth in the image;
- ``marker:7``: the cup, an ArUco marker (DICT_4X4_50, id 7, made with
  ``cv2.aruco.generateImageMarker``) with a white border, below the mouth; keypoints: its
  four corners (ArUco order) and its centre.

Each moving object travels on the straight line toward the goal at ``speed_mm_s``, from
``start_distance_mm`` to ``stop_distance_mm`` from it, and back (a triangle wave, so a run
of any length keeps moving; one period is ``period_s``). Time is simulated:
frame ``i`` is at ``t = i / fps``.

Truth per frame (:func:`frame_truth`, JSON-ready): the 3D position in L of every target's
reference point (disc centre, marker centre, mouth centre), its exact distorted pixel
position in each camera and whether it is visible there, the marker's corners, and every
pairwise true distance (``"red-circle-1|red-circle-2"`` ...).

Faults (:class:`Fault`), active on frames ``[start, stop)``:

- ``skew``: the right camera captures ``value_ms`` later than the left (its timestamp
  and its image, rendered at that later time);
- ``freeze``: one camera repeats its last image (same pixels; timestamps go on);
- ``stop``: one camera delivers nothing (the sim source raises ``SideLostError``; a
  video written by :func:`write_videos` ends there);
- ``occlude``: one target is hidden from one camera only, by a small dark plane 35 mm in
  front of that camera on its line of sight (a finger over one lens). Seen from the
  other camera that plane is ~600 px to the side, outside the image.

SYNOPSIS
    >>> scene = AnimatedScene(speed_mm_s=25.0)
    >>> round(scene.period_s, 3)
    4.0
    >>> f = Fault.parse("occlude:right:red-circle-2:10-20")
    >>> f.kind, f.side, f.target, f.start, f.stop
    ('occlude', 'right', 'red-circle-2', 10, 20)
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import multiprocessing
import os
import sys
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from itertools import combinations
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.rig import StereoRig
from stereodist.sim import (
    DiscSheet,
    Effects,
    RenderedPair,
    TexturedPlane,
    aruco_marker_plane,
    pose_facing,
    render_pair,
    seed_rig,
)

if TYPE_CHECKING:
    from stereodist.sim.knock import Knock  # rig knocks: imported when a fault needs them

SIDES = ("left", "right")
FAULT_KINDS = ("skew", "freeze", "stop", "occlude")
OCCLUDER_DISTANCE_MM = 35.0
OCCLUDER_SIZE_MM = 3.5
TRUTH_SCHEMA = "stereodist.sim_animation/1"


def _unit(v: Sequence[float]) -> NDArray[np.float64]:
    a = np.asarray(v, np.float64)
    n = float(np.linalg.norm(a))
    if not n > 0:
        raise InputError(f"direction {tuple(v)} has zero length")
    return a / n


@dataclass(frozen=True)
class AnimatedScene:
    """Configuration of the animated scene (keyword-only, validated, frozen).

    ARGUMENTS
        speed_mm_s: (float)
            Speed of every moving object along its line toward the goal, mm/s.
        goal_mm: ((3,))
            The fixed point (the mouth's centre) in L, mm.
        start_distance_mm, stop_distance_mm: (float)
            Each moving object goes back and forth between these distances from the goal.
        disc_directions, cup_direction: ((3,) vectors)
            From the goal toward each object's start (normalised here).
        marker_id, marker_size_mm: (the cup's ArUco marker (DICT_4X4_50).)
        disc_radius_mm: (float)
        cup_tilt_deg: ((tilt_x, tilt_y) of the marker plane, degrees.)
        mouth_size_mm: ((w, h) of the mouth patch.)
        texture_seed: (int)
            Seed of the mouth texture.
    """

    speed_mm_s: float = 20.0
    goal_mm: tuple[float, float, float] = (0.0, -40.0, 150.0)
    start_distance_mm: float = 90.0
    stop_distance_mm: float = 40.0
    disc_directions: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (-0.8, 0.3, 0.5),
        (0.8, 0.35, 0.45),
    )
    cup_direction: tuple[float, float, float] = (0.0, 0.75, 0.6)
    marker_id: int = 7
    marker_size_mm: float = 16.0
    disc_radius_mm: float = 4.0
    cup_tilt_deg: tuple[float, float] = (-10.0, 12.0)
    mouth_size_mm: tuple[float, float] = (24.0, 16.0)
    texture_seed: int = 5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_mm_s) and self.speed_mm_s > 0):
            raise InputError(f"speed_mm_s must be > 0, got {self.speed_mm_s}")
        if not 0 < self.stop_distance_mm < self.start_distance_mm:
            raise InputError(
                "need 0 < stop_distance_mm < start_distance_mm, got "
                f"{self.stop_distance_mm}, {self.start_distance_mm}"
            )
        if not 0 <= self.marker_id < 50:
            raise InputError(f"marker_id must be 0-49 (DICT_4X4_50), got {self.marker_id}")
        for d in (*self.disc_directions, self.cup_direction):
            _unit(d)

    @property
    def names(self) -> tuple[str, ...]:
        """Target names, in truth order."""
        return ("red-circle-1", "red-circle-2", f"marker:{self.marker_id}", "mouth")

    @property
    def period_s(self) -> float:
        """Time of one back-and-forth cycle, s."""
        return 2.0 * (self.start_distance_mm - self.stop_distance_mm) / self.speed_mm_s

    def distance_from_goal(self, t_s: float) -> float:
        """Distance of each moving object from the goal at time ``t_s`` (mm)."""
        travel = self.start_distance_mm - self.stop_distance_mm
        phase = (t_s * self.speed_mm_s) % (2 * travel)
        along = phase if phase <= travel else 2 * travel - phase
        return self.start_distance_mm - along

    def positions(self, t_s: float) -> dict[str, NDArray[np.float64]]:
        """Reference point of every target in L at ``t_s`` (mm), by name."""
        g = np.asarray(self.goal_mm, np.float64)
        d = self.distance_from_goal(t_s)
        return {
            "red-circle-1": g + d * _unit(self.disc_directions[0]),
            "red-circle-2": g + d * _unit(self.disc_directions[1]),
            f"marker:{self.marker_id}": g + d * _unit(self.cup_direction),
            "mouth": g.copy(),
        }


def check_fault_fields(fault: Any, kinds: Sequence[str]) -> None:
    """Validate the fields every simulated fault shares (``kind``, ``start``, ``stop``,
    ``side``, ``value_ms``); raise ``InputError`` naming the first problem.

    ``skew`` needs a finite ``value_ms``; every other kind needs ``side`` left/right.
    """
    if fault.kind not in kinds:
        raise InputError(f"fault kind must be one of {tuple(kinds)}, got {fault.kind!r}")
    if fault.start < 0 or (fault.stop is not None and fault.stop <= fault.start):
        raise InputError(f"fault {fault.kind}: bad frame range {fault.start}-{fault.stop}")
    if fault.kind == "skew":
        if fault.value_ms is None or not math.isfinite(fault.value_ms):
            raise InputError("skew fault needs value_ms (right camera lag, ms)")
    elif fault.side not in SIDES:
        raise InputError(f"{fault.kind} fault needs side 'left' or 'right', got {fault.side!r}")


@dataclass(frozen=True)
class Fault:
    """One injected fault, active on frames ``[start, stop)`` (``stop=None``: to the end).

    ``kind`` is ``skew`` (``value_ms`` > 0 needed), ``freeze``, ``stop`` or ``occlude``
    (``side`` needed for all but skew; ``target`` for occlude).
    """

    kind: str
    start: int
    stop: int | None = None
    side: str | None = None
    target: str | None = None
    value_ms: float | None = None

    def __post_init__(self) -> None:
        check_fault_fields(self, FAULT_KINDS)
        if self.kind == "occlude" and not self.target:
            raise InputError("occlude fault needs a target name")

    def active(self, index: int) -> bool:
        return index >= self.start and (self.stop is None or index < self.stop)

    @classmethod
    def parse(cls, text: str) -> Fault:
        """Parse ``skew:MS:A-B``, ``freeze:SIDE:A-B``, ``stop:SIDE:A-``,
        ``occlude:SIDE:TARGET:A-B`` (frame ranges, ``A-`` = to the end).

        Every part is a typed field of ``stereodist.specs`` (one error format):

        >>> Fault.parse("skew:x:1-2")
        Traceback (most recent call last):
        ...
        stereodist.errors.InputError: fault 'skew:x:1-2': value_ms='x' is not a number \
(expected value_ms=FLOAT)
        """
        from stereodist.specs import Choice, Float, Int

        where = f"fault {text.strip()!r}"
        parts = text.strip().split(":")
        kind = parts[0].strip().lower()
        n_parts = {"skew": (3, 3), "freeze": (3, 3), "stop": (3, 3), "occlude": (4, 99)}
        lo, hi = n_parts.get(kind, (0, -1))
        if not lo <= len(parts) <= hi:
            raise InputError(
                f"{where}: expected skew:MS:A-B, freeze:SIDE:A-B, stop:SIDE:A-B or "
                "occlude:SIDE:TARGET:A-B"
            )
        a, _, b = parts[-1].partition("-")
        start = Int("start", ge=0).parse(a, where=where)
        stop = Int("stop", gt=start).parse(b, where=where) if b.strip() else None
        if kind == "skew":
            value = Float("value_ms").parse(parts[1].strip().removesuffix("ms"), where=where)
            return cls("skew", start, stop, value_ms=value)
        side = Choice("side", SIDES).parse(parts[1], where=where)
        if kind == "occlude":
            target = ":".join(parts[2:-1]).strip()
            if not target:
                raise InputError(f"{where}: occlude needs a target name")
            return cls(kind, start, stop, side=side, target=target)
        return cls(kind, start, stop, side=side)


def parse_faults(
    text: str | Iterable[Fault | Knock | str] | None,
) -> tuple[Fault | Knock, ...]:
    """Faults from ``"freeze:right:30-33+skew:12:50-60"`` (``+`` separated) or a list."""
    if text is None or text == "":
        return ()
    from stereodist.sim.knock import is_knock_item, parse_knock  # rig knocks (sim/knock.py)

    items = text.split("+") if isinstance(text, str) else list(text)
    return tuple(
        f if not isinstance(f, str) else (parse_knock(f) if is_knock_item(f) else Fault.parse(f))
        for f in items
    )


def _mouth_texture(seed: int, size_px: tuple[int, int] = (240, 160)) -> NDArray[np.uint8]:
    rng = np.random.default_rng(seed)
    w, h = size_px
    noise = rng.normal(0.0, 1.0, (h // 8, w // 8)).astype(np.float32)
    img = cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)
    img = cv2.GaussianBlur(img, (0, 0), 3.0)
    img = (img - img.min()) / max(float(img.max() - img.min()), 1e-6)
    g = (40 + 180 * img).astype(np.uint8)
    return np.dstack([g, (0.8 * g + 30).astype(np.uint8), (0.6 * g + 80).astype(np.uint8)])


def build_scene(
    scene: AnimatedScene,
    t_s: float,
    *,
    rig: StereoRig | None = None,
    occlude: Sequence[tuple[str, str]] = (),
) -> list[tuple[Any, Any]]:
    """The renderable scene at time ``t_s`` (SIM's ``list[(object, Pose)]``).

    ARGUMENTS
        rig: (StereoRig)
            The rig (only needed to place an occluder in front of the right camera).
        occlude: ([(side, target name)])
            Add, per item, an occluder in front of that camera on its line of sight to the
            target (module docstring).
    """
    pos = scene.positions(t_s)
    r = scene.disc_radius_mm
    half = 2 * r  # each disc on a small sheet, 4 radii wide
    objects: list[tuple[Any, Any]] = []
    for k in (1, 2):
        name = f"red-circle-{k}"
        sheet = DiscSheet(
            np.array([[half, half]]), radius_mm=r, size_mm=(2 * half, 2 * half), name=name
        )
        objects.append((sheet, pose_facing(pos[name], anchor_obj=(half, half))))
    marker_name = f"marker:{scene.marker_id}"
    cup = aruco_marker_plane(scene.marker_id, size_mm=scene.marker_size_mm, name=marker_name)
    side_mm = cup.size_mm[0]
    tx, ty = scene.cup_tilt_deg
    objects.append(
        (
            cup,
            pose_facing(
                pos[marker_name], tilt_x_deg=tx, tilt_y_deg=ty, anchor_obj=(side_mm / 2,) * 2
            ),
        )
    )
    mw, mh = scene.mouth_size_mm
    mouth = TexturedPlane(
        _mouth_texture(scene.texture_seed),
        size_mm=(mw, mh),
        keypoints_mm=np.array([[mw / 2, mh / 2]]),
        name="mouth",
    )
    objects.append((mouth, pose_facing(pos["mouth"], anchor_obj=(mw / 2, mh / 2))))
    for j, (side, target) in enumerate(occlude):
        if target not in pos:
            raise InputError(f"occlude: unknown target {target!r} (targets: {scene.names})")
        if side == "left":
            origin = np.zeros(3)
        else:
            cam_rig = rig if rig is not None else seed_rig()
            origin = -cam_rig.R.T @ cam_rig.T  # the right camera's centre in L
        objects.append(_occluder(side, origin, pos[target], j))
    return objects


def _occluder(side: str, origin: NDArray, target_L: NDArray, j: int) -> tuple[Any, Any]:
    d = target_L - origin
    centre = origin + OCCLUDER_DISTANCE_MM * d / np.linalg.norm(d)
    s = OCCLUDER_SIZE_MM
    plane = TexturedPlane(
        np.full((4, 4, 3), 55, np.uint8), size_mm=(s, s), name=f"occluder-{side}-{j}"
    )
    return plane, pose_facing(centre, anchor_obj=(s / 2, s / 2))


def frame_truth(
    scene: AnimatedScene,
    rendered: RenderedPair,
    *,
    index: int,
    t_left_s: float,
    t_right_s: float,
    faults: Sequence[Fault | Knock] = (),
) -> dict[str, Any]:
    """JSON-ready truth of one frame (module docstring), from the renderer's exact truth.

    For a skewed frame the positions are those at ``t_left_s`` (what the left image
    shows); the right image shows the scene at ``t_right_s``.
    """
    targets: dict[str, Any] = {}
    marker_name = f"marker:{scene.marker_id}"
    for name in scene.names:
        tr = rendered.truth[name]
        k = 4 if name == marker_name else 0  # the marker's centre keypoint

        def px(a: NDArray, k: int = k) -> list[float] | None:
            return [float(v) for v in a[k]] if np.all(np.isfinite(a[k])) else None

        targets[name] = {
            "xyz_mm": [float(v) for v in tr.points_L[k]],
            "left_px": px(tr.px_left),
            "right_px": px(tr.px_right),
            "in_left": bool(tr.in_left[k]),
            "in_right": bool(tr.in_right[k]),
        }
    mt = rendered.truth[marker_name]
    marker = {
        "id": scene.marker_id,
        "dictionary": "DICT_4X4_50",
        "centre_mm": [float(v) for v in mt.points_L[4]],
        "corners_mm": mt.points_L[:4].tolist(),
        "corners_left_px": mt.px_left[:4].tolist(),
        "corners_right_px": mt.px_right[:4].tolist(),
    }
    distances = {
        f"{a}|{b}": float(np.linalg.norm(np.subtract(targets[a]["xyz_mm"], targets[b]["xyz_mm"])))
        for a, b in combinations(scene.names, 2)
    }
    active = [asdict(f) for f in faults if f.active(index)]
    return {
        "index": int(index),
        "t_left_s": float(t_left_s),
        "t_right_s": float(t_right_s),
        "targets": targets,
        "marker": marker,
        "distances_mm": distances,
        "distance_mm": distances["red-circle-1|red-circle-2"],
        "faults": active,
    }


def frame_seed(seed: int, index: int) -> int:
    """Noise seed of frame ``index`` (distinct per frame: no two frames are identical)."""
    return int(seed) * 1_000_003 + int(index)


@dataclass(frozen=True)
class FrameJob:
    """Everything needed to render frame ``index`` (picklable, for worker processes)."""

    scene: AnimatedScene
    rig: StereoRig
    index: int
    fps: float
    effects: Effects
    seed: int
    faults: tuple[Fault | Knock, ...] = field(default=())

    @property
    def t_left_s(self) -> float:
        return self.index / self.fps

    @property
    def render_rig(self) -> StereoRig:
        """The rig the frame is rendered with: ``rig`` after any knock (sim/knock.py)."""
        from stereodist.sim.knock import knocked_rig

        return knocked_rig(self.rig, self.faults, index=self.index, fps=self.fps)

    @property
    def render_scene(self) -> AnimatedScene:
        """The scene of this frame: ``scene`` with its goal moved by any jaw fault."""
        from stereodist.sim.knock import jaw_offset_mm

        dy = jaw_offset_mm(self.faults, index=self.index)
        if not dy:
            return self.scene
        g = self.scene.goal_mm
        return dataclasses.replace(self.scene, goal_mm=(g[0], g[1] + dy, g[2]))

    @property
    def t_right_s(self) -> float:
        skew = sum(
            f.value_ms or 0.0
            for f in self.faults
            if isinstance(f, Fault) and f.kind == "skew" and f.active(self.index)
        )
        return self.t_left_s + skew / 1000.0


def render_frame(job: FrameJob) -> tuple[NDArray[np.uint8], NDArray[np.uint8], dict[str, Any]]:
    """Render one animation frame: ``(left, right, truth)``; freeze/stop are not applied
    here (they concern delivery, see :class:`~stereodist.sources.sim.SimSource`)."""
    occ = [
        (f.side, f.target)
        for f in job.faults
        if isinstance(f, Fault) and f.kind == "occlude" and f.active(job.index)
        if f.side and f.target
    ]
    seed = frame_seed(job.seed, job.index)
    rig, scene = job.render_rig, job.render_scene  # knocks and jaw: sim/knock.py
    rp = render_pair(
        rig,
        build_scene(scene, job.t_left_s, rig=rig, occlude=occ),
        effects=job.effects,
        seed=seed,
    )
    left, right = rp.left, rp.right
    if job.t_right_s != job.t_left_s:
        rr = render_pair(
            rig,
            build_scene(scene, job.t_right_s, rig=rig, occlude=occ),
            effects=job.effects,
            seed=seed,
        )
        right = rr.right
    truth = frame_truth(
        scene,
        rp,
        index=job.index,
        t_left_s=job.t_left_s,
        t_right_s=job.t_right_s,
        faults=job.faults,
    )
    return left, right, truth


def _executor(workers: int) -> Executor:
    ctx = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


def render_in_order(
    jobs: Sequence[Any], render: Any, *, workers: int = 2, progress: bool = False
) -> Iterable[Any]:
    """``render(job)`` for every job, yielded in order, on ``workers`` processes (1: in
    this process), with a progress bar on stderr when ``progress``. ``render`` must be
    a module-level function (it is sent to the worker processes); warm any cache the
    workers should inherit (ray tables, textures) before the first item is taken."""
    from tqdm import tqdm

    if int(workers) != workers or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    bar = tqdm(total=len(jobs), desc="render", unit="pair", disable=not progress, file=sys.stderr)
    try:
        if workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield render(job)
                bar.update()
        else:
            with _executor(min(int(workers), len(jobs), os.cpu_count() or 1)) as ex:
                for out in ex.map(render, jobs, chunksize=1):
                    yield out
                    bar.update()
    finally:
        bar.close()


def render_frames(
    jobs: Sequence[FrameJob], *, workers: int = 2, progress: bool = False
) -> Iterable[tuple[NDArray[np.uint8], NDArray[np.uint8], dict[str, Any]]]:
    """Render jobs in order, on ``workers`` processes (1: in this process)."""
    if jobs:
        from stereodist.sim.render import ray_table

        ray_table(jobs[0].rig.left), ray_table(jobs[0].rig.right)  # once, before any fork
    yield from render_in_order(jobs, render_frame, workers=workers, progress=progress)


def open_mjpg_writer(
    path: str | Path, fps: float, size: tuple[int, int], quality: float, *, name: Any = None
) -> cv2.VideoWriter:
    """An opened MJPG ``cv2.VideoWriter`` at ``path`` (size (width, height), JPEG quality
    1-100); InputError naming ``name`` (default ``path``) when it cannot be opened."""
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), float(fps), tuple(size))
    if not vw.isOpened():
        raise InputError(f"{name if name is not None else path}: cannot write an MJPG video")
    vw.set(cv2.VIDEOWRITER_PROP_QUALITY, float(quality))
    return vw


def _write_frames(
    jobs: Sequence[FrameJob],
    writers: Sequence[Any],
    fl: Sequence[Fault | Knock],
    frames: list[dict[str, Any]],
    *,
    workers: int,
    progress: bool,
) -> None:
    """Render ``jobs`` into the two video writers, applying freeze/stop (write_videos)."""
    write_frame_pairs(render_frames(jobs, workers=workers, progress=progress), writers, fl, frames)


def write_frame_pairs(
    rendered: Iterable[tuple[Any, Any, dict[str, Any]]],
    writers: Sequence[Any],
    fl: Sequence[Any],
    frames: list[dict[str, Any]],
) -> None:
    """Write rendered ``(left, right, truth)`` items into the two video writers, applying
    the ``stop`` and ``freeze`` faults of ``fl`` (a view with no image, None, is not
    written either); each truth dict gains ``left_frame``/``right_frame`` (``rendered``,
    ``frozen`` or None) and is appended to ``frames``."""
    last: list[NDArray[np.uint8] | None] = [None, None]
    for i, (left, right, truth) in enumerate(rendered):
        for k, img in enumerate((left, right)):
            side = SIDES[k]
            stopped = any(f.kind == "stop" and f.side == side and f.active(i) for f in fl)
            if stopped or img is None:
                truth[f"{side}_frame"] = None
                continue
            frozen = any(f.kind == "freeze" and f.side == side and f.active(i) for f in fl)
            if frozen and last[k] is not None:
                img = last[k]
                truth[f"{side}_frame"] = "frozen"
            else:
                truth[f"{side}_frame"] = "rendered"
            writers[k].write(img)
            last[k] = img
        frames.append(truth)


def write_videos(
    out_dir: str | Path,
    n_frames: int,
    *,
    scene: AnimatedScene | None = None,
    rig: StereoRig | None = None,
    fps: float = 30.0,
    effects: Effects | None = None,
    faults: str | Sequence[Fault | str] | None = None,
    seed: int = 0,
    quality: int = 95,
    workers: int = 2,
    progress: bool = False,
) -> tuple[Path, Path, Path]:
    """Render an animation and write it as two MJPG videos plus per-frame truth.

    Writes ``left.avi``, ``right.avi`` (MJPG, ``fps``), ``truth.json`` and ``rig.yaml``
    (the true rig, OpenCV FileStorage, for ``--calib``) into ``out_dir``.

    Faults: ``freeze`` repeats that side's previous frame in its video; ``occlude`` is
    rendered; ``stop`` must run to the end (``stop:right:40-``): that video is shorter.
    ``skew`` cannot be represented in video files (their clock is the frame index) and
    is refused: inject it in the sim source.

    RETURNED VALUE
        (left.avi, right.avi, truth.json) paths. ``truth.json``: ``{"schema":
        "stereodist.sim_animation/1", "fps", "n_frames", "scene", "effects", "faults",
        "rig": "rig.yaml", "frames": [per-frame truth + "left_frame"/"right_frame": what each
        video shows at that index ("rendered", "frozen", or null past its end)]}``.
    """
    from stereodist.rigio.opencv import write_rig

    scene = scene or AnimatedScene()
    rig = rig or seed_rig()
    effects = effects if effects is not None else Effects()
    fl = parse_faults(faults)
    if n_frames < 1:
        raise InputError(f"n_frames must be >= 1, got {n_frames}")
    if not 1 <= quality <= 100:
        raise InputError(f"quality must be 1-100, got {quality}")
    for f in fl:
        if f.kind == "skew":
            raise InputError(
                "write_videos: a skew fault cannot be stored in video files; use the sim source"
            )
        if f.kind == "stop" and f.start == 0:
            raise InputError(f"write_videos: stop:{f.side}:0- would write an empty {f.side} video")
        if f.kind == "stop" and f.stop is not None and f.stop < n_frames:
            raise InputError(
                f"write_videos: stop:{f.side}:{f.start}-{f.stop} must run to the end "
                "(a video cannot pause); use stop:SIDE:START-"
            )
    from stereodist import fileio

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    w, h = rig.left.image_size
    paths = (out / "left.avi", out / "right.avi")
    jobs = [FrameJob(scene, rig, i, float(fps), effects, int(seed), fl) for i in range(n_frames)]
    frames: list[dict[str, Any]] = []
    # each video is written to a temporary file, renamed over its path when complete
    with contextlib.ExitStack() as stack:
        tmp_paths = [stack.enter_context(fileio.atomic_path(p)) for p in paths]
        writers: list[cv2.VideoWriter] = []
        try:
            for p, tmp in zip(paths, tmp_paths, strict=True):
                writers.append(open_mjpg_writer(tmp, fps, (w, h), quality, name=p))
            _write_frames(jobs, writers, fl, frames, workers=workers, progress=progress)
        finally:
            for vw in writers:
                vw.release()
    write_rig(rig, out / "rig.yaml")
    doc = {
        "schema": TRUTH_SCHEMA,
        "fps": float(fps),
        "n_frames": int(n_frames),
        "seed": int(seed),
        "quality": int(quality),
        "scene": asdict(scene),
        "effects": asdict(effects),
        "faults": [asdict(f) for f in fl],
        "rig": "rig.yaml",
        "frames": frames,
    }
    truth_path = out / "truth.json"
    fileio.write_text(truth_path, json.dumps(doc, indent=1))
    return paths[0], paths[1], truth_path
