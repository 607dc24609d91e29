"""Calibration sets: diverse board poses, rendered on both cores, written as a dataset.

SYNOPSIS
    >>> from stereodist.boards import Chessboard
    >>> from stereodist.sim import calibration_poses, seed_rig
    >>> poses = calibration_poses(seed_rig(), Chessboard(inner=(9, 6), square_mm=10.0), n=5)
    >>> len(poses), poses[0][0].shape, poses[0][1].shape
    (5, (3, 3), (3,))
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereodist.boards import CharucoBoard, Chessboard
from stereodist.errors import InputError, TargetError
from stereodist.geometry.projection import project, undistort
from stereodist.rig import Camera, StereoRig
from stereodist.sim.effects import Effects
from stereodist.sim.render import RenderedPair, ray_table, render_pair
from stereodist.sim.scene import Pose, pose_facing, target_for_board

MAX_TILT_DEG = 40.0
MAX_ROLL_DEG = 30.0
MAX_VIEW_ANGLE_DEG = 60.0  # between the board normal and the line of sight, each camera
MIN_SQUARE_PX = 8.0  # shortest projected side of a square (foreshortened), each camera
EDGE_MARGIN_PX = 2.0  # full_view: the board outline stays this far inside the image
PARTIAL_MIN_FRACTION = 0.35  # full_view=False: corners seen by both cameras, at least


def _in_image(camera: Camera, X: NDArray) -> NDArray[np.bool_]:
    """(N, 3) points in the camera frame -> (N,) inside the image (2 px margin), no fold."""
    w, h = camera.image_size
    q = project(X, camera.K, camera.dist)
    m = EDGE_MARGIN_PX
    ok: NDArray[np.bool_] = np.all(np.isfinite(q), axis=1)
    q0 = np.where(ok[:, None], q, 0.0)
    ok &= (q0[:, 0] >= m - 0.5) & (q0[:, 0] <= w - 0.5 - m)
    ok &= (q0[:, 1] >= m - 0.5) & (q0[:, 1] <= h - 0.5 - m)
    if ok.any():
        with np.errstate(invalid="ignore", divide="ignore"):
            nrm = X[:, :2] / X[:, 2:3]
        ok &= np.linalg.norm(undistort(q0, camera.K, camera.dist) - nrm, axis=1) < 1e-6
    return ok


def _outline(board: Chessboard | CharucoBoard, margin_mm: float, n_side: int = 12) -> NDArray:
    w, h = board.size_mm
    m = margin_mm
    t = np.linspace(0.0, 1.0, n_side, endpoint=False)
    x0, y0, x1, y1 = -m, -m, w + m, h + m
    pts = np.concatenate(
        [
            np.stack([x0 + (x1 - x0) * t, np.full_like(t, y0)], 1),
            np.stack([np.full_like(t, x1), y0 + (y1 - y0) * t], 1),
            np.stack([x1 - (x1 - x0) * t, np.full_like(t, y1)], 1),
            np.stack([np.full_like(t, x0), y1 - (y1 - y0) * t], 1),
        ]
    )
    return np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)


def _fits(
    rig: StereoRig,
    pose: Pose,
    outline: NDArray,
    corners: NDArray,
    centre_obj: NDArray,
    full_view: bool,
    board_inner: tuple[int, int],
) -> bool:
    R, t = pose
    normal = R[:, 2]
    centre = R @ centre_obj + t
    origin_R = -rig.R.T @ rig.T
    cos_max = math.cos(math.radians(MAX_VIEW_ANGLE_DEG))
    for o in (np.zeros(3), origin_R):
        sight = centre - o
        if normal @ sight / np.linalg.norm(sight) < cos_max:  # back side or too oblique
            return False
    XL = corners @ R.T + t
    if np.any(XL[:, 2] <= 1.0):
        return False
    XR = XL @ rig.R.T + rig.T
    if full_view:
        OL = outline @ R.T + t
        if not (_in_image(rig.left, OL) & _in_image(rig.right, OL @ rig.R.T + rig.T)).all():
            return False
    vis = _in_image(rig.left, XL) & _in_image(rig.right, XR)
    if not (vis.all() if full_view else vis.mean() >= PARTIAL_MIN_FRACTION):
        return False
    # squares must stay large enough to be detected, even foreshortened
    cols, rows = board_inner
    for cam, X in ((rig.left, XL), (rig.right, XR)):
        q = project(X, cam.K, cam.dist).reshape(rows, cols, 2)
        dx = np.linalg.norm(np.diff(q, axis=1), axis=2)
        dy = np.linalg.norm(np.diff(q, axis=0), axis=2)
        if min(np.nanmin(dx), np.nanmin(dy)) < MIN_SQUARE_PX:
            return False
    return True


def _left_ray(rig: StereoRig, px: NDArray) -> NDArray:
    n = undistort(np.asarray(px, np.float64).reshape(1, 2), rig.left.K, rig.left.dist)[0]
    return np.array([n[0], n[1], 1.0])


def _slide_to_fit(
    rig: StereoRig,
    board: Chessboard | CharucoBoard,
    target: NDArray,
    z: float,
    angles: tuple[float, float, float],
    full_view: bool,
) -> Pose | None:
    """The board centred on left pixel ``target`` at depth z, or slid toward the stereo
    centre just as far as needed to fit (bisection); None if it fits nowhere."""
    size = np.array(board.size_mm)
    centre_obj = np.array([size[0] / 2, size[1] / 2, 0.0])
    outline = _outline(board, board.square_mm / 2)
    corners = board.object_points()
    mid = project(np.array([rig.baseline_mm / 2, 0.0, z]), rig.left.K, rig.left.dist)

    def at(frac: float) -> Pose:
        ray = _left_ray(rig, mid + (target - mid) * frac)
        return pose_facing(
            ray * (z / ray[2]),
            tilt_x_deg=angles[0],
            tilt_y_deg=angles[1],
            roll_deg=angles[2],
            anchor_obj=centre_obj[:2],
        )

    def fits(frac: float) -> bool:
        return _fits(rig, at(frac), outline, corners, centre_obj, full_view, board.inner)

    if fits(1.0):
        return at(1.0)
    if not fits(0.0):
        return None
    lo, hi = 0.0, 1.0
    for _ in range(10):
        f = (lo + hi) / 2
        lo, hi = (f, hi) if fits(f) else (lo, f)
    return at(lo)


def calibration_poses(
    rig: StereoRig,
    board: Chessboard | CharucoBoard,
    *,
    n: int = 40,
    depth_mm: tuple[float, float] = (100.0, 220.0),
    seed: int = 0,
    full_view: bool = True,
) -> list[Pose]:
    """Diverse board poses for a calibration set.

    Depths are stratified over ``depth_mm`` (depth of the board centre), tilts up to
    40° in every direction (stratified magnitude), rolls up to ±30°, and the board
    centre aimed at stratified positions over the whole left image. A board that
    does not fit is slid toward the stereo centre of the image (the left pixel of
    the point midway between the cameras at that depth) until it fits, so boards
    touch the image edges and corners where distortion is strongest; only if it
    cannot fit at all is it moved farther away (x1.08 steps).

    ARGUMENTS
        rig: the true rig; board: a Chessboard or CharucoBoard.
        n: number of poses; depth_mm: (near, far) board-centre depth in mm.
        seed: seeds the draw (same seed, same poses).
        full_view: True: the whole board with half a square of its white border is
            inside both images (2 px margin). False: at least 35 % of the corners
            are in both images (boards may be cut by the image edge, as ChArUco
            allows). Either way the board faces both cameras within 60° and no
            square is imaged shorter than 8 px on a side (detectable).

    At close range the stereo overlap limits where a full board can be: at 10 cm
    the right camera sees the scene ~210 px to the left of the left camera, so the
    leftmost strip of the left image (and the rightmost of the right image) is
    reached only by the farthest boards.

    RETURNED VALUE
        list of n Pose ``(R_L_board (3, 3), t_L_board (3,))``.
    """
    if int(n) != n or n < 1:
        raise InputError(f"n must be a positive integer, got {n!r}")
    lo, hi = (float(v) for v in depth_mm)
    if not (0 < lo <= hi):
        raise InputError(f"depth_mm must be (near, far) with 0 < near <= far, got {depth_mm}")
    rng = np.random.default_rng([int(seed), 7])
    w, h = rig.image_size
    gx = max(1, math.ceil(math.sqrt(n * w / h)))
    gy = max(1, math.ceil(n / gx))
    cells = rng.permutation(gx * gy)[:n]
    depth_rank = rng.permutation(n)
    tilt_rank = rng.permutation(n)
    poses: list[Pose] = []
    for i in range(n):
        cx, cy = cells[i] % gx, cells[i] // gx
        target = np.array([(cx + rng.uniform()) * w / gx, (cy + rng.uniform()) * h / gy]) - 0.5
        # cells on the border aim at the border itself (corner cells at the corner):
        # the slide then stops where the board just touches it
        if cx in (0, gx - 1):
            target[0] = -0.5 if cx == 0 else w - 0.5
        if cy in (0, gy - 1):
            target[1] = -0.5 if cy == 0 else h - 0.5
        z = lo + (hi - lo) * (depth_rank[i] + rng.uniform()) / n
        mag = 5.0 + (MAX_TILT_DEG - 5.0) * (tilt_rank[i] + rng.uniform()) / n
        direction = rng.uniform(0, 2 * np.pi)
        tilt_x, tilt_y = mag * math.cos(direction), mag * math.sin(direction)
        roll = rng.uniform(-MAX_ROLL_DEG, MAX_ROLL_DEG)
        pose = None
        for _ in range(20):
            pose = _slide_to_fit(rig, board, target, z, (tilt_x, tilt_y, roll), full_view)
            if pose is not None:
                break
            z *= 1.08
        if pose is None:
            raise TargetError(
                f"calibration_poses: the board ({board.describe()}) does not fit both views "
                f"even at {z:.0f} mm; use a smaller board or larger depth_mm"
            )
        poses.append(pose)
    return poses


@dataclass(frozen=True)
class CalibrationSet:
    """A rendered calibration set: the true rig, the board, the poses and the pairs."""

    rig: StereoRig
    board: Chessboard | CharucoBoard
    poses: list[Pose]
    pairs: list[RenderedPair]
    effects: Effects = field(default_factory=Effects)
    seed: int = 0

    def write(self, directory: str | Path) -> tuple[list[Path], list[Path]]:
        """Write ``left_XX.png``, ``right_XX.png``, ``truth.json``, ``rig_truth.yaml``.

        RETURNED VALUE
            (left paths, right paths), sorted like the pairs.
        """
        from stereodist.sim.dataset import write_dataset

        return write_dataset(
            directory,
            self.rig,
            self.pairs,
            meta={
                "scene": "calibration",
                "board": board_dict(self.board),
                "effects": self.effects.to_dict(),
                "seed": self.seed,
            },
        )


def board_dict(board: Chessboard | CharucoBoard) -> dict:
    """JSON description of a board (kind, grid, sizes in mm)."""
    if isinstance(board, Chessboard):
        return {"kind": "chessboard", "inner": list(board.inner), "square_mm": board.square_mm}
    return {
        "kind": "charuco",
        "squares": list(board.squares),
        "square_mm": board.square_mm,
        "marker_mm": board.marker_mm,
        "dictionary": board.dictionary,
    }


def pair_seed(seed: int, index: int) -> int:
    """The noise seed of pair ``index`` of a set seeded with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def _render_one(args) -> tuple[int, RenderedPair]:
    i, rig, scene, effects, s = args
    return i, render_pair(rig, scene, effects=effects, seed=s)


