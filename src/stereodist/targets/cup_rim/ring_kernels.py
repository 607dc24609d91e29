"""Compiled kernels of the lip's ring analysis (:mod:`.ring`): radial lines of a
hypothesised rim plane sampled in both raw views, and the steps along them.

A radial line at angle ``θ`` of the circle (c, n, r) in ``L'`` is the set of plane
points ``c + ρ (cos θ a + sin θ b)`` (``a``, ``b``: ``geometry.rim.plane_basis``),
``ρ = r + d`` for ``d`` in ``[d_lo, d_hi]`` mm. A circle of the rim plane concentric
with the hypothesis (the lip's outer and inner edges) is at one ``d`` on every line,
in both views; an edge off the plane (a band on the wall, the liquid's line, the
background, the face) is not. Checked against a numpy reference in
tests/targets/test_cup_rim_ring.py.
"""

from __future__ import annotations

import numpy as np

from stereodist.geometry.rim_kernels import basis_k, raw_pixels_k
from stereodist.jit import kernel

__all__ = [
    "RING_NODES",
    "bins_sign_k",
    "edge_levels_k",
    "outer_steps_k",
    "radial_maps_k",
    "ring_steps_k",
    "rival_steps_k",
    "steps_near_k",
]

RING_NODES = 13  # projected points per radial line (the samples between: linear)


@kernel
def radial_maps_k(c, n, r, d_lo, d_hi, n_theta, n_rho, cams, w, h):
    """The radial lines' sample positions in both raw views.

    ARGUMENTS
        c (3,), n (3,) unit, r: the hypothesis in ``L'``; d_lo < d_hi: the lines'
        span about ``r`` (mm); n_theta, n_rho: lines and samples per line; cams: the
        rig's tuple (``geometry.rim_kernels``); w, h: the image size.

    RETURNED VALUE
        (maps (2, 2, n_theta, n_rho) float64: per view the x and y raw pixels;
        scale (2, n_theta): px per mm along each line at ``r``; inside (2, n_theta):
        every sample of the line is inside the image; front (2, n_theta): the cup's
        outer wall just below the line's ``r`` faces that camera (the outer edge
        borders the wall there, not the background); theta (n_theta,)).
    """
    a, b = basis_k(n)
    M = RING_NODES
    X = np.empty((n_theta * M, 3))
    th = np.empty(n_theta)
    for k in range(n_theta):
        t = 2 * np.pi * k / n_theta
        th[k] = t
        ct, st = np.cos(t), np.sin(t)
        for m in range(M):
            rho = r + d_lo + (d_hi - d_lo) * m / (M - 1)
            for i in range(3):
                X[k * M + m, i] = c[i] + rho * (ct * a[i] + st * b[i])
    ql, qr = raw_pixels_k(X, cams)
    maps = np.empty((2, 2, n_theta, n_rho))
    scale = np.zeros((2, n_theta))
    inside = np.zeros((2, n_theta), np.bool_)
    front = np.zeros((2, n_theta), np.bool_)
    # the cameras' centres in L': left 0, right R1 (-Rᵀ T)
    R1, R, T = cams[0], cams[1], cams[2]
    cr_l = np.zeros(3)
    for i in range(3):
        cr_l[i] = -(R[0, i] * T[0] + R[1, i] * T[1] + R[2, i] * T[2])
    cr = np.zeros(3)
    for i in range(3):
        cr[i] = R1[i, 0] * cr_l[0] + R1[i, 1] * cr_l[1] + R1[i, 2] * cr_l[2]
    span = (d_hi - d_lo) / (M - 1)
    for v in range(2):
        q = ql if v == 0 else qr
        for k in range(n_theta):
            ok = True
            for m in range(M):
                x, y = q[k * M + m, 0], q[k * M + m, 1]
                if not (x >= 0 and x <= w - 1 and y >= 0 and y <= h - 1):
                    ok = False
            inside[v, k] = ok
            for j in range(n_rho):
                f = (M - 1) * j / (n_rho - 1)
                m0 = min(int(f), M - 2)
                fr = f - m0
                p0 = k * M + m0
                maps[v, 0, k, j] = q[p0, 0] + (q[p0 + 1, 0] - q[p0, 0]) * fr
                maps[v, 1, k, j] = q[p0, 1] + (q[p0 + 1, 1] - q[p0, 1]) * fr
            # px per mm at r: the node segment around d = 0
            f0 = (M - 1) * (0.0 - d_lo) / (d_hi - d_lo)
            m0 = min(max(int(f0), 0), M - 2)
            dx = q[k * M + m0 + 1, 0] - q[k * M + m0, 0]
            dy = q[k * M + m0 + 1, 1] - q[k * M + m0, 1]
            s = np.sqrt(dx * dx + dy * dy) / span
            scale[v, k] = s if np.isfinite(s) else 0.0
            # the outer wall below the rim point faces the camera: (C - X) · u > 0
            C = cr if v == 1 else np.zeros(3)
            ct, st = np.cos(th[k]), np.sin(th[k])
            dot = 0.0
            for i in range(3):
                u = ct * a[i] + st * b[i]
                dot += (C[i] - (c[i] + r * u)) * u
            front[v, k] = dot > 0
    return maps, scale, inside, front, th


