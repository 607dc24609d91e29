"""A teaching sequence: a red disc held at the closed lips, with hand tremor.

For ``stereodist teach mouth``: the wearer (the drinking scene's face and helmet
cameras, :class:`~stereodist.sim.drinking.DrinkingScene`, head still by default) holds
a red disc (radius ``disc_radius_mm``, on a white card tangent to the face) with its
centre ``offset_mm`` in front of the mouth centre, along the face's outward normal. The
hand trembles: per axis of the face frame a sum of three sinusoids (3.1, 5.3, 8.7 Hz,
seeded phases) scaled to ``tremor_mm`` RMS. ``drift_mm_s`` (face frame) adds a steady
motion: a target that is *not* held still (``teach`` must refuse it). From
``removed_s`` on (None: never) the disc and its card are taken away, the head unmoved:
the lips in view, for ``teach mouth``'s record of the face-mouth lips point against the
taught point (docs/mouth.md, "The lips record").

Truth per frame (JSON-ready): ``disc`` (its centre: ``xyz_mm`` in L, exact ``left_px``/
``right_px``, ``in_left``/``in_right``; None once the disc is taken away), ``mouth``
(same keys), ``t_s``; the header of
``truth.json`` (schema ``stereodist.sim_teach/1``) adds ``disc_mean_mm`` (the mean
disc centre over the written frames with the disc: what a taught point should be),
``mouth_rest_mm``, ``moving`` and ``lips_frames`` (the frames without the disc).

SYNOPSIS
    >>> import numpy as np
    >>> scene = TeachScene()
    >>> c = [scene.disc_centre_H(t) for t in np.arange(0, 2, 1 / 30)]
    >>> bool(0.2 < np.std(np.asarray(c), axis=0).mean() < 0.4)   # tremor_mm = 0.3 RMS
    True
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.projection import project
from stereodist.rig import StereoRig
from stereodist.sim.animated import frame_seed, open_mjpg_writer, render_in_order
from stereodist.sim.drinking import DrinkingScene
from stereodist.sim.effects import Effects
from stereodist.sim.render import VISIBLE, point_states, render_image
from stereodist.sim.rigs import seed_rig
from stereodist.sim.scene import DiscSheet

TRUTH_SCHEMA = "stereodist.sim_teach/1"
TREMOR_HZ = (3.1, 5.3, 8.7)


def _still_head() -> DrinkingScene:
    return DrinkingScene(head_motion_mm=(0.0, 0.0, 0.0), head_motion_deg=(0.0, 0.0, 0.0))


@dataclass(frozen=True)
class TeachScene:
    """Configuration of the teaching sequence (keyword-only, validated, frozen)."""

    drinking: DrinkingScene = field(default_factory=_still_head)
    disc_radius_mm: float = 4.0  # the seed's 8 mm red discs
    card_mm: float = 18.0
    offset_mm: float = 1.0
    tremor_mm: float = 0.3
    drift_mm_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tremor_seed: int = 0
    removed_s: float | None = None

    def __post_init__(self) -> None:
        if not 0 < 2 * self.disc_radius_mm < self.card_mm:
            raise InputError(
                f"need 0 < 2 disc_radius_mm < card_mm, got {self.disc_radius_mm}, {self.card_mm}"
            )
        if not (self.tremor_mm >= 0 and self.offset_mm >= 0):
            raise InputError("tremor_mm and offset_mm must be >= 0")
        if self.removed_s is not None and not self.removed_s >= 0:
            raise InputError(f"removed_s must be >= 0 or None, got {self.removed_s}")

    def disc_in_view(self, t_s: float) -> bool:
        """Whether the disc is held at the lips at ``t_s`` (not yet taken away)."""
        return self.removed_s is None or t_s < self.removed_s

    @property
    def moving(self) -> bool:
        return bool(np.any(np.asarray(self.drift_mm_s) != 0))

    def _frame_H(self) -> tuple[NDArray, NDArray]:
        """Mouth point (3,) and the outward unit normal there (3,), face frame."""
        f = self.drinking.face
        m = f.lip_points()["mouth"]
        _, n = f.shade(m[None], np.zeros(1, np.int64))
        n = n[0] if n[0, 2] < 0 else -n[0]
        return m, n

    def disc_centre_H(self, t_s: float) -> NDArray[np.float64]:
        """The disc's centre at ``t_s`` in the face frame (mm)."""
        m, n = self._frame_H()
        rng = np.random.default_rng([20261215, int(self.tremor_seed)])
        phases = rng.uniform(0, 2 * np.pi, (3, len(TREMOR_HZ)))
        amp = self.tremor_mm / math.sqrt(len(TREMOR_HZ) / 2)  # RMS of the sum = tremor_mm
        w = np.sin(2 * np.pi * np.asarray(TREMOR_HZ) * t_s + phases).sum(axis=1)
        return m + self.offset_mm * n + amp * w + np.asarray(self.drift_mm_s) * t_s

    def scene_at(self, t_s: float) -> tuple[list[tuple[Any, Any]], NDArray, NDArray]:
        """(renderable scene, disc centre in L, mouth in L) at ``t_s``."""
        R_H, t_H = self.drinking.head_pose(t_s)
        m, n = self._frame_H()
        c = self.disc_centre_H(t_s)
        z = -n  # the card's z points into the face (away from its printed side)
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R_card = R_H @ np.stack([x, y, z], axis=1)
        h = self.card_mm / 2
        card = DiscSheet(
            np.array([[h, h]]), radius_mm=self.disc_radius_mm, size_mm=(2 * h, 2 * h), name="disc"
        )
        c_L = R_H @ c + t_H
        t_card = c_L - R_card @ np.array([h, h, 0.0])
        face = self.drinking.face
        objects: list[tuple[Any, Any]] = [(face, (R_H, t_H))]
        if self.disc_in_view(t_s):
            objects.append((card, (R_card, t_card)))
        return objects, c_L, R_H @ m + t_H