def _executor(workers: int) -> Executor:
    # fork (where available) lets the workers inherit the parent's ray tables
    ctx = None
    if sys.platform.startswith("linux"):
        ctx = multiprocessing.get_context("fork")
    return ProcessPoolExecutor(max_workers=workers, mp_context=ctx)


def render_scenes(
    rig: StereoRig,
    scenes: Sequence[list],
    *,
    seed: int = 0,
    effects: Effects | None = None,
    progress: bool = False,
    workers: int = 2,
    desc: str = "render",
) -> list[RenderedPair]:
    """Render many scenes with the same rig, in ``workers`` processes.

    ARGUMENTS
        rig: the true rig. scenes: one scene (list of (object, Pose)) per pair.
        seed: pair i's noise is seeded by ``pair_seed(seed, i)``.
        effects: image effects (default ``Effects()``). progress: tqdm bar on stderr.
        workers: processes (1: in this process). The result does not depend on it.

    RETURNED VALUE
        list of RenderedPair, in scene order.
    """
    from tqdm import tqdm

    if effects is None:
        effects = Effects()
    if int(workers) != workers or workers < 1:
        raise InputError(f"workers must be a positive integer, got {workers!r}")
    ray_table(rig.left), ray_table(rig.right)  # build once, before any fork
    jobs = [(i, rig, list(sc), effects, pair_seed(seed, i)) for i, sc in enumerate(scenes)]
    results: list[RenderedPair | None] = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc=desc, unit="pair", disable=not progress, file=sys.stderr)
    try:
        n_proc = min(int(workers), len(jobs), os.cpu_count() or 1)
        if n_proc <= 1:
            for job in jobs:
                i, pair = _render_one(job)
                results[i] = pair
                bar.update()
        else:
            with _executor(n_proc) as ex:
                futures = [ex.submit(_render_one, job) for job in jobs]
                for fut in as_completed(futures):
                    i, pair = fut.result()
                    results[i] = pair
                    bar.update()
    finally:
        bar.close()
    return list(results)  # type: ignore[arg-type]