@kernel
def ring_steps_k(prof, usable, scale, step_mm, half, min_dn, k_noise, s_ref):
    """Steps along the radial lines of one view and their support per radius.

    ARGUMENTS
        prof (K, J) float32: the samples (K lines, J samples ``step_mm`` apart);
        usable (K,): lines to use; scale (K,): px per mm of each line; half: the
        level difference is taken ``half`` samples either side; min_dn, k_noise: a
        step's level difference must be >= max(min_dn, k_noise · noise) (noise: the
        robust spread of the differences); s_ref: px per mm at which a line has full
        weight (finer lines are blurred in ρ: weight ``min(1, scale / s_ref)``).

    RETURNED VALUE
        (support (J,): the weighted share of usable lines with a step at each sample
        (±1 sample); energy (J,): the weighted mean |level difference| (DN); signed
        (J,): the weighted mean signed step (DN, + brighter outwards) of the steps
        found there; wsum: the lines' total weight; noise: the differences' robust σ
        over both sides (DN)).
    """
    K, J = prof.shape
    jm = J // 2
    D = np.zeros((K, J))
    vals = np.empty(K * J)
    v_in = np.empty(K * J)
    nv = 0
    n_in = 0
    for k in range(K):
        if not usable[k]:
            continue
        for j in range(half, J - half):
            d = np.float64(prof[k, j + half]) - np.float64(prof[k, j - half])
            D[k, j] = d
            vals[nv] = abs(d)
            nv += 1
            if j < jm:
                v_in[n_in] = abs(d)
                n_in += 1
    support = np.zeros(J)
    energy = np.zeros(J)
    signed = np.zeros(J)
    if nv == 0:
        return support, energy, signed, 0.0, 0.0
    noise = 1.4826 * np.median(vals[:nv])
    # inside the hypothesis (the rim top, the inner wall, the liquid) the threshold's
    # noise is the lesser of all the differences' and the inside's: a busy background
    # outside does not hide the lip's inner edge
    noise_in = min(noise, 1.4826 * np.median(v_in[:n_in])) if n_in else noise
    thr_in = max(min_dn, k_noise * noise_in)
    thr_out = max(min_dn, k_noise * noise)
    wsum = 0.0
    for k in range(K):
        if not usable[k]:
            continue
        wt = min(1.0, scale[k] / s_ref)
        if not wt > 0:
            continue
        wsum += wt
        for j in range(half, J - half):
            energy[j] += wt * abs(D[k, j])
        for j in range(half + 1, J - half - 1):
            d = D[k, j]
            ad = abs(d)
            thr = thr_in if j < jm else thr_out
            if ad < thr or ad < abs(D[k, j - 1]) or ad <= abs(D[k, j + 1]):
                continue
            for jj in range(j - 1, j + 2):
                support[jj] += wt
            signed[j] += wt * d
    if wsum > 0:
        for j in range(J):
            support[j] /= wsum
            energy[j] /= wsum
            signed[j] /= wsum
    return support, energy, signed, wsum, noise


@kernel
def steps_near_k(prof, usable, half, j0, tol, min_dn):
    """Per line (K,): the signed level difference (DN, + brighter outwards) of the
    strongest step within ``tol`` samples of ``j0`` (0 where none reaches
    ``min_dn`` or the line is not usable), and its sample index (-1: none)."""
    K, J = prof.shape
    out = np.zeros(K)
    at = np.full(K, -1, np.int64)
    for k in range(K):
        if not usable[k]:
            continue
        best = 0.0
        for j in range(max(j0 - tol, half), min(j0 + tol + 1, J - half)):
            d = np.float64(prof[k, j + half]) - np.float64(prof[k, j - half])
            if abs(d) > abs(best):
                best = d
                at[k] = j
        if abs(best) >= min_dn:
            out[k] = best
        else:
            at[k] = -1
    return out, at


