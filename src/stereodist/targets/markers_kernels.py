"""Compiled kernels of :mod:`stereodist.targets.markers` (:mod:`stereodist.jit`): the
crossings of a quad's diagonals, and the checks of a tracked marker's refined corners
(its cells sampled as ``cv2.remap`` does, :func:`stereodist.geometry.image_kernels.sample_u8_cv_k`).

Kept apart from the Python code that calls them: numba's on-disk cache is keyed by
this file's modification time. Checked against OpenCV and plain-Python references in
tests/targets/test_markers_kernel.py.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.image_kernels import sample_u8_cv_k
from stereodist.jit import kernel

__all__ = [
    "cell_sums_k",
    "crossing_k",
    "diagonal_intersections_k",
    "four_crossings_k",
    "marker_checks_k",
]


@kernel
def crossing_k(q: NDArray[np.float64], out: NDArray[np.float64], i: int) -> None:
    """``out[i]`` = the crossing of the diagonals (c0, c2) and (c1, c3) of the (4, 2)
    quad ``q`` (NaN when they are parallel)."""
    x0, y0, x1, y1 = q[0, 0], q[0, 1], q[1, 0], q[1, 1]
    d1x, d1y, d2x, d2y = q[2, 0] - x0, q[2, 1] - y0, q[3, 0] - x1, q[3, 1] - y1
    ex, ey = x1 - x0, y1 - y0
    den = d1x * d2y - d1y * d2x
    t = (ex * d2y - ey * d2x) / den if den != 0.0 else np.nan
    out[i, 0] = x0 + t * d1x
    out[i, 1] = y0 + t * d1y


@kernel
def diagonal_intersections_k(quads: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, 4, 2) quads -> (K, 2) crossings of their diagonals (:func:`crossing_k`)."""
    out = np.empty((quads.shape[0], 2))
    for k in range(quads.shape[0]):
        crossing_k(quads[k], out, k)
    return out


