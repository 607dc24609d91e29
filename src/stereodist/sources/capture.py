"""Two ``cv2.VideoCapture`` objects read as one synchronised pair: grab both, then retrieve.

This is the seed's synchronisation (``grab()`` takes the raw capture of each camera as
close together in time as possible, ``retrieve()`` then decodes them), shared by the USB
source (two V4L2 devices), the video source (two files) and the printf-pattern image
source (OpenCV's image-sequence backend). The same code runs in the tests on two real
captures opened on video files.

Timestamps:

- ``clock="monotonic"`` (live devices): ``time.monotonic()`` is read before the left
  grab, between the grabs and after the right grab; each camera's timestamp is the
  midpoint of its own ``grab()`` call, so ``skew_s`` is the measured time between the two
  grabs. ``meta["grab_ms"]`` has the duration of each grab, and ``meta["pos_msec"]``
  each capture's ``CAP_PROP_POS_MSEC`` after its grab: with V4L2 the kernel's buffer
  timestamps (CLOCK_MONOTONIC, ms), so ``pos_msec[1] - pos_msec[0]`` is the driver-level
  skew (not verified here without cameras).
- ``clock="stream"`` (files): the stream's own clock, ``CAP_PROP_POS_MSEC`` of the frame
  just grabbed, or ``index / fps`` when the backend has none (image sequences).

Decoding (``decode=``, or :meth:`CapturePairSource.set_decode` before ``open()``):

- ``"bgr"`` (default): ``retrieve()`` decodes each frame to (H, W, 3) BGR.
- ``"grey"``: (H, W) uint8 luma, for targets that need grey only (markers). On an MJPG
  stream the capture is switched to raw packets (FFMPEG files: ``CAP_PROP_FORMAT = -1``;
  V4L2: ``CAP_PROP_CONVERT_RGB = 0``) and each JPEG is decoded to its Y plane only
  (:func:`stereodist.sources.jpeg.decode_grey`: simplejpeg, else OpenCV): no chroma
  upsampling, no colour conversion (docs/live.md, "Instruction budget"). Any other
  stream (or a backend refusing raw packets) is decoded to BGR and converted.
  Each frame is a :class:`~stereodist.ycbcr.GreyFrame` that keeps its packet: a
  target that needs colour on some frames decodes the chroma from it
  (:func:`stereodist.ycbcr.chroma_full`); while a target sets the source's
  ``colour_demand``, luma and chroma are decoded together (one decode: the planes).
  The Y plane differs from ``cvtColor(BGR2GRAY)`` of the BGR decode by at most 2 grey
  levels (rounding of the two colour conversions).
- ``"ycbcr"``: a :class:`~stereodist.ycbcr.YCbCrImage` per frame, for targets
  that measure on luma and need colour only near what they track (red circles): the
  same raw packets, decoded to the JPEG's Y, Cb, Cr planes without upsampling or
  colour conversion (libjpeg-turbo through PyTurboJPEG, Debian's ``libturbojpeg0``;
  ~0.67x the instructions of a BGR decode). The image is (H, W, 3) and reads as the
  grey luma to code that does not know it. Without PyTurboJPEG/libturbojpeg (the
  default install) each packet is decoded to its luma only and kept, its colour
  decoded from it when a target asks (a :class:`~stereodist.ycbcr.LumaImage`:
  :func:`stereodist.sources.jpeg.decode_luma`); without simplejpeg to BGR (OpenCV); on
  a stream that gives no raw packets, ``read()`` delivers the backend's BGR.
  ``properties["decode"]`` says what ``read()`` delivers, ``properties["decoder"]``
  which decoder made it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import EndOfStreamError, SourceOpenError, StreamLostError
from stereodist.sources.base import Clock, FramePair, SideLostError, Source
from stereodist.sources.jpeg import (
    decode_bgr_replicated,
    decode_grey,
    decode_grey_frame,
    decode_luma,
    decode_planes,
    decoder,
    simplejpeg_available,
)
from stereodist.sources.jpeg import planes_available as ycbcr_available
from stereodist.ycbcr import ColourDemand

SIDES = ("left", "right")
DECODES = ("bgr", "grey", "ycbcr")
__all__ = ["DECODES", "SIDES", "CapturePairSource", "decode_grey", "grab_retrieve"]


def _to_mode(
    img: NDArray[np.uint8], decode: str, raw: bool, demand: ColourDemand | None = None
) -> NDArray[np.uint8] | None:
    """A retrieved frame in the source's decode mode (``raw``: the capture gives packets;
    ``demand``: the source's colour demand, for grey frames that may need colour)."""
    if raw:
        if decode != "ycbcr":
            # the luma, with its packet: colour on demand (GreyFrame)
            return decode_grey_frame(img, demand)
        # the planes; without their decoder (or a grey JPEG) the luma with colour on
        # demand; without simplejpeg BGR (OpenCV)
        y = decode_planes(img)
        if y is None:
            y = decode_luma(img)
        return y if y is not None else decode_bgr_replicated(img)
    if decode == "grey":
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img


