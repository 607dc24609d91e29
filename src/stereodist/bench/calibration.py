"""Benchmark: how fast calibration is, on the seed's scale (240 pairs), with both cores.

Measures, on simulated pairs of the seed's rig and board (10x7 squares of 10 mm):

1. corner detection throughput (pairs/s) of board frames, 1 worker vs 2 workers;
2. the same for boardless noisy frames (what a capture has between board poses);
3. the fail-fast effect per boardless frame: ``findChessboardCorners`` plain vs with
   ``CALIB_CB_FAST_CHECK``, the sector detector ``findChessboardCornersSB``, and
   stereodist's ``detect_board`` (FAST_CHECK first, SB as the fallback);
4. end to end: ``calibrate_files`` on 240 pairs with 2 workers (detection, mono and
   stereo solves, covariance), with the recovered baseline against the truth.

Rendered pairs are cached in a temporary directory (``$TMPDIR/stereodist-bench``), so
a second run measures calibration only. Figures are printed with their ratios; the
dict of :func:`run` holds the same numbers.

SYNOPSIS
    python -m stereodist.bench.calibration            # 240 pairs
    python -m stereodist.bench.calibration --pairs 60 --detect 12 --boardless 6
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

PLAIN_FLAGS = "ADAPTIVE_THRESH|NORMALIZE_IMAGE"


def _cache_root(cache_dir: str | Path | None) -> Path:
    return Path(cache_dir) if cache_dir else Path(tempfile.gettempdir()) / "stereodist-bench"


def calibration_pairs(
    n: int, *, seed: int = 0, cache_dir: str | Path | None = None, progress: bool = False
) -> tuple[list[Path], list[Path], float]:
    """(left paths, right paths, render seconds; 0 when cached) of ``n`` rendered pairs."""
    from stereodist.boards import Chessboard
    from stereodist.sim import render_calibration_set, seed_rig

    d = _cache_root(cache_dir) / f"calib_n{n}_seed{seed}"
    lefts, rights = sorted(d.glob("left_*.png")), sorted(d.glob("right_*.png"))
    if len(lefts) == n and len(rights) == n and (d / "rig_truth.yaml").is_file():
        return lefts, rights, 0.0
    t0 = time.perf_counter()
    board = Chessboard(inner=(9, 6), square_mm=10.0)
    cs = render_calibration_set(seed_rig(), board, n=n, seed=seed, workers=2, progress=progress)
    lefts, rights = cs.write(d)
    return list(lefts), list(rights), time.perf_counter() - t0


def boardless_pairs(
    n: int, *, seed: int = 0, cache_dir: str | Path | None = None
) -> tuple[list[Path], list[Path]]:
    """``n`` rendered noisy pairs of an empty scene (no board), cached as PNG files."""
    import cv2

    from stereodist.sim import render_pair, seed_rig

    d = _cache_root(cache_dir) / f"boardless_n{n}_seed{seed}"
    lefts, rights = sorted(d.glob("left_*.png")), sorted(d.glob("right_*.png"))
    if len(lefts) == n and len(rights) == n:
        return lefts, rights
    d.mkdir(parents=True, exist_ok=True)
    rig = seed_rig()
    lefts, rights = [], []
    for i in range(n):
        pair = render_pair(rig, [], seed=seed * 1000 + i)
        for side, img, out in (("left", pair.left, lefts), ("right", pair.right, rights)):
            p = d / f"{side}_{i:03d}.png"
            cv2.imwrite(str(p), img)
            out.append(p)
    return lefts, rights


def _detect_rates(lefts, rights, board, repeat: int = 3) -> dict[int, tuple[float, int]]:
    """{workers: (pairs/s, pairs found)} for 1 and 2 workers, best of ``repeat``.

    The 1- and 2-worker runs alternate, so both see the same load from other work on
    the machine; the best run is the least disturbed one.
    """
    from stereodist.calib.solve import detect_pairs

    best = {1: float("inf"), 2: float("inf")}
    found = {1: 0, 2: 0}
    for _ in range(repeat):
        for w in (1, 2):
            t0 = time.perf_counter()
            dets = detect_pairs([str(p) for p in lefts], [str(p) for p in rights], board, workers=w)
            best[w] = min(best[w], time.perf_counter() - t0)
            found[w] = sum(d.ok for d in dets)
    return {w: (len(lefts) / best[w], found[w]) for w in (1, 2)}


def _pool_start_s(board, repeat: int = 3) -> float:
    """Seconds ``detect_pairs`` spends starting its 2 worker processes (4 empty 8x8 pairs)."""
    import numpy as np

    from stereodist.calib.solve import detect_pairs

    tiny = [np.full((8, 8), 128, np.uint8)] * 4
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        detect_pairs(tiny, tiny, board, workers=2)
        best = min(best, time.perf_counter() - t0)
    return best


def _per_frame_ms(images, fn) -> float:
    times = []
    for img in images:
        t0 = time.perf_counter()
        fn(img)
        times.append(1000.0 * (time.perf_counter() - t0))
    return statistics.median(times)


def run(
    *,
    pairs: int = 240,
    detect: int = 60,
    boardless: int = 40,
    seed: int = 0,
    cache_dir: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the benchmark; return its figures (see the module docstring).

    ARGUMENTS
        pairs: pairs for the end-to-end calibration (the seed used 240).
        detect: board pairs timed for detection throughput (the first of ``pairs``);
            each timing includes starting the worker processes (~1 s), as a real run does.
        boardless: boardless pairs timed.
        seed: simulation seed; cache_dir: where rendered pairs are kept.
        progress: tqdm bars on stderr while rendering and calibrating.
    """
    import cv2

    from stereodist.boards import Chessboard
    from stereodist.calib.detect import detect_board
    from stereodist.calib.solve import calibrate_files
    from stereodist.errors import BoardNotFoundError
    from stereodist.rig import StereoRig

    board = Chessboard(inner=(9, 6), square_mm=10.0)
    lefts, rights, render_s = calibration_pairs(
        pairs, seed=seed, cache_dir=cache_dir, progress=progress
    )
    bl, br = boardless_pairs(boardless, seed=seed, cache_dir=cache_dir)
    out: dict[str, Any] = {
        "pairs": pairs,
        "cpu_count": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "opencv": cv2.__version__,
        "render_s": render_s,
    }
    k = min(detect, pairs)
    out["pool_start_s"] = _pool_start_s(board)
    for label, (ls, rs) in (("board", (lefts[:k], rights[:k])), ("boardless", (bl, br))):
        for w, (rate, found) in _detect_rates(ls, rs, board).items():
            out[f"detect_{label}_pairs_per_s_{w}w"] = rate
            out[f"detect_{label}_found_{w}w"] = found
        out[f"detect_{label}_speedup_2w"] = (
            out[f"detect_{label}_pairs_per_s_2w"] / out[f"detect_{label}_pairs_per_s_1w"]
        )
        # the same without the one-off process start (what a long capture sees)
        n_l = len(ls)
        t2 = n_l / out[f"detect_{label}_pairs_per_s_2w"] - out["pool_start_s"]
        out[f"detect_{label}_pairs_per_s_2w_warm"] = n_l / t2 if t2 > 0 else float("nan")
        out[f"detect_{label}_speedup_2w_warm"] = (
            out[f"detect_{label}_pairs_per_s_2w_warm"] / out[f"detect_{label}_pairs_per_s_1w"]
        )
    grays = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in bl]
    plain = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE

    def _ours(img):
        try:
            detect_board(img, board)
        except BoardNotFoundError:
            pass

    out["boardless_ms_plain"] = _per_frame_ms(
        grays, lambda g: cv2.findChessboardCorners(g, board.inner, flags=plain)
    )
    out["boardless_ms_fast_check"] = _per_frame_ms(
        grays,
        lambda g: cv2.findChessboardCorners(g, board.inner, flags=plain | cv2.CALIB_CB_FAST_CHECK),
    )
    out["boardless_ms_sb"] = _per_frame_ms(
        grays,
        lambda g: cv2.findChessboardCornersSB(g, board.inner, flags=cv2.CALIB_CB_NORMALIZE_IMAGE),
    )
    out["boardless_ms_detect_board"] = _per_frame_ms(grays, _ours)
    out["fail_fast_ratio"] = out["boardless_ms_plain"] / out["boardless_ms_fast_check"]

    t0 = time.perf_counter()
    res = calibrate_files(lefts, rights, board, workers=2, progress=progress)
    out["calibrate_s_2w"] = time.perf_counter() - t0
    out["calibrate_timing_s"] = dict(res.timing_s)
    out["calibrate_pairs_used"] = res.pairs_used
    out["calibrate_rms_px"] = res.rig.rms_px
    truth = StereoRig.load(Path(lefts[0]).parent / "rig_truth.yaml")
    out["baseline_mm"] = res.rig.baseline_mm
    out["baseline_true_mm"] = truth.baseline_mm
    out["baseline_error_pct"] = 100.0 * (res.rig.baseline_mm / truth.baseline_mm - 1.0)
    out["calibrate_pairs_per_s"] = pairs / out["calibrate_s_2w"]
    out["calibrate_detect_pairs_per_s_2w"] = pairs / res.timing_s["detect_s"]
    out["fx_left_error_pct"] = 100.0 * (res.rig.left.fx / truth.left.fx - 1.0)
    out["model"] = res.solution.model if res.solution is not None else "?"
    # the same run's baseline: the previous default solve (plumb-bob, flat board, no
    # model choice, no σ inflation) on the same detections
    from stereodist.calib.solve import SolveOptions, solve_pairs

    t0 = time.perf_counter()
    solve_pairs(
        res.detections,
        board,
        options=SolveOptions(model="plumb_bob", board_bow=False, inflate_sigma=False),
    )
    out["solve_previous_s"] = time.perf_counter() - t0
    out["solve_s"] = out["calibrate_s_2w"] - res.timing_s["detect_s"]
    out["load_average_1min_end"] = os.getloadavg()[0]
    return out


