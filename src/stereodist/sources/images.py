"""Two image sequences as a stereo source.

Two kinds of pattern, one per camera:

- a printf pattern such as ``left/frame_%04d.png``: read through OpenCV's
  image-sequence ``VideoCapture`` backend (``CAP_IMAGES``), frames in numeric order;
- a glob pattern such as ``left/*.png``: the matching files in natural order
  (``img_2.png`` before ``img_10.png``; plain sorting for zero-padded names), each read
  with ``cv2.imread``; a directory means every image file in it (by extension).

Timestamps are ``index / fps`` (default 30 fps): image files carry no capture clock.
Files are paired by their position in the sorted lists, so two glob lists of different
lengths (a missing or extra file shifts every pair after it onto the wrong partner) are
refused at ``open()`` with :class:`~stereodist.errors.SourceOpenError` naming both
counts. A printf sequence (whose length is not known in advance) shorter than the
other raises :class:`~stereodist.sources.base.SideLostError` for each extra pair of the
longer one, then :class:`~stereodist.errors.EndOfStreamError`.

SYNOPSIS
    >>> natural_sort(["a_10.png", "a_9.png", "a_1.png"])
    ['a_1.png', 'a_9.png', 'a_10.png']
"""

from __future__ import annotations

import glob
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import EndOfStreamError, SourceOpenError
from stereodist.sources.base import Clock, FramePair, SideLostError, Source
from stereodist.sources.capture import SIDES, CapturePairSource, open_file_pair

_PRINTF = re.compile(r"%0?\d*d")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")


def natural_sort(paths: list[str]) -> list[str]:
    """Sort paths so that runs of digits compare as numbers."""

    def key(p: str) -> list[Any]:
        return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p)]

    return sorted(paths, key=key)


def is_printf_pattern(pattern: str) -> bool:
    """True for OpenCV image-sequence patterns like ``frame_%04d.png``."""
    return bool(_PRINTF.search(Path(pattern).name))


class ImageListPairSource(Source):
    """Two glob patterns (or two explicit lists of files), read with ``cv2.imread``.

    ARGUMENTS
        left, right: (str or list of paths)
            A glob pattern or an explicit list of image files.
        fps: (float)
            Frame rate of the ``index / fps`` timestamps.
    """

    kind = "images"

    def __init__(
        self, left: str | list[str | Path], right: str | list[str | Path], *, fps: float = 30.0
    ) -> None:
        super().__init__()
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self._patterns = (left, right)
        self.fps = float(fps)
        self._files: tuple[list[str], list[str]] = ([], [])
        self._shape: tuple[int, ...] | None = None

    @property
    def clock(self) -> Clock:
        return "stream"  # index / fps: image files carry no capture clock

    @property
    def is_live(self) -> bool:
        return False  # files: every pair measured, no wall-clock deadline

    def describe(self) -> str:
        def name(p: str | list[str | Path]) -> str:
            return p if isinstance(p, str) else f"{len(p)} files"

        return f"images source ({name(self._patterns[0])}, {name(self._patterns[1])})"

    def _open(self) -> None:
        files: list[list[str]] = []
        for side, pat in zip(SIDES, self._patterns, strict=True):
            if isinstance(pat, str) and Path(pat).is_dir():
                found = natural_sort(
                    [str(p) for p in Path(pat).iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS]
                )
                if not found:
                    raise SourceOpenError(f"{side} images {pat!r}: no image file in this folder")
            elif isinstance(pat, str):
                found = natural_sort(glob.glob(pat))
                if not found:
                    raise SourceOpenError(f"{side} images {pat!r}: no file matches")
            else:
                found = [str(p) for p in pat]
                missing = [p for p in found if not Path(p).is_file()]
                if not found or missing:
                    raise SourceOpenError(
                        f"{side} images: {'no files given' if not found else missing[0]}"
                        f"{'' if not found else ': no such file'}"
                    )
            files.append(found)
        if len(files[0]) != len(files[1]):
            raise SourceOpenError(
                f"{self.describe()}: {len(files[0])} left images but {len(files[1])} right "
                "images; pairs are matched by sorted position, so unequal counts mis-pair "
                "every pair after a missing file (remove the extra ones)"
            )
        self._files = (files[0], files[1])
        self._shape = None
        self._size: tuple[int, int] | None = None

    def _close(self) -> None:
        pass

    def _load(self, side: int, k: int) -> NDArray[np.uint8]:
        path = self._files[side][k]
        img = cv2.imread(path, cv2.IMREAD_COLOR)
        if img is None:
            raise SourceOpenError(f"{SIDES[side]} image {path}: cannot be read as an image")
        return img

    def _read(self, index: int) -> FramePair:
        have = [index < len(f) for f in self._files]
        if not any(have):
            raise EndOfStreamError(f"{self.describe()}: no more images after pair {index - 1}")
        if not all(have):
            k = have.index(False)
            raise SideLostError(
                f"{self.describe()}: {SIDES[k]} sequence ended after {len(self._files[k])} "
                f"images at pair {index} while {SIDES[1 - k]} continues",
                side=SIDES[k],  # type: ignore[arg-type]
                index=index,
            )
        left, right = self._load(0, index), self._load(1, index)
        self._size = (int(left.shape[1]), int(left.shape[0]))
        t = index / self.fps
        return FramePair(index=index, left=left, right=right, t_left_s=t, t_right_s=t)

    def _properties(self) -> dict[str, Any]:
        props: dict[str, Any] = {"fps": self.fps, "backend": "imread"}
        if self._opened and self._files[0]:
            if self._size is None:
                img = cv2.imread(self._files[0][0], cv2.IMREAD_COLOR)
                if img is not None:
                    self._size = (int(img.shape[1]), int(img.shape[0]))
            if self._size is not None:
                props.update(width=self._size[0], height=self._size[1])
            props["frame_count"] = [len(f) for f in self._files]
        return props


class ImageSequencePairSource(CapturePairSource):
    """Two printf patterns (``frame_%04d.png``) through OpenCV's ``CAP_IMAGES`` backend."""

    kind = "images"

    def __init__(self, left: str | Path, right: str | Path, *, fps: float = 30.0) -> None:
        super().__init__(
            None,
            None,
            clock="stream",
            finite=True,
            names=(str(left), str(right)),
            fps=fps,
            kind="images",
        )

    def _create_captures(self):
        return open_file_pair(*self.names, api=cv2.CAP_IMAGES)


def image_pair_source(left: str, right: str, *, fps: float = 30.0) -> Source:
    """The right image source for two patterns: printf patterns use ``CAP_IMAGES``,
    anything else is a glob."""
    if is_printf_pattern(left) and is_printf_pattern(right):
        return ImageSequencePairSource(left, right, fps=fps)
    if is_printf_pattern(left) or is_printf_pattern(right):
        raise SourceOpenError(
            f"images: use two printf patterns or two glob patterns, not one of each "
            f"({left!r}, {right!r})"
        )
    return ImageListPairSource(left, right, fps=fps)