def fourcc_text(code: float) -> str:
    """``CAP_PROP_FOURCC`` as text (``1196444237.0`` -> ``"MJPG"``)."""
    c = int(code)
    if c <= 0:
        return ""
    return "".join(chr((c >> (8 * k)) & 0xFF) for k in range(4))


def capture_properties(cap: cv2.VideoCapture) -> dict[str, Any]:
    """Width, height, fps, fourcc and backend name of an open capture."""
    try:
        backend = cap.getBackendName()
    except cv2.error:
        backend = "unknown"
    return {
        "width": int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
        "height": int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
        "fps": float(cap.get(cv2.CAP_PROP_FPS)),
        "fourcc": fourcc_text(cap.get(cv2.CAP_PROP_FOURCC)),
        "backend": backend,
    }


def grab_retrieve(
    caps: tuple[cv2.VideoCapture, cv2.VideoCapture],
    *,
    clock: Callable[[], float] = time.monotonic,
    decode: str = "bgr",
    raw: tuple[bool, bool] = (False, False),
    demand: ColourDemand | None = None,
) -> tuple[list[NDArray[np.uint8] | None], list[float], list[float]]:
    """Grab both captures back to back, then retrieve (decode) both.

    ARGUMENTS
        caps: ((left, right) open ``cv2.VideoCapture``)
        clock: (callable returning seconds)
        decode: ("bgr" or "grey" (module docstring))
        raw: (per capture, whether it delivers raw MJPG packets (decoded here to grey))
        demand: (the source's :class:`~stereodist.ycbcr.ColourDemand` or None: grey
            frames from packets carry it; when a target set it, luma and chroma are
            decoded together)

    RETURNED VALUE
        images: ([left, right], each (H, W, 3) uint8 ((H, W) for ``decode="grey"``) or)
            None when that side failed
        t_mid_s: ([left, right] midpoint of each ``grab()`` call on ``clock`` (seconds))
        grab_ms: ([left, right] duration of each ``grab()`` call (milliseconds))
    """
    t0 = clock()
    ok_l = caps[0].grab()
    t1 = clock()
    ok_r = caps[1].grab()
    t2 = clock()
    images: list[NDArray[np.uint8] | None] = []
    for cap, ok, r in zip(caps, (ok_l, ok_r), raw, strict=True):
        img = None
        if ok:
            ok2, img = cap.retrieve()
            if not ok2 or img is None or img.size == 0:
                img = None
            else:
                img = _to_mode(img, decode, r, demand)
        images.append(img)
    return images, [0.5 * (t0 + t1), 0.5 * (t1 + t2)], [(t1 - t0) * 1e3, (t2 - t1) * 1e3]