def format_report(r: dict[str, Any]) -> str:
    """The figures of :func:`run` as printable lines."""
    t = r["calibrate_timing_s"]
    lines = [
        f"stereodist calibration benchmark: {r['pairs']} simulated pairs (640x480, 10x7 x 10 mm), "
        f"OpenCV {r['opencv']}, {r['cpu_count']} CPUs, load average {r['load_average_1min']:.1f} "
        f"at start / {r['load_average_1min_end']:.1f} at end (> CPUs: other work competed)"
        + (
            f", rendered in {r['render_s']:.0f} s (cached for next time)"
            if r["render_s"]
            else ", cached renders"
        ),
        "corner detection, pairs/s (best of 3, 1- and 2-worker runs alternating):",
        f"{'':36}{'1 worker':>8}   {'2 workers':>9}   {'ratio':>6}   {'2 w., no start':>19}   {'ratio':>6}",
        *(
            f"  {name:<34}{r[f'detect_{key}_pairs_per_s_1w']:8.2f}   {r[f'detect_{key}_pairs_per_s_2w']:9.2f}   "
            f"{r[f'detect_{key}_speedup_2w']:5.2f}x   {r[f'detect_{key}_pairs_per_s_2w_warm']:19.2f}   "
            f"{r[f'detect_{key}_speedup_2w_warm']:5.2f}x"
            for name, key in (("board frames", "board"), ("boardless noisy frames", "boardless"))
        ),
        f"  (starting the 2 worker processes takes {r['pool_start_s']:.2f} s per call)",
        "boardless frame, median ms per image:",
        f"  findChessboardCorners {PLAIN_FLAGS}: {r['boardless_ms_plain']:.0f} ms",
        f"  ... + FAST_CHECK: {r['boardless_ms_fast_check']:.1f} ms  ({r['fail_fast_ratio']:.0f}x faster)",
        f"  findChessboardCornersSB: {r['boardless_ms_sb']:.0f} ms",
        f"  stereodist detect_board (FAST_CHECK, then SB): {r['boardless_ms_detect_board']:.0f} ms",
        f"end to end: calibrate {r['pairs']} pairs with 2 workers: {r['calibrate_s_2w']:.1f} s "
        f"({r['calibrate_pairs_per_s']:.1f} pairs/s)",
        f"  detection of all {r['pairs']} pairs: {r['calibrate_detect_pairs_per_s_2w']:.1f} pairs/s "
        "(2 workers, one process start for the whole set)",
        "  stages: " + ", ".join(f"{k.removesuffix('_s')} {v:.1f} s" for k, v in t.items()),
        f"  {r['calibrate_pairs_used']} pairs used, RMS {r['calibrate_rms_px']:.3f} px, baseline "
        f"{r['baseline_mm']:.3f} mm vs true {r['baseline_true_mm']:.3f} mm ({r['baseline_error_pct']:+.4f} %), "
        f"fx left {r['fx_left_error_pct']:+.4f} %, model {r['model']}",
        f"  solve (all but detection) {r['solve_s']:.1f} s vs the previous default's solve on the "
        f"same detections {r['solve_previous_s']:.1f} s ({r['solve_s'] / r['solve_previous_s']:.2f}x)",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m stereodist.bench.calibration", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--pairs", type=int, default=240, help="pairs to calibrate (default 240)")
    p.add_argument("--detect", type=int, default=60, help="board pairs timed for detection")
    p.add_argument("--boardless", type=int, default=40, help="boardless pairs timed")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache-dir", help="where rendered pairs are cached")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = p.parse_args(argv)
    r = run(
        pairs=args.pairs,
        detect=args.detect,
        boardless=args.boardless,
        seed=args.seed,
        cache_dir=args.cache_dir,
        progress=True,
    )
    if args.json:
        import json

        print(json.dumps(r))
    else:
        print(format_report(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
