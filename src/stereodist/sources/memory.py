"""Decoded pairs played from memory at a fixed rate: a live source without a camera.

:class:`PlayedPairs` plays a list of ``(left, right)`` images at ``fps`` on the
monotonic clock, in a given order (default: all of them), looping, until :attr:`stop`
is set; while :attr:`freeze` is set it repeats the left camera's last image (what the
simulator's ``freeze:left`` fault does, at a wall-clock instant the caller picks). It
declares itself live (``is_live``, a deadline per pair), so the runner treats it as a
camera: the dashboard tests, the dashboard screenshots and demos use it on pairs decoded
once (:func:`decode_video_pairs`).

SYNOPSIS
    >>> import numpy as np
    >>> img = np.zeros((480, 640), np.uint8)
    >>> src = PlayedPairs([(img, img), (img + 1, img + 1)], fps=1000.0, order=[1, 0])
    >>> with src:
    ...     [int(src.read().left[0, 0]) for _ in range(3)]
    [1, 0, 1]
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import EndOfStreamError, SourceOpenError
from stereodist.sources.base import Clock, FramePair, Source

__all__ = ["PlayedPairs", "decode_video_pairs"]

Pair = tuple[NDArray[np.uint8], NDArray[np.uint8]]


def decode_video_pairs(left: str | Path, right: str | Path) -> list[Pair]:
    """Every frame of two videos, decoded (BGR), as ``(left, right)`` pairs, up to the
    shorter one's end. Raises SourceOpenError when a video cannot be opened."""
    caps = [cv2.VideoCapture(str(p)) for p in (left, right)]
    try:
        for cap, p in zip(caps, (left, right), strict=True):
            if not cap.isOpened():
                raise SourceOpenError(f"{p}: cannot open the video")
        frames: list[Pair] = []
        while True:
            got = [c.read() for c in caps]
            if not all(ok for ok, _ in got):
                return frames
            frames.append((got[0][1], got[1][1]))
    finally:
        for c in caps:
            c.release()


class PlayedPairs(Source):
    """``frames`` played at ``fps`` in ``order`` (indices into ``frames``; default all),
    looped, until :attr:`stop` is set (then EndOfStreamError); pair ``i`` is due at
    ``t0 + i / fps`` (monotonic) and read no earlier. :attr:`freeze` (an Event) repeats
    the last left image while set."""

    kind = "played-pairs"

    def __init__(
        self, frames: Sequence[Pair], *, fps: float = 30.0, order: Sequence[int] | None = None
    ) -> None:
        super().__init__()
        self.frames = frames
        self.order = list(range(len(frames))) if order is None else list(order)
        self.fps = float(fps)
        self.period = 1.0 / self.fps
        self.freeze = threading.Event()
        self.stop = threading.Event()
        self._last_left: NDArray[np.uint8] | None = None
        self._t0 = 0.0

    @property
    def clock(self) -> Clock:
        return "monotonic"

    @property
    def is_live(self) -> bool:
        return True

    def _open(self) -> None:
        self._t0 = time.monotonic()

    def _close(self) -> None:
        pass

    def _properties(self) -> dict[str, Any]:
        h, w = self.frames[0][0].shape[:2]
        return {"width": w, "height": h, "fps": self.fps, "clock": "monotonic"}

    def _read(self, index: int) -> FramePair:
        if self.stop.is_set():
            raise EndOfStreamError("played pairs stopped")
        t = self._t0 + index * self.period
        time.sleep(max(0.0, t - time.monotonic()))
        left, right = self.frames[self.order[index % len(self.order)]]
        if self.freeze.is_set() and self._last_left is not None:
            left = self._last_left
        self._last_left = left
        return FramePair(index=index, left=left, right=right, t_left_s=t, t_right_s=t)
