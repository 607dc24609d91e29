"""Compiled kernels of ``face-mouth``: NCC of many small patches along their rows, and
the windows of the rectification maps those patches are cut through.

:func:`ncc_rows` matches K rectified (P, P) patches of one view along (P, S) strips
of the other (the same rows, S >= P columns), all in one call: the normalised
cross-correlation at each of the ``S - P + 1`` offsets, its peak and a sub-pixel
offset (a parabola through the peak and its neighbours). tests/targets/
test_face_mouth_kernels.py checks it against OpenCV's ``matchTemplate``
(``TM_CCOEFF_NORMED``) and a parabola in numpy.

:func:`map_windows_k` copies K windows of a pair of per-pixel maps (rectified -> raw,
:class:`stereodist.targets.face_depth.RectMaps`) into the two (K h, w) maps one
``cv2.remap`` of the raw view takes: what two ``cv2.remap(INTER_NEAREST)`` of the maps
at integer pixels gave (border -1e6), without their per-pixel cost (tests/targets/
test_face_mouth_kernels.py checks the two equal).

SYNOPSIS
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> strip = rng.uniform(0, 255, (1, 7, 30)).astype(np.float32)
    >>> patch = strip[:, :, 10:17].copy()
    >>> off, peak, std = ncc_rows(patch, strip)
    >>> round(float(off[0]), 1), round(float(peak[0]), 6)
    (10.0, 1.0)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import kernel, warm

MAP_BORDER = -1e6  # the maps' value outside them (a raw pixel far outside any image)


@kernel
def _ncc_rows(
    src: NDArray[np.float32], dst: NDArray[np.float32]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    K, P, _ = src.shape
    S = dst.shape[2]
    n_off = S - P + 1
    off = np.full(K, np.nan)
    peak = np.full(K, -1.0)
    std = np.zeros(K)
    npx = P * P
    if n_off < 1:
        return off, peak, std
    acc = np.empty(n_off)
    col = np.empty(S)
    col2 = np.empty(S)
    for k in range(K):
        m = 0.0
        for i in range(P):
            for j in range(P):
                m += src[k, i, j]
        m /= npx
        ss = 0.0
        for i in range(P):
            for j in range(P):
                v = src[k, i, j] - m
                ss += v * v
        std[k] = np.sqrt(ss / npx)
        if ss <= 0.0:
            continue
        # the cross term: the patch (mean removed) correlated along the strip; the
        # offset loop innermost (a vector update, no reduction)
        acc[:] = 0.0
        for i in range(P):
            for j in range(P):
                a = src[k, i, j] - m
                for o in range(n_off):
                    acc[o] += a * dst[k, i, o + j]
        # the strip's windowed sums from its column sums
        for c in range(S):
            t = 0.0
            t2 = 0.0
            for i in range(P):
                d = dst[k, i, c]
                t += d
                t2 += d * d
            col[c] = t
            col2[c] = t2
        sd = 0.0
        sdd = 0.0
        for c in range(P):
            sd += col[c]
            sdd += col2[c]
        best = -2.0
        bi = -1
        for o in range(n_off):
            if o > 0:
                sd += col[o + P - 1] - col[o - 1]
                sdd += col2[o + P - 1] - col2[o - 1]
            vd = sdd - sd * sd / npx
            acc[o] = acc[o] / np.sqrt(ss * vd) if vd > 1e-6 * npx else -1.0
            if acc[o] > best:
                best = acc[o]
                bi = o
        peak[k] = best
        if 0 < bi < n_off - 1:
            a0, b0, c0 = acc[bi - 1], acc[bi], acc[bi + 1]
            den = a0 - 2.0 * b0 + c0
            sub = 0.5 * (a0 - c0) / den if den < 0.0 else 0.0
            off[k] = bi + sub
    return off, peak, std


def ncc_rows(
    src: NDArray[np.float32], dst: NDArray[np.float32]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """NCC of K patches along their strips.

    ARGUMENTS
        src: (K, P, P) float32 patches. dst: (K, P, S) float32 strips, S >= P.

    RETURNED VALUE
        ``(offset (K,), peak (K,), std (K,))``: the sub-pixel column of the best
        match's left edge in the strip (NaN: the peak is at an end of the strip, or
        the patch is flat), its NCC (-1: flat patch), the patch's standard deviation
        (DN: how textured it is).
    """
    s = np.ascontiguousarray(src, np.float32)
    d = np.ascontiguousarray(dst, np.float32)
    if s.ndim != 3 or d.ndim != 3 or s.shape[:2] != d.shape[:2] or s.shape[1] != s.shape[2]:
        raise ValueError(f"ncc_rows: src (K, P, P) and dst (K, P, S), got {s.shape}, {d.shape}")
    return _ncc_rows(s, d)


@kernel
def map_windows_k(
    mx: NDArray[np.float32],
    my: NDArray[np.float32],
    i0: NDArray[np.int64],
    j0: NDArray[np.int64],
    h: int,
    w: int,
    bx: NDArray[np.float32],
    by: NDArray[np.float32],
) -> None:
    """The windows ``[i0, i0 + h) x [j0, j0 + w)`` of the maps ``mx``, ``my`` into ``bx``,
    ``by``, stacked: window k is rows ``k h .. k h + h - 1``; MAP_BORDER outside the maps.

    ARGUMENTS
        mx, my: (Hm, Wm) float32 maps. i0, j0: (K,) int64 window corners (map rows,
        columns). h, w: window size. bx, by: (K h, w) float32, filled.
    """
    Hm, Wm = mx.shape
    border = np.float32(MAP_BORDER)
    for k in range(len(i0)):
        for r in range(h):
            ii = i0[k] + r
            row = k * h + r
            for c in range(w):
                jj = j0[k] + c
                if 0 <= ii < Hm and 0 <= jj < Wm:
                    bx[row, c] = mx[ii, jj]
                    by[row, c] = my[ii, jj]
                else:
                    bx[row, c] = border
                    by[row, c] = border


def warm_kernels() -> None:
    """Compile the kernels now (before a source starts: :mod:`stereodist.jit`)."""
    warm(_ncc_rows, np.zeros((1, 3, 3), np.float32), np.zeros((1, 3, 5), np.float32))
    m = np.zeros((2, 2), np.float32)
    idx = np.zeros(1, np.int64)
    warm(map_windows_k, m, m, idx, idx, 1, 1, np.zeros((1, 1), np.float32), m[:1, :1].copy())
