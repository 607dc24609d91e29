"""Compiled kernels of the cup rim's edge search (:mod:`.edges`): the predicted rim's
profiles in both raw views, the sub-pixel edge on each, their rectification, and the
per-view bookkeeping (visible share, gaps, polarity per arc, the prediction's error).

Each kernel is checked against the numpy implementation it replaced
(tests/targets/test_cup_rim_jit.py holds it as the reference). A rig's ``cams`` tuple
is that of :mod:`stereodist.geometry.rim_kernels`; ``tabs`` is ``(flat_left,
flat_right, params_left, params_right)`` of the two
:class:`~stereodist.geometry.rectify_table.RectifyTable`.
"""

from __future__ import annotations

import numpy as np

from stereodist.geometry.rectify_table_kernels import table_bilinear_k
from stereodist.geometry.rim_kernels import circle_points_k, raw_pixels_k
from stereodist.jit import kernel

__all__ = [
    "FLAT_TOL",
    "FLAT_TOL_INSIDE",
    "N_SUB",
    "POLARITY_BINS",
    "PROFILE_STEP_PX",
    "RECENTRE_PASSES",
    "curve_normals_k",
    "curves_k",
    "edges_rows_k",
    "info_k",
    "maps_k",
    "polarity_ask_k",
    "rectify_edges_k",
    "roi_maps_k",
    "shift_k",
    "trim_runs_k",
]

PROFILE_STEP_PX = 0.5
N_SUB = 12  # midpoint samples of the re-centred area window
RECENTRE_PASSES = 1  # re-centrings of the area window (a 2nd changes < 0.005 px)
FLAT_TOL = 0.12  # outside an edge the level is flat to this share of its contrast
FLAT_TOL_INSIDE = 0.12  # ... and inside (the rim top: up to its inner edge)
POLARITY_BINS = 36  # arcs of 10° with their own edge polarity (front / back of a cup)


@kernel
def curve_normals_k(q):
    """(N, 2) outward unit normals of a closed curve sampled in order (N, 2)."""
    n = q.shape[0]
    nrm = np.empty((n, 2))
    if n == 0:
        return nrm
    mx = 0.0
    my = 0.0
    for i in range(n):
        mx += q[i, 0]
        my += q[i, 1]
    mx /= n
    my /= n
    for i in range(n):
        i1 = i + 1 if i + 1 < n else i + 1 - n
        i0 = i - 1 if i >= 1 else i - 1 + n
        tx = q[i1, 0] - q[i0, 0]
        ty = q[i1, 1] - q[i0, 1]
        nx, ny = ty, -tx
        ln = np.sqrt(nx * nx + ny * ny)
        if ln <= 0:  # (NaN stays NaN)
            ln = 1.0
        nx /= ln
        ny /= ln
        if nx * (q[i, 0] - mx) + ny * (q[i, 1] - my) < 0:
            nx, ny = -nx, -ny
        nrm[i, 0] = nx
        nrm[i, 1] = ny
    return nrm


@kernel
def curves_k(c, n, r, m, cams):
    """The predicted rim in both raw views: (angles (m,), left (m, 2) and right (m, 2)
    raw pixels, their outward normals (m, 2) each). ``m`` <= 0: one profile per ~3 px
    of the left image's perimeter (``edges.n_profiles``, from 16 points)."""
    if m <= 0:
        th16 = np.arange(16) * (2 * np.pi / 16)
        nn = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        pl, _ = raw_pixels_k(circle_points_k(c, nn, r, th16), cams)
        per = 0.0
        for i in range(16):
            j = i + 1 if i < 15 else 0
            dx = pl[j, 0] - pl[i, 0]
            dy = pl[j, 1] - pl[i, 1]
            v = np.sqrt(dx * dx + dy * dy)
            if not np.isnan(v):
                per += v
        if not np.isfinite(per):
            per = 300.0
        m = int(min(max(per / 3.0, 48.0), 100.0))
    th = np.arange(m) * (2 * np.pi / m)
    nn = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    ql, qr = raw_pixels_k(circle_points_k(c, nn, r, th), cams)
    return th, ql, qr, curve_normals_k(ql), curve_normals_k(qr)


