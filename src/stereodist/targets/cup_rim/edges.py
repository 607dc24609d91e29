"""The cup rim's edges: sub-pixel steps along profiles across a predicted rim in both
raw views, rectified through lookup tables, stacked for the fit.

Per view, profiles (0.5 px samples, one ``cv2.remap`` of the ROI they span) are laid
across a predicted curve; on each, the edge is the strong step nearest to the
prediction (of the polarity asked for that arc, if any), with a flat level outside it,
located to sub-pixel by its **area** in a window re-centred on it (docs/cup-rim.md).
Only the edge *points* are rectified (:class:`~stereodist.geometry.rectify_table.
RectifyTable`), never the images. The compiled parts are in :mod:`.edges_kernels`.

SYNOPSIS
    rr = rim_rig(stereo)                                   # once per rig (cached)
    th, curves = predicted_curves(rr, c, n, r)             # a circle in L', projected
    sv, raw = edges_views(left, right, rr, curves, 4.0)    # StackedViews for the fit
"""

from __future__ import annotations

import functools
import weakref
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.lens_kernels import lens_vector
from stereodist.geometry.rectify_table import RectifyTable
from stereodist.geometry.rim import RimFit, StackedViews
from stereodist.targets.cup_rim.edges_kernels import (
    PROFILE_STEP_PX,
    curve_normals_k,
    curves_k,
    edges_rows_k,
    info_k,
    maps_k,
    polarity_ask_k,
    rectify_edges_k,
    roi_maps_k,
)

__all__ = [
    "FLAT_CHECK_PX",
    "LEVEL_OFFSET_PX",
    "MIN_CONTRAST_DN",
    "RUN_TRIM",
    "RimRig",
    "curve_normals",
    "edge_profiles",
    "edges_views",
    "ellipse_curve",
    "n_profiles",
    "predicted_curves",
    "profile_geometry",
    "remap_roi",
    "rim_info",
    "rim_rig",
    "sample_view",
    "systematic_residual_px",
]

MIN_CONTRAST_DN = 12.0  # smallest step between the levels either side of an edge
FLAT_CHECK_PX = 1.5  # outside an edge, the level is checked flat this much further out
LEVEL_OFFSET_PX = 2.0  # the levels either side of an edge (the area window is ±2.25 px)
RUN_TRIM = 2  # profiles dropped at each end of a visible arc


@dataclass(frozen=True, eq=False)
class RimRig:
    """Per rig: the two :class:`~stereodist.geometry.rectify_table.RectifyTable`
    (``tables``, left and right) and the arrays the kernels take: ``cams`` (R1, R, T,
    the cameras' lens vectors; see :mod:`stereodist.geometry.rim_kernels`), ``Ps``
    (2, 3, 4) the rectified projections, ``tabs`` (the tables' flat arrays and params,
    left then right). :meth:`of_stereo` builds it."""

    tables: tuple[RectifyTable, RectifyTable] | None
    cams: tuple[NDArray[np.float64], ...]
    Ps: NDArray[np.float64]
    tabs: tuple[NDArray[np.float64], ...]

    @classmethod
    def of_stereo(cls, stereo: Any) -> RimRig:
        """From a :class:`~stereodist.geometry.sparse_stereo.SparseStereo` (~0.4 s: the tables)."""
        tl, tr = RectifyTable.of_stereo(stereo, "left"), RectifyTable.of_stereo(stereo, "right")
        rig = stereo.rig

        def f(a):  # writeable copies: the kernels' warmed-up types
            return np.array(a, np.float64, order="C", copy=True)

        cams = (
            f(stereo.rect.R1),
            f(rig.R),
            f(np.asarray(rig.T, np.float64).reshape(3)),
            f(lens_vector(rig.left)),
            f(lens_vector(rig.right)),
        )
        Ps = f(np.stack([stereo.rect.P1, stereo.rect.P2]))
        return cls((tl, tr), cams, Ps, (tl.flat, tr.flat, tl.params.copy(), tr.params.copy()))


