"""The capture contract: one synchronised stereo frame pair, and the source that delivers it.

Every capture backend (two USB cameras, one side-by-side device, two video files, two
image sequences, an MCAP recording, the simulator) is a :class:`Source`. A source
delivers :class:`FramePair` objects with per-camera timestamps; it fails with one of
three exception kinds, so the live pipeline can react to each:

- :class:`~stereodist.errors.SourceOpenError`: the source cannot be opened (no device,
  missing file, unreadable format). Raised by ``open()``.
- :class:`~stereodist.errors.StreamLostError`: the source was open and stopped
  delivering. When only one camera stopped, the exception is a :class:`SideLostError`
  whose ``side`` is ``"left"`` or ``"right"``; reading again is allowed and tries
  again (a finite source then keeps consuming the side that still delivers, so one
  ``SideLostError`` is raised per pair period until both sides are exhausted).
- :class:`~stereodist.errors.EndOfStreamError`: a finite source has no more frames on
  either side. Iterating a source stops there.

SYNOPSIS
    >>> import numpy as np
    >>> img = np.zeros((480, 640, 3), np.uint8)
    >>> pair = FramePair(index=0, left=img, right=img, t_left_s=1.0, t_right_s=1.002)
    >>> round(pair.skew_s * 1000, 3)
    2.0
    >>> pair.left_hash == pair.right_hash
    True

Timestamps are seconds: ``time.monotonic()`` for live cameras, the file's own clock
(``CAP_PROP_POS_MSEC``) or ``index / fps`` for files, the simulated clock for the
simulator. Only differences between timestamps of one source are meaningful.
"""

from __future__ import annotations

import zlib
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property
from types import TracebackType
from typing import Any, Literal, Self

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import EndOfStreamError, InputError, StreamLostError

Side = Literal["left", "right"]
#: Where a source's timestamps come from (``Source.clock``).
Clock = Literal["monotonic", "stream", "sim", "recorded"]

__all__ = [
    "Clock",
    "FramePair",
    "SideLostError",
    "Source",
    "frame_digest",
]


def frame_digest(image: NDArray[np.uint8]) -> str:
    """A cheap content digest of a whole image (CRC-32 of every byte, plus the shape).

    Two decodes of the same frame give the same digest; any changed pixel changes it
    (with overwhelming probability). ~0.25 ms for a 640x480 BGR frame.

    ARGUMENTS
        image: (ndarray of shape (H, W) or (H, W, 3), uint8)

    RETURNED VALUE
        str
            ``"HxWxC-xxxxxxxx"`` (CRC-32 in hex).
    """
    arr = np.ascontiguousarray(image)
    shape = "x".join(str(s) for s in arr.shape)
    buf = memoryview(arr).cast("B")  # type: ignore[arg-type]  # numpy's stubs: no __buffer__
    return f"{shape}-{zlib.crc32(buf):08x}"


class SideLostError(StreamLostError):
    """One camera of a stereo source stopped delivering while the other still does.

    ATTRIBUTES
        side: ({"left", "right"})
            The camera that stopped.
        index: (int)
            The index the pair would have had.
    """

    def __init__(self, message: str, *, side: Side, index: int) -> None:
        super().__init__(message)
        self.side: Side = side
        self.index = index


