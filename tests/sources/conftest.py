"""Fixtures for the source tests: real MJPG video files and image files in tmp_path."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest


def make_frames(n: int, *, seed: int, size: tuple[int, int] = (640, 480)) -> list[np.ndarray]:
    """``n`` distinct smooth BGR frames (a moving bright square on a seeded gradient)."""
    rng = np.random.default_rng(seed)
    w, h = size
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack(
        [(xx * 255 // w), (yy * 255 // h), np.full_like(xx, int(rng.integers(40, 200)))], -1
    ).astype(np.uint8)
    frames = []
    for i in range(n):
        f = base.copy()
        x0 = (40 + 23 * i) % (w - 80)
        y0 = (30 + 11 * i) % (h - 80)
        f[y0 : y0 + 60, x0 : x0 + 60] = (255, 255, 255)
        cv2.putText(f, str(i), (10, h - 20), cv2.FONT_HERSHEY_SIMPLEX, 2.0, (0, 0, 0), 4)
        frames.append(f)
    return frames


def write_avi(path: Path, frames: list[np.ndarray], fps: float = 30.0) -> Path:
    h, w = frames[0].shape[:2]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert vw.isOpened(), f"cannot write {path}"
    for f in frames:
        vw.write(f)
    vw.release()
    return path


def mjpg_packets(path: Path) -> list[np.ndarray]:
    """The raw MJPG packets of a video (one uint8 array per frame, as the file holds it)."""
    cap = cv2.VideoCapture(str(path))
    assert cap.set(cv2.CAP_PROP_FORMAT, -1)
    out = []
    while True:
        ok, b = cap.read()
        if not ok:
            break
        out.append(b.ravel().copy())
    cap.release()
    return out


def decode_all(path: Path) -> list[np.ndarray]:
    """Every frame of a video decoded by a fresh, independent VideoCapture."""
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        out.append(f)
    cap.release()
    return out


@pytest.fixture
def frames_factory() -> Callable[..., list[np.ndarray]]:
    return make_frames


@pytest.fixture
def avi_factory() -> Callable[..., Path]:
    return write_avi


@pytest.fixture
def decode() -> Callable[[Path], list[np.ndarray]]:
    return decode_all


@pytest.fixture
def video_pair(tmp_path: Path) -> tuple[Path, Path, list[np.ndarray], list[np.ndarray]]:
    """left.avi (12 frames) and right.avi (12 frames), 30 fps MJPG, with the source frames."""
    fl, fr = make_frames(12, seed=1), make_frames(12, seed=2)
    return (
        write_avi(tmp_path / "left.avi", fl),
        write_avi(tmp_path / "right.avi", fr),
        fl,
        fr,
    )