@kernel
def four_crossings_k(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Four (4, 2) quads -> (4, 2) crossings of their diagonals, one call (a marker's
    rectified and raw corners in both views, every pair)."""
    out = np.empty((4, 2))
    crossing_k(a, out, 0)
    crossing_k(b, out, 1)
    crossing_k(c, out, 2)
    crossing_k(d, out, 3)
    return out


@kernel
def cell_sums_k(
    image: NDArray[np.uint8],
    x0: int,
    y0: int,
    x1: int,
    y1: int,
    corners: NDArray[np.float32],
    n: int,
) -> NDArray[np.int64]:
    """(n, n) sums of the 2 x 2 samples of each cell of an (n, n)-cell quad.

    ARGUMENTS
        image, x0, y0, x1, y1: the grey patch ``image[y0:y1, x0:x1]`` (a C-contiguous
            (H, W) uint8 image and the patch's bounds).
        corners: (4, 2) float32 corners of the quad in patch pixels (ArUco order).
        n: cells per side.

    RETURNED VALUE
        (n, n) int64: for cell (i, j), the sum of its samples at 1/4 and 3/4 of its
        width and height (4 x its mean grey); all -1 when the homography is
        degenerate. The same numbers as ``cv2.remap(patch, xy, None,
        cv2.INTER_LINEAR)`` of the points ``xy = cv2.perspectiveTransform(grid, H)``,
        ``H = cv2.getPerspectiveTransform(square, corners)``, summed per cell: the
        (2n, 2n) grid of cell quarters (square corners at -0.5 and 2n - 0.5), the
        homography solved by the same 8 x 8 LU elimination (partial pivoting), the
        points mapped in double precision and rounded to float32, then OpenCV 5's
        bilinear interpolation of 8-bit images: float32 weights ``x - floor(x)``,
        fused multiply-adds, rounded half to even, pixels outside the patch 0
        (tests/targets/test_markers_kernel.py checks them against OpenCV's).
    """
    # the homography of the (2n, 2n) sample grid's square onto the corners:
    # getPerspectiveTransform's 8 x 8 system, LU with partial pivoting
    m = 2 * n
    lo, hi = -0.5, m - 0.5
    sx = (lo, hi, hi, lo)
    sy = (lo, lo, hi, hi)
    A = np.zeros((8, 8))
    B = np.zeros(8)
    for i in range(4):
        u, w_ = float(corners[i, 0]), float(corners[i, 1])
        A[i, 0] = sx[i]
        A[i, 1] = sy[i]
        A[i, 2] = 1.0
        A[i, 6] = -sx[i] * u
        A[i, 7] = -sy[i] * u
        B[i] = u
        A[i + 4, 3] = sx[i]
        A[i + 4, 4] = sy[i]
        A[i + 4, 5] = 1.0
        A[i + 4, 6] = -sx[i] * w_
        A[i + 4, 7] = -sy[i] * w_
        B[i + 4] = w_
    for i in range(8):
        p = i
        for j in range(i + 1, 8):
            if abs(A[j, i]) > abs(A[p, i]):
                p = j
        if abs(A[p, i]) < 100.0 * 2.220446049250313e-16:  # OpenCV's LU64f
            return np.full((n, n), -1, np.int64)
        if p != i:
            for j in range(i, 8):
                t = A[i, j]
                A[i, j] = A[p, j]
                A[p, j] = t
            t = B[i]
            B[i] = B[p]
            B[p] = t
        dd = -1.0 / A[i, i]
        for j in range(i + 1, 8):
            alpha = A[j, i] * dd
            for k in range(i + 1, 8):
                A[j, k] += alpha * A[i, k]
            B[j] += alpha * B[i]
    for i in range(7, -1, -1):
        s = B[i]
        for k in range(i + 1, 8):
            s -= A[i, k] * B[k]
        B[i] = s / A[i, i]
    # the 4 samples of each cell, summed (4 x the cell's mean)
    h = y1 - y0
    w = x1 - x0
    v = np.zeros((n, n), np.int64)
    for r in range(m):
        for c in range(m):
            x = float(c)
            y = float(r)
            ww = x * B[6] + y * B[7] + 1.0
            if abs(ww) > 1.1920928955078125e-07:
                ww = 1.0 / ww
                px = np.float32((x * B[0] + y * B[1] + B[2]) * ww)
                py = np.float32((x * B[3] + y * B[4] + B[5]) * ww)
            else:
                px = np.float32(0.0)
                py = np.float32(0.0)
            iv = sample_u8_cv_k(image, x0, y0, w, h, px, py)
            v[r // 2, c // 2] += iv
    return v


@kernel
def marker_checks_k(
    image: NDArray[np.uint8],
    x0: int,
    y0: int,
    x1: int,
    y1: int,
    start: NDArray[np.float32],
    ref: NDArray[np.float32],
    win: int,
    side_last: NDArray[np.float64],
    cells: NDArray[np.uint8],
    max_dev: float,
) -> int:
    """The checks of :meth:`stereodist.targets.markers.MarkerDetector.track` on refined corners, in one call.

    ARGUMENTS
        image, x0, y0, x1, y1: the grey patch ``image[y0:y1, x0:x1]`` the corners were
            refined in (a C-contiguous (H, W) uint8 image and the patch's bounds: one
            compiled signature whether the patch is a view or a converted copy).
        start: (4, 2) float32 predicted corners, ref: (4, 2) float32 refined corners
            (patch pixels, ArUco order).
        win: the cornerSubPix half-window (px). side_last: (4,) the previous pair's
            side lengths (side k from corner k to corner k + 1).
        cells: (n, n) the marker's cells (border included), 1 white, 0 black.
        max_dev: :data:`stereodist.targets.markers.MAX_CORNER_DEVIATION_PX`.

    RETURNED VALUE
        0 when every check holds, else the number of the first failed check: 1 a
        corner moved beyond the window (or is not finite), 2 the corners did not
        move as one, 3 not convex (clockwise in the image), 4 a side changed by more
        than 15 %, 5 degenerate homography, 6 contrast below 20 grey levels, 7 a cell
        within 30 % of the contrast from the threshold (the pattern does not match).

    The cells are sampled by :func:`cell_sums_k`.
    """
    # moves from the prediction: within the window, and as one
    mv = np.empty((4, 2))
    for k in range(4):
        for j in range(2):
            d = float(ref[k, j]) - float(start[k, j])
            if not (abs(d) <= win):  # (NaN fails)
                return 1
            mv[k, j] = d
    mx = 0.25 * (((mv[0, 0] + mv[1, 0]) + mv[2, 0]) + mv[3, 0])
    my = 0.25 * (((mv[0, 1] + mv[1, 1]) + mv[2, 1]) + mv[3, 1])
    lim2 = max_dev * max_dev
    for k in range(4):
        ex = mv[k, 0] - mx
        ey = mv[k, 1] - my
        if ex * ex + ey * ey > lim2:
            return 2
    # convex, clockwise in the image (y down), sides within 15 % of the last pair's
    for k in range(4):
        a = (k + 1) % 4
        b = (k + 2) % 4
        ax, ay = float(ref[k, 0]), float(ref[k, 1])
        bx, by = float(ref[a, 0]), float(ref[a, 1])
        cx, cy = float(ref[b, 0]), float(ref[b, 1])
        cross = (bx - ax) * (cy - by) - (by - ay) * (cx - bx)
        if not cross > 0:
            return 3
        if abs(math.hypot(bx - ax, by - ay) - side_last[k]) > 0.15 * side_last[k]:
            return 4
    n = cells.shape[0]
    v = cell_sums_k(image, x0, y0, x1, y1, ref, n)
    if v[0, 0] < 0:
        return 5
    # contrast: the classes' means apart by >= 20, every cell >= 30 % of that from
    # the threshold halfway between them
    ws = 0
    bs = 0
    nw = 0
    nb = 0
    wmin = 1 << 30
    bmax = -1
    for i in range(n):
        for j in range(n):
            if cells[i, j]:
                ws += v[i, j]
                nw += 1
                wmin = min(wmin, v[i, j])
            else:
                bs += v[i, j]
                nb += 1
                bmax = max(bmax, v[i, j])
    w_mean = ws / (4.0 * nw)
    b_mean = bs / (4.0 * nb)
    contrast = w_mean - b_mean
    if not contrast >= 20.0:
        return 6
    thr = 0.5 * (w_mean + b_mean)
    if wmin / 4.0 - thr < 0.3 * contrast or thr - bmax / 4.0 < 0.3 * contrast:
        return 7
    return 0
