"""Figures of the drinking acceptance test (tests/live/test_drinking.py), printed.

Renders the test's data once into OUT (the rig calibrated from 20 rendered boards, the
clean approach with the head still, the fault sequence with the head moving; ~50 s CPU)
unless OUT/done exists, runs ``stereodist live --targets cup-rim,fixed:...`` on both
with the test's options, and prints per run: pairs, VALID share, the largest and mean
|error| of VALID readings (clean: vs ``distance_mm``; faults: vs ``distance_rest_mm``),
the largest |error|/σ, the share within 2σ, the σ range, the states string and the
reasons by prefix.

    python scripts/drinking/e2e_figures.py /tmp/drinking_e2e
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.live import test_drinking as T


def main(out: str) -> None:
    root = Path(out)
    if not (root / "done").exists():
        root.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        T._render(root)
        (root / "done").touch()
        print(f"rendered in {time.perf_counter() - t0:.0f} s wall")
    for name, key in (("clean", "distance_mm"), ("faults", "distance_rest_mm")):
        truth, by = T._live(root, name, root / f"{name}.jsonl")
        errs = T._errors(truth, by, key)
        e = np.array([x[1] for x in errs])
        s = np.array([x[2] for x in errs])
        print(
            f"{name}: {len(by)} pairs, VALID {len(errs)} ({len(errs) / len(by):.1%}), "
            f"max |error| {e.max():.3f} mm, mean {e.mean():.3f} mm, max |error|/σ "
            f"{(e / s).max():.2f}, within 2σ {np.mean(e <= 2 * s):.1%}, "
            f"σ {s.min():.3f}-{s.max():.3f} mm"
        )
        print("  states:", "".join(by[k]["state"][0] for k in sorted(by)))
        reasons: dict[str, int] = {}
        for m in by.values():
            for r in m["reasons"]:
                reasons[r.split(":")[0]] = reasons.get(r.split(":")[0], 0) + 1
        print("  reasons:", reasons)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "drinking_e2e")
