"""face_open_kernels.opening_profile_k (inside face_open.measure_opening) against the
readable numpy reference it replaced (below: the code of measure_opening before the
kernel), on synthetic mouth profiles (random bands of skin, lip, teeth, cavity, lower
lip, blur and noise, the landmarks moved at random) and on rendered open mouths of the
simulator's face generator (the astronaut, no download; the landmarks from the
truth's lip points, moved at random). The two must give the same state and the same
edges (to 1e-6 px: the kernel sums in another order)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from stereodist.targets.face_open import LM_CORNERS, Opening, measure_opening
from stereodist.targets.face_open_kernels import (
    BRIGHT,
    DARK,
    GREY_LIP_WINDOW,
    GREY_RED,
    GREY_TEETH,
    LIP_BUMP,
    LIP_RED_SHARE,
    LIP_SKIN_SAT,
    LIP_Y_MAX,
    LOWER_LIP_SHARE,
    PHOTO_LIP_SKIN_SAT,
    TEETH_SAT,
)

LM_UPPER_OUTER, LM_UPPER_INNER, LM_LOWER_INNER, LM_LOWER_OUTER = 0, 13, 14, 17


def _reference(
    image,
    landmarks,
    *,
    check_lower_lip=True,
    lip_skin_sat=LIP_SKIN_SAT,
    grey_lip_window=GREY_LIP_WINDOW,
):
    """face_open.measure_opening before the kernel (numpy, readable)."""
    p0 = landmarks[LM_UPPER_OUTER]
    p13 = landmarks[LM_UPPER_INNER]
    p14 = landmarks[LM_LOWER_INNER]
    p17 = landmarks[LM_LOWER_OUTER]
    width = float(np.linalg.norm(landmarks[LM_CORNERS[1]] - landmarks[LM_CORNERS[0]]))
    none = Opening("none")
    if not width > 4:
        return none
    u = p17 - p0
    ln = float(np.linalg.norm(u))
    if ln < 1e-3:
        return none
    u /= ln
    nrm = np.array([-u[1], u[0]])
    t13 = float((p13 - p0) @ u)
    t_mid = float((0.5 * (p13 + p14) - p0) @ u)
    # from just above the upper lip's outer edge down past the lower lip, one pixel a step
    t = np.arange(-0.1 * ln, ln + 1.2 * width, 1.0)
    across = np.arange(-2.0, 2.5, 1.0)
    P = p0[None, None, :] + t[:, None, None] * u + across[None, :, None] * nrm
    mx = P[..., 0].astype(np.float32)
    my = P[..., 1].astype(np.float32)
    prof = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    prof = prof.astype(np.float64).mean(axis=1)  # (T, 3) BGR
    inside = (mx >= 0).all(1) & (my >= 0).all(1)
    inside &= (mx <= image.shape[1] - 1).all(1) & (my <= image.shape[0] - 1).all(1)
    Y = prof @ np.array([0.114, 0.587, 0.299])
    hi = prof.max(1)
    sat = (hi - prof.min(1)) / np.maximum(hi, 1.0)
    # the upper lip's colour: just inside its outer edge (1-4 mm of a 50 mm mouth; the
    # model's inner-lip point 13 is no ruler on an open mouth: it drifts into it) ...
    lip = (t > 0.02 * width) & (t < max(min(0.08 * width, 0.8 * t13), 0.03 * width)) & inside
    if lip.sum() < 1:
        lip = (np.abs(t - 0.5 * t13) <= 1.0) & inside
    # ... or, when those are skin (darker and much more saturated), the most
    # saturated part (not dark: the cavity is saturated too) from there to the model's
    # inner-lip midpoint: on an open mouth the model's landmark 0 can sit on the skin
    # above a lip it has lost. A grey photo (under a
    # tinted lamp: no redder than grey) has no saturation to go by.
    upper = (t > 0.02 * width) & (t < max(t_mid, 0.06 * width)) & inside
    grey = upper.sum() >= 1 and _red_excess(np.median(prof[upper], 0)) < GREY_RED
    # the skin above the upper lip's outer edge (the lower lip's check compares with it)
    s_ = np.arange(0.1 * ln, 0.3 * ln + 1.0, 1.0)
    Ps = p0[None, :] - s_[:, None] * u
    skin = cv2.remap(
        image, Ps[:, 0:1].astype(np.float32), Ps[:, 1:2].astype(np.float32),
        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE,
    ).reshape(-1, 3).astype(np.float64)  # fmt: skip
    w = np.array([0.114, 0.587, 0.299])
    skin_c = np.median(skin, 0)
    if (
        lip.sum() >= 1
        and _red_excess(np.median(prof[lip], 0)) < GREY_RED <= _red_excess(skin_c)
        and float(np.median(Y[lip])) > float(skin_c @ w)
    ):
        # no colour where the upper lip should be, on a coloured face: the model's
        # upper lip point sits in a wide opening, on the teeth (the astronaut opened
        # 40 mm at 150 mm, 20° tilt, read 10.7 mm short, the teeth taken for the lip)
        return Opening("unclear")
    if upper.sum() >= 3 and not grey:
        cand = upper & (Y >= 0.5 * float(Y[upper].max()))
        sat_lip2 = cand & (sat >= np.percentile(sat[cand], 70))
        # (the skin is much less saturated than the lip; a lip's own darker, more
        # saturated lower part is no reason to move: LIP_SKIN_SAT)
        if lip.sum() < 1 or (
            float(np.median(Y[sat_lip2])) < float(np.median(Y[lip]))
            and float(np.median(sat[lip])) < lip_skin_sat * float(np.median(sat[sat_lip2]))
        ):
            lip = sat_lip2
    if grey and grey_lip_window > 0:  # a grey lip: around landmark 0 (GREY_LIP_WINDOW)
        around = (np.abs(t) <= grey_lip_window * width) & inside
        if around.sum() >= 1:
            lip = around
    if lip.sum() < 1:
        return none
    y_lip = float(np.median(Y[lip]))
    if not y_lip > 5:
        return none
    sat_lip = float(np.median(sat[lip]))
    dark = Y < DARK * y_lip
    if not grey:
        teeth = (Y > BRIGHT * y_lip) & (sat < TEETH_SAT * sat_lip)
    else:  # a grey photo's lips are unsaturated: teeth are only much brighter
        teeth = Y > GREY_TEETH * y_lip
    # (the opening is below the upper lip: pale skin above it is no teeth)
    opening = (dark | teeth) & inside & (t > float(t[lip].min()))
    if not opening.any():
        return none
    # the run of opening (gaps of <= 2 samples closed) nearest the model's midpoint
    idx = np.nonzero(opening)[0]
    # (teeth and cavity touch through a blurred band that is neither: closed up; a
    # band that is brighter than both ends by LIP_BUMP of the lip's luminance is no
    # blur but a lip between two dark runs: a lower lip's lit inner rim, then its
    # darker body, which took the lip's outer edge for the opening's on a grey photo)
    runs = np.split(idx, np.nonzero(_run_breaks(idx, Y, max(3.0, 0.05 * width), y_lip))[0] + 1)
    k_mid = int(np.argmin(np.abs(t - t_mid)))

    def miss(r):
        return 0 if r[0] <= k_mid <= r[-1] else int(min(abs(r[0] - k_mid), abs(r[-1] - k_mid)))

    run = min(runs, key=miss)
    if miss(run) > 0.25 * width:
        return none
    a, b = int(run[0]), int(run[-1])
    # teeth hang from the upper lip: bright samples after the run's last dark one are
    # the lower lip's skin (a grey photo's skin is unsaturated too), not the opening
    dk = np.nonzero(dark[a : b + 1])[0]
    if len(dk):
        b = a + int(dk[-1])
    # each end refined to the steepest change of luminance near it (the lip's edge: a
    # blur widens a dark line but does not move its edges' steepest points)
    reach = max(3, round(0.05 * width))
    sm = max(0.7, 0.008 * width)
    k = np.arange(-math.ceil(3 * sm), math.ceil(3 * sm) + 1)
    g = np.exp(-0.5 * (k / sm) ** 2)
    Ys = np.convolve(np.pad(Y, len(k) // 2, mode="edge"), g / g.sum(), mode="valid")
    grad = np.gradient(Ys)
    # the upper edge outside the run (at most 2 samples into it: an edge inside the
    # run, teeth against the dark cavity, is often stronger), the lower likewise
    mid = 0.5 * (a + b)
    # (a run that ends dark ends at a rise of luminance, the dark opening to the lip:
    # a fall after it is the lip's own shading, which took a grey lower lip's outer
    # edge for the opening's; the upper edge is a fall into the dark or a rise onto
    # teeth, or the fall to a lip's shadow line above them: either sign)
    tb = _steepest(t, grad, b + 0.5, reach, lo_limit=max(b - 2.0, mid), sign=1 if dark[b] else 0)
    ta = _steepest(t, grad, a - 0.5, reach, hi_limit=min(a + 2.0, mid))
    if not tb > ta:
        return none
    if check_lower_lip:
        # the lower lip past the lower edge: red like the skin above the upper lip (a
        # cup's rim and wall are grey or white; a grey photo cannot tell: not checked)
        after = (t > tb + 1.0) & (t <= tb + 1.0 + max(3.0, LOWER_LIP_SHARE * width)) & inside
        ref = np.median(np.concatenate([skin, prof[lip]]), 0)
        if after.sum() < 2 or not _lip_coloured(np.median(prof[after], 0), ref):
            return Opening("hidden", p0 + ta * u, p0 + tb * u)
    return Opening("open", p0 + ta * u, p0 + tb * u)


def _red_excess(c):
    """How much redder than grey a BGR colour is: its red chromaticity less 1/3."""
    return float(c[2]) / max(float(c.sum()), 1.0) - 1.0 / 3.0


def _lip_coloured(c, ref):
    """Whether the BGR colour ``c`` (3,) can be a lower lip where the face around the
    mouth is ``ref`` (3,): at least ``LIP_RED_SHARE`` of its red excess (unless the
    face is nearly grey: a grey photo) and at most ``LIP_Y_MAX`` times its luminance."""
    w = np.array([0.114, 0.587, 0.299])
    if float(c @ w) > LIP_Y_MAX * float(ref @ w):
        return False
    r_ref = _red_excess(ref)
    return r_ref < GREY_RED or _red_excess(c) >= LIP_RED_SHARE * r_ref


def _run_breaks(idx, Y, max_gap, y_lip):
    """(len(idx) - 1,) where the opening's samples ``idx`` (sorted) split into runs:
    a gap of more than ``max_gap`` samples, or a gap whose luminance rises above both
    its ends by ``LIP_BUMP`` x ``y_lip`` (a lip between two dark runs, not a blur)."""
    step = np.diff(idx)
    brk = step > max_gap
    for j in np.nonzero((step > 1) & ~brk)[0]:
        a, b = int(idx[j]), int(idx[j + 1])
        if float(Y[a + 1 : b].max()) > max(float(Y[a]), float(Y[b])) + LIP_BUMP * y_lip:
            brk[j] = True
    return brk


def _steepest(t, grad, k, reach, *, lo_limit=-math.inf, hi_limit=math.inf, sign=0):
    """The profile position of the largest |gradient| within ``reach`` samples of
    sample position ``k`` and within ``[lo_limit, hi_limit]`` (sub-sample: a parabola
    through the peak); ``sign`` +1 / -1: the largest rise / fall only (0: either)."""
    n = len(t)
    lo = max(0, math.floor(max(k - reach, lo_limit)))
    hi = min(n - 1, math.ceil(min(k + reach, hi_limit)))
    if hi <= lo:
        return float(t[0] + k * (t[1] - t[0]))
    seg = np.abs(grad[lo : hi + 1]) if sign == 0 else np.clip(sign * grad[lo : hi + 1], 0, None)
    i = int(np.argmax(seg))
    sub = 0.0
    if 0 < i < len(seg) - 1:
        den = seg[i - 1] - 2 * seg[i] + seg[i + 1]
        sub = 0.5 * (seg[i - 1] - seg[i + 1]) / den if den < 0 else 0.0
    return float(t[0] + (lo + i + sub) * (t[1] - t[0]))


def _same(a: Opening, b: Opening) -> bool:
    if a.state != b.state or (a.upper is None) != (b.upper is None):
        return False
    if a.upper is None:
        return True
    assert a.lower is not None and b.upper is not None and b.lower is not None
    return bool(
        np.allclose(a.upper, b.upper, atol=1e-6) and np.allclose(a.lower, b.lower, atol=1e-6)
    )


def _synthetic(rng: np.random.Generator):
    """A random mouth: (300, 200, 3) BGR bands along a vertical midline at x = 100 and
    landmarks near their edges (0, 13, 14, 17, the corners)."""
    grey = rng.random() < 0.25
    col = lambda lo, hi: (  # noqa: E731
        np.full(3, rng.uniform(lo, hi)) if grey else rng.uniform(lo, hi, 3) * (0.7, 0.8, 1.0)
    )
    skin, lip, teeth, cavity, lower = (
        col(120, 220),
        col(80, 170),
        np.full(3, rng.uniform(150, 240)),
        col(5, 60),
        col(70, 170),
    )
    y0 = int(rng.integers(70, 110))
    y_teeth = y0 + int(rng.integers(4, 16))
    y_cav = y_teeth + int(rng.integers(0, 10))
    y_low = y_cav + int(rng.integers(0, 40))
    y_end = y_low + int(rng.integers(8, 25))
    img = np.empty((300, 200, 3), np.float64)
    img[:] = skin
    img[y0:y_teeth] = lip
    img[y_teeth:y_cav] = teeth
    img[y_cav:y_low] = cavity
    img[y_low:y_end] = lower if rng.random() < 0.8 else np.full(3, 230.0)  # or a cup's rim
    img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.3, 2.0)))
    img = np.clip(img + rng.normal(0, rng.uniform(0, 6), img.shape), 0, 255).astype(np.uint8)
    width = float(rng.uniform(40, 140))
    lm = np.zeros((468, 2))
    j = lambda s: rng.normal(0, s, 2)  # noqa: E731
    lm[LM_UPPER_OUTER] = np.array([100, y0]) + j(4)
    lm[LM_UPPER_INNER] = np.array([100, y_teeth]) + j(6)
    lm[LM_LOWER_INNER] = np.array([100, 0.5 * (y_cav + y_low)]) + j(6)
    lm[LM_LOWER_OUTER] = np.array([100, y_end]) + j(4)
    lm[LM_CORNERS[0]] = (100 - width / 2, 0.5 * (y0 + y_end))
    lm[LM_CORNERS[1]] = (100 + width / 2, 0.5 * (y0 + y_end))
    return img, lm


def test_the_kernel_reads_synthetic_mouths_as_the_reference():
    rng = np.random.default_rng(18)
    states = []
    for _ in range(150):
        img, lm = _synthetic(rng)
        for check, lss, glw in (
            (True, LIP_SKIN_SAT, GREY_LIP_WINDOW),
            (False, PHOTO_LIP_SKIN_SAT, 0),
        ):
            a = _reference(img, lm, check_lower_lip=check, lip_skin_sat=lss, grey_lip_window=glw)
            b = measure_opening(
                img, lm, check_lower_lip=check, lip_skin_sat=lss, grey_lip_window=glw
            )
            assert _same(a, b), (a, b)
            states.append(a.state)
    # every branch of the reading is exercised
    assert {"open", "none", "hidden", "unclear"} <= set(states), set(states)
    assert states.count("open") > 50


@pytest.mark.parametrize("gap, tilt", [(20.0, 0.0), (40.0, 20.0)])
def test_the_kernel_reads_rendered_open_mouths_as_the_reference(gap, tilt):
    from stereodist.sim import seed_rig
    from stereodist.sim.faces import make_face, render_face

    rig = seed_rig()
    face = make_face("astronaut", open_mm=gap)
    r = render_face(rig, face, (20.0, 10.0, 150.0), tilt_deg=tilt, seed=3)
    names = {
        LM_UPPER_OUTER: "upper_lip",
        LM_UPPER_INNER: "upper_inner",
        LM_LOWER_INNER: "lower_inner",
        LM_LOWER_OUTER: "lower_lip",
        LM_CORNERS[0]: "corner_left",
        LM_CORNERS[1]: "corner_right",
    }
    T = np.asarray(rig.T, np.float64).reshape(3)
    rng = np.random.default_rng(int(gap + tilt))
    states = []
    for side, img in (("left", r.left), ("right", r.right)):
        for k in range(12):
            lm = np.zeros((468, 2))
            for i, name in names.items():
                X = r.lips[name]
                px = rig.left.project(X) if side == "left" else rig.right.project(rig.R @ X + T)
                # the model's points drift on an open mouth (the inner ones most)
                s = 0.0 if k == 0 else (12.0 if i in (LM_UPPER_INNER, LM_LOWER_INNER) else 5.0)
                lm[i] = px + rng.normal(0, s, 2)
            a, b = _reference(img, lm), measure_opening(img, lm)
            assert _same(a, b), (side, k, a, b)
            states.append(a.state)
    assert states.count("open") >= 6, states
