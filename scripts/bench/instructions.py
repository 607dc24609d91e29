#!/usr/bin/env python
"""Instruction budget of the live path per stage, under valgrind's callgrind.

Wall-clock times on shared machines drift by ±30 %; x86 instruction counts do not.
This benchmark (not a CI test) prints instructions per pair for each stage of the
live path, reading a fixed MJPG video pair written by the simulator, for each target
kind, and the same figures for the naive path (remap both full images, detect on them).

SYNOPSIS
    python scripts/bench/instructions.py                    # circles and markers
    python scripts/bench/instructions.py --kinds markers --pairs 40 --base 10 --json

Method (docs/live.md, "Instruction budget"):

- Videos: ``circles`` is the animated scene of ``stereodist.sim.animated.write_videos``
  (two red discs, cup marker 7, mouth; no faults) with ``--targets red-circles``;
  ``markers`` is the benchmark scene of ``stereodist bench`` (markers 3 and 7 moving,
  ``stereodist.bench.live.render_frames``) written as the same kind of MJPG video pair
  (quality 95), with ``--targets marker:3,marker:7``; ``drinking`` is
  ``stereodist.sim.drinking.write_drinking`` with ``--targets cup-rim,fixed:X,Y,Z`` (the
  mouth's rest point from its truth; no naive recipe). 640x480, the seed-like rig.
- Each figure is a separate process under ``valgrind --tool=callgrind`` with
  ``cv2.setNumThreads(1)``. The sparse path is ``stereodist.live.runner.run_live`` on a
  ``VideoPairSource`` (capture thread decoding, measurement thread, a JSON-lines
  publisher on ``/dev/null``), every pair measured; the naive path reads the same
  source and runs ``stereodist.bench.live.NaivePath``'s recipe. Per pair = the
  difference of an N-pair and an M-pair run divided by N - M (start-up, imports, the
  first full-image search cancel). A short run under ``valgrind --tool=none`` first
  fills numba's cache of the compiled kernels (per CPU: valgrind's emulated CPU is
  not the host's), so no counted run includes the compiler.
- Stages: Python functions are invisible to callgrind, so in the instrumented runs
  each stage function is called through a C trampoline (``sd__OUTER__STAGE(cb)``,
  compiled here with gcc, called with ctypes): callgrind's inclusive cost of the
  trampolines, minus the trampolines nested inside them, is each stage's exclusive
  cost. The trampolines cost instructions themselves (~2.7 k per call, included in
  the stages). ``total`` is that of the stage runs; ``runner`` that of plain
  (uninstrumented) ``run_live`` runs, printed apart;
  ``other`` is the total minus the stages (loop, Python glue). The plain runs
  set the watchdog's timeout out of reach (valgrind runs ~50x slower than the CPU:
  every pair would be ``stale`` and restart the full-image searches), and their
  source ends after the run's N (M) pairs, so the capture thread decodes exactly those:
  reading ahead it decoded 1 or 2 pairs more, as the threads' timing fell, which moved
  the per-pair figure by a few per cent from run to run. Every counted run has
  ``PYTHONHASHSEED=0`` (string hashing decides dict and set layouts), and its counted
  pairs start after a ``gc.collect()``: Python's cyclic garbage collector runs when
  its generations' allocation counts reach their thresholds, so without it whether a
  generation-1 collection (~1.9 M instructions with the markers' heap, a generation-0
  one ~0.17 M) fell into the N - M counted pairs depended on how much the start-up
  (imports) had allocated: on the markers, 9bbc03d's stage runs had a generation-0
  collection there and 9b25748's a generation-1 one, +89 k per pair (+1.3 %) that no
  pair's code costs. The collections of the counted pairs are printed (``gc``, per
  generation). The
  instrumented runs read and measure on one thread (``source.read()`` then
  ``MeasurementPipeline.process``, what ``run_live`` does on two): callgrind's inclusive
  cost of a call would otherwise include the capture thread's decoding that ran
  while the measurement thread waited in OpenCV.
- Markers: a tracked view's corners are refined by ``cv2.cornerSubPix`` (wrapped as
  ``refine``). OpenCV's ``detectMarkers`` does the sub-pixel corner refinement inside
  one call (the wheel has no symbols), so for the window and whole-image detections
  ``refine`` is measured apart in the same process: the ROI detector with
  ``CORNER_REFINE_SUBPIX`` minus with ``CORNER_REFINE_NONE`` on the ROIs of the
  video's first pair, times the detections per pair, moved from ``search``.

Needs valgrind (Debian: ``apt-get install valgrind``) and gcc. Each run takes
20-120 s under valgrind.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

STAGES = (
    "decode",
    "search",
    "refine",
    "remap",
    "rectify",
    "triangulate",
    "filter",
    "safety",
    "publish",
)
KINDS = ("circles", "markers", "drinking")
TARGETS = {"circles": "red-circles", "markers": "marker:3,marker:7"}


def targets_of(kind: str, videos: Path) -> str:
    """The ``--targets`` of a kind (drinking: the cup rim and the mouth's rest point)."""
    if kind == "drinking":
        x, y, z = json.loads((videos / "truth.json").read_text())["mouth_rest_mm"]
        return f"cup-rim,fixed:{x:.3f},{y:.3f},{z:.3f}"
    return TARGETS[kind]


def rig_file(videos: Path) -> Path:
    return videos / ("rig.yaml" if (videos / "rig.yaml").is_file() else "rig_truth.yaml")


CALIB_STAGES = ("cal_empty", "cal_refine_on", "cal_refine_off")
_ALL = ("top", *STAGES, *CALIB_STAGES)


# ---------------------------------------------------------------------------- trampolines
def trampoline_source() -> str:
    lines = ["typedef void (*cb_t)(void);"]
    for outer in _ALL:
        for inner in _ALL:
            lines.append(f"void sd__{outer}__{inner}(cb_t cb) {{ cb(); }}")
    return "\n".join(lines) + "\n"


def build_trampolines(work: Path) -> Path:
    src = work / "sd_trampolines.c"
    lib = work / "libsd_trampolines.so"
    src.write_text(trampoline_source())
    subprocess.run(
        [
            "gcc",
            "-O0",
            "-fno-optimize-sibling-calls",
            "-shared",
            "-fPIC",
            "-g",
            "-o",
            str(lib),
            str(src),
        ],
        check=True,
    )
    return lib


_CB = ctypes.CFUNCTYPE(None)


class Stages:
    """Calls stage functions through the trampolines (thread-local stage stack)."""

    def __init__(self, lib_path: str) -> None:
        self.lib = ctypes.CDLL(lib_path)
        self.local = threading.local()
        self.fns = {(o, i): getattr(self.lib, f"sd__{o}__{i}") for o in _ALL for i in _ALL}

    def _stack(self) -> list[str]:
        s = getattr(self.local, "stack", None)
        if s is None:
            s = self.local.stack = ["top"]
        return s

    def call(self, stage: str, fn: Any, *a: Any, **k: Any) -> Any:
        stack = self._stack()
        outer = stack[-1]
        if outer == stage:
            return fn(*a, **k)
        box: dict[str, Any] = {}

        def cb() -> None:
            stack.append(stage)
            try:
                box["r"] = fn(*a, **k)
            except BaseException as exc:  # re-raised below (ctypes would swallow it)
                box["e"] = exc
            finally:
                stack.pop()

        self.fns[(outer, stage)](_CB(cb))
        if "e" in box:
            raise box["e"]
        return box.get("r")

    def wrap(self, owner: Any, name: str, stage: str) -> None:
        fn = getattr(owner, name)
        st = self

        def wrapper(*a: Any, **k: Any) -> Any:
            return st.call(stage, fn, *a, **k)

        wrapper.__name__ = getattr(fn, "__name__", name)
        setattr(owner, name, wrapper)


def instrument(st: Stages) -> None:
    """Route the live path's stage functions through the trampolines."""
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.live import pipeline
    from stereodist.live.filter import DistanceFilter
    from stereodist.live.safety import SafetyMonitor
    from stereodist.outputs.jsonl import JsonLinesPublisher
    from stereodist.sources.capture import CapturePairSource
    from stereodist.targets import circles, red_circles

    st.wrap(CapturePairSource, "_read", "decode")
    from stereodist.targets.base import kinds

    seen = set()
    for info in kinds().values():  # every kind's locate() (cup-rim, fixed, ... too)
        cls = getattr(info.from_spec, "__self__", None)
        if cls is not None and hasattr(cls, "locate") and cls not in seen:
            seen.add(cls)
            st.wrap(cls, "locate", "search")
    st.wrap(red_circles, "find_red_circles", "search")
    st.wrap(red_circles, "match_circles", "search")
    st.wrap(red_circles, "track_red_circle", "refine")
    st.wrap(red_circles, "true_centre_pixels", "refine")
    st.wrap(circles, "refine_circle", "refine")
    import cv2

    # the markers' tracking refines the corners itself (MarkerDetector.track); the
    # window/full detections refine inside detectMarkers (calibrated apart)
    st.wrap(cv2, "cornerSubPix", "refine")
    for n in ("rectify_left", "rectify_right"):
        st.wrap(SparseStereo, n, "rectify")
    st.wrap(pipeline.MeasurementPipeline, "_rectify", "rectify")
    for n in ("triangulate", "covariance"):
        st.wrap(SparseStereo, n, "triangulate")
    for n in ("primitive_of", "_calibration_rel_sigma"):
        st.wrap(pipeline.MeasurementPipeline, n, "triangulate")
    st.wrap(pipeline, "primitive_distance", "triangulate")
    st.wrap(DistanceFilter, "update", "filter")
    st.wrap(DistanceFilter, "reset", "filter")
    st.wrap(pipeline, "closing", "filter")
    st.wrap(pipeline, "check_frame", "safety")
    st.wrap(pipeline, "check_reading", "safety")
    st.wrap(SafetyMonitor, "judge", "safety")
    for n in ("_target_facts", "_frozen", "_check_size"):
        st.wrap(pipeline.MeasurementPipeline, n, "safety")
    st.wrap(JsonLinesPublisher, "publish", "publish")
    st.wrap(pipeline, "measurement", "publish")
    st.wrap(pipeline, "target_entry", "publish")


# ---------------------------------------------------------------------------------- child
def gc_reset() -> dict[str, int]:
    """``gc.collect()`` now, then count the collections per generation from here on
    (module docstring: the counted pairs start from empty generations)."""
    import gc

    counts = {"0": 0, "1": 0, "2": 0}

    def count(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            counts[str(info["generation"])] += 1

    gc.collect()
    gc.callbacks.append(count)
    return counts


def child(args: argparse.Namespace) -> None:
    import cv2

    cv2.setNumThreads(1)
    if args.switch_interval:
        sys.setswitchinterval(args.switch_interval)
    from stereodist.outputs.jsonl import JsonLinesPublisher
    from stereodist.rigio.opencv import read_rig
    from stereodist.sources.video import VideoPairSource

    st = Stages(args.lib) if args.instrumented else None
    if st is not None:
        instrument(st)
        for _ in range(args.calib_calls):
            st.call("cal_empty", lambda: None)
    root = Path(args.videos)
    rig = read_rig(rig_file(root))
    targets = targets_of(args.kind, root)
    src = VideoPairSource(root / "left.avi", root / "right.avi")
    if args.path == "sparse" and st is not None:
        # stages: one thread (source.read then process, as run_live does on its two
        # threads), so that no other thread's instructions run inside a trampoline
        from stereodist.live.pipeline import MeasurementPipeline
        from stereodist.live.runner import auto_decode

        pipe = MeasurementPipeline(rig, targets)
        if hasattr(src, "set_decode"):  # what run_live(decode="auto") does with JSON lines
            src.set_decode(auto_decode(pipe))
        states: dict[str, int] = {}
        with open(os.devnull, "w") as sink, src:
            pub = JsonLinesPublisher(sink)
            collections = gc_reset()
            for _ in range(args.n):
                msg = pipe.process(src.read())
                pub.publish(msg)
                states[msg["state"]] = states.get(msg["state"], 0) + 1
            decoder = src.properties.get("decoder", "")
        # detectMarkers calls (window or whole image) of the marker targets: the
        # calibrated sub-pixel refinement inside them moves from search to refine
        detections = sum(
            t.stats["roi_hits"] - t.stats.get("tracked", 0) + t.stats["full_searches"]
            for t in pipe.targets
            if getattr(t, "kind", "") == "marker"
        )
        print(
            json.dumps(
                {
                    "pairs": args.n,
                    "states": states,
                    "marker_detections": detections,
                    "decoder": decoder,
                    "gc": dict(collections),
                }
            ),
            file=sys.stderr,
        )
        if args.kind == "markers":
            _calibrate_marker_refine(st, rig, root, args.calib_calls)
    elif args.path == "sparse":
        from stereodist.errors import EndOfStreamError
        from stereodist.live.runner import run_live
        from stereodist.live.safety import SafetyConfig

        class Exactly(VideoPairSource):
            """The video's first n pairs, then its end: the capture thread decodes n
            pairs whatever the threads' timing (reading ahead, it decoded n + 1 or n + 2
            before the run stopped: one pair's decode more or less in a run)."""

            def _read(self, index: int) -> Any:
                if index >= args.n:
                    raise EndOfStreamError("the run's pairs are read")
                return super()._read(index)

        src.close()
        src = Exactly(root / "left.avi", root / "right.avi")

        # the watchdog is a wall-clock rule: under valgrind (~50x slower than the CPU)
        # every pair would be "stale" and restart the targets' full-image search
        safety = SafetyConfig(stale_after_ms=1e9)

        with open(os.devnull, "w") as sink:
            pub = JsonLinesPublisher(sink)
            collections = gc_reset()
            s = run_live(
                src,
                rig,
                targets,
                publishers=[pub],
                max_pairs=args.n,
                drop_stale=False,
                safety=safety,
            )
        src.close()
        info = {
            "pairs": s.pairs,
            "states": dict(s.states),
            "decoder": s.source.get("decoder"),
            "gc": dict(collections),
        }
        print(json.dumps(info), file=sys.stderr)
    else:
        _naive(src, rig, args.kind, args.n, st)


def _naive(src: Any, rig: Any, kind: str, n: int, st: Stages | None) -> None:
    import cv2

    from stereodist.bench.live import NaivePath
    from stereodist.geometry.triangulation import points_from_disparity

    nv = NaivePath(rig, [], kind)

    def call(stage: str, fn: Any, *a: Any) -> Any:
        return fn(*a) if st is None else st.call(stage, fn, *a)

    found = 0
    with src:
        for _ in range(n):
            pair = src.read()

            def remap(p: Any = pair) -> tuple[Any, Any]:
                return (
                    cv2.remap(p.left, *nv.maps[0], cv2.INTER_LINEAR),
                    cv2.remap(p.right, *nv.maps[1], cv2.INTER_LINEAR),
                )

            rl, rr = call("remap", remap)
            got = call("search", nv._centres, rl, rr)
            if got is not None:
                pl, pr = got
                call("triangulate", points_from_disparity, nv.rect.Q, pl, pl[:, 0] - pr[:, 0])
                found += 1
    print(json.dumps({"pairs": n, "found": found}), file=sys.stderr)


def _calibrate_marker_refine(st: Stages, rig: Any, root: Path, calls: int) -> None:
    """``cal_refine_on`` / ``cal_refine_off``: the ROI detector with and without the
    sub-pixel corner refinement, on both views' marker ROIs of the video's first pair."""
    import cv2
    import numpy as np

    from stereodist.sources.video import VideoPairSource
    from stereodist.targets.markers import MarkerDetector, roi_around

    with VideoPairSource(root / "left.avi", root / "right.avi") as src:
        pair = src.read()
    det = MarkerDetector()
    crops = []
    for img in (pair.left, pair.right):
        for mid in (3, 7):
            c = det.detect(img, mid)
            if c is None:
                continue
            x, y, w, h = roi_around(c, rig.image_size, margin=0.75, min_pad=8)
            crops.append(cv2.cvtColor(img[y : y + h, x : x + w], cv2.COLOR_BGR2GRAY))
    on = det._roi_detector
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    p = on.getDetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    off = cv2.aruco.ArucoDetector(d, p)
    for _ in range(calls):
        for g in crops:
            st.call("cal_refine_on", on.detectMarkers, g)
            st.call("cal_refine_off", off.detectMarkers, g)
    print(
        json.dumps({"refine_crops": len(crops), "shape": [list(np.shape(g)) for g in crops]}),
        file=sys.stderr,
    )


# --------------------------------------------------------------------------------- parent
def _frame_count(video: Path) -> int:
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()


def write_videos(kind: str, n: int, out: Path) -> Path:
    """The kind's MJPG video pair (module docstring), rendered once into ``out/kind``."""
    root = out / kind
    if (
        (root / "left.avi").is_file()
        and (root / "truth.json" if kind == "drinking" else root / "rig.yaml").is_file()
        and _frame_count(root / "left.avi") >= n
    ):
        return root  # rendered before, long enough
    if kind == "drinking":
        from stereodist.sim.drinking import write_drinking

        write_drinking(root, n, workers=2)
        return root
    if kind == "circles":
        from stereodist.sim.animated import write_videos as wv

        wv(root, n, workers=1)
        return root
    import cv2

    from stereodist.bench.live import render_frames
    from stereodist.rigio.opencv import write_rig

    root.mkdir(parents=True, exist_ok=True)
    rig, frames = render_frames("markers", n=n)
    w, h = rig.image_size
    for k, name in enumerate(("left.avi", "right.avi")):
        vw = cv2.VideoWriter(str(root / name), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (w, h))
        vw.set(cv2.VIDEOWRITER_PROP_QUALITY, 95.0)
        for f in frames:
            vw.write(f[k])
        vw.release()
    write_rig(rig, root / "rig.yaml")
    return root


def trampoline_lines() -> dict[int, tuple[str, str]]:
    """Source line of each trampoline in :func:`trampoline_source` -> (outer, inner)."""
    return {2 + k: (o, i) for k, (o, i) in enumerate((o, i) for o in _ALL for i in _ALL)}


def parse_trampolines(out_file: Path) -> dict[tuple[str, str], int]:
    """Inclusive cost of each trampoline, read from a callgrind output file.

    valgrind 3.19 does not name the functions of the ctypes-loaded library here (it
    reports addresses), but it keeps their debug line info: each trampoline is one
    line of ``sd_trampolines.c``. A function's inclusive cost is its self cost plus
    the inclusive costs of its calls (the cost lines after ``calls=``).
    """
    names: dict[str, str] = {}  # compressed file id -> name
    lines = trampoline_lines()
    cost_at: dict[int, int] = {}
    fl_file = cur_file = ""
    last = 0
    for raw in out_file.read_text().splitlines():
        if not raw:
            continue
        c = raw[0]
        if c.isdigit() or c in "+-*":
            parts = raw.split()
            tok = parts[0]
            pos = last if tok == "*" else last + int(tok) if tok[0] in "+-" else int(tok)
            last = pos
            if cur_file.endswith("sd_trampolines.c") and len(parts) > 1:
                # self cost on the line, or the inclusive cost of a call made there
                cost_at[pos] = cost_at.get(pos, 0) + int(parts[1])
            continue
        key, _, val = raw.partition("=")
        if key in ("fl", "fi", "fe"):
            m = re.match(r"\((\d+)\)\s*(.*)", val)
            if m:
                if m.group(2):
                    names[m.group(1)] = m.group(2)
                name = names.get(m.group(1), "")
            else:
                name = val
            cur_file = name
            if key == "fl":
                fl_file = name
        elif key == "fn":
            cur_file = fl_file
    out: dict[tuple[str, str], int] = {}
    for line, cost in cost_at.items():
        if line in lines:
            out[lines[line]] = out.get(lines[line], 0) + cost
    return out


def run_one(
    kind: str,
    path: str,
    n: int,
    instrumented: bool,
    *,
    videos: Path,
    lib: Path,
    work: Path,
    calib_calls: int,
    switch_interval: float | None = None,
) -> dict[str, Any]:
    """One callgrind run; its total instructions and inclusive trampoline costs."""
    tag = f"{kind}-{path}-{n}-{'i' if instrumented else 'p'}"
    out = work / f"callgrind.{tag}.out"
    cmd = [
        "valgrind",
        "--tool=callgrind",
        f"--callgrind-out-file={out}",
        sys.executable,
        os.path.abspath(__file__),
        "--child",
        "--kind",
        kind,
        "--path",
        path,
        "--n",
        str(n),
        "--videos",
        str(videos),
        "--lib",
        str(lib),
        "--calib-calls",
        str(calib_calls),
    ]
    if switch_interval:
        cmd += ["--switch-interval", str(switch_interval)]
    if instrumented:
        cmd.append("--instrumented")
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONHASHSEED="0")
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"{tag}: exit {r.returncode}\n{r.stderr[-3000:]}")
    info = [json.loads(x) for x in r.stderr.splitlines() if x.startswith("{")]
    total = None
    for line in out.read_text().splitlines():
        if line.startswith("totals:") or line.startswith("summary:"):
            total = int(line.split()[1])
    incl: dict[tuple[str, str], int] = {}
    if instrumented:
        incl = parse_trampolines(out)
    return {"total": total, "incl": incl, "info": info}


