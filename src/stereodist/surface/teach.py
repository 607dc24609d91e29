"""Teaching the face surface: a few seconds of the still face, no cup, as a surface in L.

:func:`teach_face` turns a sequence of raw stereo pairs of the wearer's still face
(helmet on, mouth closed, nothing in front of it) and the taught mouth point into a
:class:`~stereodist.surface.face.TaughtFace`:

1. **The region**: the rectified left box around the mouth's projection that holds
   the face within ``radius_mm`` of the mouth; disparities for depths within
   ``depth_margin_mm`` of the mouth's. Only that box of each pair is rectified
   (:class:`~stereodist.geometry.dense.RoiRectifier`).
2. **Motion refused**: per pair, the face's image shift (phase correlation of the
   left box against the first pair's) and its disparity change (phase correlation of
   the left and right patches around the mouth) give a 3D displacement (mm); pairs
   off by more than ``max(4 x 1.4826 x MAD, 0.5 mm)`` are dropped (more than 20 %
   refuses), then the spread (95th percentile distance to the median) and the drift
   (first vs last third) are bounded as ``teach mouth`` bounds them (1.5 / 1.0 mm).
3. **The surface**: the kept pairs' boxes are averaged (noise down by √n), matched
   densely (census SGM, 8 paths: :func:`~stereodist.geometry.dense.disparity`), and
   every ``step_px``-th pixel refined by a Lucas-Kanade fit of a plane of disparity
   with gain and offset (:func:`~stereodist.geometry.dense.refine_disparity`, started
   from SGM's disparity and slant; no pull to integer disparities). A refined
   disparity more than 1 px from SGM's, a window the fit explains less than
   ``min_fit_r2`` of, or one whose pixels SGM found less than ``min_window_share``
   (a window across the face's outline) is dropped. Each point's σ along its viewing
   ray is the fit's standard error and a floor of ``sigma_floor_px`` for the
   matching's systematic error (the floor: on the simulator's face through MJPG
   q95 the fit's disparity error is 0.11 px median, 90 % within 0.33 px; with the
   0.2 px floor 86 % of the points are within 2σ, 96 % of the lips'; not yet measured
   on real faces) times the ray's length per pixel of disparity.
4. **The face**: points whose grid neighbours are more than ``max_jump_mm`` (plus
   the spacing) away are dropped (a step in depth: the face's outline against the
   background), the connected piece that holds the mouth is kept, within
   ``radius_mm`` of the mouth, without the points seen at more than
   ``drop_view_angle_deg`` from their normal (edge-on). Points seen at more than
   ``max_view_angle_deg`` (grazing: the chin's lower part, seen from above, 0.5-0.6 mm
   off there on the simulator) are kept, so that the surface reaches the face's
   outline, but not *trusted* (``trusted`` False, their σ doubled): the clearance
   treats them as the surface's edge. Its outer boundary is the outline, the unknown pieces
   inside it the holes; each point's ``edge_mm`` is its distance to the edge of the
   trusted part (its outline, or a hole in it of at least ``min_hole_mm2``; 0 for a
   point not trusted). Normals from the grid neighbours; parts and
   the face frame from :mod:`stereodist.surface.face`.
5. **Coverage refused**: fewer than ``min_lip_coverage`` of the grid nodes of the lip
   box with a point, or fewer than ``min_interior_coverage`` of the outline's interior,
   or the taught mouth point farther than ``max_mouth_offset_mm`` from the surface.

Refusals raise :class:`FaceTeachRefused` (a :class:`~stereodist.targets.teach.TeachRefused`)
with a one-line reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.geometry.dense import DenseConfig, RoiRectifier, disparity, refine_disparity
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.rig import StereoRig
from stereodist.surface.face import (
    Hole,
    PartBoxes,
    TaughtFace,
    face_axes,
    label_parts,
)
from stereodist.targets.teach import MAX_DRIFT_MM, MAX_SPREAD_MM, OUTLIER_K, TeachRefused


class FaceTeachRefused(TeachRefused):
    """The face moved, was not covered well enough, or does not fit the mouth point."""


@dataclass(frozen=True)
class FaceTeachConfig:
    """Parameters of :func:`teach_face` (module docstring), keyword-only, validated."""

    radius_mm: float = 60.0
    depth_margin_mm: float = 40.0
    step_px: int = 2
    window_half_px: int = 5
    max_spread_mm: float = MAX_SPREAD_MM
    max_drift_mm: float = MAX_DRIFT_MM
    min_pairs: int = 10
    max_jump_mm: float = 3.0
    min_lip_coverage: float = 0.9
    min_interior_coverage: float = 0.8
    max_mouth_offset_mm: float = 8.0
    sigma_floor_px: float = 0.2
    min_fit_r2: float = 0.9
    min_window_share: float = 0.9
    max_view_angle_deg: float = 65.0
    drop_view_angle_deg: float = 85.0
    min_hole_mm2: float = 10.0
    boxes: PartBoxes = field(default_factory=PartBoxes)

    def __post_init__(self) -> None:
        for k in ("radius_mm", "depth_margin_mm", "max_spread_mm", "max_drift_mm", "max_jump_mm"):
            if not getattr(self, k) > 0:
                raise InputError(f"{k} must be > 0, got {getattr(self, k)}")
        if self.step_px < 1 or self.window_half_px < 1 or self.min_pairs < 2:
            raise InputError("step_px and window_half_px must be >= 1, min_pairs >= 2")
        for k in ("min_lip_coverage", "min_interior_coverage"):
            if not 0 <= getattr(self, k) <= 1:
                raise InputError(f"{k} must be in [0, 1], got {getattr(self, k)}")


@dataclass(frozen=True)
class FaceTeachResult:
    """The taught face and the facts of its teaching (``summary()`` is JSON-ready)."""

    face: TaughtFace
    pairs_seen: int
    pairs_used: int
    spread_mm: float
    drift_mm: float
    lip_coverage: float
    interior_coverage: float
    noise_dn: float

    def summary(self) -> dict[str, Any]:
        f = self.face
        return {
            "pairs_seen": self.pairs_seen,
            "pairs_used": self.pairs_used,
            "spread_mm": round(self.spread_mm, 4),
            "drift_mm": round(self.drift_mm, 4),
            "points": f.n_points,
            "spacing_mm": round(float(np.median(f.spacing_mm)), 3),
            "sigma_mm": [
                round(float(np.min(f.sigma_mm)), 4),
                round(float(np.median(f.sigma_mm)), 4),
                round(float(np.max(f.sigma_mm)), 4),
            ],
            "holes": len(f.holes),
            "lip_coverage": round(self.lip_coverage, 4),
            "interior_coverage": round(self.interior_coverage, 4),
            "mouth_offset_mm": round(f.mouth_offset_mm, 3),
            "noise_dn": round(self.noise_dn, 3),
        }


def _grey(img: NDArray) -> NDArray[np.uint8]:
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def _project(rect: Any, X: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """(N, 3) points in L -> rectified left pixels (N, 2) and their disparities (N,)."""
    Xr = X @ rect.R1.T
    h = Xr @ rect.P1[:, :3].T
    px = h[:, :2] / h[:, 2:3]
    d = rect.f_px * abs(rect.baseline_mm) / Xr[:, 2]
    return px, d


def _motion(
    lefts: list[NDArray], rights: list[NDArray], mouth_rc: tuple[int, int], offset: int
) -> NDArray[np.float64]:
    """(K, 3) per pair: the mouth patch's shift (dx, dy) in the left box from the first
    pair's, and its disparity change (the left shift minus the right patch's own
    shift), px (phase correlation of each view against its own first image: pure
    translations for a small motion); the right patch is ``offset`` columns right of
    the left one (the mouth's nominal match)."""
    h, w = lefts[0].shape
    r0, c0 = mouth_rc
    half = 32
    ys = slice(max(r0 - half, 0), min(r0 + half, h))
    xl = slice(max(c0 - half, 0), min(c0 + half, w))
    xr = slice(xl.start + offset, xl.stop + offset)
    win = cv2.createHanningWindow((xl.stop - xl.start, ys.stop - ys.start), cv2.CV_32F)
    l0 = lefts[0][ys, xl].astype(np.float32)
    q0 = rights[0][ys, xr].astype(np.float32)
    out = []
    for L, R in zip(lefts, rights, strict=True):
        (dx, dy), _ = cv2.phaseCorrelate(l0, L[ys, xl].astype(np.float32), win)
        (dxr, _dyr), _ = cv2.phaseCorrelate(q0, R[ys, xr].astype(np.float32), win)
        out.append((dx, dy, dx - dxr))
    return np.array(out)


def teach_face(
    rig: StereoRig,
    pairs: Sequence[tuple[NDArray, NDArray]],
    mouth_mm: ArrayLike,
    *,
    config: FaceTeachConfig | None = None,
    stereo: SparseStereo | None = None,
) -> FaceTeachResult:
    """The taught face surface from raw pairs of the still face (module docstring).

    ARGUMENTS
        rig: the calibrated rig. pairs: ``(left, right)`` raw images (grey or BGR) in
        time order. mouth_mm: (3,) the taught mouth point (frame L). config:
        :class:`FaceTeachConfig`. stereo: the rig's SparseStereo (built if None).

    RETURNED VALUE
        :class:`FaceTeachResult`. Raises :class:`FaceTeachRefused` (one-line reason).
    """
    cfg = config or FaceTeachConfig()
    st = stereo or SparseStereo(rig, depth_range_mm=(20.0, 1000.0))
    rect = st.rect
    mouth = np.asarray(mouth_mm, np.float64).reshape(3)
    if len(pairs) < cfg.min_pairs:
        raise FaceTeachRefused(f"{len(pairs)} pair(s) of the face, need at least {cfg.min_pairs}")
    # 1. the region
    fb = rect.f_px * abs(rect.baseline_mm)
    (mx, my), dm = (v[0] for v in _project(rect, mouth[None]))
    zr = float((rect.R1 @ mouth)[2])
    if not zr > cfg.depth_margin_mm:
        raise FaceTeachRefused(f"the mouth point is {zr:.0f} mm deep: not in front of the cameras")
    half = cfg.radius_mm * rect.f_px / zr
    box = (int(mx - half), int(my - half), int(mx + half) + 1, int(my + half) + 1)
    roi = RoiRectifier(rig, rect)
    g = roi.geometry(
        box,
        scale=1,
        d_min_full=fb / (zr + cfg.depth_margin_mm),
        d_max_full=fb / (zr - cfg.depth_margin_mm),
    )
    if g is None:
        raise FaceTeachRefused("the mouth point projects outside the left image")
    lefts, rights = [], []
    for left, right in pairs:
        a, b = roi.rectify(_grey(left), _grey(right), g)
        lefts.append(a)
        rights.append(b)
    mouth_rc = (round(my) - g.y0, round(mx) - g.x0)
    # 2. motion
    mot = _motion(lefts, rights, mouth_rc, -round(float(dm)) - g.right_x0)
    px_mm, disp_mm = zr / rect.f_px, zr * zr / fb
    M = np.column_stack([mot[:, 0] * px_mm, mot[:, 1] * px_mm, -mot[:, 2] * disp_mm])
    idx, spread, drift = _still_pairs(M, cfg)
    # 3. the surface
    # (an array: asarray only types it)
    Lm = np.asarray(np.mean([lefts[i] for i in idx], axis=0, dtype=np.float32))
    Rm = np.asarray(np.mean([rights[i] for i in idx], axis=0, dtype=np.float32))
    diffs = [lefts[a].astype(np.float32) - lefts[b] for a, b in pairwise(idx)]
    noise = float(1.4826 * np.median(np.abs(np.concatenate([d.ravel() for d in diffs]))))
    noise /= np.sqrt(2)
    s = cfg.step_px
    gr, gc = np.mgrid[0 : g.shape[0] : s, 0 : g.shape[1] : s]
    X, sig_ray, good = _surface(Lm, Rm, g, gr, gc, cfg, st)
    # 4. the face: depth steps, the piece holding the mouth, within the radius
    spacing = s * np.where(good, X[..., 2], np.nan) / rect.f_px
    good &= _jumps(X, spacing) <= cfg.max_jump_mm
    near = good & (np.linalg.norm(np.nan_to_num(X - mouth, nan=1e9), axis=-1) <= cfg.radius_mm)
    if not near.any():
        raise FaceTeachRefused("no surface found around the mouth (no texture, or not a face?)")
    at = (mouth_rc[0] / s, mouth_rc[1] / s)
    region = _largest_piece_at(near, at)
    Nrm = _normals(X, region)
    region &= np.all(np.isfinite(Nrm), axis=-1)
    with np.errstate(invalid="ignore"):
        cosv = -np.sum(Nrm * X, axis=-1) / np.linalg.norm(X, axis=-1)
    region &= cosv >= np.cos(np.radians(cfg.drop_view_angle_deg))  # seen edge-on: dropped
    region = _largest_piece_at(region, at)
    # seen at a grazing angle: kept (the face is there), not trusted, twice the σ
    trusted = region & (cosv >= np.cos(np.radians(cfg.max_view_angle_deg)))
    trusted = _largest_piece_at(trusted, at)
    sig_ray = np.where(trusted, sig_ray, 2.0 * sig_ray)
    outline_i, holes_i, filled = _outline_holes(region)
    interior = float(region.sum() / max(filled.sum(), 1))
    area = float(np.median(spacing[region]) ** 2)
    # the distance to the trusted part's outline or to a hole in it of at least
    # min_hole_mm2 (a smaller hole is a few missing points of a smooth surface, known
    # from around it)
    _, t_holes, known = _outline_holes(trusted)
    for _, _, cnt, hmask in t_holes:
        if cnt * area >= cfg.min_hole_mm2:
            known &= ~hmask
    dt = cv2.distanceTransform(np.pad(known, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    edge = np.where(trusted, np.maximum(dt - 1.0, 0.0) * np.nan_to_num(spacing), 0.0)
    ri, ci = np.nonzero(region)
    P = X[ri, ci]
    normals = Nrm[ri, ci]
    mi = int(np.argmin(np.linalg.norm(P - mouth, axis=1)))
    offset = float(np.linalg.norm(P[mi] - mouth))
    axes = face_axes(P, normals, mouth)
    lip_cov = _lip_coverage(rect, g, mouth, axes, cfg.boxes, region, filled, s)
    # 5. coverage
    if offset > cfg.max_mouth_offset_mm:
        raise FaceTeachRefused(
            f"the taught mouth point is {offset:.1f} mm from the face surface (limit "
            f"{cfg.max_mouth_offset_mm:g} mm): another mouth file, or the face is not where it was"
        )
    if lip_cov < cfg.min_lip_coverage:
        raise FaceTeachRefused(
            f"poor coverage: {100 * lip_cov:.0f} % of the lips have depth (need "
            f"{100 * cfg.min_lip_coverage:.0f} %): light the face, nothing in front of the mouth"
        )
    if interior < cfg.min_interior_coverage:
        raise FaceTeachRefused(
            f"poor coverage: {100 * interior:.0f} % of the face outline's interior has depth "
            f"(need {100 * cfg.min_interior_coverage:.0f} %)"
        )
    face = TaughtFace(
        points_mm=P,
        sigma_mm=sig_ray[ri, ci],
        normals=normals,
        spacing_mm=spacing[ri, ci],
        edge_mm=edge[ri, ci],
        trusted=trusted[ri, ci],
        part=label_parts(P, mouth, axes, cfg.boxes),
        grid_rows=gr[ri, ci] // s,
        grid_cols=gc[ri, ci] // s,
        grid_step_px=s,
        grid_origin_px=(float(g.x0), float(g.y0)),
        outline_mm=X[outline_i[0], outline_i[1]],
        holes=tuple(
            Hole(X[hr, hc], float(cnt) * area, np.mean(X[hr, hc], axis=0))
            for hr, hc, cnt, _ in holes_i
        ),
        mouth_taught_mm=mouth,
        mouth_index=mi,
        axes=axes,
        boxes=cfg.boxes,
        rectification={"R1": rect.R1, "P1": rect.P1, "P2": rect.P2},
    )
    return FaceTeachResult(
        face=face,
        pairs_seen=len(M),
        pairs_used=len(idx),
        spread_mm=spread,
        drift_mm=drift,
        lip_coverage=lip_cov,
        interior_coverage=interior,
        noise_dn=float(noise),
    )


def _still_pairs(M: NDArray[np.float64], cfg: FaceTeachConfig) -> tuple[NDArray, float, float]:
    """The pairs kept (indices), the spread and the drift (mm) of the per-pair face
    displacements ``M`` (K, 3) mm; refuses motion (module docstring, step 2)."""
    med = np.median(M, axis=0)
    r = np.linalg.norm(M - med, axis=1)
    thr = max(OUTLIER_K * 1.4826 * float(np.median(r)), 0.5)
    keep = r <= thr
    n = len(M)
    if n - keep.sum() > 0.2 * n:
        raise FaceTeachRefused(
            f"{n - keep.sum()} of {n} pairs show the face more than {thr:.2f} mm from its median "
            "position: the face moved; keep still (mouth closed, no cup) and teach again"
        )
    Mi = M[keep]
    spread = float(np.percentile(np.linalg.norm(Mi - med, axis=1), 95))
    third = max(len(Mi) // 3, 1)
    drift = float(np.linalg.norm(np.median(Mi[:third], 0) - np.median(Mi[-third:], 0)))
    if spread > cfg.max_spread_mm:
        raise FaceTeachRefused(
            f"the face moved: 95 % of its positions within {spread:.2f} mm of the median (limit "
            f"{cfg.max_spread_mm:g} mm); keep still and teach again"
        )
    if drift > cfg.max_drift_mm:
        raise FaceTeachRefused(
            f"the face drifted {drift:.2f} mm between the first and the last third (limit "
            f"{cfg.max_drift_mm:g} mm); keep still and teach again"
        )
    idx = np.nonzero(keep)[0]
    if len(idx) < cfg.min_pairs:
        raise FaceTeachRefused(f"only {len(idx)} consistent pair(s), need {cfg.min_pairs}")
    return idx, spread, drift


def _surface(
    Lm: NDArray, Rm: NDArray, g: Any, gr: NDArray, gc: NDArray, cfg: FaceTeachConfig, st: Any
) -> tuple[NDArray, NDArray, NDArray]:
    """Step 3 of the module docstring on the averaged boxes: per grid node ``(gr, gc)``
    its point in L (R, C, 3) (NaN where not trusted), its σ along the viewing ray
    (R, C) and whether it is trusted (R, C)."""
    L8 = np.clip(np.round(Lm), 0, 255).astype(np.uint8)
    R8 = np.clip(np.round(Rm), 0, 255).astype(np.uint8)
    sgm = disparity(
        L8, R8, d_min=g.d_min, n_disp=g.n_disp, config=DenseConfig(), right_x0=g.right_x0
    ).disparity
    shape = gr.shape
    d0 = sgm[gr, gc].astype(np.float64)
    ok0 = np.isfinite(d0)
    d_ref, sd, r2 = (np.full(shape, np.nan) for _ in range(3))
    gxs, gys, share = _slant(sgm, 2 * cfg.window_half_px + 1)
    dr, sdr, _rms, r2r = refine_disparity(
        Lm,
        Rm,
        gc[ok0],
        gr[ok0],
        d0[ok0],
        slant0=(gxs[gr, gc][ok0], gys[gr, gc][ok0]),
        half=cfg.window_half_px,
        right_x0=g.right_x0,
    )
    d_ref[ok0], sd[ok0], r2[ok0] = dr, sdr, r2r
    # a window the plane does not explain, or that SGM found largely unknown (across
    # the face's outline), is not trusted
    with np.errstate(invalid="ignore"):
        good = (
            np.isfinite(d_ref)
            & (np.abs(d_ref - d0) <= 1.0)
            & (r2 >= cfg.min_fit_r2)
            & (share[gr, gc] >= cfg.min_window_share)
        )
    xf, yf = g.full_px(gc, gr)
    X = np.full((*shape, 3), np.nan)
    dX = np.full((*shape, 3), np.nan)
    ii = np.nonzero(good)
    xl = np.column_stack([xf[ii], yf[ii]])
    dd = d_ref[ii]
    X[ii] = st.triangulate(xl, xl - np.column_stack([dd, np.zeros_like(dd)]))
    dX[ii] = st.triangulate(xl, xl - np.column_stack([dd + 1.0, np.zeros_like(dd)])) - X[ii]
    sig_px = np.sqrt(np.nan_to_num(sd, nan=np.inf) ** 2 + cfg.sigma_floor_px**2)
    return X, np.linalg.norm(dX, axis=-1) * sig_px, good


def _jumps(X: NDArray[np.float64], spacing: NDArray[np.float64]) -> NDArray[np.float64]:
    """(R, C) per grid node the largest distance to a 4-neighbour beyond the spacing."""
    jump = np.zeros(X.shape[:2])
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):  # fmt: skip
        dist = np.nan_to_num(np.linalg.norm(X[a] - X[b], axis=-1) - spacing[a], nan=0.0)
        jump[a] = np.maximum(jump[a], dist)
        jump[b] = np.maximum(jump[b], dist)
    return jump


def _slant(d: NDArray[np.float32], k: int) -> tuple[NDArray, NDArray, NDArray]:
    """Disparity gradients (px/px, along x and y) of a disparity map smoothed over
    k x k windows of its known pixels, and the share of known pixels per window."""
    fin = np.isfinite(d)
    v = np.where(fin, d, 0).astype(np.float32)
    sw = cv2.boxFilter(fin.astype(np.float32), -1, (k, k), normalize=True)
    sm = cv2.boxFilter(v, -1, (k, k), normalize=True)
    avg = np.where(sw > 0, sm / np.maximum(sw, 1e-6), np.nan)
    gy, gx = np.gradient(avg)
    return np.nan_to_num(gx), np.nan_to_num(gy), sw


def _largest_piece_at(mask: NDArray[np.bool_], at: ArrayLike) -> NDArray[np.bool_]:
    """The 4-connected piece of ``mask`` holding grid node ``at`` (or, when that node
    left the mask, the piece nearest to it)."""
    _, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
    pts = np.argwhere(mask)
    if len(pts) == 0:
        return mask
    k = int(np.argmin(np.sum((pts - np.asarray(at)) ** 2, axis=1)))
    return lab == lab[tuple(pts[k])]


def _normals(X: NDArray[np.float64], region: NDArray[np.bool_]) -> NDArray[np.float64]:
    """(R, C, 3) unit normals toward the cameras from the grid neighbours (central
    differences, one-sided at the region's edge); NaN where neither exists."""
    Xm = np.where(region[..., None], X, np.nan)

    def diff(axis: int) -> NDArray:
        a = np.full_like(Xm, np.nan)
        fwd = np.full_like(Xm, np.nan)
        bwd = np.full_like(Xm, np.nan)
        sl = [slice(None)] * 2
        lo, hi = list(sl), list(sl)
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        fwd[tuple(lo)] = Xm[tuple(hi)] - Xm[tuple(lo)]
        bwd[tuple(hi)] = Xm[tuple(hi)] - Xm[tuple(lo)]
        both = np.isfinite(fwd).all(-1) & np.isfinite(bwd).all(-1)
        a[both] = 0.5 * (fwd[both] + bwd[both])
        only_f = ~both & np.isfinite(fwd).all(-1)
        a[only_f] = fwd[only_f]
        only_b = ~both & ~only_f & np.isfinite(bwd).all(-1)
        a[only_b] = bwd[only_b]
        return a

    n = np.cross(diff(1), diff(0))
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    flip = np.sum(n * Xm, axis=-1) > 0  # toward the cameras: n · X < 0
    n[flip] = -n[flip]
    return n


def _outline_holes(region: NDArray[np.bool_]) -> tuple[tuple, list, NDArray[np.bool_]]:
    """The region's outer boundary (rows, cols), its holes [(rows, cols of the nodes
    around the hole, hole node count, hole mask)] and the filled outline mask."""
    m = np.pad(region, 1).astype(np.uint8)
    contours, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    outer = max(
        (i for i in range(len(contours)) if hier[0][i][3] < 0),
        key=lambda i: cv2.contourArea(contours[i]),
    )
    filled = np.zeros_like(m)
    cv2.drawContours(filled, contours, outer, 1, thickness=-1)
    c = contours[outer][:, 0, :] - 1
    holes = []
    for i in range(len(contours)):
        if hier[0][i][3] != outer:
            continue
        hm = np.zeros_like(m)
        cv2.drawContours(hm, contours, i, 1, thickness=-1)
        inside = (hm[1:-1, 1:-1] > 0) & ~region
        if not inside.any():
            continue
        hc = contours[i][:, 0, :] - 1
        holes.append((hc[:, 1], hc[:, 0], int(inside.sum()), inside))
    return (c[:, 1], c[:, 0]), holes, filled[1:-1, 1:-1] > 0


def _lip_coverage(
    rect: Any,
    g: Any,
    mouth: NDArray,
    axes: dict[str, NDArray],
    boxes: PartBoxes,
    region: NDArray[np.bool_],
    filled: NDArray[np.bool_],
    step: int,
) -> float:
    """Share of the grid nodes inside both the lip box's projection and the face
    outline that have a point (the holes in the lips; the box's part beyond the
    outline, seen edge-on or hidden from above, is not counted)."""
    u, v = boxes.lip_half_width_mm, boxes.lip_half_height_mm
    corners = np.array(
        [
            mouth + a * u * axes["right"] + b * v * axes["down"]
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
    )
    px, _ = _project(rect, corners)
    poly = np.round((px - [g.x0, g.y0]) / step).astype(np.int32)
    mask = np.zeros(region.shape, np.uint8)
    cv2.fillConvexPoly(mask, poly.reshape(-1, 1, 2), 1)
    inside = (mask > 0) & filled
    if not inside.any():
        return 0.0
    return float((region & inside).sum() / inside.sum())