@kernel
def rival_steps_k(prof, usable, half, j0, gap, win, min_dn, edge):
    """Per line (K,): whether another step stands outside the one at ``j0``: a local
    maximum of |level difference| from ``gap`` to ``win[k]`` samples beyond that
    reaches max(``min_dn``, 0.3 ``edge[k]``) (DN) with a valley between them below half
    its height (not the flank of the edge itself): a second edge within the edge
    locator's reach on that line."""
    K, J = prof.shape
    out = np.zeros(K, np.bool_)
    for k in range(K):
        if not usable[k]:
            continue
        lim = max(min_dn, 0.3 * edge[k])
        valley = np.inf
        top = min(j0 + win[k] + 1, J - half - 1)
        for j in range(j0 + 1, top):
            d = abs(np.float64(prof[k, j + half]) - np.float64(prof[k, j - half]))
            valley = min(valley, d)
            if j < j0 + gap or d < lim:
                continue
            dm = abs(np.float64(prof[k, j - 1 + half]) - np.float64(prof[k, j - 1 - half]))
            dp = abs(np.float64(prof[k, j + 1 + half]) - np.float64(prof[k, j + 1 - half]))
            if d >= dm and d >= dp and valley < 0.5 * d:
                out[k] = True
                break
    return out


@kernel
def outer_steps_k(prof, usable, half, j_lo, j_hi, thr, pol):
    """Per line (K,): the sub-sample position (samples; NaN: none) of the innermost
    step between ``j_lo`` and ``j_hi``: a local maximum of |level difference| >= ``thr``
    (DN) of sign ``pol`` (+1 brighter outwards, -1 darker, 0 either), refined by a
    parabola through its neighbours. The lip's outer edge on each line is the first
    step outward from the rim's top, not the strongest (a band printed below it, a
    rolled lip's underside are further out)."""
    K, J = prof.shape
    out = np.full(K, np.nan)
    lo = max(j_lo, half + 1)
    hi = min(j_hi, J - half - 2)
    for k in range(K):
        if not usable[k]:
            continue
        for j in range(lo, hi + 1):
            d = np.float64(prof[k, j + half]) - np.float64(prof[k, j - half])
            if abs(d) < thr or (pol != 0 and d * pol <= 0):
                continue
            dm = abs(np.float64(prof[k, j - 1 + half]) - np.float64(prof[k, j - 1 - half]))
            dp = abs(np.float64(prof[k, j + 1 + half]) - np.float64(prof[k, j + 1 - half]))
            ad = abs(d)
            if ad < dm or ad < dp:
                continue
            den = dm - 2 * ad + dp
            off = 0.5 * (dm - dp) / den if den < 0 else 0.0
            out[k] = j + min(max(off, -0.5), 0.5)
            break
    return out


@kernel
def edge_levels_k(prof, usable, j, near_lo, near_hi):
    """The level difference across a step at sample ``j`` of one view's lines (DN):
    per usable line the median of the samples ``j + near_lo .. j + near_hi`` minus the
    median of ``j - near_hi .. j - near_lo``, and |the median of those over the lines|
    (an edge separates two levels; a highlight or a thin print line, a ridge, has the
    same level on both sides). -1 when the window leaves the lines or no line is
    usable.

    ARGUMENTS
        prof (K, J) float32: the samples; usable (K,) bool; j: the step's sample;
        0 <= near_lo <= near_hi: the levels' window (samples either side).

    RETURNED VALUE
        float: ``|median_k(median(hi_k) - median(lo_k))|`` (float64 arithmetic, the
        medians numpy's: the middle value, or the mean of the two middle ones).
    """
    K, J = prof.shape
    if j - near_hi < 0 or j + near_hi >= J:
        return -1.0
    nw = near_hi - near_lo + 1
    lo = np.empty(nw)
    hi = np.empty(nw)
    diff = np.empty(K)
    n = 0
    for k in range(K):
        if not usable[k]:
            continue
        for i in range(nw):
            lo[i] = np.float64(prof[k, j - near_hi + i])
            hi[i] = np.float64(prof[k, j + near_lo + i])
        diff[n] = np.median(hi) - np.median(lo)
        n += 1
    if n == 0:
        return -1.0
    return abs(np.median(diff[:n]))


@kernel
def bins_sign_k(bins, sgn, n_bins):
    """(n_bins,) int8 the clear sign per arc of the steps ``sgn`` (K,) (+1 / -1 where
    at least 0.6 of the arc's lines with a step agree; 0 mixed or none); ``bins``
    (K,): each line's arc (0 <= bins < n_bins)."""
    tot = np.zeros(n_bins)
    cnt = np.zeros(n_bins)
    for k in range(bins.shape[0]):
        s = np.sign(sgn[k])
        tot[bins[k]] += s
        cnt[bins[k]] += abs(s)
    out = np.zeros(n_bins, np.int8)
    for b in range(n_bins):
        if cnt[b] > 0 and abs(tot[b]) >= 0.6 * max(cnt[b], 1.0):
            out[b] = np.int8(np.sign(tot[b]))
    return out
