"""Corner accuracy and calibration error: our detector vs the textbook OpenCV recipe.

Measures, on the seed-like rendered set (docs/calibration.md, "Accuracy against the
simulator's exact corners"), against the simulator's exact corner projections:

1. ours: ``calibrate_images`` with the default detection (adaptive cornerSubPix
   window + jump/grid checks): corner error RMS / max over all detected corners of
   all images, and the fx / baseline errors of the calibration;
2. the textbook recipe: ``findChessboardCorners`` + ``cornerSubPix(winSize=(11, 11))``,
   ``calibrateCamera`` per camera, then ``stereoCalibrate(CALIB_FIX_INTRINSIC)``;
3. our pipeline with the refinement half-window fixed at 11 (the textbook window):
   how many pairs are skipped or rejected, and the errors of the rest.

Usage: ``python scripts/calibration/textbook_recipe.py [--pairs 40] [--seed 1]``
"""

from __future__ import annotations

import cv2
import numpy as np
from _seedset import parse_set_args, render_seed_set
from numpy.typing import NDArray

from stereodist.calib.solve import CalibrationResult, calibrate_images
from stereodist.rig import StereoRig
from stereodist.sim import CalibrationSet


def _errors_line(fx_left: float, fx_right: float, baseline: float, rig: StereoRig) -> str:
    return (
        f"fx L {(fx_left / rig.left.fx - 1) * 100:+.3f} %  "
        f"fx R {(fx_right / rig.right.fx - 1) * 100:+.3f} %  "
        f"baseline {(baseline / rig.baseline_mm - 1) * 100:+.3f} %"
    )


def _truth_px(truth_ids: NDArray, truth_px: NDArray, ids: NDArray) -> NDArray:
    """(N, 2) exact pixels of board corners ``ids``."""
    order = np.argsort(truth_ids)
    return truth_px[order][np.searchsorted(truth_ids[order], ids)]


def ours(cs: CalibrationSet, workers: int, detect_kw: dict | None = None) -> CalibrationResult:
    """Calibrate with the package; print corner errors vs truth, skipped pairs, errors."""
    res = calibrate_images(
        [(p.left, p.right) for p in cs.pairs], cs.board, workers=workers, detect_kw=detect_kw
    )
    errs = []
    for det, pair in zip(res.detections, cs.pairs, strict=True):
        t = pair.truth["board"]
        for d, px in ((det.left, t.px_left), (det.right, t.px_right)):
            if d is not None:
                errs.append(np.linalg.norm(d.corners - _truth_px(t.ids, px, d.ids), axis=1))
    e = np.concatenate(errs)
    print(f"  images with a board: {len(errs)}, corners: {e.size}")
    print(f"  corner error RMS {np.sqrt(np.mean(e**2)):.3f} px, max {e.max():.2f} px")
    print(f"  pairs used {res.pairs_used} of {len(cs.pairs)}; skipped or rejected:")
    for names, reason in res.rejected:
        print(f"    {names[0]}: {reason}")
    r = res.rig
    print(f"  {_errors_line(r.left.fx, r.right.fx, r.baseline_mm, cs.rig)}, RMS {r.rms_px:.3f} px")
    return res


def textbook(cs: CalibrationSet) -> None:
    """The recipe of OpenCV's calibration tutorial, on the same images."""
    board = cs.board
    objp = board.object_points().astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001)
    obj, left, right, errs = [], [], [], []
    for pair in cs.pairs:
        t = pair.truth["board"]
        pts = []
        for img, px in ((pair.left, t.px_left), (pair.right, t.px_right)):
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            ok, c = cv2.findChessboardCorners(gray, board.inner)
            if not ok:
                break
            c = cv2.cornerSubPix(gray, c.reshape(-1, 1, 2), (11, 11), (-1, -1), criteria)
            c = c.reshape(-1, 2)
            px = _truth_px(t.ids, px, np.arange(len(objp)))
            # OpenCV may label the grid from the other end: take the order matching truth
            if np.linalg.norm(c[0] - px[0]) > np.linalg.norm(c[-1] - px[0]):
                c = c[::-1]
            errs.append(np.linalg.norm(c - px, axis=1))
            pts.append(c)
        if len(pts) == 2:
            obj.append(objp)
            left.append(pts[0])
            right.append(pts[1])
    e = np.concatenate(errs)
    print(f"  pairs detected in both images: {len(obj)} of {len(cs.pairs)}")
    print(f"  corner error RMS {np.sqrt(np.mean(e**2)):.2f} px, max {e.max():.1f} px")
    size = cs.rig.image_size
    rms_l, K1, D1, _, _ = cv2.calibrateCamera(obj, left, size, None, None)
    rms_r, K2, D2, _, _ = cv2.calibrateCamera(obj, right, size, None, None)
    rms, K1, D1, K2, D2, _, T, _, _ = cv2.stereoCalibrate(
        obj, left, right, K1, D1, K2, D2, size, flags=cv2.CALIB_FIX_INTRINSIC
    )
    print(f"  {_errors_line(K1[0, 0], K2[0, 0], float(np.linalg.norm(T)), cs.rig)}")
    print(f"  mono RMS {rms_l:.2f} / {rms_r:.2f} px, stereo RMS {rms:.2f} px")


def main() -> None:
    args = parse_set_args(__doc__.splitlines()[0])
    cs = render_seed_set(args)
    print("ours (adaptive window + checks):")
    ours(cs, args.workers)
    print("textbook: findChessboardCorners + cornerSubPix((11, 11)), mono then FIX_INTRINSIC:")
    textbook(cs)
    print("our pipeline, half-window fixed at 11:")
    ours(cs, args.workers, detect_kw={"fixed_half_window": 11})


if __name__ == "__main__":
    main()