@kernel
def maps_k(q, m, te, w, h, band):
    """The profiles of one view: which (those near the image, ``sel`` (K,)), their
    sample maps (K, L) float32 relative to the ROI ``x0, y0, x1, y1`` of the image they
    span (one pixel beyond, clipped), whether each is wholly inside the image (K,),
    and whether the ROI is usable (>= 2 px each way)."""
    n = q.shape[0]
    L = te.shape[0]
    keep = np.zeros(n, np.bool_)
    for i in range(n):
        keep[i] = (
            q[i, 0] > -band
            and q[i, 0] < w + band
            and q[i, 1] > -band
            and q[i, 1] < h + band
            and abs(m[i, 0]) <= 1.0
            and abs(m[i, 1]) <= 1.0
        )
    sel = np.flatnonzero(keep)
    k = sel.shape[0]
    mx = np.empty((k, L))
    my = np.empty((k, L))
    inside = np.ones(k, np.bool_)
    xmin, ymin, xmax, ymax = np.inf, np.inf, -np.inf, -np.inf
    for a in range(k):
        i = sel[a]
        for j in range(L):
            x = q[i, 0] + m[i, 0] * te[j]
            y = q[i, 1] + m[i, 1] * te[j]
            mx[a, j] = x
            my[a, j] = y
            xmin, xmax = min(xmin, x), max(xmax, x)
            ymin, ymax = min(ymin, y), max(ymax, y)
            if not (x >= 0 and x <= w - 1 and y >= 0 and y <= h - 1):
                inside[a] = False
    mx32 = np.empty((k, L), np.float32)
    my32 = np.empty((k, L), np.float32)
    if k == 0:
        return sel, mx32, my32, 0, 0, 0, 0, inside, False
    x0 = max(int(np.floor(xmin)) - 1, 0)
    y0 = max(int(np.floor(ymin)) - 1, 0)
    x1 = min(int(np.ceil(xmax)) + 2, w)
    y1 = min(int(np.ceil(ymax)) + 2, h)
    for a in range(k):
        for j in range(L):
            mx32[a, j] = mx[a, j] - x0
            my32[a, j] = my[a, j] - y0
    return sel, mx32, my32, x0, y0, x1, y1, inside, x1 - x0 >= 2 and y1 - y0 >= 2


