"""View quality and coverage of a calibration capture, in numbers and in plain words.

Each detected board view is described the way ROS's ``camera_calibration`` does
(``calibrator.py``: ``get_parameters``), so users of that tool see familiar numbers:

- ``x``, ``y``: the board's mean corner position, normalised to [0, 1] after
  shrinking the image by half the board's size on each side (so a large board can
  still reach 0 and 1);
- ``size``: ``sqrt(board area / image area)``, the area of the quadrilateral of the
  four outer corners;
- ``skew``: ``min(1, 2 |90 deg - angle at the top-right outer corner|)`` in radians, how
  far the board is from being seen face-on.

plus ``sharpness`` (the detector's 1 / edge width, px^-1; below ~0.15 is heavy blur)
and whether the board was complete. Corners of partly visible boards (ChArUco) are
extended to the outer corners with a homography.

:func:`coverage_summary` turns the views of a capture into a JSON-ready dict with the
spread of each parameter, a per-camera coverage grid and a list of what is missing
("tilt the board more", "cover the left edge of the left camera", "closer views",
"farther views"). ``calibrate --json`` puts it under ``coverage``.

SYNOPSIS
    >>> import numpy as np
    >>> from stereodist.boards import Chessboard
    >>> board = Chessboard(inner=(9, 6), square_mm=10)
    >>> i, j = np.meshgrid(np.arange(9), np.arange(6))
    >>> corners = np.stack([200 + 30.0 * i.ravel(), 150 + 30.0 * j.ravel()], axis=1)
    >>> q = view_quality(corners, np.arange(54), board, (640, 480))
    >>> round(q.x, 3), round(q.y, 3), round(q.size, 3), q.skew
    (0.5, 0.448, 0.342, 0.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.boards import Board
from stereodist.errors import InputError

# Spans of (x, y, size, skew) that ROS's calibrator asks for before it calls a capture
# "good enough" (calibrator.py: param_ranges).
ROS_PARAM_RANGES = {"x": 0.7, "y": 0.7, "size": 0.4, "skew": 0.5}
BLUR_SHARPNESS = 0.15  # detector's 1/edge-width below this: heavy blur (detect.py)
GRID_SHAPE = (8, 6)  # coverage cells (cols, rows); 80 px cells at 640x480
MIN_PAIRS = 15
# Board sizes (ROS's size: sqrt(outline area / image area), outline through the outer
# inner corners). The seed's 10x7 x 10 mm board face-on at 10 cm with f = 350 px has
# size 0.40, at 22 cm 0.18: a capture should reach both ends of that range.
CLOSE_SIZE = 0.3
FAR_SIZE = 0.25


@dataclass(frozen=True)
class ViewQuality:
    """One board view in one camera. corners: (N, 2) px of the detected corners."""

    x: float
    y: float
    size: float
    skew: float
    sharpness: float
    complete: bool
    n_corners: int
    image_size: tuple[int, int]
    corners: NDArray[np.float64]

    def params(self) -> NDArray[np.float64]:
        """(4,) array (x, y, size, skew)."""
        return np.array([self.x, self.y, self.size, self.skew])

    def to_dict(self) -> dict[str, Any]:
        return {
            "x": self.x,
            "y": self.y,
            "size": self.size,
            "skew": self.skew,
            "sharpness": self.sharpness,
            "complete": self.complete,
            "n_corners": self.n_corners,
        }


@dataclass(frozen=True)
class PairQuality:
    """One stereo pair: the view in each camera, and its name."""

    left: ViewQuality
    right: ViewQuality
    name: str = ""

    @property
    def complete(self) -> bool:
        return self.left.complete and self.right.complete

    @property
    def sharpness(self) -> float:
        return min(self.left.sharpness, self.right.sharpness)

    def features(self) -> NDArray[np.float64]:
        """(8,) (x, y, size, skew) of the left then the right view."""
        return np.concatenate([self.left.params(), self.right.params()])


# ---------------------------------------------------------------------------------------
# per view


def outer_corners(corners: ArrayLike, ids: ArrayLike, board: Board) -> NDArray[np.float64]:
    """The board's four outer inner corners (up_left, up_right, down_right, down_left), (4, 2) px.

    Exact detections when the four are among ``ids``; otherwise extrapolated with the
    homography from the board plane to the image fitted to the detected corners.
    """
    c = np.asarray(corners, np.float64).reshape(-1, 2)
    ids = np.asarray(ids, np.int64).ravel()
    cols, rows = board.inner
    want = np.array([0, cols - 1, cols * rows - 1, cols * (rows - 1)])
    pos = {int(k): i for i, k in enumerate(ids)}
    if all(int(k) in pos for k in want):
        return c[[pos[int(k)] for k in want]]
    if c.shape[0] < 4:
        raise InputError(f"need at least 4 corners for a view's outline, got {c.shape[0]}")
    import cv2

    obj = board.object_points()[:, :2]
    H, _ = cv2.findHomography(obj[ids], c, 0)
    if H is None:
        raise InputError("corners are degenerate (collinear): no outline")
    p = np.hstack([obj[want], np.ones((4, 1))]) @ H.T
    return p[:, :2] / p[:, 2:3]


def quad_area(quad: ArrayLike) -> float:
    """Area (px^2) of a quadrilateral (4, 2) given in order, as ROS computes it (|p x q| / 2)."""
    ul, ur, dr, dl = np.asarray(quad, np.float64)
    a, b, c = ur - ul, dr - ur, dl - dr
    p, q = b + c, a + b
    return float(abs(p[0] * q[1] - p[1] * q[0]) / 2.0)


def quad_skew(quad: ArrayLike) -> float:
    """ROS's skew: ``min(1, 2 |pi/2 - angle(up_left, up_right, down_right)|)``."""
    ul, ur, dr, _ = np.asarray(quad, np.float64)
    ab, cb = ul - ur, dr - ur
    cosang = float(np.dot(ab, cb) / (np.linalg.norm(ab) * np.linalg.norm(cb)))
    return min(1.0, 2.0 * abs(math.pi / 2 - math.acos(max(-1.0, min(1.0, cosang)))))


