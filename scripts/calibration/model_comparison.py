"""Lens model and solve strategy compared on the seed-like rendered set.

Detects the board once (``detect_pairs``), then solves with each of the
``SolveOptions`` of docs/calibration.md's "Solve: model and flags chosen by
measurement" table: 5 coefficients joint (the default), 5 coefficients mono then
stereo (``CALIB_FIX_INTRINSIC``), k3 fixed at 0, the rational model, and the default
without outlier rejection. Prints per option the fx / baseline errors against the
true rig, the stereo RMS, the solve time (mono + rejection rounds + covariance) and
the used / rejected pairs.

Usage: ``python scripts/calibration/model_comparison.py [--pairs 40] [--seed 1]``
"""

from __future__ import annotations

import time

import numpy as np
from _seedset import parse_set_args, render_seed_set

from stereodist.calib.solve import SolveOptions, detect_pairs, solve_pairs

OPTIONS: dict[str, SolveOptions] = {
    "5 coeff., joint (default)": SolveOptions(model="plumb_bob"),
    "5 coeff., mono then stereo": SolveOptions(model="plumb_bob", strategy="mono_then_stereo"),
    "5 coeff., k3 fixed at 0": SolveOptions(model="plumb_bob", fix_k3=True),
    "rational (8 coeff.), joint": SolveOptions(model="rational"),
    "5 coeff., joint, no rejection": SolveOptions(model="plumb_bob", reject=False),
}


def main() -> None:
    args = parse_set_args(__doc__.splitlines()[0])
    cs = render_seed_set(args)
    rig, board = cs.rig, cs.board
    t0 = time.perf_counter()
    dets = detect_pairs(
        [p.left for p in cs.pairs], [p.right for p in cs.pairs], board, workers=args.workers
    )
    print(
        f"detection {time.perf_counter() - t0:.2f} s, skipped {[d.reason for d in dets if not d.ok]}"
    )
    print(f"{'model / strategy':31s} {'fx L':>8s} {'fx R':>8s} {'baseline':>8s}  RMS px  time")
    for label, opt in OPTIONS.items():
        t0 = time.perf_counter()
        st, rejected, _ = solve_pairs(dets, board, options=opt)
        dt = time.perf_counter() - t0
        fxl = (st.K1[0, 0] / rig.left.fx - 1) * 100
        fxr = (st.K2[0, 0] / rig.right.fx - 1) * 100
        eb = (float(np.linalg.norm(st.T)) / rig.baseline_mm - 1) * 100
        print(
            f"{label:31s} {fxl:+7.3f}% {fxr:+7.3f}% {eb:+7.3f}%  {st.rms:.3f}  {dt:.2f} s"
            f"  used {len(st.used)}, rejected {len(rejected)}"
        )
        for index, reason in rejected:
            print(f"    pair {index}: {reason}")


if __name__ == "__main__":
    main()