@kernel
def edges_rows_k(
    prof, inside, sel, pts, nrm, pol, ns, k_lvl, k_flat, te, min_contrast, e, ok, sign,
    flat, o,
):  # fmt: skip
    """The edge on each sampled profile (K, o + L) of rows ``sel`` (K,) of the curve
    ``pts``, ``nrm`` (N, 2) with the polarity asked per profile ``pol`` (N,), written
    into rows ``sel`` of ``e`` (N, 2) (left NaN where none), ``ok`` (N,), ``sign``
    (N,) (see :func:`.edges.edge_profiles`). ``flat`` (N,): the side whose level must
    be flat ``k_flat`` samples beyond the edge's level, per profile: +1 outside, -1
    inside (the profile then starts ``o`` = ``k_flat`` samples earlier; ``te`` is
    the positions of the samples after those), 0 neither."""
    step = PROFILE_STEP_PX
    half_w = (k_lvl + 0.5) * step
    last = te.shape[0] - 1
    nw = 2 * k_lvl + 2  # samples of the first area window, t_a .. t_b
    off = np.empty(N_SUB + 2)
    off[0] = -1.0
    off[N_SUB + 1] = 1.0
    for s in range(N_SUB):
        off[s + 1] = (s + 0.5) / N_SUB * 2 - 1  # midpoints in (-1, 1)
    off *= half_w
    pv = np.empty(N_SUB + 2)
    for a in range(prof.shape[0]):
        p = prof[a, o:]
        row = sel[a]
        want = pol[row]
        fs = flat[row]
        # candidates: local maxima of |gradient| (g_j = core_{j+1} - core_j at t_j +
        # step / 2) with levels k_lvl samples either side that differ by >= min_contrast
        best = np.inf
        jb = -1
        for j in range(1, ns - 2):
            gj = np.float64(p[k_lvl + j + 1]) - np.float64(p[k_lvl + j])
            ag = abs(gj)
            agm = abs(np.float64(p[k_lvl + j]) - np.float64(p[k_lvl + j - 1]))
            agp = abs(np.float64(p[k_lvl + j + 2]) - np.float64(p[k_lvl + j + 1]))
            if not (ag >= agm and ag > agp):
                continue
            lo = np.float64(p[j])
            hi = np.float64(p[j + 1 + 2 * k_lvl])
            contrast = hi - lo
            ac = abs(contrast)
            if not ac >= min_contrast:
                continue
            # the step itself, not a ripple beside it whose level window reaches the
            # step: a blurred step of contrast C has a steepest sample difference of
            # about C · step / (√(2π) σ), ≥ 0.1 C for a blur σ up to 2 px
            if not ag >= 0.1 * ac:
                continue
            if not contrast * gj > 0:  # the same sign (contrast is not 0 here)
                continue
            # on one side the level must be flat a little further on: outside (away
            # from the cup) a step against the face's texture, a lip or a hand's edge
            # is biased, not the rim's; inside, the rim's top is flat up to its inner
            # edge (a band printed on the wall outside it is not)
            if fs > 0:
                far = np.float64(p[j + 1 + 2 * k_lvl + k_flat])
                if not abs(far - hi) <= FLAT_TOL * ac:
                    continue
            elif fs < 0 and o >= k_flat:
                near = np.float64(prof[a, o + j - k_flat])
                if not abs(near - lo) <= FLAT_TOL_INSIDE * ac:
                    continue
            if want != 0 and np.sign(gj) != want:
                continue
            dist = abs((j - (ns - 1) / 2) * step + step / 2)
            if dist < best:
                best = dist
                jb = j
        if jb < 0 or not inside[a]:
            continue
        j = jb
        # the edge by its area: between the levels lo (at t_a) and hi (at t_b) a step
        # at t_e has ∫ (p - lo) / (hi - lo) dt = t_b - t_e. Pixel integration and a
        # symmetric blur preserve that area, so unlike a 50 % crossing of
        # interpolated samples this has no bias that depends on the edge's sub-pixel
        # phase (measured: 0.12 px max, 0.02 px mean for the crossing on a blurred
        # step; < 0.01 px for the area). The area first in the window at the
        # steepest interval, then in a window centred exactly on the estimate (the
        # profile interpolated linearly, ends included): a window off-centre by a
        # fraction of a sample would cut the blurred step's tails unevenly
        lo = np.float64(p[j])
        c_ = np.float64(p[j + 1 + 2 * k_lvl]) - lo
        den = c_ if c_ != 0 else 1.0
        acc = 0.0
        for t in range(1, nw - 1):
            acc += (np.float64(p[j + t]) - lo) / den
        area = step * (acc + 0.5 * (0.0 + (np.float64(p[j + nw - 1]) - lo) / den))
        tc = te[j + 2 * k_lvl + 1] - area
        for _ in range(RECENTRE_PASSES):
            tc = min(max(tc, te[0] + half_w), te[last] - half_w)
            for t in range(N_SUB + 2):
                fi = (tc + off[t] - te[0]) / step
                i0 = min(max(int(np.floor(fi)), 0), last - 1)
                fr = fi - i0
                p0 = np.float64(p[i0])
                pv[t] = p0 + (np.float64(p[i0 + 1]) - p0) * fr
            lo_, hi_ = pv[0], pv[N_SUB + 1]
            d_ = hi_ - lo_ if hi_ - lo_ != 0 else 1.0
            acc = 0.0
            for t in range(1, N_SUB + 1):
                acc += (pv[t] - lo_) / d_
            area = (2 * half_w / N_SUB) * acc
            tc = tc + half_w - area
        tj = (j - (ns - 1) / 2) * step
        if not abs(tc - (tj + 0.5 * step)) < 1.0:  # a clean step: the area agrees
            continue
        e[row, 0] = pts[row, 0] + nrm[row, 0] * tc
        e[row, 1] = pts[row, 1] + nrm[row, 1] * tc
        ok[row] = True
        gj = np.float64(p[k_lvl + j + 1]) - np.float64(p[k_lvl + j])
        sign[row] = np.int8(np.sign(gj))


@kernel
def trim_runs_k(ok, lo, hi, k):
    """``ok[lo:hi]`` of a closed sequence, set False within ``k`` of a False one (in
    place)."""
    n = hi - lo
    bad = np.zeros(n, np.bool_)
    for i in range(n):
        bad[i] = not ok[lo + i]
    for i in range(n):
        if bad[i]:
            for d in range(-k, k + 1):
                ok[lo + (i + d) % n] = False


