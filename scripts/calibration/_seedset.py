"""The "seed-like set" of docs/calibration.md, shared by the calibration scripts.

``seed_rig(variant=3)``, the seed's 10x7-square 10 mm board, 40 rendered pairs, seed 1,
unless the command line says otherwise.
"""

from __future__ import annotations

import argparse

from stereodist.boards import Chessboard
from stereodist.sim import CalibrationSet, render_calibration_set, seed_rig


def parse_set_args(description: str) -> argparse.Namespace:
    """--pairs, --seed, --variant, --workers with the doc's defaults."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--pairs", type=int, default=40, help="rendered pairs (default 40)")
    ap.add_argument("--seed", type=int, default=1, help="render seed (default 1)")
    ap.add_argument("--variant", type=int, default=3, help="seed_rig variant (default 3)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    return ap.parse_args()


def render_seed_set(args: argparse.Namespace) -> CalibrationSet:
    """Render the set described by ``args`` and say which one it is."""
    rig = seed_rig(variant=args.variant)
    board = Chessboard((9, 6), 10.0)
    cs = render_calibration_set(rig, board, n=args.pairs, seed=args.seed, workers=args.workers)
    print(f"seed-like set: seed_rig(variant={args.variant}), {args.pairs} pairs, seed {args.seed}")
    return cs
