"""Rendered moving-target videos with exact truth, and their faults (session-scoped).

Scene: two red discs of 8 mm diameter on two separate sheets; sheet A drifts slowly
at ~150 mm depth, sheet B approaches from 175 to 140 mm depth and slides sideways, so
the true distance between the discs changes from ~62 to ~45 mm over the clip. Every
frame is rendered independently (own noise seed) by the simulator for the seed-like
rig; the videos are written with OpenCV's real VideoWriter (MJPG, quality 100) and
read back by the real video source.

Faults rendered into the files:
- ``frozen``: the left video repeats frame 5 on frames 6..8;
- ``short``: the right video ends after frame 19 (the left has all frames);
- ``occluded``: on frames 13..15 a grey card in front of disc B hides it from the
  right camera only (the left camera still sees it).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

N_FRAMES = 24
FPS = 30.0
FROZEN = range(6, 9)  # left repeats frame 5
SHORT_END = 20  # right video has frames 0..19
OCCLUDED = range(13, 16)  # disc B hidden from the right camera


@dataclass
class Clip:
    rig: object
    rig_path: Path
    dir: Path
    truth_mm: np.ndarray  # (N,) true distance per frame
    left: list[np.ndarray]
    right: list[np.ndarray]
    right_occluded: dict[int, np.ndarray]

    def write(
        self, name: str, *, frozen: bool = False, short: bool = False, occluded: bool = False
    ):
        """Write left/right AVIs with the chosen faults; returns the --source spec."""
        d = self.dir / name
        d.mkdir(exist_ok=True)
        lp, rp = d / "left.avi", d / "right.avi"
        for path, side in ((lp, "left"), (rp, "right")):
            w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 480))
            w.set(cv2.VIDEOWRITER_PROP_QUALITY, 100)
            for k in range(N_FRAMES):
                if side == "left":
                    img = self.left[FROZEN.start - 1] if (frozen and k in FROZEN) else self.left[k]
                else:
                    if short and k >= SHORT_END:
                        break
                    img = self.right_occluded[k] if (occluded and k in OCCLUDED) else self.right[k]
                w.write(img)
            w.release()
        return f"video:{lp},{rp}"


def _scene(k: int, *, occluder: bool):
    from stereodist.sim import DiscSheet, TexturedPlane, pose_facing

    a = DiscSheet(np.array([[10.0, 10.0]]), radius_mm=4.0, size_mm=(20.0, 20.0), name="A")
    b = DiscSheet(np.array([[10.0, 10.0]]), radius_mm=4.0, size_mm=(20.0, 20.0), name="B")
    s = k / (N_FRAMES - 1)
    pa = pose_facing((-28.0 + 3.0 * s, 4.0, 150.0 - 4.0 * s), anchor_obj=(10.0, 10.0), tilt_y_deg=8)
    cb = np.array([30.0 - 12.0 * s, -6.0 + 4.0 * s, 175.0 - 35.0 * s])
    pb = pose_facing(tuple(cb), anchor_obj=(10.0, 10.0), tilt_x_deg=-6)
    scene = [(a, pa), (b, pb)]
    if occluder:
        # on the right camera's ray to disc B, at 60 % of its depth: that ray and the
        # left camera's are ~24 mm apart there, the card is 14 mm wide
        c_right = np.array([60.0, 0.0, 0.0])
        at = c_right + 0.6 * (cb - c_right)
        card = TexturedPlane(np.full((8, 8, 3), 128, np.uint8), size_mm=(14.0, 14.0), name="card")
        scene.append((card, pose_facing(tuple(at), anchor_obj=(7.0, 7.0))))
    return scene


def _session_root(tmp_path_factory) -> Path:
    """The temporary dir shared by all xdist workers of this session (or the basetemp)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _render_once(root: Path, render: Callable[[], object]) -> Path:
    """Run ``render`` into ``root`` once across the xdist workers: the first worker to
    create ``root`` renders and marks it done; the others wait for the mark."""
    done = root / "done"
    try:
        root.mkdir()
    except FileExistsError:
        t0 = time.monotonic()
        while not done.exists():
            if time.monotonic() - t0 > 300:
                raise TimeoutError(f"waiting for another worker to render {root}") from None
            time.sleep(0.2)
        return root
    render()
    done.touch()
    return root


def _render_frame(k: int):
    from stereodist.sim import render_pair, seed_rig

    rig = seed_rig()
    rp = render_pair(rig, _scene(k, occluder=False), seed=1000 + k)
    pa, pb = rp.truth["A"].points_L[0], rp.truth["B"].points_L[0]
    occ = None
    if k in OCCLUDED:
        ro = render_pair(rig, _scene(k, occluder=True), seed=1000 + k)
        assert ro.truth["B"].in_left[0] and not ro.truth["B"].in_right[0]
        occ = ro.right
    return rp.left, rp.right, float(np.linalg.norm(pa - pb)), occ


