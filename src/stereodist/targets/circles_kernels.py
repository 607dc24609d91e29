"""Compiled kernels of :mod:`stereodist.targets.circles` (:mod:`stereodist.jit`): the
subpixel refinement of one red disc in one view as one call (:func:`refine_k`).

Kept apart from the Python code that calls them: numba's on-disk cache is keyed by
this file's modification time, so editing the callers does not recompile these.
The bilinear samples are :mod:`stereodist.geometry.image_kernels`'. Checked against
the float64 numpy reference in tests/targets/test_circles_kernels.py.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.conic_kernels import hf_fit
from stereodist.geometry.image_kernels import sample_inside_k, sample_replicate_k
from stereodist.jit import kernel

# Model floor of a centre's σ (px per axis), added in quadrature to the fit's own
# σ: the residual error of edge location on noise-free area-sampled sharp discs
# (blur + pixel integration + bilinear sampling) is 0.005 px rms per axis
# (docs/measurement.md). Without it σ would claim ~0.001 px on clean images.
CENTRE_SIGMA_FLOOR_PX = 0.006

_N_SAMPLES = 25
_K_LEVEL = 4
_MAX_RAYS = 256


@kernel
def _edge_points_k(
    img: NDArray,
    wx0: int,
    wy0: int,
    w: int,
    h: int,
    cx: float,
    cy: float,
    ea: float,
    eb: float,
    phi: float,
    min_contrast: float,
    pts: NDArray,
) -> tuple:
    """Subpixel edge points along radial profiles around the ellipse guess
    (cx, cy, ea, eb, phi) in window coordinates, written to ``pts`` ((_MAX_RAYS, 2));
    returns (number of points, number of profiles).

    Each profile runs along the ray at θ_i = 2π i / n from ±0.45 of the guess's
    radius r(θ_i) (at least ±2.5 px, at most ±0.85 r) around r(θ_i), 25 samples at
    t_j = t_0 + j step; its inner / outer
    level is the mean of its first / last 4 samples; the edge is the 50 % crossing
    nearest to the window's middle, linearly interpolated. Profiles with a sample
    outside the window, too little contrast (or the majority's opposite sign) or no
    crossing give no point."""
    n_s = _N_SAMPLES
    n_rays = min(max(int(math.pi * (ea + eb)), 24), _MAX_RAYS)
    ia = 1.0 / (ea * ea)
    ib = 1.0 / (eb * eb)
    k = 0.5 * (ia - ib)
    kc = k * math.cos(2 * phi)
    ks = k * math.sin(2 * phi)
    k0 = 0.5 * (ia + ib)
    dth = 2 * math.pi / n_rays
    ct = np.empty(n_rays)
    st = np.empty(n_rays)
    r_th = np.empty(n_rays)
    r_min = np.inf
    for i in range(n_rays):
        th = i * dth
        c = math.cos(th)
        s = math.sin(th)
        ct[i] = c
        st[i] = s
        # 1 / r² = cos²(θ-φ) / a² + sin²(θ-φ) / b² (cos 2θ, sin 2θ from cos θ, sin θ)
        inv_r2 = kc * (c * c - s * s) + ks * (2.0 * c * s) + k0
        r_th[i] = 1.0 / math.sqrt(inv_r2)
        r_min = min(r_min, r_th[i])
    usual = 0.45 * r_min >= 2.5  # windows proportional to r
    prof = np.empty((n_rays, n_s))
    t0 = np.empty(n_rays)
    step = np.empty(n_rays)
    ok = np.ones(n_rays, np.bool_)
    inner = np.empty(n_rays)
    outer = np.empty(n_rays)
    contrast = np.empty(n_rays)
    xmax = w - 1.0
    ymax = h - 1.0
    for i in range(n_rays):
        r = r_th[i]
        if usual:
            t0[i] = 0.55 * r
            step[i] = r * (0.9 / (n_s - 1))
        else:
            half = min(max(2.5, 0.45 * r), 0.85 * r)
            step[i] = 2 * half / (n_s - 1)
            t0[i] = r - half
        c, s = ct[i], st[i]
        # the samples lie on a segment: its ends are its extremes
        ta = t0[i]
        tb = t0[i] + step[i] * (n_s - 1)
        xa, ya, xb, yb = ta * c + cx, ta * s + cy, tb * c + cx, tb * s + cy
        lo_x, hi_x = min(xa, xb), max(xa, xb)
        lo_y, hi_y = min(ya, yb), max(ya, yb)
        ok[i] = lo_x >= 0 and hi_x <= xmax and lo_y >= 0 and hi_y <= ymax
        inside = lo_x >= 0 and hi_x < xmax and lo_y >= 0 and hi_y < ymax
        pr = prof[i]
        ti, dt = t0[i], step[i]
        if inside:  # all four neighbours inside the window: no clamping
            for j in range(n_s):
                t = ti + dt * j
                pr[np.uint64(j)] = sample_inside_k(img, wx0, wy0, t * c + cx, t * s + cy)
        else:
            for j in range(n_s):
                t = ti + dt * j
                pr[j] = sample_replicate_k(img, wx0, wy0, w, h, t * c + cx, t * s + cy)
        inner[i] = (prof[i, 0] + prof[i, 1] + prof[i, 2] + prof[i, 3]) * (1.0 / _K_LEVEL)
        outer[i] = (prof[i, n_s - 4] + prof[i, n_s - 3] + prof[i, n_s - 2] + prof[i, n_s - 1]) * (
            1.0 / _K_LEVEL
        )
        contrast[i] = outer[i] - inner[i]  # red disc darker than paper in luminance
    med = np.median(contrast)
    sign = 1.0 if med > 0 else (-1.0 if med < 0 else 0.0)
    if sign == 0:
        return 0, n_rays
    m = 0
    lo0 = (n_s - 2) // 2  # the crossings nearest to the window's middle: j = lo0, lo0 + 1
    for i in range(n_rays):
        if not (ok[i] and contrast[i] * sign >= min_contrast):
            continue
        level = 0.5 * (inner[i] + outer[i])
        # negative inside, positive outside; the crossing nearest to the middle (the
        # first of equally near ones): j = lo0, lo0 + 1, lo0 - 1, lo0 + 2, ...
        best = -1
        for d in range(n_s - 1):
            j = lo0 - d // 2 if d % 2 == 0 else lo0 + 1 + d // 2
            if j < 0 or j > n_s - 2:
                continue
            if (prof[i, j] - level) * sign < 0 and (prof[i, j + 1] - level) * sign >= 0:
                best = j
                break
        if best < 0:
            continue
        s0 = (prof[i, best] - level) * sign
        s1 = (prof[i, best + 1] - level) * sign
        den = s0 - s1
        frac = s0 / den if den != 0 else 0.0
        tc = (t0[i] + step[i] * best) + frac * step[i]
        if not math.isfinite(tc):
            continue
        pts[m, 0] = ct[i] * tc + cx
        pts[m, 1] = st[i] * tc + cy
        m += 1
    return m, n_rays


@kernel
def _ellipse_k(p: NDArray, keep: NDArray) -> tuple:
    """(ok, cx, cy, a, b, phi): the direct least-squares ellipse (Fitzgibbon / Halir &
    Flusser, :func:`~stereodist.geometry.conic_kernels.hf_fit`) through ``p[keep]``, a >= b,
    phi in [0, π) the angle of the a axis."""
    ok, mx, my, s, A, B, C, D, E, F = hf_fit(p, keep)
    nan = np.nan
    if not ok:
        return False, nan, nan, nan, nan, nan
    det = 4 * A * C - B * B
    if not det > 0:
        return False, nan, nan, nan, nan, nan
    if A + C < 0:
        A, B, C, D, E, F = -A, -B, -C, -D, -E, -F
    xc = (B * E - 2 * C * D) / det
    yc = (B * D - 2 * A * E) / det
    f0 = F + 0.5 * (D * xc + E * yc)  # the conic's value at the centre (< 0)
    hs = 0.5 * (A + C)
    hd = math.hypot(0.5 * (A - C), 0.5 * B)
    l_small, l_big = hs - hd, hs + hd
    if not (l_small > 0 and f0 < 0):
        return False, nan, nan, nan, nan, nan
    a = math.sqrt(-f0 / l_small) * s
    b = math.sqrt(-f0 / l_big) * s
    # the eigenvector of l_big is at 0.5 atan2(B, A - C): the minor axis
    phi = 0.5 * math.atan2(B, A - C) + 0.5 * math.pi
    if phi >= math.pi:
        phi -= math.pi
    if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(xc + yc)):
        return False, nan, nan, nan, nan, nan
    return True, xc * s + mx, yc * s + my, a, b, phi


@kernel
def _sampson_k(cx: float, cy: float, a: float, b: float, phi: float, p: NDArray, n: int) -> NDArray:
    """(n,) |Sampson distance| (px) of the points ``p[:n]`` to the ellipse."""
    c = math.cos(phi)
    s = math.sin(phi)
    ia = 1.0 / (a * a)
    ib = 1.0 / (b * b)
    out = np.empty(n)
    for i in range(n):
        dx = p[i, 0] - cx
        dy = p[i, 1] - cy
        u = (c * dx + s * dy) * ia
        v = (c * dy - s * dx) * ib
        # f = u'² / a² + v'² / b² - 1 with u' = u a², v' = v b²; |∇f| = 2 |(u, v)|
        f = u * u * (a * a) + v * v * (b * b) - 1.0
        out[i] = abs(f / max(2.0 * math.sqrt(u * u + v * v), 1e-300))
    return out


@kernel
def _refine_pass_k(
    img: NDArray,
    wx0: int,
    wy0: int,
    w: int,
    h: int,
    g: NDArray,
    min_contrast: float,
    iterations: int,
    res: NDArray,
    edge: NDArray,
) -> int:
    """:func:`refine_circle`'s passes from the guess ``g`` (5,) (window coordinates):
    writes the last good pass to ``res`` (ex, ey, a, b, phi, score, sigma) and its
    inlier edge points to ``edge``; returns their number (0: none)."""
    pts = np.empty((_MAX_RAYS, 2))
    n_best = 0
    gx, gy, ga, gb, gphi = g[0], g[1], g[2], g[3], g[4]
    for _it in range(max(1, iterations)):
        cx, cy, ea = gx, gy, ga
        npts, n_rays = _edge_points_k(img, wx0, wy0, w, h, gx, gy, ga, gb, gphi, min_contrast, pts)
        n_min = max(8, n_rays // 2)
        if npts < n_min:
            return n_best
        p = pts[:npts]
        keep = np.ones(npts, np.bool_)
        new = np.empty(npts, np.bool_)
        ares = np.empty(npts)
        ex = ey = a = b = phi = 0.0
        for _k in range(3):
            okf, ex, ey, a, b, phi = _ellipse_k(p, keep)
            if not okf:
                return n_best
            ares = _sampson_k(ex, ey, a, b, phi, p, npts)
            sig = 1.4826 * np.median(ares[keep]) + 1e-4
            thr = max(3.5 * sig, 0.05)
            n_new = 0
            same = True
            for i in range(npts):
                new[i] = ares[i] < thr
                n_new += new[i]
                same = same and (new[i] == keep[i])
            if n_new < n_min:
                return n_best
            keep[:] = new
            if same:
                break
        if not (b > 0.2 * a and math.hypot(ex - cx, ey - cy) < max(ea, 2.0)):
            return n_best
        n_in = 0
        ss = 0.0
        for i in range(npts):
            if keep[i]:
                edge[n_in, 0] = p[i, 0]
                edge[n_in, 1] = p[i, 1]
                ss += ares[i] * ares[i]
                n_in += 1
        sig_edge = math.sqrt(ss / max(n_in - 5, 1))
        # centre of a fitted circle: σ per axis = σ_edge sqrt(2 / N); neighbouring
        # profiles (1 px apart at the edge) share pixels through bilinear sampling,
        # so about half of them are independent: sqrt(4 / N). Checked against the
        # scatter of 40 noisy renders per case (docs/measurement.md).
        sig_c = math.hypot(sig_edge * math.sqrt(4.0 / n_in), CENTRE_SIGMA_FLOOR_PX)
        res[0], res[1], res[2], res[3], res[4] = ex, ey, a, b, phi
        res[5] = n_in / n_rays
        res[6] = sig_c
        n_best = n_in
        gx, gy, ga, gb, gphi = ex, ey, a, b, phi
    return n_best


@kernel
def refine_k(img: NDArray, par: NDArray) -> tuple:
    """One disc in one view, refined (:func:`refine_circle`, and
    :func:`track_red_circle`'s re-centring passes).

    img: (H, W) uint8 or float32 luminance. par: (14,) float64: the window wx0, wy0,
    w, h in ``img``; the guess x, y, a, b, angle_rad in window coordinates;
    min_contrast; iterations; recentre_px (< 0: none; else when the fit lands farther
    than that from the guess, one more pass, two when farther than 0.1 radius, kept
    unless it fails); the output offset ox, oy (added to the results).

    Returns (res (8,): ok, x, y, a, b, phi, score, sigma_px; edge (N, 2) inliers),
    in window coordinates + (ox, oy)."""
    wx0, wy0, w, h = int(par[0]), int(par[1]), int(par[2]), int(par[3])
    g = par[4:9].copy()
    min_contrast, iterations, recentre = par[9], int(par[10]), par[11]
    ox, oy = par[12], par[13]
    res = np.zeros(8)
    r7 = np.zeros(7)
    edge = np.empty((_MAX_RAYS, 2))
    n = 0
    ok = True
    for v in g:
        ok = ok and math.isfinite(v)
    if ok and g[2] > 0 and g[3] > 0:
        n = _refine_pass_k(img, wx0, wy0, w, h, g, min_contrast, iterations, r7, edge)
    if n > 0 and recentre >= 0:
        moved = math.hypot(r7[0] - g[0], r7[1] - g[1])
        if moved > recentre:
            # a poor guess (the disc moved unpredictably): the profiles' window is
            # ±0.45 radius, so more passes re-centred on the fit remove what is left
            # of the offset
            more = 2 if moved > 0.1 * math.sqrt(r7[2] * r7[3]) else 1
            r2 = np.zeros(7)
            e2 = np.empty((_MAX_RAYS, 2))
            n2 = _refine_pass_k(img, wx0, wy0, w, h, r7[:5].copy(), min_contrast, more, r2, e2)
            if n2 > 0:
                n, r7, edge = n2, r2, e2
    if n == 0:
        return res, edge[:0]
    res[0] = 1.0
    res[1] = r7[0] + ox
    res[2] = r7[1] + oy
    res[3:8] = r7[2:7]
    out = edge[:n].copy()
    for i in range(n):
        out[i, 0] += ox
        out[i, 1] += oy
    return res, out
