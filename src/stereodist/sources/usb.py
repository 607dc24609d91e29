"""Two USB cameras through OpenCV's V4L2 backend, synchronised by grab-then-retrieve.

Each camera is opened with ``cv2.VideoCapture(device, cv2.CAP_V4L2)`` and asked for MJPG
at 640x480 and the requested frame rate, a one-frame driver buffer (latest frame, low
latency), and auto-exposure, autofocus and auto white balance off. Drivers ignore what
they do not support, so every control is read back after setting it and
``properties["controls"]`` reports, per camera, what was requested, what the driver
reports now, and whether it stuck.

Reading is :class:`~stereodist.sources.capture.CapturePairSource` with a monotonic
clock: ``grab()`` both, then ``retrieve()`` both; each camera's timestamp is the
midpoint of its own grab, and ``FramePair.skew_s`` is the measured time between the two
grabs.

SYNOPSIS
    >>> from stereodist.sources.usb import UsbStereoSource
    >>> with UsbStereoSource(0, 1, fps=30) as src:          # doctest: +SKIP
    ...     print(src.properties["controls"]["left"]["fourcc"])
    ...     pair = src.read()
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, TypedDict

import cv2

from stereodist.errors import SourceOpenError
from stereodist.sources.capture import CapturePairSource, fourcc_text

# V4L2 values of CAP_PROP_AUTO_EXPOSURE (V4L2_CID_EXPOSURE_AUTO): 1 manual, 3 aperture priority.
V4L2_EXPOSURE_MANUAL = 1.0


def device_path(device: int | str) -> str:
    """``0`` -> ``/dev/video0``; a path is returned as is."""
    return f"/dev/video{device}" if isinstance(device, int) else str(device)


def _set_and_check(
    cap: cv2.VideoCapture, prop: int, value: float, *, tol: float = 1e-3
) -> dict[str, Any]:
    accepted = bool(cap.set(prop, value))
    actual = float(cap.get(prop))
    # What counts is the readback: drivers return False for some controls they do apply.
    return {
        "requested": value,
        "actual": actual,
        "accepted": accepted,
        "ok": abs(actual - value) <= tol * max(1.0, abs(value)),
    }


class V4l2Settings(TypedDict):
    """The capture controls a USB source asks for (:func:`configure_v4l2`'s options)."""

    width: int
    height: int
    fps: float
    fourcc: str
    lock_exposure: bool
    exposure: float | None
    lock_focus: bool
    lock_white_balance: bool
    buffer_size: int | None


def configure_v4l2(
    cap: cv2.VideoCapture,
    *,
    width: int,
    height: int,
    fps: float,
    fourcc: str = "MJPG",
    lock_exposure: bool = True,
    exposure: float | None = None,
    lock_focus: bool = True,
    lock_white_balance: bool = True,
    buffer_size: int | None = 1,
) -> dict[str, dict[str, Any]]:
    """Set capture controls on an open capture, read each back, report what stuck.

    ARGUMENTS
        cap: (cv2.VideoCapture)
            An open capture (any backend; on a video file nothing sticks, which is reported).
        width, height, fps, fourcc
            Requested format.
        lock_exposure: (bool)
            Switch auto-exposure off (manual exposure). ``exposure`` sets the value (driver
            units) if given, else the current value is kept.
        lock_focus, lock_white_balance: (bool)
            Switch autofocus / auto white balance off.
        buffer_size: (int or None)
            Driver buffer count (1: always the latest frame).

    RETURNED VALUE
        dict
            ``{control: {"requested", "actual", "accepted", "ok"}}``: ``accepted`` is what
            ``set()`` returned, ``ok`` whether the value read back equals the request (the
            truth; some drivers apply a control and still return False). Fourcc values are
            text.
    """
    controls: dict[str, dict[str, Any]] = {}
    code = cv2.VideoWriter_fourcc(*fourcc)
    accepted = bool(cap.set(cv2.CAP_PROP_FOURCC, code))
    actual = fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))
    controls["fourcc"] = {
        "requested": fourcc,
        "actual": actual,
        "accepted": accepted,
        "ok": actual == fourcc,
    }
    controls["width"] = _set_and_check(cap, cv2.CAP_PROP_FRAME_WIDTH, float(width))
    controls["height"] = _set_and_check(cap, cv2.CAP_PROP_FRAME_HEIGHT, float(height))
    controls["fps"] = _set_and_check(cap, cv2.CAP_PROP_FPS, float(fps), tol=0.02)
    if buffer_size is not None:
        controls["buffer_size"] = _set_and_check(cap, cv2.CAP_PROP_BUFFERSIZE, float(buffer_size))
    if lock_exposure:
        controls["auto_exposure"] = _set_and_check(
            cap, cv2.CAP_PROP_AUTO_EXPOSURE, V4L2_EXPOSURE_MANUAL
        )
        if exposure is not None:
            controls["exposure"] = _set_and_check(cap, cv2.CAP_PROP_EXPOSURE, float(exposure))
    if lock_focus:
        controls["autofocus"] = _set_and_check(cap, cv2.CAP_PROP_AUTOFOCUS, 0.0)
    if lock_white_balance:
        controls["auto_wb"] = _set_and_check(cap, cv2.CAP_PROP_AUTO_WB, 0.0)
    return controls