def _render(d: Path) -> None:
    from concurrent.futures import ProcessPoolExecutor

    from stereodist.sim import seed_rig

    seed_rig().save(d / "rig.yaml")
    with ProcessPoolExecutor(2) as ex:  # the other xdist worker waits meanwhile
        frames = list(ex.map(_render_frame, range(N_FRAMES)))
    left = np.array([f[0] for f in frames])
    right = np.array([f[1] for f in frames])
    occ = np.array([f[3] for f in frames if f[3] is not None])
    np.savez(d / "frames.npz", left=left, right=right, occ=occ)
    (d / "truth.json").write_text(json.dumps([f[2] for f in frames]))


@pytest.fixture(scope="session")
def clip(tmp_path_factory) -> Clip:
    """The rendered clip (independent renders per frame) and the true rig file.

    Rendered once per test session: under pytest-xdist the first worker renders into
    the session's shared temporary root (``mkdir`` is the lock), the others wait.
    """
    from stereodist.rig import StereoRig

    root = _session_root(tmp_path_factory) / "live_clip"
    done = root / "done"
    try:
        root.mkdir()
        _render(root)
        done.touch()
    except FileExistsError:
        t0 = time.monotonic()
        while not done.exists():
            if time.monotonic() - t0 > 300:
                raise TimeoutError(f"waiting for another worker to render {root}") from None
            time.sleep(0.2)
    f = np.load(root / "frames.npz")
    truth = np.array(json.loads((root / "truth.json").read_text()))
    occ = dict(zip(OCCLUDED, f["occ"], strict=True))
    work = tmp_path_factory.mktemp("live_videos")
    return Clip(
        StereoRig.load(root / "rig.yaml"),
        root / "rig.yaml",
        work,
        truth,
        list(f["left"]),
        list(f["right"]),
        occ,
    )


SIM_FRAMES = 11
SIM_FAULTS = "skew:25:3-6"  # right camera 25 ms late on pairs 3..5 (bound: 10 ms)


@pytest.fixture(scope="session")
def sim_cache(tmp_path_factory) -> Path:
    """A cache dir holding the rendered frames of the sim source with ``SIM_FAULTS``.

    Rendered once per session (the first xdist worker renders, the others wait)."""
    from stereodist.sources.sim import SimSource

    root = _session_root(tmp_path_factory) / "live_sim_cache"

    def render() -> None:
        src = SimSource(n_frames=SIM_FRAMES, prerender=True, faults=SIM_FAULTS, cache_dir=root)
        src.open()
        src.close()

    return _render_once(root, render)


@pytest.fixture()
def sim_source(sim_cache):
    """A fresh (unopened) sim source over the cached frames."""
    from stereodist.sources.sim import SimSource

    def _make():
        return SimSource(
            n_frames=SIM_FRAMES, prerender=True, faults=SIM_FAULTS, cache_dir=sim_cache
        )

    return _make


ANIM_FRAMES = 22
ANIM_FAULTS = "freeze:left:4-6+occlude:right:red-circle-2:10-12+stop:right:18-"


@pytest.fixture(scope="session")
def anim_videos(tmp_path_factory) -> Path:
    """The SOURCES helper's ``write_videos``: the animated scene (cup marker 7, two red
    discs, mouth texture) with a frozen left camera (pairs 4-5), red-circle-2 occluded
    in the right camera (10-11), and the right video ending after pair 17."""
    from stereodist.sim.animated import write_videos

    root = _session_root(tmp_path_factory) / "live_anim"
    return _render_once(
        root, lambda: write_videos(root, ANIM_FRAMES, faults=ANIM_FAULTS, workers=2)
    )


@pytest.fixture()
def list_source():
    """A real :class:`~stereodist.sources.base.Source` over in-memory pairs, with an
    optional stall (the source blocks ``stall_s`` before pair ``stall_at``)."""
    from stereodist.errors import EndOfStreamError
    from stereodist.sources.base import FramePair, Source

    class ListSource(Source):
        kind = "list"

        def __init__(self, frames, *, fps=30.0, stall_at=None, stall_s=0.0):
            super().__init__()
            self.frames, self.fps = frames, fps
            self.stall_at, self.stall_s = stall_at, stall_s

        @property
        def is_live(self):
            return False  # an in-memory replay: every pair measured, no deadline

        def _open(self):
            pass

        def _close(self):
            pass

        def _read(self, index):
            if index >= len(self.frames):
                raise EndOfStreamError(f"list source: {len(self.frames)} pairs delivered")
            if index == self.stall_at:
                time.sleep(self.stall_s)
            left, right = self.frames[index]
            t = index / self.fps
            return FramePair(index=index, left=left, right=right, t_left_s=t, t_right_s=t)

        def _properties(self):
            return {"width": 640, "height": 480, "fps": self.fps, "backend": "test"}

    return ListSource


@pytest.fixture()
def run_cli(tmp_path):
    """Run ``stereodist live ... --json-lines FILE`` in-process; returns the messages."""
    from stereodist.cli.main import main

    def _run(*args: str) -> list[dict]:
        out = tmp_path / f"out_{len(list(tmp_path.iterdir()))}.jsonl"
        rc = main(["live", *args, "--json-lines", str(out), "--quiet"])
        assert rc == 0
        return [json.loads(line) for line in out.read_text().splitlines()]

    return _run
