"""Ray-casting renderer of planar scenes and ray-cast shapes for a stereo rig, with
exact ground truth.

Public API: :func:`render_pair` (both views + truth), :func:`render_image` (one view),
:func:`point_states` (VISIBLE / OCCLUDED / OUTSIDE of 3D points in each view),
:func:`ray_table`. Non-planar shapes (``stereodist.sim.shapes``: the cup, the face)
are intersected by their own ``intersect``; a scene of planes only renders exactly as
before shapes existed.

How it works
    * Per camera (once per camera model, cached) the viewing ray of every pixel
      centre is computed by inverting the lens distortion exactly with
      ``stereodist.geometry.projection.undistort``; around each centre the
      inverse distortion map is stored as a second-order Taylor expansion (central
      differences of the exact map), which gives the rays of sub-pixel sample
      positions to ~1e-5 px.
    * Per render every ray is intersected with every plane, and the rays inside the
      image-plane box of a shape's bounding sphere with that shape; the nearest hit
      wins (occlusion). The albedo comes analytically
      (chessboard squares, ChArUco squares and marker bits, discs) or from a
      bilinear lookup in a high-resolution texture (TexturedPlane: markers, labels),
      times a smooth illumination. Scenes of grey objects only are shaded in one
      channel.
    * Antialiasing: one sample per pixel (its centre) everywhere; pixels whose 3x3
      neighbourhood is not uniform (an edge passes through it or a neighbour) are
      rendered again with 64 samples of a (0, 6, 2)-net in base 2 (a Hammersley
      set: one sample in every 1/64 column and row of the pixel and in every
      1/8 x 1/8 cell: a straight edge's coverage is exact to 1/128), and pixels
      near a junction of edges (a chessboard corner: the neighbour ring changes
      value 4+ times) with 256, averaged with equal weights: a box filter over the
      pixel area ``[x - 0.5, x + 0.5) x [y - 0.5, y + 0.5)`` (pixel centres at
      integers).
    * Then ``stereodist.sim.effects`` applies gain, vignetting, blur, noise, JPEG.

SYNOPSIS
    >>> from stereodist.boards import Chessboard
    >>> from stereodist.sim import ChessboardTarget, Effects, pose_facing, render_pair, seed_rig
    >>> rig = seed_rig()
    >>> board = Chessboard(inner=(9, 6), square_mm=10.0)
    >>> scene = [(ChessboardTarget(board), pose_facing((0, 0, 150), anchor_obj=(50, 35)))]
    >>> pair = render_pair(rig, scene, effects=Effects.none())
    >>> pair.left.shape, pair.truth["board"].px_left.shape, bool(pair.truth["board"].in_right.all())
    ((480, 640, 3), (54, 2), True)
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.geometry.projection import project, undistort
from stereodist.rig import Camera, StereoRig
from stereodist.sim.effects import Effects, apply_effects, vignetting_factor
from stereodist.sim.scene import BACKSIDE_DN, Pose, check_pose
from stereodist.sim.shapes import is_shape, lambert_light, ray_dirs

BACKGROUND_DN = 90.0  # a dim grey far wall where no plane is hit
LIGHT_POS_L = np.array([20.0, -150.0, 30.0])  # mm: a lamp above the rig (−y is up)
SUPERSAMPLES = 64  # per edge pixel
JUNCTION_SUPERSAMPLES = 256  # per pixel near a junction of edges (a chessboard corner)
_CHUNK_SAMPLES = 1 << 18


def _hammersley(n: int) -> NDArray[np.float64]:
    """(n, 2) offsets in [-0.5, 0.5)²: a Hammersley set (a (0, m, 2)-net for n = 2^m)."""
    i = np.arange(n)
    x = (i + 0.5) / n
    y = np.zeros(n)
    bit, frac = i.copy(), 0.5
    while np.any(bit):
        y += (bit & 1) * frac
        bit >>= 1
        frac /= 2
    y += 0.5 / n
    return np.stack([x, y], axis=1) - 0.5


SAMPLE_OFFSETS = _hammersley(SUPERSAMPLES)
JUNCTION_OFFSETS = _hammersley(JUNCTION_SUPERSAMPLES)

# the 8 neighbours of a pixel, in order around it
_RING = ((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))


def _junctions(sig: NDArray) -> NDArray[np.bool_]:
    """(H, W) pixels whose neighbour ring changes value 4+ times (edges meet there)."""
    h, w = sig.shape
    pad = np.pad(sig, 1, mode="edge")
    ring = [pad[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] for dy, dx in _RING]
    changes = sum((ring[k] != ring[(k + 1) % 8]).astype(np.uint8) for k in range(8))
    return np.asarray(changes >= 4)  # (an array: asarray only types it)


@dataclass(frozen=True)
class RayTable:
    """Exact inverse distortion of a camera, around every pixel centre.

    n: (H, W, 2) normalised undistorted coordinates of the pixel centres.
    jx, jy: (H, W, 2) derivatives of n by pixel x and y.
    hxx, hxy, hyy: (H, W, 2) second derivatives.
    cos4: (H, W) cos⁴ of the field angle of the pixel centres.
    """

    n: NDArray[np.float64]
    jx: NDArray[np.float64]
    jy: NDArray[np.float64]
    hxx: NDArray[np.float64]
    hxy: NDArray[np.float64]
    hyy: NDArray[np.float64]
    cos4: NDArray[np.float64]

    def at(
        self, rows: NDArray, cols: NDArray, offsets: NDArray | None = None
    ) -> NDArray[np.float64]:
        """Normalised coordinates of sub-pixel samples (second-order Taylor expansion).

        ARGUMENTS
            rows, cols: (M,) pixel indices; offsets: (S, 2) (dx, dy) in px, |d| <= 0.5
                (default: the renderer's SAMPLE_OFFSETS).

        RETURNED VALUE
            (M, S, 2) normalised undistorted coordinates of pixel (col + dx, row + dy).
        """
        off = SAMPLE_OFFSETS if offsets is None else np.asarray(offsets, np.float64)
        dx, dy = off[:, 0], off[:, 1]
        basis = np.stack([np.ones_like(dx), dx, dy, 0.5 * dx * dx, dx * dy, 0.5 * dy * dy])
        g = (rows, cols)
        coef = np.stack(
            [self.n[g], self.jx[g], self.jy[g], self.hxx[g], self.hxy[g], self.hyy[g]], axis=2
        )  # (M, 2, 6)
        return np.swapaxes(coef @ basis, 1, 2)


@functools.lru_cache(maxsize=8)
def ray_table_cached(K: bytes, dist: bytes, size: tuple[int, int]) -> RayTable:
    Km = np.frombuffer(K, np.float64).reshape(3, 3)
    d = np.frombuffer(dist, np.float64)
    w, h = size
    ys, xs = np.mgrid[-1 : h + 1, -1 : w + 1].astype(np.float64)
    q = np.stack([xs, ys], axis=-1)
    n = undistort(q, Km, d)  # (H+2, W+2, 2), exact (high-precision criteria)
    c = n[1:-1, 1:-1]
    jx = (n[1:-1, 2:] - n[1:-1, :-2]) / 2
    jy = (n[2:, 1:-1] - n[:-2, 1:-1]) / 2
    hxx = n[1:-1, 2:] - 2 * c + n[1:-1, :-2]
    hyy = n[2:, 1:-1] - 2 * c + n[:-2, 1:-1]
    hxy = (n[2:, 2:] - n[2:, :-2] - n[:-2, 2:] + n[:-2, :-2]) / 4
    cos4 = 1.0 / (1.0 + (c**2).sum(axis=-1)) ** 2
    arrays = [np.ascontiguousarray(a) for a in (c, jx, jy, hxx, hxy, hyy, cos4)]
    for a in arrays:
        a.setflags(write=False)
    return RayTable(*arrays)


def ray_table(camera: Camera) -> RayTable:
    """The (cached) RayTable of a camera; ~0.7 s to build for 640x480."""
    return ray_table_cached(camera.K.tobytes(), camera.dist.tobytes(), camera.image_size)


@dataclass(frozen=True)
class ObjectTruth:
    """Exact truth of one scene object's keypoints in one render.

    points_L: (N, 3) mm in the left camera frame. px_left, px_right: (N, 2) exact
    distorted projections (NaN behind a camera). in_left, in_right: (N,) bool, inside
    the image, facing the camera, and not occluded by a nearer plane. ids: (N,)
    keypoint ids (board corner ids, disc index). pose: the object's Pose.
    """

    points_L: NDArray[np.float64]
    px_left: NDArray[np.float64]
    px_right: NDArray[np.float64]
    in_left: NDArray[np.bool_]
    in_right: NDArray[np.bool_]
    ids: NDArray[np.int64]
    pose: Pose

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN -> None), mm and px."""

        def rows(a: NDArray) -> list:
            return [[None if not np.isfinite(v) else float(v) for v in r] for r in a]

        return {
            "pose": {"R": self.pose[0].tolist(), "t_mm": self.pose[1].tolist()},
            "ids": self.ids.tolist(),
            "points_L_mm": rows(self.points_L),
            "px_left": rows(self.px_left),
            "px_right": rows(self.px_right),
            "in_left": self.in_left.tolist(),
            "in_right": self.in_right.tolist(),
        }


@dataclass(frozen=True)
class RenderedPair:
    """A rendered stereo pair: (H, W, 3) uint8 BGR images and the truth by object name."""

    left: NDArray[np.uint8]
    right: NDArray[np.uint8]
    truth: dict[str, ObjectTruth]
    seed: int = 0
    effects: Effects = field(default_factory=Effects)


@dataclass(frozen=True)
class _Placed:
    obj: Any
    R: NDArray[np.float64]
    t: NDArray[np.float64]
    extent: tuple[float, float, float, float]


@dataclass(frozen=True)
class _Solid:
    """A placed shape: ``x_L = R @ x_obj + t``; ``index`` its object number in the scene
    signature (after the planes)."""

    obj: Any
    R: NDArray[np.float64]
    t: NDArray[np.float64]
    index: int

    def local_rays(self, origin: NDArray, R_L_cam: NDArray) -> tuple[NDArray, NDArray]:
        """Object-frame origin (3,) and the (3, 3) map of camera (x, y, 1) to object dirs."""
        return self.R.T @ (origin - self.t), self.R.T @ R_L_cam


def _place(scene) -> list[_Placed]:
    return _place_all(scene)[0]


def _place_all(scene) -> tuple[list[_Placed], list[_Solid]]:
    """Validate a scene; split it into planes and (non-planar) shapes."""
    placed = []
    solids: list[tuple[Any, NDArray, NDArray]] = []
    names = set()
    try:
        items = list(scene)
    except TypeError as exc:
        raise InputError("scene: expected a list of (object, pose) tuples") from exc
    for k, item in enumerate(items):
        try:
            obj, pose = item
        except (TypeError, ValueError) as exc:
            raise InputError(f"scene[{k}]: expected (object, pose), got {item!r:.80}") from exc
        shape = is_shape(obj) and hasattr(obj, "name") and hasattr(obj, "keypoints")
        plane = all(hasattr(obj, a) for a in ("name", "albedo", "extent_mm", "keypoints"))
        if not (shape or plane):
            raise InputError(f"scene[{k}]: {type(obj).__name__} is not a scene object")
        if obj.name in names:
            raise InputError(f"scene[{k}]: duplicate object name {obj.name!r}")
        names.add(obj.name)
        R, t = check_pose(pose, f"scene[{k}] ({obj.name}) pose")
        if shape:
            solids.append((obj, R, t))
        else:
            x0, y0, x1, y1 = obj.extent_mm
            placed.append(_Placed(obj, R, t, (float(x0), float(y0), float(x1), float(y1))))
    return placed, [_Solid(o, R, t, len(placed) + j) for j, (o, R, t) in enumerate(solids)]


def _plane_maps(
    origin: NDArray, R_L_cam: NDArray, placed: list[_Placed]
) -> list[tuple[NDArray, float]]:
    """Per plane, the (3, 3) map from a camera's normalised (x, y, 1) to (u*w, v*w, w).

    For the ray ``origin + s * R_L_cam @ (x, y, 1)`` and a plane with object-frame
    camera centre ``a = R^T (origin - t)`` and ``G = R^T R_L_cam``: the hit has
    ``s = -a_z / w``, ``w = G[2] . (x, y, 1)``, and object coordinates
    ``u = (a_x G[2] - a_z G[0]) . (x, y, 1) / w`` (likewise v): a homography.
    """
    maps = []
    for p in placed:
        a = p.R.T @ (origin - p.t)
        G = p.R.T @ R_L_cam
        H = np.stack([a[0] * G[2] - a[2] * G[0], a[1] * G[2] - a[2] * G[1], G[2]])
        maps.append((H, float(a[2])))
    return maps


def _cast_xy(
    xy: NDArray, maps: list, placed: list[_Placed]
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Intersect the rays of normalised camera coordinates (N, 2) with the planes.

    RETURNED VALUE
        idx (N,) (-1: no hit), uv (N, 2), s (N,) (ray parameter of (x, y, 1)), front (N,).
    """
    n = len(xy)
    idx = np.full(n, -1, np.intp)
    uv = np.zeros((n, 2))
    best = np.full(n, np.inf)
    front = np.zeros(n, bool)
    x, y = xy[:, 0], xy[:, 1]
    for k, ((H, az), p) in enumerate(zip(maps, placed, strict=True)):
        # elementwise (a BLAS matmul with an inner size of 2 is slower and multi-threaded)
        w = x * H[2, 0] + y * H[2, 1] + H[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / w
        s = -az * inv
        u = (x * H[0, 0] + y * H[0, 1] + H[0, 2]) * inv
        v = (x * H[1, 0] + y * H[1, 1] + H[1, 2]) * inv
        x0, y0, x1, y1 = p.extent
        hit = (s > 0) & (u >= x0) & (u < x1) & (v >= y0) & (v < y1)
        if k:
            hit &= s < best
        idx = np.where(hit, k, idx)
        best = np.where(hit, s, best)
        uv = np.where(hit[:, None], np.stack([u, v], axis=1), uv)
        front = np.where(hit, w > 0, front)
    return idx, uv, best, front


def _channels(placed: list[_Placed], solids: Sequence[_Solid] = ()) -> int:
    """1 if every object is grey (``channels == 1``: albedo (N,)), else 3."""
    objs = [p.obj for p in placed] + [q.obj for q in solids]
    return 1 if all(getattr(o, "channels", 3) == 1 for o in objs) else 3


def _light(p: _Placed, uv: NDArray, illumination: float) -> NDArray[np.float32]:
    """(N,) light factor on plane ``p`` at object coordinates ``uv`` (N, 2).

    A point lamp: the cosine of incidence at (u, v) is |Pz| / |P - (u, v, 0)|, with P
    the lamp in the plane's frame; the factor is ``1 - illumination * (1 - cos)``.
    """
    P = p.R.T @ (LIGHT_POS_L - p.t)
    du = uv[:, 0] - P[0]
    dv = uv[:, 1] - P[1]
    cos = abs(P[2]) / np.sqrt(du * du + dv * dv + P[2] * P[2])
    return (1 - illumination * (1 - cos)).astype(np.float32)


def _shade(
    xy: NDArray,
    maps: list,
    placed: list[_Placed],
    illumination: float,
    channels: int,
    light_table: NDArray | None = None,
    pixel: NDArray | None = None,
    solid_rays: list | None = None,
) -> tuple[NDArray, NDArray]:
    """Radiance (N,) or (N, 3) (albedo x illumination, float32) of the rays of normalised
    coordinates (N, 2), and a scalar signature (N,) of albedo and hit object.

    ``light_table`` (M, K + 1) with ``pixel`` (N,): the light of each plane (last
    column: 1, the background) at the centre of the pixel each ray belongs to, used
    instead of evaluating the (smooth) light at every sample. ``solid_rays``: per
    shape, ``(_Solid, origin (3,), G (3, 3))`` (``_Solid.local_rays``); shapes are lit
    per ray. Without shapes the result is exactly the planar renderer's.
    """
    idx, uv, best, front = _cast_xy(xy, maps, placed)
    n = len(xy)
    shape = (n,) if channels == 1 else (n, 3)
    # every object's albedo (and light) is evaluated on all rays and selected with
    # np.where: scenes have a few objects, and this avoids slow boolean indexing
    albedo = np.full(shape, BACKGROUND_DN, np.float32)
    per_ray_light = illumination > 0 and light_table is None
    light = np.ones(n, np.float32) if per_ray_light else None
    for k, p in enumerate(placed):
        hit = idx == k
        if not hit.any():
            continue
        col = np.asarray(p.obj.albedo(uv), np.float32)
        if col.ndim == 1 and channels == 3:
            col = col[:, None]
        sel = (front, hit) if channels == 1 else (front[:, None], hit[:, None])
        col = np.where(sel[0], col, np.float32(BACKSIDE_DN))
        albedo = np.where(sel[1], col, albedo)
        if light is not None:
            light = np.where(hit, _light(p, uv, illumination), light)
    if channels == 1:
        sig = albedo + 1e4 * idx
    else:
        sig = albedo[:, 0] + 3.1 * albedo[:, 1] + 7.3 * albedo[:, 2] + 1e4 * idx
    smooth = [k for k, p in enumerate(placed) if getattr(p.obj, "smooth", False)]
    if smooth:  # a smooth texture (a backdrop) is not an edge: its pixels are not supersampled
        sig = np.where(np.isin(idx, smooth), 1e4 * idx, sig)
    if illumination > 0 and light_table is not None:
        light = light_table[pixel, idx]  # idx -1 selects the last column (background)
    if solid_rays:
        albedo, sig, light = _shade_solids(xy, best, solid_rays, albedo, sig, light, illumination)
    if light is not None:
        albedo = albedo * (light if channels == 1 else light[:, None])
    return albedo, sig


_dirs = ray_dirs


def _tangent_range(c: float, cz: float, r: float) -> tuple[float, float] | None:
    """Range of ``x / z`` over the disc of centre ``(c, cz)``, radius ``r`` (None: unbounded)."""
    rho = float(np.hypot(c, cz))
    if not rho > r or cz <= 0:
        return None
    theta, half = np.arctan2(c, cz), np.arcsin(r / rho)
    if abs(theta) + half >= np.pi / 2 - 1e-6:
        return None
    return float(np.tan(theta - half)), float(np.tan(theta + half))


def _cull(xy: NDArray, o: NDArray, G: NDArray, obj: Any) -> NDArray:
    """Indices of the rays (normalised coordinates (N, 2)) that may meet a shape.

    Uses the shape's ``bounding_box`` ``(lo (3,), hi (3,))`` (object frame: the image of
    a box is the convex hull of its 8 projected corners, so their bounding box in
    ``(x/z, y/z)`` is exact when all are in front of the camera), else its
    ``bounding_sphere`` ``(centre (3,), radius)`` (exact tangent bounds); all rays when
    it has neither or the bound reaches behind the camera. ``o``, ``G``:
    ``_Solid.local_rays``.
    """
    everything = np.arange(len(xy))
    rx: tuple[float, float] | None  # the bounds in x/z and y/z
    ry: tuple[float, float] | None
    box = getattr(obj, "bounding_box", None)
    if box is not None:
        lo, hi = (np.asarray(v, np.float64) for v in box)
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        cc = (corners - o) @ G  # rows: G^T (corner - o), the corners in the camera frame
        if not np.all(cc[:, 2] > 1e-6):
            return everything
        q = cc[:, :2] / cc[:, 2:3]
        rx, ry = (q[:, 0].min(), q[:, 0].max()), (q[:, 1].min(), q[:, 1].max())
    else:
        sphere = getattr(obj, "bounding_sphere", None)
        if sphere is None:
            return everything
        c, r = sphere
        cc = G.T @ (np.asarray(c, np.float64) - o)  # centre in the camera frame
        rx = _tangent_range(cc[0], cc[2], r)
        ry = _tangent_range(cc[1], cc[2], r)
        if rx is None or ry is None:
            return everything
    x, y = xy[:, 0], xy[:, 1]
    return np.nonzero((x >= rx[0]) & (x <= rx[1]) & (y >= ry[0]) & (y <= ry[1]))[0]


def _shade_solids(
    xy: NDArray,
    best: NDArray,
    solid_rays: list,
    albedo: NDArray,
    sig: NDArray,
    light: NDArray | None,
    illumination: float,
) -> tuple[NDArray, NDArray, NDArray | None]:
    """Overwrite albedo, signature and light where a shape is nearer than every plane.

    Rays are first culled by the image-plane bounds of each shape's ``bounding_box``
    or ``bounding_sphere`` (object frame, if it has one: :func:`_cull`) so that a
    shape's own ray tests run only on the rays that can meet it.
    """
    n = len(xy)
    win = np.full(n, -1, np.intp)
    win_part = np.zeros(n, np.int64)
    best_planes, best = best, best.copy()
    layered = any(getattr(q.obj, "transparent", False) for q, _, _ in solid_rays)
    first_hits: list[tuple[NDArray, NDArray]] | None = [] if layered else None
    for j, (solid, o, G) in enumerate(solid_rays):
        ids = _cull(xy, o, G, solid.obj)
        if first_hits is not None:
            first_hits.append((np.full(n, np.inf), np.full(n, -1, np.int64)))
        if not len(ids):
            continue
        s, part = solid.obj.intersect(o, _dirs(xy[ids], G))
        if first_hits is not None:
            first_hits[j][0][ids], first_hits[j][1][ids] = s, part
        closer = s < best[ids]
        ids = ids[closer]
        win[ids] = j
        win_part[ids] = part[closer]
        best[ids] = s[closer]
    if not (win >= 0).any():
        return albedo, sig, light
    # what the planes show behind the shapes
    behind: tuple[NDArray, NDArray | None] | None = (albedo, light) if layered else None
    albedo = albedo.copy()
    sig = sig.astype(np.float64)
    if illumination > 0 and light is None:
        light = np.ones(n, np.float32)
    elif light is not None and layered:
        light = light.copy()
    for j, (solid, o, G) in enumerate(solid_rays):
        sel = np.nonzero(win == j)[0]
        if not len(sel):
            continue
        part = win_part[sel]
        pts = o + best[sel, None] * _dirs(xy[sel], G)
        col, nrm = solid.obj.shade(pts, part)
        col = np.asarray(col, np.float32)
        if col.ndim == 1 and albedo.ndim == 2:
            col = col[:, None]
        lamp = solid.R.T @ (LIGHT_POS_L - solid.t)
        highlight = getattr(solid.obj, "highlight", None)
        if highlight is not None:  # view-dependent light (a glaze): added to the radiance
            spec = np.asarray(highlight(pts, part, nrm, o, lamp), np.float32)
            if light is not None:
                lam = lambert_light(pts, np.asarray(nrm, np.float64), lamp, illumination)
                spec = spec / lam
            col = col + (spec[:, None] if col.ndim == 2 else spec)
        albedo[sel] = col
        sig[sel] = 1e4 * solid.index + part
        if light is not None:
            light[sel] = lambert_light(pts, np.asarray(nrm, np.float64), lamp, illumination)
    if first_hits is not None and behind is not None:  # layered
        from stereodist.sim.layers import composite_transparent

        lamps = [q.R.T @ (LIGHT_POS_L - q.t) for q, _, _ in solid_rays]
        albedo, sig, light = composite_transparent(
            xy, solid_rays, lamps, win, win_part, best, best_planes, first_hits,
            albedo, sig, light, behind, illumination,
        )  # fmt: skip
    return albedo, sig, light


def _centre_light(
    xy: NDArray, maps: list, placed: list[_Placed], illumination: float
) -> NDArray[np.float32]:
    """(M, K + 1): each plane's light where the pixel-centre rays (M, 2) meet it, then 1."""
    out = np.ones((len(xy), len(placed) + 1), np.float32)
    x, y = xy[:, 0], xy[:, 1]
    for k, ((H, _), p) in enumerate(zip(maps, placed, strict=True)):
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / (x * H[2, 0] + y * H[2, 1] + H[2, 2])
        uv = np.stack(
            [
                (x * H[0, 0] + y * H[0, 1] + H[0, 2]) * inv,
                (x * H[1, 0] + y * H[1, 1] + H[1, 2]) * inv,
            ],
            axis=1,
        )
        out[:, k] = np.nan_to_num(_light(p, uv, illumination), nan=1.0)
    return out


def _render_camera(
    table: RayTable,
    origin: NDArray,
    R_L_cam: NDArray,
    placed: list[_Placed],
    illumination: float,
    solids: Sequence[_Solid] = (),
) -> NDArray[np.float32]:
    """(H, W, 3) float32 radiance of one camera (antialiased)."""
    h, w = table.n.shape[:2]
    maps = _plane_maps(origin, R_L_cam, placed)
    ch = _channels(placed, solids)
    sr = [(q, *q.local_rays(origin, R_L_cam)) for q in solids]
    radiance, sig = _shade(table.n.reshape(-1, 2), maps, placed, illumination, ch, solid_rays=sr)
    # an edge pixel has a non-uniform 3x3 neighbourhood (albedo or object differs)
    sig = sig.astype(np.float32).reshape(h, w)
    kernel = np.ones((3, 3), np.uint8)
    edge = cv2.dilate(sig, kernel) != cv2.erode(sig, kernel)
    junction = _junctions(sig) & edge
    out = radiance.reshape(h, w, ch)
    for mask, offsets in ((edge & ~junction, SAMPLE_OFFSETS), (junction, JUNCTION_OFFSETS)):
        rows, cols = np.nonzero(mask)
        per = max(1, _CHUNK_SAMPLES // len(offsets))
        for a in range(0, len(rows), per):
            r, c = rows[a : a + per], cols[a : a + per]
            sub = table.at(r, c, offsets).reshape(-1, 2)
            # the light varies by < 1e-3 across a pixel: evaluate it at the centre
            lt = _centre_light(table.n[r, c], maps, placed, illumination) if illumination else None
            pix = np.repeat(np.arange(len(r)), len(offsets))
            rad, _ = _shade(sub, maps, placed, illumination, ch, lt, pix, solid_rays=sr)
            out[r, c] = rad.reshape(len(r), len(offsets), ch).mean(axis=1)
    if ch == 1:
        out = np.repeat(out, 3, axis=2)
    return out


def _cast(
    origin: NDArray,
    dirs: NDArray,
    placed: list[_Placed],
    *,
    skip: int = -1,
    s_max: float = np.inf,
    solids: Sequence[_Solid] = (),
) -> NDArray:
    """Index of the nearest object hit by rays ``origin + s dirs``, 0 < s < s_max (-1: none).

    Planes are numbered first (``skip``: a plane to ignore), then shapes (their
    ``_Solid.index``).
    """
    n = len(dirs)
    best = np.full(n, s_max)
    idx = np.full(n, -1, np.intp)
    for k, p in enumerate(placed):
        if k == skip:
            continue
        a = p.R.T @ (origin - p.t)
        b = dirs @ p.R  # rows: R^T d
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -a[2] / b[:, 2]
        u = a[0] + s * b[:, 0]
        v = a[1] + s * b[:, 1]
        x0, y0, x1, y1 = p.extent
        hit = (s > 0) & (s < best) & (u >= x0) & (u < x1) & (v >= y0) & (v < y1)
        best[hit] = s[hit]
        idx[hit] = k
    for q in solids:
        s, _ = q.obj.intersect(q.R.T @ (origin - q.t), dirs @ q.R)
        hit = s < best
        best[hit] = s[hit]
        idx[hit] = q.index
    return idx


VISIBLE, OCCLUDED, OUTSIDE = 0, 1, 2
"""Point states of :func:`point_states`: seen, hidden by a nearer surface (or, for a
plane's keypoint, its unprinted back faces the camera), outside the image / behind."""

SELF_OCCLUSION_TOL = 1e-6
"""A hit this fraction of the way short of a point (1e-6: 0.15 µm at 150 mm) is the
point's own surface, not an occluder."""


def _in_image(camera: Camera, px: NDArray, points_cam: NDArray) -> NDArray[np.bool_]:
    w, h = camera.image_size
    ok = np.isfinite(px).all(axis=1) & (points_cam[:, 2] > 0)
    ok &= (px[:, 0] >= -0.5) & (px[:, 0] < w - 0.5) & (px[:, 1] >= -0.5) & (px[:, 1] < h - 0.5)
    if ok.any():
        # a point far outside the field of view can fold back into the image through
        # the distortion polynomial; the exact inverse then does not return it
        with np.errstate(invalid="ignore", divide="ignore"):
            nrm = points_cam[:, :2] / points_cam[:, 2:3]
        back = undistort(np.where(ok[:, None], px, 0.0), camera.K, camera.dist)
        ok &= np.linalg.norm(back - nrm, axis=1) < 1e-6
    return ok


def _visible(
    camera: Camera,
    origin: NDArray,
    px: NDArray,
    points_cam: NDArray,
    points_L: NDArray,
    placed: list[_Placed],
    k: int,
    solids: Sequence[_Solid] = (),
) -> NDArray[np.bool_]:
    ok = _in_image(camera, px, points_cam)
    if ok.any():
        d = points_L - origin
        p = placed[k]
        ok &= (d @ p.R)[:, 2] > 0  # the printed side faces this camera
        idx = _cast(origin, d, placed, skip=k, s_max=1 - 1e-9, solids=solids)
        ok &= idx < 0
    return ok


def _states(
    camera: Camera,
    origin: NDArray,
    px: NDArray,
    points_cam: NDArray,
    points_L: NDArray,
    placed: list[_Placed],
    solids: Sequence[_Solid],
) -> NDArray[np.int8]:
    """(N,) VISIBLE / OCCLUDED / OUTSIDE of 3D points (on any surface) in one camera."""
    inside = _in_image(camera, px, points_cam)
    state = np.where(inside, VISIBLE, OUTSIDE).astype(np.int8)
    if inside.any():
        d = points_L - origin
        idx = _cast(origin, d, placed, s_max=1 - SELF_OCCLUSION_TOL, solids=solids)
        state[inside & (idx >= 0)] = OCCLUDED
    return state


def point_states(rig: StereoRig, scene, points_L: ArrayLike) -> tuple[NDArray, NDArray]:
    """Whether 3D points are seen by each camera of a rig, in a scene.

    SYNOPSIS
        >>> from stereodist.sim import seed_rig
        >>> from stereodist.sim.render import point_states
        >>> point_states(seed_rig(), [], [[0, 0, 150], [0, 0, -10]])[0].tolist()
        [0, 2]

    ARGUMENTS
        rig: the true rig; scene: as for :func:`render_pair`; points_L: (N, 3) mm in L,
            typically on a surface of the scene (a hit within ``SELF_OCCLUSION_TOL`` of
            the point itself is its own surface).

    RETURNED VALUE
        (state_left (N,), state_right (N,)) int8: ``VISIBLE`` (0), ``OCCLUDED`` (1: a
        surface of any object lies between the camera centre and the point), ``OUTSIDE``
        (2: behind the camera or outside the image).
    """
    placed, solids = _place_all(scene)
    X = np.asarray(points_L, np.float64).reshape(-1, 3)
    XR = X @ rig.R.T + rig.T
    origin_R = -rig.R.T @ rig.T
    sl = _states(rig.left, np.zeros(3), project(X, rig.left.K, rig.left.dist), X, X, placed, solids)
    sr = _states(
        rig.right, origin_R, project(XR, rig.right.K, rig.right.dist), XR, X, placed, solids
    )
    return sl, sr


def _truth(
    rig: StereoRig, placed: list[_Placed], origin_R: NDArray, solids: Sequence[_Solid] = ()
) -> dict[str, ObjectTruth]:
    out = {}
    items = [(p, k, None) for k, p in enumerate(placed)] + [(q, -1, q) for q in solids]
    for p, k, solid in items:
        kp, ids = p.obj.keypoints()
        if solid is None:
            kp = np.asarray(kp, np.float64).reshape(-1, 2)
            P = np.concatenate([kp, np.zeros((len(kp), 1))], axis=1)
        else:
            P = np.asarray(kp, np.float64).reshape(-1, 3)
        XL = P @ p.R.T + p.t
        XR = XL @ rig.R.T + rig.T
        pl = project(XL, rig.left.K, rig.left.dist)
        pr = project(XR, rig.right.K, rig.right.dist)
        if solid is None:
            vl = _visible(rig.left, np.zeros(3), pl, XL, XL, placed, k, solids)
            vr = _visible(rig.right, origin_R, pr, XR, XL, placed, k, solids)
        else:
            vl = _states(rig.left, np.zeros(3), pl, XL, XL, placed, solids) == VISIBLE
            vr = _states(rig.right, origin_R, pr, XR, XL, placed, solids) == VISIBLE
        for a in (XL, pl, pr, vl, vr):
            a.setflags(write=False)
        out[p.obj.name] = ObjectTruth(
            points_L=XL,
            px_left=pl,
            px_right=pr,
            in_left=vl,
            in_right=vr,
            ids=np.asarray(ids, np.int64),
            pose=(p.R, p.t),
        )
    return out


def render_image(
    rig: StereoRig,
    scene,
    side: str,
    *,
    effects: Effects | None = None,
    seed: int = 0,
) -> NDArray[np.uint8]:
    """Render one camera's image of a scene (the same pixels as that side of
    :func:`render_pair` with the same ``seed``), without truth.

    ARGUMENTS
        side: ``"left"`` or ``"right"``; others as for :func:`render_pair`.

    RETURNED VALUE
        (H, W, 3) uint8 BGR.
    """
    if side not in ("left", "right"):
        raise InputError(f"side must be 'left' or 'right', got {side!r}")
    if effects is None:
        effects = Effects()
    if int(seed) != seed or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    return _render_side(rig, _place_all(scene), side, effects, int(seed))


def _side(rig: StereoRig, side: str) -> tuple[int, Camera, NDArray, NDArray]:
    """(camera index, camera, centre in L, R_L_cam) of one side."""
    if side == "left":
        return 0, rig.left, np.zeros(3), np.eye(3)
    return 1, rig.right, -rig.R.T @ rig.T, rig.R.T  # the right camera centre in L


def _render_side(
    rig: StereoRig, placed_all: tuple[list, list], side: str, effects: Effects, seed: int
) -> NDArray[np.uint8]:
    radiance = _radiance_side(rig, placed_all, side, effects.illumination)
    return finish_image(rig, radiance, side, effects=effects, seed=seed)


def _radiance_side(
    rig: StereoRig, placed_all: tuple[list, list], side: str, illumination: float
) -> NDArray[np.float32]:
    placed, solids = placed_all
    _, camera, origin, R_L_cam = _side(rig, side)
    return _render_camera(ray_table(camera), origin, R_L_cam, placed, illumination, solids)


def render_radiance(
    rig: StereoRig, scene, side: str, *, illumination: float = 0.15
) -> NDArray[np.float32]:
    """The ideal image of one camera before any effect: (H, W, 3) float32 radiance, DN
    of the reference exposure (antialiased, lit with ``illumination`` as
    ``Effects.illumination``). ``finish_image`` turns it into the camera's image;
    ``render_image`` is the two in a row. Averaging the radiance of several instants
    before ``finish_image`` gives a motion-blurred exposure."""
    if side not in ("left", "right"):
        raise InputError(f"side must be 'left' or 'right', got {side!r}")
    return _radiance_side(rig, _place_all(scene), side, float(illumination))


def finish_image(
    rig: StereoRig,
    radiance: NDArray,
    side: str,
    *,
    effects: Effects,
    seed: int = 0,
    shading: NDArray | None = None,
) -> NDArray[np.uint8]:
    """The camera's uint8 BGR image of a radiance (:func:`render_radiance`): gain,
    vignetting, blur, noise (seeded by ``seed`` and the side, as ``render_image``),
    JPEG. ``shading`` (H, W): an extra light factor per pixel (uneven light), applied
    first."""
    cam_i, camera, _, _ = _side(rig, side)
    gain = effects.gain_left if cam_i == 0 else effects.gain_right
    if shading is not None:
        radiance = np.asarray(radiance, np.float32) * np.asarray(shading, np.float32)[:, :, None]
    table = ray_table(camera)
    vig = vignetting_factor(table.cos4, effects.vignetting) if effects.vignetting else None
    rng = np.random.default_rng([int(seed), cam_i])
    return apply_effects(radiance, effects=effects, gain=gain, vignette=vig, rng=rng)


def render_pair(
    rig: StereoRig, scene, *, effects: Effects | None = None, seed: int = 0
) -> RenderedPair:
    """Render a stereo pair of a scene of planes and shapes, with exact truth.

    ARGUMENTS
        rig: the true rig (``x_R = R @ x_L + T``, mm).
        scene: list of (object, Pose); objects are ChessboardTarget, CharucoTarget,
            DiscSheet, TexturedPlane, or anything with ``name``, ``extent_mm``
            (x0, y0, x1, y1), ``albedo(uv (N, 2)) -> (N, 3)`` BGR DN (or ``(N,)`` grey
            if it has ``channels = 1``) and ``keypoints() -> ((N, 2) mm, (N,) ids)``;
            or non-planar shapes (``stereodist.sim.shapes``: ``Cup``, ``FaceSurface``,
            anything with ``intersect`` and ``shade``). Names must be unique.
        effects: image effects (default ``Effects()``); ``Effects.none()`` for
            perfect images.
        seed: non-negative integer seeding the sensor noise (deterministic output).

    RETURNED VALUE
        RenderedPair: ``.left``, ``.right`` (H, W, 3) uint8 BGR; ``.truth`` dict of
        ObjectTruth by object name (a shape's keypoints are 3D points of its frame;
        ``in_left``/``in_right``: in the image and no surface, its own included, in
        front).
    """
    if effects is None:
        effects = Effects()
    if int(seed) != seed or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    placed_all = _place_all(scene)
    origin_R = -rig.R.T @ rig.T  # right camera centre in L
    images = [_render_side(rig, placed_all, side, effects, int(seed)) for side in ("left", "right")]
    return RenderedPair(
        left=images[0],
        right=images[1],
        truth=_truth(rig, placed_all[0], origin_R, placed_all[1]),
        seed=int(seed),
        effects=effects,
    )
