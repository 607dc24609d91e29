"""open_source: the --source spec grammar."""

from __future__ import annotations

import pytest

from stereodist.errors import InputError
from stereodist.sources import open_source, split_items
from stereodist.sources.images import ImageListPairSource
from stereodist.sources.sbs import SideBySideUsbSource
from stereodist.sources.usb import UsbStereoSource
from stereodist.sources.video import VideoPairSource


def test_each_kind_builds_its_source():
    usb = open_source("usb:2,/dev/video5")
    assert isinstance(usb, UsbStereoSource) and usb.devices == (2, "/dev/video5")
    assert isinstance(open_source("sbs:0"), SideBySideUsbSource)
    v = open_source("video:a.avi, 'b c.avi'")
    assert isinstance(v, VideoPairSource) and v.names == ("a.avi", "b c.avi")
    im = open_source("images:'L/*.png','R/*.png'")
    assert isinstance(im, ImageListPairSource)
    assert not v.is_open  # built, not opened


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("video:a.avi", "video: needs two items"),
        ("video:a.avi,b.avi,c.avi", "got 3"),
        ("usb:0,", "empty item"),
        ("sbs:", "sbs needs"),
        ("images:'L/*.png", "unbalanced quote"),
        ("camera:0", "unknown source kind 'camera'"),
        ("mcap:", "mcap needs"),
        ("sim:fps", "KEY=VALUE"),
    ],
)
def test_malformed_specs_are_one_line_input_errors(spec, match):
    with pytest.raises(InputError, match=match) as info:
        open_source(spec)
    assert "\n" not in str(info.value)


def test_unknown_option_is_an_input_error():
    with pytest.raises(InputError, match="no option 'speed'"):
        open_source("video:a.avi,b.avi", speed=3)


def test_split_items():
    assert split_items("a,b") == ["a", "b"]
    assert split_items("'x,y',\"z\"") == ["x,y", "z"]
