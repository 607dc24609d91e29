"""Scenes of two red discs on a sheet (the seed's distance experiments), randomly posed.

SYNOPSIS
    >>> from stereodist.sim import seed_rig
    >>> from stereodist.sim.discs import disc_pair_scenes
    >>> scenes, info = disc_pair_scenes(seed_rig(), n=3, seed=0)
    >>> len(scenes), sorted(info[0])
    (3, ['depth_mm', 'distance_mm', 'tilt_deg'])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError, TargetError
from stereodist.geometry.projection import project, undistort
from stereodist.rig import StereoRig
from stereodist.sim.scene import DiscSheet, pose_facing

EDGE_MARGIN_PX = 3.0


def _rim_visible(rig: StereoRig, rim_L: NDArray) -> bool:
    w, h = rig.image_size
    m = EDGE_MARGIN_PX
    for cam, X in ((rig.left, rim_L), (rig.right, rim_L @ rig.R.T + rig.T)):
        if np.any(X[:, 2] <= 1):
            return False
        q = project(X, cam.K, cam.dist)
        if not np.all(np.isfinite(q)):
            return False
        if q[:, 0].min() < m or q[:, 0].max() > w - 1 - m:
            return False
        if q[:, 1].min() < m or q[:, 1].max() > h - 1 - m:
            return False
    return True


def disc_pair_scenes(
    rig: StereoRig,
    *,
    n: int,
    seed: int = 0,
    depth_mm: tuple[float, float] = (80.0, 200.0),
    separation_mm: tuple[float, float] = (10.0, 100.0),
    tilts_deg: tuple[float, ...] = (0.0, 30.0),
    radius_mm: float = 4.0,
) -> tuple[list[list], list[dict]]:
    """n scenes of two discs on a sheet, both discs wholly inside both images.

    The sheet's centre is at a depth drawn from ``depth_mm``; the discs sit
    ``separation`` apart along the sheet's x axis; the sheet is tilted about the
    camera's y axis by one of ``tilts_deg`` (so the discs' depths differ, as on the
    seed's tilted sheet), and aimed at a random pixel, slid toward the stereo centre
    until both discs fit (or the separation is halved).

    RETURNED VALUE
        (scenes, info): scenes[i] is ``[(DiscSheet, Pose)]`` (object name "discs");
        info[i] has ``distance_mm`` (true centre-to-centre distance), ``depth_mm``,
        ``tilt_deg``.
    """
    if int(n) != n or n < 1:
        raise InputError(f"n must be a positive integer, got {n!r}")
    lo, hi = depth_mm
    if not 0 < lo <= hi:
        raise InputError(f"depth_mm must be (near, far) with 0 < near <= far, got {depth_mm}")
    s_lo, s_hi = separation_mm
    if not 2 * radius_mm < s_lo <= s_hi:
        raise InputError(
            f"separation_mm must be (min, max) with min > the disc diameter, got {separation_mm}"
        )
    rng = np.random.default_rng([int(seed), 11])
    w, h = rig.image_size
    scenes, info = [], []
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    for i in range(n):
        z = rng.uniform(lo, hi)
        sep = rng.uniform(s_lo, s_hi)
        tilt = float(tilts_deg[i % len(tilts_deg)])
        target = np.array([rng.uniform(0, w), rng.uniform(0, h)]) - 0.5
        mid = project(np.array([rig.baseline_mm / 2, 0.0, z]), rig.left.K, rig.left.dist)
        found = None
        for _ in range(8):
            margin = 3 * radius_mm
            centres = np.array([[margin, margin], [margin + sep, margin]])
            size = (sep + 2 * margin, 2 * margin)
            rim = np.concatenate(
                [c + radius_mm * np.stack([np.cos(ang), np.sin(ang)], 1) for c in centres]
            )
            rim3 = np.c_[rim, np.zeros(len(rim))]
            for step in range(11):
                px = mid + (target - mid) * (1 - step / 10)
                nrm = undistort(px[None], rig.left.K, rig.left.dist)[0]
                pose = pose_facing(
                    np.array([nrm[0], nrm[1], 1.0]) * z,
                    tilt_y_deg=tilt,
                    anchor_obj=(size[0] / 2, size[1] / 2),
                )
                if _rim_visible(rig, rim3 @ pose[0].T + pose[1]):
                    found = (centres, size, pose)
                    break
            if found:
                break
            sep = max(s_lo, sep / 2) if sep > s_lo else sep
            z *= 1.1
        if found is None:
            raise TargetError(f"disc_pair_scenes: no pose of scene {i} keeps both discs in view")
        centres, size, pose = found
        sheet = DiscSheet(centres, radius_mm=radius_mm, size_mm=size)
        scenes.append([(sheet, pose)])
        info.append({"distance_mm": float(sep), "depth_mm": float(z), "tilt_deg": tilt})
    return scenes, info