class CapturePairSource(Source):
    """A stereo source on two already-created ``cv2.VideoCapture`` objects.

    ARGUMENTS
        left, right: (cv2.VideoCapture)
            Captures this source takes ownership of (released on close).
        clock: ({"monotonic", "stream"})
            Where timestamps come from (module docstring).
        finite: (bool)
            True for files: both sides failing to grab is the end of the stream
            (EndOfStreamError). False for devices: it is a lost stream (StreamLostError).
        names: ((str, str))
            What each capture is (device or file), for messages.
        fps: (float or None)
            Frame rate used for ``index / fps`` timestamps when the stream has no clock
            (default: the capture's own ``CAP_PROP_FPS``, else 30).
        kind: (str)
            Backend name reported in ``properties``.
        decode: ({"bgr", "grey", "ycbcr"})
            What ``read()`` delivers (module docstring); :meth:`set_decode` changes it
            before ``open()``.

    NOTES
    One side failing while the other still delivers raises
    :class:`~stereodist.sources.base.SideLostError` naming that side; the pair index
    still advances, so a replayed file keeps its frame numbering.
    """

    def __init__(
        self,
        left: cv2.VideoCapture | None,
        right: cv2.VideoCapture | None,
        *,
        clock: Literal["monotonic", "stream"] = "monotonic",
        finite: bool = False,
        names: tuple[str, str] = ("left capture", "right capture"),
        fps: float | None = None,
        kind: str = "capture",
        decode: str = "bgr",
    ) -> None:
        super().__init__()
        if clock not in ("monotonic", "stream"):
            raise ValueError(f"clock must be 'monotonic' or 'stream', got {clock!r}")
        self.set_decode(decode)
        self._raw = (False, False)
        self._caps: tuple[cv2.VideoCapture, cv2.VideoCapture] | None = (
            (left, right) if left is not None and right is not None else None
        )
        self._clock_kind = clock
        self._finite = finite
        self.names = names
        self._fps_override = fps
        self.kind = kind
        self._ended = [False, False]
        self._grabbed = [0, 0]
        #: set by a target that reads colour from the grey frames (the cup rim on a cup
        #: whose rim has no luma contrast): each packet is then decoded once, luma and
        #: chroma together (module docstring)
        self.colour_demand = ColourDemand()

    def describe(self) -> str:
        return f"{self.kind} source ({self.names[0]}, {self.names[1]})"

    def set_decode(self, decode: str) -> None:
        """``"bgr"``, ``"grey"`` or ``"ycbcr"`` (module docstring); takes effect at
        ``open()``."""
        if decode not in DECODES:
            raise ValueError(f"decode must be one of {DECODES}, got {decode!r}")
        self.decode = decode

    def _switch_to_raw(self, cap: cv2.VideoCapture) -> bool:
        """Ask an MJPG capture for raw packets (grey decoding); False if not possible."""
        if fourcc_text(cap.get(cv2.CAP_PROP_FOURCC)) != "MJPG":
            return False
        try:
            backend = cap.getBackendName()
        except cv2.error:
            return False
        if backend == "FFMPEG":
            return bool(cap.set(cv2.CAP_PROP_FORMAT, -1))
        if backend == "V4L2":
            return bool(cap.set(cv2.CAP_PROP_CONVERT_RGB, 0))
        return False

    @property
    def clock(self) -> Clock:
        return self._clock_kind

    @property
    def is_live(self) -> bool:
        """Devices are live; files (``finite``) are not."""
        return not self._finite

    # -- hooks -----------------------------------------------------------------------
    def _create_captures(self) -> tuple[cv2.VideoCapture, cv2.VideoCapture]:
        """Create the two captures (subclasses opening devices/files override this)."""
        if self._caps is None:
            raise SourceOpenError(f"{self.describe()}: no captures given")
        return self._caps

    def _open(self) -> None:
        caps = self._create_captures()
        for side, cap, name in zip(SIDES, caps, self.names, strict=True):
            if cap is None or not cap.isOpened():
                for c in caps:
                    if c is not None:
                        c.release()
                raise SourceOpenError(f"{self.describe()}: cannot open {side} ({name})")
        self._caps = caps
        self._ended = [False, False]
        self._grabbed = [0, 0]
        self._raw = (False, False)
        if self.decode in ("grey", "ycbcr"):
            self._raw = (self._switch_to_raw(caps[0]), self._switch_to_raw(caps[1]))

    def _close(self) -> None:
        if self._caps is not None:
            for cap in self._caps:
                cap.release()

    def _fps(self) -> float:
        if self._fps_override:
            return float(self._fps_override)
        assert self._caps is not None
        fps = float(self._caps[0].get(cv2.CAP_PROP_FPS))
        return fps if np.isfinite(fps) and fps > 0 else 30.0

    def _stream_time(self, cap: cv2.VideoCapture, frame_number: int) -> float:
        msec = float(cap.get(cv2.CAP_PROP_POS_MSEC))
        # CAP_IMAGES returns -1; a backend without a clock returns 0 for every frame.
        if np.isfinite(msec) and msec >= 0 and (msec > 0 or frame_number == 0):
            return msec / 1000.0
        return frame_number / self._fps()

    def _read(self, index: int) -> FramePair:
        assert self._caps is not None
        caps = self._caps
        # A side that already ended is not grabbed again (a video past its end).
        live = [not e for e in self._ended]
        if not any(live):
            raise self._both_failed(index)
        if all(live):
            images, t_mid, grab_ms = grab_retrieve(
                caps, decode=self.decode, raw=self._raw, demand=self.colour_demand
            )
        else:
            k = live.index(True)
            t0 = time.monotonic()
            ok = caps[k].grab()
            t1 = time.monotonic()
            img = None
            if ok:
                ok2, img = caps[k].retrieve()
                img = img if ok2 and img is not None and img.size else None
                if img is not None:
                    img = _to_mode(img, self.decode, self._raw[k], self.colour_demand)
            images = [None, None]
            images[k] = img
            t_mid, grab_ms = [0.5 * (t0 + t1)] * 2, [(t1 - t0) * 1e3] * 2
        for k in range(2):
            if images[k] is None:
                if self._finite:
                    self._ended[k] = True
            else:
                self._grabbed[k] += 1
        failed = [img is None for img in images]
        if all(failed):
            raise self._both_failed(index)
        if any(failed):
            k = failed.index(True)
            other = 1 - k
            what = "ended" if self._finite else "stopped delivering"
            raise SideLostError(
                f"{self.describe()}: {SIDES[k]} ({self.names[k]}) {what} at pair {index} "
                f"while {SIDES[other]} continues",
                side=SIDES[k],  # type: ignore[arg-type]
                index=index,
            )
        left, right = images
        assert left is not None and right is not None
        meta: dict[str, Any] = {"grab_ms": grab_ms}
        if self._clock_kind == "stream":
            t_left = self._stream_time(caps[0], self._grabbed[0] - 1)
            t_right = self._stream_time(caps[1], self._grabbed[1] - 1)
        else:
            t_left, t_right = t_mid
            # V4L2: the kernel's buffer timestamps (CLOCK_MONOTONIC, ms) of the grabbed frames
            meta["pos_msec"] = [float(c.get(cv2.CAP_PROP_POS_MSEC)) for c in caps]
        return FramePair(
            index=index,
            left=left,
            right=right,
            t_left_s=t_left,
            t_right_s=t_right,
            meta=meta,
        )

    def _both_failed(self, index: int) -> Exception:
        if self._finite:
            return EndOfStreamError(f"{self.describe()}: no more frames after pair {index - 1}")
        return StreamLostError(
            f"{self.describe()}: both cameras stopped delivering at pair {index}"
        )

    def _properties(self) -> dict[str, Any]:
        if self._caps is None or not self._opened:
            return {"names": list(self.names)}
        left, right = (capture_properties(c) for c in self._caps)
        return {
            "width": left["width"],
            "height": left["height"],
            "fps": self._fps() if self._clock_kind == "stream" else left["fps"],
            "backend": left["backend"],
            "clock": self._clock_kind,
            "names": list(self.names),
            "decode": self.decode
            if self.decode != "ycbcr"
            or (all(self._raw) and (ycbcr_available() or simplejpeg_available()))
            else "bgr",  # no planes or luma without raw packets and a decoder for them
            "decoder": decoder(self.decode, raw=all(self._raw)),
            "raw_packets": list(self._raw),
            "left": left,
            "right": right,
        }


def open_file_capture(path: str | Path, *, role: str, api: int = cv2.CAP_ANY) -> cv2.VideoCapture:
    """Open a video file (or an image-sequence pattern) with OpenCV; SourceOpenError if not."""
    p = str(path)
    if "%" not in p and not Path(p).is_file():
        raise SourceOpenError(f"{role} video {p}: no such file")
    cap = cv2.VideoCapture(p, api)
    if not cap.isOpened():
        cap.release()
        raise SourceOpenError(
            f"{role} video {p}: OpenCV cannot open it (not a video it can decode)"
        )
    return cap


def open_file_pair(
    left: str | Path, right: str | Path, *, api: int = cv2.CAP_ANY
) -> tuple[cv2.VideoCapture, cv2.VideoCapture]:
    """Open the left and the right file with :func:`open_file_capture`.

    The left capture is released again when the right one fails (the exception
    propagates), so a failed open leaves nothing open.
    """
    first = open_file_capture(left, role="left", api=api)
    try:
        second = open_file_capture(right, role="right", api=api)
    except Exception:
        first.release()
        raise
    return first, second
