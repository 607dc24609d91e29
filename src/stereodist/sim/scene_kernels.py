"""Compiled kernels of the simulator's scene textures (:mod:`stereodist.jit`).

A photo-textured face seen at 90 mm is sampled a few million times per rendered pair
(every supersample of every ray that hits it); as numpy's fancy indexing, the four
gathers of :class:`~stereodist.sim.scene.Texture` and their temporaries were a third
of such a render. This is the same bilinear lookup in one pass, with the same
arithmetic in the same order (float64 texel coordinates, float32 weights and blend),
so the rendered images are the same bit for bit (tests/sim/test_scene_kernels.py).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import kernel

__all__ = ["bilinear"]


@kernel
def bilinear(
    img: NDArray, uv: NDArray, x0: float, y0: float, sx: float, sy: float
) -> NDArray:  # pragma: no cover - compiled
    """Bilinear samples of ``img`` (H, W, C) float32 at ``uv`` (N, 2) float64 mm: (N, C)
    float32. Texel (i, j) covers [i, i+1) / sx mm from ``x0`` (its centre at integer
    coordinate i); coordinates are clamped to the texture's edge texels."""
    h, w, nc = img.shape
    n = uv.shape[0]
    out = np.empty((n, nc), np.float32)
    one = np.float32(1.0)
    for k in range(n):
        x = (uv[k, 0] - x0) * sx - 0.5
        y = (uv[k, 1] - y0) * sy - 0.5
        x = min(max(x, 0.0), w - 1.000001)
        y = min(max(y, 0.0), h - 1.000001)
        i = int(x)
        j = int(y)
        fx = np.float32(x - i)
        fy = np.float32(y - j)
        for c in range(nc):
            top = img[j, i, c] * (one - fx) + img[j, i + 1, c] * fx
            bot = img[j + 1, i, c] * (one - fx) + img[j + 1, i + 1, c] * fx
            out[k, c] = top * (one - fy) + bot * fy
    return out
