"""Board corner detection that holds at close range.

At 10-22 cm the seed's board squares are only 15-35 px wide and the barrel
distortion is strongest at the edges. OpenCV's textbook recipe refines corners with
``cornerSubPix(winSize=(11, 11))``: a 23x23 px window that reaches the neighbouring
corners and pulls the refined position towards them (docs/calibration.md shows the
~5 % focal-length error this causes). Here the refinement window is adapted to each
corner's distance to its nearest neighbour (half-window ``≈ 0.35 × distance``), and a
refined corner that moved too far from its initial estimate is refined again with a
smaller window or dropped.

Corner order is canonical: corner ``k`` of a chessboard is always the board's inner
corner (i, j) = (k % cols, k // cols) of :meth:`stereodist.boards.Chessboard.object_points`
(square (0, 0) black), whatever order OpenCV returned (it may return the grid rotated
by 180°, and the left and right images of a pair may differ). For a board that is
symmetric under a 180° rotation (both square counts odd) the colour cannot tell the
two orders apart; the order whose first corner is nearer the image's top-left is
taken, which is the same in both images of a stereo pair.

:func:`detect_pairs` runs :func:`detect_board` on both images of many pairs (in worker
processes) and gives each pair's :class:`PairDetection`, with the reason when a pair
cannot be used (no board, too few corners, sizes differ).

SYNOPSIS
    >>> import numpy as np
    >>> from stereodist.boards import Chessboard
    >>> det = detect_board(np.full((480, 640), 128, np.uint8), Chessboard((9, 6), 10.0))
    Traceback (most recent call last):
    ...
    stereodist.errors.BoardNotFoundError: no board in image (chessboard 9x6 inner corners, 10 mm squares)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.boards import Board, CharucoBoard, Chessboard
from stereodist.calib.rejection import Rejection, RejectKind
from stereodist.errors import BoardNotFoundError, InputError

# cornerSubPix's winSize is a HALF-window: winSize=(w, w) searches (2w+1)x(2w+1) px.
# Refinement half-window as a fraction of the distance to the nearest neighbouring
# corner. 0.35 keeps the (2w+1)-px window well inside the four squares around the
# corner (a neighbour is at distance 1.0) while still covering ~2 px of edge on each
# side for 15-px squares. Measured in docs/calibration.md.
WINDOW_FRACTION = 0.35
MIN_HALF_WINDOW = 2
MAX_HALF_WINDOW = 11
# A refined corner further than this fraction of its neighbour distance from the
# detector's estimate is taken as having jumped (onto an edge or a neighbour).
MAX_SHIFT_FRACTION = 0.2
# A corner further than this fraction of its neighbour distance from the local
# homography of its grid neighbours is dropped (see grid_consistency).
MAX_GRID_OFFSET_FRACTION = 0.1
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-3)
# Fewest ChArUco corners accepted in one image (a homography needs 4; 6 leaves
# some redundancy for a pose).
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class Detection:
    """Corners of one board in one image.

    corners: (N, 2) subpixel positions (x, y) in px, ``corners[k]`` is board corner
        ``ids[k]``. ids: (N,) int indices into ``board.object_points()``.
    image_size: (width, height) of the image.
    complete: every corner of the board was found.
    sharpness: 1 / edge width (px⁻¹): higher is sharper; a focused camera gives
        0.3-0.6, heavy blur below 0.15.
    edge_width_px: median black-to-white edge width (contrast / steepest slope, px).
    half_window: (N,) cornerSubPix half-window used per corner (px).
    dropped: number of corners dropped because their refinement jumped.
    """

    corners: NDArray[np.float64]
    ids: NDArray[np.int64]
    image_size: tuple[int, int]
    complete: bool
    sharpness: float
    edge_width_px: float = float("nan")
    half_window: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    dropped: int = 0

    @property
    def n(self) -> int:
        return int(self.ids.size)

    def object_points(self, board: Board) -> NDArray[np.float64]:
        """(N, 3) board-frame points (mm) of the detected corners."""
        return board.object_points()[self.ids]


def _gray(image: NDArray) -> NDArray[np.uint8]:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim != 2:
        raise InputError(f"expected an (H, W) or (H, W, 3) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise InputError(f"expected a uint8 image, got {img.dtype}")
    return np.ascontiguousarray(img)


# -- canonical order -------------------------------------------------------------------
def _grid_orders(cols: int, rows: int) -> list[NDArray[np.int64]]:
    """Index permutations of a cols x rows grid: identity, 180°, and the two mirrors."""
    idx = np.arange(cols * rows).reshape(rows, cols)
    return [idx.ravel(), idx[::-1, ::-1].ravel(), idx[:, ::-1].ravel(), idx[::-1, :].ravel()]


def _square_mean(gray: NDArray[np.uint8], quad: NDArray[np.float64]) -> float:
    """Mean intensity of a small patch at the centre of a quadrilateral of 4 corners."""
    c = quad.mean(axis=0)
    r = max(1.0, 0.15 * float(np.min(np.linalg.norm(quad - c, axis=1))))
    x0, y0 = round(c[0] - r), round(c[1] - r)
    x1, y1 = round(c[0] + r) + 1, round(c[1] + r) + 1
    h, w = gray.shape
    patch = gray[max(0, y0) : min(h, y1), max(0, x0) : min(w, x1)]
    return float(patch.mean()) if patch.size else float("nan")


def canonical_order(
    gray: NDArray[np.uint8], corners: NDArray[np.float64], inner: tuple[int, int]
) -> NDArray[np.float64]:
    """Reorder a full chessboard detection into the board's own corner order.

    ARGUMENTS
        gray: (H, W) image; corners: (cols*rows, 2) in OpenCV's (row-major) order;
        inner: (cols, rows).

    RETURNED VALUE
        (cols*rows, 2): corner k is inner corner (k % cols, k // cols), square (1, 1)
        (between the first four corners) is black, and the grid has the board's
        handedness as seen from the front.
    """
    cols, rows = inner
    cands = []
    for perm in _grid_orders(cols, rows):
        c = corners[perm].reshape(rows, cols, 2)
        # board x along columns, y along rows; seen from the front (z into the board,
        # away from the camera) the image shows them with the image's own handedness.
        ex, ey = c[0, 1] - c[0, 0], c[1, 0] - c[0, 0]
        if ex[0] * ey[1] - ex[1] * ey[0] > 0:
            cands.append(c)
    if not cands:  # degenerate geometry: keep OpenCV's order
        return corners
    symmetric = (cols + 1) % 2 == 1 and (rows + 1) % 2 == 1
    if symmetric:
        # colour cannot separate the 180° pair: take the one whose first corner is
        # nearest the image's top-left.
        return min(cands, key=lambda c: float(c[0, 0].sum())).reshape(-1, 2)

    def contrast(c: NDArray[np.float64]) -> float:
        dark = _square_mean(gray, np.array([c[0, 0], c[0, 1], c[1, 1], c[1, 0]]))
        if cols >= 3:  # square (2, 1) is white
            light = _square_mean(gray, np.array([c[0, 1], c[0, 2], c[1, 2], c[1, 1]]))
        else:  # square (1, 2) is white
            light = _square_mean(gray, np.array([c[1, 0], c[1, 1], c[2, 1], c[2, 0]]))
        return light - dark  # square (1, 1) is black

    return max(cands, key=contrast).reshape(-1, 2)


# -- refinement -----------------------------------------------------------------------
def _grid_neighbour_distance(
    corners: NDArray[np.float64], ids: NDArray[np.int64], cols: int
) -> NDArray[np.float64]:
    """Distance of each corner to its nearest detected grid neighbour (4-neighbourhood)."""
    pos = {int(i): k for k, i in enumerate(ids)}
    out = np.full(len(ids), np.inf)
    for k, i in enumerate(ids):
        r, c = divmod(int(i), cols)
        for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            rr, cc = r + dr, c + dc
            if 0 <= cc < cols and rr >= 0:
                j = pos.get(rr * cols + cc)
                if j is not None:
                    out[k] = min(out[k], float(np.linalg.norm(corners[j] - corners[k])))
    if np.any(~np.isfinite(out)) and len(corners) > 1:  # isolated corner: any neighbour
        d = np.linalg.norm(corners[:, None] - corners[None], axis=2)
        np.fill_diagonal(d, np.inf)
        bad = ~np.isfinite(out)
        out[bad] = d[bad].min(axis=1)
    return out


def refine_corners(
    gray: NDArray[np.uint8],
    corners: NDArray[np.float64],
    neighbour_px: NDArray[np.float64],
    *,
    fraction: float = WINDOW_FRACTION,
    fixed_half_window: int | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]:
    """Subpixel refinement with a window adapted to each corner's neighbour distance.

    ARGUMENTS
        gray: (H, W) uint8 image. corners: (N, 2) initial estimates (px).
        neighbour_px: (N,) distance of each corner to its nearest neighbouring corner.
        fraction: half-window as a fraction of ``neighbour_px``.
        fixed_half_window: use this half-window for every corner instead (11 for
            OpenCV's textbook ``winSize=(11, 11)``, a 23x23 px window), without the
            jump check's retry.

    RETURNED VALUE
        refined (N, 2), half_window (N,) used, ok (N,) False where the refinement
        jumped by more than ``MAX_SHIFT_FRACTION`` of the neighbour distance even
        with the smallest window.
    """
    corners = np.asarray(corners, np.float64).reshape(-1, 2)
    n = len(corners)
    if fixed_half_window is not None:
        hw = np.full(n, int(fixed_half_window), np.int64)
    else:
        hw = np.clip(np.floor(fraction * neighbour_px), MIN_HALF_WINDOW, MAX_HALF_WINDOW)
        hw = hw.astype(np.int64)
    refined = corners.copy()
    ok = np.ones(n, bool)
    todo = np.arange(n)
    while todo.size:
        for w in np.unique(hw[todo]):
            sel = todo[hw[todo] == w]
            pts = corners[sel].astype(np.float32).reshape(-1, 1, 2)
            out = cv2.cornerSubPix(gray, pts, (int(w), int(w)), (-1, -1), SUBPIX_CRITERIA)
            refined[sel] = np.asarray(out, np.float64).reshape(-1, 2)
        if fixed_half_window is not None:
            break
        shift = np.linalg.norm(refined[todo] - corners[todo], axis=1)
        jumped = todo[shift > MAX_SHIFT_FRACTION * neighbour_px[todo]]
        retry = jumped[hw[jumped] > MIN_HALF_WINDOW]
        ok[jumped[hw[jumped] <= MIN_HALF_WINDOW]] = False
        hw[retry] = np.maximum(MIN_HALF_WINDOW, hw[retry] * 2 // 3)
        todo = retry
    return refined, hw, ok


def grid_consistency(
    corners: NDArray[np.float64], ids: NDArray[np.int64], cols: int, *, reach: int = 2
) -> NDArray[np.float64]:
    """Distance (px) of each corner from where its grid neighbours put it.

    For each corner a homography is fitted (least squares) to the detected corners
    within ``reach`` grid steps (itself excluded) and evaluated at the corner's grid
    position. Over a 5x5 neighbourhood a homography follows the lens distortion to a
    small fraction of a square, so a large distance means the detector or the
    refinement put this corner on the wrong spot. NaN where fewer than 6 neighbours.

    corners: (N, 2); ids: (N,) grid ids (row-major, ``cols`` per row). Returns (N,).
    """
    rc = np.stack(np.divmod(np.asarray(ids), cols), axis=1).astype(np.float64)  # (row, col)
    out = np.full(len(ids), np.nan)
    for k in range(len(ids)):
        d = np.abs(rc - rc[k]).max(axis=1)
        sel = (d <= reach) & (d > 0)
        if sel.sum() < 6:
            continue
        src = rc[sel][:, ::-1].astype(np.float32)  # (col, row) as (x, y)
        H, _ = cv2.findHomography(src, corners[sel].astype(np.float32), 0)
        if H is None:
            continue
        p = H @ np.array([rc[k, 1], rc[k, 0], 1.0])
        out[k] = float(np.linalg.norm(p[:2] / p[2] - corners[k]))
    return out


# -- sharpness ------------------------------------------------------------------------
def edge_width(
    gray: NDArray[np.uint8], corners: NDArray[np.float64], ids: NDArray[np.int64], cols: int
) -> float:
    """Median width (px) of the black/white edges between adjacent corners.

    The intensity profile across each edge's midpoint (perpendicular to the edge,
    ±0.3 of the corner spacing) gives ``(max - min) / steepest slope``; for a Gaussian
    blur of σ px this is ``σ·sqrt(2π) ≈ 2.5σ`` (plus the pixel's own width).
    """
    pos = {int(i): k for k, i in enumerate(ids)}
    mid_list: list[NDArray] = []
    normal_list: list[NDArray] = []
    length_list: list[float] = []
    for k, i in enumerate(ids):
        r, c = divmod(int(i), cols)
        for rr, cc in ((r, c + 1), (r + 1, c)):
            if cc >= cols:
                continue
            j = pos.get(rr * cols + cc)
            if j is None:
                continue
            a, b = corners[k], corners[j]
            d = b - a
            L = float(np.linalg.norm(d))
            if L < 4:
                continue
            mid_list.append((a + b) / 2)
            normal_list.append(np.array([-d[1], d[0]]) / L)
            length_list.append(L)
    if not mid_list:
        return float("nan")
    mids, normals, lengths = np.array(mid_list), np.array(normal_list), np.array(length_list)
    t = np.linspace(-0.3, 0.3, 25)  # in units of the corner spacing
    xy = mids[:, None, :] + (t[None, :, None] * lengths[:, None, None]) * normals[:, None, :]
    prof = cv2.remap(
        gray.astype(np.float32),
        xy[..., 0].astype(np.float32),
        xy[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    step = (t[1] - t[0]) * lengths
    slope = np.abs(np.diff(prof, axis=1)).max(axis=1) / step
    contrast = prof.max(axis=1) - prof.min(axis=1)
    good = (slope > 0) & (contrast > 10)
    if not np.any(good):
        return float("nan")
    return float(np.median(contrast[good] / slope[good]))


# -- detectors ------------------------------------------------------------------------
def _find_chessboard(gray: NDArray[np.uint8], inner: tuple[int, int]) -> NDArray | None:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(gray, inner, flags=flags)
    if found:
        return np.asarray(corners, np.float64).reshape(-1, 2)
    # The sector-based detector copes better with strong distortion and blur and fails
    # fast (~60 ms) on a frame without a board.
    found, corners = cv2.findChessboardCornersSB(gray, inner, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
    if found:
        return np.asarray(corners, np.float64).reshape(-1, 2)
    return None


def detect_board(
    image: NDArray,
    board: Board,
    *,
    window_fraction: float = WINDOW_FRACTION,
    fixed_half_window: int | None = None,
    min_corners: int | None = None,
) -> Detection:
    """Detect a chessboard or ChArUco board with close-range subpixel refinement.

    ARGUMENTS
        image: (H, W) or (H, W, 3) BGR uint8.
        board: :class:`~stereodist.boards.Chessboard` or
            :class:`~stereodist.boards.CharucoBoard`.
        window_fraction: refinement half-window / nearest-neighbour distance.
        fixed_half_window: refine every corner with this half-window instead (the
            textbook ``winSize=(11, 11)`` is 11: a 23x23 px window; for comparisons).
        min_corners: fewest corners accepted (default: all for a chessboard,
            ``MIN_CHARUCO_CORNERS`` for ChArUco).

    RETURNED VALUE
        :class:`Detection` with corners in the board's canonical order.

    RAISES
        BoardNotFoundError: no board, or fewer than ``min_corners`` usable corners
        (the message says how many of how many).
    """
    gray = _gray(image)
    h, w = gray.shape
    if isinstance(board, Chessboard):
        cols = board.inner[0]
        raw = _find_chessboard(gray, board.inner)
        if raw is None:
            raise BoardNotFoundError(f"no board in image ({board.describe()})")
        raw = canonical_order(gray, raw, board.inner)
        ids = np.arange(board.n_corners, dtype=np.int64)
        # the detector found every corner; a few may be dropped by the checks below
        need = int(np.ceil(0.75 * board.n_corners)) if min_corners is None else min_corners
    elif isinstance(board, CharucoBoard):
        cols = board.inner[0]
        detector = _charuco_detector(board)
        ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
        if ch_ids is None or len(ch_ids) == 0:
            raise BoardNotFoundError(f"no board in image ({board.describe()})")
        raw = np.asarray(ch_corners, np.float64).reshape(-1, 2)
        ids = np.asarray(ch_ids, np.int64).ravel()
        order = np.argsort(ids)
        raw, ids = raw[order], ids[order]
        need = MIN_CHARUCO_CORNERS if min_corners is None else min_corners
    else:
        raise InputError(f"unknown board type {type(board).__name__}")
    nd = _grid_neighbour_distance(raw, ids, cols)
    fraction = window_fraction
    if isinstance(board, CharucoBoard):
        # the markers start (square - marker)/2 from each corner (diagonally): keep
        # the window inside that margin so marker edges do not bias the corner
        margin = (board.square_mm - board.marker_mm) / 2 / board.square_mm
        fraction = min(fraction, 0.9 * margin)
    refined, hw, ok = refine_corners(
        gray, raw, nd, fraction=fraction, fixed_half_window=fixed_half_window
    )
    inside = (
        (refined[:, 0] >= -0.5)
        & (refined[:, 0] <= w - 0.5)
        & (refined[:, 1] >= -0.5)
        & (refined[:, 1] <= h - 0.5)
    )
    ok &= inside
    # a corner its neighbours do not agree with (the detector's estimate was off, as
    # happens on strongly foreshortened 5-px squares) is dropped
    off = grid_consistency(refined, ids, cols)
    ok &= ~(off > MAX_GRID_OFFSET_FRACTION * nd)
    dropped = int((~ok).sum())
    refined, ids, hw = refined[ok], ids[ok], hw[ok]
    if ids.size < need:
        raise BoardNotFoundError(f"only {ids.size}/{board.n_corners} corners")
    if ids.size < 4:
        raise BoardNotFoundError(f"only {ids.size}/{board.n_corners} corners")
    ew = edge_width(gray, refined, ids, cols)
    return Detection(
        corners=refined,
        ids=ids,
        image_size=(w, h),
        complete=ids.size == board.n_corners,
        sharpness=float(1.0 / ew) if np.isfinite(ew) and ew > 0 else 0.0,
        edge_width_px=ew,
        half_window=hw,
        dropped=dropped,
    )


_DETECTORS: dict[CharucoBoard, object] = {}


def _charuco_detector(board: CharucoBoard):
    det = _DETECTORS.get(board)
    if det is None:
        params = cv2.aruco.CharucoParameters()
        # markers near the image border at close range are often cut: let the board's
        # geometry predict and refine the missing markers.
        params.tryRefineMarkers = True
        det = cv2.aruco.CharucoDetector(board.cv_board(), params)
        _DETECTORS[board] = det
    return det


# -- pairs of images ------------------------------------------------------------------
# Fewest corners seen in both images for a pair to count.
MIN_COMMON_CORNERS = 8


@dataclass(frozen=True)
class PairDetection:
    """Outcome of detecting the board in one pair."""

    index: int
    names: tuple[str, str]
    left: Detection | None
    right: Detection | None
    image_size: tuple[int, int] | None
    reason: Rejection | None = None

    @property
    def ok(self) -> bool:
        return self.reason is None


def _read(path: str) -> NDArray[np.uint8]:
    if not Path(path).is_file():
        raise InputError(f"image not found: {path}")
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"cannot read image {path} (not an image or corrupt)")
    return img


def _detect_one(
    index: int, left: Any, right: Any, names: tuple[str, str], board: Board, kw: dict
) -> PairDetection:
    if isinstance(left, str):
        left, right = _read(left), _read(right)
    sl, sr = (left.shape[1], left.shape[0]), (right.shape[1], right.shape[0])
    if sl != sr:
        return PairDetection(
            index,
            names,
            None,
            None,
            None,
            Rejection(RejectKind.SIZE_MISMATCH, f"image size differs: left {sl}, right {sr}"),
        )
    dets: list[Detection | None] = []
    for side, img in (("left", left), ("right", right)):
        try:
            dets.append(detect_board(img, board, **kw))
        except BoardNotFoundError as exc:
            msg = str(exc)
            if msg.startswith("no board"):
                why = Rejection(RejectKind.NO_BOARD, f"no board in {side} image")
            else:
                why = Rejection(RejectKind.TOO_FEW_CORNERS, f"{msg} in {side} image")
            return PairDetection(index, names, None, None, sl, why)
    dl, dr = dets
    assert dl is not None and dr is not None
    common = np.intersect1d(dl.ids, dr.ids)
    if common.size < MIN_COMMON_CORNERS:
        return PairDetection(
            index,
            names,
            dl,
            dr,
            sl,
            Rejection(
                RejectKind.TOO_FEW_CORNERS, f"only {common.size} corners seen in both images"
            ),
        )
    return PairDetection(index, names, dl, dr, sl)


def _worker_init() -> None:
    cv2.setNumThreads(1)


def _detect_star(args: tuple) -> PairDetection:
    return _detect_one(*args)


def detect_pairs(
    lefts: Sequence[Any],
    rights: Sequence[Any],
    board: Board,
    *,
    names: Sequence[tuple[str, str]] | None = None,
    progress: bool | Callable[[int, int], None] = False,
    workers: int = 2,
    detect_kw: dict | None = None,
) -> list[PairDetection]:
    """Detect the board in every pair (images or file paths), in ``workers`` processes.

    ARGUMENTS
        lefts, rights: equally long sequences of (H, W[, 3]) uint8 images or paths.
        board: the board. names: (left, right) name of each pair (default indices).
        progress: True for a tqdm bar on stderr, or a callback ``(done, total)``.
        workers: processes (1 = in this process).
        detect_kw: options passed to :func:`~stereodist.calib.detect.detect_board`.

    RETURNED VALUE
        one :class:`PairDetection` per pair, in input order.

    RAISES
        InputError: a file is missing or unreadable, or the counts differ.
    """
    if len(lefts) != len(rights):
        raise InputError(f"{len(lefts)} left images but {len(rights)} right images")
    n = len(lefts)
    if names is None:
        names = [(f"left[{i}]", f"right[{i}]") for i in range(n)]
    lefts = [str(p) if isinstance(p, Path) else p for p in lefts]
    rights = [str(p) if isinstance(p, Path) else p for p in rights]
    jobs = [(i, lefts[i], rights[i], tuple(names[i]), board, detect_kw or {}) for i in range(n)]
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="detecting", unit="pair", leave=False)

    def tick(done: int) -> None:
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(done, n)

    out: list[PairDetection] = []
    try:
        if workers <= 1 or n < 4:
            for j in jobs:
                out.append(_detect_star(j))
                tick(len(out))
        else:
            import multiprocessing as mp

            ctx = mp.get_context("forkserver")
            # the server imports OpenCV and this module once; workers fork from it
            ctx.set_forkserver_preload(["stereodist.calib.detect"])
            with ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_worker_init
            ) as ex:
                for r in ex.map(_detect_star, jobs, chunksize=1):
                    out.append(r)
                    tick(len(out))
    finally:
        if bar is not None:
            bar.close()
    return out
