#!/usr/bin/env python
"""Two versions of the package, one process, alternating chunks: the live bench's
sparse path (``stereodist bench``'s, by CPU time) of a base tree against this one.

On a shared machine the CPU-time rate of the same code moves by up to 40 % from one
minute to the next (the load, the caches and hyperthreads it shares); two bench runs
one after the other compare minutes, not code. Here both versions run in the same
process on the same pre-rendered pairs, in chunks of a few pairs, taking turns (the
order swapped every round), so both see the same load; the ratio of their CPU times
is the figure. The base tree is a source folder of another version (``git archive
main | tar -x -C DIR``); its modules are imported under the same names after this
tree's are set aside (each version keeps its own module objects and numba cache).

SYNOPSIS
    git archive main | tar -x -C /tmp/main-snap
    python scripts/bench/ab_live.py --base /tmp/main-snap/src [--kind face-mouth]
        [--chunk 20] [--rounds 30]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any


def _load(src: str | None, kind: str, rig: Any, frames: Any) -> tuple[Any, Any]:
    """The sparse path of the package found at ``src`` (None: the installed one)."""
    for name in [k for k in sys.modules if k == "stereodist" or k.startswith("stereodist.")]:
        del sys.modules[name]
    if src:
        sys.path.insert(0, src)
    try:
        import stereodist.bench.live as live

        if src and not live.__file__.startswith(src):
            raise SystemExit(f"ab_live: {src} does not hold the package stereodist")
        path = live.SparsePath(rig, frames, live.target_spec(kind))
        return path, live.frame_order(kind, len(frames), 4000)
    finally:
        if src:
            sys.path.remove(src)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="source folder of the base version")
    ap.add_argument("--kind", default="face-mouth", help="bench kind (face-mouth)")
    ap.add_argument("--chunk", type=int, default=20, help="pairs per turn (20)")
    ap.add_argument("--rounds", type=int, default=30, help="turns of each version (30)")
    a = ap.parse_args()
    base = str(Path(a.base).resolve())
    if not (Path(base) / "stereodist").is_dir():
        print(f"ab_live: {base}: no stereodist package in it", file=sys.stderr)
        raise SystemExit(2)
    import cv2

    cv2.setNumThreads(1)
    from stereodist.bench.live import render_frames

    rig, frames = render_frames(a.kind, n=16)
    paths = {"base": _load(base, a.kind, rig, frames), "this": _load(None, a.kind, rig, frames)}
    for path, order in paths.values():
        path.run(order[:30])  # warm: tracked, kernels compiled
    cpu = dict.fromkeys(paths, 0.0)
    per: dict[str, list[float]] = {k: [] for k in paths}
    load0 = os.getloadavg()[0]
    k = 30
    for r in range(a.rounds):
        for name in list(paths) if r % 2 == 0 else list(paths)[::-1]:
            path, order = paths[name]
            c0 = time.process_time()
            path.run(order[k : k + a.chunk])
            dt = time.process_time() - c0
            cpu[name] += dt
            per[name].append(1000 * dt / a.chunk)
        k = 30 + (k - 30 + a.chunk) % 3000
    n = a.chunk * a.rounds
    for name in paths:
        print(
            f"{name}: {n / cpu[name]:.1f} pairs/s by CPU time ({1000 * cpu[name] / n:.2f} ms"
            f" per pair; median chunk {statistics.median(per[name]):.2f} ms)"
        )
    print(
        f"this / base: {cpu['base'] / cpu['this']:.3f}x ({a.rounds} turns of {a.chunk} pairs"
        f" each; load {load0:.1f} -> {os.getloadavg()[0]:.1f})"
    )


if __name__ == "__main__":
    main()
