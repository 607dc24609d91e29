"""Benchmark of the drinking scene: cup rim + a fixed mouth point, pairs per second.

:func:`bench_drinking` renders a short sequence of a cup rim approaching (a planar
stand-in, :class:`RimSheet`: a bright rim annulus, the darker inner wall and liquid,
on a dark surround, whose outer edge is a 3D circle of exact truth) on the seed rig,
decodes nothing at run time (the frames are in memory, as a source delivers them),
and times, on one core, per pair: the ``cup-rim`` target's ``locate`` (tracking) plus
the distance to a fixed mouth point with its σ; and the same with a naive baseline
that searches the whole image every pair (EdgeDrawing in both views, no tracking).

SYNOPSIS
    >>> from stereodist.bench.drinking import bench_drinking
    >>> r = bench_drinking(frames=4, repeats=1)        # doctest: +SKIP
    >>> r["tracked_pairs_per_s"] > r["full_pairs_per_s"]   # doctest: +SKIP
    True
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["RimSheet", "bench_drinking", "rim_truth", "rim_sequence"]

RIM_DN = 215.0  # the rim's top (white ceramic)
INNER_WALL_DN = 135.0
LIQUID_DN = 60.0
SURROUND_DN = 70.0


@dataclass(frozen=True, eq=False)
class RimSheet:
    """A planar stand-in for a cup seen from above: concentric rings on a sheet.

    The sheet's plane is the rim's plane; the rim (outer edge) is the circle of radius
    ``radius_mm`` about the sheet origin, ``rim_width_mm`` wide (the rim's top), inside
    it the inner wall and, from ``liquid_frac`` of the radius, the liquid; the surround
    is dark. Grey (``channels = 1``). A scene object for ``stereodist.sim.render_pair``.
    """

    radius_mm: float = 40.0
    rim_width_mm: float = 4.0
    liquid_frac: float = 0.7
    name: str = "cup"
    margin: float = 1.5

    channels = 1

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        m = self.margin * self.radius_mm
        return -m, -m, m, m

    def albedo(self, uv: NDArray) -> NDArray[np.float32]:
        r = np.hypot(uv[:, 0], uv[:, 1])
        out = np.full(len(uv), SURROUND_DN, np.float32)
        out[r < self.radius_mm] = RIM_DN
        out[r < self.radius_mm - self.rim_width_mm] = INNER_WALL_DN
        out[r < self.liquid_frac * self.radius_mm] = LIQUID_DN
        return out

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        return np.zeros((1, 2)), np.zeros(1, np.int64)


def rim_truth(pose: tuple[NDArray, NDArray], radius_mm: float):
    """(centre (3,), unit normal (3,) towards the camera, radius) in frame L of a
    RimSheet placed at ``pose``."""
    R, t = (np.asarray(a, np.float64) for a in pose)
    n = R[:, 2].copy()
    if n @ t > 0:
        n = -n
    return t.copy(), n, float(radius_mm)


def rim_sequence(frames: int, *, radius_mm: float = 40.0) -> list[dict[str, Any]]:
    """Poses of a rim approaching from 250 to 100 mm while tilting 35° -> 15°."""
    from stereodist.sim import pose_facing

    out = []
    for k in range(frames):
        s = k / max(frames - 1, 1)
        z = 250.0 - 150.0 * s
        pose = pose_facing((15.0 - 10 * s, 25.0 - 5 * s, z), tilt_x_deg=35.0 - 20.0 * s)
        out.append({"pose": pose, "truth": rim_truth(pose, radius_mm)})
    return out


def bench_drinking(
    *, frames: int = 24, repeats: int = 3, mouth_mm: tuple[float, float, float] = (0, 40, 60)
) -> dict[str, float]:
    """Pairs per second of cup-rim + fixed mouth, tracked vs full search every pair.

    ARGUMENTS
        frames: rendered pairs in the sequence (rendering is not timed).
        repeats: passes over the sequence per method (the best is kept).
        mouth_mm: the fixed mouth point (frame L, mm).

    RETURNED VALUE
        dict: ``tracked_pairs_per_s``, ``full_pairs_per_s``, ``speedup``,
        ``tracked_ms``, ``full_ms`` (per pair), ``max_centre_err_mm`` (tracked, vs
        truth), ``valid_share``.
    """
    import cv2

    from stereodist.geometry.primitives import Point3D, primitive_distance
    from stereodist.live.stereo import SparseStereo
    from stereodist.sim import Effects, render_pair, seed_rig
    from stereodist.targets.cup_rim import CupRimTarget, _tables

    cv2.setNumThreads(1)
    rig = seed_rig()
    stereo = SparseStereo(rig)
    _tables(stereo)  # the one-time lookup tables, not timed
    seq = rim_sequence(frames)
    sheet = RimSheet()
    pairs = [render_pair(rig, [(sheet, s["pose"])], effects=Effects(), seed=k) for k, s in enumerate(seq)]
    mouth = Point3D(np.asarray(mouth_mm, np.float64), np.eye(3) * 0.01)

    def run(track: bool) -> tuple[float, float, float]:
        best = np.inf
        err, valid = 0.0, 0
        for _ in range(repeats):
            tgt = CupRimTarget()
            err, valid = 0.0, 0
            t0 = time.perf_counter()
            for p, s in zip(pairs, seq, strict=True):
                if not track:
                    tgt.reset()
                [obs] = tgt.locate(p.left, p.right, stereo)
                if obs.circle is not None:
                    primitive_distance(mouth, obs.circle)
                    err = max(err, float(np.linalg.norm(obs.circle.centre - s["truth"][0])))
                    valid += not obs.flags
            best = min(best, time.perf_counter() - t0)
        return best / len(pairs), err, valid / len(pairs)

    t_track, err, vshare = run(True)
    t_full, _, _ = run(False)
    return {
        "tracked_ms": 1e3 * t_track,
        "full_ms": 1e3 * t_full,
        "tracked_pairs_per_s": 1.0 / t_track,
        "full_pairs_per_s": 1.0 / t_full,
        "speedup": t_full / t_track,
        "max_centre_err_mm": err,
        "valid_share": vshare,
    }
