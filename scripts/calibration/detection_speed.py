"""Detection throughput with 1 and 2 worker processes, on board and boardless pairs.

Writes the seed-like rendered set as PNG files into a temporary directory, plus
boardless pairs of Gaussian noise (mean 128, σ 8 DN), and times ``detect_pairs`` on
the files (reading included) with 1 and 2 workers (docs/calibration.md, "Speed").
The 2-worker figure includes the forkserver start-up. Figures depend on the machine's
load; the script prints the load average.

Usage: ``python scripts/calibration/detection_speed.py [--pairs 40] [--blank 10]``
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from stereodist.boards import Chessboard
from stereodist.calib.solve import detect_pairs
from stereodist.sim import render_calibration_set, seed_rig


def _rate(lefts: list[str], rights: list[str], board: Chessboard, workers: int) -> float:
    """Pairs per second of ``detect_pairs`` on the files."""
    t0 = time.perf_counter()
    detect_pairs(lefts, rights, board, workers=workers)
    return len(lefts) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=40, help="rendered board pairs (default 40)")
    ap.add_argument("--blank", type=int, default=10, help="boardless noise pairs (default 10)")
    ap.add_argument("--seed", type=int, default=1, help="render seed (default 1)")
    ap.add_argument("--variant", type=int, default=3, help="seed_rig variant (default 3)")
    args = ap.parse_args()
    rig = seed_rig(variant=args.variant)
    board = Chessboard((9, 6), 10.0)
    cs = render_calibration_set(rig, board, n=args.pairs, seed=args.seed)
    rng = np.random.default_rng(0)
    w, h = rig.image_size
    with tempfile.TemporaryDirectory() as tmp:
        lefts, rights = (list(map(str, paths)) for paths in cs.write(tmp))
        blank = []
        for i in range(args.blank):
            path = str(Path(tmp) / f"blank_{i}.png")
            noise = np.clip(128 + rng.normal(0, 8, (h, w, 3)), 0, 255).astype(np.uint8)
            cv2.imwrite(path, noise)
            blank.append(path)
        print(f"load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs")
        for workers in (1, 2):
            board_rate = _rate(lefts, rights, board, workers)
            blank_rate = _rate(blank, blank, board, workers)
            print(
                f"workers {workers}: {len(lefts)} board pairs {board_rate:.1f} pairs/s, "
                f"{len(blank)} boardless pairs {blank_rate:.1f} pairs/s"
            )


if __name__ == "__main__":
    main()
