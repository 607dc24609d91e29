"""Dense-disparity quality on Middlebury: our SGM (``geometry.dense``) vs OpenCV's SGBM.

The protocol (printed with every table by ``scripts/bench/dense_middlebury.py``):

- **Scenes**: the MiddEval3 training scenes in ``../shared/data/middlebury``
  (Adirondack, Motorcycle: quarter resolution, "trainingQ", as stored: 718x496 and
  741x497) and scikit-image's ``stereo_motorcycle()`` (Middlebury 2014 Motorcycle,
  741x500, ground truth without an occlusion mask).
- **Disparity range**: ``0 .. n_disp - 1`` with ``n_disp`` the scene's ``ndisp``
  rounded up to a multiple of 16 (80 for all three), the same for both methods.
- **Pixels**: ``nonocc`` = ground truth known and ``mask0nocc.png == 255``;
  ``all`` = ground truth known (finite). scikit-image's scene has ``all`` only.
- **bad-T**: the percentage of those pixels whose disparity is more than ``T`` px
  from the ground truth, ``T`` in the pixels of the images evaluated (quarter
  resolution). A pixel without a disparity (a hole) **counts as bad** (the standard
  dense measure); ``bad-T valid`` is the same over the pixels that have one, with the
  density beside it. ``T = 2.0`` is the headline; ``T = 0.5`` is also printed (2.0
  full-resolution pixels if the threshold is taken at full resolution).
- **SGBM**: ``cv2.StereoSGBM_create(0, n_disp, 5, P1=8·3·25, P2=32·3·25,
  disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2,
  mode=STEREO_SGBM_MODE_SGBM_3WAY)`` on the colour images (OpenCV's stereo_match
  sample's settings; its negative disparities are holes). It reproduces issue 22's
  figures (17.0 % and 12.5 % bad-2.0 nonocc).
- **Ours**: :func:`stereodist.geometry.dense.disparity` with
  :class:`~stereodist.geometry.dense.DenseConfig`'s defaults (8 paths) and with the
  live configuration (4 paths), on the grey images (``cv2.COLOR_BGR2GRAY``).
- ``+fill``: both methods' holes filled by the same
  :func:`~stereodist.geometry.dense.fill_background` (a fair view of the matchers
  without their different hole policies).
- Time: one thread (``cv2.setNumThreads(1)``; the numba kernels are single-threaded),
  the median of ``repeats`` runs, after one warm-up run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.dense import DenseConfig, disparity, fill_background

THRESHOLDS = (2.0, 0.5)


@dataclass(frozen=True)
class StereoScene:
    """A rectified pair with ground truth.

    left, right: (H, W, 3) BGR uint8. gt: (H, W) float32 disparity of the left image,
    non-finite where unknown. nonocc: (H, W) bool, or None when the scene has no
    occlusion mask. n_disp: the searched range ``0 .. n_disp - 1``.
    """

    name: str
    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    gt: NDArray[np.float32]
    nonocc: NDArray[np.bool_] | None
    n_disp: int

    def pixel_sets(self) -> dict[str, NDArray[np.bool_]]:
        """``{"nonocc": ..., "all": ...}`` (nonocc only when the scene has the mask)."""
        known = np.isfinite(self.gt)
        out = {}
        if self.nonocc is not None:
            out["nonocc"] = known & self.nonocc
        out["all"] = known
        return out


def _n_disp(ndisp: float) -> int:
    return int(np.ceil(float(ndisp) / 16.0) * 16)


def middlebury_scene(folder: str | Path) -> StereoScene:
    """A MiddEval3 scene folder (``im0.png``, ``im1.png``, ``disp0GT.pfm``,
    ``mask0nocc.png``, ``calib.txt``; see its PROVENANCE.md)."""
    from stereodist.rigio.middlebury import read_calib_txt, read_pfm

    d = Path(folder)
    left = cv2.imread(str(d / "im0.png"), cv2.IMREAD_COLOR)
    right = cv2.imread(str(d / "im1.png"), cv2.IMREAD_COLOR)
    if left is None or right is None:
        raise InputError(f"{d}: im0.png / im1.png missing or unreadable")
    gt = read_pfm(d / "disp0GT.pfm")
    mask = cv2.imread(str(d / "mask0nocc.png"), cv2.IMREAD_GRAYSCALE)
    calib = read_calib_txt(d / "calib.txt")
    nonocc = None if mask is None else mask == 255
    name = d.name.replace("_MiddEval3_Q", "")
    return StereoScene(name, left, right, gt, nonocc, _n_disp(calib.extras.get("ndisp", 64)))


def skimage_motorcycle() -> StereoScene:
    """scikit-image's ``data.stereo_motorcycle()`` (Middlebury 2014 Motorcycle, 741x500)."""
    from skimage import data

    left, right, gt = data.stereo_motorcycle()
    fin = np.isfinite(gt)
    return StereoScene(
        "skimage-motorcycle",
        np.ascontiguousarray(left[:, :, ::-1]),
        np.ascontiguousarray(right[:, :, ::-1]),
        gt.astype(np.float32),
        None,
        _n_disp(float(np.max(gt[fin])) + 1),
    )


