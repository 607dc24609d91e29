"""The markerless cup rim: ``--targets cup-rim[:R]`` (R: the rim's radius in mm, if known).

The rim is the cup's outer top edge, a 3D circle. Per pair (docs/cup-rim.md):

1. **Edges.** Along ~N profiles normal to a predicted rim curve in each *raw* image,
   the edge is the strong intensity step nearest to the prediction, of the polarity
   the rim had there on the last pair (per 10° arc: the rim's inner edge is the
   opposite step), with a flat level just outside it (a step against a textured face
   is not the rim), located to sub-pixel by its **area** in a window re-centred on it
   (no bias from the sub-pixel phase; vignetting, exposure and polarity cancel). The
   prediction is the last 3D circle (moved by the last velocity) projected through the
   lens (tracking), or, when lost, an ellipse of EdgeDrawing's detector
   (``cv2.ximgproc``; FACTS.md: the most accurate of OpenCV's) in each view. The lens
   is strong (k1 ≈ -0.33): the rim is not an ellipse in the raw image, so only the
   edge *points* are used; they are rectified (a 1-px lookup table of the exact
   undistortion + rectification, bilinear: < 0.002 px), never the images.
2. **Full search** pairs the left and right candidate ellipses by their extent in
   rectified rows (the top and bottom of a circle's images agree in y after
   rectification) and a plausible disparity, fits up to :data:`MAX_PAIRS_TRIED`
   pairs, looks outward from each found circle (EdgeDrawing often closes the rim's
   *inner* edge only), and takes the largest circle seen ≥ :data:`FULL_MIN_VISIBLE`
   in both views (not the liquid's edge, not the cup's half-hidden base).
3. **3D circle** (:mod:`stereodist.geometry.rim`): the conic-based pose starts a joint
   fit of centre, normal and radius to the reprojection errors of every edge point of
   both views (raw px, along the profiles), with R as a prior when given. Outliers
   and whole arcs whose edges are all shifted are dropped and the fit repeated; when
   the fit moved the rim by > :data:`REFINE_SHIFT_PX` the profiles are laid again
   around it (±2.5 px) for the final fit. The covariance (7x7 over centre, normal,
   radius) comes from the fit's Jacobian, the edge noise measured by its residuals
   (inflated for errors shared along arcs) and a floor for systematic edge error.

Speed (issue 13): the per-pair work is compiled (:mod:`stereodist.jit` kernels, the
``_k`` functions below; ~12 calls and two ``cv2.remap`` per tracked pair, ~1.9 M x86
instructions, docs/cup-rim.md "Speed"), compiled or loaded from numba's cache when a
target is built (:func:`warm_cup_rim_kernels`). The lens projection is
``cv2.projectPoints``' model (every distortion model a Camera can have).

Observation (``kind="cup-rim"``, one name ``cup-rim``): ``circle`` in frame L;
``left_px``/``right_px`` the raw projections of the circle's 3D centre (not the
ellipse centres), ``rect_left``/``rect_right`` their rectified positions; ``extra``:
``visible_left``/``visible_right`` (fraction of the rim found in each view),
``residual_px`` (rms of the fit), ``radius_mm``, ``edges`` (points used), ``search``
(``track`` or ``full``).

Flags (reason prefix ``rim:``), thresholds measured on the simulator
(docs/cup-rim.md):

- INVALID ``rim: no consistent rim ellipse in both views`` (lost: no circle found, or
  tracking kept less than :data:`MIN_VISIBLE` of it and the full search found none);
- INVALID when less than :data:`MIN_VISIBLE` of the rim is seen in a view, or the
  fit's rms residual exceeds :data:`MAX_RESIDUAL_PX`;
- DEGRADED when less than :data:`GOOD_VISIBLE` is seen in a view, or the largest
  unseen arc is over :data:`MAX_GAP_DEG`: a partial rim's fit is honest only while
  its σ stays small, so the reading is DEGRADED unless the centre's σ is below
  :data:`PARTIAL_OK_SIGMA_MM`.

SYNOPSIS
    target = CupRimTarget.from_spec("40")          # rim radius 40 mm known
    [obs] = target.locate(left_bgr, right_bgr, SparseStereo(rig))
    obs.circle.centre, obs.extra["visible_left"], obs.flags
"""

from __future__ import annotations

import weakref
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.lens_kernels import lens_vector, project_normalised_k
from stereodist.geometry.primitives import Circle3D
from stereodist.geometry.rim import (
    EDGE_SIGMA_FLOOR_PX,
    RimFit,
    StackedViews,
    _circle_cov7_k,
    _circle_points_k,
    _fit_k,
    _fit_result,
    conic_pose,
    warm_kernels,
)
from stereodist.jit import kernel, warm
from stereodist.targets.base import DEGRADED, INVALID, Observation, register

__all__ = ["CupRimTarget", "RectifyTable", "edge_profiles"]

