"""2σ coverage of the reported baseline σ over independent rendered calibration sets.

Renders ``--sets`` independent calibration sets of ``--pairs`` pairs of the
seed-like rig (render seeds ``--first-seed`` ...), calibrates each with the default
``calibrate_images`` and counts how often the true baseline (and fx_left) lies within
the reported 2σ; prints z = (estimate − truth) / σ per set and its mean and std
(docs/calibration.md, "2σ coverage on rendered sets"; issue 4 "Done when").

Usage: ``python scripts/calibration/baseline_2sigma_coverage.py [--sets 20] [--pairs 15]
[--variant 3] [--first-seed 1000]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from stereodist.boards import Chessboard
from stereodist.calib.solve import calibrate_images
from stereodist.sim import render_calibration_set, seed_rig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", type=int, default=20, help="independent sets (default 20)")
    ap.add_argument("--pairs", type=int, default=15, help="pairs per set (default 15)")
    ap.add_argument("--variant", type=int, default=3, help="seed_rig variant (default 3)")
    ap.add_argument("--first-seed", type=int, default=1000, help="first render seed (1000)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    args = ap.parse_args()
    rig = seed_rig(variant=args.variant)
    board = Chessboard((9, 6), 10.0)
    z_b, z_fx = [], []
    t0 = time.perf_counter()
    for s in range(args.sets):
        seed = args.first_seed + s
        cs = render_calibration_set(rig, board, n=args.pairs, seed=seed, workers=args.workers)
        res = calibrate_images([(p.left, p.right) for p in cs.pairs], board, workers=args.workers)
        e_b = res.rig.baseline_mm - rig.baseline_mm
        s_b = res.rig.sigma["baseline_mm"]
        e_fx = res.rig.left.fx - rig.left.fx
        s_fx = res.rig.sigma["fx_left"]
        z_b.append(e_b / s_b)
        z_fx.append(e_fx / s_fx)
        print(
            f"seed {seed}: baseline {e_b:+.4f} mm, σ {s_b:.4f}, z {z_b[-1]:+.2f};  "
            f"fx_left {e_fx:+.3f} px, σ {s_fx:.3f}, z {z_fx[-1]:+.2f};  "
            f"used {res.pairs_used}, rejected {len(res.rejected)}  "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    zb, zf = np.array(z_b), np.array(z_fx)
    n = len(zb)
    print(
        f"baseline within 2σ: {np.sum(np.abs(zb) < 2)}/{n} ({np.mean(np.abs(zb) < 2):.0%}), "
        f"z mean {zb.mean():+.2f}, std {zb.std():.2f}"
    )
    print(
        f"fx_left within 2σ: {np.sum(np.abs(zf) < 2)}/{n} ({np.mean(np.abs(zf) < 2):.0%}), "
        f"z mean {zf.mean():+.2f}, std {zf.std():.2f}"
    )


if __name__ == "__main__":
    main()
