"""Side-by-side source on a real 1280x480 MJPG video file."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import EndOfStreamError, SourceOpenError, StreamLostError
from stereodist.sources import open_source
from stereodist.sources.sbs import (
    SideBySideCaptureSource,
    SideBySideUsbSource,
    SideBySideVideoSource,
)


@pytest.fixture
def sbs_video(tmp_path, frames_factory, avi_factory, decode):
    fl, fr = frames_factory(5, seed=9), frames_factory(5, seed=10)
    frames = [np.hstack([a, b]) for a, b in zip(fl, fr, strict=True)]
    path = avi_factory(tmp_path / "sbs.avi", frames)
    return path, decode(path)


def test_splits_into_two_halves(sbs_video):
    path, ref = sbs_video
    src = open_source(f"sbs:{path}")
    assert isinstance(src, SideBySideVideoSource)
    with src:
        pairs = list(src)
        props = src.properties
    assert len(pairs) == 5
    for i, p in enumerate(pairs):
        assert p.left.shape == p.right.shape == (480, 640, 3)
        assert p.left.flags.c_contiguous and p.right.flags.c_contiguous
        np.testing.assert_array_equal(p.left, ref[i][:, :640])
        np.testing.assert_array_equal(p.right, ref[i][:, 640:])
        assert p.skew_s == 0.0 and p.t_left_s == pytest.approx(i / 30.0)
    assert props["width"] == 640 and props["frame_width"] == 1280


def test_device_capture_path_stops_as_lost_stream(sbs_video):
    path, ref = sbs_video
    with SideBySideCaptureSource(cv2.VideoCapture(str(path))) as src:
        for i in range(5):
            np.testing.assert_array_equal(src.read().right, ref[i][:, 640:])
        with pytest.raises(StreamLostError, match="stopped delivering"):
            src.read()
    with SideBySideCaptureSource(cv2.VideoCapture(str(path)), finite=True) as src:
        for _ in range(5):
            src.read()
        with pytest.raises(EndOfStreamError):
            src.read()


def test_missing_device():
    import os

    i = next(k for k in range(60, 100) if not os.path.exists(f"/dev/video{k}"))
    with pytest.raises(SourceOpenError, match=f"/dev/video{i} does not exist"):
        SideBySideUsbSource(i).open()
