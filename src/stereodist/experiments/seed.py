"""The seed's five distance experiments, end to end on the simulator.

The seed measured the distance between two red circles on a sheet of paper:

1. depth 13 cm, separation stepped by 1 cm up to what both cameras see;
2. the same at 8 cm; 3. the same at 10.5 cm;
4. separation 5 cm, depth stepped from 8 to 20 cm, sheet parallel to the rig;
5. as 4 with the sheet tilted by 30°.

Here each scene is rendered by the simulator with the *true* rig and measured with a
rig *calibrated* from a rendered board set (the same code path as
``stereodist calibrate``), so calibration error is part of every number. Each row
also carries the textbook baseline (rectify whole images, Hough circles on a red
mask, Q: the seed's recipe) measured with the *true* rig, and our measurement
without the perspective correction (ellipse centres), to show what each step buys.

SYNOPSIS
    rig_true = seed_rig(variant=3)
    cal = calibrate_simulated(rig_true, n=40)
    rows = run_experiments(rig_true, cal.rig, plan_scenes(rig_true))
    write_outputs(rows, "out/")

Units: mm (depth and separation are also reported in cm where the seed did).
"""

from __future__ import annotations

import csv
import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.triangulation import points_from_disparity, rectification_of
from stereodist.rig import StereoRig

DISC_RADIUS_MM = 4.0  # the seed's discs: 8 mm diameter
TOLERANCE_MM = 0.3  # the acceptance band of issue 3
EXPERIMENTS: dict[str, str] = {
    "exp1": "depth 13 cm, separation stepped",
    "exp2": "depth 8 cm, separation stepped",
    "exp3": "depth 10.5 cm, separation stepped",
    "exp4": "separation 5 cm, depth stepped, parallel sheet",
    "exp5": "separation 5 cm, depth stepped, sheet tilted 30°",
}
FIXED_DEPTHS_MM = {"exp1": 130.0, "exp2": 80.0, "exp3": 105.0}
TILT_DEG = 30.0

__all__ = [
    "EXPERIMENTS",
    "Row",
    "Scene",
    "SimCalibration",
    "calibrate_simulated",
    "measure_scene",
    "plan_scenes",
    "plot_rows",
    "run_experiments",
    "scene_pose",
    "summarize",
    "textbook_distance",
    "write_outputs",
]


@dataclass(frozen=True)
class Scene:
    """One experiment scene: two discs ``separation_mm`` apart on a sheet whose
    midpoint between the discs is at (x_mm, y_mm, depth_mm) in frame L, tilted by
    ``tilt_deg`` about the vertical axis (the depth varies along the separation)."""

    experiment: str
    depth_mm: float
    separation_mm: float
    tilt_deg: float
    x_mm: float
    y_mm: float = 0.0


@dataclass(frozen=True)
class Row:
    """One measured scene (all lengths mm). ``error_mm = measured_mm - true_mm``;
    ``uncorrected_error_mm``: the same with ellipse centres instead of true centres;
    ``textbook_error_mm``: the seed's recipe with the true rig; ``centre_bias_px``:
    the largest distance, over the four disc images, between the ellipse centre and
    the projection of the disc's centre (from the simulator's truth)."""

    experiment: str
    depth_mm: float
    separation_mm: float
    tilt_deg: float
    true_mm: float
    measured_mm: float | None
    error_mm: float | None
    sigma_mm: float | None
    valid: bool
    reason: str | None
    uncorrected_error_mm: float | None
    textbook_mm: float | None
    textbook_error_mm: float | None
    centre_bias_px: float | None


# ----------------------------------------------------------------------------- scenes
def _disc_points_L(scene: Scene, n: int = 24, margin_mm: float = 1.0) -> NDArray[np.float64]:
    R, t = scene_pose(scene)
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rr = DISC_RADIUS_MM + margin_mm
    pts = []
    for cx in (0.0, scene.separation_mm):
        ring = np.c_[cx + rr * np.cos(th), rr * np.sin(th), np.zeros(n)]
        pts.append(ring @ R.T + t)
    return np.vstack(pts)