@kernel
def rectify_edges_k(e, ok, nq0, m_all, tabs, k_trim):
    """Both views' edges (N, 2) (the first ``nq0`` left): those found (``ok`` (N,))
    and inside the lookup tables, runs trimmed by ``k_trim`` (``ok`` updated in
    place), rectified. Returns ((M, 2) rectified pixels, (M, 2) residual gradients
    ``g = Dᵀ m`` with ``D = d raw / d rect`` and ``m`` the profile directions
    ``m_all`` (N, 2), (M,) the view of each point, the number of left points)."""
    fl, fr, gl, gr = tabs
    n = e.shape[0]
    for i in range(n):
        if ok[i]:
            gt = gl if i < nq0 else gr
            fx = e[i, 0] - gt[0]
            fy = e[i, 1] - gt[1]
            ok[i] = fx >= 0 and fx < gt[3] - 1 and fy >= 0 and fy < gt[2] - 1
    # the ends of a visible run sit next to an occluder's edge or the image border,
    # whose blur biases them: keep points with found neighbours
    trim_runs_k(ok, 0, nq0, k_trim)
    trim_runs_k(ok, nq0, n, k_trim)
    cnt = 0
    n_left = 0
    for i in range(n):
        if ok[i]:
            cnt += 1
            if i < nq0:
                n_left += 1
    u = np.empty((cnt, 2))
    g = np.empty((cnt, 2))
    view = np.zeros(cnt, np.intp)
    J = np.empty((2, 2))
    a = 0
    for i in range(n):
        if not ok[i]:
            continue
        if i < nq0:
            table_bilinear_k(fl, int(gl[3]), gl[0], gl[1], e[i, 0], e[i, 1], u[a], J)
        else:
            table_bilinear_k(fr, int(gr[3]), gr[0], gr[1], e[i, 0], e[i, 1], u[a], J)
            view[a] = 1
        # g = Dᵀ m with D = J⁻¹ (the 2x2 inverse written out)
        det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        g[a, 0] = (J[1, 1] * m_all[i, 0] - J[1, 0] * m_all[i, 1]) / det
        g[a, 1] = (-J[0, 1] * m_all[i, 0] + J[0, 0] * m_all[i, 1]) / det
        a += 1
    return u, g, view, n_left


@kernel
def polarity_ask_k(theta, pol_l, pol_r, nq0, nq1):
    """(nq0 + nq1,) the polarity asked of each profile of both views (at the angles
    ``theta`` (nq0,) = (nq1,)) from the last pair's per-arc polarity (POLARITY_BINS,)
    per view."""
    out = np.zeros(nq0 + nq1, np.int8)
    two_pi = 2 * np.pi
    for i in range(nq0 + nq1):
        k = i if i < nq0 else i - nq0
        b = int(np.floor(np.mod(theta[k], two_pi) / two_pi * POLARITY_BINS)) % POLARITY_BINS
        out[i] = pol_l[b] if i < nq0 else pol_r[b]
    return out


@kernel
def info_k(th_l, th_r, e_l, e_r, n_l, n_r, s_l, s_r, theta, use_theta):
    """Per view: the visible share (2,), the largest unseen arc (2,) (degrees), the
    rim image's perimeter (2,) (px, from the found edges; -1 when fewer than half
    were found), and with ``use_theta`` the edge polarity per arc (2, POLARITY_BINS)
    for the next pair (+1 / -1, 0 unknown or mixed: the next pair's profiles accept
    only edges of that polarity, so the rim's inner edge, the opposite step, is not
    taken for it) from the profiles' angles ``theta`` and their edges' polarity."""
    vis = np.zeros(2)
    gaps = np.zeros(2)
    per = np.full(2, -1.0)
    pol = np.zeros((2, POLARITY_BINS), np.int8)
    two_pi = 2 * np.pi
    for v in range(2):
        th = th_l if v == 0 else th_r
        e = e_l if v == 0 else e_r
        n_prof = n_l if v == 0 else n_r
        sg = s_l if v == 0 else s_r
        # the rim image's perimeter: the polygon of the found edges, scaled
        nf = 0
        for i in range(e.shape[0]):
            if not np.isnan(e[i, 0]):
                nf += 1
        if nf > 0.5 * n_prof:
            acc = 0.0
            first, prev = -1, -1
            for i in range(e.shape[0]):
                if np.isnan(e[i, 0]):
                    continue
                if prev >= 0:
                    dx, dy = e[i, 0] - e[prev, 0], e[i, 1] - e[prev, 1]
                    acc += np.sqrt(dx * dx + dy * dy)
                else:
                    first = i
                prev = i
            dx, dy = e[first, 0] - e[prev, 0], e[first, 1] - e[prev, 1]
            acc += np.sqrt(dx * dx + dy * dy)
            per[v] = acc * n_prof / nf
        vis[v] = min(1.0, len(th) / max(n_prof, 1))
        if len(th) < 2:
            gaps[v] = 360.0
        else:
            srt = np.sort(np.mod(th, two_pi))
            d = srt[0] + two_pi - srt[-1]
            for i in range(1, len(srt)):
                d = max(d, srt[i] - srt[i - 1])
            gaps[v] = np.degrees(d)
        if use_theta:
            tot = np.zeros(POLARITY_BINS)
            cnt = np.zeros(POLARITY_BINS)
            for i in range(len(sg)):
                b = int(np.floor(np.mod(theta[i], two_pi) / two_pi * POLARITY_BINS))
                b %= POLARITY_BINS
                tot[b] += sg[i]
                cnt[b] += abs(sg[i])
            for b in range(POLARITY_BINS):
                if cnt[b] > 0 and abs(tot[b]) >= 0.6 * max(cnt[b], 1.0):
                    pol[v, b] = np.int8(np.sign(tot[b]))
    return vis, gaps, per, pol


