"""FramePair: validation, skew, content digests."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.sources import FramePair, frame_digest


def test_skew_time_and_digests():
    rng = np.random.default_rng(3)
    a = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    b = a.copy()
    p = FramePair(index=4, left=a, right=b, t_left_s=10.0, t_right_s=10.0042)
    assert p.skew_s == pytest.approx(0.0042) and p.t_s == pytest.approx(10.0021)
    assert p.image_size == (64, 48)
    # equal content, equal digest; one changed pixel changes it
    assert p.left_hash == p.right_hash == frame_digest(a.copy())
    b[47, 63, 2] ^= 1
    assert frame_digest(b) != p.left_hash
    # the digest is computed once and cached on the (frozen) pair
    assert p.__dict__["left_hash"] == p.left_hash
    # shape is part of the digest
    assert frame_digest(np.zeros((2, 6), np.uint8)) != frame_digest(np.zeros((3, 4), np.uint8))


@pytest.mark.parametrize(
    ("left", "right", "t", "match"),
    [
        (np.zeros((4, 4, 3), np.float32), np.zeros((4, 4, 3), np.uint8), 0.0, "uint8"),
        (np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8), 0.0, "differ in size"),
        (np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4, 3), np.uint8), float("nan"), "finite"),
    ],
)
def test_invalid_pairs(left, right, t, match):
    with pytest.raises(InputError, match=match):
        FramePair(index=0, left=left, right=right, t_left_s=t, t_right_s=0.0)


def test_frozen():
    img = np.zeros((4, 4, 3), np.uint8)
    p = FramePair(index=0, left=img, right=img, t_left_s=0.0, t_right_s=0.0)
    with pytest.raises(AttributeError):
        p.index = 3  # type: ignore[misc]
