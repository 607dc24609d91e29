"""Measurement targets located in raw images: red circles (``circles``), markers and
tracked points (live system). Each finder works on one raw BGR image and returns
subpixel image positions; matching and triangulation use the rig."""

from stereodist.targets import (
    face_mouth,  # noqa: F401  (registers ``face-mouth``)
    fixed,  # noqa: F401  (registers ``fixed``)
)
