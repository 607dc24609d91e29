"""One self-contained HTML page that says whether a calibration can be trusted, and why.

:func:`write_report` takes a ``CalibrationResult`` (``stereodist.calib.solve``) or just a
:class:`~stereodist.rig.StereoRig` (a rig file) and writes ``DIR/report.html`` with
every image inlined as a base64 PNG (the page can be mailed or archived alone):

1. a **verdict** in words (good / usable / redo) and the rules that decided it
   (:func:`verdict`): RMS reprojection error, pairs used and rejected, coverage, the
   baseline's relative σ, and the calibration's share of the error of a 50 mm
   distance at the target depth, against the target accuracy;
2. per-pair RMS bars (left and right) and the rejected pairs with their reasons;
3. residual vectors of every corner over the image, per camera;
4. a coverage heat map per camera (corner density) with the plain-words summary;
5. a rectified pair with horizontal guide lines and the measured epipolar error;
6. the parameter table with 1-σ;
7. the expected 1-σ error of a 50 mm distance vs depth for this rig (pixel noise and
   calibration parts, from :func:`stereodist.geometry.uncertainty.distance_sigma`).

From a rig file alone the sections that need detections (residuals, coverage, the
per-pair bars unless the file's metadata has them) are replaced by a sentence saying
what is missing and how to get it.

SYNOPSIS
    path = write_report(result, "calib_report/")        # from calibrate
    path = write_report(StereoRig.load("rig.yaml"), "out/", images=(left, right))
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NotRequired, TypedDict

import numpy as np
from numpy.typing import NDArray

from stereodist.calib.rejection import kind_of
from stereodist.rig import StereoRig

LEVELS = ("good", "usable", "redo")
COLOURS = {"good": "#1e7b34", "usable": "#b26a00", "redo": "#b00020"}


@dataclass(frozen=True)
class Targets:
    """What "good" means: thresholds of the verdict rules.

    target_sigma_mm: wanted 1-σ of a ``distance_mm`` distance at ``depth_mm``.
    pixel_sigma_px: detection noise assumed for the error curve (subpixel targets).
    rms_good_px / rms_redo_px: stereo RMS limits. min_pairs_good / min_pairs_redo.
    rejected_usable / rejected_redo: fraction of pairs rejected as outliers.
    baseline_rel_good / baseline_rel_redo: σ(baseline) / baseline.
    """

    target_sigma_mm: float = 1.0
    depth_mm: float = 200.0
    distance_mm: float = 50.0
    pixel_sigma_px: float = 0.1
    rms_good_px: float = 0.5
    rms_redo_px: float = 1.0
    min_pairs_good: int = 15
    min_pairs_redo: int = 8
    rejected_usable: float = 0.1
    rejected_redo: float = 0.3
    baseline_rel_good: float = 0.001
    baseline_rel_redo: float = 0.005


@dataclass
class ReportData:
    """Everything the page shows, collected from a result or a rig (plain values)."""

    rig: StereoRig
    source: str
    per_pair: list[dict[str, Any]] = field(default_factory=list)  # name, rms, left, right
    rejected: list[tuple[str, str]] = field(default_factory=list)
    residuals: dict[str, tuple[NDArray, NDArray]] = field(default_factory=dict)  # px, vec
    coverage: dict[str, Any] | None = None
    density: dict[str, NDArray] = field(default_factory=dict)
    images: tuple[NDArray, NDArray] | None = None
    images_source: str = ""
    n_input_pairs: int | None = None


# ---------------------------------------------------------------------------------------
# collecting


def _project_right(rig: StereoRig, X: NDArray) -> NDArray:
    return rig.right.project(X @ rig.R.T + rig.T)


def collect(
    result_or_rig: Any,
    *,
    images: tuple[NDArray, NDArray] | None = None,
    read_images: bool = True,
) -> ReportData:
    """Gather the report's data from a ``CalibrationResult`` or a ``StereoRig``.

    read_images: with a result and no ``images``, read a used pair from its files for
    the rectified-pair section (False: no images, e.g. for :func:`verdict` alone).
    """
    import cv2

    if isinstance(result_or_rig, StereoRig):
        rig = result_or_rig
        data = ReportData(rig=rig, source="rig file")
        ppr = rig.meta.get("per_pair_rms") if isinstance(rig.meta, dict) else None
        if isinstance(ppr, dict):
            data.per_pair = [{"name": str(k), "rms": float(v)} for k, v in ppr.items()]
        cov = rig.meta.get("coverage") if isinstance(rig.meta, dict) else None
        if isinstance(cov, dict):
            data.coverage = cov
        if images is not None:
            data.images, data.images_source = images, "the pair given with --left/--right"
        return data

    res = result_or_rig
    rig = res.rig
    data = ReportData(rig=rig, source="calibration result")
    data.n_input_pairs = len(res.names)
    data.rejected = [(f"{Path(a).name} | {Path(b).name}", r) for (a, b), r in res.rejected]
    sol = getattr(res, "solution", None)
    per_view = sol.per_view if sol is not None else None
    for k, i in enumerate(res.used):
        a, b = res.names[i]
        entry = {"name": f"{Path(a).name} | {Path(b).name}", "rms": float(res.per_pair_rms[i])}
        if per_view is not None and k < len(per_view):
            entry["left"], entry["right"] = (float(v) for v in per_view[k])
        data.per_pair.append(entry)
    if sol is not None:
        views = sol.views
        pl, vl, pr, vr = [], [], [], []
        for obj, ql, qr, rv, tv in zip(
            views.obj, views.left, views.right, sol.rvecs, sol.tvecs, strict=True
        ):
            Rb = cv2.Rodrigues(np.asarray(rv, np.float64))[0]
            X = obj.reshape(-1, 3).astype(np.float64) @ Rb.T + np.asarray(tv, np.float64).ravel()
            ql2, qr2 = ql.reshape(-1, 2).astype(np.float64), qr.reshape(-1, 2).astype(np.float64)
            pl.append(ql2)
            vl.append(ql2 - rig.left.project(X))
            pr.append(qr2)
            vr.append(qr2 - _project_right(rig, X))
        data.residuals = {
            "left": (np.concatenate(pl), np.concatenate(vl)),
            "right": (np.concatenate(pr), np.concatenate(vr)),
        }
    dets = [d for d in getattr(res, "detections", []) if getattr(d, "ok", False)]
    if dets:
        from stereodist.calib.quality import as_pair_qualities, corner_density, coverage_summary

        pairs = as_pair_qualities(dets, res.board)
        data.coverage = res.coverage if isinstance(res.coverage, dict) else coverage_summary(pairs)
        data.density = {
            "left": corner_density([p.left for p in pairs]),
            "right": corner_density([p.right for p in pairs]),
        }
    if images is not None:
        data.images, data.images_source = images, "the pair given to the report"
    elif read_images:
        for i in res.used:
            a, b = res.names[i]
            if Path(a).is_file() and Path(b).is_file():
                L, R = cv2.imread(a), cv2.imread(b)
                if L is not None and R is not None:
                    data.images = (L, R)
                    data.images_source = f"calibration pair {Path(a).name} | {Path(b).name}"
                    break
    return data


# ---------------------------------------------------------------------------------------
# numbers


def distance_error_curve(
    rig: StereoRig,
    depths_mm: NDArray,
    *,
    distance_mm: float = 50.0,
    pixel_sigma_px: float = 0.1,
    direction: str = "lateral",
) -> dict[str, NDArray]:
    """1-σ (mm) of a ``distance_mm`` distance between two points vs depth.

    The two points sit midway between the cameras, ``distance_mm`` apart along x
    (``direction="lateral"``) or along the optical axis (``"depth"``), centred at each
    depth. Returns ``{"depth_mm", "total_mm", "pixel_mm", "calibration_mm"}`` (NaN
    where a point falls outside an image).
    """
    from stereodist.geometry.uncertainty import distance_sigma

    depths = np.asarray(depths_mm, np.float64)
    out = {k: np.full(depths.size, np.nan) for k in ("total_mm", "pixel_mm", "calibration_mm")}
    cx = -0.5 * float(rig.T[0])  # midway between the optical centres (T ~ [-B, 0, 0])
    half = 0.5 * distance_mm
    w, h = rig.image_size
    for k, z in enumerate(depths):
        if direction == "lateral":
            X = np.array([[cx - half, 0.0, z], [cx + half, 0.0, z]])
        else:
            X = np.array([[cx, 0.0, z - half], [cx, 0.0, z + half]])
        qL, qR = rig.left.project(X), _project_right(rig, X)
        q = np.vstack([qL, qR])
        if not np.all(np.isfinite(q)) or np.any((q < 0) | (q > [w - 1, h - 1])):
            continue
        s = distance_sigma(rig, qL, qR, pixel_sigma_px, pixel_sigma_px)
        out["total_mm"][k], out["pixel_mm"][k] = s.total_mm, s.pixel_mm
        out["calibration_mm"][k] = s.calibration_mm
    out["depth_mm"] = depths
    return out


def epipolar_error_px(data: ReportData) -> float | None:
    """RMS of ``y_left' - y_right'`` (px) of the residual-section corners after rectification."""
    if not data.residuals:
        return None
    from stereodist.geometry.triangulation import rectification_of

    rect = rectification_of(data.rig)
    qL, _ = data.residuals["left"]
    qR, _ = data.residuals["right"]
    if qL.shape != qR.shape:
        return None
    yl = data.rig.left.undistort(qL, R=rect.R1, P=rect.P1)[:, 1]
    yr = data.rig.right.undistort(qR, R=rect.R2, P=rect.P2)[:, 1]
    return float(np.sqrt(np.mean((yl - yr) ** 2)))


def verdict(data: ReportData, targets: Targets = Targets()) -> tuple[str, list[tuple[str, str]]]:
    """(good | usable | redo, [(level, reason)]) — the worst rule decides.

    Rules (thresholds in :class:`Targets`): stereo RMS; pairs used; fraction of pairs
    rejected as outliers; coverage gaps; σ(baseline)/baseline; the calibration part of
    the 1-σ error of a ``distance_mm`` distance at ``depth_mm`` relative to the target;
    "usable" at best when the σ inflation could not be measured (a conservative factor
    stands in for it, ``rig.meta["sigma_inflation"]["measured"]`` False).
    """
    rig, t = data.rig, targets
    rules: list[tuple[str, str]] = []
    rms = rig.rms_px
    if rms is None:
        rules.append(("usable", "the rig file has no RMS: the fit cannot be judged"))
    elif rms > t.rms_redo_px:
        rules.append(
            (
                "redo",
                f"stereo RMS {rms:.2f} px is above {t.rms_redo_px:g} px: the model does not fit the corners",
            )
        )
    elif rms > t.rms_good_px:
        rules.append(
            (
                "usable",
                f"stereo RMS {rms:.2f} px is above {t.rms_good_px:g} px (sharper views or a better lens model)",
            )
        )
    else:
        rules.append(("good", f"stereo RMS {rms:.2f} px (<= {t.rms_good_px:g} px)"))
    n_used = len(data.per_pair) or int(rig.meta.get("pairs_used", 0) or 0)
    if n_used:
        if n_used < t.min_pairs_redo:
            rules.append(("redo", f"only {n_used} pairs used (at least {t.min_pairs_redo})"))
        elif n_used < t.min_pairs_good:
            rules.append(
                ("usable", f"{n_used} pairs used; {t.min_pairs_good} or more give a firmer result")
            )
        else:
            rules.append(("good", f"{n_used} pairs used"))
    if data.n_input_pairs:
        outl = [r for _, r in data.rejected if kind_of(r).is_outlier]
        frac = len(outl) / data.n_input_pairs
        if frac > t.rejected_redo:
            rules.append(
                (
                    "redo",
                    f"{len(outl)} of {data.n_input_pairs} pairs rejected as outliers ({frac:.0%}): the capture is unreliable",
                )
            )
        elif frac > t.rejected_usable:
            rules.append(
                (
                    "usable",
                    f"{len(outl)} of {data.n_input_pairs} pairs rejected as outliers ({frac:.0%})",
                )
            )
        else:
            rules.append(
                ("good", f"{len(outl)} of {data.n_input_pairs} pairs rejected as outliers")
            )
    if data.coverage is not None:
        missing = data.coverage.get("missing", [])
        if missing:
            rules.append(("usable", "coverage: " + "; ".join(missing)))
        else:
            rules.append(("good", "coverage: views spread over position, distance and tilt"))
    sb = rig.sigma.get("baseline_mm") if rig.sigma else None
    if sb is None:
        rules.append(
            ("usable", "no parameter uncertainties in the rig: the baseline's σ is unknown")
        )
    else:
        rel = sb / rig.baseline_mm
        level = (
            "good"
            if rel <= t.baseline_rel_good
            else "usable"
            if rel <= t.baseline_rel_redo
            else "redo"
        )
        rules.append(
            (level, f"baseline {rig.baseline_mm:.2f} ± {sb:.3f} mm (σ {rel:.2%} of the baseline)")
        )
        curve = distance_error_curve(
            rig, np.array([t.depth_mm]), distance_mm=t.distance_mm, pixel_sigma_px=t.pixel_sigma_px
        )
        cal = float(curve["calibration_mm"][0])
        if np.isfinite(cal):
            ratio = cal / t.target_sigma_mm
            level = "good" if ratio <= 0.25 else "usable" if ratio <= 1.0 else "redo"
            rules.append(
                (
                    level,
                    f"calibration adds σ {cal:.3f} mm to a {t.distance_mm:g} mm distance at {t.depth_mm:g} mm depth (target σ {t.target_sigma_mm:g} mm)",
                )
            )
    inf = rig.meta.get("sigma_inflation") if isinstance(rig.meta, dict) else None
    if isinstance(inf, dict) and inf.get("measured") is False:
        # the σ are a pixel-noise σ times an assumed factor, not a measurement
        rules.append(("usable", str(inf.get("reason", "σ inflation not measured"))))
    worst = max((LEVELS.index(level) for level, _ in rules), default=1)
    return LEVELS[worst], rules


# ---------------------------------------------------------------------------------------
# figures


def _png(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _fig_per_pair(per_pair: list[dict[str, Any]]) -> str:
    import matplotlib.pyplot as plt

    n = len(per_pair)
    fig, ax = plt.subplots(figsize=(min(12, 2 + 0.22 * n), 2.8))
    x = np.arange(n)
    if all("left" in p for p in per_pair):
        ax.bar(x - 0.2, [p["left"] for p in per_pair], 0.4, label="left", color="#3b6fb6")
        ax.bar(x + 0.2, [p["right"] for p in per_pair], 0.4, label="right", color="#d08a2c")
        ax.legend(loc="upper right", fontsize=8)
    else:
        ax.bar(x, [p["rms"] for p in per_pair], 0.6, color="#3b6fb6")
    med = float(np.median([p["rms"] for p in per_pair]))
    ax.axhline(med, color="k", lw=0.8, ls="--")
    ax.text(n - 0.5, med, f" median {med:.2f} px", va="bottom", ha="right", fontsize=8)
    ax.set_xlabel("pair (in order of use)")
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_xlim(-0.7, n - 0.3)
    return _png(fig)


@dataclass(frozen=True)
class ResidualCells:
    """Residuals binned over the image: does the fit leave a pattern?

    mean_px: (rows, cols, 2) mean residual vector (x, y) per cell (NaN where empty);
    count: (rows, cols) corners per cell; z: (rows, cols) |mean| over its standard
    error ``rms / sqrt(count)`` (NaN for cells with fewer than ``min_count``);
    z_max: the largest z (0 when no cell qualifies). With a right model the cell means
    are noise, so z_max stays near the extreme of ~N(0,1) magnitudes over the cells
    (below ~4 for 48 cells); a systematic pattern (a lens model too simple, a
    bowed board) gives cells far above that.
    """

    mean_px: NDArray[np.float64]
    count: NDArray[np.int64]
    z: NDArray[np.float64]
    z_max: float


def residual_cells(
    q: NDArray[np.float64],
    v: NDArray[np.float64],
    image_size: tuple[int, int],
    *,
    grid: tuple[int, int] = (8, 6),
    min_count: int = 10,
) -> ResidualCells:
    """Bin residual vectors ``v`` (N, 2) at pixels ``q`` (N, 2) into ``grid`` = (cols,
    rows) cells over an image of ``image_size`` = (width, height); see
    :class:`ResidualCells`.

    SYNOPSIS
        >>> rng = np.random.default_rng(0)
        >>> q = rng.uniform(0, 640, (5000, 2)) * [1, 0.75]
        >>> residual_cells(q, rng.normal(0, 0.1, (5000, 2)), (640, 480)).z_max < 4.5
        True
    """
    q = np.asarray(q, np.float64).reshape(-1, 2)
    v = np.asarray(v, np.float64).reshape(-1, 2)
    gx, gy = grid
    w, h = image_size
    cx = np.clip((q[:, 0] + 0.5) * gx / w, 0, gx - 1e-9).astype(int)
    cy = np.clip((q[:, 1] + 0.5) * gy / h, 0, gy - 1e-9).astype(int)
    cell = cy * gx + cx
    count = np.bincount(cell, minlength=gx * gy)
    sums = np.stack([np.bincount(cell, v[:, k], minlength=gx * gy) for k in range(2)], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / count[:, None]
    rms = float(np.sqrt(np.mean(np.sum(v**2, axis=1)) / 2)) if len(v) else 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.linalg.norm(mean, axis=1) / (rms / np.sqrt(count))
    z[count < min_count] = np.nan
    z_max = float(np.nanmax(z)) if np.any(np.isfinite(z)) else 0.0
    return ResidualCells(mean.reshape(gy, gx, 2), count.reshape(gy, gx), z.reshape(gy, gx), z_max)


def _fig_residual_cells(data: ReportData) -> tuple[str, dict[str, float]]:
    """Per-region mean residuals (arrows) over z (colour), per camera; and z_max per camera."""
    import matplotlib.pyplot as plt

    w, h = data.rig.image_size
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9))
    zmax: dict[str, float] = {}
    for ax, cam in zip(axes, ("left", "right"), strict=True):
        q, v = data.residuals[cam]
        rc = residual_cells(q, v, (w, h))
        zmax[cam] = rc.z_max
        gy, gx = rc.count.shape
        im = ax.imshow(rc.z, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma", vmin=0,
                       vmax=max(6.0, rc.z_max), interpolation="nearest")  # fmt: skip
        xs = (np.arange(gx) + 0.5) * w / gx - 0.5
        ys = (np.arange(gy) + 0.5) * h / gy - 0.5
        X, Y = np.meshgrid(xs, ys)
        m = np.nan_to_num(rc.mean_px)
        mag = float(np.nanmax(np.linalg.norm(m, axis=2))) or 1e-6
        scale = 0.45 * w / gx / mag
        ax.quiver(X, Y, m[..., 0] * scale, m[..., 1] * scale, color="c", angles="xy",
                  scale_units="xy", scale=1, width=0.004)  # fmt: skip
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_title(f"{cam}: largest cell mean {rc.z_max:.1f} standard errors", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.colorbar(im, ax=axes, shrink=0.8, label="|cell mean| / standard error")
    return _png(fig), zmax


def _fig_residuals(data: ReportData) -> str:
    import matplotlib.pyplot as plt

    w, h = data.rig.image_size
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9))
    for ax, cam in zip(axes, ("left", "right"), strict=True):
        q, v = data.residuals[cam]
        mag = np.linalg.norm(v, axis=1)
        scale = 0.05 * w / max(float(np.percentile(mag, 99)), 1e-6)
        ax.quiver(q[:, 0], q[:, 1], v[:, 0] * scale, v[:, 1] * scale, mag, angles="xy",
                  scale_units="xy", scale=1, cmap="viridis", width=0.003)  # fmt: skip
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        ax.set_aspect("equal")
        ax.set_title(
            f"{cam}: RMS {np.sqrt(np.mean(mag**2)):.3f} px, arrows x{scale:.0f}", fontsize=9
        )
        ax.tick_params(labelsize=7)
    return _png(fig)


def _cells_context(data: ReportData) -> dict[str, Any]:
    if not data.residuals:
        return {"residual_cells_png": None, "residual_cells_z": None}
    png, z = _fig_residual_cells(data)
    return {"residual_cells_png": png, "residual_cells_z": z}


def _fig_density(data: ReportData) -> str:
    import matplotlib.pyplot as plt

    w, h = data.rig.image_size
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    vmax = max(float(g.max()) for g in data.density.values()) or 1.0
    for ax, cam in zip(axes, ("left", "right"), strict=True):
        im = ax.imshow(data.density[cam], extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="magma",
                       vmin=0, vmax=vmax, interpolation="nearest")  # fmt: skip
        ax.set_title(f"{cam} camera: corners per cell", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.colorbar(im, ax=axes, shrink=0.8, label="corners")
    return _png(fig)


def _fig_curve(rig: StereoRig, targets: Targets) -> str:
    import matplotlib.pyplot as plt

    depths = np.linspace(60.0, 300.0, 25)
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for direction, colour in (("lateral", "#3b6fb6"), ("depth", "#b00020")):
        c = distance_error_curve(rig, depths, distance_mm=targets.distance_mm,
                                 pixel_sigma_px=targets.pixel_sigma_px, direction=direction)  # fmt: skip
        label = "across the view" if direction == "lateral" else "along the depth"
        ax.plot(depths, c["total_mm"], color=colour, lw=2, label=f"{label}: total")
        ax.plot(depths, c["pixel_mm"], color=colour, lw=1, ls="--",
                label=f"{label}: pixel noise {targets.pixel_sigma_px:g} px")  # fmt: skip
        if np.any(np.nan_to_num(c["calibration_mm"]) > 0):
            ax.plot(
                depths,
                c["calibration_mm"],
                color=colour,
                lw=1,
                ls=":",
                label=f"{label}: calibration",
            )
    ax.axhline(targets.target_sigma_mm, color="k", lw=0.8, ls="-.")
    ax.text(depths[-1], targets.target_sigma_mm, f"target {targets.target_sigma_mm:g} mm ",
            va="bottom", ha="right", fontsize=8)  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel("depth of the two points (mm)")
    ax.set_ylabel(f"1-σ of a {targets.distance_mm:g} mm distance (mm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return _png(fig)


def rectified_pair(rig: StereoRig, left: NDArray, right: NDArray, *, step_px: int = 32) -> NDArray:
    """Side-by-side rectified images with horizontal guide lines, (H, 2W, 3) uint8 BGR."""
    import cv2

    from stereodist.geometry.triangulation import rectification_of

    rect = rectification_of(rig)
    out = []
    for img, cam, R, P in (
        (left, rig.left, rect.R1, rect.P1),
        (right, rig.right, rect.R2, rect.P2),
    ):
        mx, my = cv2.initUndistortRectifyMap(cam.K, cam.dist, R, P, rect.image_size, cv2.CV_32FC1)
        im = img if img.ndim == 3 else cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        out.append(cv2.remap(im, mx, my, cv2.INTER_LINEAR))
    both = np.hstack(out)
    for y in range(step_px // 2, both.shape[0], step_px):
        cv2.line(both, (0, y), (both.shape[1] - 1, y), (0, 200, 0), 1, cv2.LINE_AA)
    return both


def _png_image(img: NDArray) -> str:
    import cv2

    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover - cv2 encodes any uint8 BGR image
        raise RuntimeError("PNG encoding failed")
    return base64.b64encode(buf.tobytes()).decode("ascii")


# ---------------------------------------------------------------------------------------
# page


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1060px;
margin:24px auto;padding:0 16px;color:#1b1b1b;line-height:1.4}
h1{font-size:1.5em;margin-bottom:4px} h2{font-size:1.15em;margin-top:28px;border-bottom:1px solid #ddd}
.verdict{border-radius:8px;padding:14px 18px;color:#fff;margin:12px 0}
.verdict b{font-size:1.6em;text-transform:uppercase;letter-spacing:1px}
.rules li{margin:2px 0} .lvl{display:inline-block;width:5.2em;font-weight:600}
table{border-collapse:collapse;font-size:0.9em} td,th{border:1px solid #ddd;padding:3px 8px;text-align:right}
th{background:#f3f3f3} td:first-child,th:first-child{text-align:left}
img{max-width:100%;display:block;margin:8px 0} .na{color:#666;font-style:italic}
.tables{display:flex;gap:24px;flex-wrap:wrap;align-items:flex-start} small{color:#555}
"""