def view_quality(
    corners: ArrayLike,
    ids: ArrayLike,
    board: Board,
    image_size: tuple[int, int],
    *,
    sharpness: float = float("nan"),
    complete: bool | None = None,
) -> ViewQuality:
    """(x, y, size, skew) of one view, as ROS camera_calibration computes them.

    ARGUMENTS
        corners: (N, 2) detected corners (px); ids: (N,) their board corner indices.
        board: the board; image_size: (width, height).
        sharpness: the detector's sharpness (1 / edge width, px^-1).
        complete: every corner found (default: N equals the board's corner count).
    """
    c = np.asarray(corners, np.float64).reshape(-1, 2)
    ids = np.asarray(ids, np.int64).ravel()
    if c.shape[0] != ids.size:
        raise InputError(f"{c.shape[0]} corners but {ids.size} ids")
    w, h = image_size
    quad = outer_corners(c, ids, board)
    area = quad_area(quad)
    border = math.sqrt(area)
    mx, my = c.mean(axis=0)
    x = min(1.0, max(0.0, (mx - border / 2) / (w - border))) if w > border else 0.5
    y = min(1.0, max(0.0, (my - border / 2) / (h - border))) if h > border else 0.5
    return ViewQuality(
        x=float(x),
        y=float(y),
        size=float(math.sqrt(area / (w * h))),
        skew=quad_skew(quad),
        sharpness=float(sharpness),
        complete=bool(ids.size == board.n_corners if complete is None else complete),
        n_corners=int(ids.size),
        image_size=(int(w), int(h)),
        corners=c,
    )


def from_detection(detection: Any, board: Board) -> ViewQuality:
    """:func:`view_quality` of a ``stereodist.calib.detect.Detection``."""
    return view_quality(
        detection.corners,
        detection.ids,
        board,
        tuple(detection.image_size),
        sharpness=float(detection.sharpness),
        complete=bool(detection.complete),
    )


