"""Image-sequence sources on real PNG files: glob lists (imread) and printf patterns (CAP_IMAGES)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import EndOfStreamError, SourceOpenError
from stereodist.sources import SideLostError, open_source
from stereodist.sources.images import (
    ImageListPairSource,
    ImageSequencePairSource,
    natural_sort,
)


@pytest.fixture
def png_dirs(tmp_path, frames_factory):
    fl, fr = frames_factory(7, seed=5, size=(320, 240)), frames_factory(7, seed=6, size=(320, 240))
    for side, frames in (("L", fl), ("R", fr)):
        (tmp_path / side).mkdir()
        for i, f in enumerate(frames):
            # unpadded names: natural order differs from plain sorting after 9
            cv2.imwrite(str(tmp_path / side / f"img_{i * 2}.png"), f)
            cv2.imwrite(str(tmp_path / side / f"frame_{i:04d}.png"), f)
    return tmp_path, fl, fr


def test_glob_patterns_in_natural_order_lossless(png_dirs):
    d, fl, fr = png_dirs
    src = open_source(f"images:'{d}/L/img_*.png','{d}/R/img_*.png'", fps=10.0)
    assert isinstance(src, ImageListPairSource)
    with src:
        pairs = list(src)
        props = src.properties
    assert len(pairs) == 7
    for i, p in enumerate(pairs):
        # PNG is lossless: the exact frames, in numeric (not lexical) order
        np.testing.assert_array_equal(p.left, fl[i])
        np.testing.assert_array_equal(p.right, fr[i])
        assert p.t_left_s == p.t_right_s == pytest.approx(i / 10.0)
    assert props["frame_count"] == [7, 7] and props["width"] == 320


def test_a_folder_means_its_image_files(tmp_path, frames_factory):
    for side in ("L", "R"):
        (tmp_path / side).mkdir()
        for i, f in enumerate(frames_factory(3, seed=11, size=(64, 48))):
            cv2.imwrite(str(tmp_path / side / f"{i}.png"), f)
        (tmp_path / side / "notes.txt").write_text("not an image")
    with open_source(f"images:{tmp_path}/L,{tmp_path}/R") as src:
        assert len(list(src)) == 3
        assert src.properties["width"] == 64


def test_printf_patterns_use_opencv_image_sequence_backend(png_dirs):
    d, fl, fr = png_dirs
    src = open_source(f"images:{d}/L/frame_%04d.png,{d}/R/frame_%04d.png")
    assert isinstance(src, ImageSequencePairSource)
    with src:
        pairs = list(src)
        assert src.properties["backend"] == "CV_IMAGES"
    assert len(pairs) == 7
    for i, p in enumerate(pairs):
        np.testing.assert_array_equal(p.left, fl[i])
        np.testing.assert_array_equal(p.right, fr[i])
        # no clock in an image sequence: index / fps (default 30)
        assert p.t_left_s == pytest.approx(i / 30.0)


def test_unequal_glob_lists_are_refused_at_open(png_dirs):
    # issue 11: 5 left and 3 right images gave "3 pairs ... INVALID 5"; pairs are matched
    # by position, so a missing file mis-pairs everything after it: refuse, naming both
    d, _, _ = png_dirs
    for k in (2, 6, 10):
        (d / "R" / f"img_{k}.png").unlink()  # right now has 4 images, left 7
    with pytest.raises(SourceOpenError, match="7 left images but 4 right images"):
        ImageListPairSource(f"{d}/L/img_*.png", f"{d}/R/img_*.png").open()


def test_shorter_printf_sequence_is_a_side_lost_then_end(png_dirs):
    d, _, _ = png_dirs
    (d / "R" / "frame_0006.png").unlink()  # right now has 6 images
    lost = []
    with ImageSequencePairSource(f"{d}/L/frame_%04d.png", f"{d}/R/frame_%04d.png") as src:
        n = 0
        while True:
            try:
                src.read()
                n += 1
            except SideLostError as exc:
                lost.append(exc)
            except EndOfStreamError:
                break
    assert n == 6
    assert [(e.side, e.index) for e in lost] == [("right", 6)]


def test_no_match_and_mixed_patterns_are_errors(png_dirs):
    d, _, _ = png_dirs
    with pytest.raises(SourceOpenError, match=r"right images .*nothing_"):
        ImageListPairSource(f"{d}/L/img_*.png", f"{d}/R/nothing_*.png").open()
    from stereodist.errors import InputError

    with pytest.raises(InputError, match="not one of each"):
        open_source(f"images:{d}/L/frame_%04d.png,{d}/R/*.png")


def test_unreadable_image_names_the_file(tmp_path):
    (tmp_path / "a.png").write_bytes(b"garbage")
    cv2.imwrite(str(tmp_path / "b.png"), np.zeros((4, 4, 3), np.uint8))
    with ImageListPairSource([tmp_path / "a.png"], [tmp_path / "b.png"]) as src:
        with pytest.raises(SourceOpenError, match=r"a\.png: cannot be read"):
            src.read()


def test_natural_sort():
    assert natural_sort(["x10.png", "x2.png", "x1.png"]) == ["x1.png", "x2.png", "x10.png"]
