"""Per-stage timing of the red-circle measurement against the textbook recipe.

``stereodist experiments --speed`` prints :func:`speed_table`: median CPU
milliseconds (``time.process_time``, so other processes on a shared machine do not
inflate them) of each stage on one rendered 640x480 pair (OpenCV on one thread),
and the full sparse
measurement against the textbook recipe (remap both whole images + Hough + Q) in the
same run, with the ratio.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import cv2
import numpy as np


def _median_ms(fn: Callable[[], object], *, repeat: int, min_time_s: float = 0.3) -> float:
    fn()
    times: list[float] = []
    t_end = time.perf_counter() + min_time_s
    while len(times) < repeat or time.perf_counter() < t_end:
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
        if len(times) > 50 * repeat:
            break
    return float(np.median(times) * 1000)


def speed_table(*, variant: int = 3, repeat: int = 30) -> list[dict]:
    """Rows ``{"stage": str, "ms": float, "note": str}`` (CPU ms), single-threaded OpenCV."""
    from stereodist.experiments.seed import (
        DISC_RADIUS_MM,
        Scene,
        attach_rectification,
        scene_pose,
        textbook_distance,
        textbook_maps,
    )
    from stereodist.geometry.triangulation import triangulate
    from stereodist.geometry.uncertainty import distance_sigma
    from stereodist.sim import DiscSheet, render_pair, seed_rig
    from stereodist.targets.circles import (
        find_red_circles,
        match_circles,
        measure_red_circles,
        true_centre_pixels,
    )

    prev_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        rig = attach_rectification(seed_rig(variant=variant))
        x_mid = float((-rig.R.T @ rig.T)[0] / 2)
        sc = Scene("exp5", 120.0, 50.0, 30.0, x_mid)
        sheet = DiscSheet(np.array([[0.0, 0.0], [50.0, 0.0]]), radius_mm=DISC_RADIUS_MM)
        rp = render_pair(rig, [(sheet, scene_pose(sc))], seed=1)
        L, R = rp.left, rp.right
        cl, cr = find_red_circles(L), find_red_circles(R)
        c = cl[0]
        roi = (int(c.x) - 32, int(c.y) - 32, 64, 64)
        matches, _ = match_circles(rig, cl, cr)
        m0 = matches[0]
        qL = np.array([cl[m.left].centre for m in matches])
        qR = np.array([cr[m.right].centre for m in matches])
        maps = textbook_maps(rig)
        rows = []

        def add(stage: str, fn: Callable[[], object], note: str = "") -> float:
            ms = _median_ms(fn, repeat=repeat)
            rows.append({"stage": stage, "ms": ms, "note": note})
            return ms

        add("find_red_circles, whole image (blobs)", lambda: find_red_circles(L))
        add("find_red_circles, whole image (hough)", lambda: find_red_circles(L, initial="hough"))
        add(
            "find_red_circles, 64x64 ROI (blobs)",
            lambda: find_red_circles(L, roi=roi),
            "live: per disc",
        )
        add(
            "find_red_circles, 64x64 ROI, 1 pass",
            lambda: find_red_circles(L, roi=roi, refine_iterations=1),
        )
        add(
            "true_centre_pixels, one disc",
            lambda: true_centre_pixels(rig, cl[m0.left].edge_px, cr[m0.right].edge_px),
        )
        add("match_circles, 2+2 circles", lambda: match_circles(rig, cl, cr))
        add("triangulate, 2 points", lambda: triangulate(rig, qL, qR))
        add("distance_sigma, pixel part", lambda: distance_sigma(rig, qL, qR, 0.01, 0.01))
        ours = add(
            "measure_red_circles, whole pair",
            lambda: measure_red_circles(rig, L, R, include_calibration_sigma=False),
            "sparse: raw images, no remap",
        )
        rois_l = [(int(k.x) - 32, int(k.y) - 32, 64, 64) for k in cl[:2]]
        rois_r = [(int(k.x) - 32, int(k.y) - 32, 64, 64) for k in cr[:2]]

        def live_style() -> object:
            a = [c for r in rois_l for c in find_red_circles(L, roi=r)[:1]]
            b = [c for r in rois_r for c in find_red_circles(R, roi=r)[:1]]
            mm, _ = match_circles(rig, a, b)
            t = [
                c
                for m in mm
                if (c := true_centre_pixels(rig, a[m.left].edge_px, b[m.right].edge_px)) is not None
            ]
            pl = np.array([x[0] for x in t])
            pr = np.array([x[1] for x in t])
            triangulate(rig, pl, pr)
            return distance_sigma(rig, pl, pr, 0.01, 0.01, include_calibration=False)

        live = add(
            "live-style pair: 4 ROIs + match + true centres + triangulate + σ",
            live_style,
            "what a tracker near the last positions does",
        )
        base = add(
            "textbook: remap both + Hough + Q",
            lambda: textbook_distance(rig, L, R, maps=maps),
            "baseline",
        )
        rows.append(
            {
                "stage": "ratio textbook / ours, whole pair",
                "ms": base / ours,
                "note": "ratio, not ms (> 1: ours is faster)",
            }
        )
        rows.append(
            {
                "stage": "ratio textbook / ours, live-style",
                "ms": base / live,
                "note": "ratio, not ms (> 1: ours is faster)",
            }
        )
        return rows
    finally:
        cv2.setNumThreads(prev_threads)
