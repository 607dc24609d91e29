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
from stereodist.geometry.primitives import Circle3D
from stereodist.geometry.rim import (
    RimFit,
    StackedViews,
    circle_cov7,
    circle_points,
    conic_pose,
    fit_circle_two_views,
    project_rect,
)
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
        # the four cells around a point in one take from the flat table
        self._flat = self.tab.reshape(-1, 2)
        self._corners = np.array([0, 1, len(xs), len(xs) + 1], np.intp)

    def inside(self, p: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N,) whether raw pixels (N, 2) are inside the table."""
        hh, ww = self.shape
        fx = p[:, 0] - self.x0
        fy = p[:, 1] - self.y0
        return (fx >= 0) & (fx < ww - 1) & (fy >= 0) & (fy < hh - 1)

    def __call__(self, p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(N, 2) raw pixels (inside) -> ((N, 2) rectified pixels, (N, 2, 2) Jacobians)."""
        return _bilinear(self._flat, self.shape[1], self._corners, self.x0, self.y0, p)


def _bilinear(flat, width, corners, x0, y0, p, offset=None):
    """((N, 2) bilinear values, (N, 2, 2) their Jacobians) of the flat (H W, 2) table
    at raw pixels ``p`` (N, 2) (inside it); ``offset`` (N,): added to the cell indices
    (two tables stacked in one)."""
    fx = p[:, 0] - x0
    fy = p[:, 1] - y0
    i = fx.astype(np.intp)
    j = fy.astype(np.intp)
    ax = (fx - i)[:, None]
    ay = (fy - j)[:, None]
    cell = j * width + i
    if offset is not None:
        cell += offset
    q = flat[cell[:, None] + corners]  # (N, 4, 2): the four cells around each point
    t00, t01, t10, t11 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    d0 = t01 - t00
    d1 = t11 - t10
    top = t00 + d0 * ax
    bot = t10 + d1 * ax
    out = top + (bot - top) * ay
    J = np.empty((len(p), 2, 2))
    J[:, :, 0] = d0 + (d1 - d0) * ay
    J[:, :, 1] = bot - top
    return out, J


def _lookup_both(tables, p, n_left: int):
    """:class:`RectifyTable` lookups of raw pixels ``p`` (N, 2), the first ``n_left``
    left, the rest right, in one pass (both tables stacked, when of one size)."""
    tl, tr = tables
    if tl.shape != tr.shape or (tl.x0, tl.y0) != (tr.x0, tr.y0):
        ul, Jl = tl(p[:n_left])
        ur, Jr = tr(p[n_left:])
        return np.concatenate([ul, ur]), np.concatenate([Jl, Jr])
    flat = getattr(tl, "_both", None)
    if flat is None:
        flat = tl._both = np.concatenate([tl._flat, tr._flat])
    off = np.zeros(len(p), np.intp)
    off[n_left:] = len(tl._flat)
    return _bilinear(flat, tl.shape[1], tl._corners, tl.x0, tl.y0, p, off)


_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _tables(stereo: Any) -> tuple[RectifyTable, RectifyTable]:
    try:
        return _TABLES[stereo]
    except (KeyError, TypeError):
        pass
    t = (RectifyTable(stereo, "left"), RectifyTable(stereo, "right"))
    try:
        _TABLES[stereo] = t
    except TypeError:
        pass
    return t


_ZERO3 = np.zeros(3)