def pair_quality(left: Any, right: Any, board: Board, *, name: str = "") -> PairQuality:
    """:class:`PairQuality` from a left and a right ``Detection``."""
    return PairQuality(from_detection(left, board), from_detection(right, board), name=name)


def as_pair_qualities(views: Sequence[Any], board: Board | None) -> list[PairQuality]:
    """:class:`PairQuality` of each item: PairQuality, (left, right) Detections or PairDetection.

    Items without both detections (skipped pairs) are left out.
    """
    out: list[PairQuality] = []
    for v in views:
        if isinstance(v, PairQuality):
            out.append(v)
            continue
        if board is None:
            raise InputError("coverage of detections needs the board")
        if isinstance(v, tuple) and len(v) == 2:
            out.append(pair_quality(v[0], v[1], board))
        elif getattr(v, "left", None) is not None and getattr(v, "right", None) is not None:
            names = getattr(v, "names", ("", ""))
            out.append(pair_quality(v.left, v.right, board, name=str(names[0])))
        # a PairDetection without both detections (a skipped pair) adds no coverage
    return out


# ---------------------------------------------------------------------------------------
# coverage


def coverage_grid(
    views: Sequence[ViewQuality], shape: tuple[int, int] = GRID_SHAPE
) -> NDArray[np.float64]:
    """Fraction of views with at least one corner in each image cell, (rows, cols).

    The cells split the image (width, height) into ``shape`` = (cols, rows) equal parts.
    """
    cols, rows = shape
    grid = np.zeros((rows, cols))
    if not views:
        return grid
    for v in views:
        w, h = v.image_size
        cx = np.clip(((v.corners[:, 0] + 0.5) / w * cols).astype(int), 0, cols - 1)
        cy = np.clip(((v.corners[:, 1] + 0.5) / h * rows).astype(int), 0, rows - 1)
        hit = np.zeros((rows, cols), bool)
        hit[cy, cx] = True
        grid += hit
    return grid / len(views)


def corner_density(
    views: Sequence[ViewQuality], shape: tuple[int, int] = (32, 24)
) -> NDArray[np.float64]:
    """Number of detected corners per image cell over all views, (rows, cols) (heat maps)."""
    cols, rows = shape
    grid = np.zeros((rows, cols))
    for v in views:
        w, h = v.image_size
        cx = np.clip(((v.corners[:, 0] + 0.5) / w * cols).astype(int), 0, cols - 1)
        cy = np.clip(((v.corners[:, 1] + 0.5) / h * rows).astype(int), 0, rows - 1)
        np.add.at(grid, (cy, cx), 1)
    return grid


def _edge_advice(grid: NDArray[np.float64], camera: str) -> list[str]:
    """Edges of the image that no (or almost no) view reached."""
    out = []
    edges = {
        "left": grid[:, 0],
        "right": grid[:, -1],
        "top": grid[0, :],
        "bottom": grid[-1, :],
    }
    for edge, cells in edges.items():
        # an edge counts as covered when some view put corners in most of its cells
        if (cells > 0).mean() < 0.5:
            out.append(f"cover the {edge} edge of the {camera} image")
    corners_ = {
        "top-left": grid[0, 0],
        "top-right": grid[0, -1],
        "bottom-left": grid[-1, 0],
        "bottom-right": grid[-1, -1],
    }
    missing_corners = [k for k, v in corners_.items() if v == 0]
    if missing_corners and len(out) == 0:
        out.append(f"reach the {', '.join(missing_corners)} corner(s) of the {camera} image")
    return out