def warm_cache(kind: str, path: str, *, videos: Path, lib: Path) -> None:
    """One short run of the child under ``valgrind --tool=none`` (no counting, ~5x
    faster than callgrind): fills numba's cache of the compiled kernels
    (``stereodist.jit``) before the counted runs. Under valgrind, not natively:
    numba's cache is per CPU and valgrind's emulated CPU is not the host's."""
    for instrumented in (True, False):
        cmd = ["valgrind", "--tool=none", sys.executable, os.path.abspath(__file__)]
        cmd += ["--child", "--kind", kind, "--path", path, "--n", "3"]
        cmd += ["--videos", str(videos), "--lib", str(lib), "--calib-calls", "1"]
        cmd += ["--instrumented"] if instrumented else []
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        r = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if r.returncode != 0:
            raise RuntimeError(f"warm-up {kind} {path}: exit {r.returncode}\n{r.stderr[-3000:]}")


def exclusive(incl: dict[tuple[str, str], int]) -> dict[str, float]:
    """Exclusive cost of each stage: its trampolines' inclusive cost, minus its direct
    children's (see the module docstring)."""
    out: dict[str, float] = {}
    for s in (*STAGES, *CALIB_STAGES):
        into = sum(v for (o, i), v in incl.items() if i == s)
        children = sum(v for (o, i), v in incl.items() if o == s)
        out[s] = float(into - children)
    return out


