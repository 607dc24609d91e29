"""Benchmark of the clearance step: the drinking pipeline with and without ``--face``.

:func:`bench_clearance` renders (once, not timed) ``frames`` pairs of the simulator's
clean approach to the lips (``sim.clearance``, 15 fps, mid-approach, where the cup is
30-80 mm from the face and the corridor is largest) and 15 pairs of the still face,
teaches the face from those (``surface.teach``), and then times, on one core
(``cv2.setNumThreads(1)``; the numba kernels are single-threaded), the drinking
pipeline ``cup-rim,fixed:<mouth>`` (``MeasurementPipeline.process`` on decoded grey
frames, what ``run_live`` gets from an MJPG camera with grey decoding) without and
with the :class:`~stereodist.live.clearance.ClearanceStep`, in alternating chunks of
``chunk`` pairs (the frames played forwards and backwards, so the rim stays tracked),
``pairs`` pairs each. Times are CPU times (``time.process_time``: what one free core
would give on this shared machine) and wall times.

Printed: per pair the pipeline alone, with the step, their difference (the ROI's
dense depth + the clearance: issue 22's <= 3 ms), the ratio, the pipeline with the
step in pairs/s (issue 22's >= 200), the step's own split (clearance geometry,
corridor) and the ROI's sizes.

``--accuracy`` prints instead the accuracy of the rendered approaches (the harness of
tests/live/test_clearance.py, :func:`run_approach`, at full length): per approach the
VALID pairs, their largest error against the exact clearance and in σ, the parts named
right, the DEGRADED pairs; the lips approach with a jaw opening (``sim.jaw``); and the
hand pass.

SYNOPSIS
    python -m stereodist.bench.clearance [--pairs 300] [--frames 16]
    python -m stereodist.bench.clearance --accuracy
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from stereodist.errors import InputError


def _frames(n: int, seed: int) -> tuple[list, Any, Any]:
    from stereodist.sim.clearance import clearance_jobs, render_clearance, still_face_jobs
    from stereodist.sim.rigs import seed_rig

    rig = seed_rig()
    still = [
        (a, b)
        for a, b, _ in render_clearance(still_face_jobs(15, rig=rig, seed=seed), progress=True)
    ]
    jobs = clearance_jobs(61, approach="lips", rig=rig, fps=15.0, seed=seed)[14 : 14 + n]
    grey = [
        (cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), cv2.cvtColor(b, cv2.COLOR_BGR2GRAY))
        for a, b, _ in render_clearance(jobs, progress=True)
    ]
    return grey, still, rig


@dataclass
class _Counts:
    """One pipeline's running figures: CPU and wall seconds, pairs timed, pairs not
    INVALID, and the next pair's index ``k``."""

    cpu: float = 0.0
    wall: float = 0.0
    n: int = 0
    valid: int = 0
    k: int = 0


def bench_clearance(
    *, frames: int = 16, pairs: int = 300, chunk: int = 20, seed: int = 0
) -> dict[str, Any]:
    """The benchmark (module docstring); returns the figures as a JSON-ready dict."""
    from stereodist.live.clearance import ClearanceConfig, ClearanceStep
    from stereodist.live.pipeline import MeasurementPipeline
    from stereodist.sim.clearance import rest_mouth_mm
    from stereodist.sources.base import FramePair
    from stereodist.surface.teach import teach_face

    chunk = min(chunk, pairs)
    if frames < 2 or chunk < 2:
        raise InputError("need frames >= 2 and pairs >= 2")
    cv2.setNumThreads(1)
    grey, still, rig = _frames(frames, seed)
    face = teach_face(rig, still, rest_mouth_mm()).face
    m = rest_mouth_mm()
    spec = f"cup-rim,fixed:{m[0]:.4f},{m[1]:.4f},{m[2]:.4f}"
    step = ClearanceStep(face, ClearanceConfig(wall_mm=90.0))
    pipes = {
        "without": MeasurementPipeline(rig, spec),
        "with": MeasurementPipeline(rig, spec, clearance=step),
    }
    order = list(range(frames)) + list(range(frames - 2, 0, -1))
    counters = {k: _Counts() for k in pipes}
    rois: list[tuple[int, int, int]] = []
    # warm-up: one pass each (first full search, tables, kernels)
    for name, pipe in pipes.items():
        for i in order[:4]:
            pipe.process(FramePair(index=counters[name].k, left=grey[i][0], right=grey[i][1],
                                   t_left_s=counters[name].k / 15.0, t_right_s=counters[name].k / 15.0))  # fmt: skip
            counters[name].k += 1
    step.timing_ms = {"clearance": 0.0, "intrusion": 0.0}
    step.pairs = 0
    while min(c.n for c in counters.values()) < pairs:
        for name, pipe in pipes.items():
            c = counters[name]
            c0, w0 = time.process_time(), time.perf_counter()
            for _ in range(chunk):
                i = order[c.k % len(order)]
                t = c.k / 15.0
                msg = pipe.process(
                    FramePair(index=c.k, left=grey[i][0], right=grey[i][1], t_left_s=t, t_right_s=t)
                )
                c.k += 1
                c.valid += msg["state"] != "INVALID"
                if name == "with" and msg.get("clearance") and msg["clearance"].get("roi"):
                    x0, y0, x1, y1 = msg["clearance"]["roi"]
                    rois.append((x1 - x0, y1 - y0, msg["clearance"]["scale"]))
            c.cpu += time.process_time() - c0
            c.wall += time.perf_counter() - w0
            c.n += chunk
    per = {k: 1000.0 * c.cpu / c.n for k, c in counters.items()}
    wall = {k: 1000.0 * c.wall / c.n for k, c in counters.items()}
    split = {k: v / max(step.pairs, 1) for k, v in step.timing_ms.items()}
    r = np.array(rois) if rois else np.zeros((1, 3))
    return {
        "frames": frames,
        "pairs": pairs,
        "cpu_ms_without": round(per["without"], 3),
        "cpu_ms_with": round(per["with"], 3),
        "cpu_ms_step": round(per["with"] - per["without"], 3),
        "ratio": round(per["with"] / per["without"], 3),
        "pairs_per_s_with_cpu": round(1000.0 / per["with"], 1),
        "pairs_per_s_without_cpu": round(1000.0 / per["without"], 1),
        "wall_ms_without": round(wall["without"], 3),
        "wall_ms_with": round(wall["with"], 3),
        "step_split_cpu_ms": {k: round(v, 3) for k, v in split.items()},
        "roi_px_median": [int(np.median(r[:, 0])), int(np.median(r[:, 1]))],
        "roi_scale_median": int(np.median(r[:, 2])),
        "not_invalid": {k: round(c.valid / c.n, 3) for k, c in counters.items()},
    }