def scene_pose(scene: Scene) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The sheet's pose ``(R_L_obj, t_L_obj)`` of a scene (``stereodist.sim.pose_facing``)."""
    from stereodist.sim import pose_facing

    return pose_facing(
        [scene.x_mm, scene.y_mm, scene.depth_mm],
        tilt_y_deg=scene.tilt_deg,
        anchor_obj=(scene.separation_mm / 2, 0.0),
    )


def _seen_by_both(rig: StereoRig, X: NDArray[np.float64], margin_px: float = 2.0) -> bool:
    from stereodist.geometry.projection import undistort

    w, h = rig.image_size
    for cam, P in ((rig.left, X), (rig.right, X @ rig.R.T + rig.T)):
        if np.any(P[:, 2] <= 0):
            return False
        q = cam.project(P)
        if not np.all(np.isfinite(q)):
            return False
        if (
            np.any(q < margin_px)
            or np.any(q[:, 0] > w - 1 - margin_px)
            or np.any(q[:, 1] > h - 1 - margin_px)
        ):
            return False
        # a point outside the field of view can fold back into the image
        back = undistort(q, cam.K, cam.dist)
        if np.abs(back - P[:, :2] / P[:, 2:]).max() > 1e-6:
            return False
    return True


def plan_scenes(
    rig: StereoRig,
    *,
    quick: bool = False,
    separations_mm: Sequence[float] = tuple(range(10, 121, 10)),
    depths_mm: Sequence[float] = tuple(range(80, 201, 10)),
) -> list[Scene]:
    """The five experiments' scenes for ``rig`` (the true rig: visibility is decided
    with it).

    Experiments 1-3 step the separation by 1 cm from 1 cm up to the largest at which
    both discs (with a 1 mm rim) are fully inside both images; the pair is centred
    between the two cameras. Experiments 4 and 5 step the depth from 8 to 20 cm by
    1 cm at a 5 cm separation. ``quick``: three scenes per experiment (first, middle,
    last) for tests and ``demo --quick``.
    """
    x_mid = float((-rig.R.T @ rig.T)[0] / 2)  # halfway between the camera centres
    out: list[Scene] = []
    for exp, depth in FIXED_DEPTHS_MM.items():
        row = []
        for sep in separations_mm:
            sc = Scene(exp, depth, float(sep), 0.0, x_mid)
            if not _seen_by_both(rig, _disc_points_L(sc)):
                break
            row.append(sc)
        out += _thin(row) if quick else row
    for exp, tilt in (("exp4", 0.0), ("exp5", TILT_DEG)):
        row = [Scene(exp, float(d), 50.0, tilt, x_mid) for d in depths_mm]
        row = [s for s in row if _seen_by_both(rig, _disc_points_L(s))]
        out += _thin(row) if quick else row
    return out