def _project_cam(X: NDArray[np.float64], cam: Any) -> NDArray[np.float64]:
    """(N, 3) points of a camera's frame -> (N, 2) distorted pixels, NaN at or behind
    it (``geometry.projection.project`` without its argument checks: the hot path)."""
    if len(X) == 0:
        return np.zeros((0, 2))
    q = cv2.projectPoints(X.reshape(-1, 1, 3), _ZERO3, _ZERO3, cam.K, cam.dist)[0]
    q = q.reshape(-1, 2)
    q[X[:, 2] <= 0] = np.nan
    return q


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
        50 % crossing of those levels (linear interpolation between samples).
    """
    n = len(points)
    if n == 0:
        return np.full((0, 2), np.nan), np.zeros(0, bool), np.zeros(0, np.int8)
    geo = _profile_geometry(half_px)
    prof, inside = _sample_profiles(image, points, normals, geo[3])
    return _edges_of_profiles(prof, inside, points, normals, geo, min_contrast, polarity)


def _profile_geometry(half_px: float):
    """(ns, k_lvl, k_flat, te, t): samples of the core profile, the level and flatness
    offsets (samples), the extended and the core sample positions (px) of profiles
    spanning ``±half_px``."""
    step = PROFILE_STEP_PX
    k_lvl = round(LEVEL_OFFSET_PX / step)
    ns = round(2 * half_px / step) + 1
    t = (np.arange(ns) - (ns - 1) / 2) * step
    k_flat = round(FLAT_CHECK_PX / step)
    # profile samples, extended by the level offset on both sides (and outside by the
    # flatness check)
    te = (np.arange(ns + 2 * k_lvl + k_flat) - (ns - 1) / 2 - k_lvl) * step
    return ns, k_lvl, k_flat, te, t


def _sample_profiles(image, points, normals, te):
    """((N, L) float64 intensity samples at ``points + normals * te`` (bilinear, grey;
    a BGR image is converted in the ROI only), (N,) whether every sample is inside
    the image). Samples outside repeat the border; all NaN when the ROI is empty."""
    h, w = image.shape[:2]
    mx = points[:, 0:1] + normals[:, 0:1] * te[None]
    my = points[:, 1:2] + normals[:, 1:2] * te[None]
    x0 = max(int(np.floor(mx.min())) - 1, 0)
    y0 = max(int(np.floor(my.min())) - 1, 0)
    x1 = min(int(np.ceil(mx.max())) + 2, w)
    y1 = min(int(np.ceil(my.max())) + 2, h)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return np.full(mx.shape, np.nan), np.zeros(len(points), bool)
    roi = image[y0:y1, x0:x1]
    if roi.ndim == 3:
        roi = cv2.cvtColor(roi, cv2.COLOR_BGR2GRAY)
    roi = roi.astype(np.float32)
    inside = ((mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)).all(axis=1)
    mx -= x0
    my -= y0
    prof = cv2.remap(
        roi,
        mx.astype(np.float32),
        my.astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    return prof, inside


def _edges_of_profiles(prof, inside, points, normals, geo, min_contrast, polarity):
    """:func:`edge_profiles` on sampled profiles (N, L) (see :func:`_sample_profiles`)."""
    ns, k_lvl, k_flat, te, t = geo
    n = len(points)
    step = PROFILE_STEP_PX
    core = prof[:, k_lvl : k_lvl + ns]
    g = core[:, 1:] - core[:, :-1]  # (N, ns - 1) at t + step / 2
    ag = np.abs(g)
    peak = np.zeros_like(ag, dtype=bool)
    peak[:, 1:-1] = (ag[:, 1:-1] >= ag[:, :-2]) & (ag[:, 1:-1] > ag[:, 2:])
    # contrast of the levels either side of each candidate (sample j, j + 1 straddle it)
    lo = prof[:, : ns - 1]  # sample j - k_lvl of the core = extended j
    hi = prof[:, 1 + 2 * k_lvl : ns + 2 * k_lvl]
    contrast = hi - lo
    peak &= np.abs(contrast) >= min_contrast
    # the step itself, not a ripple beside it whose level window reaches the step:
    # a blurred step of contrast C has a steepest sample difference of about
    # C · step / (√(2π) σ), ≥ 0.1 C for a blur σ up to 2 px
    peak &= ag >= 0.1 * np.abs(contrast)
    peak &= contrast * g > 0  # the same sign (contrast is not 0 here)
    # outside (away from the cup) the level must be flat a little further out: a step
    # against the face's texture, a lip or a hand's edge is biased, not the rim's
    far = prof[:, 1 + 2 * k_lvl + k_flat : ns + 2 * k_lvl + k_flat]
    peak &= np.abs(far - hi) <= FLAT_TOL * np.abs(contrast)
    if polarity is not None:
        pol = np.asarray(polarity)[:, None]
        peak &= (pol == 0) | (np.sign(g) == pol)
    dist = np.where(peak, np.abs(t[:-1] + step / 2), np.inf)
    j = np.argmin(dist, axis=1)
    L = prof.shape[1]
    base = np.arange(n) * L  # flat indices of the rows of prof
    jf = np.arange(n) * (ns - 1) + j  # ... of (N, ns - 1) arrays at j
    ok = np.isfinite(dist.ravel()[jf]) & inside
    pf = prof.ravel()
    # the edge by its area: between the levels lo (at t_a) and hi (at t_b) a step at
    # t_e has ∫ (p - lo) / (hi - lo) dt = t_b - t_e. Pixel integration and a symmetric
    # blur preserve that area, so unlike a 50 % crossing of interpolated samples this
    # has no bias that depends on the edge's sub-pixel phase (measured: 0.12 px max,
    # 0.02 px mean for the crossing on a blurred step; < 0.01 px for the area)
    # the area in the window at the steepest interval, then twice more in a window
    # centred exactly on the estimate (the profile interpolated linearly, ends
    # included): a window off-centre by a fraction of a sample would cut the blurred
    # step's tails unevenly
    win = (base + j)[:, None] + np.arange(2 * k_lvl + 2)[None, :]  # t_a..t_b
    pw = pf[win]
    c_ = contrast.ravel()[jf]
    den = np.where(c_ != 0, c_, 1.0)
    frac = (pw - pw[:, :1]) / den[:, None]  # pw[:, 0] is lo at j
    area = step * (frac[:, 1:-1].sum(axis=1) + 0.5 * (frac[:, 0] + frac[:, -1]))
    tc = te[j + 2 * k_lvl + 1] - area
    half_w = (k_lvl + 0.5) * step
    sub = (np.arange(_N_SUB) + 0.5) / _N_SUB * 2 - 1  # midpoints in (-1, 1)
    last = len(te) - 1
    for _ in range(RECENTRE_PASSES):
        tc = np.clip(tc, te[0] + half_w, te[last] - half_w)
        xs = tc[:, None] + half_w * np.concatenate([[-1.0], sub, [1.0]])[None, :]
        fi = (xs - te[0]) / step
        i0 = np.clip(np.floor(fi).astype(np.intp), 0, last - 1)
        fr = fi - i0
        i0 += base[:, None]
        p0 = pf[i0]
        pv = p0 + (pf[i0 + 1] - p0) * fr
        lo_, hi_ = pv[:, 0], pv[:, -1]
        d_ = np.where(hi_ - lo_ != 0, hi_ - lo_, 1.0)
        area = (2 * half_w / _N_SUB) * ((pv[:, 1:-1] - lo_[:, None]) / d_[:, None]).sum(axis=1)
        tc = tc + half_w - area
    ok &= np.abs(tc - (t[j] + 0.5 * step)) < 1.0  # a clean step: the area agrees
    edges = points + normals * tc[:, None]
    edges[~ok] = np.nan
    sign = np.where(ok, np.sign(g.ravel()[jf]), 0).astype(np.int8)
    return edges, ok, sign


def _curve_normals(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 2) outward unit normals of a closed curve sampled in order (N, 2)."""
    if len(q) < 3:
        tng = np.roll(q, -1, axis=0) - np.roll(q, 1, axis=0)
    else:
        tng = np.empty_like(q)
        np.subtract(q[2:], q[:-2], out=tng[1:-1])
        tng[0] = q[1] - q[-1]
        tng[-1] = q[0] - q[-2]
    nrm = np.empty_like(q)
    nrm[:, 0] = tng[:, 1]
    nrm[:, 1] = -tng[:, 0]
    ln = np.sqrt(nrm[:, 0] * nrm[:, 0] + nrm[:, 1] * nrm[:, 1])
    ln[ln <= 0] = 1.0
    nrm /= ln[:, None]
    out = q - q.mean(axis=0)
    flip = nrm[:, 0] * out[:, 0] + nrm[:, 1] * out[:, 1] < 0
    nrm[flip] *= -1
    return nrm