def shared_scenes(root: str | Path) -> list[StereoScene]:
    """The MiddEval3 scenes under ``root`` (``../shared/data/middlebury``)."""
    r = Path(root)
    folders = sorted(p for p in r.glob("*_MiddEval3_Q") if p.is_dir())
    if not folders:
        raise InputError(f"{r}: no *_MiddEval3_Q scene folders")
    return [middlebury_scene(p) for p in folders]


def sgbm_3way(scene: StereoScene) -> NDArray[np.float32]:
    """OpenCV's SGBM 3WAY with the protocol's settings (module docstring); NaN holes."""
    bs, cn = 5, 3
    m = cv2.StereoSGBM_create(
        0,
        scene.n_disp,
        bs,
        P1=8 * cn * bs * bs,
        P2=32 * cn * bs * bs,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    d = m.compute(scene.left, scene.right).astype(np.float32) / 16.0
    return np.where(d >= 0, d, np.float32(np.nan)).astype(np.float32)


def ours(scene: StereoScene, config: DenseConfig | None = None) -> NDArray[np.float32]:
    """:func:`~stereodist.geometry.dense.disparity` on the grey images."""
    gl = cv2.cvtColor(scene.left, cv2.COLOR_BGR2GRAY)
    gr = cv2.cvtColor(scene.right, cv2.COLOR_BGR2GRAY)
    return disparity(gl, gr, d_min=0, n_disp=scene.n_disp, config=config).disparity


def score(d: NDArray, scene: StereoScene) -> dict[str, dict[str, float]]:
    """Per pixel set: ``bad-T`` (holes count as bad), ``bad-T valid`` (holes excluded)
    for each threshold of THRESHOLDS, and ``density`` (percentages)."""
    out: dict[str, dict[str, float]] = {}
    known = np.isfinite(d)
    err = np.abs(np.where(known, d, 0.0) - np.where(np.isfinite(scene.gt), scene.gt, 0.0))
    for name, sel in scene.pixel_sets().items():
        n = int(sel.sum())
        nv = int((sel & known).sum())
        row: dict[str, float] = {"pixels": float(n), "density": 100.0 * nv / max(n, 1)}
        for t in THRESHOLDS:
            bad = (err > t) | ~known
            row[f"bad-{t:g}"] = 100.0 * float(bad[sel].sum()) / max(n, 1)
            row[f"bad-{t:g} valid"] = 100.0 * float((err > t)[sel & known].sum()) / max(nv, 1)
        out[name] = row
    return out


def _timed(fn: Callable[[], NDArray], repeats: int) -> tuple[NDArray, float]:
    out = fn()  # warm-up (compiles numba kernels on a first run)
    ts = []
    for _ in range(max(repeats, 1)):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return out, float(np.median(ts))


def compare(scenes: Sequence[StereoScene], *, repeats: int = 1) -> list[dict[str, Any]]:
    """Rows ``{"scene", "method", "seconds", "scores": score(...)}`` for SGBM 3WAY, ours
    (8 paths), ours live (4 paths), and each with ``+fill``; one thread."""
    cv2.setNumThreads(1)
    methods: list[tuple[str, Callable[[StereoScene], NDArray]]] = [
        ("SGBM 3WAY", sgbm_3way),
        ("ours (8 paths)", lambda s: ours(s)),
        ("ours live (4 paths)", lambda s: ours(s, DenseConfig.live())),
    ]
    rows = []
    for sc in scenes:
        for name, fn in methods:
            d, secs = _timed(partial(fn, sc), repeats)
            rows.append({"scene": sc.name, "method": name, "seconds": secs, "scores": score(d, sc)})
            rows.append(
                {
                    "scene": sc.name,
                    "method": f"{name} +fill",
                    "seconds": None,
                    "scores": score(fill_background(d), sc),
                }
            )
    return rows


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table of :func:`compare`'s rows."""
    head = (
        "| scene | method | pixels | bad-2.0 | bad-2.0 valid | density | bad-0.5 | "
        "bad-0.5 valid | s (1 thread) |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        for pix, s in r["scores"].items():
            t = f"{r['seconds']:.3f}" if r["seconds"] is not None else ""
            lines.append(
                f"| {r['scene']} | {r['method']} | {pix} | {s['bad-2']:.1f} % | "
                f"{s['bad-2 valid']:.1f} % | {s['density']:.1f} % | {s['bad-0.5']:.1f} % | "
                f"{s['bad-0.5 valid']:.1f} % | {t} |"
            )
    return "\n".join(lines)