def _template():
    """The page template (templates/report.html), Jinja2 with autoescaping: every
    value is escaped unless it is one of the images the template itself builds."""
    import jinja2
    import markupsafe

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("stereodist.calib", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=False,
    )

    def img(b64: str, alt: str):
        # base64 PNG data (our own figure) and an escaped alt text
        return markupsafe.Markup('<img alt="{}" src="data:image/png;base64,{}">').format(alt, b64)

    env.globals["img"] = img
    return env.get_template("report.html")


class ParamRow(TypedDict):
    """One row of a parameter table: its name, value ± 1-σ per camera, unit, bold."""

    name: str
    cells: list[str]
    unit: str
    bold: NotRequired[bool]


def _param_rows(rig: StereoRig) -> tuple[list[ParamRow], list[ParamRow]]:
    """(intrinsics rows, extrinsics rows) of the parameter tables, values ± 1-σ as text."""
    import cv2

    s = rig.sigma or {}

    def cell(v: float, key: str, fmt: str, scale: float = 1.0) -> str:
        sd = f" ± {format(s[key] * scale, fmt)}" if key in s else ""
        return f"{format(v, fmt)}{sd}"

    names = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tx", "ty")
    intr: list[ParamRow] = [
        {
            "name": k,
            "cells": [
                cell(getattr(rig.left, k), f"{k}_left", ".3f"),
                cell(getattr(rig.right, k), f"{k}_right", ".3f"),
            ],
            "unit": "px",
        }
        for k in ("fx", "fy", "cx", "cy")
    ]
    for i in range(max(rig.left.dist.size, rig.right.dist.size)):
        cells = [
            cell(cam.dist[i], f"{names[i]}_{side}", ".5f") if i < cam.dist.size else "-"
            for side, cam in (("left", rig.left), ("right", rig.right))
        ]
        intr.append({"name": names[i], "cells": cells, "unit": ""})
    om = np.degrees(cv2.Rodrigues(rig.R)[0].ravel())
    ext: list[ParamRow] = [
        {"name": f"rotation {k}", "cells": [cell(v, k, ".4f", math.degrees(1.0))], "unit": "deg"}
        for k, v in zip(("rx", "ry", "rz"), om, strict=True)
    ]
    ext += [
        {"name": f"translation {k[:2]}", "cells": [cell(v, k, ".3f")], "unit": "mm"}
        for k, v in zip(("tx_mm", "ty_mm", "tz_mm"), rig.T, strict=True)
    ]
    ext.append(
        {
            "name": "baseline",
            "cells": [cell(rig.baseline_mm, "baseline_mm", ".3f")],
            "unit": "mm",
            "bold": True,
        }
    )
    return intr, ext