def _gc_between(run_n: dict[str, Any], run_m: dict[str, Any]) -> dict[str, int]:
    """Garbage collections per generation of an N-pair run minus an M-pair run's."""

    def of(run: dict[str, Any]) -> dict[str, int]:
        return next((i["gc"] for i in run["info"] if "gc" in i), {})

    n, m = of(run_n), of(run_m)
    return {g: n.get(g, 0) - m.get(g, 0) for g in ("0", "1", "2")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kinds", default="circles,markers")
    ap.add_argument("--pairs", type=int, default=40, help="N (default 40)")
    ap.add_argument("--base", type=int, default=10, help="M (default 10)")
    ap.add_argument("--work", help="work folder (videos, callgrind files); default a temp dir")
    ap.add_argument("--no-naive", action="store_true")
    ap.add_argument("--no-sparse", action="store_true", help="the naive path only")
    ap.add_argument("--no-plain", action="store_true", help="totals from the instrumented runs")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--calib-calls", type=int, default=50)
    # child
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--kind", help=argparse.SUPPRESS)
    ap.add_argument("--path", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--videos", help=argparse.SUPPRESS)
    ap.add_argument("--lib", help=argparse.SUPPRESS)
    ap.add_argument("--instrumented", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument(
        "--switch-interval",
        type=float,
        help="sys.setswitchinterval in the runs (s): valgrind runs ~50x slower than the "
        "CPU, so Python's 5 ms GIL switch interval switches ~50x more often per pair",
    )
    args = ap.parse_args(argv)
    if args.child:
        child(args)
        return 0
    if shutil.which("valgrind") is None or shutil.which("gcc") is None:
        print(
            "instructions.py: needs valgrind and gcc (apt-get install valgrind gcc)",
            file=sys.stderr,
        )
        return 2
    if not args.pairs > args.base >= 1:
        print("instructions.py: need --pairs > --base >= 1", file=sys.stderr)
        return 2
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="sd-instr-"))
    work.mkdir(parents=True, exist_ok=True)
    lib = build_trampolines(work)
    kinds = [k for k in args.kinds.split(",") if k]
    N, M = args.pairs, args.base
    report: list[dict[str, Any]] = []
    for kind in kinds:
        # the videos hold N + 4 pairs (the capture thread reads ahead)
        videos = write_videos(kind, N + 4, work)
        paths = [p for p, off in (("sparse", args.no_sparse), ("naive", args.no_naive)) if not off]
        if kind == "drinking":
            paths = [p for p in paths if p != "naive"]  # no naive recipe for the cup rim
        for path in paths:
            kw = dict(
                videos=videos,
                lib=lib,
                work=work,
                calib_calls=args.calib_calls,
                switch_interval=args.switch_interval,
            )
            # compiled kernels (stereodist.jit, numba) are compiled on a CPU's first run
            # and loaded from numba's cache afterwards: a run under valgrind first fills
            # the cache, else the first callgrind run alone would count the compiler
            warm_cache(kind, path, videos=videos, lib=lib)
            print(f"instructions.py: {kind} {path}: callgrind runs", file=sys.stderr)
            iN = run_one(kind, path, N, True, **kw)
            iM = run_one(kind, path, M, True, **kw)
            if args.no_plain or path == "naive":
                # naive: its stages are a few large calls, the trampolines' cost is noise
                pN, pM = iN, iM
            else:
                pN = run_one(kind, path, N, False, **kw)
                pM = run_one(kind, path, M, False, **kw)
            eN, eM = exclusive(iN["incl"]), exclusive(iM["incl"])
            # the trampolines' own cost: instrumented minus plain total (reported)
            total = (pN["total"] - pM["total"]) / (N - M)
            total_instr = (iN["total"] - iM["total"]) / (N - M)
            per = {s: (eN[s] - eM[s]) / (N - M) for s in STAGES}
            row: dict[str, Any] = {
                "kind": kind,
                "path": path,
                "targets": targets_of(kind, videos),
                "pairs": [N, M],
                "total": total,
                "total_instrumented": total_instr,
                "empty_trampoline": eN["cal_empty"] / args.calib_calls,
                "stages": per,
                "info": iN["info"],
                # collections in the N - M counted pairs, per generation (stage runs;
                # the plain runs' with "runner")
                "gc": _gc_between(iN, iM),
                "gc_runner": _gc_between(pN, pM),
            }
            if kind == "markers" and path == "sparse":
                # both runs did the same calibration: one run's figure
                on, off = eN["cal_refine_on"], eN["cal_refine_off"]
                crops = iN["info"][-1].get("refine_crops", 0) if iN["info"] else 0
                per_crop = (on - off) / max(args.calib_calls * max(crops, 1), 1)
                # detectMarkers calls per pair (tracked views call cornerSubPix, counted
                # in refine directly)
                dN = iN["info"][0].get("marker_detections", 4 * N)
                dM = iM["info"][0].get("marker_detections", 4 * M)
                row["marker_detections_per_pair"] = (dN - dM) / (N - M)
                refine = per_crop * row["marker_detections_per_pair"]
                row["refine_per_roi"] = per_crop
                moved = min(refine, per["search"])
                per["refine"] += moved
                per["search"] -= moved
            per["other"] = total_instr - sum(per[s] for s in STAGES)
            report.append(row)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report))
    return 0


