"""Rendered knock sequences for the rig-health tests (cached per session).

The animated scene (two red discs, the cup marker, the fixed textured "mouth") is
rendered at ``K`` scene times with the true rig, and the right view again with the
right camera knocked (sim/knock.py) by yaw, pitch or roll. The left view of a
right-camera knock is the unknocked one (same noise seed), so only the right view is
rendered again. A sequence plays the scene times back and forth (0..K-1..0...), so the
discs keep moving and no two consecutive pairs are identical.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

K = 6  # distinct scene times
SPEED_MM_S = 30.0
FPS = 30.0
KNOCK_DEG = 0.3
KNOCKS = {
    "yaw": (0.0, KNOCK_DEG, 0.0),
    "pitch": (KNOCK_DEG, 0.0, 0.0),
    "roll": (0.0, 0.0, KNOCK_DEG),
}


def _job(k: int):
    from stereodist.sim import Effects, seed_rig
    from stereodist.sim.animated import AnimatedScene, FrameJob

    return FrameJob(AnimatedScene(speed_mm_s=SPEED_MM_S), seed_rig(), k, FPS, Effects(), 3)


def _render(k: int):
    from stereodist.sim.animated import build_scene, frame_seed, render_frame
    from stereodist.sim.knock import rotate_right_camera
    from stereodist.sim.render import render_image

    job = _job(k)
    left, right, truth = render_frame(job)
    out = {"left": left, "right": right, "d": truth["distance_mm"]}
    scene = build_scene(job.scene, job.t_left_s)
    for name, w in KNOCKS.items():
        bent = rotate_right_camera(job.rig, np.radians(w))
        out[name] = render_image(
            bent, scene, "right", effects=job.effects, seed=frame_seed(job.seed, k)
        )
    out["mouth_left_px"] = np.array(truth["targets"]["mouth"]["left_px"])
    return out


@dataclass
class KnockFrames:
    left: np.ndarray  # (K, H, W, 3)
    right: dict[str, np.ndarray]  # "none", "yaw", "pitch", "roll" -> (K, H, W, 3)
    distance_mm: np.ndarray  # (K,) true disc-disc distance
    mouth_left_px: np.ndarray  # (2,)

    def sequence(self, n: int, *, knock: str = "none", at: int = 10):
        """FramePairs 0..n-1: scene times back and forth; ``knock`` from pair ``at``."""
        from stereodist.sources.base import FramePair

        period = 2 * (K - 1)
        for i in range(n):
            j = i % period
            k = j if j < K else period - j
            right = self.right[knock if i >= at else "none"][k]
            t = i / FPS
            pair = FramePair(index=i, left=self.left[k], right=right, t_left_s=t, t_right_s=t)
            yield pair, float(self.distance_mm[k])


def load(root: Path) -> KnockFrames:
    f = root / "knock_frames.npz"
    if not f.exists():
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(2) as ex:
            frames = list(ex.map(_render, range(K)))
        np.savez(
            f,
            left=np.array([x["left"] for x in frames]),
            none=np.array([x["right"] for x in frames]),
            **{n: np.array([x[n] for x in frames]) for n in KNOCKS},
            d=np.array([x["d"] for x in frames]),
            mouth=frames[0]["mouth_left_px"],
        )
    z = np.load(f)
    return KnockFrames(
        z["left"],
        {n: z[n] for n in ("none", *KNOCKS)},
        z["d"],
        z["mouth"],
    )
