#!/usr/bin/env python
"""Where face-mouth's time goes: CPU ms per pair of each stage, per runtime.

The frames are ``stereodist bench --targets face-mouth``'s (the drinking sequence's
pairs 40-56 at 30 fps, played forwards and backwards), the target ``face-mouth`` alone
(tracked, one OpenCV thread). Each stage is a function of the target, timed by
wrapping it (``time.process_time`` before and after every call: a few µs per call of
overhead, nested stages counted in their parents too); the runtimes of the face models
(OpenCV's dnn, LiteRT when installed) alternate in rounds so both see the same load;
medians over the rounds.

SYNOPSIS
    python scripts/bench/face_stages.py [--pairs 200] [--rounds 3]
"""

from __future__ import annotations

import argparse
import collections
import functools
import os
import time
from typing import Any

import cv2
import numpy as np

STAGES = (
    # (module, owner or None, function, label)
    ("stereodist.targets.face_mouth", "FaceMouthTarget", "locate", "locate (all)"),
    ("stereodist.targets.face_track", "FaceTracker", "landmarks", "landmarks, both views"),
    ("stereodist.targets.face_landmarks", "FaceModels", "landmarks", "  model calls (warp, run)"),
    ("stereodist.targets.face_track", None, "crop_from_points", "  next crop"),
    ("stereodist.targets.face_track", None, "still_shift", "  still test"),
    ("stereodist.targets.face_track", None, "still_view", "  still record"),
    ("stereodist.targets.face_mouth", None, "_grey", "grey views"),
    ("stereodist.targets.face_mouth", "FaceMouthTarget", "_refine", "lip + reference matching"),
    ("stereodist.targets.face_mouth", None, "match_points", "  match_points (2 calls)"),
    ("stereodist.targets.face_mouth", None, "continuity", "  surface fit, continuity"),
    ("stereodist.targets.face_mouth", None, "surface_slope", "  surface slopes"),
    ("stereodist.targets.face_mouth", "FaceMouthTarget", "_off_last_seen", "jump check"),
    ("stereodist.targets.face_mouth", None, "_surface_normal", "surface normal"),
    ("stereodist.targets.face_mouth", None, "mouth_covariance", "covariance"),
    ("stereodist.targets.face_mouth", None, "_mouth_gap", "the gap (both views)"),
    ("stereodist.targets.face_mouth", None, "measure_opening", "  measure_opening"),
)


def _wrap(acc: dict[str, float], label: str, f: Any) -> Any:
    @functools.wraps(f)
    def timed(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        try:
            return f(*a, **k)
        finally:
            acc[label] += time.process_time() - c0

    return timed


def main() -> None:
    import importlib

    from stereodist.bench.live import frame_order, render_frames
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.targets.face_landmarks import FaceModels, litert_available
    from stereodist.targets.face_mouth import FaceMouthTarget

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=200, help="pairs per round (200)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds per runtime (3)")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    rig, frames = render_frames("face-mouth", n=16)
    st = SparseStereo(rig)
    acc: dict[str, float] = collections.defaultdict(float)
    for mod, owner, fn, label in STAGES:
        m = importlib.import_module(mod)
        holder = getattr(m, owner) if owner else m
        setattr(holder, fn, _wrap(acc, label, getattr(holder, fn)))
    runtimes = ("opencv", "litert") if litert_available() else ("opencv",)
    targets = {}
    order = frame_order("face-mouth", len(frames), a.pairs)
    for r in runtimes:
        t = FaceMouthTarget()
        t.models = FaceModels(runtime=r)
        for i in order[:20]:
            t.locate(*frames[i], st)
        targets[r] = t
    per: dict[str, dict[str, list[float]]] = {r: collections.defaultdict(list) for r in runtimes}
    load0 = os.getloadavg()[0]
    for _ in range(a.rounds):
        for r, t in targets.items():
            acc.clear()
            for i in order:
                t.locate(*frames[i], st)
            for _, _, _, label in STAGES:
                per[r][label].append(1000 * acc[label] / len(order))
    print(
        f"face-mouth alone on the bench's drinking frames, CPU ms per pair (medians of"
        f" {a.rounds} rounds x {a.pairs} pairs; load {load0:.1f} -> {os.getloadavg()[0]:.1f})\n"
    )
    print("| stage | " + " | ".join(runtimes) + " |")
    print("|---|" + "---|" * len(runtimes))
    for _, _, _, label in STAGES:
        cells = [f"{float(np.median(per[r][label])):.2f}" for r in runtimes]
        print(f"| {label} | " + " | ".join(cells) + " |")
    for r, t in targets.items():
        print(f"\n{r}: {t.stats} (still: a view's model run reused)")


if __name__ == "__main__":
    main()