def open_v4l2(device: int | str, *, role: str) -> cv2.VideoCapture:
    """Open a V4L2 device; SourceOpenError naming the device and why when it fails."""
    path = device_path(device)
    if not Path(path).exists():  # checked first: OpenCV would print its own warnings
        why = f"{path} does not exist (no camera plugged in, or a different index)"
        raise SourceOpenError(f"{role} USB camera {device!r}: cannot open: {why}")
    cap = cv2.VideoCapture(device if isinstance(device, int) else path, cv2.CAP_V4L2)
    if cap.isOpened():
        return cap
    cap.release()
    if not os.access(path, os.R_OK | os.W_OK):
        why = f"{path} exists but is not readable/writable by this user (video group?)"
    else:
        why = f"{path} exists but V4L2 cannot open it (busy, or not a capture device)"
    raise SourceOpenError(f"{role} USB camera {device!r}: cannot open: {why}")


class UsbStereoSource(CapturePairSource):
    """Two USB cameras (V4L2), MJPG, synchronised grab-then-retrieve.

    ARGUMENTS
        left, right: (int or str)
            Device index (``0`` for ``/dev/video0``) or path.
        width, height, fps, fourcc: (requested format (default 640x480 MJPG at 30 fps))
        lock_exposure, exposure, lock_focus, lock_white_balance, buffer_size
            See :func:`configure_v4l2`.
        decode: ({"bgr", "grey", "ycbcr"})
            What ``read()`` delivers (:mod:`stereodist.sources.capture`): ``"grey"`` takes the
            MJPG buffers undecoded (``CAP_PROP_CONVERT_RGB = 0``) and decodes their luma only.
    """

    kind = "usb"

    def __init__(
        self,
        left: int | str = 0,
        right: int | str = 1,
        *,
        width: int = 640,
        height: int = 480,
        fps: float = 30.0,
        fourcc: str = "MJPG",
        lock_exposure: bool = True,
        exposure: float | None = None,
        lock_focus: bool = True,
        lock_white_balance: bool = True,
        buffer_size: int | None = 1,
        decode: str = "bgr",
    ) -> None:
        super().__init__(
            None,
            None,
            clock="monotonic",
            finite=False,
            names=(device_path(left), device_path(right)),
            kind="usb",
            decode=decode,
        )
        if left == right:
            raise SourceOpenError(f"usb: left and right are the same device {left!r}")
        self.devices = (left, right)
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
        self.controls: dict[str, dict[str, dict[str, Any]]] = {}

    def _create_captures(self) -> tuple[cv2.VideoCapture, cv2.VideoCapture]:
        left = open_v4l2(self.devices[0], role="left")
        try:
            right = open_v4l2(self.devices[1], role="right")
        except SourceOpenError:
            left.release()
            raise
        self.controls = {
            "left": configure_v4l2(left, **self._config),
            "right": configure_v4l2(right, **self._config),
        }
        return left, right

    def _properties(self) -> dict[str, Any]:
        props = super()._properties()
        props["requested"] = dict(self._config)
        props["controls"] = self.controls
        props["not_applied"] = sorted(
            f"{side}.{name}"
            for side, ctl in self.controls.items()
            for name, c in ctl.items()
            if not c["ok"]
        )
        return props
