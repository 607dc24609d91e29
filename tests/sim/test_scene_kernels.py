"""The texture kernel (sim/scene_kernels.py) against numpy's bilinear lookup, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.sim.scene import Texture


def _reference(img, extent, uv):
    """The bilinear lookup in numpy: texel (i, j) centred at integer coordinates, edge
    texels clamped, float64 coordinates and float32 weights (what the kernel computes)."""
    x0, y0, x1, y1 = extent
    h, w = img.shape[:2]
    x = np.clip((uv[:, 0] - x0) * (w / (x1 - x0)) - 0.5, 0.0, w - 1.000001)
    y = np.clip((uv[:, 1] - y0) * (h / (y1 - y0)) - 0.5, 0.0, h - 1.000001)
    i, j = x.astype(np.intp), y.astype(np.intp)
    fx = (x - i).astype(np.float32)[:, None]
    fy = (y - j).astype(np.float32)[:, None]
    top = img[j, i] * (1 - fx) + img[j, i + 1] * fx
    bot = img[j + 1, i] * (1 - fx) + img[j + 1, i + 1] * fx
    return top * (1 - fy) + bot * fy


@pytest.mark.parametrize("channels", [1, 3])
def test_the_kernel_is_numpys_lookup_bit_for_bit(channels):
    """Random texels, points inside, on the edges and far outside the extent (clamped):
    the same float32 values exactly, (N,) for one channel, (N, 3) for three."""
    rng = np.random.default_rng(channels)
    img = rng.uniform(0, 255, (37, 53, channels)).astype(np.float32)
    extent = (-12.5, 3.0, 40.0, 31.25)
    uv = np.column_stack([rng.uniform(-30, 60, 5000), rng.uniform(-10, 45, 5000)])
    uv[:4] = [[-12.5, 3.0], [40.0, 31.25], [-12.5, 31.25], [40.0, 3.0]]
    want = _reference(img, extent, uv)
    got = Texture(img if channels == 3 else img[:, :, 0], extent)(uv)
    assert got.dtype == np.float32
    if channels == 1:
        assert got.shape == (5000,) and np.array_equal(got, want[:, 0])
    else:
        assert got.shape == (5000, 3) and np.array_equal(got, want)
    # a float32 query is looked up in float64 (numpy's float32 arithmetic clamped
    # x to w - 1 exactly, one texel past the edge: an IndexError)
    uv32 = uv.astype(np.float32)
    got32 = Texture(img if channels == 3 else img[:, :, 0], extent)(uv32)
    want32 = _reference(img, extent, uv32.astype(np.float64))
    assert np.array_equal(got32, want32[:, 0] if channels == 1 else want32)
