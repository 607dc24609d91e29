"""Render-speed benchmark of the simulator: ``python -m stereodist.sim.benchmark``.

Prints, in one run: the ray-table build, per-pair render times (wall and CPU)
for each scene kind (planar boards and discs; the drinking scene's cup and textured
face), and a 40-pair calibration set rendered in one process and in
two, with the ratio. CPU time is the figure to compare on a busy machine (wall
time there includes waiting for the cores).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from functools import partial

import numpy as np


def _time(fn) -> tuple[float, float]:
    c, w = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def run_benchmark(*, pairs: int = 40, repeat: int = 8) -> list[str]:
    """Run the benchmark; return the report lines."""
    from stereodist.boards import CharucoBoard, Chessboard
    from stereodist.sim import (
        CharucoTarget,
        ChessboardTarget,
        Effects,
        calibration_poses,
        render_calibration_set,
        render_pair,
        seed_rig,
    )
    from stereodist.sim.discs import disc_pair_scenes
    from stereodist.sim.drinking import DrinkingScene, build_state
    from stereodist.sim.render import ray_table, ray_table_cached
    from stereodist.sim.scene import Pose

    rig = seed_rig()
    lines = []
    ray_table_cached.cache_clear()
    w, c = _time(lambda: (ray_table(rig.left), ray_table(rig.right)))
    lines.append(f"ray tables, both cameras (once per rig): wall {w:.2f} s, cpu {c:.2f} s")
    board = Chessboard(inner=(9, 6), square_mm=10.0)
    charuco = CharucoBoard(squares=(10, 7), square_mm=10.0, marker_mm=7.0)
    poses = calibration_poses(rig, board, n=repeat)
    cposes = calibration_poses(rig, charuco, n=repeat, full_view=False)
    discs, _ = disc_pair_scenes(rig, n=repeat)
    drink = DrinkingScene()
    cases: dict[str, list[list[tuple[object, Pose]]]] = {
        "chessboard 9x6, Effects()": [[(ChessboardTarget(board), p)] for p in poses],
        "chessboard 9x6, Effects.none()": [[(ChessboardTarget(board), p)] for p in poses],
        "ChArUco 10x7, Effects()": [[(CharucoTarget(charuco), p)] for p in cposes],
        "two red discs, Effects()": discs,
        "drinking pair (cup + face), Effects()": [
            build_state(drink, t, rig=rig).scene for t in np.linspace(0, 4.5, repeat)
        ],
        "drinking pair (cup + face), Effects.none()": [
            build_state(drink, t, rig=rig).scene for t in np.linspace(0, 4.5, repeat)
        ],
    }
    for name, scenes in cases.items():
        fx = Effects.none() if "none" in name else Effects()
        t = np.array([_time(partial(render_pair, rig, s, effects=fx)) for s in scenes])
        med = np.median(t, axis=0)
        lines.append(
            f"{name}: {med[0] * 1e3:.0f} ms/pair wall, {med[1] * 1e3:.0f} ms/pair cpu "
            f"(median of {len(scenes)})"
        )
    walls = {}
    for workers in (1, 2):
        w, _ = _time(lambda wk=workers: render_calibration_set(rig, board, n=pairs, workers=wk))
        walls[workers] = w
        lines.append(f"{pairs}-pair chessboard set, workers={workers}: wall {w:.1f} s")
    lines.append(f"speed-up of 2 workers over 1: {walls[1] / walls[2]:.2f}x")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m stereodist.sim.benchmark", description=__doc__)
    p.add_argument("--pairs", type=int, default=40)
    p.add_argument("--repeat", type=int, default=8)
    a = p.parse_args(argv)
    for line in run_benchmark(pairs=a.pairs, repeat=a.repeat):
        print(line)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