def _thin(row: list[Scene]) -> list[Scene]:
    if len(row) <= 3:
        return row
    return [row[0], row[len(row) // 2], row[-1]]


# ----------------------------------------------------------------------------- baseline
def textbook_distance(
    rig: StereoRig,
    left: NDArray[np.uint8],
    right: NDArray[np.uint8],
    *,
    maps: tuple | None = None,
) -> float | None:
    """The seed's recipe: remap both whole images with the rectification, Hough
    circles on a red mask (the two strongest centred on red pixels), pair them by
    their x order, Q.

    ARGUMENTS
        rig: the rig (its attached rectification, else Bouguet's). left, right: raw BGR.
        maps: optional precomputed ``(map1x, map1y, map2x, map2y)`` for speed.

    RETURNED VALUE
        The distance of the two circles (mm), or None when fewer than two circles are
        found in a rectified image (with more, the two strongest are used).
    """
    from stereodist.targets.circles import red_mask

    rect = rectification_of(rig)
    if maps is None:
        maps = textbook_maps(rig)
    rl = cv2.remap(left, maps[0], maps[1], cv2.INTER_LINEAR)
    rr = cv2.remap(right, maps[2], maps[3], cv2.INTER_LINEAR)
    found = []
    for img in (rl, rr):
        mask = red_mask(img)
        c = cv2.HoughCircles(
            cv2.GaussianBlur(mask, (5, 5), 1.5),
            cv2.HOUGH_GRADIENT,
            dp=1,
            minDist=10,
            param1=100,
            param2=10,
            minRadius=3,
            maxRadius=60,
        )
        if c is None:
            return None
        # strongest first (Hough's order); keep circles centred on red, one per disc
        keep: list[NDArray] = []
        for x, y, r in c.reshape(-1, 3):
            ix, iy = round(float(x)), round(float(y))
            if not (0 <= iy < mask.shape[0] and 0 <= ix < mask.shape[1] and mask[iy, ix]):
                continue
            if any(np.hypot(x - k[0], y - k[1]) < max(r, k[2]) for k in keep):
                continue
            keep.append(np.array([x, y, r]))
            if len(keep) == 2:
                break
        if len(keep) < 2:
            return None
        two = np.array(keep)
        found.append(two[np.argsort(two[:, 0])])
    cl, cr = found
    X = points_from_disparity(rect.Q, cl[:, :2], cl[:, 0] - cr[:, 0])
    if not np.all(np.isfinite(X)):
        return None
    return float(np.linalg.norm(X[0] - X[1]))


def textbook_maps(rig: StereoRig) -> tuple:
    """(map1x, map1y, map2x, map2y) float32 remap tables of the rig's rectification."""
    rect = rectification_of(rig)
    size = rect.image_size
    m1 = cv2.initUndistortRectifyMap(
        rig.left.K, rig.left.dist, rect.R1, rect.P1, size, cv2.CV_32FC1
    )
    m2 = cv2.initUndistortRectifyMap(
        rig.right.K, rig.right.dist, rect.R2, rect.P2, size, cv2.CV_32FC1
    )
    return (m1[0], m1[1], m2[0], m2[1])


# ----------------------------------------------------------------------------- measuring
def measure_scene(
    rig_true: StereoRig,
    rig_meas: StereoRig,
    scene: Scene,
    *,
    effects: Any = None,
    seed: int = 0,
    maps_true: tuple | None = None,
) -> Row:
    """Render ``scene`` with the true rig and measure it with ``rig_meas``."""
    from stereodist.sim import DiscSheet, Effects, render_pair
    from stereodist.targets.circles import measure_red_circles

    sheet = DiscSheet(np.array([[0.0, 0.0], [scene.separation_mm, 0.0]]), radius_mm=DISC_RADIUS_MM)
    rp = render_pair(
        rig_true, [(sheet, scene_pose(scene))], effects=effects or Effects(), seed=seed
    )
    t = rp.truth["discs"]
    true = float(np.linalg.norm(t.points_L[0] - t.points_L[1]))
    m = measure_red_circles(rig_meas, rp.left, rp.right)
    m0 = measure_red_circles(
        rig_meas, rp.left, rp.right, correct_perspective=False, include_calibration_sigma=False
    )
    bias = None
    if m.valid:
        ell_l = np.array([m.circles_left[k.left].centre for k in m.matches])
        ell_r = np.array([m.circles_right[k.right].centre for k in m.matches])
        b = []
        for q, truth_px in ((ell_l, t.px_left), (ell_r, t.px_right)):
            for p in q:
                b.append(np.min(np.linalg.norm(truth_px - p, axis=1)))
        bias = float(max(b))
    tb = textbook_distance(rig_true, rp.left, rp.right, maps=maps_true)
    return Row(
        experiment=scene.experiment,
        depth_mm=scene.depth_mm,
        separation_mm=scene.separation_mm,
        tilt_deg=scene.tilt_deg,
        true_mm=true,
        measured_mm=m.distance_mm,
        error_mm=None if m.distance_mm is None else m.distance_mm - true,
        sigma_mm=m.distance_sigma_mm,
        valid=m.valid,
        reason=m.reason,
        uncorrected_error_mm=None if m0.distance_mm is None else m0.distance_mm - true,
        textbook_mm=tb,
        textbook_error_mm=None if tb is None else tb - true,
        centre_bias_px=bias,
    )


_WORKER: dict[str, Any] = {}


def _worker_init(rig_true: StereoRig, rig_meas: StereoRig, effects: Any, maps: tuple) -> None:
    _WORKER.update(rig_true=rig_true, rig_meas=rig_meas, effects=effects, maps=maps)


def _worker_job(args) -> tuple[int, Row]:
    i, scene, seed = args
    w = _WORKER
    return i, measure_scene(
        w["rig_true"], w["rig_meas"], scene, effects=w["effects"], seed=seed, maps_true=w["maps"]
    )


def run_experiments(
    rig_true: StereoRig,
    rig_meas: StereoRig,
    scenes: Sequence[Scene],
    *,
    effects: Any = None,
    seed: int = 0,
    workers: int = 2,
    progress: bool | Callable[[int, int], None] = False,
) -> list[Row]:
    """Render and measure every scene; rows in the order of ``scenes``.

    ARGUMENTS
        rig_true: renders the scenes (and runs the textbook baseline: a perfect
            calibration). rig_meas: the calibrated rig that measures.
        scenes: from :func:`plan_scenes`. effects: image effects (default
            ``Effects()``). seed: scene i is rendered with noise seed ``seed + i``.
        workers: processes (1: in this process). progress: tqdm bar on stderr (True)
            or a callback ``(done, total)``.
    """
    from tqdm import tqdm

    from stereodist.sim import Effects

    init = (rig_true, rig_meas, effects or Effects(), textbook_maps(rig_true))
    _worker_init(*init)
    jobs = [(i, s, seed + i) for i, s in enumerate(scenes)]
    rows: list[Row | None] = [None] * len(jobs)
    bar = tqdm(
        total=len(jobs),
        desc="experiments",
        unit="scene",
        disable=progress is not True,
        file=sys.stderr,
    )
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        bar.update()
        if callable(progress):
            progress(done, len(jobs))

    try:
        workers = max(1, min(int(workers), len(jobs), os.cpu_count() or 1))
        if workers == 1:
            for job in jobs:
                i, r = _worker_job(job)
                rows[i] = r
                tick()
        else:
            ctx = multiprocessing.get_context("fork") if sys.platform.startswith("linux") else None
            with ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=init
            ) as ex:
                futs = [ex.submit(_worker_job, j) for j in jobs]
                for f in as_completed(futs):
                    i, r = f.result()
                    rows[i] = r
                    tick()
    finally:
        bar.close()
        _WORKER.clear()
    return [r for r in rows if r is not None]


# ----------------------------------------------------------------------------- calibration
@dataclass(frozen=True, eq=False)
class SimCalibration:
    """A rendered calibration set and the rig ``stereodist calibrate``'s code path made
    of it. rig: calibrated, with Bouguet rectification attached."""

    rig: StereoRig
    result: Any
    images: Any


def calibrate_simulated(
    rig_true: StereoRig,
    *,
    n: int = 40,
    seed: int = 0,
    workers: int = 2,
    progress: bool = False,
    effects: Any = None,
) -> SimCalibration:
    """Render ``n`` pairs of the seed's board (10x7 squares of 10 mm, i.e. 9x6 inner
    corners) with the true rig and calibrate them with
    :func:`stereodist.calib.solve.calibrate_images` (what ``stereodist calibrate``
    runs); attach a Bouguet rectification. effects: image effects of the renders
    (default ``Effects()``)."""
    from stereodist.boards import Chessboard
    from stereodist.calib.solve import calibrate_images
    from stereodist.sim import render_calibration_set

    board = Chessboard(inner=(9, 6), square_mm=10.0)
    cs = render_calibration_set(
        rig_true, board, n=n, seed=seed, workers=workers, progress=progress, effects=effects
    )
    res = calibrate_images(
        [(p.left, p.right) for p in cs.pairs], board, workers=workers, progress=progress
    )
    return SimCalibration(rig=attach_rectification(res.rig), result=res, images=cs)


def attach_rectification(rig: StereoRig) -> StereoRig:
    """The rig with a Bouguet rectification attached (the CALIB helper's ``bouguet``
    when available, else ``cv2.stereoRectify`` with alpha 0)."""
    try:
        from stereodist.geometry.rectification import bouguet
    except ImportError:
        return rig.with_rectification(rectification_of(rig.with_rectification(None)))
    return rig.with_rectification(bouguet(rig))


# ----------------------------------------------------------------------------- reports
COLUMNS = (
    "experiment",
    "depth_mm",
    "separation_mm",
    "tilt_deg",
    "true_mm",
    "measured_mm",
    "error_mm",
    "sigma_mm",
    "valid",
    "reason",
    "uncorrected_error_mm",
    "textbook_mm",
    "textbook_error_mm",
    "centre_bias_px",
)


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def summarize(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """Per experiment: scenes, valid, max |error|, max σ, max |uncorrected error|,
    max |textbook error|, max centre bias (px), 1σ/2σ coverage, within ±0.3 mm."""
    out = []
    for exp, title in EXPERIMENTS.items():
        rs = [r for r in rows if r.experiment == exp]
        if not rs:
            continue
        ok = [r for r in rs if r.valid and r.error_mm is not None]
        err = np.array([abs(e) for r in ok if (e := r.error_mm) is not None]) if ok else np.zeros(0)
        sig = np.array([r.sigma_mm for r in ok]) if ok else np.zeros(0)

        def mx(vals):
            v = [abs(x) for x in vals if x is not None]
            return float(max(v)) if v else None

        out.append(
            {
                "experiment": exp,
                "title": title,
                "scenes": len(rs),
                "valid": len(ok),
                "max_abs_error_mm": float(err.max()) if err.size else None,
                "max_sigma_mm": float(sig.max()) if sig.size else None,
                "within_1sigma": float(np.mean(err <= sig)) if err.size else None,
                "within_2sigma": float(np.mean(err <= 2 * sig)) if err.size else None,
                "within_tolerance": bool(
                    len(ok) == len(rs) and err.size and err.max() <= TOLERANCE_MM
                ),
                "max_abs_uncorrected_error_mm": mx(r.uncorrected_error_mm for r in rs),
                "max_abs_textbook_error_mm": mx(r.textbook_error_mm for r in rs),
                "max_centre_bias_px": mx(r.centre_bias_px for r in rs),
            }
        )
    return out


def summary_markdown(summary: Sequence[dict[str, Any]]) -> str:
    """The per-experiment summary as a Markdown table."""
    head = (
        "| experiment | scenes | valid | max abs error (mm) | max σ (mm) | within 1σ | "
        "within 2σ | no perspective corr. (mm) | textbook (mm) | centre bias (px) |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for s in summary:
        lines.append(
            f"| {s['experiment']}: {s['title']} | {s['scenes']} | {s['valid']} | "
            f"{_fmt(s['max_abs_error_mm'])} | {_fmt(s['max_sigma_mm'])} | "
            f"{_fmt(s['within_1sigma'], 2)} | {_fmt(s['within_2sigma'], 2)} | "
            f"{_fmt(s['max_abs_uncorrected_error_mm'])} | "
            f"{_fmt(s['max_abs_textbook_error_mm'])} | {_fmt(s['max_centre_bias_px'], 2)} |"
        )
    return head + "\n".join(lines) + "\n"


def write_outputs(rows: Sequence[Row], out_dir: str | Path, *, header: str = "") -> dict[str, Path]:
    """Write ``results.csv``, ``results.md`` (summary + full table) and the PNG plots
    into ``out_dir`` (created). Returns the paths by kind."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    p = out / "results.csv"
    from stereodist import fileio

    with fileio.atomic_write(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for r in rows:
            d = asdict(r)
            w.writerow(["" if d[c] is None else d[c] for c in COLUMNS])
    paths["csv"] = p
    md = ["# The seed's five experiments on the simulator\n\n"]
    if header:
        md.append(header.rstrip() + "\n\n")
    md.append("## Summary\n\n")
    md.append(summary_markdown(summarize(rows)))
    md.append(
        "\n## All scenes\n\nerror = measured − true; σ = stated 1-σ; textbook = rectify whole "
        "images + Hough on a red mask + Q, with the true rig.\n\n"
        "| experiment | depth (mm) | separation (mm) | tilt (°) | true (mm) | measured (mm) | "
        "error (mm) | σ (mm) | textbook error (mm) | note |\n|---|---|---|---|---|---|---|---|---|---|\n"
    )
    for r in rows:
        md.append(
            f"| {r.experiment} | {r.depth_mm:.0f} | {r.separation_mm:.0f} | {r.tilt_deg:.0f} | "
            f"{r.true_mm:.3f} | {_fmt(r.measured_mm)} | {_fmt(r.error_mm)} | "
            f"{_fmt(r.sigma_mm)} | {_fmt(r.textbook_error_mm)} | {r.reason or ''} |\n"
        )
    p = out / "results.md"
    fileio.write_text(p, "".join(md))
    paths["markdown"] = p
    paths.update(plot_rows(rows, out))
    return paths


def plot_rows(rows: Sequence[Row], out_dir: str | Path) -> dict[str, Path]:
    """PNG plots like the seed's: error vs separation per fixed depth; error vs depth
    (parallel and tilted); ours vs the textbook recipe. ±σ error bars, ±0.3 mm band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    paths: dict[str, Path] = {}

    def band(ax) -> None:
        ax.axhspan(-TOLERANCE_MM, TOLERANCE_MM, color="tab:green", alpha=0.12, label="±0.3 mm")
        ax.axhline(0, color="k", lw=0.6)
        ax.grid(alpha=0.3)

    def series(exp: str, key: str):
        rs = [r for r in rows if r.experiment == exp and r.valid]
        x = np.array([getattr(r, key) / 10 for r in rs])
        e = np.array([r.error_mm for r in rs])
        s = np.array([r.sigma_mm for r in rs])
        return x, e, s, rs

    def save(fig, name: str) -> None:
        fig.tight_layout()
        p = out / f"{name}.png"
        from stereodist import fileio

        with fileio.atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        paths[name] = p

    def error_plot(name: str, key: str, curves, xlabel: str, title: str) -> None:
        """Error (±σ bars) against ``key`` (cm), one line per (experiment, label)."""
        fig, ax = plt.subplots(figsize=(7, 4.2))
        for exp, label in curves:
            x, e, s, _ = series(exp, key)
            if x.size:
                ax.errorbar(x, e, yerr=s, marker="o", ms=4, capsize=3, label=label)
        band(ax)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("distance error (mm)")
        ax.set_title(title)
        ax.set_ylim(-0.5, 0.5)
        ax.legend(fontsize=8)
        save(fig, name)

    # 1. error vs separation, one line per fixed depth
    error_plot(
        "error_vs_separation",
        "separation_mm",
        [(exp, f"depth {depth / 10:g} cm") for exp, depth in FIXED_DEPTHS_MM.items()],
        "separation of the two discs (cm)",
        "Experiments 1-3: error vs separation at fixed depth (error bars ±1σ)",
    )

    # 2. error vs depth, parallel and tilted
    error_plot(
        "error_vs_depth",
        "depth_mm",
        [("exp4", "parallel sheet"), ("exp5", f"sheet tilted {TILT_DEG:g}°")],
        "depth of the sheet (cm)",
        "Experiments 4-5: 5 cm separation, error vs depth (error bars ±1σ)",
    )

    # 3. parallel vs tilted: ours, without perspective correction, textbook recipe
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    for ax, exp, lab in ((axes[0], "exp4", "parallel"), (axes[1], "exp5", f"tilted {TILT_DEG:g}°")):
        rs = [r for r in rows if r.experiment == exp]
        x = np.array([r.depth_mm / 10 for r in rs])
        for key, name, style in (
            ("textbook_error_mm", "textbook: remap + Hough + Q (true rig)", "s--"),
            ("uncorrected_error_mm", "ours, ellipse centres", "^:"),
            ("error_mm", "ours, true centres", "o-"),
        ):
            y = np.array([np.nan if getattr(r, key) is None else getattr(r, key) for r in rs])
            ax.plot(x, y, style, ms=4, label=name)
        band(ax)
        ax.set_title(f"5 cm separation, {lab}")
        ax.set_xlabel("depth of the sheet (cm)")
    axes[0].set_ylabel("distance error (mm)")
    axes[1].legend(fontsize=8)
    save(fig, "parallel_vs_tilted")
    return paths
