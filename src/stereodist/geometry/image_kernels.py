"""The bilinear samplers of images and per-pixel tables: one home for all of them.

Each sampler below states exactly which arithmetic it does, because targets depend on
the last bit (the bench scenes' messages are pinned byte for byte): they differ on
purpose in their border rule and precision, not by accident.

============================ ==========================================================
sampler                      what
============================ ==========================================================
:func:`bilinear`             numpy, (..., 2) points of a float image, float32
                             weights, 0 outside (the tracked point's patches)
:func:`sample_replicate_k`   compiled, one point of an image window, float64, the
                             border replicated (``cv2.remap(INTER_LINEAR,
                             BORDER_REPLICATE)`` in double precision; red discs'
                             edge profiles)
:func:`sample_inside_k`      compiled, the same arithmetic for a point whose four
                             neighbours are inside the window (no clamping)
:func:`sample_u8_cv_k`       compiled, one point of an 8-bit image: OpenCV 5's
                             ``cv2.remap(INTER_LINEAR)`` of ``uint8`` to the bit (the
                             marker cells)
:func:`table_bilinear_k`     compiled, a flat (H W, 2) table (raw -> rectified pixels)
                             and its Jacobian (:mod:`stereodist.geometry.rectify_table`)
============================ ==========================================================

Pixels are ``(x, y)`` with pixel centres at integers, arrays ``[row, col]``
(docs/conventions.md). The compiled ones are :func:`stereodist.jit.kernel`\\ s, checked
against readable numpy references and OpenCV in tests/geometry/test_image_kernels.py
(``table_bilinear_k`` also in tests/targets/test_cup_rim_jit.py).

SYNOPSIS
    >>> import numpy as np
    >>> g = np.arange(12, dtype=np.float32).reshape(3, 4)
    >>> v, ok = bilinear(g, np.array([[1.5, 0.5], [9.0, 0.0]]))
    >>> v.tolist(), ok.tolist()
    ([3.5, 0.0], [True, False])
    >>> sample_replicate_k(g, 0, 0, 4, 3, 1.5, 0.5)
    3.5
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import inline_kernel, kernel

__all__ = [
    "bilinear",
    "sample_inside_k",
    "sample_replicate_k",
    "sample_u8_cv_k",
    "table_bilinear_k",
]


def bilinear(
    gray: NDArray[np.float32], xy: NDArray[np.float64]
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Sample a float image at raw pixels bilinearly.

    SYNOPSIS
        values, inside = bilinear(gray, xy)

    ARGUMENTS
        gray: (H, W) float32 image.
        xy: (..., 2) pixels (x, y), any finite or non-finite values.

    RETURNED VALUE
        ``(values (...) float32, inside (...) bool)``: float32 weights ``x - x0``
        (the coordinates clipped to ``[0, W - 1.001]``, ``[0, H - 1.001]``), samples
        outside the image (or not finite) 0 and flagged False.
    """
    H, W = gray.shape
    x = xy[..., 0]
    y = xy[..., 1]
    inside = (x >= 0) & (y >= 0) & (x <= W - 1) & (y <= H - 1) & np.isfinite(x) & np.isfinite(y)
    xc = np.clip(np.nan_to_num(x), 0, W - 1.001)
    yc = np.clip(np.nan_to_num(y), 0, H - 1.001)
    x0 = xc.astype(np.intp)
    y0 = yc.astype(np.intp)
    fx = (xc - x0).astype(np.float32)
    fy = (yc - y0).astype(np.float32)
    a = gray[y0, x0]
    b = gray[y0, x0 + 1]
    c = gray[y0 + 1, x0]
    d = gray[y0 + 1, x0 + 1]
    top = a + (b - a) * fx
    bot = c + (d - c) * fx
    out = top + (bot - top) * fy
    return np.where(inside, out, 0).astype(np.float32), inside


@kernel
def sample_replicate_k(
    img: NDArray, wx0: int, wy0: int, w: int, h: int, x: float, y: float
) -> float:
    """Bilinear sample of the window ``img[wy0:wy0+h, wx0:wx0+w]`` at window
    coordinates (x, y), the border replicated (``cv2.remap(INTER_LINEAR,
    BORDER_REPLICATE)`` in double precision): float64
    ``(1 - ay) ((1 - ax) p00 + ax p01) + ay ((1 - ax) p10 + ax p11)``."""
    fx = math.floor(x)
    fy = math.floor(y)
    ax = x - fx
    ay = y - fy
    ix0 = int(fx)
    iy0 = int(fy)
    ix1 = min(max(ix0 + 1, 0), w - 1)
    iy1 = min(max(iy0 + 1, 0), h - 1)
    ix0 = min(max(ix0, 0), w - 1)
    iy0 = min(max(iy0, 0), h - 1)
    p00 = float(img[wy0 + iy0, wx0 + ix0])
    p01 = float(img[wy0 + iy0, wx0 + ix1])
    p10 = float(img[wy0 + iy1, wx0 + ix0])
    p11 = float(img[wy0 + iy1, wx0 + ix1])
    return (1.0 - ay) * ((1.0 - ax) * p00 + ax * p01) + ay * ((1.0 - ax) * p10 + ax * p11)


