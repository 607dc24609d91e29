"""Benchmark: the per-pair cost of the rig-health checks (live/righealth.py).

Runs the live pipeline over the rendered knock frames (tests/live/rig_knock_data.py,
rendered into --cache on first use, ~45 s) on a healthy rig, three ways in the same
run: without rig health (the baseline), with ``--rig-check`` (features only), and with
a rig reference (the mouth as ``point:X,Y``). It prints the per-pair wall time of each,
the difference to the baseline, and that difference without the reference target's
own detection (a target's cost, the same as measuring it), plus the cost of one
feature check. One core (OMP/OpenCV threads set to 1).

    python scripts/bench/rig_health.py --cache /tmp/rig_knock --pairs 300
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default="/tmp/rig_knock", help="render cache dir")
    ap.add_argument("--pairs", type=int, default=300)
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from tests.live import rig_knock_data as kd

    from stereodist.live.pipeline import MeasurementPipeline
    from stereodist.live.righealth import (
        RigHealthConfig,
        build_rig_health,
        estimate_from_features,
        match_features,
    )
    from stereodist.sim import seed_rig

    root = Path(args.cache)
    root.mkdir(parents=True, exist_ok=True)
    frames = kd.load(root)
    rig = seed_rig()
    x, y = frames.mouth_left_px
    ref = f"point:{round(x)},{round(y)}"
    pairs = [p for p, _ in frames.sequence(args.pairs)]

    def run(health) -> tuple[float, float]:
        """(pipeline ms/pair, ms/pair inside RigHealth.update incl. feature checks)."""
        spent = [0.0]
        if health is not None:
            inner = health.update

            def timed(*a, **k):
                t = time.perf_counter()
                try:
                    return inner(*a, **k)
                finally:
                    spent[0] += time.perf_counter() - t

            health.update = timed
        pipe = MeasurementPipeline(rig, "red-circles", rig_health=health)
        for p in pairs[:5]:
            pipe.process(p)  # warm-up (caches)
        spent[0] = 0.0
        t0 = time.perf_counter()
        for p in pairs:
            pipe.process(p)
        n = len(pairs)
        return 1000 * (time.perf_counter() - t0) / n, 1000 * spent[0] / n

    base, _ = run(None)
    feat, feat_logic = run(build_rig_health(rig, None, config=RigHealthConfig()))
    withref, ref_logic = run(build_rig_health(rig, ref, config=RigHealthConfig()))
    t0 = time.perf_counter()
    for p in pairs[:20]:
        pl, pr = match_features(p.left, p.right)
        estimate_from_features(rig, pl, pr)
    one_check = 1000 * (time.perf_counter() - t0) / 20
    every = RigHealthConfig().feature_every
    print(f"pairs: {len(pairs)} (healthy rig, 640x480, one core)")
    print(f"pipeline without rig health:     {base:7.3f} ms/pair (baseline)")
    print(f"  --rig-check (features only):   {feat:7.3f} ms/pair (x{feat / base:.2f})")
    print(f"    in RigHealth.update:         {feat_logic:7.3f} ms/pair")
    print(f"  --rig-reference {ref}: {withref:7.3f} ms/pair (x{withref / base:.2f})")
    print(f"    in RigHealth.update:         {ref_logic:7.3f} ms/pair")
    print(f"    the reference target's detection: the rest ({withref - base - ref_logic:.3f})")
    print(
        f"one feature check (ORB match + fit): {one_check:.2f} ms, every {every} pairs "
        f"= {one_check / every:.3f} ms/pair amortised"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