def run_approach(
    face: Any, jobs: list, *, wall_mm: float = 90.0, workers: int = 2, progress: bool = False
) -> tuple[list, Any]:
    """Render ``jobs`` (``sim.clearance``) and measure them with the drinking pipeline
    and a :class:`~stereodist.live.clearance.ClearanceStep` on ``face``: ``([(message,
    truth)], step)`` (the accuracy tests and :func:`approach_table` use it)."""
    from stereodist.live.clearance import ClearanceConfig, ClearanceStep
    from stereodist.live.pipeline import MeasurementPipeline
    from stereodist.sim.clearance import render_clearance, rest_mouth_mm
    from stereodist.sources.base import FramePair

    m = rest_mouth_mm()
    step = ClearanceStep(face, ClearanceConfig(wall_mm=wall_mm))
    pipe = MeasurementPipeline(
        jobs[0].rig, f"cup-rim,fixed:{m[0]:.4f},{m[1]:.4f},{m[2]:.4f}", clearance=step
    )
    out = []
    for i, (left, right, truth) in enumerate(
        render_clearance(jobs, workers=workers, progress=progress)
    ):
        t = truth["index"] / jobs[0].fps
        msg = pipe.process(FramePair(index=i, left=left, right=right, t_left_s=t, t_right_s=t))
        out.append((msg, truth))
    return out, step


