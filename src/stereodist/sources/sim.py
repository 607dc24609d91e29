"""The simulator as a live source: the animated scene of ``stereodist.sim.animated``.

Frames are rendered by the SIM renderer (about 1-2 s per pair on this machine, slower
than real time), so the source runs on a simulated clock: pair ``i`` is at
``t = i / fps`` (the right timestamp adds any injected skew). Options:

- ``n_frames``: a finite run (EndOfStreamError after it); None: endless;
- ``prerender=True``: render all ``n_frames`` at ``open()`` on ``workers`` processes and
  serve them from memory (~1.8 MB per pair); ``loop=True`` then replays them forever
  (index and time keep increasing; faults and truth are those of frame
  ``index % n_frames``);
- ``cache_dir``: keep rendered frames as lossless PNG + truth, keyed by everything that
  determines them, and reuse them;
- ``realtime=True``: deliver pair ``i`` no earlier than ``i / fps`` after the first one.
  The renderer is slower than real time (~1-2 s per pair): paced pairs rendered on
  demand would all arrive late and be stale, so ``realtime=True`` renders all
  ``n_frames`` at ``open()`` like ``prerender=True`` (from ``cache_dir`` when there);
  it needs ``n_frames``;
- ``faults``: see :class:`~stereodist.sim.animated.Fault`; ``freeze`` repeats the side's
  last image, ``stop`` raises :class:`~stereodist.sources.base.SideLostError`.

``FramePair.truth`` is :func:`~stereodist.sim.animated.frame_truth`'s dict plus
``"delivered": {"left": "rendered"|"frozen", "right": ...}``.

SYNOPSIS
    >>> from stereodist.sources import open_source
    >>> src = open_source("sim:fps=30,speed_mm_s=20,n_frames=3,faults=freeze:right:1-2")
    >>> src.faults[0].kind, src.fps, src.n_frames
    ('freeze', 30.0, 3)
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereodist.errors import EndOfStreamError, InputError
from stereodist.rig import StereoRig
from stereodist.sim import Effects, seed_rig
from stereodist.sim.animated import (
    SIDES,
    AnimatedScene,
    Fault,
    FrameJob,
    parse_faults,
    render_frame,
    render_frames,
)
from stereodist.sources.base import Clock, FramePair, SideLostError, Source
from stereodist.sources.pacing import Pacer


def _effects(value: Effects | str | None) -> Effects:
    if value is None or value == "default":
        return Effects()
    if isinstance(value, Effects):
        return value
    if value == "none":
        return Effects.none()
    raise InputError(f"sim effects must be 'default', 'none' or an Effects, got {value!r}")


class SimSource(Source):
    """The animated simulated scene as a stereo source (module docstring).

    ARGUMENTS
        fps: (float)
            Simulated frame rate.
        speed_mm_s: (float, optional)
            Speed of the moving targets (overrides ``scene.speed_mm_s``).
        n_frames: (int, optional)
            Number of pairs (None: endless).
        faults: (str or list of Fault/str)
            ``"freeze:right:30-33+skew:12:50-60"`` or a list.
        effects: (Effects, "default" or "none")
        seed: (int)
            Noise seed (frame i uses ``frame_seed(seed, i)``).
        rig: (StereoRig, optional)
            The true rig (default ``seed_rig()``); also available as ``.rig``.
        scene: (AnimatedScene, optional)
        realtime, prerender, loop, workers, cache_dir, progress
            See the module docstring.
    """

    kind = "sim"

    def __init__(
        self,
        *,
        fps: float = 30.0,
        speed_mm_s: float | None = None,
        n_frames: int | None = None,
        faults: str | list[Fault | str] | None = None,
        effects: Effects | str | None = None,
        seed: int = 0,
        rig: StereoRig | None = None,
        scene: AnimatedScene | None = None,
        realtime: bool = False,
        prerender: bool = False,
        loop: bool = False,
        workers: int = 2,
        cache_dir: str | Path | None = None,
        progress: bool = False,
    ) -> None:
        super().__init__()
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"sim fps must be > 0, got {fps}")
        if n_frames is not None and int(n_frames) < 1:
            raise InputError(f"sim n_frames must be >= 1, got {n_frames}")
        if (prerender or loop or realtime) and n_frames is None:
            raise InputError(
                "sim: prerender/loop/realtime need n_frames (realtime renders every pair at "
                "open: the renderer is slower than real time)"
            )
        self.fps = float(fps)
        self.n_frames = None if n_frames is None else int(n_frames)
        scene = scene or AnimatedScene()
        self.scene = replace(scene, speed_mm_s=float(speed_mm_s)) if speed_mm_s else scene
        self.faults = parse_faults(faults)
        for f in self.faults:
            if isinstance(f, Fault) and f.kind == "occlude" and f.target not in self.scene.names:
                raise InputError(
                    f"sim fault occlude: unknown target {f.target!r} (targets: {self.scene.names})"
                )
        self.effects = _effects(effects)
        self.seed = int(seed)
        self.rig = rig or seed_rig()
        self.realtime = bool(realtime)
        self.prerender = bool(prerender)
        self.loop = bool(loop)
        self.workers = int(workers)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.progress = bool(progress)
        self._frames: list[tuple[np.ndarray, np.ndarray, dict[str, Any]]] = []
        self._last: list[np.ndarray | None] = [None, None]
        self._pacer = Pacer()

    @property
    def clock(self) -> Clock:
        return "sim"

    @property
    def is_live(self) -> bool:
        """Live only when paced to real time (``realtime=True``); rendering as fast as
        it can, the simulator behaves like a file (every pair measured)."""
        return self.realtime

    def describe(self) -> str:
        return f"sim source ({self.fps:g} fps, {self.scene.speed_mm_s:g} mm/s)"

    # -- rendering ---------------------------------------------------------------------
    def job(self, index: int) -> FrameJob:
        """The render job of frame ``index``."""
        return FrameJob(self.scene, self.rig, index, self.fps, self.effects, self.seed, self.faults)

    def _key(self, job: FrameJob) -> str:
        render_faults = [
            asdict(f)
            for f in job.faults
            if f.kind in ("occlude", "skew", "jaw") and f.active(job.index)
        ]
        rig = job.render_rig  # knocked (sim/knock.py)
        h = hashlib.sha1()
        for a in (rig.left.K, rig.left.dist, rig.right.K, rig.right.dist, rig.R, rig.T):
            h.update(np.ascontiguousarray(a, np.float64).tobytes())
        h.update(
            json.dumps(
                [
                    asdict(job.scene),
                    asdict(job.effects),
                    job.fps,
                    job.seed,
                    job.index,
                    render_faults,
                ],
                sort_keys=True,
            ).encode()
        )
        return h.hexdigest()[:20]

    def _cached(self, job: FrameJob):
        if self.cache_dir is None:
            return None
        stem = self.cache_dir / self._key(job)
        paths = [Path(f"{stem}_left.png"), Path(f"{stem}_right.png"), Path(f"{stem}.json")]
        if not all(p.is_file() for p in paths):
            return None
        left = cv2.imread(str(paths[0]), cv2.IMREAD_COLOR)
        right = cv2.imread(str(paths[1]), cv2.IMREAD_COLOR)
        if left is None or right is None:
            return None
        return left, right, json.loads(paths[2].read_text())

    def _store(self, job: FrameJob, frame) -> None:
        """Write a frame to the cache dir atomically (temp file + rename), so concurrent
        processes sharing the dir never read a partial file."""
        if self.cache_dir is None:
            return
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        stem = self.cache_dir / self._key(job)
        left, right, truth = frame
        tag = f"{os.getpid()}-{threading.get_ident()}"
        for side, img in (("left", left), ("right", right)):
            tmp = f"{stem}_{side}.{tag}.tmp.png"
            if not cv2.imwrite(tmp, img, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
                raise InputError(f"sim cache_dir {self.cache_dir}: cannot write {tmp}")
            os.replace(tmp, f"{stem}_{side}.png")
        tmp = f"{stem}.{tag}.tmp.json"
        Path(tmp).write_text(json.dumps(truth))
        os.replace(tmp, f"{stem}.json")  # last: its presence marks a complete entry

    def render(self, index: int):
        """``(left, right, truth)`` of frame ``index`` (from the cache dir when there)."""
        job = self.job(index)
        got = self._cached(job)
        if got is None:
            got = render_frame(job)
            self._store(job, got)
        return got

    def _prerender(self) -> None:
        assert self.n_frames is not None
        jobs = [self.job(i) for i in range(self.n_frames)]
        frames: list[Any] = [self._cached(j) for j in jobs]
        # a frame whose camera is stopped is never delivered: do not render it
        stopped = {
            j.index
            for j in jobs
            if any(f.kind == "stop" and f.active(j.index) for f in self.faults)
        }
        todo = [
            j for j, f in zip(jobs, frames, strict=True) if f is None and j.index not in stopped
        ]
        for job, frame in zip(
            todo, render_frames(todo, workers=self.workers, progress=self.progress), strict=True
        ):
            self._store(job, frame)
            frames[job.index] = frame
        self._frames = frames

    # -- Source ------------------------------------------------------------------------
    def _open(self) -> None:
        self._last = [None, None]
        self._pacer.reset()
        if self.realtime and self.n_frames is None:
            raise InputError("sim: realtime needs n_frames (every pair is rendered at open)")
        # realtime: a pair rendered on demand (~1 s) would be stale before it is read
        if (self.prerender or self.realtime) and not self._frames:
            self._prerender()

    def _close(self) -> None:
        pass

    def _read(self, index: int) -> FramePair:
        if self.n_frames is not None and index >= self.n_frames and not self.loop:
            raise EndOfStreamError(f"{self.describe()}: all {self.n_frames} frames delivered")
        r = index % self.n_frames if self.loop and self.n_frames else index
        active = [f for f in self.faults if f.active(r)]
        for f in active:
            if f.kind == "stop":
                raise SideLostError(
                    f"{self.describe()}: {f.side} camera stopped (injected) at pair {index}",
                    side=f.side,  # type: ignore[arg-type]
                    index=index,
                )
        left, right, truth = self._frames[r] if self._frames else self.render(r)
        images = [left, right]
        delivered = {}
        for k, side in enumerate(SIDES):
            frozen = any(f.kind == "freeze" and f.side == side for f in active)
            if frozen and self._last[k] is not None:
                images[k] = self._last[k]
                delivered[side] = "frozen"
            else:
                delivered[side] = "rendered"
            self._last[k] = images[k]
        skew_s = (
            sum(f.value_ms or 0.0 for f in active if isinstance(f, Fault) and f.kind == "skew")
            / 1000.0
        )
        t_left = index / self.fps
        if self.realtime:
            self._pacer.wait(t_left)
        truth = {**truth, "index": index, "t_left_s": t_left, "t_right_s": t_left + skew_s}
        truth["delivered"] = delivered
        return FramePair(
            index=index,
            left=images[0],
            right=images[1],
            t_left_s=t_left,
            t_right_s=t_left + skew_s,
            truth=truth,
            meta={"render_index": r},
        )

    def _properties(self) -> dict[str, Any]:
        w, h = self.rig.left.image_size
        return {
            "width": w,
            "height": h,
            "fps": self.fps,
            "backend": "stereodist.sim",
            "clock": "sim",
            "n_frames": self.n_frames,
            "speed_mm_s": self.scene.speed_mm_s,
            "period_s": self.scene.period_s,
            "targets": list(self.scene.names),
            "faults": [asdict(f) for f in self.faults],
            "realtime": self.realtime,
            "baseline_mm": float(self.rig.baseline_mm),
        }
