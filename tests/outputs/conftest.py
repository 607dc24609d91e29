"""Fixtures for output tests: valid measurement messages."""

from __future__ import annotations

import copy

import pytest

from stereodist.outputs.schema import example_measurement


def make_message(frame: int, *, state: str = "VALID") -> dict:
    msg = copy.deepcopy(example_measurement())
    msg["frame"] = frame
    msg["t_capture_s"] = frame / 30.0
    msg["state"] = state
    if state != "VALID":
        msg["distance_mm"] = None
        msg["sigma_mm"] = None
        msg["reasons"] = ["right camera stopped delivering"]
    return msg


@pytest.fixture
def message_factory():
    return make_message


@pytest.fixture(scope="session")
def marker_clip(tmp_path_factory):
    """One period of two ArUco markers moving smoothly at 15-17 cm (the benchmark's
    scene, ``stereodist.bench.live.render_frames("markers", n=8)``), rendered once per
    session for the seed-like rig; written as lossless PNG sequences plus ``rig.yaml``.

    Returns a namespace: ``rig``, ``frames`` [(left, right)], ``dir``, ``rig_path``,
    ``source`` (an ``images:`` spec of the PNGs), ``targets`` (``marker:3,marker:7``).
    Cycling the frames is a seamless loop (one period of the motion).
    """
    from types import SimpleNamespace

    import cv2

    from stereodist.bench.live import TARGET_SPECS, render_frames

    d = tmp_path_factory.mktemp("marker_clip")
    rig, frames = render_frames("markers", n=8)
    for side in ("left", "right"):
        (d / side).mkdir()
    for k, (left, right) in enumerate(frames):
        cv2.imwrite(str(d / "left" / f"{k:04d}.png"), left)
        cv2.imwrite(str(d / "right" / f"{k:04d}.png"), right)
    rig.save(d / "rig.yaml")
    return SimpleNamespace(
        rig=rig,
        frames=frames,
        dir=d,
        rig_path=d / "rig.yaml",
        source=f"images:{d}/left/%04d.png,{d}/right/%04d.png",
        targets=TARGET_SPECS["markers"],
    )


@pytest.fixture(scope="session")
def sim_loop_source(tmp_path_factory):
    """A ``--source`` spec of the simulator looping 4 cached pre-rendered pairs in real
    time (30 fps, endless): rendered once per session into a cache directory, so a
    ``stereodist live`` subprocess starts streaming within a second."""
    from stereodist.sources import open_source

    d = tmp_path_factory.mktemp("sim_loop_cache")
    src = open_source(f"sim:n_frames=4,prerender=true,cache_dir={d}")
    src.open()
    src.close()
    return f"sim:n_frames=4,prerender=true,loop=true,realtime=true,cache_dir={d}"


@pytest.fixture()
def live_process(tmp_path):
    """Start ``python -m stereodist live ARGS --json-lines FILE --quiet`` in a subprocess;
    wait for the stderr line announcing ``what`` and return (process, url, jsonl path).
    The process is stopped (SIGINT, then killed) at teardown."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    procs = []

    def start(*args: str, what: str, timeout_s: float = 60.0):
        out = tmp_path / f"live_{len(procs)}.jsonl"
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[2] / "src"))
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "stereodist",
                "live",
                *args,
                "--json-lines",
                str(out),
                "--quiet",
            ],
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
            env=env,
        )
        procs.append(p)
        end = time.monotonic() + timeout_s
        lines = []
        while time.monotonic() < end:
            line = p.stderr.readline()
            if not line:
                break
            lines.append(line)
            if f"{what}: " in line:
                return p, line.split(f"{what}: ", 1)[1].strip(), out
        p.kill()
        raise AssertionError(f"no '{what}' line from stereodist live: {''.join(lines)}")

    yield start
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