def _trim_runs(ok: NDArray[np.bool_], k: int) -> NDArray[np.bool_]:
    """(N,) ``ok`` of a closed sequence, False within ``k`` of a False one."""
    n = len(ok)
    if n == 0 or ok.all():
        return ok
    bad = np.flatnonzero(~ok)
    out = ok.copy()
    out[(bad[:, None] + np.arange(-k, k + 1)[None, :]).ravel() % n] = False
    return out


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
        tables = _tables(stereo)
        result = None
        search = "track"
        if self._last is not None:
            result = self._track(left, right, stereo, tables)
        if result is None:
            search = "full"
            self._prev = None
            result = self._full_search(left, right, stereo, tables)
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
        rig = stereo.rig
        XL = Xp @ stereo.rect.R1  # R1.T @ x'
        XR = XL @ rig.R.T + rig.T
        return _project_cam(XL, rig.left), _project_cam(XR, rig.right)

    def _predicted_curves(self, stereo: Any, c, n, r, *, every: int = 1, m: int | None = None):
        if m is None:  # the number of profiles from the projected size
            Xs = circle_points(c, n, r, np.linspace(0, 2 * np.pi, 16, endpoint=False))
            pl, _ = self._project_raw(stereo, Xs)
            per = float(np.nansum(np.linalg.norm(np.diff(pl, axis=0, append=pl[:1]), axis=1)))
            m = _n_profiles(per if np.isfinite(per) else 300.0) // every
        th = np.arange(m) * (2 * np.pi / m)  # (np.linspace without its overhead)
        X = circle_points(c, n, r, th)
        ql, qr = self._project_raw(stereo, X)
        return th, ql, qr

    def _edges_views(self, left, right, stereo, tables, curves, band, theta=None):
        """Edge points of both views along ``curves`` [(q (N, 2) raw, m (N, 2))];
        ``theta`` (N,): the profiles' angles on the last circle, to ask for the
        polarity its edges had there. Returns (views for the fit, per view (edges
        (N, 2), used (N,), N, polarity of the found edges (N,)))."""
        P = (stereo.rect.P1, stereo.rect.P2)
        geo = _profile_geometry(band)
        # both views' profiles are sampled apart (one ROI each) and searched together
        sel_v, profs, ins, pols, pts, nrms = [], [], [], [], [], []
        pol_bins = None
        if theta is not None and self._polarity is not None:
            pol_bins = np.floor(np.mod(theta, 2 * np.pi) / (2 * np.pi) * POLARITY_BINS)
            pol_bins = pol_bins.astype(np.intp) % POLARITY_BINS
        for side, (img, (q, m)) in enumerate(zip((left, right), curves, strict=True)):
            # profiles on the image only (points far outside would widen the ROI)
            w, h = img.shape[1], img.shape[0]
            ok0 = (q[:, 0] > -band) & (q[:, 0] < w + band) & (q[:, 1] > -band)
            ok0 &= (q[:, 1] < h + band) & (np.abs(m[:, 0]) <= 1.0) & (np.abs(m[:, 1]) <= 1.0)
            if ok0.all():  # (NaN fails every comparison)
                sel, qs, ms = np.arange(len(q)), q, m
            else:
                sel = np.flatnonzero(ok0)
                qs, ms = q[sel], m[sel]
            sel_v.append(sel)
            if sel.size:
                pr, inside = _sample_profiles(img, qs, ms, geo[3])
                profs.append(pr)
                ins.append(inside)
                pts.append(qs)
                nrms.append(ms)
                if pol_bins is None:
                    pols.append(np.zeros(len(sel), np.int8))
                else:
                    pols.append(self._polarity[side][pol_bins[sel]])
        if profs:
            pts = np.concatenate(pts)
            nrm = np.concatenate(nrms)
            e_all, ok_all, s_all = _edges_of_profiles(
                np.concatenate(profs),
                np.concatenate(ins),
                pts,
                nrm,
                geo,
                MIN_CONTRAST_DN,
                np.concatenate(pols),
            )
        # both views' edges: inside the tables, runs trimmed, rectified, in one pass
        nq = [len(c[0]) for c in curves]
        e = np.full((nq[0] + nq[1], 2), np.nan)
        ok = np.zeros(len(e), bool)
        sign = np.zeros(len(e), np.int8)
        if profs:
            sel_all = np.concatenate([sel_v[0], sel_v[1] + nq[0]])
            e[sel_all], ok[sel_all], sign[sel_all] = e_all, ok_all, s_all
        if tables[0].shape == tables[1].shape:  # (and their margin)
            ok[ok] = tables[0].inside(e[ok])
        else:
            for tab, sl in zip(tables, (slice(0, nq[0]), slice(nq[0], None)), strict=True):
                o = ok[sl]
                o[o] = tab.inside(e[sl][o])
        # the ends of a visible run sit next to an occluder's edge or the image
        # border, whose blur biases them: keep points with found neighbours
        okl = _trim_runs(ok[: nq[0]], RUN_TRIM)
        okr = _trim_runs(ok[nq[0] :], RUN_TRIM)
        ok = np.concatenate([okl, okr])
        n_left = int(okl.sum())
        u, J = _lookup_both(tables, e[ok], n_left)
        # g = Dᵀ m with D = J⁻¹ = d raw / d rect (2x2 inverse written out)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        m_ok = np.concatenate([curves[0][1], curves[1][1]])[ok]
        g = np.empty_like(m_ok)
        g[:, 0] = (J[:, 1, 1] * m_ok[:, 0] - J[:, 1, 0] * m_ok[:, 1]) / det
        g[:, 1] = (-J[:, 0, 1] * m_ok[:, 0] + J[:, 0, 0] * m_ok[:, 1]) / det
        views = [(u[:n_left], g[:n_left], P[0]), (u[n_left:], g[n_left:], P[1])]
        raw = [
            (e[: nq[0]], okl, nq[0], sign[: nq[0]]),
            (e[nq[0] :], okr, nq[1], sign[nq[0] :]),
        ]
        return views, raw

    def _fit(self, views, init, *, quick: bool = False):
        """Fit, drop outliers, fit again; ``quick``: one fit of a few steps (a first
        pass whose only use is to place the final profiles). Returns (fit or None,
        the edge points it used, :class:`StackedViews`)."""
        prior = None if self.radius_mm is None else (self.radius_mm, self.radius_sigma_mm)
        sv = StackedViews(views)
        fit = fit_circle_two_views(
            sv,
            init,
            radius_prior=prior,
            correlation=EDGE_CORRELATION,
            arc_bins=ARC_BINS,
            iterations=4 if quick else 10,
            step_tol=1e-3 if quick else 1e-4,
        )
        if fit is None or quick:
            return fit, sv
        # drop outliers (an occluder's edge, a specular blob) and fit again (both
        # views at once: arcs are binned per view)
        res = np.concatenate(fit.residuals_px)
        th = np.concatenate(fit.theta)
        mad = 1.4826 * float(np.median(np.abs(res)))
        thr = max(3.5 * mad, 0.3)
        k = np.abs(res) < thr
        # and whole arcs whose edges are all shifted (the rim against a textured
        # face or a lip: errors that do not average out)
        nb = ARC_BINS * sv.nv
        b = (np.floor(np.mod(th, 2 * np.pi) / (2 * np.pi) * ARC_BINS)).astype(np.intp)
        b %= ARC_BINS
        b += sv.view * ARC_BINS
        cnt = np.bincount(b, weights=k.astype(np.float64), minlength=nb)
        mean = np.bincount(b, weights=np.where(k, res, 0.0), minlength=nb) / np.maximum(cnt, 1)
        bad_arc = (cnt >= 3) & (
            np.abs(mean) > np.maximum(ARC_BIAS_PX, 3.5 * mad / np.sqrt(np.maximum(cnt, 1)))
        )
        k &= ~bad_arc[b]
        # refit when an arc went or more than a few points of a view (a lone outlier
        # among ~200 moves the fit by < 0.1 σ: not worth a second fit per pair)
        dropped = np.bincount(sv.view[~k], minlength=sv.nv)
        sizes = np.asarray(sv.sizes)
        changed = bool(bad_arc.any()) or bool((dropped > np.maximum(2, 0.02 * sizes)).any())
        if changed:
            kept = sv.subset(k)
            fit2 = fit_circle_two_views(
                kept,
                (fit.centre, fit.normal, fit.radius),
                radius_prior=prior,
                correlation=EDGE_CORRELATION,
                arc_bins=ARC_BINS,
            )
            if fit2 is not None:
                return fit2, kept
        return fit, sv

    def _refine(self, left, right, stereo, tables, fit: RimFit, *, polarity: bool = True):
        """Profiles around a fitted circle (±REFINE_BAND_PX), then the final fit."""
        th, ql, qr = self._predicted_curves(stereo, fit.centre, fit.normal, fit.radius)
        curves = [(ql, _curve_normals(ql)), (qr, _curve_normals(qr))]
        views, raw = self._edges_views(
            left, right, stereo, tables, curves, REFINE_BAND_PX, th if polarity else None
        )
        if min(len(v[0]) for v in views) < 6:
            return None
        fit2, used = self._fit(views, (fit.centre, fit.normal, fit.radius))
        if fit2 is None:
            return None
        return fit2, self._info(fit2, used, raw, th)

    def _info(self, fit: RimFit, used, raw, theta=None) -> dict[str, Any]:
        """Visible share and largest gap per view; with ``theta`` (the profiles'
        angles), the edge polarity per arc for the next pair (see
        :meth:`_polarity_of`)."""
        vis, gaps, per = [], [], []
        for th, (e, _ok, n_prof, _s) in zip(fit.theta, raw, strict=True):
            found = ~np.isnan(e[:, 0])  # (an edge is NaN in both coordinates or none)
            nf = int(found.sum())
            if nf > 0.5 * n_prof:  # the rim image's perimeter (px)
                q = e[found]
                dq = np.empty_like(q)
                np.subtract(q[1:], q[:-1], out=dq[:-1])
                dq[-1] = q[0] - q[-1]
                dq *= dq
                per.append(float(np.sqrt(dq[:, 0] + dq[:, 1]).sum()) * n_prof / nf)
            vis.append(min(1.0, len(th) / max(n_prof, 1)))
            if len(th) < 2:
                gaps.append(360.0)
                continue
            s = np.sort(np.mod(th, 2 * np.pi))
            d = max(float((s[1:] - s[:-1]).max()), float(s[0] + 2 * np.pi - s[-1]))
            gaps.append(float(np.degrees(d)))
        pol = None if theta is None else self._polarity_both(theta, raw[0][3], raw[1][3])
        return {
            "visible": vis,
            "gap_deg": gaps,
            "edges": int(sum(len(r) for r in fit.residuals_px)),
            "polarity": pol,
            "n_profiles": _n_profiles(float(np.mean(per))) if per else None,
        }

    @staticmethod
    def _polarity_of(theta: NDArray[np.float64], sign: NDArray[np.int8]) -> NDArray[np.int8]:
        """(POLARITY_BINS,) the rim edge's polarity per arc (+1 / -1, 0 unknown or
        mixed) from the profiles' angles (N,) and their edges' polarity (N,): the next
        pair's profiles accept only edges of that polarity, so the inner edge of the
        rim (the opposite step) is not taken for it."""
        b = (np.floor(np.mod(theta, 2 * np.pi) / (2 * np.pi) * POLARITY_BINS)).astype(np.intp)
        b %= POLARITY_BINS
        tot = np.bincount(b, weights=sign.astype(np.float64), minlength=POLARITY_BINS)
        cnt = np.bincount(b, weights=(sign != 0).astype(np.float64), minlength=POLARITY_BINS)
        out = np.zeros(POLARITY_BINS, np.int8)
        clear = np.abs(tot) >= 0.6 * np.maximum(cnt, 1)
        out[clear & (cnt > 0)] = np.sign(tot[clear & (cnt > 0)]).astype(np.int8)
        return out

    @staticmethod
    def _polarity_both(theta, sign_l, sign_r) -> tuple[NDArray[np.int8], NDArray[np.int8]]:
        """:meth:`_polarity_of` of both views (profiles at the same angles ``theta``)
        in one pass."""
        if len(sign_l) != len(theta) or len(sign_r) != len(theta):
            return (
                CupRimTarget._polarity_of(theta, sign_l),
                CupRimTarget._polarity_of(theta, sign_r),
            )
        b = (np.floor(np.mod(theta, 2 * np.pi) / (2 * np.pi) * POLARITY_BINS)).astype(np.intp)
        b %= POLARITY_BINS
        bb = np.concatenate([b, b + POLARITY_BINS])
        sg = np.concatenate([sign_l, sign_r]).astype(np.float64)
        tot = np.bincount(bb, weights=sg, minlength=2 * POLARITY_BINS)
        cnt = np.bincount(bb, weights=np.abs(sg), minlength=2 * POLARITY_BINS)
        out = np.zeros(2 * POLARITY_BINS, np.int8)
        use = (np.abs(tot) >= 0.6 * np.maximum(cnt, 1)) & (cnt > 0)
        out[use] = np.sign(tot[use])
        return out[:POLARITY_BINS], out[POLARITY_BINS:]

    def _track(self, left, right, stereo, tables):
        c, n, r = self._last
        if self._prev is not None:
            c = c + (c - self._prev)  # constant velocity
        # profiles: as many as the last pair's rim image needed (its perimeter changes
        # by a few % per pair); the band: wide enough for the last prediction error
        th, ql, qr = self._predicted_curves(stereo, c, n, r, m=self._n_prof)
        curves = [(ql, _curve_normals(ql)), (qr, _curve_normals(qr))]
        band = float(np.clip(3.0 + 2.0 * self._shift, TRACK_BAND_MIN_PX, TRACK_BAND_PX))
        views, raw = self._edges_views(left, right, stereo, tables, curves, band, th)
        if min(len(v[0]) for v in views) < 12:
            return None
        fit, used = self._fit(views, (c, n, r))
        if fit is None or fit.rms_px > 4 * MAX_RESIDUAL_PX:
            return None
        # profiles placed within REFINE_SHIFT_PX of the fitted rim find the same edges
        # as profiles placed on it: refine only when the prediction was off
        # (measured along the profiles that found the rim: a shift along the rim, or
        # where the rim is out of the image, moves no edge)
        Xf = np.vstack([circle_points(fit.centre, fit.normal, fit.radius, th), fit.centre])
        fl, fr = self._project_raw(stereo, Xf)  # the last row: the centre (observation)
        centre_raw = fl[-1:], fr[-1:]
        fl, fr = fl[:-1], fr[:-1]
        shift = 0.0
        for f_, (q_, m_), (_e, ok_, _n, _s) in zip((fl, fr), curves, raw, strict=True):
            if ok_.any():
                d_ = np.abs(np.einsum("ij,ij->i", f_[ok_] - q_[ok_], m_[ok_]))
                shift = max(shift, float(np.fmax.reduce(d_)))  # (NaN: behind a camera)
        self._shift = shift
        if shift < REFINE_SHIFT_PX:
            out = fit, self._info(fit, used, raw, th)
            out[1]["centre_raw"] = centre_raw
        else:
            out = self._refine(left, right, stereo, tables, fit)
        if out is None:
            return None
        if min(out[1]["visible"]) < MIN_VISIBLE:
            return None  # lost (or mostly hidden): let the full search decide
        return out

    def _full_search(self, left, right, stereo, tables):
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
            out = self._try_pair(left, right, stereo, tables, cands[0][i], cands[1][j])
            if out is not None:
                outs.append(out)
        return _pick_rim(outs)

    def _try_pair(self, left, right, stereo, tables, el, er):
        curves = []
        for e in (el, er):
            a, b = (e[2], e[2]) if e[2] > 0 else (e[3], e[4])
            q = _ellipse_curve(e, _n_profiles(np.pi * (a + b)))
            curves.append((q, _curve_normals(q)))
        views, _raw = self._edges_views(left, right, stereo, tables, curves, ED_BAND_PX)
        if min(len(v[0]) for v in views) < 12:
            return None
        init = conic_pose(views[0][0], views[1][0], stereo.rect.P1, stereo.rect.P2)
        if init is None:
            return None
        fit, _used = self._fit(views, init)
        # a loose first test: the band around EdgeDrawing's ellipse may hold two edges
        # (the rim's inner and outer one); the refinements settle on one
        if fit is None or fit.rms_px > 3.0:
            return None
        out = None
        for _ in range(3):
            out = self._refine(left, right, stereo, tables, fit, polarity=False)
            if out is None or out[0].rms_px <= MAX_RESIDUAL_PX:
                break
            fit = out[0]
        if out is None or out[0].rms_px > 1.0:
            return None
        # the inner edge of the rim (or the liquid's) was found? (a rough fit too: the
        # rim's inner edge is not one circle in the image, its front is hidden)
        for _ in range(2):
            outer = self._outer(left, right, stereo, tables, out[0])
            if outer is None:
                break
            out = outer
        return out if out[0].rms_px <= MAX_RESIDUAL_PX else None

    def _outer(self, left, right, stereo, tables, fit: RimFit):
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
        th, ql, qr = self._predicted_curves(stereo, c, n, r_mid)
        curves = [(ql, _curve_normals(ql)), (qr, _curve_normals(qr))]
        views, _raw = self._edges_views(left, right, stereo, tables, curves, half_px)
        m = len(th)
        if min(len(v[0]) for v in views) < 0.25 * m:
            return None
        f2, _ = self._fit(views, (c, n, r_mid))
        if f2 is None or f2.rms_px > 2 * MAX_RESIDUAL_PX or not (r * 1.02 < f2.radius < r * 1.3):
            return None
        if abs(float(f2.normal @ n)) < np.cos(np.radians(10.0)):
            return None
        if np.linalg.norm(f2.centre - c) > 0.15 * r:
            return None
        out = None
        for _ in range(2):
            out = self._refine(left, right, stereo, tables, f2, polarity=False)
            if out is None:
                return None
            f2 = out[0]
        if out[0].rms_px > MAX_RESIDUAL_PX or min(out[1]["visible"]) < 0.4:
            return None
        return out

    @staticmethod
    def _model_floor(fit: RimFit, stereo: Any) -> NDArray[np.float64]:
        """(7, 7) covariance of the edge locator's systematic error (frame L): an edge
        bias of EDGE_BIAS_PX that does not average out over the rim (a thin rim whose
        inner edge is within the level window, a weak step against the cup's own
        wall) moves the centre by ``b Z / f`` sideways and ``b Z² / (f B)`` in depth
        and the radius by ``b Z / f``. Measured on the simulator's ray-cast cup
        (docs/cup-rim.md): without it the centre's σ was 1.5-2x too small at 200-250
        mm."""
        z = max(float(fit.centre[2]), 1.0)
        f, b = stereo.f_px, stereo.baseline_mm
        lat = EDGE_BIAS_PX * z / f
        dep = EDGE_BIAS_PX * z * z / (f * b)
        C = np.zeros((7, 7))
        R1T = stereo.rect.R1.T
        C[:3, :3] = R1T @ np.diag([lat * lat, lat * lat, dep * dep]) @ R1T.T
        C[6, 6] = lat * lat
        return C

    def _observation(self, fit: RimFit, info, stereo, search: str) -> Observation:
        R1 = stereo.rect.R1
        cL = R1.T @ fit.centre
        nL = R1.T @ fit.normal
        cov7 = circle_cov7(fit.cov6, fit.normal, R1.T)
        cov7 += self._model_floor(fit, stereo)
        circle = Circle3D(centre=cL, normal=nL, radius=float(fit.radius), cov=cov7)
        ql, qr = info.get("centre_raw") or self._project_raw(stereo, fit.centre[None])
        rl = project_rect(stereo.rect.P1, fit.centre[None])[0]
        rr = project_rect(stereo.rect.P2, fit.centre[None])[0]
        z = float(fit.centre[2])
        s_c = float(np.sqrt(max(np.trace(cov7[:2, :2]), 0.0) / 2))
        obs = Observation(
            name=self._name,
            kind=NAME,
            left_px=ql[0],
            right_px=qr[0],
            rect_left=rl,
            rect_right=rr,
            circle=circle,
            sigma_px=float(stereo.f_px * s_c / max(z, 1e-9)),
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
        sig_c = float(np.sqrt(max(np.trace(cov7[:3, :3]), 0.0)))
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