def coverage_summary(
    views: Sequence[Any],
    *,
    board: Board | None = None,
    grid_shape: tuple[int, int] = GRID_SHAPE,
) -> dict[str, Any]:
    """What a capture covers and what is missing, JSON-ready.

    ARGUMENTS
        views: :class:`PairQuality` items, or ``(left, right)`` Detection tuples, or
            ``PairDetection`` objects (pairs without both detections are ignored).
        board: needed when ``views`` are detections.
        grid_shape: coverage cells (cols, rows).

    RETURNED VALUE
        ``{"pairs", "complete_pairs", "blurred_pairs", "ranges": {param: [min, max]},
        "progress": {param: 0..1 of ROS's wanted span}, "grid": {"left", "right":
        (rows x cols) fractions of views touching each cell}, "grid_shape",
        "missing": [plain-words advice], "notes": [limits that are not the user's
        fault], "ok": bool (nothing missing), "summary": str}``.
    """
    pairs = as_pair_qualities(views, board)
    n = len(pairs)
    out: dict[str, Any] = {"pairs": n, "grid_shape": list(grid_shape)}
    if n == 0:
        out.update(
            complete_pairs=0,
            blurred_pairs=0,
            ranges={},
            progress={},
            grid={},
            missing=["no board views: capture pairs with the whole board in both images"],
            notes=[],
            ok=False,
            summary="no board views",
        )
        return out
    names = ("x", "y", "size", "skew")
    feats = np.array([[*p.left.params()] for p in pairs] + [[*p.right.params()] for p in pairs])
    lo, hi = feats.min(axis=0), feats.max(axis=0)
    ranges = {k: [float(lo[i]), float(hi[i])] for i, k in enumerate(names)}
    progress = {
        k: float(min(1.0, (hi[i] - lo[i]) / ROS_PARAM_RANGES[k])) for i, k in enumerate(names)
    }
    grids = {
        "left": coverage_grid([p.left for p in pairs], grid_shape),
        "right": coverage_grid([p.right for p in pairs], grid_shape),
    }
    sharp = np.array([p.sharpness for p in pairs])
    blurred = int(np.sum(np.isfinite(sharp) & (sharp < BLUR_SHARPNESS)))
    missing: list[str] = []
    if n < MIN_PAIRS:
        missing.append(f"more views: {n} pairs, at least {MIN_PAIRS} recommended")
    if hi[3] < 0.3 or progress["skew"] < 0.6:
        missing.append(
            f"tilt the board more (largest skew {hi[3]:.2f}; tilt it ~30-45 deg "
            "towards each side and up/down)"
        )
    if hi[2] < CLOSE_SIZE:
        missing.append(
            f"closer views (largest board size {hi[2]:.2f} of the image; bring the board "
            f"close enough to cover about a third of the image, size >= {CLOSE_SIZE})"
        )
    if lo[2] > FAR_SIZE:
        missing.append(
            f"farther views (smallest board size {lo[2]:.2f} of the image; "
            f"aim for size <= {FAR_SIZE})"
        )
    elif progress["size"] < 0.5:
        missing.append("vary the distance more (closer and farther views)")
    notes: list[str] = []
    # a whole-board capture (chessboard; a stray view with a dropped corner does not
    # change that): its outer edges are out of reach, see below
    all_complete = sum(p.complete for p in pairs) >= 0.8 * n
    for cam, grid in grids.items():
        for advice in _edge_advice(grid, cam):
            outer = (cam == "left" and "left edge" in advice) or (
                cam == "right" and "right edge" in advice
            )
            if outer and all_complete:
                # A whole board at the outer edge of one camera is outside the other
                # camera's view: with whole-board stereo pairs this edge cannot be
                # covered. Say so instead of asking for the impossible.
                notes.append(
                    f"the outer ({cam}) edge of the {cam} image is not covered: a whole board "
                    "there is outside the other camera's view; a ChArUco board (usable when "
                    "partly out of view) covers it"
                )
            else:
                missing.append(advice)
    incomplete = n - sum(p.complete for p in pairs)
    if blurred:
        missing.append(f"hold the board still: {blurred} pair(s) are blurred")
    ok = not missing
    summary = "coverage is good" if ok else "missing: " + "; ".join(missing)
    out.update(
        complete_pairs=n - incomplete,
        blurred_pairs=blurred,
        ranges=ranges,
        progress=progress,
        grid={k: np.round(g, 3).tolist() for k, g in grids.items()},
        missing=missing,
        notes=notes,
        ok=ok,
        summary=summary,
    )
    return out
