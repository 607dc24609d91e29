"""Planar scene objects and their poses.

Every object is a plane ``z = 0`` of its own frame (mm, axes as in
``stereodist.boards``: x right, y down, z into the plane, away from a camera that
faces it), with a rectangular extent and an albedo (BGR, in DN of a perfect
exposure) evaluated analytically or from a texture. A scene is a
``list[tuple[object, Pose]]``; ``Pose = (R_L_obj (3, 3), t_L_obj (3,))`` maps object
coordinates into the left camera frame L: ``x_L = R_L_obj @ x_obj + t_L_obj``.

SYNOPSIS
    >>> import numpy as np
    >>> from stereodist.boards import Chessboard
    >>> from stereodist.sim.scene import ChessboardTarget, pose_facing
    >>> target = ChessboardTarget(Chessboard(inner=(9, 6), square_mm=10.0))
    >>> R, t = pose_facing((0.0, 0.0, 150.0), anchor_obj=(50.0, 35.0))
    >>> (R @ np.array([50.0, 35.0, 0.0]) + t).tolist()
    [0.0, 0.0, 150.0]
    >>> target.albedo(np.array([[5.0, 5.0], [15.0, 5.0]])).tolist()   # black, white (grey DN)
    [25.0, 230.0]
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.boards import CharucoBoard, Chessboard
from stereodist.errors import InputError

Pose = tuple[np.ndarray, np.ndarray]
"""``(R_L_obj (3, 3), t_L_obj (3,))``: object-plane coordinates (mm) -> left camera frame."""

DARK_DN = 25.0  # printed black under the reference exposure
LIGHT_DN = 230.0  # white paper under the reference exposure
BACKSIDE_DN = 160.0  # the unprinted back of a sheet


def axis_rotation(axis: int, deg: float) -> NDArray[np.float64]:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def pose_facing(
    center_L: ArrayLike,
    *,
    tilt_x_deg: float = 0.0,
    tilt_y_deg: float = 0.0,
    roll_deg: float = 0.0,
    anchor_obj: ArrayLike = (0.0, 0.0),
) -> Pose:
    """A plane facing the left camera, its object point ``anchor_obj`` at ``center_L``.

    With all angles zero the plane is parallel to the left image plane (every point
    at depth ``center_L[2]``), object x along camera x and object y along camera y.
    ``R_L_obj = Ry(tilt_y) @ Rx(tilt_x) @ Rz(roll)``: the plane is first rolled in
    its own plane, then tilted about the camera's x axis (right-handed: a positive
    tilt_x brings the top edge closer), then about the camera's y axis (a positive
    tilt_y brings the right edge closer).

    ARGUMENTS
        center_L: (3,) mm, where the anchor lands in frame L.
        tilt_x_deg, tilt_y_deg, roll_deg: rotations in degrees.
        anchor_obj: (2,) object-plane point (mm) placed at ``center_L``.

    RETURNED VALUE
        ``(R_L_obj (3, 3), t_L_obj (3,))``.
    """
    c = np.asarray(center_L, np.float64).reshape(3)
    a = np.asarray(anchor_obj, np.float64).reshape(2)
    R = axis_rotation(1, tilt_y_deg) @ axis_rotation(0, tilt_x_deg) @ axis_rotation(2, roll_deg)
    t = c - R @ np.array([a[0], a[1], 0.0])
    return R, t


def check_pose(pose: Pose, what: str = "pose") -> Pose:
    """Validate and normalise a Pose; raise InputError naming ``what``."""
    try:
        R = np.asarray(pose[0], np.float64).reshape(3, 3)
        t = np.asarray(pose[1], np.float64).reshape(3)
    except (TypeError, ValueError, IndexError) as exc:
        raise InputError(f"{what}: expected (R (3,3), t (3,)), got {pose!r:.80}") from exc
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise InputError(f"{what}: contains NaN or infinity")
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InputError(f"{what}: R is not a rotation matrix")
    return R, t


class Texture:
    """Bilinear lookup in a (H, W, C) float32 texture covering [x0, x1] x [y0, y1] mm."""

    def __init__(self, image: NDArray, extent_mm: tuple[float, float, float, float]) -> None:
        img = np.asarray(image)
        if img.ndim == 2:
            img = img[:, :, None]
        if img.ndim != 3 or img.shape[2] not in (1, 3) or img.shape[0] < 2 or img.shape[1] < 2:
            raise InputError(f"texture: expected (H, W) or (H, W, 3), got shape {img.shape}")
        self.img = np.ascontiguousarray(img, dtype=np.float32)
        x0, y0, x1, y1 = extent_mm
        h, w = self.img.shape[:2]
        self.sx = w / (x1 - x0)
        self.sy = h / (y1 - y0)
        self.x0, self.y0 = x0, y0

    def __call__(self, uv: NDArray) -> NDArray[np.float32]:
        """(N, 2) mm -> (N,) for a one-channel texture, else (N, 3)."""
        from stereodist.sim.scene_kernels import bilinear  # (one compiled pass)

        uv = np.ascontiguousarray(uv, dtype=np.float64)
        out = bilinear(self.img, uv, float(self.x0), float(self.y0), float(self.sx), float(self.sy))
        return out[:, 0] if out.shape[1] == 1 else out


@dataclass(frozen=True, eq=False)
class ChessboardTarget:
    """A printed chessboard with a white border of ``margin_mm`` (default: one square).

    Albedo is analytic (square (0, 0) black, as in ``boards.Chessboard``). Keypoints:
    the inner corners in ``Chessboard.object_points()`` order, ids 0..N-1.
    """

    board: Chessboard
    _: KW_ONLY
    name: str = "board"
    margin_mm: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.board, Chessboard):
            raise InputError(
                f"ChessboardTarget needs a Chessboard, got {type(self.board).__name__}"
            )
        margin = self.board.square_mm if self.margin_mm is None else self.margin_mm
        object.__setattr__(self, "margin_mm", margin)
        if not margin >= 0:
            raise InputError(f"margin_mm must be >= 0, got {margin}")

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        w, h = self.board.size_mm
        assert self.margin_mm is not None  # set in __post_init__
        m = float(self.margin_mm)
        return -m, -m, w + m, h + m

    channels = 1  # grey: albedo returns (N,)

    def albedo(self, uv: NDArray) -> NDArray[np.float32]:
        """(N, 2) object coordinates (mm) -> (N,) grey albedo (DN)."""
        s = self.board.square_mm
        cols, rows = self.board.squares
        i = np.floor(uv[:, 0] / s)
        j = np.floor(uv[:, 1] / s)
        inside = (i >= 0) & (i < cols) & (j >= 0) & (j < rows)
        black = inside & ((i + j) % 2 == 0)
        return np.where(black, np.float32(DARK_DN), np.float32(LIGHT_DN))

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """(N, 2) keypoints in the object plane (mm) and their (N,) ids."""
        p = self.board.object_points()[:, :2]
        return p, np.arange(len(p))


@dataclass(frozen=True, eq=False)
class CharucoTarget:
    """A ChArUco board with a white border of ``margin_mm`` (default half a square).

    The albedo is analytic: squares by their grid cell, markers by their bit cells
    (a marker of side ``marker_mm`` centred in each white square, ``bits + 2`` cells
    across including its one-cell black border). Which squares are black and every
    marker's bits are read once from OpenCV's own drawing
    (``CharucoBoard.cv_board().generateImage`` at ``px_per_mm`` texels per mm, sampled
    at cell centres), so the board is OpenCV's, with exact edges. Keypoints: ChArUco
    corners by id.
    """

    board: CharucoBoard
    _: KW_ONLY
    name: str = "board"
    margin_mm: float | None = None
    px_per_mm: float = 20.0

    def __post_init__(self) -> None:
        if not isinstance(self.board, CharucoBoard):
            raise InputError(f"CharucoTarget needs a CharucoBoard, got {type(self.board).__name__}")
        margin = self.board.square_mm / 2 if self.margin_mm is None else self.margin_mm
        object.__setattr__(self, "margin_mm", margin)
        b = self.board
        cols, rows = b.squares
        s, mk = b.square_mm, b.marker_mm
        ppm = float(self.px_per_mm)
        size = (round(cols * s * ppm), round(rows * s * ppm))
        img = b.cv_board().generateImage(size, marginSize=0, borderBits=1)
        sx, sy = size[0] / (cols * s), size[1] / (rows * s)  # texels per mm

        def sample(u: NDArray, v: NDArray) -> NDArray:
            x = np.clip(np.floor(u * sx).astype(int), 0, size[0] - 1)
            y = np.clip(np.floor(v * sy).astype(int), 0, size[1] - 1)
            return img[y, x] > 127

        nb = int(b.cv_board().getDictionary().markerSize) + 2
        gap = (s - mk) / 2
        cell = mk / nb
        j, i = np.mgrid[0:rows, 0:cols]
        white = sample((i + 0.5 * gap / s) * s, (j + 0.5 * gap / s) * s)  # outside the marker
        cy, cx = np.mgrid[0:nb, 0:nb]
        u = i[:, :, None, None] * s + gap + (cx + 0.5) * cell
        v = j[:, :, None, None] * s + gap + (cy + 0.5) * cell
        bits = sample(u, v) & white[:, :, None, None]  # (rows, cols, nb, nb) True = white
        object.__setattr__(self, "_white", white)
        object.__setattr__(self, "_bits", bits)
        object.__setattr__(self, "_geom", (s, gap, cell, nb, cols, rows))
        m = float(margin)
        object.__setattr__(self, "_extent", (-m, -m, cols * s + m, rows * s + m))

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        return self._extent  # type: ignore[attr-defined]

    channels = 1  # grey: albedo returns (N,)

    def albedo(self, uv: NDArray) -> NDArray[np.float32]:
        """(N, 2) object coordinates (mm) -> (N,) grey albedo (DN)."""
        s, gap, cell, nb, cols, rows = self._geom  # type: ignore[attr-defined]
        fi = np.floor(uv[:, 0] / s)
        fj = np.floor(uv[:, 1] / s)
        inside = (fi >= 0) & (fi < cols) & (fj >= 0) & (fj < rows)
        i = np.where(inside, fi, 0).astype(np.intp)
        j = np.where(inside, fj, 0).astype(np.intp)
        lu = uv[:, 0] - i * s - gap
        lv = uv[:, 1] - j * s - gap
        cu = np.floor(lu / cell)
        cv = np.floor(lv / cell)
        in_marker = (cu >= 0) & (cu < nb) & (cv >= 0) & (cv < nb)
        cu = np.where(in_marker, cu, 0).astype(np.intp)
        cv = np.where(in_marker, cv, 0).astype(np.intp)
        light = self._white[j, i]  # type: ignore[attr-defined]
        light = np.where(in_marker & light, self._bits[j, i, cv, cu], light)  # type: ignore[attr-defined]
        light |= ~inside  # the white border
        return np.where(light, np.float32(LIGHT_DN), np.float32(DARK_DN))

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        p = self.board.object_points()[:, :2]
        return p, np.arange(len(p))


@dataclass(frozen=True, eq=False)
class DiscSheet:
    """Coloured discs printed on a sheet of paper.

    ARGUMENTS
        centres_mm: (N, 2) disc centres in the sheet frame (mm).
        radius_mm: disc radius (the seed's discs: 8 mm diameter).
        size_mm: (w, h) of the sheet, which spans [0, w] x [0, h]; default: the
            discs' bounding box plus 3 radii on each side.
        disc_bgr, paper_bgr: albedo colours (DN).

    Keypoints: the true disc centres (not the centre of their image ellipse).
    """

    centres_mm: NDArray[np.float64]
    _: KW_ONLY
    radius_mm: float = 4.0
    size_mm: tuple[float, float] | None = None
    disc_bgr: tuple[float, float, float] = (35.0, 35.0, 200.0)
    paper_bgr: tuple[float, float, float] = (230.0, 230.0, 230.0)
    name: str = "discs"

    def __post_init__(self) -> None:
        c = np.asarray(self.centres_mm, np.float64)
        if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] == 0:
            raise InputError(f"DiscSheet centres_mm: expected (N, 2), got {c.shape}")
        if not self.radius_mm > 0:
            raise InputError(f"DiscSheet radius_mm must be positive, got {self.radius_mm}")
        c.setflags(write=False)
        object.__setattr__(self, "centres_mm", c)
        if self.size_mm is None:
            m = 3 * self.radius_mm
            ext = (
                float(c[:, 0].min() - m),
                float(c[:, 1].min() - m),
                float(c[:, 0].max() + m),
                float(c[:, 1].max() + m),
            )
        else:
            w, h = (float(v) for v in self.size_mm)
            if not (w > 0 and h > 0):
                raise InputError(f"DiscSheet size_mm must be positive, got {self.size_mm}")
            ext = (0.0, 0.0, w, h)
        object.__setattr__(self, "_extent", ext)

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        return self._extent  # type: ignore[attr-defined]

    channels = 3

    def albedo(self, uv: NDArray) -> NDArray[np.float32]:
        """(N, 2) sheet coordinates (mm) -> (N, 3) BGR albedo (DN)."""
        out = np.empty((len(uv), 3), np.float32)
        out[:] = self.paper_bgr
        r2 = self.radius_mm**2
        for cx, cy in self.centres_mm:
            inside = (uv[:, 0] - cx) ** 2 + (uv[:, 1] - cy) ** 2 < r2
            out[inside] = self.disc_bgr
        return out

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        return np.array(self.centres_mm), np.arange(len(self.centres_mm))


@dataclass(frozen=True, eq=False)
class TexturedPlane:
    """A plane carrying an image (a marker, a label, a photo).

    ARGUMENTS
        texture: (H, W) or (H, W, 3) uint8 BGR; it covers [0, w] x [0, h] mm, texel
            (0, 0) at the top-left.
        size_mm: (w, h) physical size of the texture.
        keypoints_mm: optional (N, 2) points of interest in the plane (mm); their
            truth is reported like a board's corners.
        name: the object's name (key of the truth).
    """

    texture: NDArray[np.uint8]
    _: KW_ONLY
    size_mm: tuple[float, float]
    keypoints_mm: NDArray[np.float64] | None = None
    name: str = "plane"

    def __post_init__(self) -> None:
        w, h = (float(v) for v in self.size_mm)
        if not (w > 0 and h > 0):
            raise InputError(
                f"TexturedPlane {self.name!r}: size_mm must be positive, got {self.size_mm}"
            )
        tex = np.asarray(self.texture)
        if tex.dtype != np.uint8:
            raise InputError(f"TexturedPlane {self.name!r}: texture must be uint8, got {tex.dtype}")
        object.__setattr__(self, "_tex", Texture(tex, (0.0, 0.0, w, h)))
        if self.keypoints_mm is not None:
            k = np.asarray(self.keypoints_mm, np.float64).reshape(-1, 2)
            object.__setattr__(self, "keypoints_mm", k)

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        w, h = self.size_mm
        return 0.0, 0.0, float(w), float(h)

    @property
    def channels(self) -> int:
        """1 for a grey (H, W) texture (albedo (N,)), 3 for BGR (albedo (N, 3))."""
        return 1 if np.ndim(self.texture) == 2 else 3

    def albedo(self, uv: NDArray) -> NDArray[np.float32]:
        """(N, 2) plane coordinates (mm) -> (N,) or (N, 3) albedo (DN)."""
        return self._tex(uv)  # type: ignore[attr-defined]

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        if self.keypoints_mm is None:
            return np.zeros((0, 2)), np.zeros(0, np.int64)
        return np.array(self.keypoints_mm), np.arange(len(self.keypoints_mm))


@dataclass(frozen=True, eq=False)
class UniformPlane:
    """A plain card of one colour spanning [0, w] x [0, h] mm (an occluder: a hand, a
    finger). Its albedo is exactly constant, so only its outline is supersampled (a
    textured plane's bilinear lookup wobbles by an ulp and makes every pixel an edge).
    No keypoints."""

    size_mm: tuple[float, float]
    _: KW_ONLY
    bgr: tuple[float, float, float] = (55.0, 55.0, 55.0)
    name: str = "card"

    channels = 3

    def __post_init__(self) -> None:
        w, h = (float(v) for v in self.size_mm)
        if not (w > 0 and h > 0):
            raise InputError(f"UniformPlane {self.name!r}: size_mm must be positive")

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        return 0.0, 0.0, float(self.size_mm[0]), float(self.size_mm[1])

    def albedo(self, uv: NDArray) -> NDArray[np.float32]:
        out = np.empty((len(uv), 3), np.float32)
        out[:] = self.bgr
        return out

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        return np.zeros((0, 2)), np.zeros(0, np.int64)


def aruco_marker_plane(
    marker_id: int,
    *,
    size_mm: float,
    dictionary: str = "4x4_50",
    border_mm: float | None = None,
    px_per_mm: float = 20.0,
    name: str | None = None,
) -> TexturedPlane:
    """An ArUco marker printed with a white quiet zone, as a TexturedPlane.

    The marker's black square spans [b, b + size_mm]² where b = ``border_mm``
    (default a quarter of the marker); keypoints: its 4 corners (top-left,
    top-right, bottom-right, bottom-left, ArUco's order) and the centre.
    """
    from stereodist.boards import aruco_dictionary

    b = size_mm / 4 if border_mm is None else float(border_mm)
    n = round(size_mm * px_per_mm)
    m = round(b * px_per_mm)
    marker = cv2.aruco.generateImageMarker(aruco_dictionary(dictionary), int(marker_id), n)
    tex = cv2.copyMakeBorder(marker, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    tex = np.where(tex > 127, LIGHT_DN, DARK_DN).astype(np.uint8)
    side = (n + 2 * m) / px_per_mm
    s0, s1 = m / px_per_mm, (m + n) / px_per_mm
    kp = np.array([[s0, s0], [s1, s0], [s1, s1], [s0, s1], [(s0 + s1) / 2, (s0 + s1) / 2]])
    return TexturedPlane(
        tex, size_mm=(side, side), keypoints_mm=kp, name=name or f"marker:{marker_id}"
    )


def target_for_board(board: Chessboard | CharucoBoard, *, name: str = "board"):
    """The scene object that renders ``board`` (ChessboardTarget or CharucoTarget)."""
    if isinstance(board, Chessboard):
        return ChessboardTarget(board, name=name)
    if isinstance(board, CharucoBoard):
        return CharucoTarget(board, name=name)
    raise InputError(f"unknown board type {type(board).__name__}")