def _point(rig: StereoRig, scene, X: NDArray) -> dict[str, Any]:
    sl, sr = point_states(rig, scene, X[None])
    pl = project(X[None], rig.left.K, rig.left.dist)[0]
    pr = project((rig.R @ X + rig.T)[None], rig.right.K, rig.right.dist)[0]
    return {
        "xyz_mm": [float(v) for v in X],
        "left_px": [float(v) for v in pl] if np.all(np.isfinite(pl)) else None,
        "right_px": [float(v) for v in pr] if np.all(np.isfinite(pr)) else None,
        "in_left": bool(sl[0] == VISIBLE),
        "in_right": bool(sr[0] == VISIBLE),
    }


@dataclass(frozen=True)
class TeachJob:
    scene: TeachScene
    rig: StereoRig
    index: int
    fps: float
    effects: Effects
    seed: int


def render_teach_frame(job: TeachJob) -> tuple[NDArray[np.uint8], NDArray[np.uint8], dict]:
    """Render frame ``job.index`` (t = index / fps): ``(left, right, truth)``."""
    t = job.index / job.fps
    objects, disc_L, mouth_L = job.scene.scene_at(t)
    seed = frame_seed(job.seed, job.index)
    left = render_image(job.rig, objects, "left", effects=job.effects, seed=seed)
    right = render_image(job.rig, objects, "right", effects=job.effects, seed=seed)
    truth = {
        "index": int(job.index),
        "t_s": float(t),
        "disc": _point(job.rig, objects, disc_L) if job.scene.disc_in_view(t) else None,
        "mouth": _point(job.rig, objects, mouth_L),
    }
    return left, right, truth


def _render(jobs: Sequence[TeachJob], workers: int) -> Iterable[tuple]:
    from stereodist.sim.render import ray_table

    if jobs:
        ray_table(jobs[0].rig.left), ray_table(jobs[0].rig.right)
        jobs[0].scene.drinking.face  # noqa: B018  (load the photo before any fork)
    yield from render_in_order(jobs, render_teach_frame, workers=workers)


def write_teach(
    out_dir: str | Path,
    n_frames: int,
    *,
    scene: TeachScene | None = None,
    rig: StereoRig | None = None,
    fps: float = 30.0,
    effects: Effects | None = None,
    seed: int = 0,
    quality: int = 95,
    workers: int = 2,
) -> tuple[Path, Path, Path]:
    """Write the teaching sequence: ``left.avi``, ``right.avi`` (MJPG), ``truth.json``,
    ``rig_truth.yaml`` in ``out_dir`` (module docstring for the truth).

    RETURNED VALUE
        (left.avi, right.avi, truth.json) paths.
    """
    from stereodist.rigio.opencv import write_rig

    scene = scene or TeachScene()
    rig = rig or seed_rig()
    effects = effects if effects is not None else Effects()
    if n_frames < 1:
        raise InputError(f"n_frames must be >= 1, got {n_frames}")
    if not 1 <= quality <= 100:
        raise InputError(f"quality must be 1-100, got {quality}")
    if int(workers) != workers or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    w, h = rig.left.image_size
    paths = (out / "left.avi", out / "right.avi")
    writers = [open_mjpg_writer(p, fps, (w, h), quality) for p in paths]
    jobs = [TeachJob(scene, rig, i, float(fps), effects, int(seed)) for i in range(n_frames)]
    frames = []
    try:
        for left, right, truth in _render(jobs, workers):
            writers[0].write(left)
            writers[1].write(right)
            frames.append(truth)
    finally:
        for vw in writers:
            vw.release()
    write_rig(rig, out / "rig_truth.yaml")
    R0, t0 = scene.drinking.rest_head_pose()
    doc = {
        "schema": TRUTH_SCHEMA,
        "fps": float(fps),
        "n_frames": int(n_frames),
        "seed": int(seed),
        "quality": int(quality),
        "scene": asdict(scene),
        "effects": asdict(effects),
        "rig": "rig_truth.yaml",
        "moving": scene.moving,
        "disc_mean_mm": np.mean(
            [f["disc"]["xyz_mm"] for f in frames if f["disc"] is not None], axis=0
        ).tolist()
        if any(f["disc"] is not None for f in frames)
        else None,
        "lips_frames": sum(f["disc"] is None for f in frames),
        "mouth_rest_mm": (R0 @ scene.drinking.face.lip_points()["mouth"] + t0).tolist(),
        "frames": frames,
    }
    truth_path = out / "truth.json"
    truth_path.write_text(json.dumps(doc, indent=1))
    return paths[0], paths[1], truth_path
