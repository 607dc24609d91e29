"""The lip's ring analysis (targets/cup_rim/ring.py, ring_kernels.py) against the
simulator's exact truth and against a readable numpy reference.

Scenes: the ray-cast cup (sim/cup.py: 40 mm outer radius, a 3.5 mm wall, coffee, a
handle; its rim top, outer and inner wall shaded by the renderer's light) and planar
stand-ins (bench.drinking.RimSheet-like sheets whose rings are exact), on the seed rig
(k1 ≈ -0.34), JPEG q80 or 2 DN noise. Renders are cached per module.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pytest

from stereodist.bench.drinking import RimSheet, rim_truth
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.sim import Effects, pose_facing, render_pair, seed_rig
from stereodist.sim.cup import Cup, cup_pose
from stereodist.sim.cup import rim_truth as cup_rim_truth
from stereodist.targets.cup_rim import CupRimTarget, rim_rig
from stereodist.targets.cup_rim.edges import remap_roi
from stereodist.targets.cup_rim.params import FIRST_SIGHT
from stereodist.targets.cup_rim.ring import (
    MIN_STEP_DN,
    RING_SPAN_MM,
    RING_STEP_MM,
    S_REF_PX_PER_MM,
    STEP_HALF,
    STEP_K_NOISE,
    ring_evidence,
)
from stereodist.targets.cup_rim.ring_kernels import (
    bins_sign_k,
    edge_levels_k,
    outer_steps_k,
    radial_maps_k,
    ring_steps_k,
    rival_steps_k,
    steps_near_k,
)

POSES = [
    ((0.0, 80.0, 150.0), (0.0, -1.0, -0.6)),  # from above-front
    ((30.0, 60.0, 200.0), (0.0, -1.0, -0.4)),  # nearly from the side: a flat ellipse
    ((0.0, 60.0, 250.0), (0.0, -1.0, -0.8)),  # far
]


@functools.lru_cache(maxsize=1)
def _stereo() -> SparseStereo:
    return SparseStereo(seed_rig())


@functools.cache
def _cup(i: int, radius: float = 40.0):
    base, axis = POSES[i]
    scene = [(Cup(radius_mm=radius), cup_pose(base, axis))]
    pair = render_pair(seed_rig(), scene, effects=Effects(jpeg_quality=80))
    t = cup_rim_truth(seed_rig(), scene)
    R1 = _stereo().rect.R1
    n = R1 @ t.normal_L
    c = R1 @ t.centre_L
    return pair, (c, n if n @ c < 0 else -n, t.radius_mm)


# ------------------------------------------------------------------ the references
def _ref_radial_maps(stereo, c, n, r, d_lo, d_hi, K, J):
    """Every sample projected exactly (no interpolation between nodes)."""
    from stereodist.geometry.rim import plane_basis

    a, b = plane_basis(n)
    th = 2 * np.pi * np.arange(K) / K
    rho = r + d_lo + (d_hi - d_lo) * np.arange(J) / (J - 1)
    u = np.cos(th)[:, None, None] * a + np.sin(th)[:, None, None] * b  # (K, 1, 3)
    X = c + rho[None, :, None] * u  # (K, J, 3) in L'
    XL = X @ stereo.rect.R1  # R1ᵀ x
    rig = stereo.rig
    ql = rig.left.project(XL.reshape(-1, 3)).reshape(K, J, 2)
    qr = rig.right.project(XL.reshape(-1, 3) @ rig.R.T + rig.T).reshape(K, J, 2)
    return ql, qr


def _ref_ring_steps(prof, usable, scale, half, min_dn, k_noise, s_ref):
    K, J = prof.shape
    p = prof.astype(np.float64)
    D = np.zeros((K, J))
    D[:, half : J - half] = p[:, 2 * half :] - p[:, : J - 2 * half]
    D[~usable] = 0.0
    vals = np.abs(D[usable][:, half : J - half]).ravel()
    noise = 1.4826 * np.median(vals)
    jm = J // 2  # inside the hypothesis: the lesser of that noise and the inside's
    t_in = max(min_dn, k_noise * min(noise, 1.4826 * np.median(np.abs(D[usable][:, half:jm]))))
    t_out = max(min_dn, k_noise * noise)
    wt = np.where(usable, np.minimum(1.0, scale / s_ref), 0.0)
    wt[~(wt > 0)] = 0.0
    support, energy, signed = np.zeros(J), np.zeros(J), np.zeros(J)
    energy[half : J - half] = (wt[:, None] * np.abs(D[:, half : J - half])).sum(0)
    for k in np.flatnonzero(wt > 0):
        for j in range(half + 1, J - half - 1):
            d = D[k, j]
            thr = t_in if j < jm else t_out
            if abs(d) >= thr and abs(d) >= abs(D[k, j - 1]) and abs(d) > abs(D[k, j + 1]):
                support[j - 1 : j + 2] += wt[k]
                signed[j] += wt[k] * d
    ws = wt.sum()
    return support / ws, energy / ws, signed / ws, ws, noise


def test_radial_lines_are_the_plane_points_projected():
    """The radial lines' samples (13 projected nodes per line, linear between) are the
    exact projections of the plane's points to < 0.1 px (between nodes 1.5 mm apart,
    the perspective's uneven spacing and the lens' bend; measured 0.07 px near the
    image's edge at 150 mm, a tenth of the ~0.7 px between samples there), in both
    views; and the px-per-mm scale is theirs."""
    st = _stereo()
    _pair, (c, n, r) = _cup(0)
    d_lo, d_hi = RING_SPAN_MM
    K, J = 48, 91
    maps, scale, inside, front, _th = radial_maps_k(
        c, n, r, d_lo, d_hi, K, J, rim_rig(st).cams, 640, 480
    )
    ql, qr = _ref_radial_maps(st, c, n, r, d_lo, d_hi, K, J)
    for v, q in enumerate((ql, qr)):
        err = np.hypot(maps[v, 0] - q[..., 0], maps[v, 1] - q[..., 1])
        assert err.max() < 0.1, err.max()
        j0 = round(-d_lo / (d_hi - d_lo) * (J - 1))
        s_ref = np.linalg.norm(q[:, j0 + 1] - q[:, j0 - 1], axis=1) / (2 * (d_hi - d_lo) / (J - 1))
        np.testing.assert_allclose(scale[v], s_ref, rtol=0.05)
        ok = (q[..., 0] >= 0) & (q[..., 0] <= 639) & (q[..., 1] >= 0) & (q[..., 1] <= 479)
        np.testing.assert_array_equal(inside[v], ok.all(axis=1))
    # the front arc (the outer wall faces the camera) is about half of the rim here
    assert 0.25 < front[0].mean() < 0.75


def test_ring_steps_are_the_reference():
    """The steps' support, energy, signed mean, weight and noise: the numpy
    reference's to 1e-9."""
    st = _stereo()
    pair, (c, n, r) = _cup(0)
    d_lo, d_hi = RING_SPAN_MM
    J = round((d_hi - d_lo) / RING_STEP_MM) + 1
    maps, scale, inside, _front, _th = radial_maps_k(
        c, n, r, d_lo, d_hi, 48, J, rim_rig(st).cams, 640, 480
    )
    for v, img in enumerate((pair.left, pair.right)):
        prof = remap_roi(img, maps[v, 0], maps[v, 1])
        usable = inside[v].copy()
        usable[::7] = False
        args = (STEP_HALF, MIN_STEP_DN, STEP_K_NOISE, S_REF_PX_PER_MM)
        new = ring_steps_k(prof, usable, scale[v], RING_STEP_MM, *args)
        ref = _ref_ring_steps(prof, usable, scale[v], *args)
        for a, b in zip(new, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


@pytest.mark.parametrize("i", range(len(POSES)))
@pytest.mark.parametrize("dr", [0.0, -3.5, -1.5, 2.0])
def test_the_outer_edge_whatever_edge_the_hypothesis_is(i, dr):
    """The true rim's plane with a radius 0 / -3.5 (the inner edge) / -1.5 / +2 mm off:
    the analysis finds the lip (two edges of the plane) and its outer edge within
    0.25 mm of the true radius (the samples are 0.2 mm apart), its wall within 0.3 mm
    of the cup's 3.5 mm, whatever the hypothesis."""
    pair, (c, n, r) = _cup(i)
    ev = ring_evidence(pair.left, pair.right, rim_rig(_stereo()), c, n, r + dr)
    assert ev.kind == "ring", (ev.kind, ev.edges)
    assert abs(r + dr + ev.outer_mm - r) <= 0.25, (ev.outer_mm, dr)
    assert abs(ev.wall_mm - 3.5) <= 0.3, ev.wall_mm
    assert ev.polarity is not None and min(ev.back_seen) > 0.5


@pytest.mark.parametrize("dz", [-6.0, -3.0, 3.0])
def test_a_plane_off_the_rim_shows_no_lip(dz):
    """A hypothesis 3-6 mm above or below the rim's plane (a band on the wall, the
    liquid's plane): the rim's edges are at another radius on each line and in each
    view, so no concentric edge of that plane is found."""
    pair, (c, n, r) = _cup(0)
    ev = ring_evidence(pair.left, pair.right, rim_rig(_stereo()), c + dz * n, n, r)
    assert ev.kind == "none", ev.edges


@dataclass(frozen=True, eq=False)
class OneEdgeSheet(RimSheet):
    """A sheet whose rim top has the inner wall's grey: only the outer edge (and the
    liquid's, 12 mm inside) is an edge."""

    def albedo(self, uv):
        r = np.hypot(uv[:, 0], uv[:, 1])
        out = np.full(len(uv), 70.0, np.float32)
        out[r < self.radius_mm] = 200.0
        out[r < self.liquid_frac * self.radius_mm] = 60.0
        return out


def test_one_edge_is_undecidable_without_a_model_and_identified_with_one():
    """A single edge of the plane: the reading is not VALID without a cup model
    (DEGRADED ``rim: one edge of the lip seen``); with a taught cup of that radius
    and a 4 mm wall the one edge is the outer one (VALID, radius right)."""
    from stereodist.targets.cup_rim.model import CupModel

    pose = pose_facing((0.0, 10.0, 150.0), tilt_x_deg=20.0)
    sheet = OneEdgeSheet()
    pair = render_pair(seed_rig(), [(sheet, pose)], effects=Effects())
    truth = rim_truth(pose, 40.0)
    [obs] = CupRimTarget().locate(pair.left, pair.right, _stereo())
    assert obs.circle is not None and obs.extra["lip"] == "single"
    assert any(s == "DEGRADED" and "one edge of the lip" in r for s, r in obs.flags), obs.flags
    model = CupModel(40.0, 0.1, wall_mm=4.0, source="file", gate_floor_mm=1.0)
    t = CupRimTarget(model=model)
    [obs] = t.locate(pair.left, pair.right, _stereo())
    assert obs.flags == [("DEGRADED", FIRST_SIGHT)] and obs.extra["lip"] == "model", obs.flags
    [obs] = t.locate(pair.left, pair.right, _stereo())  # tracked from it: confirmed
    assert not obs.flags and obs.extra["lip"] == "model", obs.flags
    assert abs(obs.circle.radius - truth[2]) < 0.2


def _ref_diff(prof, half):
    p = prof.astype(np.float64)
    D = np.full(p.shape, np.nan)
    D[:, half:-half] = p[:, 2 * half :] - p[:, : -2 * half]
    return D


def _ref_outer_steps(prof, usable, half, j_lo, j_hi, thr, pol):
    D = _ref_diff(prof, half)
    out = np.full(len(prof), np.nan)
    J = prof.shape[1]
    for k in np.flatnonzero(usable):
        for j in range(max(j_lo, half + 1), min(j_hi, J - half - 2) + 1):
            d = D[k, j]
            if abs(d) < thr or (pol and d * pol <= 0):
                continue
            dm, dp = abs(D[k, j - 1]), abs(D[k, j + 1])
            if abs(d) < dm or abs(d) < dp:
                continue
            den = dm - 2 * abs(d) + dp
            out[k] = j + (np.clip(0.5 * (dm - dp) / den, -0.5, 0.5) if den < 0 else 0.0)
            break
    return out


def _ref_rival_steps(prof, usable, half, j0, gap, win, min_dn, edge):
    D = np.abs(_ref_diff(prof, half))
    out = np.zeros(len(prof), bool)
    J = prof.shape[1]
    for k in np.flatnonzero(usable):
        lim = max(min_dn, 0.3 * edge[k])
        valley = np.inf
        for j in range(j0 + 1, min(j0 + win[k] + 1, J - half - 1)):
            valley = min(valley, D[k, j])
            if j < j0 + gap or D[k, j] < lim:
                continue
            if D[k, j] >= D[k, j - 1] and D[k, j] >= D[k, j + 1] and valley < 0.5 * D[k, j]:
                out[k] = True
                break
    return out


def test_line_by_line_kernels_are_the_references():
    """The outer edge line by line (the first step outward within a window, its
    parabola) and the rival steps (a second edge within the locator's reach): the
    numpy references' results exactly, on the cup's radial lines around its true rim
    (where 85 % of the lines show the outer edge within 0.3 mm of it, 1.5 samples: the
    others where the handle meets the rim)."""
    st = _stereo()
    pair, (c, n, r) = _cup(0)
    d_lo, d_hi = RING_SPAN_MM
    J = round((d_hi - d_lo) / RING_STEP_MM) + 1
    maps, _scale, inside, _front, _th = radial_maps_k(
        c, n, r, d_lo, d_hi, 48, J, rim_rig(st).cams, 640, 480
    )
    j0 = round(-d_lo / RING_STEP_MM)
    for v, img in enumerate((pair.left, pair.right)):
        prof = remap_roi(img, maps[v, 0], maps[v, 1])
        for pol in (-1, 0, 1):
            new = outer_steps_k(prof, inside[v], STEP_HALF, j0 - 7, j0 + 7, 6.0, pol)
            ref = _ref_outer_steps(prof, inside[v], STEP_HALF, j0 - 7, j0 + 7, 6.0, pol)
            np.testing.assert_array_equal(np.isnan(new), np.isnan(ref))
            np.testing.assert_allclose(new[~np.isnan(new)], ref[~np.isnan(ref)], atol=1e-12)
        at = outer_steps_k(prof, inside[v], STEP_HALF, j0 - 7, j0 + 7, 6.0, -1)
        ok = np.isfinite(at)
        near = np.abs(at[ok] - j0) * RING_STEP_MM <= 0.3
        assert ok.mean() > 0.9 and near.mean() >= 0.85, (ok.mean(), near.mean())
        # the strongest step near a sample (its signed level difference, its sample)
        D = _ref_diff(prof, STEP_HALF)
        for tol in (1, 2):
            val, at2 = steps_near_k(prof, inside[v], STEP_HALF, j0, tol, 6.0)
            for k in range(len(prof)):
                if not inside[v][k]:
                    assert val[k] == 0 and at2[k] == -1
                    continue
                seg = D[k, j0 - tol : j0 + tol + 1]
                jb = int(np.argmax(np.abs(seg)))  # (the first of equal ones, as the kernel)
                want = seg[jb] if abs(seg[jb]) >= 6.0 else 0.0
                assert val[k] == pytest.approx(want, abs=1e-9)
                assert at2[k] == (j0 - tol + jb if want else -1)
        win = np.full(len(prof), 10, np.int64)
        edge = np.full(len(prof), 40.0)
        new = rival_steps_k(prof, inside[v], STEP_HALF, j0, 3, win, 6.0, edge)
        ref = _ref_rival_steps(prof, inside[v], STEP_HALF, j0, 3, win, 6.0, edge)
        np.testing.assert_array_equal(new, ref)


def _ref_edge_levels(prof, usable, j, near_lo, near_hi):
    """ring_evidence's numpy code before the kernel (docs/cup-rim.md, "Speed")."""
    if j - near_hi < 0 or j + near_hi >= prof.shape[1] or not usable.any():
        return None
    p = prof[usable].astype(np.float64)
    lo = np.median(p[:, j - near_hi : j - near_lo + 1], axis=1)
    hi = np.median(p[:, j + near_lo : j + near_hi + 1], axis=1)
    return abs(float(np.median(hi - lo)))


def _ref_bins_sign(bins, sgn, n_bins):
    tot = np.bincount(bins, weights=np.sign(sgn), minlength=n_bins)
    cnt = np.bincount(bins, weights=np.abs(np.sign(sgn)), minlength=n_bins)
    pb = np.zeros(n_bins, np.int8)
    clear = (cnt > 0) & (np.abs(tot) >= 0.6 * np.maximum(cnt, 1))
    pb[clear] = np.sign(tot[clear]).astype(np.int8)
    return pb


def test_edge_levels_and_arc_signs_are_the_references():
    """The level difference across a step (the ridge test) and the per-arc sign of
    the steps: the numpy references' numbers bit for bit, on the cup's radial lines
    (every sample as the step, windows of 1-4 samples, odd and even line counts) and
    on random steps; the true rim's outer edge separates two levels (> 20 DN)."""
    st = _stereo()
    pair, (c, n, r) = _cup(0)
    d_lo, d_hi = RING_SPAN_MM
    J = round((d_hi - d_lo) / RING_STEP_MM) + 1
    maps, _scale, inside, _front, theta = radial_maps_k(
        c, n, r, d_lo, d_hi, 48, J, rim_rig(st).cams, 640, 480
    )
    rng = np.random.default_rng(3)
    for v, img in enumerate((pair.left, pair.right)):
        prof = remap_roi(img, maps[v, 0], maps[v, 1])
        odd = inside[v].copy()
        odd[np.flatnonzero(odd)[0]] = not (odd.sum() % 2)  # the other parity of lines
        for usable in (inside[v], odd, np.zeros(len(prof), bool)):
            for near_lo, near_hi in ((3, 5), (0, 0), (1, 4), (2, 3)):
                for j in range(-1, J + 1):
                    ref = _ref_edge_levels(prof, usable, j, near_lo, near_hi)
                    new = edge_levels_k(prof, usable, j, near_lo, near_hi)
                    assert new == (-1.0 if ref is None else ref), (j, near_lo, near_hi)
        j0 = round(-d_lo / RING_STEP_MM)
        assert edge_levels_k(prof, inside[v], j0, 3, 5) > 20.0
        bins = (np.floor(theta / (2 * np.pi) * 36).astype(np.intp)) % 36
        sgn, _at = steps_near_k(prof, inside[v], STEP_HALF, j0, 2, 4.0)
        for s in (sgn, rng.normal(size=len(sgn)) * (rng.random(len(sgn)) < 0.7), 0 * sgn):
            np.testing.assert_array_equal(bins_sign_k(bins, s, 36), _ref_bins_sign(bins, s, 36))
        assert (bins_sign_k(bins, sgn, 36) != 0).mean() > 0.5  # the rim's edge: a clear sign


def _ref_remap_roi(image, mx, my):
    """remap_roi's numpy code before its ROI kernel (docs/cup-rim.md, "Speed")."""
    import cv2

    ok = np.isfinite(mx) & np.isfinite(my)
    if not ok.any():
        return np.zeros(mx.shape, np.float32)
    h, w = image.shape[:2]
    x0 = max(int(np.floor(mx[ok].min())) - 1, 0)
    y0 = max(int(np.floor(my[ok].min())) - 1, 0)
    x1 = min(int(np.ceil(mx[ok].max())) + 2, w)
    y1 = min(int(np.ceil(my[ok].max())) + 2, h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return np.zeros(mx.shape, np.float32)
    roi = image[y0:y1, x0:x1]
    if roi.ndim == 3:
        roi = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
    fx = np.where(ok, mx - x0, -1e4).astype(np.float32)
    fy = np.where(ok, my - y0, -1e4).astype(np.float32)
    return cv2.remap(
        roi.astype(np.float32), fx, fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )


def test_remap_roi_is_the_reference():
    """The radial lines' samples (the ROI and maps compiled): the numpy code's samples
    bit for bit, on the cup's lines in both views (grey and BGR), with lines partly
    outside the image, NaN positions, all NaN, and a ROI of one pixel; the samples on
    the true rim's inside and outside differ (the lip is seen)."""
    st = _stereo()
    pair, (c, n, r) = _cup(1)
    d_lo, d_hi = RING_SPAN_MM
    J = round((d_hi - d_lo) / RING_STEP_MM) + 1
    maps, _scale, _inside, _front, _th = radial_maps_k(
        c, n, r, d_lo, d_hi, 48, J, rim_rig(st).cams, 640, 480
    )
    rng = np.random.default_rng(2)
    for v, img in enumerate((pair.left, pair.right)):
        mx, my = maps[v, 0].copy(), maps[v, 1].copy()
        grey = img if img.ndim == 2 else img[:, :, 1].copy()
        variants = [(mx, my), (mx + 250.0, my - 200.0)]  # (partly outside the image)
        nan = mx.copy()
        nan[rng.random(mx.shape) < 0.2] = np.nan
        variants.append((nan, my))
        variants.append((np.full_like(mx, np.nan), my))
        variants.append((np.full_like(mx, 10.2), np.full_like(my, 700.0)))  # below it
        for x, y in variants:
            for im in (img, grey):
                np.testing.assert_array_equal(remap_roi(im, x, y), _ref_remap_roi(im, x, y))
        prof = remap_roi(img, mx, my)
        j0 = round(-d_lo / RING_STEP_MM)
        assert np.median(np.abs(prof[:, j0 + 5] - prof[:, j0 - 5])) > 10.0


def test_remap_roi_of_a_ring_far_outside_the_image_is_its_border():
    """A ring that projects near a camera's plane (random-8's lost-track search: one
    sample at x 5e20, y -4e22 px) gave an empty ROI (the integer box overflowed:
    ``cv2.remap``'s ``!_src.empty()``); its samples are now those of the positions
    clamped to the image's border (what BORDER_REPLICATE gives), and a ring wholly
    outside gives zeros, never an exception."""
    img = np.random.default_rng(3).integers(0, 255, (480, 640, 3)).astype(np.uint8)
    grey = img[:, :, 1].copy()
    mx = np.tile(np.linspace(72.0, 300.0, 20), (8, 1))
    my = np.tile(np.linspace(100.0, 400.0, 8)[:, None], (1, 20))
    for big_x, big_y in ((5.159e20, -4.03e22), (-5.159e20, 2.9e15), (1e300, 1e300)):
        x, y = mx.copy(), my.copy()
        x[0, -1], y[0, -1] = big_x, big_y
        x[3, 5] = big_x
        for im in (img, grey):
            got = remap_roi(im, x, y)
            want = _ref_remap_roi(im, np.clip(x, -1, 640), np.clip(y, -1, 480))
            np.testing.assert_array_equal(got, want)
    for far in (1e21, -1e21):  # wholly outside: nothing here
        z = remap_roi(img, np.full_like(mx, far), my)
        assert z.shape == mx.shape and not z.any()
