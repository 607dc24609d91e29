"""Ray-casting renderer of planar scenes for a stereo rig, with exact ground truth.

How it works
    * Per camera (once per camera model, cached) the viewing ray of every pixel
      centre is computed by inverting the lens distortion exactly with
      ``stereodist.geometry.projection.undistort``; around each centre the
      inverse distortion map is stored as a second-order Taylor expansion (central
      differences of the exact map), which gives the rays of sub-pixel sample
      positions to ~1e-5 px.
    * Per render every ray is intersected with every plane; the nearest hit
      inside the plane's extent wins (occlusion). The albedo comes analytically
      (chessboard squares, discs) or from a bilinear lookup in a high-resolution
      texture (ChArUco boards, markers), times a smooth illumination.
    * Antialiasing: one sample per pixel (its centre) everywhere; pixels whose 3x3
      neighbourhood is not uniform (an edge passes through it or a neighbour) are
      rendered again with 64 samples of a (0, 6, 2)-net in base 2 (a Hammersley
      set: one sample in every 1/64 strip, row and column, and every 1/8 x 1/8
      cell), averaged with equal weights: a box filter over the pixel area
      ``[x - 0.5, x + 0.5) x [y - 0.5, y + 0.5)`` (pixel centres at integers).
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
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.projection import project, undistort
from stereodist.rig import Camera, StereoRig
from stereodist.sim.effects import Effects, apply_effects, vignetting_factor
from stereodist.sim.scene import BACKSIDE_DN, Pose, check_pose

BACKGROUND_BGR = (95.0, 90.0, 85.0)  # a dim far wall where no plane is hit
LIGHT_POS_L = np.array([20.0, -150.0, 30.0])  # mm: a lamp above the rig (−y is up)
SUPERSAMPLES = 64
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

    def at(self, rows: NDArray, cols: NDArray, offsets: NDArray) -> NDArray[np.float64]:
        """Normalised coordinates of sub-pixel samples.

        ARGUMENTS
            rows, cols: (M,) pixel indices; offsets: (S, 2) (dx, dy) in px, |d| <= 0.5.

        RETURNED VALUE
            (M, S, 2) normalised undistorted coordinates of pixel (col + dx, row + dy).
        """
        dx = offsets[None, :, 0:1]
        dy = offsets[None, :, 1:2]
        g = (rows, cols)
        return (
            self.n[g][:, None]
            + self.jx[g][:, None] * dx
            + self.jy[g][:, None] * dy
            + 0.5 * self.hxx[g][:, None] * dx * dx
            + self.hxy[g][:, None] * dx * dy
            + 0.5 * self.hyy[g][:, None] * dy * dy
        )


@functools.lru_cache(maxsize=8)
def _ray_table_cached(K: bytes, dist: bytes, size: tuple[int, int]) -> RayTable:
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
    return _ray_table_cached(camera.K.tobytes(), camera.dist.tobytes(), camera.image_size)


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


def _place(scene) -> list[_Placed]:
    placed = []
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
        if not all(hasattr(obj, a) for a in ("name", "albedo", "extent_mm", "keypoints")):
            raise InputError(f"scene[{k}]: {type(obj).__name__} is not a scene object")
        if obj.name in names:
            raise InputError(f"scene[{k}]: duplicate object name {obj.name!r}")
        names.add(obj.name)
        R, t = check_pose(pose, f"scene[{k}] ({obj.name}) pose")
        placed.append(_Placed(obj, R, t, tuple(float(v) for v in obj.extent_mm)))
    return placed


def _cast(
    origin: NDArray, dirs: NDArray, placed: list[_Placed], *, skip: int = -1, s_max: float = np.inf
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Intersect rays ``origin + s * dirs`` (s > 0) with the planes; nearest wins.

    RETURNED VALUE
        idx (N,) index into ``placed`` or -1, uv (N, 2) object coordinates of the hit,
        s (N,) ray parameter, front (N,) bool (the ray hits the printed side).
    """
    n = len(dirs)
    best = np.full(n, s_max)
    idx = np.full(n, -1, np.intp)
    uv = np.zeros((n, 2))
    front = np.zeros(n, bool)
    for k, p in enumerate(placed):
        if k == skip:
            continue
        a = p.R.T @ (origin - p.t)
        b = dirs @ p.R  # rows: R^T d
        bz = b[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -a[2] / bz
        u = a[0] + s * b[:, 0]
        v = a[1] + s * b[:, 1]
        x0, y0, x1, y1 = p.extent
        hit = (s > 0) & (s < best) & (u >= x0) & (u < x1) & (v >= y0) & (v < y1)
        best[hit] = s[hit]
        idx[hit] = k
        uv[hit, 0] = u[hit]
        uv[hit, 1] = v[hit]
        front[hit] = bz[hit] > 0
    return idx, uv, best, front


def _shade(
    origin: NDArray, dirs: NDArray, placed: list[_Placed], illumination: float
) -> tuple[NDArray, NDArray, NDArray]:
    """Albedo x illumination of rays; also the albedo and hit index (for edge detection)."""
    idx, uv, s, front = _cast(origin, dirs, placed)
    albedo = np.empty((len(dirs), 3))
    albedo[:] = BACKGROUND_BGR
    for k, p in enumerate(placed):
        m = idx == k
        if not m.any():
            continue
        fm = m & front
        if fm.any():
            albedo[fm] = p.obj.albedo(uv[fm])
        albedo[m & ~front] = BACKSIDE_DN
    radiance = albedo
    if illumination > 0:
        light = np.ones(len(dirs))
        for k, p in enumerate(placed):
            m = idx == k
            if not m.any():
                continue
            X = origin + s[m, None] * dirs[m]
            to_light = LIGHT_POS_L - X
            cos = np.abs(to_light @ p.R[:, 2]) / np.linalg.norm(to_light, axis=1)
            light[m] = 1 - illumination * (1 - cos)
        radiance = albedo * light[:, None]
    return radiance, albedo, idx


def _render_camera(
    table: RayTable, origin: NDArray, R_L_cam: NDArray, placed: list[_Placed], illumination: float
) -> NDArray[np.float32]:
    """(H, W, 3) float32 radiance of one camera (antialiased)."""
    h, w = table.n.shape[:2]
    nc = table.n.reshape(-1, 2)
    dirs = np.concatenate([nc, np.ones((len(nc), 1))], axis=1) @ R_L_cam.T
    radiance, albedo, idx = _shade(origin, dirs, placed, illumination)
    # a scalar signature per pixel; an edge pixel has a non-uniform 3x3 neighbourhood
    sig = (albedo @ np.array([1.0, 3.1, 7.3]) + 1e4 * idx).astype(np.float32).reshape(h, w)
    kernel = np.ones((3, 3), np.uint8)
    edge = cv2.dilate(sig, kernel) != cv2.erode(sig, kernel)
    rows, cols = np.nonzero(edge)
    out = radiance.reshape(h, w, 3)
    per = max(1, _CHUNK_SAMPLES // SUPERSAMPLES)
    for a in range(0, len(rows), per):
        r, c = rows[a : a + per], cols[a : a + per]
        sub = table.at(r, c, SAMPLE_OFFSETS).reshape(-1, 2)
        d = np.concatenate([sub, np.ones((len(sub), 1))], axis=1) @ R_L_cam.T
        rad, _, _ = _shade(origin, d, placed, illumination)
        out[r, c] = rad.reshape(len(r), SUPERSAMPLES, 3).mean(axis=1)
    return out.astype(np.float32)


def _visible(
    camera: Camera,
    origin: NDArray,
    px: NDArray,
    points_cam: NDArray,
    points_L: NDArray,
    placed: list[_Placed],
    k: int,
) -> NDArray[np.bool_]:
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
    if ok.any():
        d = points_L - origin
        p = placed[k]
        ok &= (d @ p.R)[:, 2] > 0  # the printed side faces this camera
        idx, _, _, _ = _cast(origin, d, placed, skip=k, s_max=1 - 1e-9)
        ok &= idx < 0
    return ok


def _truth(rig: StereoRig, placed: list[_Placed], origin_R: NDArray) -> dict[str, ObjectTruth]:
    out = {}
    for k, p in enumerate(placed):
        kp, ids = p.obj.keypoints()
        kp = np.asarray(kp, np.float64).reshape(-1, 2)
        P = np.concatenate([kp, np.zeros((len(kp), 1))], axis=1)
        XL = P @ p.R.T + p.t
        XR = XL @ rig.R.T + rig.T
        pl = project(XL, rig.left.K, rig.left.dist)
        pr = project(XR, rig.right.K, rig.right.dist)
        vl = _visible(rig.left, np.zeros(3), pl, XL, XL, placed, k)
        vr = _visible(rig.right, origin_R, pr, XR, XL, placed, k)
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


def render_pair(
    rig: StereoRig, scene, *, effects: Effects | None = None, seed: int = 0
) -> RenderedPair:
    """Render a stereo pair of a planar scene, with exact truth.

    ARGUMENTS
        rig: the true rig (``x_R = R @ x_L + T``, mm).
        scene: list of (object, Pose); objects are ChessboardTarget, CharucoTarget,
            DiscSheet, TexturedPlane (or anything with ``name``, ``extent_mm``,
            ``albedo(uv)`` and ``keypoints()``). Names must be unique.
        effects: image effects (default ``Effects()``); ``Effects.none()`` for
            perfect images.
        seed: non-negative integer seeding the sensor noise (deterministic output).

    RETURNED VALUE
        RenderedPair: ``.left``, ``.right`` (H, W, 3) uint8 BGR; ``.truth`` dict of
        ObjectTruth by object name.
    """
    if effects is None:
        effects = Effects()
    if int(seed) != seed or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    placed = _place(scene)
    origin_R = -rig.R.T @ rig.T  # right camera centre in L
    images = []
    for cam_i, (camera, origin, R_L_cam, gain) in enumerate(
        (
            (rig.left, np.zeros(3), np.eye(3), effects.gain_left),
            (rig.right, origin_R, rig.R.T, effects.gain_right),
        )
    ):
        table = ray_table(camera)
        radiance = _render_camera(table, origin, R_L_cam, placed, effects.illumination)
        vig = vignetting_factor(table.cos4, effects.vignetting) if effects.vignetting else None
        rng = np.random.default_rng([int(seed), cam_i])
        images.append(apply_effects(radiance, effects=effects, gain=gain, vignette=vig, rng=rng))
    return RenderedPair(
        left=images[0],
        right=images[1],
        truth=_truth(rig, placed, origin_R),
        seed=int(seed),
        effects=effects,
    )