def render_html(data: ReportData, *, targets: Targets = Targets(), title: str = "") -> str:
    """The page as a string (see the module docstring for its sections), rendered from
    ``templates/report.html`` with Jinja2 (autoescaping on)."""
    import matplotlib

    matplotlib.use("Agg")
    rig = data.rig
    level, rules = verdict(data, targets)
    w, h = rig.image_size
    meta = rig.meta if isinstance(rig.meta, dict) else {}
    intr, ext = _param_rows(rig)
    rect_png, epi = None, None
    if data.images is not None:
        rect_png = _png_image(rectified_pair(rig, *data.images))
        epi = epipolar_error_px(data)
    mc = meta.get("model_choice")
    ctx = {
        "title": title,
        "css": markupsafe_css(),
        "width": w,
        "height": h,
        "baseline_mm": rig.baseline_mm,
        "source": data.source,
        "board": str(meta["board"]) if meta.get("board") else "",
        "colours": COLOURS,
        "level": level,
        "verdict_sentence": _verdict_sentence(level),
        "rules": rules,
        "rig_file_only": data.source == "rig file",
        "per_pair_png": _fig_per_pair(data.per_pair) if data.per_pair else None,
        "rejected": [(n, str(r)) for n, r in data.rejected],
        "n_input_pairs": data.n_input_pairs,
        "residuals_png": _fig_residuals(data) if data.residuals else None,
        **_cells_context(data),
        "density_png": _fig_density(data) if data.density else None,
        "coverage": data.coverage,
        "rectified_png": rect_png,
        "images_source": data.images_source,
        "epipolar_px": epi,
        "intrinsics": intr,
        "extrinsics": ext,
        "sigma_inflation": meta.get("sigma_inflation"),
        "sigma_basis": str(meta.get("sigma_basis", "pixel_noise")).replace("_", "-"),
        "pixel_sigma_baseline": float(
            (meta.get("sigma_pixel_noise") or {}).get("baseline_mm", float("nan"))
        ),
        "model_choice": mc if isinstance(mc, dict) and mc.get("candidates") else None,
        "board_bow": meta.get("board_bow"),
        "has_sigma": bool(rig.sigma),
        "distance_mm": targets.distance_mm,
        "pixel_sigma_px": targets.pixel_sigma_px,
        "curve_png": _fig_curve(rig, targets),
    }
    return _template().render(**ctx)


