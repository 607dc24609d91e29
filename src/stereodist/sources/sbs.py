"""One side-by-side stereo device: a single 1280x480 frame split into two 640x480 halves.

Both halves come from the same sensor readout, so ``t_left_s == t_right_s`` (skew 0 by
construction; whatever skew the device has internally is invisible here).

SYNOPSIS
    >>> from stereodist.sources.sbs import SideBySideUsbSource
    >>> with SideBySideUsbSource(0) as src:                # doctest: +SKIP
    ...     pair = src.read()                              # pair.left.shape == (480, 640, 3)
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import EndOfStreamError, SourceOpenError, StreamLostError
from stereodist.sources.base import Clock, FramePair, Source
from stereodist.sources.capture import capture_properties, open_file_capture
from stereodist.sources.usb import V4l2Settings, configure_v4l2, device_path, open_v4l2


def split_side_by_side(
    frame: NDArray[np.uint8],
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Split a side-by-side frame ``(H, 2W, 3)`` into contiguous ``(H, W, 3)`` halves.

    RAISES
        StreamLostError
            When the width is odd (not a side-by-side frame).
    """
    w2 = frame.shape[1]
    if w2 % 2:
        raise StreamLostError(f"side-by-side frame of odd width {w2}: not a stereo frame")
    w = w2 // 2
    return np.ascontiguousarray(frame[:, :w]), np.ascontiguousarray(frame[:, w:])


class SideBySideCaptureSource(Source):
    """A side-by-side stereo source on one ``cv2.VideoCapture`` (device or file).

    ARGUMENTS
        capture: (cv2.VideoCapture or None)
            The capture this source takes ownership of; subclasses create it in ``_open``.
        finite: (bool)
            True for a file (no frame = end of stream), False for a device (stream lost).
        clock: ({"monotonic", "stream"})
            ``time.monotonic()`` at the grab (devices) or the file's ``CAP_PROP_POS_MSEC``.
        name: (str)
            What the capture is, for messages.
    """

    kind = "sbs"

    def __init__(
        self,
        capture: cv2.VideoCapture | None,
        *,
        finite: bool = False,
        clock: str = "monotonic",
        name: str = "side-by-side capture",
    ) -> None:
        super().__init__()
        self._cap = capture
        self._finite = finite
        self._clock = clock
        self.name = name

    @property
    def clock(self) -> Clock:
        return "monotonic" if self._clock == "monotonic" else "stream"

    @property
    def is_live(self) -> bool:
        """The device is live; a side-by-side video file is not."""
        return not self._finite

    def describe(self) -> str:
        return f"sbs source ({self.name})"

    def _create_capture(self) -> cv2.VideoCapture:
        if self._cap is None:
            raise SourceOpenError(f"{self.describe()}: no capture given")
        return self._cap

    def _open(self) -> None:
        cap = self._create_capture()
        if not cap.isOpened():
            cap.release()
            raise SourceOpenError(f"{self.describe()}: cannot open")
        self._cap = cap
        self._frames = 0

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()

    def _read(self, index: int) -> FramePair:
        assert self._cap is not None
        t0 = time.monotonic()
        ok = self._cap.grab()
        t1 = time.monotonic()
        frame = None
        if ok:
            ok2, frame = self._cap.retrieve()
            frame = frame if ok2 and frame is not None and frame.size else None
        if frame is None:
            if self._finite:
                raise EndOfStreamError(f"{self.describe()}: no more frames after pair {index - 1}")
            raise StreamLostError(f"{self.describe()}: device stopped delivering at pair {index}")
        left, right = split_side_by_side(frame)
        if self._clock == "stream":
            msec = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))
            fps = float(self._cap.get(cv2.CAP_PROP_FPS))
            fps = fps if np.isfinite(fps) and fps > 0 else 30.0
            # no clock (image sequences: -1; some backends: always 0): index / fps
            has_clock = np.isfinite(msec) and msec >= 0 and (msec > 0 or self._frames == 0)
            t = msec / 1000.0 if has_clock else self._frames / fps
        else:
            t = 0.5 * (t0 + t1)
        self._frames += 1
        return FramePair(
            index=index,
            left=left,
            right=right,
            t_left_s=t,
            t_right_s=t,
            meta={"grab_ms": [(t1 - t0) * 1e3] * 2},
        )

    def _properties(self) -> dict[str, Any]:
        if self._cap is None or not self._opened:
            return {"name": self.name}
        p = capture_properties(self._cap)
        return {**p, "width": p["width"] // 2, "frame_width": p["width"], "name": self.name}


class SideBySideUsbSource(SideBySideCaptureSource):
    """A side-by-side USB stereo camera (V4L2), 1280x480 MJPG by default."""

    def __init__(
        self,
        device: int | str = 0,
        *,
        width: int = 1280,
        height: int = 480,
        fps: float = 30.0,
        fourcc: str = "MJPG",
        lock_exposure: bool = True,
        exposure: float | None = None,
        lock_focus: bool = True,
        lock_white_balance: bool = True,
        buffer_size: int | None = 1,
    ) -> None:
        super().__init__(None, finite=False, clock="monotonic", name=device_path(device))
        self.device = device
        self._config = V4l2Settings(
            width=width,
            height=height,
            fps=fps,
            fourcc=fourcc,
            lock_exposure=lock_exposure,
            exposure=exposure,
            lock_focus=lock_focus,
            lock_white_balance=lock_white_balance,
            buffer_size=buffer_size,
        )
        self.controls: dict[str, dict[str, Any]] = {}

    def _create_capture(self) -> cv2.VideoCapture:
        cap = open_v4l2(self.device, role="side-by-side")
        self.controls = configure_v4l2(cap, **self._config)
        return cap

    def _properties(self) -> dict[str, Any]:
        props = super()._properties()
        props["requested"] = dict(self._config)
        props["controls"] = self.controls
        props["not_applied"] = sorted(n for n, c in self.controls.items() if not c["ok"])
        return props


class SideBySideVideoSource(SideBySideCaptureSource):
    """A side-by-side video file (e.g. a recording of a side-by-side device)."""

    kind = "sbs"

    def __init__(self, path: str | Path) -> None:
        super().__init__(None, finite=True, clock="stream", name=str(path))
        self.path = Path(path)

    def _create_capture(self) -> cv2.VideoCapture:
        return open_file_capture(self.path, role="side-by-side")
