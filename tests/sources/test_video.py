"""VideoPairSource on real MJPG files written with cv2.VideoWriter."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import EndOfStreamError, SourceOpenError, StreamLostError
from stereodist.sources import SideLostError, open_source
from stereodist.sources.video import VideoPairSource


def test_reads_every_frame_identically_to_an_independent_decode(video_pair, decode):
    left, right, fl, _fr = video_pair
    ref_l, ref_r = decode(left), decode(right)
    with VideoPairSource(left, right) as src:
        pairs = list(src)
    assert len(pairs) == len(ref_l) == 12
    for i, p in enumerate(pairs):
        assert p.index == i
        # same decoder, same bytes: bit-identical to an independent decode
        np.testing.assert_array_equal(p.left, ref_l[i])
        np.testing.assert_array_equal(p.right, ref_r[i])
        # and it is frame i, not a neighbour: MJPG is lossy, so compare distances
        near = range(max(0, i - 1), min(len(fl), i + 2))
        d = {k: cv2.absdiff(p.left, fl[k]).mean() for k in near}
        assert min(d, key=d.get) == i


def test_timestamps_are_the_file_clock(video_pair):
    left, right, *_ = video_pair
    with VideoPairSource(left, right) as src:
        pairs = list(src)
        props = src.properties
    # written at 30 fps: frame i is at i/30 s (POS_MSEC is exact to float rounding)
    t = np.array([p.t_left_s for p in pairs])
    np.testing.assert_allclose(t, np.arange(12) / 30.0, atol=1e-9)
    assert all(p.skew_s == pytest.approx(0.0, abs=1e-9) for p in pairs)
    assert props["width"] == 640 and props["height"] == 480
    assert props["fps"] == pytest.approx(30.0)
    assert props["frame_count"] == [12, 12]
    assert props["backend"] == "FFMPEG"


def test_one_video_ending_early_names_the_side_then_ends(tmp_path, frames_factory, avi_factory):
    left = avi_factory(tmp_path / "l.avi", frames_factory(10, seed=3))
    right = avi_factory(tmp_path / "r.avi", frames_factory(6, seed=4))
    src = open_source(f"video:{left},{right}")
    good, lost = [], []
    with src:
        while True:
            try:
                good.append(src.read())
            except SideLostError as exc:
                lost.append(exc)
            except EndOfStreamError:
                break
    assert [p.index for p in good] == list(range(6))
    # one SideLostError per remaining left frame, each naming the right side
    assert len(lost) == 4
    assert all(e.side == "right" and isinstance(e, StreamLostError) for e in lost)
    assert [e.index for e in lost] == [6, 7, 8, 9]
    assert "right" in str(lost[0]) and "r.avi" in str(lost[0])


def test_iteration_stops_at_end_and_read_after_end_keeps_raising(video_pair):
    left, right, *_ = video_pair
    src = VideoPairSource(left, right).open()
    assert len(list(src)) == 12
    with pytest.raises(EndOfStreamError):
        src.read()
    src.close()
    with pytest.raises(StreamLostError, match="before open"):
        src.read()


def test_missing_or_bad_file_is_a_source_open_error(tmp_path, video_pair):
    left, *_ = video_pair
    with pytest.raises(SourceOpenError, match=r"right video .*nope\.avi: no such file"):
        VideoPairSource(left, tmp_path / "nope.avi").open()
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video at all" * 10)
    with pytest.raises(SourceOpenError, match=r"junk\.avi"):
        VideoPairSource(junk, left).open()
