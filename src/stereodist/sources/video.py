"""Two video files as a stereo source, through OpenCV's real ``VideoCapture``.

SYNOPSIS
    >>> from stereodist.sources.video import VideoPairSource
    >>> src = VideoPairSource("left.avi", "right.avi")      # doctest: +SKIP
    >>> with src:                                             # doctest: +SKIP
    ...     pair = src.read()

Timestamps are each file's own clock (``CAP_PROP_POS_MSEC`` of the frame just read,
seconds, 0 for the first frame), so a file written at 30 fps gives ``i / 30``.
With ``realtime=True`` the pairs are delivered at the files' pace (pair ``i`` no earlier
than its timestamp after the first one, :class:`~stereodist.sources.pacing.Pacer`), and
the source declares itself live (the runner then drops a pair only when measuring takes
longer than a frame period, as with cameras); a paced pair's ``latency_ms`` counts the
wait for its due time, as a camera's ``grab()`` waits for its frame.
When one file ends before the other, ``read()`` raises
:class:`~stereodist.sources.base.SideLostError` naming the side that ended, once per
remaining frame of the other file; when both have ended it raises
:class:`~stereodist.errors.EndOfStreamError`.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from stereodist.sources.base import FramePair
from stereodist.sources.capture import CapturePairSource, open_file_pair
from stereodist.sources.pacing import Pacer


class VideoPairSource(CapturePairSource):
    """Two video files (any container/codec OpenCV's FFMPEG backend decodes).

    ARGUMENTS
        left, right: (path)
            The two files.
        fps: (float, optional)
            Overrides the files' frame rate for timestamps when a file has no clock.
        decode: ({"bgr", "grey", "ycbcr"})
            What ``read()`` delivers (:mod:`stereodist.sources.capture`): ``"grey"`` decodes
            only the luma of MJPG files.
        realtime: (bool)
            Deliver the pairs at the files' pace (module docstring); settable before
            ``open()``.
    """

    kind = "video"

    def __init__(
        self,
        left: str | Path,
        right: str | Path,
        *,
        fps: float | None = None,
        decode: str = "bgr",
        realtime: bool = False,
    ) -> None:
        super().__init__(
            None,
            None,
            clock="stream",
            finite=True,
            names=(str(left), str(right)),
            fps=fps,
            kind="video",
            decode=decode,
        )
        self.paths = (Path(left), Path(right))
        self.realtime = bool(realtime)
        self._pacer = Pacer()

    @property
    def is_live(self) -> bool:
        """Live only when paced (``realtime``); read as fast as it goes, a file is not."""
        return self.realtime

    def _open(self) -> None:
        self._pacer.reset()
        super()._open()

    def _read(self, index: int) -> FramePair:
        pair = super()._read(index)
        if self.realtime:
            self._pacer.wait(pair.t_left_s)
        return pair

    def _create_captures(self) -> tuple[cv2.VideoCapture, cv2.VideoCapture]:
        return open_file_pair(*self.paths)

    def _properties(self) -> dict:
        props = super()._properties()
        if self._caps is not None and self._opened:
            props["frame_count"] = [int(c.get(cv2.CAP_PROP_FRAME_COUNT)) for c in self._caps]
        return props
