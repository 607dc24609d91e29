"""``stereodist demo``: the whole chain on the built-in simulated rig, no camera needed."""

from __future__ import annotations

import argparse

from stereodist.cli._types import nonnegative_int, positive_int

HELP = "tour on a simulated rig: render, calibrate, rectify, run the seed's five experiments"
DESCRIPTION = """Runs stereodist end to end on a simulated two-camera rig like the seed's
(640x480, f≈350 px, strong barrel distortion, ~55 mm baseline); no camera needed:


  1. render a calibration set of the seed's board (10x7 squares of 10 mm),
  2. calibrate the rig from it (the code path of 'stereodist calibrate'),
  3. rectify (Bouguet) and save the rig file and a rectified example pair,
  4. render and measure the seed's five experiments (two red 8 mm discs on a sheet)
     and compare every distance with the simulator's exact truth,
  5. a short live run on a moving simulated scene (with an injected camera freeze):
     the real-time pipeline, its safety state, and JSON lines as the robot reads them.

Prints the summary table and where the table and plots are. Takes about two minutes
on two cores (--quick: well under a minute).
"""
EPILOG = """examples:
  stereodist demo
  stereodist demo --out /tmp/demo --quick
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out",
        default="stereodist-demo",
        metavar="DIR",
        help="output directory (default ./stereodist-demo/)",
    )
    p.add_argument(
        "--quick", action="store_true", help="16 calibration pairs, 3 scenes per experiment"
    )
    p.add_argument("--variant", type=int, default=3, help="simulated rig variant (default 3)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="noise seed of the renders")
    p.add_argument("--workers", type=positive_int, default=2, help="processes (default 2)")
    p.add_argument("--no-live", action="store_true", help="skip the final live run")


def _say(msg: str) -> None:
    import sys

    print(msg, file=sys.stderr, flush=True)


def _rectified_example(rig, rig_true, out) -> str:
    """Render one experiment scene, remap it with the calibrated rectification and save
    the pair side by side with horizontal guide lines (for the eye only: the
    measurement never remaps images)."""
    import cv2
    import numpy as np

    from stereodist.experiments.seed import DISC_RADIUS_MM, Scene, scene_pose, textbook_maps
    from stereodist.sim import DiscSheet, render_pair

    x_mid = float((-rig_true.R.T @ rig_true.T)[0] / 2)
    sc = Scene("exp5", 110.0, 50.0, 30.0, x_mid)
    sheet = DiscSheet(np.array([[0.0, 0.0], [sc.separation_mm, 0.0]]), radius_mm=DISC_RADIUS_MM)
    rp = render_pair(rig_true, [(sheet, scene_pose(sc))], seed=1)
    m = textbook_maps(rig)
    rl = cv2.remap(rp.left, m[0], m[1], cv2.INTER_LINEAR)
    rr = cv2.remap(rp.right, m[2], m[3], cv2.INTER_LINEAR)
    both = np.hstack([rl, rr])
    for y in range(20, both.shape[0], 40):
        cv2.line(both, (0, y), (both.shape[1] - 1, y), (0, 160, 0), 1)
    path = f"{out}/rectified_example.png"
    from stereodist import fileio

    fileio.imwrite(path, both)
    return path


def _live_step(args: argparse.Namespace, rig, rig_true, out) -> None:
    """Step 5: a short live run on the simulated moving scene, through the live pipeline.

    Two red discs move toward a mouth point; a frozen right camera is injected for three
    pairs so the safety state is seen to go INVALID and come back. The calibrated rig
    measures; every VALID distance is compared with the simulator's truth.
    """
    if args.no_live:
        return
    from stereodist.live import run_live
    from stereodist.outputs.jsonl import JsonLinesPublisher
    from stereodist.sources.sim import SimSource

    n = 24 if args.quick else 45
    freeze = (n // 2, n // 2 + 3)
    truths: dict[int, float] = {}

    class _TruthKeeping(SimSource):
        def read(self):
            pair = super().read()
            truths[pair.index] = float(pair.truth["distance_mm"])
            return pair

    _say(
        f"Step 5/5: a short live run: {n} pairs of two red discs moving toward a mouth point, "
        f"right camera frozen on pairs {freeze[0]}-{freeze[1] - 1}"
    )
    src = _TruthKeeping(
        rig=rig_true,
        n_frames=n,
        prerender=True,
        workers=args.workers,
        progress=True,
        seed=args.seed + 7,
        faults=f"freeze:right:{freeze[0]}-{freeze[1]}",
    )
    msgs: list[dict] = []
    path = out / "live.jsonl"
    pub = JsonLinesPublisher(path)
    try:
        summary = run_live(src, rig, "red-circles", publishers=[pub], on_message=msgs.append)
    finally:
        pub.close()
        src.close()
    errors = [
        abs(m["distance_mm"] - truths[m["frame"]])
        for m in msgs
        if m["state"] == "VALID" and m.get("frame", -1) in truths
    ]
    states = "".join(m["state"][0] for m in msgs if m.get("frame", -1) >= 0)
    print()
    print(f"live run: {summary.pairs} pairs, states per pair (V valid, D degraded, I invalid):")
    print(f"  {states}")
    reasons = sorted({r for m in msgs if m["state"] == "INVALID" for r in m["reasons"]})
    print(f"  INVALID reasons: {', '.join(reasons) if reasons else 'none'}")
    if errors:
        print(
            f"  {len(errors)} VALID readings, |distance - truth| max {max(errors):.3f} mm, "
            f"mean {sum(errors) / len(errors):.3f} mm"
        )
    print(f"  JSON lines: {path}  (the same stream: stereodist live --source sim --json-lines)")


def run(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from stereodist.boards import Chessboard
    from stereodist.calib.solve import calibrate_images
    from stereodist.experiments.seed import (
        attach_rectification,
        plan_scenes,
        run_experiments,
        summarize,
        summary_markdown,
        write_outputs,
    )
    from stereodist.sim import render_calibration_set, seed_rig

    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n_pairs = 16 if args.quick else 40
    steps = 4 if args.no_live else 5
    board = Chessboard(inner=(9, 6), square_mm=10.0)
    rig_true = seed_rig(variant=args.variant)
    _say(
        f"stereodist demo: a simulated rig like the seed's (fx {rig_true.left.fx:.0f} px, "
        f"baseline {rig_true.baseline_mm:.1f} mm, k1 {rig_true.left.dist[0]:+.2f}); "
        f"outputs in {out}/"
    )
    _say(f"Step 1/{steps}: rendering {n_pairs} calibration pairs of {board.describe()}")
    cs = render_calibration_set(
        rig_true, board, n=n_pairs, seed=args.seed, workers=args.workers, progress=True
    )
    _say(f"Step 2/{steps}: calibrating (the code path of 'stereodist calibrate')")
    res = calibrate_images(
        [(p.left, p.right) for p in cs.pairs], board, workers=args.workers, progress=True
    )
    rig = res.rig
    sb = rig.sigma.get("baseline_mm")
    _say(
        f"  {res.pairs_used}/{n_pairs} pairs used, RMS {rig.rms_px:.3f} px, baseline "
        f"{rig.baseline_mm:.3f} mm"
        + (f" ± {sb:.3f}" if sb else "")
        + f" (true {rig_true.baseline_mm:.3f} mm), fx left {rig.left.fx:.2f} px "
        f"(true {rig_true.left.fx:.2f})"
    )
    _say(f"Step 3/{steps}: rectifying (Bouguet) and saving the rig")
    rig = attach_rectification(rig)
    rig.save(out / "rig.yaml")
    ex = _rectified_example(rig, rig_true, out)
    _say(f"  rig file {out / 'rig.yaml'}; rectified example pair {ex}")
    scenes = plan_scenes(rig_true, quick=args.quick)
    _say(
        f"Step 4/{steps}: the seed's five experiments: rendering and measuring {len(scenes)} scenes "
        "(two red 8 mm discs)"
    )
    rows = run_experiments(
        rig_true, rig, scenes, seed=args.seed + 1000, workers=args.workers, progress=True
    )
    header = (
        f"`stereodist demo`: seed_rig(variant={args.variant}) calibrated from {n_pairs} "
        f"rendered pairs (RMS {rig.rms_px:.3f} px).\n"
    )
    paths = write_outputs(rows, out, header=header)
    summary = summarize(rows)
    print()
    print(summary_markdown(summary))
    worst = max((s["max_abs_error_mm"] or 0.0) for s in summary)
    ok = all(s["within_tolerance"] for s in summary)
    print(
        f"largest |error| over all {len(rows)} scenes: {worst:.3f} mm "
        f"({'all within' if ok else 'NOT all within'} ±0.3 mm)"
    )
    print(f"table: {paths['markdown']} and {paths['csv']}")
    print(
        "plots: "
        + ", ".join(
            str(paths[k]) for k in ("error_vs_separation", "error_vs_depth", "parallel_vs_tilted")
        )
    )
    print(f"rig file: {out / 'rig.yaml'}  (try: stereodist measure --calib {out / 'rig.yaml'} ...)")
    _live_step(args, rig, rig_true, out)
    _say(f"done in {time.perf_counter() - t0:.0f} s")
    return 0
