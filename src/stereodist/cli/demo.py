"""``stereodist demo``: the whole chain on the built-in simulated rig, no camera needed."""

from __future__ import annotations

import argparse

from stereodist.cli._paths import add_overwrite
from stereodist.cli._types import nonnegative_int, positive_int
from stereodist.outputpaths import Output, Plan

HELP = (
    "tour on a simulated rig: render, calibrate, rectify, the seed's five experiments, "
    "a live run, the drinking scene"
)
DESCRIPTION = """Runs stereodist end to end on a simulated two-camera rig like the seed's
(640x480, f≈350 px, strong barrel distortion, ~55 mm baseline); no camera needed:


  1. render a calibration set of the seed's board (10x7 squares of 10 mm),
  2. calibrate the rig from it (the code path of 'stereodist calibrate'),
  3. rectify (Bouguet) and save the rig file and a rectified example pair,
  4. render and measure the seed's five experiments (two red 8 mm discs on a sheet)
     and compare every distance with the simulator's exact truth,
  5. a short live run on a moving simulated scene (with an injected camera freeze):
     the real-time pipeline, its safety state, and JSON lines as the robot reads them,
  6. the drinking scene: teach the mouth (a red disc held at the lips, 'stereodist
     teach mouth'), then a cup approaching the lips from 80 mm to contact, with a hand
     over the rim in one view for a moment, measured by 'live --targets
     cup-rim,fixed:mouth.json' from MJPG videos and compared with the exact truth
     (table, and a plot of distance vs time with the ±2σ band and the state).

Prints the summary tables and where the tables and plots are. Takes a few minutes on
two cores (--quick: about a minute and a half; the drinking step alone ~40 s).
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
    p.add_argument("--no-live", action="store_true", help="skip the live run (step 5)")
    p.add_argument("--no-drinking", action="store_true", help="skip the drinking scene (step 6)")
    add_overwrite(p)


# A demo folder carries this file: a later demo run into it replaces its own outputs
# (the README's first command run twice works), while a folder with other content is
# still refused without --overwrite.
DEMO_STAMP = ".stereodist-demo"


def paths(args: argparse.Namespace) -> Plan:
    """Writes the folder --out (empty, new, or an earlier demo's: its stamp file)."""
    from pathlib import Path

    if (Path(args.out) / DEMO_STAMP).is_file():
        args.overwrite = True  # the folder is an earlier demo's own
    return Plan(outputs=[Output("--out", args.out, kind="dir", fresh=(".",))])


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


def _live_step(args: argparse.Namespace, rig, rig_true, out, steps: int) -> None:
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
        f"Step 5/{steps}: a short live run: {n} pairs of two red discs moving toward a mouth point, "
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


def _teach_mouth(args: argparse.Namespace, rig_true, out) -> tuple[str, list[float] | None]:
    """Teach the mouth on the simulated teaching sequence (a red disc held at the lips
    with hand tremor, then taken away: the lips record) with 'stereodist teach mouth';
    (the fixed: spec, the taught point's true position) or, when teaching is refused,
    the head's rest mouth."""
    import json

    from stereodist.cli.main import main as cli_main
    from stereodist.sim.teach import TeachScene, write_teach

    fps = 15.0
    n = 15 if args.quick else 30
    n_lips = 8 if args.quick else 15  # then the disc taken away: the lips record
    d = out / "teach"
    _, _, truth_path = write_teach(
        d,
        n + n_lips,
        scene=TeachScene(removed_s=n / fps),
        rig=rig_true,
        fps=fps,
        seed=args.seed + 11,
        workers=args.workers,
    )
    truth = json.loads(truth_path.read_text())
    mouth = out / "mouth.json"
    code = cli_main(
        [
            "teach",
            "mouth",
            "--calib",
            str(out / "rig.yaml"),
            "--source",
            f"video:{d / 'left.avi'},{d / 'right.avi'}",
            "--targets",
            "red-circles",
            "--out",
            str(mouth),
            "--seconds",
            f"{n / fps:.3f}",
            "--overwrite",  # the folder was checked (paths): this run owns it
        ]
    )
    if code == 0:
        return f"fixed:{mouth}", truth["disc_mean_mm"]
    _say("  teaching refused (see above): the mouth is taken at the head's rest point instead")
    return "fixed:{:.4f},{:.4f},{:.4f}".format(*truth["mouth_rest_mm"]), None


def _drinking_step(args: argparse.Namespace, rig_true, out, steps: int) -> None:
    """Step 6: teach the mouth, then measure a cup rim approaching it, against truth.

    The head is still (a fixed mouth is then exactly right; the head moving on the
    helmet is what face-mouth's cross-check is for); a hand hides most of the rim in
    the left view on a few pairs mid-approach. The calibrated rig measures, through
    the real video: source and the live runner.
    """
    if args.no_drinking:
        return
    import json
    import time

    from stereodist.experiments.drinking import (
        compare_with_truth,
        measure_video,
        plot_drinking,
        summarize,
    )
    from stereodist.rig import StereoRig
    from stereodist.sim.drinking import DrinkingScene, write_drinking

    t0 = time.perf_counter()
    fps = 10.0 if args.quick else 15.0
    n = round(4.0 * fps) + 1  # the approach: 80 mm from the lips to contact
    hand = (n // 2 - 2, n // 2 + 2) if args.quick else (n // 2 - 3, n // 2 + 3)
    _say(
        f"Step {steps}/{steps}: the drinking scene: teach the mouth (a red disc held at the "
        f"lips), then {n} pairs at {fps:g} fps of a cup approaching it, a hand over the rim "
        f"in the left view on pairs {hand[0]}-{hand[1] - 1}"
    )
    spec, taught_truth = _teach_mouth(args, rig_true, out)
    still = DrinkingScene(head_motion_mm=(0, 0, 0), head_motion_deg=(0, 0, 0))
    d = out / "drinking"
    _, _, truth_path = write_drinking(
        d,
        n,
        scene=still,
        rig=rig_true,
        fps=fps,
        faults=f"hand:left:{hand[0]}-{hand[1]}",
        seed=args.seed + 13,
        workers=args.workers,
        progress=True,
    )
    truth = json.loads(truth_path.read_text())
    if taught_truth is None:
        taught_truth = truth["mouth_rest_mm"]
    rig = StereoRig.load(out / "rig.yaml")
    targets = f"cup-rim,{spec}"
    msgs = measure_video(d, rig, targets, jsonl=out / "drinking.jsonl")
    rows = compare_with_truth(truth, msgs, taught_truth)
    s = summarize(rows)
    plot = plot_drinking(
        rows,
        out / "demo_drinking.png",
        title=f"stereodist live --targets {targets.replace(str(out) + '/', '')}: "
        f"{s['pairs']} pairs, hand over the rim (left view) on pairs {hand[0]}-{hand[1] - 1}",
    )
    import numpy as np

    off = float(np.linalg.norm(np.subtract(taught_truth, truth["mouth_rest_mm"])))
    hi, lo = s["truth_range_mm"]
    print()
    print(
        f"drinking scene: {s['pairs']} pairs at {fps:g} fps, the rim from {hi:.1f} to "
        f"{lo:.1f} mm of the taught mouth (taught point {off:.2f} mm in front of the lips: "
        "the disc's card)"
    )
    print("| pairs | VALID | VALID, no fault | max abs error, VALID | mean | σ range |")
    print("|---|---|---|---|---|---|")
    mx = "-" if s["max_abs_error_mm"] is None else f"{s['max_abs_error_mm']:.3f} mm"
    mean = "-" if s["mean_abs_error_mm"] is None else f"{s['mean_abs_error_mm']:.3f} mm"
    sr = "-" if s["sigma_min_mm"] is None else f"{s['sigma_min_mm']:.3f}-{s['sigma_max_mm']:.3f} mm"
    print(
        f"| {s['pairs']} | {100 * s['valid_share']:.0f} % | "
        f"{100 * s['clean_valid_share']:.0f} % | {mx} | {mean} | {sr} |"
    )
    print(f"  states per pair (V valid, D degraded, I invalid): {s['states']}")
    reasons = ", ".join(f"{k} ({v})" for k, v in sorted(s["invalid_reasons"].items()))
    print(f"  INVALID reasons: {reasons or 'none'}")
    print(f"  plot: {plot}  JSON lines: {out / 'drinking.jsonl'}  videos: {d}/")
    _say(f"  drinking step: {time.perf_counter() - t0:.0f} s")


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
    (out / DEMO_STAMP).write_text(
        "written by 'stereodist demo'; a later demo replaces this folder\n"
    )
    n_pairs = 16 if args.quick else 40
    steps = 4 + (not args.no_live) + (not args.no_drinking)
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
    _live_step(args, rig, rig_true, out, steps)
    _drinking_step(args, rig_true, out, steps)
    _say(f"done in {time.perf_counter() - t0:.0f} s")
    return 0