@dataclass(frozen=True, eq=False)
class FramePair:
    """One synchronised stereo pair as a source delivered it.

    ATTRIBUTES
        index: (int)
            Position in the stream, from 0, counting delivered pairs.
        left, right: (ndarray of shape (H, W, 3), uint8)
            BGR images as OpenCV delivers them.
        t_left_s, t_right_s: (float)
            Capture time of each image, seconds (the source's clock: ``time.monotonic()``
            for live cameras, the file's clock for files, the simulated clock for the sim).
        truth: (dict or None)
            Simulator ground truth for this pair (see ``stereodist.sim.animated``), else None.
        meta: (dict)
            Backend-specific extras (e.g. ``grab_ms`` durations for USB), never needed to
            measure.

    NOTES
    ``left_hash`` / ``right_hash`` are content digests (:func:`frame_digest`),
    computed lazily on first access and cached: a camera that repeats a frozen frame
    gives the same digest twice in a row.
    """

    index: int
    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    t_left_s: float
    t_right_s: float
    truth: dict[str, Any] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for side in ("left", "right"):
            img = getattr(self, side)
            if not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim not in (2, 3):
                raise InputError(
                    f"FramePair {self.index}: {side} image must be a (H, W[, 3]) uint8 array, "
                    f"got {type(img).__name__} {getattr(img, 'shape', '')} "
                    f"{getattr(img, 'dtype', '')}"
                )
        if self.left.shape != self.right.shape:
            raise InputError(
                f"FramePair {self.index}: left {self.left.shape} and right {self.right.shape} "
                "images differ in size"
            )
        if not (np.isfinite(self.t_left_s) and np.isfinite(self.t_right_s)):
            raise InputError(f"FramePair {self.index}: timestamps must be finite")

    @property
    def skew_s(self) -> float:
        """``t_right_s - t_left_s`` (seconds): the measured left/right capture skew."""
        return float(self.t_right_s - self.t_left_s)

    @property
    def t_s(self) -> float:
        """The pair's capture time: the mean of both timestamps (seconds)."""
        return 0.5 * (float(self.t_left_s) + float(self.t_right_s))

    @cached_property
    def left_hash(self) -> str:
        """Content digest of the left image (:func:`frame_digest`)."""
        return frame_digest(self.left)

    @cached_property
    def right_hash(self) -> str:
        """Content digest of the right image (:func:`frame_digest`)."""
        return frame_digest(self.right)

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` of the left image."""
        return int(self.left.shape[1]), int(self.left.shape[0])


class Source(ABC):
    """A stereo capture source: ``open()``, ``read()``, ``close()``, ``properties``.

    Use it as a context manager (opens on enter, closes on exit) and iterate it to get
    pairs until the end of a finite stream::

        with open_source("video:L.avi,R.avi") as src:
            for pair in src:
                ...

    Subclasses implement :meth:`_open`, :meth:`_read` (returning the pair without
    its index, which this base class assigns) and :meth:`_close`.
    """

    #: short name of the backend ("usb", "sbs", "video", "images", "mcap", "sim")
    kind: str = "source"

    # -- what the source is, for the live runner (each backend declares its own) ------
    @property
    def clock(self) -> Clock:
        """Where the timestamps come from: ``"monotonic"`` (``time.monotonic()`` at
        capture: latency is counted from capture), ``"stream"`` (a file's own clock or
        ``index / fps``), ``"sim"`` (the simulated clock), ``"recorded"`` (the clock of
        the run an MCAP file recorded). Default ``"stream"``."""
        return "stream"

    @property
    def is_live(self) -> bool:
        """True when frames keep coming whether or not they are taken (a camera, the
        real-time simulator): the live runner then drops stale pairs by default (latest
        frame). False (the default) for files and recordings: every pair is measured."""
        return False

    @property
    def has_deadline(self) -> bool:
        """True when a pair not arriving within the watchdog's wall-clock timeout is a
        fault: by default, exactly when the source is live (``is_live``: a camera, the
        simulator paced to real time). Files and recordings are read as fast as the
        machine goes, so a wall-clock deadline there measures the machine's load, not
        the rig: a replay gives the same states on a busy and on a quiet machine.
        A backend that does not declare ``is_live`` at all keeps the watchdog (an
        undeclared camera must not lose it)."""
        if type(self).is_live is Source.is_live:
            return True
        return bool(self.is_live)

    def __init__(self) -> None:
        self._opened = False
        self._next_index = 0

    # -- public contract -------------------------------------------------------------
    def open(self) -> Self:
        """Open the source (idempotent). Raises SourceOpenError. Returns ``self``."""
        if not self._opened:
            self._open()
            self._opened = True
            self._next_index = 0
        return self

    def read(self) -> FramePair:
        """Read the next synchronised pair.

        RAISES
            SideLostError (a StreamLostError)
                One camera stopped delivering; the other still does.
            StreamLostError
                Both cameras stopped (a live device), or the source failed while open.
            EndOfStreamError
                A finite source has no more frames.
        """
        if not self._opened:
            raise StreamLostError(f"{self.describe()}: read() before open() or after close()")
        index = self._next_index
        try:
            pair = self._read(index)
        except SideLostError:
            self._next_index += 1  # a pair period has passed on the side that delivers
            raise
        self._next_index += 1
        return pair

    def close(self) -> None:
        """Release devices and files (idempotent)."""
        if self._opened:
            self._opened = False
            self._close()

    @property
    def is_open(self) -> bool:
        return self._opened

    def set_decode(self, decode: str) -> None:  # noqa: B027 (optional hook)
        """Ask for frames decoded as ``decode`` (``"bgr"``, ``"grey"`` or ``"ycbcr"``:
        :mod:`stereodist.sources.capture`), before :meth:`open`. A source that decodes
        one way only (the simulator, image files, a recording) keeps delivering BGR:
        the default does nothing (the pipeline accepts BGR whatever its targets need)."""

    @property
    def properties(self) -> dict[str, Any]:
        """What the source is: at least ``kind``, ``width``, ``height``, ``fps``,
        ``backend``; plus backend specifics (e.g. which camera controls stuck)."""
        return {"kind": self.kind, **self._properties()}

    def describe(self) -> str:
        """One-line human description used in error messages."""
        return self.kind

    # -- context manager and iteration ----------------------------------------------
    def __enter__(self) -> Self:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __iter__(self) -> Iterator[FramePair]:
        """Yield pairs until EndOfStreamError; StreamLostError propagates."""
        self.open()
        while True:
            try:
                yield self.read()
            except EndOfStreamError:
                return

    # -- for subclasses ----------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _read(self, index: int) -> FramePair: ...

    @abstractmethod
    def _close(self) -> None: ...

    def _properties(self) -> dict[str, Any]:
        return {}
