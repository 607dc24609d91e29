"""``stereodist simulate``: render a dataset of stereo pairs with exact ground truth."""

from __future__ import annotations

import argparse

from stereodist.cli._paths import add_overwrite
from stereodist.outputpaths import Output, Plan

HELP = (
    "render simulated stereo pairs (calibration board, ChArUco, red discs, a drinking "
    "sequence) with exact truth"
)
DESCRIPTION = """Render stereo pairs of the simulated rig (the seed's cameras: 640x480, f ~ 350 px,
strong barrel distortion; see docs/simulator.md) and write them with their exact
ground truth:

  DIR/left_XX.png, DIR/right_XX.png   the pairs (BGR PNG)
  DIR/truth.json                      rig, per-pair poses, 3D points (mm, left camera
                                      frame) and their exact pixels in both images
  DIR/rig_truth.yaml                  the true rig (OpenCV FileStorage, mm)

Scenes: 'calibration' (a chessboard of --inner corners, whole board in both views),
'charuco' (a ChArUco board of (inner+1) squares, allowed partly out of view),
'discs' (two red 8 mm discs on a sheet, 8-20 cm, parallel or tilted 30 deg; truth.json
gives each pair's true distance), 'drinking' (a cup brought to the lips of a textured
face, --pairs frames at 30 fps, written as DIR/left.avi, DIR/right.avi (MJPG),
DIR/truth.json (per frame: rim circle, mouth, rim-to-mouth distance; see
docs/simulator.md) and DIR/rig_truth.yaml).
"""
EPILOG = """examples:
  stereodist simulate --out sim_calib --pairs 40 --inner 9x6 --square-mm 10
  render: 100%|##########| 40/40 [00:12<00:00,  3.2pair/s]
  wrote 40 pairs to sim_calib (truth.json, rig_truth.yaml)

  stereodist simulate --out sim_discs --scene discs --pairs 10 --variant 3 --jpeg 85
  stereodist simulate --out sim_drink --scene drinking --pairs 255
  stereodist simulate --out sim_navy --scene drinking --pairs 61 --look navy

Cup looks (--look, drinking only; docs/rim-matrix.md): white (default), white-glazed,
white-busy, white-dim, skin, red-band, navy, black, paper, clear, ... (the catalogue of
stereodist.sim.looks), or random-N (a seeded draw of the appearance generator).
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--scene", choices=("calibration", "charuco", "discs", "drinking"), default="calibration"
    )
    p.add_argument("--pairs", type=int, default=40, help="number of pairs (default 40)")
    p.add_argument("--inner", default="9x6", metavar="COLSxROWS", help="inner corners (9x6)")
    p.add_argument("--square-mm", type=float, default=10.0, help="square side, mm (10)")
    p.add_argument("--marker-mm", type=float, default=None, help="ChArUco marker side, mm")
    p.add_argument("--dict", default="4x4_50", help="ChArUco dictionary (4x4_50)")
    p.add_argument("--baseline-mm", type=float, default=None, help="baseline, mm (60)")
    p.add_argument("--variant", type=int, default=None, metavar="K", help="a rig like the seed's")
    p.add_argument("--seed", type=int, default=0, help="poses and noise seed (0)")
    p.add_argument("--jpeg", type=int, default=None, metavar="Q", help="JPEG quality 1-100")
    p.add_argument("--no-effects", action="store_true", help="perfect images (no noise...)")
    p.add_argument("--workers", type=int, default=2, help="render processes (2)")
    p.add_argument(
        "--look",
        default=None,
        metavar="NAME",
        help="cup appearance of the drinking scene (a catalogue name or random-N)",
    )
    add_overwrite(p)


def paths(args: argparse.Namespace) -> Plan:
    """Writes the folder --out (empty or new: a dataset is not mixed with another)."""
    return Plan(outputs=[Output("--out", args.out, kind="dir", fresh=(".",))])


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import sys
    from pathlib import Path

    from stereodist.boards import CharucoBoard, Chessboard, parse_grid
    from stereodist.errors import InputError
    from stereodist.sim import Effects, render_calibration_set, seed_rig
    from stereodist.sim.calibration import board_dict, render_scenes
    from stereodist.sim.dataset import write_dataset
    from stereodist.sim.discs import disc_pair_scenes

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise InputError(f"--out {args.out}: exists and is not a directory")
    if args.pairs < 1:
        raise InputError(f"--pairs must be at least 1, got {args.pairs}")
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.baseline_mm is not None and not args.baseline_mm > 0:
        raise InputError(f"--baseline-mm must be positive, got {args.baseline_mm}")
    effects = Effects.none() if args.no_effects else Effects()
    if args.jpeg is not None:
        if not 1 <= args.jpeg <= 100:
            raise InputError(f"--jpeg must be a quality 1-100, got {args.jpeg}")
        effects = dataclasses.replace(effects, jpeg_quality=args.jpeg)
    if args.look is not None and args.scene != "drinking":
        raise InputError(f"--look {args.look}: only for --scene drinking")
    rig = seed_rig(baseline_mm=args.baseline_mm, variant=args.variant)
    meta = {"scene": args.scene, "effects": effects.to_dict(), "seed": args.seed}
    if args.scene == "drinking":
        from stereodist.sim.drinking import DrinkingScene, write_drinking

        scene = DrinkingScene(look=args.look) if args.look is not None else None
        write_drinking(
            args.out,
            args.pairs,
            scene=scene,
            rig=rig,
            effects=effects,
            seed=args.seed,
            workers=args.workers,
            progress=True,
        )
        print(
            f"wrote {args.pairs} frames to {args.out} (left.avi, right.avi, truth.json, "
            "rig_truth.yaml)",
            file=sys.stdout,
        )
        return 0
    if args.scene == "discs":
        scenes, info = disc_pair_scenes(rig, n=args.pairs, seed=args.seed)
        pairs = render_scenes(
            rig, scenes, seed=args.seed, effects=effects, progress=True, workers=args.workers
        )
        write_dataset(args.out, rig, pairs, meta=meta, extra=info)
    else:
        inner = parse_grid(args.inner)
        if not args.square_mm > 0:
            raise InputError(f"--square-mm must be positive, got {args.square_mm}")
        board: Chessboard | CharucoBoard
        if args.scene == "calibration":
            board = Chessboard(inner=inner, square_mm=args.square_mm)
            full_view = True
        else:
            marker = args.marker_mm if args.marker_mm is not None else 0.7 * args.square_mm
            board = CharucoBoard(
                squares=(inner[0] + 1, inner[1] + 1),
                square_mm=args.square_mm,
                marker_mm=marker,
                dictionary=args.dict,
            )
            full_view = False
        cs = render_calibration_set(
            rig,
            board,
            n=args.pairs,
            seed=args.seed,
            effects=effects,
            full_view=full_view,
            progress=True,
            workers=args.workers,
        )
        meta["board"] = board_dict(board)
        write_dataset(args.out, rig, cs.pairs, meta=meta)
    print(f"wrote {args.pairs} pairs to {args.out} (truth.json, rig_truth.yaml)", file=sys.stdout)
    return 0
