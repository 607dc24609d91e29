"""USB stereo source: the real V4L2 open failure, and the grab/retrieve path on real captures.

No camera on the build machine: opening a device is tested for its failure (a real
``cv2.VideoCapture(index, CAP_V4L2)`` on an index with no device), and the shared
grab-then-retrieve reading code runs on two real ``cv2.VideoCapture`` objects opened on
video files (the same code path, minus the V4L2 controls).
"""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from stereodist.errors import SourceOpenError, StreamLostError
from stereodist.sources import SideLostError, open_source
from stereodist.sources.capture import CapturePairSource
from stereodist.sources.usb import UsbStereoSource, configure_v4l2


def _free_index() -> int:
    for i in range(60, 100):
        import os

        if not os.path.exists(f"/dev/video{i}"):
            return i
    pytest.skip("every /dev/video60..99 exists")


def test_missing_device_is_a_clear_source_open_error():
    i = _free_index()
    src = open_source(f"usb:{i},{i + 1}", fps=15)
    assert isinstance(src, UsbStereoSource)
    with pytest.raises(SourceOpenError) as info:
        src.open()
    msg = str(info.value)
    assert f"left USB camera {i}" in msg and f"/dev/video{i} does not exist" in msg
    assert not src.is_open


def test_same_device_twice_is_refused():
    with pytest.raises(SourceOpenError, match="same device"):
        UsbStereoSource(0, 0)


def test_grab_retrieve_on_real_captures_measures_skew(video_pair, decode):
    left, right, *_ = video_pair
    ref_l, ref_r = decode(left), decode(right)
    before = time.monotonic()
    src = CapturePairSource(cv2.VideoCapture(str(left)), cv2.VideoCapture(str(right)))
    with src:
        pairs = [src.read() for _ in range(12)]
        with pytest.raises(StreamLostError, match="both cameras stopped"):
            src.read()  # a device that stops is a lost stream, not an end
    after = time.monotonic()
    for i, p in enumerate(pairs):
        np.testing.assert_array_equal(p.left, ref_l[i])
        np.testing.assert_array_equal(p.right, ref_r[i])
        # monotonic clock around each grab: inside the run, left grabbed first
        assert before <= p.t_left_s < p.t_right_s <= after
        # the skew is the gap between the grab midpoints: half of each grab's duration
        gl, gr = p.meta["grab_ms"]
        assert p.skew_s * 1e3 == pytest.approx(0.5 * (gl + gr), rel=1e-6)
        # on files POS_MSEC is the file clock: frame i at i/30 s in both
        np.testing.assert_allclose(p.meta["pos_msec"], [i * 1000 / 30] * 2, atol=1e-6)
    t = np.array([p.t_left_s for p in pairs])
    assert np.all(np.diff(t) > 0)


def test_one_capture_stopping_names_the_side(tmp_path, frames_factory, avi_factory):
    left = avi_factory(tmp_path / "l.avi", frames_factory(3, seed=7))
    right = avi_factory(tmp_path / "r.avi", frames_factory(5, seed=8))
    src = CapturePairSource(
        cv2.VideoCapture(str(left)), cv2.VideoCapture(str(right)), names=("cam0", "cam1")
    )
    with src:
        for _ in range(3):
            src.read()
        with pytest.raises(SideLostError) as info:
            src.read()
    assert info.value.side == "left" and "cam0" in str(info.value)
    assert "stopped delivering" in str(info.value)


def test_controls_are_read_back_and_reported(video_pair):
    left, *_ = video_pair
    cap = cv2.VideoCapture(str(left))
    controls = configure_v4l2(cap, width=320, height=240, fps=15)
    cap.release()
    # a file ignores every control: each one is reported as not applied, with its readback
    assert set(controls) >= {"fourcc", "width", "height", "fps", "auto_exposure", "autofocus"}
    assert controls["width"]["actual"] == 640 and not controls["width"]["ok"]
    assert controls["fourcc"]["actual"] == "MJPG" and controls["fourcc"]["ok"]
