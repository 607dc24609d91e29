"""PlayedPairs (decoded pairs played from memory at a fixed rate) and decode_video_pairs,
on real MJPG videos written with OpenCV."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from stereodist.errors import EndOfStreamError, SourceOpenError
from stereodist.sources.memory import PlayedPairs, decode_video_pairs


def _frames(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.full((48, 64, 3), 10 * k, np.uint8), np.full((48, 64, 3), 10 * k + 5, np.uint8))
            for k in range(n)]  # fmt: skip


def test_plays_in_order_looped_at_its_rate() -> None:
    src = PlayedPairs(_frames(3), fps=50.0, order=[2, 0])
    with src:
        t0 = time.monotonic()
        pairs = [src.read() for _ in range(5)]
        took = time.monotonic() - t0
    assert [int(p.left[0, 0, 0]) for p in pairs] == [20, 0, 20, 0, 20]
    assert [int(p.right[0, 0, 0]) for p in pairs] == [25, 5, 25, 5, 25]
    # pair i is stamped t0 + i / fps and not read before that
    dt = np.diff([p.t_left_s for p in pairs])
    np.testing.assert_allclose(dt, 0.02, rtol=0, atol=1e-9)
    assert took >= 4 * 0.02 - 1e-3
    assert src.properties["width"] == 64 and src.properties["height"] == 48
    assert src.is_live and src.clock == "monotonic"


def test_freeze_repeats_the_left_image_and_stop_ends() -> None:
    src = PlayedPairs(_frames(4), fps=1000.0)
    with src:
        first = src.read()
        src.freeze.set()
        frozen = [src.read() for _ in range(2)]
        src.freeze.clear()
        thawed = src.read()
        src.stop.set()
        with pytest.raises(EndOfStreamError):
            src.read()
    assert all(p.left is first.left for p in frozen)
    assert [int(p.right[0, 0, 0]) for p in frozen] == [15, 25]  # the right one plays on
    assert int(thawed.left[0, 0, 0]) == 30


def test_decode_video_pairs(tmp_path) -> None:
    frames = _frames(5)
    for side, k in (("left", 0), ("right", 1)):
        vw = cv2.VideoWriter(
            str(tmp_path / f"{side}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 15, (64, 48)
        )
        for f in frames[: 5 - k]:  # the right video is one frame shorter
            vw.write(f[k])
        vw.release()
    got = decode_video_pairs(tmp_path / "left.avi", tmp_path / "right.avi")
    assert len(got) == 4  # up to the shorter video's end
    for (l0, r0), (l1, r1) in zip(got, frames, strict=False):
        assert np.abs(l0.astype(int) - l1).max() <= 3 and np.abs(r0.astype(int) - r1).max() <= 3
    with pytest.raises(SourceOpenError, match=r"nope\.avi"):
        decode_video_pairs(tmp_path / "nope.avi", tmp_path / "right.avi")