NAME = "cup-rim"
MIN_VISIBLE = 0.30  # below: INVALID
GOOD_VISIBLE = 0.60  # below: DEGRADED unless the fit is tight
MAX_GAP_DEG = 150.0  # largest unseen arc of a VALID reading (unless tight)
PARTIAL_OK_SIGMA_MM = 0.15  # a partial rim whose centre σ is below this stays VALID
MAX_RESIDUAL_PX = 0.5  # rms residual (px) of a usable fit (clean 0.03-0.06, MJPG 0.06-0.4)
EDGE_BIAS_PX = 0.08  # systematic edge error the covariance allows (see _model_floor)
RADIUS_PRIOR_SIGMA_MM = 0.5  # how well a user knows a cup's rim radius
MIN_CONTRAST_DN = 12.0  # smallest step between the levels either side of an edge
TRACK_BAND_PX = 8.0  # largest half-width of the first profiles when tracking
TRACK_BAND_MIN_PX = 4.0  # smallest (3 px + twice the last prediction error, in between)
REFINE_BAND_PX = 2.5  # half-width of the profiles around a fitted circle
ED_BAND_PX = 5.0  # half-width around an EdgeDrawing ellipse (not the distorted rim)
MAX_AXIS_RATIO = 8.0  # flattest rim ellipse searched for (a rim seen 83° off its axis)
FULL_MIN_VISIBLE = 0.5  # a full search's circle must be seen this much in both views
MAX_PAIRS_TRIED = 4  # candidate ellipse pairs fitted by a full search
OUTER_SEARCH = 0.2  # look this far (share of the radius) outside a found circle for the rim
POLARITY_BINS = 36  # arcs of 10° with their own edge polarity (front / back of a cup)
RUN_TRIM = 2  # profiles dropped at each end of a visible arc
REFINE_SHIFT_PX = 1.0  # a tracked fit this close to its prediction is not refined
PROFILE_STEP_PX = 0.5
_N_SUB = 12  # midpoint samples of the re-centred area window
RECENTRE_PASSES = 1  # re-centrings of the area window (a 2nd changes < 0.005 px)
FLAT_CHECK_PX = 1.5  # outside an edge, the level is checked flat this much further out
FLAT_TOL = 0.12  # ... to this share of the edge's contrast
LEVEL_OFFSET_PX = 2.0  # the levels either side of an edge (the area window is ±2.25 px)
# Neighbouring profiles ~2-3 px apart share pixels through bilinear sampling and blur:
# the fit's variance is inflated by this factor (checked by the Monte Carlo coverage
# test, tests/targets/test_cup_rim.py).
EDGE_CORRELATION = 2.0
# The covariance is inflated further when the residuals are shared along arcs of the
# rim (geometry.rim.arc_inflation over this many arcs per view)
ARC_BINS = 12
ARC_BIAS_PX = 0.12  # an arc whose residuals' mean exceeds this (and 3.5 σ/√k) is dropped