@inline_kernel
def sample_inside_k(img: NDArray, wx0: int, wy0: int, x: float, y: float) -> float:
    """:func:`sample_replicate_k` at window coordinates (x, y) >= 0 whose four
    neighbours lie inside the window (the caller checked: no clamping; unsigned
    indices, no negative-index wraparound)."""
    one = np.uint64(1)
    fx = math.floor(x)
    fy = math.floor(y)
    ax = x - fx
    ay = y - fy
    ix = np.uint64(wx0 + int(fx))
    iy = np.uint64(wy0 + int(fy))
    p00 = float(img[iy, ix])
    p01 = float(img[iy, ix + one])
    p10 = float(img[iy + one, ix])
    p11 = float(img[iy + one, ix + one])
    return (1.0 - ay) * ((1.0 - ax) * p00 + ax * p01) + ay * ((1.0 - ax) * p10 + ax * p11)


@inline_kernel
def sample_u8_cv_k(
    image: NDArray[np.uint8], x0: int, y0: int, w: int, h: int, px: np.float32, py: np.float32
) -> int:
    """The value (0..255) that OpenCV 5's ``cv2.remap(patch, xy, None,
    cv2.INTER_LINEAR)`` gives at the float32 point (px, py) of the patch
    ``image[y0:y0+h, x0:x0+w]`` (uint8): float32 weights ``x - floor(x)``, fused
    multiply-adds, rounded half to even, pixels outside the patch 0."""
    ix = math.floor(px)
    iy = math.floor(py)
    fa = np.float32(px - np.float32(ix))
    fb = np.float32(py - np.float32(iy))
    p00 = np.float32(0.0)
    p01 = np.float32(0.0)
    p10 = np.float32(0.0)
    p11 = np.float32(0.0)
    if 0 <= iy < h:
        if 0 <= ix < w:
            p00 = np.float32(image[y0 + iy, x0 + ix])
        if 0 <= ix + 1 < w:
            p01 = np.float32(image[y0 + iy, x0 + ix + 1])
    if 0 <= iy + 1 < h:
        if 0 <= ix < w:
            p10 = np.float32(image[y0 + iy + 1, x0 + ix])
        if 0 <= ix + 1 < w:
            p11 = np.float32(image[y0 + iy + 1, x0 + ix + 1])
    # fused multiply-adds: a * b + c exact in double here (24-bit a times an
    # 8-bit integer difference, plus an integer), then one rounding to float32
    q0 = np.float32(float(fa) * float(p01 - p00) + float(p00))
    q1 = np.float32(float(fa) * float(p11 - p10) + float(p10))
    val = np.float32(float(fb) * float(np.float32(q1 - q0)) + float(q0))
    iv = int(np.rint(val))
    if iv < 0:
        iv = 0
    elif iv > 255:
        iv = 255
    return iv


@kernel
def table_bilinear_k(flat, width, x0, y0, px, py, out, J):
    """The bilinear value (2,) of the flat (H W, 2) table at the raw pixel (px, py)
    (inside it) into ``out``, its Jacobian d value / d (x, y) (2, 2) into ``J``.

    The table's cell ``(j, i)`` (row ``j * width + i``) holds the value at raw pixel
    ``(x0 + i, y0 + j)``."""
    fx = px - x0
    fy = py - y0
    i = int(fx)
    j = int(fy)
    ax = fx - i
    ay = fy - j
    cell = j * width + i
    for k in range(2):
        t00 = flat[cell, k]
        t01 = flat[cell + 1, k]
        t10 = flat[cell + width, k]
        t11 = flat[cell + width + 1, k]
        d0 = t01 - t00
        d1 = t11 - t10
        top = t00 + d0 * ax
        bot = t10 + d1 * ax
        out[k] = top + (bot - top) * ay
        J[k, 0] = d0 + (d1 - d0) * ay
        J[k, 1] = bot - top