_RIGS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def rim_rig(stereo: Any) -> RimRig:
    """The :class:`RimRig` of a ``SparseStereo`` (built once per rig object, ~0.4 s:
    the lookup tables)."""
    try:
        return _RIGS[stereo]
    except (KeyError, TypeError):
        pass
    t = RimRig.of_stereo(stereo)
    try:
        _RIGS[stereo] = t
    except TypeError:
        pass
    return t


def predicted_curves(rr: RimRig, c, n, r, *, m: int | None = None):
    """The circle (c (3,), n (3,), r) of ``L'`` projected into both raw views:
    (angles (m,), [(left raw (m, 2), outward normals (m, 2)), (right ...)]); ``m``
    None: one profile per ~3 px of the rim's image (:func:`n_profiles`)."""
    th, ql, qr, ml, mr = curves_k(c, n, float(r), m or 0, rr.cams)
    return th, [(ql, ml), (qr, mr)]


def curve_normals(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 2) outward unit normals of a closed curve sampled in order (N, 2)."""
    return curve_normals_k(np.ascontiguousarray(q, np.float64))


def edge_profiles(
    image: NDArray[np.uint8],
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    *,
    half_px: float,
    min_contrast: float = MIN_CONTRAST_DN,
    polarity: NDArray[np.int8] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.int8]]:
    """Sub-pixel edges along profiles across a predicted curve in a raw image.

    ARGUMENTS
        image: (H, W, 3) BGR or (H, W) grey uint8 raw image.
        points: (N, 2) finite raw pixels on the predicted curve; normals: (N, 2) unit
            profile directions there.
        half_px: the profiles span ``±half_px`` around the curve.
        min_contrast: smallest level difference across an edge (DN).
        polarity: (N,) per profile +1 (only edges getting brighter along the
            normal), -1 (darker), 0 (either); None: either everywhere.

    RETURNED VALUE
        ((N, 2) edge pixels (NaN where not found), (N,) found, (N,) polarity of the
        found edges (0 where none)). On each profile the edge is the local maximum
        of the intensity gradient (either polarity) nearest to the curve whose levels
        :data:`LEVEL_OFFSET_PX` either side differ by at least ``min_contrast``, at the
        sub-pixel position of its area (module docstring).
    """
    n = len(points)
    if n == 0:
        return np.full((0, 2), np.nan), np.zeros(0, bool), np.zeros(0, np.int8)
    geo = profile_geometry(half_px)
    q = np.ascontiguousarray(points, np.float64)
    m = np.ascontiguousarray(normals, np.float64)
    pol = np.zeros(n, np.int8) if polarity is None else np.asarray(polarity, np.int8)
    prof, inside, sel = sample_view(image, q, m, geo[3], half_px)
    e = np.full((n, 2), np.nan)
    ok = np.zeros(n, bool)
    sign = np.zeros(n, np.int8)
    flat = np.ones(n, np.int8)
    edges_rows_k(
        prof, inside, sel, q, m, pol, geo[0], geo[1], geo[2], geo[3], min_contrast, e, ok, sign,
        flat, 0,
    )  # fmt: skip
    return e, ok, sign


@functools.lru_cache(maxsize=64)
def profile_geometry(half_px: float):
    """(ns, k_lvl, k_flat, te): samples of the core profile, the level and flatness
    offsets (samples) and the extended sample positions (px) of profiles spanning
    ``±half_px`` (the core's are ``te[k_lvl : k_lvl + ns]``)."""
    step = PROFILE_STEP_PX
    k_lvl = round(LEVEL_OFFSET_PX / step)
    ns = round(2 * half_px / step) + 1
    k_flat = round(FLAT_CHECK_PX / step)
    # profile samples, extended by the level offset on both sides (and outside by the
    # flatness check)
    te = (np.arange(ns + 2 * k_lvl + k_flat) - (ns - 1) / 2 - k_lvl) * step
    return ns, k_lvl, k_flat, te


def sample_view(image, q, m, te, band):
    """((K, L) float32 intensity samples at ``q + m * te`` (bilinear, ``cv2.remap``
    of the ROI they span, grey; a BGR image is converted in the ROI only), (K,)
    whether every sample is inside the image, (K,) which profiles: those whose point
    is within ``band`` of the image). Samples outside repeat the border; NaN when the
    ROI is empty."""
    h, w = image.shape[:2]
    sel, mx, my, x0, y0, x1, y1, inside, usable = maps_k(q, m, te, w, h, band)
    if not usable:
        return np.full(mx.shape, np.nan, np.float32), np.zeros(len(sel), bool), sel
    roi = image[y0:y1, x0:x1]
    if roi.ndim == 3:
        roi = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
    prof = cv2.remap(
        roi.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return prof, inside, sel


def _f64c(a: NDArray) -> NDArray[np.float64]:
    """``a`` as a C-contiguous float64 array (the compiled kernels' type; no copy when
    it is one)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, np.float64)


def remap_roi(image: NDArray[np.uint8], mx: NDArray, my: NDArray) -> NDArray[np.float32]:
    """(K, J) float32 grey samples of ``image`` at raw pixels (``mx``, ``my``) (K, J)
    (bilinear: ``cv2.remap`` of the ROI they span; a BGR ROI is converted to grey;
    samples outside repeat the border; NaN maps give 0)."""
    h, w = image.shape[:2]
    usable, x0, y0, x1, y1, fx, fy = roi_maps_k(_f64c(mx), _f64c(my), w, h)
    if not usable:
        return np.zeros(mx.shape, np.float32)
    roi = image[y0:y1, x0:x1]
    if roi.ndim == 3:
        roi = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
    return cv2.remap(
        roi.astype(np.float32), fx, fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )


def edges_views(
    left,
    right,
    rr: RimRig,
    curves,
    band: float,
    polarity=None,
    theta=None,
    flat=None,
    min_contrast: float = MIN_CONTRAST_DN,
):
    """Edge points of both views along ``curves`` [(q (N, 2) raw, m (N, 2))] within
    ``band`` px; with ``polarity`` (per view (POLARITY_BINS,) int8, the last pair's
    per-arc polarity) and ``theta`` (N,) (the profiles' angles on the last circle),
    each profile asks for the polarity its arc's edge had; ``flat`` (both views'
    profiles stacked, int8): the side checked flat beyond each edge (+1 outside, the
    default; -1 inside; 0 neither: :func:`.edges_kernels.edges_rows_k`);
    ``min_contrast``: the smallest step (DN). Returns (the
    points for the fit, :class:`~stereodist.geometry.rim.StackedViews`; per view
    (edges (N, 2), used (N,), N, polarity of the found edges (N,)))."""
    ns, k_lvl, k_flat, te = profile_geometry(band)
    nq0, nq1 = len(curves[0][0]), len(curves[1][0])
    e = np.full((nq0 + nq1, 2), np.nan)
    ok = np.zeros(nq0 + nq1, bool)
    sign = np.zeros(nq0 + nq1, np.int8)
    if theta is not None and polarity is not None:
        pol = polarity_ask_k(theta, polarity[0], polarity[1], nq0, nq1)
    else:
        pol = np.zeros(nq0 + nq1, np.int8)
    q_all = np.concatenate([curves[0][0], curves[1][0]])
    m_all = np.concatenate([curves[0][1], curves[1][1]])
    if flat is None:
        flat = np.ones(nq0 + nq1, np.int8)
    o = k_flat if (flat < 0).any() else 0
    te_s = te if o == 0 else np.concatenate([te[0] - PROFILE_STEP_PX * np.arange(o, 0, -1), te])
    for side, img in enumerate((left, right)):
        sl = slice(0, nq0) if side == 0 else slice(nq0, None)
        q, m = q_all[sl], m_all[sl]
        prof, inside, sel = sample_view(img, q, m, te_s, band)
        if len(sel):
            edges_rows_k(
                prof, inside, sel, q, m, pol[sl], ns, k_lvl, k_flat, te,
                min_contrast, e[sl], ok[sl], sign[sl], flat[sl], o,
            )  # fmt: skip
    # both views' edges: inside the tables, runs trimmed, rectified, in one pass
    u, g, view, n_left = rectify_edges_k(e, ok, nq0, m_all, rr.tabs, RUN_TRIM)
    sv = StackedViews(u, g, view, rr.Ps, [n_left, len(u) - n_left])
    raw = [
        (e[:nq0], ok[:nq0], nq0, sign[:nq0]),
        (e[nq0:], ok[nq0:], nq1, sign[nq0:]),
    ]
    return sv, raw


SMOOTH_EDGES = 7  # the running mean's length along the rim (systematic_residual_px)


def systematic_residual_px(fit: RimFit, only_above: float | None = None) -> float | None:
    """The part of a fit's residuals that is smooth along the rim (px): per view, the
    edge points in order of their angle, the rms of the running mean over
    SMOOTH_EDGES neighbours, less what the edge noise leaves in it (the noise from
    neighbours' differences, ``mean(diff²) / 2``, over SMOOTH_EDGES); the larger of the
    two views (0 for a view with fewer than 3 x SMOOTH_EDGES points). One circle fits a
    rim's edges to their noise: a smooth misfit means they are not one circle (a fit
    mixing the lip's edge on one arc with a print's or a shading's on another).

    ``only_above``: None (not computed) when no view's can exceed it: a running mean's
    mean square is at most ``sum(r²) / (N - SMOOTH_EDGES + 1)`` (each residual is in at
    most SMOOTH_EDGES windows; Cauchy-Schwarz), one dot product per view instead of the
    sort and the mean (a clean rim: ~3 k instructions instead of ~0.3 M)."""
    k = SMOOTH_EDGES
    views = [
        (np.asarray(rv, np.float64), th)
        for rv, th in zip(fit.residuals_px, fit.theta, strict=True)
        if len(rv) >= 3 * k
    ]
    if only_above is not None and all(
        float(r @ r) / (len(r) - k + 1) <= only_above**2 for r, _ in views
    ):
        return None
    worst = 0.0
    for r0, th in views:
        r = r0[np.argsort(np.mod(th, 2 * np.pi))]
        sm = np.convolve(r, np.full(k, 1.0 / k), mode="valid")
        noise2 = 0.5 * float(np.mean(np.diff(r) ** 2))
        worst = max(worst, float(np.mean(sm**2)) - noise2 / k)
    return float(np.sqrt(max(worst, 0.0)))


def rim_info(fit: RimFit, raw, theta=None) -> dict[str, Any]:
    """Visible share and largest gap per view of a fit of the edges ``raw`` (from
    :func:`edges_views`); with ``theta`` (the profiles' angles), the edge polarity per
    arc for the next pair (:func:`.edges_kernels.info_k`)."""
    (e0, _o0, n0, s0), (e1, _o1, n1, s1) = raw
    use = theta is not None
    vis, gaps, per, pol = info_k(
        fit.theta[0], fit.theta[1], e0, e1, n0, n1, s0, s1,
        theta if use else np.zeros(0), use,
    )  # fmt: skip
    per = [float(p) for p in per if p >= 0]
    return {
        "visible": [float(vis[0]), float(vis[1])],
        "gap_deg": [float(gaps[0]), float(gaps[1])],
        "edges": int(sum(len(r) for r in fit.residuals_px)),
        "polarity": (pol[0], pol[1]) if use else None,
        # (the mean of one or two numbers: numpy's sum and division, without its call)
        "n_profiles": n_profiles(sum(per) / len(per)) if per else None,
    }


def ellipse_curve(e: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """(n, 2) points of an EdgeDrawing ellipse (cx, cy, r, a, b, angle_deg)."""
    cx, cy, rc, a, b, ang = (float(v) for v in e)
    if rc > 0:
        a = b = rc
        ang = 0.0
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ph = np.radians(ang)
    c, s = np.cos(ph), np.sin(ph)
    x = a * np.cos(t)
    y = b * np.sin(t)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)


def n_profiles(perimeter_px: float) -> int:
    """Profiles per view: one per ~3 px of the rim's image (independent samples),
    48 to 100 (the centre's σ falls as 1/√N; the cost is mostly per call, not per profile)."""
    return int(min(max(perimeter_px / 3.0, 48.0), 100.0))  # (np.clip's result, scalar)