def approach_table(runs: dict[str, list]) -> str:
    """A Markdown table of :func:`run_approach` results by approach name: pairs, VALID,
    the largest VALID error and error/σ, parts named right among VALID pairs, DEGRADED
    with a 'clearance:' reason, intrusions reported, and the true clearance's range."""
    lines = [
        "| approach | pairs | VALID | max abs error, VALID (mm) | max error/σ | part right, VALID | DEGRADED 'clearance:' | intrusions | true clearance (mm) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, rows in runs.items():
        valid = [(m, t) for m, t in rows if m["state"] == "VALID" and m["clearance_mm"] is not None]
        errs = [abs(m["clearance_mm"] - t["clearance"]["distance_mm"]) for m, t in valid]
        ratio = [
            e / max(m["clearance_sigma_mm"], 1e-9) for e, (m, _) in zip(errs, valid, strict=True)
        ]
        right = [m["clearance_part"] == t["clearance"]["part"] for m, t in valid]
        deg = sum(any(r.startswith("clearance:") for r in m["reasons"]) for m, _ in rows)
        intr = sum(m["intrusion_mm"] is not None for m, _ in rows)
        d = [t["clearance"]["distance_mm"] for _, t in rows]
        lines.append(
            f"| {name} | {len(rows)} | {len(valid)} | {max(errs) if errs else float('nan'):.3f} | "
            f"{max(ratio) if ratio else float('nan'):.2f} | "
            f"{sum(right)}/{len(right)} | {deg} | {intr} | {max(d):.1f} -> {min(d):.1f} |"
        )
    return "\n".join(lines)


def format_report(r: dict[str, Any]) -> str:
    """A Markdown table of :func:`bench_clearance`'s figures."""
    s = r["step_split_cpu_ms"]
    lines = [
        f"clearance step: {r['pairs']} pairs per path, {r['frames']} rendered pairs of the "
        "clean approach (cup 30-80 mm from the face), one core, decoded grey frames",
        "",
        "| | CPU ms/pair | pairs/s (CPU) | wall ms/pair |",
        "|---|---|---|---|",
        f"| drinking pipeline (cup-rim + fixed mouth) | {r['cpu_ms_without']:.3f} | "
        f"{r['pairs_per_s_without_cpu']:.0f} | {r['wall_ms_without']:.3f} |",
        f"| the same with --face (clearance + corridor depth) | {r['cpu_ms_with']:.3f} | "
        f"{r['pairs_per_s_with_cpu']:.0f} | {r['wall_ms_with']:.3f} |",
        f"| difference: the step | {r['cpu_ms_step']:.3f} | | |",
        "",
        f"ratio with / without: {r['ratio']:.2f}; the step's own CPU split: clearance "
        f"{s['clearance']:.3f} ms, corridor (ROI remap + dense depth + intrusion) "
        f"{s['intrusion']:.3f} ms; corridor ROI median {r['roi_px_median'][0]}x"
        f"{r['roi_px_median'][1]} px at scale 1/{r['roi_scale_median']}",
        f"issue 22: step <= 3 ms: {'met' if r['cpu_ms_step'] <= 3.0 else 'NOT met'} "
        f"({r['cpu_ms_step']:.2f} ms); pipeline with the step >= 200 pairs/s: "
        f"{'met' if r['pairs_per_s_with_cpu'] >= 200 else 'NOT met'} "
        f"({r['pairs_per_s_with_cpu']:.0f} pairs/s)",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--pairs", type=int, default=300)
    p.add_argument("--frames", type=int, default=16)
    p.add_argument("--json", action="store_true")
    p.add_argument(
        "--accuracy",
        action="store_true",
        help="instead: the rendered approaches' accuracy table (lips, nose, chin at 5 fps; "
        "the hand pass at 15 fps)",
    )
    args = p.parse_args(argv)
    if args.accuracy:
        print(accuracy_report())
        return 0
    r = bench_clearance(frames=args.frames, pairs=args.pairs)
    import json

    print(json.dumps(r) if args.json else format_report(r))
    return 0


def accuracy_report(seed: int = 0) -> str:
    """The approaches of tests/live/test_clearance.py, at full length, as a table, and
    the hand pass: the pair it enters the corridor and the pair it is reported."""
    from stereodist.sim.clearance import (
        HandPass,
        JawOpening,
        clearance_jobs,
        render_clearance,
        rest_mouth_mm,
        still_face_jobs,
    )
    from stereodist.sim.rigs import seed_rig
    from stereodist.surface.teach import teach_face

    rig = seed_rig()
    still = [
        (a, b) for a, b, _ in render_clearance(still_face_jobs(15, rig=rig, seed=3), workers=2)
    ]
    face = teach_face(rig, still, rest_mouth_mm()).face
    runs = {
        name: run_approach(face, clearance_jobs(21, approach=name, rig=rig, fps=5.0, seed=seed))[0]
        for name in ("lips", "nose", "chin")
    }
    runs["lips + jaw opening"] = run_approach(
        face, clearance_jobs(21, approach="lips", rig=rig, fps=5.0, seed=seed, jaw=JawOpening())
    )[0]
    hp = HandPass(start=12, slide_pairs=6, stop=30)
    hand = run_approach(
        face, clearance_jobs(61, approach="lips", rig=rig, fps=15.0, hand=hp, seed=seed)[6:40]
    )[0]
    entered = next(
        (t["index"] for m, t in hand if t["hand"] and t["hand"]["corridor_area_mm2"] >= 25.0), None
    )
    first = next((t["index"] for m, t in hand if m["intrusion_mm"] is not None), None)
    errs = [
        abs(m["intrusion_mm"] - max(t["hand"]["rim_mm"], 6.0))
        for m, t in hand
        if m["intrusion_mm"] is not None and t["hand"] and t["hand"]["rim_mm"] is not None
    ]
    false = sum(m["intrusion_mm"] is not None and not t["hand"] for m, t in hand)
    return (
        approach_table(runs)
        + f"\n\nhand pass (15 fps, pairs 6-39, the hand in from pair 12, out at 30): enters the "
        f"corridor (>= 25 mm² seen) on pair {entered}, reported on pair {first}; intrusion_mm vs "
        f"the truth: max |error| {max(errs) if errs else float('nan'):.2f} mm; reported without "
        f"a hand: {false}"
    )


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