class RectifyTable:
    """Raw -> rectified pixels of one camera by a 1 px lookup table (bilinear).

    Built once per rig and side (~0.2 s) from ``SparseStereo.rectify_left/right``;
    the interpolation error is < 0.002 px over the sensor of a seed-like lens, and the
    Jacobian (d rect / d raw, from the same cell) is good to < 1 %.
    """

    MARGIN = 3

    def __init__(self, stereo: Any, side: str) -> None:
        w, h = (stereo.rig.left if side == "left" else stereo.rig.right).image_size
        m = self.MARGIN
        self.x0, self.y0 = -float(m), -float(m)
        xs = np.arange(-m, w + m, dtype=np.float64)
        ys = np.arange(-m, h + m, dtype=np.float64)
        gx, gy = np.meshgrid(xs, ys)
        f = stereo.rectify_left if side == "left" else stereo.rectify_right
        self.tab = f(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(len(ys), len(xs), 2)
        self.shape = self.tab.shape[:2]
        self._flat = np.ascontiguousarray(self.tab.reshape(-1, 2))

    def inside(self, p: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N,) whether raw pixels (N, 2) are inside the table."""
        hh, ww = self.shape
        fx = p[:, 0] - self.x0
        fy = p[:, 1] - self.y0
        return (fx >= 0) & (fx < ww - 1) & (fy >= 0) & (fy < hh - 1)

    def __call__(self, p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(N, 2) raw pixels (inside) -> ((N, 2) rectified pixels, (N, 2, 2) Jacobians)."""
        p = np.ascontiguousarray(p, np.float64).reshape(-1, 2)
        return _lookup_k(self._flat, self.shape[1], self.x0, self.y0, p)


@kernel
def _lookup_k(flat, width, x0, y0, p):
    """:func:`_bilinear_k` of raw pixels ``p`` (N, 2): ((N, 2), (N, 2, 2))."""
    u = np.empty((p.shape[0], 2))
    J = np.empty((p.shape[0], 2, 2))
    for i in range(p.shape[0]):
        _bilinear_k(flat, width, x0, y0, p[i, 0], p[i, 1], u[i], J[i])
    return u, J


@kernel
def _bilinear_k(flat, width, x0, y0, px, py, out, J):
    """The bilinear value (2,) of the flat (H W, 2) table at the raw pixel (px, py)
    (inside it) into ``out``, its Jacobian d value / d (x, y) (2, 2) into ``J``."""
    fx = px - x0
    fy = py - y0
    i = int(fx)
    j = int(fy)
    ax = fx - i
    ay = fy - j
    cell = j * width + i
    for k in range(2):
        t00 = flat[cell, k]
        t01 = flat[cell + 1, k]
        t10 = flat[cell + width, k]
        t11 = flat[cell + width + 1, k]
        d0 = t01 - t00
        d1 = t11 - t10
        top = t00 + d0 * ax
        bot = t10 + d1 * ax
        out[k] = top + (bot - top) * ay
        J[k, 0] = d0 + (d1 - d0) * ay
        J[k, 1] = bot - top


class _RigData:
    """Per rig: the two :class:`RectifyTable` and the arrays the kernels take (the
    cameras' lens vectors, the rotations)."""

    def __init__(self, stereo: Any) -> None:
        self.tables = (RectifyTable(stereo, "left"), RectifyTable(stereo, "right"))
        rig = stereo.rig

        def f(a, dtype=np.float64):  # writeable copies: the kernels' warmed-up types
            return np.array(a, dtype, order="C", copy=True)

        self.cams = (
            f(stereo.rect.R1, np.float64),
            f(rig.R, np.float64),
            f(np.asarray(rig.T, np.float64).reshape(3)),
            f(lens_vector(rig.left)),
            f(lens_vector(rig.right)),
        )
        self.Ps = f(np.stack([stereo.rect.P1, stereo.rect.P2]), np.float64)
        tl, tr = self.tables
        self.tabs = (
            tl._flat,
            tr._flat,
            np.array([tl.x0, tl.y0, tl.shape[0], tl.shape[1]], np.float64),
            np.array([tr.x0, tr.y0, tr.shape[0], tr.shape[1]], np.float64),
        )


_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _rig_data(stereo: Any) -> _RigData:
    try:
        return _TABLES[stereo]
    except (KeyError, TypeError):
        pass
    t = _RigData(stereo)
    try:
        _TABLES[stereo] = t
    except TypeError:
        pass
    return t


def _tables(stereo: Any) -> tuple[RectifyTable, RectifyTable]:
    """The left and right :class:`RectifyTable` of a rig (built once per rig)."""
    return _rig_data(stereo).tables


# ----------------------------------------------------------------------- projection
@kernel
def _project_k(X, lens, out, row):
    """Distorted pixels of points ``X`` (N, 3) of a camera's frame into ``out[row:row
    + N]`` (NaN at or behind the camera): ``cv2.projectPoints``' model (rvec = tvec =
    0) through the camera's lens vector ``lens`` (37,)
    (:func:`stereodist.geometry.lens_kernels.lens_vector`)."""
    for i in range(X.shape[0]):
        Z = X[i, 2]
        if not Z > 0:
            out[row + i, 0] = np.nan
            out[row + i, 1] = np.nan
            continue
        z = 1.0 / Z
        out[row + i, 0], out[row + i, 1] = project_normalised_k(lens, X[i, 0] * z, X[i, 1] * z)


@kernel
def _raw_k(Xp, cams):
    """L' points (N, 3) -> raw pixels (N, 2) left, (N, 2) right (NaN behind a camera);
    ``cams`` from :class:`_RigData`."""
    R1, R, T, lens_l, lens_r = cams
    n = Xp.shape[0]
    XL = np.empty((n, 3))
    XR = np.empty((n, 3))
    for i in range(n):
        for j in range(3):  # x_L = R1ᵀ x'
            XL[i, j] = Xp[i, 0] * R1[0, j] + Xp[i, 1] * R1[1, j] + Xp[i, 2] * R1[2, j]
        for j in range(3):
            XR[i, j] = XL[i, 0] * R[j, 0] + XL[i, 1] * R[j, 1] + XL[i, 2] * R[j, 2] + T[j]
    ql = np.empty((n, 2))
    qr = np.empty((n, 2))
    _project_k(XL, lens_l, ql, 0)
    _project_k(XR, lens_r, qr, 0)
    return ql, qr


@kernel
def _curve_normals_k(q):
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


def _curve_normals(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 2) outward unit normals of a closed curve sampled in order (N, 2)."""
    return _curve_normals_k(np.ascontiguousarray(q, np.float64))


@kernel
def _curves_k(c, n, r, m, cams):
    """The predicted rim in both raw views: (angles (m,), left (m, 2) and right (m, 2)
    raw pixels, their outward normals (m, 2) each). ``m`` <= 0: one profile per ~3 px
    of the left image's perimeter (:func:`_n_profiles`, from 16 points)."""
    if m <= 0:
        th16 = np.arange(16) * (2 * np.pi / 16)
        nn = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        pl, _ = _raw_k(_circle_points_k(c, nn, r, th16), cams)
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
    ql, qr = _raw_k(_circle_points_k(c, nn, r, th), cams)
    return th, ql, qr, _curve_normals_k(ql), _curve_normals_k(qr)


# ----------------------------------------------------------------------------- edges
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
    geo = _profile_geometry(half_px)
    q = np.ascontiguousarray(points, np.float64)
    m = np.ascontiguousarray(normals, np.float64)
    pol = np.zeros(n, np.int8) if polarity is None else np.asarray(polarity, np.int8)
    prof, inside, sel = _sample_view(image, q, m, geo[3], half_px)
    e = np.full((n, 2), np.nan)
    ok = np.zeros(n, bool)
    sign = np.zeros(n, np.int8)
    _edges_rows_k(
        prof, inside, sel, q, m, pol, geo[0], geo[1], geo[2], geo[3], min_contrast, e, ok, sign
    )
    return e, ok, sign


def _profile_geometry(half_px: float):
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


@kernel
def _maps_k(q, m, te, w, h, band):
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


def _sample_view(image, q, m, te, band):
    """((K, L) float32 intensity samples at ``q + m * te`` (bilinear, ``cv2.remap``
    of the ROI they span, grey; a BGR image is converted in the ROI only), (K,)
    whether every sample is inside the image, (K,) which profiles: those whose point
    is within ``band`` of the image). Samples outside repeat the border; NaN when the
    ROI is empty."""
    h, w = image.shape[:2]
    sel, mx, my, x0, y0, x1, y1, inside, usable = _maps_k(q, m, te, w, h, band)
    if not usable:
        return np.full(mx.shape, np.nan, np.float32), np.zeros(len(sel), bool), sel
    roi = image[y0:y1, x0:x1]
    if roi.ndim == 3:
        roi = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
    prof = cv2.remap(
        roi.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return prof, inside, sel


@kernel
def _edges_rows_k(
    prof, inside, sel, pts, nrm, pol, ns, k_lvl, k_flat, te, min_contrast, e, ok, sign
):
    """The edge on each sampled profile (K, L) of rows ``sel`` (K,) of the curve
    ``pts``, ``nrm`` (N, 2) with the polarity asked per profile ``pol`` (N,), written
    into rows ``sel`` of ``e`` (N, 2) (left NaN where none), ``ok`` (N,), ``sign``
    (N,) (see :func:`edge_profiles`)."""
    step = PROFILE_STEP_PX
    half_w = (k_lvl + 0.5) * step
    last = te.shape[0] - 1
    nw = 2 * k_lvl + 2  # samples of the first area window, t_a .. t_b
    off = np.empty(_N_SUB + 2)
    off[0] = -1.0
    off[_N_SUB + 1] = 1.0
    for s in range(_N_SUB):
        off[s + 1] = (s + 0.5) / _N_SUB * 2 - 1  # midpoints in (-1, 1)
    off *= half_w
    pv = np.empty(_N_SUB + 2)
    for a in range(prof.shape[0]):
        p = prof[a]
        row = sel[a]
        want = pol[row]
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
            # outside (away from the cup) the level must be flat a little further
            # out: a step against the face's texture, a lip or a hand's edge is
            # biased, not the rim's
            far = np.float64(p[j + 1 + 2 * k_lvl + k_flat])
            if not abs(far - hi) <= FLAT_TOL * ac:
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
            for t in range(_N_SUB + 2):
                fi = (tc + off[t] - te[0]) / step
                i0 = min(max(int(np.floor(fi)), 0), last - 1)
                fr = fi - i0
                p0 = np.float64(p[i0])
                pv[t] = p0 + (np.float64(p[i0 + 1]) - p0) * fr
            lo_, hi_ = pv[0], pv[_N_SUB + 1]
            d_ = hi_ - lo_ if hi_ - lo_ != 0 else 1.0
            acc = 0.0
            for t in range(1, _N_SUB + 1):
                acc += (pv[t] - lo_) / d_
            area = (2 * half_w / _N_SUB) * acc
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
def _trim_runs_k(ok, lo, hi, k):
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
def _rectify_edges_k(e, ok, nq0, m_all, tabs, k_trim):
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
    _trim_runs_k(ok, 0, nq0, k_trim)
    _trim_runs_k(ok, nq0, n, k_trim)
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
            _bilinear_k(fl, int(gl[3]), gl[0], gl[1], e[i, 0], e[i, 1], u[a], J)
        else:
            _bilinear_k(fr, int(gr[3]), gr[0], gr[1], e[i, 0], e[i, 1], u[a], J)
            view[a] = 1
        # g = Dᵀ m with D = J⁻¹ (the 2x2 inverse written out)
        det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        g[a, 0] = (J[1, 1] * m_all[i, 0] - J[1, 0] * m_all[i, 1]) / det
        g[a, 1] = (-J[0, 1] * m_all[i, 0] + J[0, 0] * m_all[i, 1]) / det
        a += 1
    return u, g, view, n_left


@kernel
def _polarity_ask_k(theta, pol_l, pol_r, nq0, nq1):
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
def _fit_outliers_k(u, g, view, Ps, c0, n0, r0, has_prior, rp, sr):
    """The target's fit of stacked edge points (``fit_circle_two_views``' kernel):
    fit, drop outliers (> max(3.5 MAD σ, 0.3 px)) and whole arcs whose edges are all
    shifted (the rim against a textured face or a lip: errors that do not average
    out), and fit again from the first fit when an arc went or more than a few points
    of a view (a lone outlier among ~200 moves the fit by < 0.1 σ). Returns (the fit's
    output, the points per view it used (V,))."""
    nv = Ps.shape[0]
    out = _fit_k(
        u, g, view, Ps, c0, n0, r0, has_prior, rp, sr, 10, EDGE_SIGMA_FLOOR_PX,
        EDGE_CORRELATION, 1e-4, ARC_BINS,
    )  # fmt: skip
    sizes = np.zeros(nv, np.intp)
    for i in range(len(view)):
        sizes[view[i]] += 1
    if not out[0]:
        return out, sizes
    res, th = out[5], out[6]
    m = len(res)
    mad = 1.4826 * np.median(np.abs(res))
    thr = max(3.5 * mad, 0.3)
    keep = np.abs(res) < thr
    nb = ARC_BINS * nv
    cnt = np.zeros(nb)
    tot = np.zeros(nb)
    b = np.empty(m, np.intp)
    two_pi = 2 * np.pi
    for i in range(m):
        b[i] = int(np.floor(np.mod(th[i], two_pi) / two_pi * ARC_BINS)) % ARC_BINS
        b[i] += view[i] * ARC_BINS
        if keep[i]:
            cnt[b[i]] += 1.0
            tot[b[i]] += res[i]
    bad_arc = np.zeros(nb, np.bool_)
    any_bad = False
    for k in range(nb):
        mean = tot[k] / max(cnt[k], 1.0)
        lim = max(ARC_BIAS_PX, 3.5 * mad / np.sqrt(max(cnt[k], 1.0)))
        bad_arc[k] = cnt[k] >= 3 and abs(mean) > lim
        any_bad = any_bad or bad_arc[k]
    dropped = np.zeros(nv, np.intp)
    for i in range(m):
        if bad_arc[b[i]]:
            keep[i] = False
        if not keep[i]:
            dropped[view[i]] += 1
    changed = any_bad
    for k in range(nv):
        changed = changed or dropped[k] > max(2.0, 0.02 * sizes[k])
    if not changed:
        return out, sizes
    idx = np.flatnonzero(keep)
    out2 = _fit_k(
        u[idx], g[idx], view[idx], Ps, out[1], out[2], out[3], has_prior, rp, sr, 10,
        EDGE_SIGMA_FLOOR_PX, EDGE_CORRELATION, 1e-5, ARC_BINS,
    )  # fmt: skip
    if not out2[0]:
        return out, sizes
    return out2, sizes - dropped


@kernel
def _info_k(th_l, th_r, e_l, e_r, n_l, n_r, s_l, s_r, theta, use_theta):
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
def _shift_k(c, n, r, th, cams, ql, ml, qr, mr, okl, okr):
    """How far the fitted rim (c, n, r) moved from the predicted curves ``ql``,
    ``qr`` (N, 2) along their normals ``ml``, ``mr`` at the profiles that found the
    rim (``okl``, ``okr``) (px, the largest of both views; NaN ignored), and the raw
    pixels (1, 2) of its centre in each view."""
    nn = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    X = np.empty((len(th) + 1, 3))
    X[: len(th)] = _circle_points_k(c, nn, r, th)
    X[len(th)] = c
    fl, fr = _raw_k(X, cams)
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
def _observation_k(c, n, cov6, R1, Ps, f, b, bias):
    """The observation's numbers from a fit in L' (centre c (3,), normal n (3,),
    cov6 (6, 6)): (centre (3,) and normal (3,) in frame L, the (7, 7) covariance
    over (centre, normal, radius) in frame L with the floor of the edge locator's
    systematic error added, the centre's rectified pixels (2,) in each view, the
    centre's lateral σ in px, its 3D σ in mm).

    The floor: an edge bias of ``bias`` px (EDGE_BIAS_PX) that does not average out
    over the rim (a thin rim whose inner edge is within the level window, a weak
    step against the cup's own wall) moves the centre by ``b Z / f`` sideways and
    ``b Z² / (f B)`` in depth and the radius by ``b Z / f``. Measured on the
    simulator's ray-cast cup (docs/cup-rim.md): without it the centre's σ was 1.5-2x
    too small at 200-250 mm."""
    R1T = np.ascontiguousarray(R1.T)
    cL = R1T @ c
    nL = R1T @ n
    nn = n / np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    cov7 = _circle_cov7_k(cov6, nn, R1T)
    z = max(c[2], 1.0)
    lat = bias * z / f
    dep = bias * z * z / (f * b)
    D = np.zeros((3, 3))
    D[0, 0] = lat * lat
    D[1, 1] = lat * lat
    D[2, 2] = dep * dep
    cov7[:3, :3] += R1T @ D @ R1T.T
    cov7[6, 6] += lat * lat
    rect = np.empty((2, 2))
    for v in range(2):
        P = Ps[v]
        h0 = P[0, 0] * c[0] + P[0, 1] * c[1] + P[0, 2] * c[2] + P[0, 3]
        h1 = P[1, 0] * c[0] + P[1, 1] * c[1] + P[1, 2] * c[2] + P[1, 3]
        h2 = P[2, 0] * c[0] + P[2, 1] * c[1] + P[2, 2] * c[2] + P[2, 3]
        rect[v, 0] = h0 / h2
        rect[v, 1] = h1 / h2
    s_c = np.sqrt(max(cov7[0, 0] + cov7[1, 1], 0.0) / 2)
    sig_c = np.sqrt(max(cov7[0, 0] + cov7[1, 1] + cov7[2, 2], 0.0))
    return cL, nL, cov7, rect[0].copy(), rect[1].copy(), f * s_c / max(c[2], 1e-9), sig_c


def _ellipse_curve(e: NDArray[np.float64], n: int) -> NDArray[np.float64]:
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


def _n_profiles(perimeter_px: float) -> int:
    """Profiles per view: one per ~3 px of the rim's image (independent samples),
    48 to 100 (the centre's σ falls as 1/√N; the cost is mostly per call, not per profile)."""
    return int(np.clip(perimeter_px / 3.0, 48, 100))


def _pick_rim(outs: list) -> Any:
    """The rim among fitted circles ``[(RimFit, info)]``: of those seen at least
    FULL_MIN_VISIBLE in both views (a full search takes no half circle: with the rim
    hidden by a hand or out of a view it would find the cup's base, the front half of
    a circle of the rim's radius), the largest (the rim's inner edge and the liquid's
    are smaller);
    of circles as large as the largest (within 5 %: a cup's base is a circle of the
    rim's radius too) the one seen most completely, or, within 0.15, the nearest."""
    good = [o for o in outs if min(o[1]["visible"]) >= FULL_MIN_VISIBLE]
    if not good:
        return None
    rmax = max(o[0].radius for o in good)
    big = [o for o in good if o[0].radius >= 0.95 * rmax]
    vmax = max(min(o[1]["visible"]) for o in big)
    seen = [o for o in big if min(o[1]["visible"]) >= vmax - 0.15]
    return min(seen, key=lambda o: float(o[0].centre[2]))


# ----------------------------------------------------------------------------- target
@register(
    NAME,
    syntax="cup-rim[:R]",
    help="a cup's rim without a marker (R: rim radius in mm, if known)",
)
class CupRimTarget:
    """The markerless cup rim (see the module docstring).

    ARGUMENTS
        radius_mm: the rim's radius if known (a prior of ±``radius_sigma_mm``).
        radius_sigma_mm: the prior's 1-σ (mm).
        name: the primitive's name.
    """

    kind = NAME
    #: the edges are found on grey (BGR input is converted per ROI): the live runner
    #: may decode only the JPEG's luma (docs/cup-rim.md, "Speed")
    image_needs: ClassVar[str] = "grey"

    def __init__(
        self,
        radius_mm: float | None = None,
        *,
        radius_sigma_mm: float = RADIUS_PRIOR_SIGMA_MM,
        name: str = NAME,
    ) -> None:
        if radius_mm is not None and not (np.isfinite(radius_mm) and 2.0 <= radius_mm <= 200.0):
            raise InputError(f"cup-rim: radius must be 2-200 mm, got {radius_mm}")
        if not radius_sigma_mm > 0:
            raise InputError(f"cup-rim: radius σ must be positive, got {radius_sigma_mm}")
        self.radius_mm = radius_mm
        self.radius_sigma_mm = float(radius_sigma_mm)
        self.names = (name,)
        self._name = name
        self._last: tuple[NDArray, NDArray, float] | None = None  # (c', n', r) in L'
        self._prev: NDArray | None = None
        self._polarity: tuple[NDArray[np.int8], NDArray[np.int8]] | None = None
        self._n_prof: int | None = None  # profiles per view of the last pair
        self._shift = TRACK_BAND_PX  # last prediction error (px)
        warm_cup_rim_kernels()

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> CupRimTarget:
        """``cup-rim`` or ``cup-rim:R`` (R in mm). Raises InputError."""
        if arg is None or not arg.strip():
            return cls()
        try:
            r = float(arg)
        except ValueError as exc:
            raise InputError(f"cup-rim:{arg}: R must be the rim radius in mm") from exc
        return cls(r)

    def reset(self) -> None:
        self._last = None
        self._prev = None
        self._polarity = None
        self._n_prof = None
        self._shift = TRACK_BAND_PX

    # -------------------------------------------------------------------- locate
    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: Any
    ) -> list[Observation]:
        """One observation of the rim (see the module docstring)."""
        rd = _rig_data(stereo)
        result = None
        search = "track"
        if self._last is not None:
            result = self._track(left, right, stereo, rd)
        if result is None:
            search = "full"
            self._prev = None
            result = self._full_search(left, right, stereo, rd)
        if result is None:
            self.reset()
            obs = Observation(name=self._name, kind=NAME, note="rim: not found")
            obs.extra.update(search=search, visible_left=0.0, visible_right=0.0)
            obs.flag(INVALID, "rim: no consistent rim ellipse in both views")
            return [obs]
        fit, info = result
        if self._last is not None:
            self._prev = self._last[0]
        self._last = (fit.centre, fit.normal, fit.radius)
        self._polarity = info["polarity"]
        self._n_prof = info["n_profiles"]
        return [self._observation(fit, info, stereo, search)]

    # -------------------------------------------------------------------- internals
    def _project_raw(self, stereo: Any, Xp: NDArray[np.float64]):
        """L' points (N, 3) -> raw (N, 2) left, right pixels (NaN behind a camera)."""
        return _raw_k(np.ascontiguousarray(Xp, np.float64), _rig_data(stereo).cams)

    @staticmethod
    def _predicted_curves(rd: _RigData, c, n, r, *, m: int | None = None):
        """The rim (c, n, r) projected: (angles (m,), [(left raw (m, 2), normals),
        (right ...)]); ``m`` None: from the rim image's size."""
        th, ql, qr, ml, mr = _curves_k(c, n, float(r), m or 0, rd.cams)
        return th, [(ql, ml), (qr, mr)]

    def _edges_views(self, left, right, rd, curves, band, theta=None):
        """Edge points of both views along ``curves`` [(q (N, 2) raw, m (N, 2))];
        ``theta`` (N,): the profiles' angles on the last circle, to ask for the
        polarity its edges had there. Returns (the points for the fit,
        :class:`StackedViews`; per view (edges (N, 2), used (N,), N, polarity of the
        found edges (N,)))."""
        ns, k_lvl, k_flat, te = _profile_geometry(band)
        nq0, nq1 = len(curves[0][0]), len(curves[1][0])
        e = np.full((nq0 + nq1, 2), np.nan)
        ok = np.zeros(nq0 + nq1, bool)
        sign = np.zeros(nq0 + nq1, np.int8)
        if theta is not None and self._polarity is not None:
            pol = _polarity_ask_k(theta, self._polarity[0], self._polarity[1], nq0, nq1)
        else:
            pol = np.zeros(nq0 + nq1, np.int8)
        q_all = np.concatenate([curves[0][0], curves[1][0]])
        m_all = np.concatenate([curves[0][1], curves[1][1]])
        for side, img in enumerate((left, right)):
            sl = slice(0, nq0) if side == 0 else slice(nq0, None)
            q, m = q_all[sl], m_all[sl]
            prof, inside, sel = _sample_view(img, q, m, te, band)
            if len(sel):
                _edges_rows_k(
                    prof, inside, sel, q, m, pol[sl], ns, k_lvl, k_flat, te,
                    MIN_CONTRAST_DN, e[sl], ok[sl], sign[sl],
                )  # fmt: skip
        # both views' edges: inside the tables, runs trimmed, rectified, in one pass
        u, g, view, n_left = _rectify_edges_k(e, ok, nq0, m_all, rd.tabs, RUN_TRIM)
        sv = StackedViews.stacked(u, g, view, rd.Ps, [n_left, len(u) - n_left])
        raw = [
            (e[:nq0], ok[:nq0], nq0, sign[:nq0]),
            (e[nq0:], ok[nq0:], nq1, sign[nq0:]),
        ]
        return sv, raw

    def _fit(self, sv: StackedViews, init):
        """Fit, drop outliers (an occluder's edge, a specular blob, whole arcs whose
        edges are all shifted), fit again (:func:`_fit_outliers_k`). Returns the fit
        or None."""
        has_prior = self.radius_mm is not None
        out, sizes = _fit_outliers_k(
            sv.u, sv.g, sv.view, sv.Ps,
            np.asarray(init[0], np.float64), np.asarray(init[1], np.float64), float(init[2]),
            has_prior, float(self.radius_mm or 0.0), self.radius_sigma_mm,
        )  # fmt: skip
        return _fit_result(list(sizes), out)

    def _refine(self, left, right, rd, fit: RimFit, *, polarity: bool = True):
        """Profiles around a fitted circle (±REFINE_BAND_PX), then the final fit."""
        th, curves = self._predicted_curves(rd, fit.centre, fit.normal, fit.radius)
        sv, raw = self._edges_views(
            left, right, rd, curves, REFINE_BAND_PX, th if polarity else None
        )
        if min(sv.sizes) < 6:
            return None
        fit2 = self._fit(sv, (fit.centre, fit.normal, fit.radius))
        if fit2 is None:
            return None
        return fit2, self._info(fit2, raw, th)

    @staticmethod
    def _info(fit: RimFit, raw, theta=None) -> dict[str, Any]:
        """Visible share and largest gap per view; with ``theta`` (the profiles'
        angles), the edge polarity per arc for the next pair (:func:`_info_k`)."""
        (e0, _o0, n0, s0), (e1, _o1, n1, s1) = raw
        use = theta is not None
        vis, gaps, per, pol = _info_k(
            fit.theta[0], fit.theta[1], e0, e1, n0, n1, s0, s1,
            theta if use else np.zeros(0), use,
        )  # fmt: skip
        per = [float(p) for p in per if p >= 0]
        return {
            "visible": [float(vis[0]), float(vis[1])],
            "gap_deg": [float(gaps[0]), float(gaps[1])],
            "edges": int(sum(len(r) for r in fit.residuals_px)),
            "polarity": (pol[0], pol[1]) if use else None,
            "n_profiles": _n_profiles(float(np.mean(per))) if per else None,
        }

    def _track(self, left, right, stereo, rd):
        c, n, r = self._last
        if self._prev is not None:
            c = c + (c - self._prev)  # constant velocity
        # profiles: as many as the last pair's rim image needed (its perimeter changes
        # by a few % per pair); the band: wide enough for the last prediction error
        th, curves = self._predicted_curves(rd, c, n, r, m=self._n_prof)
        band = float(np.clip(3.0 + 2.0 * self._shift, TRACK_BAND_MIN_PX, TRACK_BAND_PX))
        sv, raw = self._edges_views(left, right, rd, curves, band, th)
        if min(sv.sizes) < 12:
            return None
        fit = self._fit(sv, (c, n, r))
        if fit is None or fit.rms_px > 4 * MAX_RESIDUAL_PX:
            return None
        # profiles placed within REFINE_SHIFT_PX of the fitted rim find the same edges
        # as profiles placed on it: refine only when the prediction was off
        # (measured along the profiles that found the rim: a shift along the rim, or
        # where the rim is out of the image, moves no edge)
        (ql, ml), (qr, mr) = curves
        shift, cl, cr = _shift_k(
            fit.centre, fit.normal, fit.radius, th, rd.cams, ql, ml, qr, mr, raw[0][1], raw[1][1]
        )
        self._shift = shift
        if shift < REFINE_SHIFT_PX:
            out = fit, self._info(fit, raw, th)
            out[1]["centre_raw"] = cl, cr  # the centre's raw pixels (observation)
        else:
            out = self._refine(left, right, rd, fit)
        if out is None:
            return None
        if min(out[1]["visible"]) < MIN_VISIBLE:
            return None  # lost (or mostly hidden): let the full search decide
        return out

    def _full_search(self, left, right, stereo, rd):
        tables = rd.tables
        cands = []
        for img in (left, right):
            g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
            ed = cv2.ximgproc.createEdgeDrawing()
            ed.detectEdges(g)
            e = ed.detectEllipses()
            e = np.zeros((0, 6)) if e is None else e.reshape(-1, 6)
            keep = []
            for row in e:
                a, b = (row[2], row[2]) if row[2] > 0 else (row[3], row[4])
                if min(a, b) >= 5.0 and max(a, b) <= MAX_AXIS_RATIO * min(a, b) + 1:
                    keep.append(row)
            cands.append(keep)
        if not cands[0] or not cands[1]:
            return None
        # rectified extent of each candidate: (ymin, ymax, xmean, size)
        ext = []
        for side, cs in enumerate(cands):
            rows = []
            for row in cs:
                q = _ellipse_curve(row, 24)
                ok = tables[side].inside(q)
                if ok.sum() < 12:
                    rows.append(None)
                    continue
                u, _ = tables[side](q[ok])
                rows.append((u[:, 1].min(), u[:, 1].max(), u[:, 0].mean(), np.ptp(u[:, 0])))
            ext.append(rows)
        dmin, dmax = getattr(stereo, "disparity_px_range", (1.0, 1e9))
        pairs = []
        for i, a in enumerate(ext[0]):
            for j, b in enumerate(ext[1]):
                if a is None or b is None:
                    continue
                hgt = max(a[1] - a[0], b[1] - b[0])
                dy = abs(a[0] - b[0]) + abs(a[1] - b[1])
                disp = a[2] - b[2]
                if dy > max(4.0, 0.12 * hgt) or not (0.7 * dmin <= disp <= 1.3 * dmax):
                    continue
                if abs(a[3] - b[3]) > 0.25 * max(a[3], b[3]) + 3:
                    continue
                pairs.append((-(a[1] - a[0] + a[3] + b[1] - b[0] + b[3]), dy, i, j))
        pairs.sort()
        # every plausible pair is fitted (up to MAX_PAIRS_TRIED, largest first)
        outs = []
        for _size, _dy, i, j in pairs[:MAX_PAIRS_TRIED]:
            out = self._try_pair(left, right, stereo, rd, cands[0][i], cands[1][j])
            if out is not None:
                outs.append(out)
        return _pick_rim(outs)

    def _try_pair(self, left, right, stereo, rd, el, er):
        curves = []
        for e in (el, er):
            a, b = (e[2], e[2]) if e[2] > 0 else (e[3], e[4])
            q = _ellipse_curve(e, _n_profiles(np.pi * (a + b)))
            curves.append((q, _curve_normals(q)))
        sv, _raw = self._edges_views(left, right, rd, curves, ED_BAND_PX)
        if min(sv.sizes) < 12:
            return None
        n_left = sv.sizes[0]
        init = conic_pose(sv.u[:n_left], sv.u[n_left:], stereo.rect.P1, stereo.rect.P2)
        if init is None:
            return None
        fit = self._fit(sv, init)
        # a loose first test: the band around EdgeDrawing's ellipse may hold two edges
        # (the rim's inner and outer one); the refinements settle on one
        if fit is None or fit.rms_px > 3.0:
            return None
        out = None
        for _ in range(3):
            out = self._refine(left, right, rd, fit, polarity=False)
            if out is None or out[0].rms_px <= MAX_RESIDUAL_PX:
                break
            fit = out[0]
        if out is None or out[0].rms_px > 1.0:
            return None
        # the inner edge of the rim (or the liquid's) was found? (a rough fit too: the
        # rim's inner edge is not one circle in the image, its front is hidden)
        for _ in range(2):
            outer = self._outer(left, right, stereo, rd, out[0])
            if outer is None:
                break
            out = outer
        return out if out[0].rms_px <= MAX_RESIDUAL_PX else None

    def _outer(self, left, right, stereo, rd, fit: RimFit):
        """A concentric circle just outside ``fit`` (within OUTER_SEARCH of its
        radius, in the same plane), seen in both views with a good fit, or None:
        the rim is the outermost edge of the cup's top, and EdgeDrawing may have
        closed an ellipse on the inner edge only (the rim's outer edge in front borders
        the cup's own wall, a weak step)."""
        c, n, r = fit.centre, fit.normal, fit.radius
        z = max(float(c[2]), 1.0)
        half_px = 0.5 * OUTER_SEARCH * r * stereo.f_px / z - 1.0  # from r + 2 px outward
        if half_px < 2.0:
            return None
        r_mid = r * (1.0 + 0.5 * OUTER_SEARCH) + z / stereo.f_px
        th, curves = self._predicted_curves(rd, c, n, r_mid)
        sv, _raw = self._edges_views(left, right, rd, curves, half_px)
        m = len(th)
        if min(sv.sizes) < 0.25 * m:
            return None
        f2 = self._fit(sv, (c, n, r_mid))
        if f2 is None or f2.rms_px > 2 * MAX_RESIDUAL_PX or not (r * 1.02 < f2.radius < r * 1.3):
            return None
        if abs(float(f2.normal @ n)) < np.cos(np.radians(10.0)):
            return None
        if np.linalg.norm(f2.centre - c) > 0.15 * r:
            return None
        out = None
        for _ in range(2):
            out = self._refine(left, right, rd, f2, polarity=False)
            if out is None:
                return None
            f2 = out[0]
        if out[0].rms_px > MAX_RESIDUAL_PX or min(out[1]["visible"]) < 0.4:
            return None
        return out

    def _observation(self, fit: RimFit, info, stereo, search: str) -> Observation:
        rd = _rig_data(stereo)
        cL, nL, cov7, rl, rr, sigma_px, sig_c = _observation_k(
            fit.centre, fit.normal, fit.cov6, rd.cams[0], rd.Ps, stereo.f_px,
            stereo.baseline_mm, EDGE_BIAS_PX,
        )  # fmt: skip
        circle = Circle3D(centre=cL, normal=nL, radius=float(fit.radius), cov=cov7)
        ql, qr = info.get("centre_raw") or self._project_raw(stereo, fit.centre[None])
        obs = Observation(
            name=self._name,
            kind=NAME,
            left_px=ql[0],
            right_px=qr[0],
            rect_left=rl,
            rect_right=rr,
            circle=circle,
            sigma_px=float(sigma_px),
        )
        vl, vr = info["visible"]
        obs.extra.update(
            visible_left=round(float(vl), 3),
            visible_right=round(float(vr), 3),
            gap_deg_left=round(float(info["gap_deg"][0]), 1),
            gap_deg_right=round(float(info["gap_deg"][1]), 1),
            residual_px=round(float(fit.rms_px), 4),
            sigma_edge_px=round(float(fit.sigma_edge_px), 4),
            radius_mm=round(float(fit.radius), 3),
            edges=info["edges"],
            search=search,
        )
        vmin = min(vl, vr)
        gmax = max(info["gap_deg"])
        if vmin < MIN_VISIBLE:
            obs.flag(INVALID, f"rim: only {vmin:.0%} of the rim visible in a view")
        elif fit.rms_px > MAX_RESIDUAL_PX:
            obs.flag(INVALID, f"rim: fit residual {fit.rms_px:.2f} px")
        elif (vmin < GOOD_VISIBLE or gmax > MAX_GAP_DEG) and sig_c > PARTIAL_OK_SIGMA_MM:
            obs.flag(
                DEGRADED,
                f"rim: {vmin:.0%} of the rim visible (gap {gmax:.0f}°), centre σ {sig_c:.2f} mm",
            )
        return obs


def warm_cup_rim_kernels() -> None:
    """Compile the target's kernels (:func:`stereodist.jit.warm`) on a small synthetic
    pair, a bright square's outline tracked (called when a target is built, before a
    source starts; later processes load numba's cache)."""
    global _warm_done
    warm_kernels()
    if _warm_done:
        return
    from types import SimpleNamespace

    K = np.array([[300.0, 0, 40], [0, 300, 30], [0, 0, 1]])
    d = np.zeros(14)
    d[0] = -0.3
    lens = np.array(lens_vector(SimpleNamespace(K=K, dist=d)))
    cams = (np.eye(3), np.eye(3), np.array([-60.0, 0, 0]), lens, lens)
    P = np.array([[300.0, 0, 40, 0], [0, 300, 30, 0], [0, 0, 1, 0]])
    P2 = P.copy()
    P2[0, 3] = -300.0 * 60
    flat = np.zeros((86 * 66, 2))
    tabs = (flat, flat, np.array([-3.0, -3, 66, 86]), np.array([-3.0, -3, 66, 86]))
    rd = SimpleNamespace(cams=cams, Ps=np.stack([P, P2]), tabs=tabs)
    img = np.zeros((60, 80), np.uint8)
    img[20:40, 30:50] = 200
    t = object.__new__(CupRimTarget)
    t._polarity = (np.ones(POLARITY_BINS, np.int8),) * 2
    c, n = np.array([0.0, 0, 600]), np.array([0.0, 0, -1])
    th, curves = CupRimTarget._predicted_curves(rd, c, n, 20.0)
    sv, raw = t._edges_views(img, img, rd, curves, 4.0, th)
    warm(_fit_outliers_k, sv.u, sv.g, sv.view, sv.Ps, c, n, 20.0, True, 20.0, 0.5)
    fit = SimpleNamespace(theta=(th, th), residuals_px=(th, th))
    CupRimTarget._info(fit, raw, th)
    ok = raw[0][1]
    warm(
        _shift_k,
        c,
        n,
        20.0,
        th,
        cams,
        curves[0][0],
        curves[0][1],
        curves[1][0],
        curves[1][1],
        ok,
        ok,
    )
    warm(_lookup_k, flat, 86, -3.0, -3.0, np.zeros((1, 2)))
    warm(_raw_k, np.zeros((1, 3)), cams)
    warm(_observation_k, c, n, np.eye(6), np.eye(3), rd.Ps, 300.0, 60.0, EDGE_BIAS_PX)
    _curve_normals(curves[0][0])
    _warm_done = True


_warm_done = False
