"""Depth on the face from the images: many small NCC matches along rectified rows, the
face's surface around the mouth, and whether the lips continue it.

The landmark model says *where* on the face a point is; its left/right disparity is
poor (the model's error differs between the views and follows its own idea of a face's
relief: up to ~6 crop pixels on a face whose relief is not the one it expects). So the
disparity of each point is measured: a rectified patch of the left view around the
point is matched along the same row of the right view (:func:`match_points`: all
points in two ``cv2.remap`` calls and one compiled kernel,
:func:`stereodist.targets.face_mouth_kernels.ncc_rows`).

**Depth continuity** (:func:`face_surface`, :func:`continuity`): the matched
disparities of reference points on the face around the mouth (a ring 25-60 mm from
it: philtrum, chin, cheeks beside the mouth; and the cheekbones and brows above:
:data:`NEAR`, :data:`FAR`, :data:`UPPER`) are fitted with a smooth surface, the
disparity as a quadratic of the rectified pixel (a surface of second order in depth;
robust: Tukey weights, three passes). A lip point is *seen* when its own match is good
(NCC peak) and its depth is within ``tol_mm`` of that surface at its pixel: an
occluder in front of the lips is off the surface by its gap. The face around the
mouth must itself be continuous (most reference points on one smooth surface), else
nothing is seen: an occluder large enough to cover the ring breaks the fit between the
ring and the face above it.

SYNOPSIS
    >>> import numpy as np
    >>> x, y = np.meshgrid(np.arange(0.0, 100, 20), np.arange(0.0, 100, 20))
    >>> d = 50 + 0.1 * x - 0.05 * y + 1e-3 * x * y
    >>> fit = fit_quadratic(x.ravel(), y.ravel(), d.ravel())
    >>> round(float(fit.predict(np.array([30.0]), np.array([70.0]))[0]), 6)
    51.6
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.targets.face_fit_kernels import fit_quadratic_k
from stereodist.targets.face_mouth_kernels import map_windows_k, ncc_rows

# reference landmarks of MediaPipe's FaceMesh, chosen on four frontal photos by their
# distance from the mouth centre in mouth widths (corner to corner), spread evenly,
# off the lips, the nose, the eyes and the face's outline: NEAR 0.4-0.8, FAR 0.8-1.2
# (within 1.05 widths across), UPPER 1.2-2.0 (cheekbones, brows)
NEAR = (164, 18, 200, 199, 57, 287, 92, 322, 106, 335, 43, 170, 175, 206, 266, 364, 395)
FAR = (36, 50, 169, 187, 214, 230, 348, 367, 376, 425)
UPPER = (52, 71, 104, 117, 143, 147, 295, 299, 300, 447)
REFERENCE = NEAR + FAR + UPPER
# a reference point is on the face's smooth surface within this (mm): a quadratic
# through the face around the mouth misses its relief (folds, chin) by a few mm
SMOOTH_MM = 3.0
SMOOTH_PX = 1.2  # ... and at least this (px: the matching noise far away, 4 mm at 25 cm)
# the slant a patch is sampled along is cut at this (px/px, each axis): beyond it the
# match keeps a square patch's bias for the rest (docs/mouth.md, "The lips' depth σ")
SLANT_CLIP = 0.6


class RectMaps:
    """Per-pixel maps rectified pixel -> raw pixel of both views of a rig
    (``cv2.initUndistortRectifyMap``, built once), covering the rectified image plus a
    ``margin`` px border: a rectified patch is a slice of the maps, and many patches
    are one ``cv2.remap`` of the raw image (no per-pair projection of sample points)."""

    def __init__(self, stereo: Any, *, margin: int = 128) -> None:
        r = stereo.rect
        rig = stereo.rig
        self.margin = int(margin)
        self.maps: dict[str, tuple[NDArray[np.float32], NDArray[np.float32]]] = {}
        for side, cam, R, P in (
            ("left", rig.left, r.R1, r.P1),
            ("right", rig.right, r.R2, r.P2),
        ):
            w, h = cam.image_size
            P = np.array(P, np.float64)[:, :3].copy()
            P[0, 2] += margin
            P[1, 2] += margin
            size = (w + 2 * margin, h + 2 * margin)
            mx, my = cv2.initUndistortRectifyMap(cam.K, cam.dist, R, P, size, cv2.CV_32FC1)
            self.maps[side] = (mx, my)

    def blocks(
        self,
        image: NDArray[np.uint8],
        side: str,
        x0: NDArray[np.int64],
        y0: NDArray[np.int64],
        w: int,
        h: int,
    ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
        """(K, h, w) float32 grey rectified blocks ``[y0, y0 + h) x [x0, x0 + w)`` of a
        raw BGR (or grey) view (bilinear, 0 outside the raw image) in one remap, and
        (K,) whether each block lies inside the maps (blocks outside are zeros)."""
        mx, my = self.maps[side]
        K = len(x0)
        i = np.asarray(y0, np.int64) + self.margin
        j = np.asarray(x0, np.int64) + self.margin
        ok = (i >= 0) & (j >= 0) & (i + h <= mx.shape[0]) & (j + w <= mx.shape[1])
        # the maps at the blocks' integer pixels: their windows, copied (one compiled
        # call; border -1e6, as remapping the maps at integer positions gave)
        bx = np.empty((K * h, w), np.float32)
        by = np.empty((K * h, w), np.float32)
        map_windows_k(mx, my, i, j, h, w, bx, by)
        out = cv2.remap(image, bx, by, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        if out.ndim == 3:
            out = cv2.cvtColor(out, cv2.COLOR_BGR2GRAY)
        out = out.astype(np.float32).reshape(K, h, w)
        out[~ok] = 0.0
        return out, ok

    def sample(
        self,
        image: NDArray[np.uint8],
        side: str,
        x: NDArray[np.float64],
        y: NDArray[np.float64],
    ) -> NDArray[np.float32]:
        """(K, h, w) float32 grey pixels of a raw view at rectified positions ``x``,
        ``y`` (K, h, w) (fractional: the maps are interpolated bilinearly, then the
        image; 0 outside)."""
        mx, my = self.maps[side]
        K, h, w = x.shape
        qx = (x + self.margin).astype(np.float32).reshape(K * h, w)
        qy = (y + self.margin).astype(np.float32).reshape(K * h, w)
        bx = cv2.remap(mx, qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=-1e6)  # fmt: skip
        by = cv2.remap(my, qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=-1e6)  # fmt: skip
        out = cv2.remap(image, bx, by, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        if out.ndim == 3:
            out = cv2.cvtColor(out, cv2.COLOR_BGR2GRAY)
        return out.astype(np.float32).reshape(K, h, w)


@dataclass(frozen=True)
class PointMatch:
    """NCC matches of K rectified points of one view along their rows of the other.

    d: (K,) matched disparity at the (integer) patch centre (NaN: none). x, y: (K,)
    that centre (rectified, in the source view). peak: (K,) the NCC (-1: flat or
    outside). textured: (K,) the patch has texture.
    """

    d: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    peak: NDArray[np.float64]
    textured: NDArray[np.bool_]

    def part(self, idx: slice) -> PointMatch:
        """The matches of some of the points."""
        return PointMatch(self.d[idx], self.x[idx], self.y[idx], self.peak[idx], self.textured[idx])


def match_points(
    src: NDArray[np.uint8],
    dst: NDArray[np.uint8],
    maps: RectMaps,
    src_side: str,
    pts: NDArray[np.float64],
    d_guess: NDArray[np.float64],
    *,
    radius: int,
    window_px: float,
    min_std: float = 4.0,
    slope: NDArray[np.float64] | None = None,
) -> PointMatch:
    """Match (2r+1)² patches of the rectified ``src_side`` view centred on the integer
    pixels nearest ``pts`` (K, 2) along the same rows of the other view, for
    disparities within ``d_guess ± window_px`` (disparity ``x_left - x_right``, also
    when the source is the right view), sub-pixel.

    ``slope`` (K, 2): the disparity's gradient ``(dd/dx, dd/dy)`` in left rectified
    pixels at each point (a slanted surface): the source patch is then sampled where
    the other view's unit-spaced pixels see it (a surface point at ``x_left`` is at
    ``x_left - d(x_left)`` in the right view), so the two patches show the same piece
    of surface and the match is not biased by the slant (2-3 px at 10 cm and 40°
    without it)."""
    K = len(pts)
    dst_side = "right" if src_side == "left" else "left"
    P = 2 * radius + 1
    w = math.ceil(window_px)
    good = np.isfinite(pts).all(1) & np.isfinite(d_guess)
    p = np.where(good[:, None], pts, 0.0)
    g = np.where(good, d_guess, 0.0)
    xs = np.round(p[:, 0]).astype(np.int64)
    ys = np.round(p[:, 1]).astype(np.int64)
    sign = -1 if src_side == "left" else 1  # where the point is in the other view
    xg = np.round(xs + sign * g).astype(np.int64)
    if slope is None:
        patches, ok_a = maps.blocks(src, src_side, xs - radius, ys - radius, P, P)
    else:
        gx = np.clip(np.nan_to_num(slope[:, 0]), -SLANT_CLIP, SLANT_CLIP)[:, None, None]
        gy = np.clip(np.nan_to_num(slope[:, 1]), -SLANT_CLIP, SLANT_CLIP)[:, None, None]
        jj = np.arange(-radius, radius + 1, dtype=np.float64)[None, None, :]
        ii = np.arange(-radius, radius + 1, dtype=np.float64)[None, :, None]
        if src_side == "left":  # j = (1 - gx) dx - gy i  =>  dx = (j + gy i) / (1 - gx)
            dx = (jj + gy * ii) / (1 - gx)
        else:  # the left view's unit steps j: dx_right = (1 - gx) j - gy i
            dx = (1 - gx) * jj - gy * ii
        qx = xs[:, None, None] + dx
        qy = np.broadcast_to(ys[:, None, None] + ii, qx.shape)
        patches = maps.sample(src, src_side, qx, qy)
        ok_a = np.ones(K, bool)
    strips, ok_b = maps.blocks(dst, dst_side, xg - w - radius, ys - radius, 2 * (w + radius) + 1, P)
    off, peak, std = ncc_rows(patches, strips)
    textured = good & ok_a & (std >= min_std)
    valid = textured & ok_b & np.isfinite(off)
    x_other = xg - w - radius + off + radius  # the matched patch centre in the other view
    d = np.where(valid, sign * (x_other - xs), np.nan).astype(np.float64)
    peak = np.where(textured & ok_b, peak, -1.0)
    return PointMatch(d, xs.astype(np.float64), ys.astype(np.float64), peak, textured)


@dataclass(frozen=True)
class Quadratic:
    """A disparity surface ``d(x, y)`` of the rectified pixel: 6 coefficients of
    ``1, x, y, x², xy, y²`` in coordinates centred on ``origin`` and scaled by
    ``scale``; ``rms_px`` the inliers' rms residual; ``inlier`` (N,) of the fit."""

    coef: NDArray[np.float64]
    origin: tuple[float, float]
    scale: float
    rms_px: float
    inlier: NDArray[np.bool_]

    def predict(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        u = (np.asarray(x, np.float64) - self.origin[0]) / self.scale
        v = (np.asarray(y, np.float64) - self.origin[1]) / self.scale
        c = self.coef
        return c[0] + u * (c[1] + c[3] * u + c[4] * v) + v * (c[2] + c[5] * v)


def fit_quadratic(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    d: NDArray[np.float64],
    *,
    floor_px: float = 0.25,
    passes: int = 2,
    min_quadratic: int = 12,
    inlier_px: float | None = None,
) -> Quadratic:
    """Robust least-squares quadratic ``d(x, y)`` through N >= 6 points (a plane, the
    quadratic terms zero, below ``min_quadratic`` points: six coefficients from a few
    points extrapolate badly): ordinary least squares, then ``passes`` re-weightings
    with Tukey's biweight at 4.7 x the robust scale (1.4826 MAD, at least
    ``floor_px``); inliers: within 3 x that scale, or within ``inlier_px`` when
    given (an absolute tolerance: scattered residuals must not widen it). Compiled
    (:func:`.face_fit_kernels.fit_quadratic_k`; its readable numpy reference is in
    tests/targets/test_face_fit_kernels.py)."""
    coef, origin, scale, rms, inl = fit_quadratic_k(
        np.asarray(x, np.float64),
        np.asarray(y, np.float64),
        np.asarray(d, np.float64),
        floor_px,
        passes,
        min_quadratic,
        -1.0 if inlier_px is None else inlier_px,
    )
    return Quadratic(coef, origin, scale, rms, inl)


@dataclass(frozen=True)
class Continuity:
    """The face's surface around the mouth and the lips against it.

    surface: the fit (None: too few reference points matched). continuous: the
    reference points lie on one smooth surface (inlier share >= the minimum). ring:
    (inlier share of NEAR, of UPPER). residual_mm: (K,) each lip point's matched depth
    minus the surface's (mm, negative: in front of the face); NaN where not matched.
    """

    surface: Quadratic | None
    continuous: bool
    inlier_share: float
    residual_mm: NDArray[np.float64]


def continuity(
    ref: PointMatch,
    lips: PointMatch,
    *,
    mm_per_px: float,
    min_ncc: float,
    min_points: int = 8,
    min_inlier_share: float = 0.65,
    min_group_share: float = 0.4,
    smooth_mm: float = SMOOTH_MM,
) -> Continuity:
    """Fit the face's surface to the reference matches (peak >= ``min_ncc``) and
    measure each lip match against it. ``mm_per_px``: depth per disparity pixel at the
    mouth (``Z² / (f B)``). A reference point is on the surface within ``smooth_mm``
    (or :data:`SMOOTH_PX`, whichever is more; robust scale at least a third of it); the face is one surface when at least
    ``min_inlier_share`` of the matched references are, and at least
    ``min_group_share`` of each ring (:data:`NEAR`, :data:`FAR`) with
    three or more matches: an occluder over the mouth and its ring leaves the ring off
    the surface of the face above it (or the face above off the occluder's)."""
    ok = np.isfinite(ref.d) & (ref.peak >= min_ncc)
    nan = np.full(len(lips.d), np.nan)
    if ok.sum() < min_points:
        return Continuity(None, False, float(ok.mean()), nan)
    tol_px = max(smooth_mm / mm_per_px, SMOOTH_PX)
    fit = fit_quadratic(ref.x[ok], ref.y[ok], ref.d[ok], floor_px=tol_px / 3, inlier_px=tol_px)
    share = float(fit.inlier.mean())
    inl = np.zeros(len(ok), bool)
    inl[ok] = fit.inlier
    groups_ok = True
    if len(ok) == len(REFERENCE):
        start = 0
        for g in (NEAR, FAR):  # (a quadratic rarely holds the brows too: UPPER only fits)
            sl = slice(start, start + len(g))
            start += len(g)
            if ok[sl].sum() >= 3 and inl[sl].sum() < min_group_share * ok[sl].sum():
                groups_ok = False
    pred = fit.predict(lips.x, lips.y)
    # more disparity is nearer: a negative residual is in front of the face
    res = -(lips.d - pred) * mm_per_px
    return Continuity(fit, share >= min_inlier_share and groups_ok, share, res)


def surface_slope(
    fit: Quadratic, x: NDArray[np.float64], y: NDArray[np.float64], h: float = 2.0
) -> NDArray[np.float64]:
    """(K, 2) the gradient ``(dd/dx, dd/dy)`` of a disparity surface at (K,) pixels
    (central differences over ``h`` px)."""
    gx = (fit.predict(x + h, y) - fit.predict(x - h, y)) / (2 * h)
    gy = (fit.predict(x, y + h) - fit.predict(x, y - h)) / (2 * h)
    return np.stack([gx, gy], 1)