@kernel
def shift_k(c, n, r, th, cams, ql, ml, qr, mr, okl, okr):
    """How far the fitted rim (c, n, r) moved from the predicted curves ``ql``,
    ``qr`` (N, 2) along their normals ``ml``, ``mr`` at the profiles that found the
    rim (``okl``, ``okr``) (px, the largest of both views; NaN ignored), and the raw
    pixels (1, 2) of its centre in each view."""
    nn = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    X = np.empty((len(th) + 1, 3))
    X[: len(th)] = circle_points_k(c, nn, r, th)
    X[len(th)] = c
    fl, fr = raw_pixels_k(X, cams)
    shift = 0.0
    for v in range(2):
        f = fl if v == 0 else fr
        q = ql if v == 0 else qr
        m = ml if v == 0 else mr
        ok = okl if v == 0 else okr
        for i in range(len(th)):
            if ok[i]:
                d = abs((f[i, 0] - q[i, 0]) * m[i, 0] + (f[i, 1] - q[i, 1]) * m[i, 1])
                if d > shift:
                    shift = d
    k = len(th)
    return shift, fl[k : k + 1].copy(), fr[k : k + 1].copy()


@kernel
def roi_maps_k(mx, my, w, h):
    """The ROI and the maps of :func:`.edges.remap_roi`: the box of the finite sample
    positions (``mx``, ``my``) (K, J) raw pixels, one pixel beyond (two after the
    ceiling), clipped to the image (w, h), and the positions relative to it as float32
    (-1e4 where not finite: a border sample). Each coordinate is first clamped to
    [-1, w] (x) and [-1, h] (y): a sample outside repeats the border either way, and a
    ring that projects near a camera's plane (1e20 px) must not overflow the integer
    box (which gave an empty ROI: ``cv2.remap``'s ``!_src.empty()``, random-8).

    RETURNED VALUE
        (usable: some position finite and the ROI >= 2 px each way; x0, y0, x1, y1;
        fx (K, J) float32, fy (K, J) float32 (empty when not usable)).
    """
    K, J = mx.shape
    xmin, ymin, xmax, ymax = np.inf, np.inf, -np.inf, -np.inf
    for k in range(K):
        for j in range(J):
            x = mx[k, j]
            y = my[k, j]
            if np.isfinite(x) and np.isfinite(y):
                x = min(max(x, -1.0), float(w))
                y = min(max(y, -1.0), float(h))
                xmin = min(xmin, x)
                xmax = max(xmax, x)
                ymin = min(ymin, y)
                ymax = max(ymax, y)
    empty = np.empty((0, 0), np.float32)
    if not xmin <= xmax:  # no finite position
        return False, 0, 0, 0, 0, empty, empty
    x0 = max(int(np.floor(xmin)) - 1, 0)
    y0 = max(int(np.floor(ymin)) - 1, 0)
    x1 = min(int(np.ceil(xmax)) + 2, w)
    y1 = min(int(np.ceil(ymax)) + 2, h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return False, x0, y0, x1, y1, empty, empty
    fx = np.empty((K, J), np.float32)
    fy = np.empty((K, J), np.float32)
    for k in range(K):
        for j in range(J):
            x = mx[k, j]
            y = my[k, j]
            if np.isfinite(x) and np.isfinite(y):
                fx[k, j] = np.float32(min(max(x, -1.0), float(w)) - x0)
                fy[k, j] = np.float32(min(max(y, -1.0), float(h)) - y0)
            else:
                fx[k, j] = np.float32(-1e4)
                fy[k, j] = np.float32(-1e4)
    return True, x0, y0, x1, y1, fx, fy