def markupsafe_css():
    """The page's CSS (ours, constant): marked safe so the template does not escape it."""
    import markupsafe

    return markupsafe.Markup(_CSS)


def _verdict_sentence(level: str) -> str:
    return {
        "good": "this calibration can be used for measurement",
        "usable": "this calibration works, but see the reasons below before trusting millimetres",
        "redo": "do not measure with this calibration; capture again",
    }[level]


def write_report(
    result_or_rig: Any,
    out_dir: str | Path,
    *,
    images: tuple[NDArray, NDArray] | None = None,
    targets: Targets = Targets(),
    title: str = "",
) -> Path:
    """Write ``out_dir/report.html`` (self-contained) and return its path.

    ARGUMENTS
        result_or_rig: a ``CalibrationResult`` or a ``StereoRig``.
        out_dir: directory (created).
        images: optional (left, right) raw images for the rectified-pair section;
            by default a used calibration pair is read from its files when it can be.
        targets: verdict thresholds; title: shown in the heading.
    """
    data = collect(result_or_rig, images=images)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "report.html"
    from stereodist import fileio

    fileio.write_text(path, render_html(data, targets=targets, title=title))
    return path


def rules_text(levels_rules: Sequence[tuple[str, str]]) -> str:
    """The verdict rules as plain text lines (for a CLI)."""
    return "\n".join(f"  [{lv}] {text}" for lv, text in levels_rules)