def format_report(report: list[dict[str, Any]]) -> str:
    lines = []
    for row in report:
        lines.append(
            f"{row['kind']} {row['path']} ({row['targets']}), "
            f"difference of {row['pairs'][0]} and {row['pairs'][1]} pairs, M instructions per pair"
        )
        decoders = sorted({i.get("decoder") for i in row.get("info", []) if i.get("decoder")})
        if decoders:
            lines.append(f"  decoder: {', '.join(decoders)}")
        for s in (*STAGES, "other"):
            v = row["stages"].get(s, 0.0)
            if abs(v) < 1 and s in ("remap",) and row["path"] == "sparse":
                continue
            lines.append(f"  {s:<12}{v / 1e6:>9.2f}")
        lines.append(
            f"  {'total':<12}{row['total_instrumented'] / 1e6:>9.2f}   (the stage runs, one thread)"
        )
        if row["total"] != row["total_instrumented"]:
            lines.append(
                f"  {'runner':<12}{row['total'] / 1e6:>9.2f}   (run_live, two threads, plain)"
            )
        for key, what in (("gc", "stage runs"), ("gc_runner", "runner")):
            if key in row and (key == "gc" or row["total"] != row["total_instrumented"]):
                g = row[key]
                lines.append(
                    f"  gc collections in the {row['pairs'][0] - row['pairs'][1]} counted "
                    f"pairs ({what}): generation 0: {g['0']}, 1: {g['1']}, 2: {g['2']}"
                )
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
