"""Compiled kernel of ``face_open``: the mouth's midline profile read for an opening.

:func:`opening_profile_k` is the whole of :func:`stereodist.targets.face_open.
measure_opening` after its two ``cv2.remap`` calls (the profile's samples across the
midline, the skin above the upper lip): the samples' means, the upper lip's colour,
the opening's classes and runs, the two edges refined to the steepest change of the
smoothed luminance, and the lower lip's colour check, in one call (the numpy version
was ~0.6 ms per view in ~150 small array operations; tests/targets/
test_face_open_kernels.py checks the kernel against that readable numpy reference on
synthetic and rendered mouths).

SYNOPSIS
    >>> import numpy as np
    >>> samples = np.full((40, 5, 3), 120, np.uint8)
    >>> t = np.arange(40.0) - 4.0
    >>> mx = np.full((40, 5), 10.0, np.float32)
    >>> skin = np.full((5, 3), 120.0)
    >>> opening_profile_k(samples, mx, mx, 100, 100, t, skin, 50.0, 8.0, 16.0, True, 1.0, 0.05)[0]
    0
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from stereodist.jit import inline_kernel, kernel, warm

# result codes of opening_profile_k (face_open.Opening.state)
NONE, OPEN, HIDDEN, UNCLEAR = 0, 1, 2, 3
STATES = ("none", "open", "hidden", "unclear")

# the thresholds of the reading (face_open's module docstring)
DARK = 0.62  # opening: darker than this share of the upper lip's luminance ...
BRIGHT = 1.05  # ... or brighter than this share and less saturated (teeth) ...
TEETH_SAT = 0.6  # ... than this share of the upper lip's saturation ((max - min) / max)
# the samples just past landmark 0 are skin, not lip, when brighter than the most
# saturated part of the upper lip (from there to the model's inner-lip midpoint) and
# less saturated than this share of it (0.6 before 24 Dec: the astronaut's pale pink
# skin, ~0.6 of her lip's saturation, was taken for the lip, and her teeth, no brighter
# than that skin, were not told from it: the upper edge 8-16 px low)
LIP_SKIN_SAT = 1.0
# ... and what face_open.opening_edges, which finds the line between a photo's lips
# where the face generator (stereodist.sim.faces) opens them, uses: the value the
# generator's truth was made with, so that tuning the reading does not move the truth
# it is measured against (with 1.0 qian's photo line read 3.5 mm, not 4.9, and her
# opened mouths were cut elsewhere)
PHOTO_LIP_SKIN_SAT = 0.6
# a grey photo's upper lip: its luminance from the samples within this share of the
# mouth's width of landmark 0 (skin and lip alike there), not just inside it (a thin
# or far lip: that window reached the teeth, whose edge to the cavity was then taken
# for the lip's: takeo opened 10 mm at 250 mm read -2.4 +- 0.8 and +3.8 +- 1.2 mm)
GREY_LIP_WINDOW = 0.05
GREY_TEETH = 1.25  # a grey photo's teeth: brighter than this share of the lips' luminance
LOWER_LIP_SHARE = 0.06  # the lower lip checked over this share of the mouth's width ...
LIP_RED_SHARE = 0.4  # ... at least this share of the face's red excess ((R / sum) - 1/3) ...
LIP_Y_MAX = 2.5  # ... at most this times its luminance (a lit lower lip, a shaded upper one)
GREY_RED = 0.025  # a face redder than grey by less than this: a grey photo
LIP_BUMP = 0.15  # a gap in the opening brighter than both its ends by this x the lip's: a lip
WY = (0.114, 0.587, 0.299)  # BGR luminance weights


@inline_kernel
def _red(b: float, g: float, r: float) -> float:
    """Red chromaticity less 1/3 of a BGR colour."""
    return r / max(b + g + r, 1.0) - 1.0 / 3.0


@inline_kernel
def _median3(c: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.float64]:
    """(3,) per-channel median of the rows of ``c`` (N, 3) where ``mask``."""
    out = np.empty(3)
    for ch in range(3):
        out[ch] = np.median(c[mask, ch])
    return out


@inline_kernel
def _steepest(
    t: NDArray[np.float64],
    grad: NDArray[np.float64],
    k: float,
    reach: int,
    lo_limit: float,
    hi_limit: float,
    sign: int,
) -> float:
    """face_open's edge refinement: the profile position of the largest |gradient|
    (``sign`` +1 / -1: rise / fall only) within ``reach`` samples of ``k`` and within
    ``[lo_limit, hi_limit]``, sub-sample by a parabola through the peak."""
    n = len(t)
    lo = max(0, math.floor(max(k - reach, lo_limit)))
    hi = min(n - 1, math.ceil(min(k + reach, hi_limit)))
    step = t[1] - t[0]
    if hi <= lo:
        return t[0] + k * step
    m = hi - lo + 1
    seg = np.empty(m)
    for i in range(m):
        v = grad[lo + i]
        if sign == 0:
            seg[i] = abs(v)
        else:
            seg[i] = max(sign * v, 0.0)
    i = int(np.argmax(seg))
    sub = 0.0
    if 0 < i < m - 1:
        den = seg[i - 1] - 2 * seg[i] + seg[i + 1]
        sub = 0.5 * (seg[i - 1] - seg[i + 1]) / den if den < 0 else 0.0
    return t[0] + (lo + i + sub) * step


@kernel
def opening_profile_k(
    samples: NDArray[np.uint8],
    mx: NDArray[np.float32],
    my: NDArray[np.float32],
    width_px: int,
    height_px: int,
    t: NDArray[np.float64],
    skin: NDArray[np.float64],
    width: float,
    t13: float,
    t_mid: float,
    check_lower_lip: bool,
    lip_skin_sat: float,
    grey_lip_window: float,
) -> tuple[int, float, float]:
    """The opening on a mouth's midline profile (face_open.measure_opening).

    ARGUMENTS
        samples: (T, A, 3) BGR samples, A across the midline at each profile position
        (``cv2.remap`` of the view at ``mx``, ``my``, border 0). mx, my: (T, A) their
        raw pixel positions (a row with any outside the view's ``width_px`` x
        ``height_px`` is not used). t: (T,) the positions along the midline (px from
        landmark 0, one a step). skin: (S, 3) BGR samples of the skin above the upper
        lip. width: the mouth's width (px). t13, t_mid: the model's upper inner-lip
        point and inner-lip midpoint along the midline. check_lower_lip: the opening
        must be followed by a lower lip. lip_skin_sat, grey_lip_window:
        :data:`LIP_SKIN_SAT`, :data:`GREY_LIP_WINDOW` (the generator's truth on its
        photos: :data:`PHOTO_LIP_SKIN_SAT`, 0: the window just inside landmark 0).

    RETURNED VALUE
        ``(code, ta, tb)``: ``code`` one of NONE, OPEN, HIDDEN, UNCLEAR (:data:`STATES`);
        for OPEN and HIDDEN the upper and lower edges' positions along ``t`` (else NaN).
    """
    T, A, _ = samples.shape
    nan = math.nan
    prof = np.zeros((T, 3))
    inside = np.ones(T, np.bool_)
    Y = np.empty(T)
    sat = np.empty(T)
    for i in range(T):
        for a in range(A):
            for ch in range(3):
                prof[i, ch] += samples[i, a, ch]
            x, y = mx[i, a], my[i, a]
            if not (x >= 0 and y >= 0 and x <= width_px - 1 and y <= height_px - 1):
                inside[i] = False
        for ch in range(3):
            prof[i, ch] /= A
        b, g, r = prof[i, 0], prof[i, 1], prof[i, 2]
        Y[i] = b * WY[0] + g * WY[1] + r * WY[2]
        hi = max(b, g, r)
        sat[i] = (hi - min(b, g, r)) / max(hi, 1.0)
    # the upper lip's colour just inside its outer edge ...
    hi_lip = max(min(0.08 * width, 0.8 * t13), 0.03 * width)
    lip = (t > 0.02 * width) & (t < hi_lip) & inside
    if lip.sum() < 1:
        lip = (np.abs(t - 0.5 * t13) <= 1.0) & inside
    upper = (t > 0.02 * width) & (t < max(t_mid, 0.06 * width)) & inside
    grey = False
    if upper.sum() >= 1:
        cu = _median3(prof, upper)
        grey = _red(cu[0], cu[1], cu[2]) < GREY_RED
    skin_c = np.empty(3)
    for ch in range(3):
        skin_c[ch] = np.median(skin[:, ch])
    y_skin = skin_c[0] * WY[0] + skin_c[1] * WY[1] + skin_c[2] * WY[2]
    if lip.sum() >= 1:
        cl = _median3(prof, lip)
        if (
            _red(cl[0], cl[1], cl[2]) < GREY_RED <= _red(skin_c[0], skin_c[1], skin_c[2])
            and np.median(Y[lip]) > y_skin
        ):
            return UNCLEAR, nan, nan
    if upper.sum() >= 3 and not grey:
        cand = upper & (Y >= 0.5 * Y[upper].max())
        p70 = np.percentile(sat[cand], 70)
        sat_lip2 = cand & (sat >= p70)
        if lip.sum() < 1 or (
            np.median(Y[sat_lip2]) < np.median(Y[lip])
            and np.median(sat[lip]) < lip_skin_sat * np.median(sat[sat_lip2])
        ):
            lip = sat_lip2
    if grey and grey_lip_window > 0:
        around = (np.abs(t) <= grey_lip_window * width) & inside
        if around.sum() >= 1:
            lip = around
    if lip.sum() < 1:
        return NONE, nan, nan
    y_lip = np.median(Y[lip])
    if not y_lip > 5:
        return NONE, nan, nan
    sat_lip = np.median(sat[lip])
    t_lip0 = t[lip].min()
    dark = Y < DARK * y_lip
    opening = np.empty(T, np.bool_)
    for i in range(T):
        if grey:
            teeth = Y[i] > GREY_TEETH * y_lip
        else:
            teeth = Y[i] > BRIGHT * y_lip and sat[i] < TEETH_SAT * sat_lip
        opening[i] = (dark[i] or teeth) and inside[i] and t[i] > t_lip0
    idx = np.nonzero(opening)[0]
    n_idx = len(idx)
    if n_idx == 0:
        return NONE, nan, nan
    # runs of opening: split where the step is long, or where the band between two
    # samples rises above both by LIP_BUMP x the lip's luminance (face_open._run_breaks)
    max_gap = max(3.0, 0.05 * width)
    starts = [0]
    for j in range(n_idx - 1):
        a_, b_ = idx[j], idx[j + 1]
        step = b_ - a_
        brk = step > max_gap
        if step > 1 and not brk:
            top = Y[a_ + 1 : b_].max()
            if top > max(Y[a_], Y[b_]) + LIP_BUMP * y_lip:
                brk = True
        if brk:
            starts.append(j + 1)
    k_mid = int(np.argmin(np.abs(t - t_mid)))
    best_miss = -1
    a = b = 0
    for r in range(len(starts)):
        s0 = starts[r]
        s1 = starts[r + 1] - 1 if r + 1 < len(starts) else n_idx - 1
        r0, r1 = idx[s0], idx[s1]
        miss = 0 if r0 <= k_mid <= r1 else min(abs(r0 - k_mid), abs(r1 - k_mid))
        if best_miss < 0 or miss < best_miss:
            best_miss, a, b = miss, r0, r1
    if best_miss > 0.25 * width:
        return NONE, nan, nan
    # teeth hang from the upper lip: the run ends at its last dark sample
    for i in range(b, a - 1, -1):
        if dark[i]:
            b = i
            break
    reach = max(3, round(0.05 * width))
    sm = max(0.7, 0.008 * width)
    h = math.ceil(3 * sm)
    kl = 2 * h + 1
    g = np.empty(kl)
    for j in range(kl):
        g[j] = math.exp(-0.5 * ((j - h) / sm) ** 2)
    g /= g.sum()
    Ys = np.zeros(T)
    for i in range(T):
        acc = 0.0
        for j in range(kl):
            q = min(max(i + j - h, 0), T - 1)
            acc += Y[q] * g[kl - 1 - j]
        Ys[i] = acc
    grad = np.empty(T)
    if T == 1:
        grad[0] = 0.0
    else:
        grad[0] = Ys[1] - Ys[0]
        grad[T - 1] = Ys[T - 1] - Ys[T - 2]
        for i in range(1, T - 1):
            grad[i] = 0.5 * (Ys[i + 1] - Ys[i - 1])
    mid = 0.5 * (a + b)
    sgn = 1 if dark[b] else 0
    tb = _steepest(t, grad, b + 0.5, reach, max(b - 2.0, mid), math.inf, sgn)
    ta = _steepest(t, grad, a - 0.5, reach, -math.inf, min(a + 2.0, mid), 0)
    if not tb > ta:
        return NONE, nan, nan
    if check_lower_lip:
        span = max(3.0, LOWER_LIP_SHARE * width)
        after = (t > tb + 1.0) & (t <= tb + 1.0 + span) & inside
        if after.sum() < 2:
            return HIDDEN, ta, tb
        n_lip = int(lip.sum())
        both = np.empty((len(skin) + n_lip, 3))
        both[: len(skin)] = skin
        k = len(skin)
        for i in range(T):
            if lip[i]:
                both[k] = prof[i]
                k += 1
        ref = np.empty(3)
        for ch in range(3):
            ref[ch] = np.median(both[:, ch])
        c = _median3(prof, after)
        y_c = c[0] * WY[0] + c[1] * WY[1] + c[2] * WY[2]
        y_ref = ref[0] * WY[0] + ref[1] * WY[1] + ref[2] * WY[2]
        r_ref = _red(ref[0], ref[1], ref[2])
        ok = y_c <= LIP_Y_MAX * y_ref and (
            r_ref < GREY_RED or _red(c[0], c[1], c[2]) >= LIP_RED_SHARE * r_ref
        )
        if not ok:
            return HIDDEN, ta, tb
    return OPEN, ta, tb


def warm_kernels() -> None:
    """Compile the kernel now (before a source starts: :mod:`stereodist.jit`)."""
    s = np.full((40, 5, 3), 120, np.uint8)
    m = np.full((40, 5), 10.0, np.float32)
    warm(opening_profile_k, s, m, m, 100, 100, np.arange(40.0) - 4.0,
         np.full((5, 3), 120.0), 50.0, 8.0, 16.0, True, LIP_SKIN_SAT, GREY_LIP_WINDOW)  # fmt: skip