def render_calibration_set(
    rig: StereoRig,
    board: Chessboard | CharucoBoard,
    *,
    n: int = 40,
    seed: int = 0,
    effects: Effects | None = None,
    depth_mm: tuple[float, float] = (100.0, 220.0),
    full_view: bool = True,
    progress: bool = False,
    workers: int = 2,
    poses: Sequence[Pose] | None = None,
) -> CalibrationSet:
    """Render a stereo calibration set of ``board`` seen by ``rig``.

    ARGUMENTS
        rig, board: as in :func:`calibration_poses`; n, seed, depth_mm, full_view too.
        effects: image effects (default ``Effects()``); pair i's noise is seeded by
            ``pair_seed(seed, i)``.
        progress: show a tqdm bar on stderr.
        workers: processes (1: render in this process).
        poses: explicit poses instead of :func:`calibration_poses` (then n is ignored).

    RETURNED VALUE
        CalibrationSet (``.pairs`` in pose order).
    """
    if effects is None:
        effects = Effects()
    if poses is None:
        poses = calibration_poses(
            rig, board, n=n, depth_mm=depth_mm, seed=seed, full_view=full_view
        )
    poses = list(poses)
    target = target_for_board(board)
    pairs = render_scenes(
        rig,
        [[(target, p)] for p in poses],
        seed=seed,
        effects=effects,
        progress=progress,
        workers=workers,
    )
    return CalibrationSet(
        rig=rig, board=board, poses=poses, pairs=pairs, effects=effects, seed=int(seed)
    )
