"""ArUco marker targets: the marker centre, or a point at a fixed offset from it.

Detection uses OpenCV's ``cv2.aruco.ArucoDetector`` with sub-pixel corner refinement
(``CORNER_REFINE_SUBPIX``) on the raw image, in a small region of interest around the
marker's last corners when it was seen on the previous pair, else in the whole image.

Geometry, in each view:
- the four corners are rectified (sparse, no image remap);
- the marker centre is the intersection of the corner diagonals *in the rectified
  image*, a pinhole image of the marker plane, where the intersection is the exact image
  of the square's centre (the mean of the corners is not: perspective shifts it);
- the centre is triangulated like any other point.

With an offset ``(dx, dy, dz)`` mm (``marker:ID@dx,dy,dz``), the four corners are
triangulated too, the marker frame is fitted to them (Kabsch, on the ideal square of
the measured size), and the target point is ``centre + R_L_marker @ offset``. The
marker frame follows ``stereodist.boards``: x along the top edge (corner 0 -> 1),
y down the left edge (corner 0 -> 3), z = x × y, into the marker.

σ of an offset point (:func:`offset_point`): the whole computation (rectification,
diagonals' intersection, triangulation, Kabsch fit, ``centre + R @ offset``) is
differentiated with respect to the 16 raw corner coordinates (central differences,
one batched evaluation), so the covariance holds the centre's error *and* the marker
frame's angular error times the lever arm, with their correlation, for independent
corner noise of σ :data:`CORNER_SIGMA_PX`. The symmetric inward shift of the corners
(the bulk of their error, a bias) neither moves the centre nor turns the frame; the
σ is that of the random part.

SYNOPSIS
    >>> import cv2, numpy as np
    >>> d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    >>> img = np.full((480, 640), 255, np.uint8)
    >>> img[100:300, 200:400] = cv2.aruco.generateImageMarker(d, 7, 200)
    >>> det = MarkerDetector("DICT_4X4_50")
    >>> det.detect(img, 7).round(1).tolist()   # corners (4, 2), pixel centres at integers
    [[199.6, 99.6], [399.4, 99.6], [399.4, 299.4], [199.6, 299.4]]
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.jit import warm
from stereodist.targets.base import ImageNeeds, Observation, register
from stereodist.targets.markers_kernels import (
    diagonal_intersections_k,
    four_crossings_k,
    marker_checks_k,
)

if TYPE_CHECKING:
    from stereodist.geometry.sparse_stereo import SparseStereo

# Sub-pixel corner window relative to the marker's module (bit) size. OpenCV's default
# (0.3) leaves ~0.5 px RMS corner errors (up to 1.7 px) on simulated 16 mm markers at
# 15-17 cm (6 px modules); 0.7 gives 0.24 px RMS, max 0.32 px, mostly a symmetric
# inward shift that cancels in the centre (centre RMS 0.035 px).
CORNER_WINDOW_REL = 0.7
# 1-σ of the marker centre (diagonal intersection) per axis (px), from the same
# measurement; tests/targets/test_markers.py checks centre errors against it.
CENTRE_SIGMA_PX = 0.05
# 1-σ (px per axis) of the *random* part of a corner's position, the part that turns
# the fitted marker frame (the symmetric inward shift only scales the square). From
# the rotation errors of the fitted frames on simulated renders
# (tests/targets/test_markers.py checks offset-point errors against the σ it gives).
CORNER_SIGMA_PX = 0.05
CORNER_COMMON_SIGMA_PX = 0.08
_FD_STEP_PX = 0.01  # central-difference step for the corner Jacobian (px)
# Tracking (MarkerDetector.track): largest difference between one corner's move from
# its constant-velocity prediction and the four corners' mean move (px). The
# benchmark's moving markers leave at most 0.29 px (95 % below 0.21 px: the
# prediction is off by the acceleration, turns and scale changes move corners
# relative to each other; a turn of 1° per pair moves a corner 25 px from the centre
# by 0.44 px); more is a doubt: the marker is detected instead.
MAX_CORNER_DEVIATION_PX = 0.5


def diagonal_intersection(corners: ArrayLike) -> NDArray[np.float64]:
    """Intersection of the diagonals (c0, c2) and (c1, c3) of (..., 4, 2) quads -> (..., 2)
    (NaN where they are parallel).

    >>> diagonal_intersection(np.array([[0.0, 0], [4, 0], [4, 2], [0, 2]])).tolist()
    [2.0, 1.0]
    """
    if isinstance(corners, np.ndarray) and corners.shape == (4, 2):
        # one quad: the same arithmetic on Python floats, bit-identical to the kernel
        # and cheaper than any call on 8 numbers (~2 us; a kernel call costs ~1.7 us)
        (x0, y0), (x1, y1), (x2, y2), (x3, y3) = corners.tolist()
        d1x, d1y, d2x, d2y = x2 - x0, y2 - y0, x3 - x1, y3 - y1
        ex, ey = x1 - x0, y1 - y0
        den = d1x * d2y - d1y * d2x
        t = (ex * d2y - ey * d2x) / den if den != 0.0 else math.nan
        return np.array([x0 + t * d1x, y0 + t * d1y])
    c = np.ascontiguousarray(corners, np.float64)
    if c.shape[-2:] != (4, 2):
        raise InputError(f"diagonal_intersection: expected (..., 4, 2) corners, got {c.shape}")
    return diagonal_intersections_k(c.reshape(-1, 4, 2)).reshape((*c.shape[:-2], 2))


def fit_marker_frame(
    corners_L: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Pose of a square from its (4, 3) corners in frame L (TL, TR, BR, BL order).

    RETURNED VALUE
        ``(R_L_marker (3, 3), centre_L (3,), side_mm)``: the rotation whose columns
        are the marker's x (top edge), y (left edge, downwards) and z = x × y axes,
        fitted by Kabsch to the ideal square of side ``side_mm`` (the mean edge).
    """
    X = np.asarray(corners_L, np.float64).reshape(1, 4, 3)
    R, c, side = _fit_frames(X)
    return R[0], c[0], float(side[0])


_NEXT = [1, 2, 3, 0]
_SQUARE = 0.5 * np.array([[-1.0, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])


def _fit_frames(
    X: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`fit_marker_frame` on (N, 4, 3) corner sets at once -> (N, 3, 3), (N, 3), (N,)."""
    e = X[:, _NEXT] - X
    side = 0.25 * np.sqrt(np.einsum("nkj,nkj->nk", e, e)).sum(axis=1)
    c = 0.25 * X.sum(axis=1)
    # H = model.T @ (X - c) with model = side * _SQUARE
    H = side[:, None, None] * np.einsum("ki,nkj->nij", _SQUARE, X - c[:, None, :])
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, 1, 2)
    Ut = np.swapaxes(U, 1, 2)
    d = np.sign(np.linalg.det(V @ Ut))
    V[:, :, 2] *= d[:, None]
    return V @ Ut, c, side


def offset_point(
    stereo: SparseStereo,
    corners_left: ArrayLike,
    corners_right: ArrayLike,
    offset_mm: ArrayLike,
    *,
    corner_sigma_px: float = CORNER_SIGMA_PX,
    common_sigma_px: float = CORNER_COMMON_SIGMA_PX,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """The point at ``offset_mm`` in a marker's frame, with its covariance.

    SYNOPSIS
        p, cov, side = offset_point(stereo, corners_l, corners_r, [0, -30, 0])

    ARGUMENTS
        stereo: the pipeline's :class:`~stereodist.geometry.sparse_stereo.SparseStereo`.
        corners_left, corners_right: (4, 2) raw corner pixels (ArUco order).
        offset_mm: (3,) offset in the marker frame (module docstring), mm.
        corner_sigma_px: 1-σ per axis of the random part of each raw corner pixel
            (independent between corners and views).

    RETURNED VALUE
        ``(p (3,), cov (3, 3), side_mm)``: the point in frame L (mm), its covariance
        (mm², ``σ² J Jᵀ`` with J the (3, 16) Jacobian of ``p`` with respect to the
        corners: the centre's error and the frame's angular error times the lever arm,
        with their correlation), the fitted marker side (mm).
    """
    cl = np.asarray(corners_left, np.float64).reshape(4, 2)
    cr = np.asarray(corners_right, np.float64).reshape(4, 2)
    off = np.asarray(offset_mm, np.float64).reshape(3)
    sets = np.tile(np.concatenate([cl.ravel(), cr.ravel()]), (33, 1))
    k = np.arange(16)
    sets[1 + 2 * k, k] += _FD_STEP_PX
    sets[2 + 2 * k, k] -= _FD_STEP_PX
    # row 0: the measured corners; rows 1..32: each of the 16 coordinates moved by ±h
    rl = stereo.rectify_left(sets[:, :8].reshape(-1, 2)).reshape(33, 4, 2)
    rr = stereo.rectify_right(sets[:, 8:].reshape(-1, 2)).reshape(33, 4, 2)
    centres = stereo.triangulate(diagonal_intersection(rl), diagonal_intersection(rr))
    X = stereo.triangulate(rl.reshape(-1, 2), rr.reshape(-1, 2)).reshape(33, 4, 3)
    R, _, sides = _fit_frames(X)
    v = centres + R @ off  # (33, 3)
    p, side = v[0], float(sides[0])
    J = ((v[1::2] - v[2::2]) / (2 * _FD_STEP_PX)).T  # (3, 16): left 8, right 8
    Jc = J[:, :8] + J[:, 8:]  # the same shift of a corner in both views
    cov = corner_sigma_px**2 * (J @ J.T) + common_sigma_px**2 * (Jc @ Jc.T)
    return p, cov, side


class MarkerDetector:
    """ArUco detection with sub-pixel corners, optionally inside a region of interest.

    ARGUMENTS
        dictionary: OpenCV predefined dictionary name (``"DICT_4X4_50"``, ...).
    """

    def __init__(self, dictionary: str = "DICT_4X4_50") -> None:
        if not hasattr(cv2.aruco, dictionary):
            raise InputError(f"unknown ArUco dictionary {dictionary!r}")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
        self._dict = d
        self._cells: dict[int, NDArray[np.uint8]] = {}
        self._n = int(d.markerSize) + 2  # cells per side, the border included
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        p.cornerRefinementWinSize = 4
        p.cornerRefinementMinAccuracy = 0.01
        p.cornerRefinementMaxIterations = 50
        p.relativeCornerRefinmentWinSize = CORNER_WINDOW_REL
        self._detector = cv2.aruco.ArucoDetector(d, p)
        # track() refines like detectMarkers does with these parameters
        self._win_max = int(p.cornerRefinementWinSize)
        self._criteria = (
            cv2.TERM_CRITERIA_MAX_ITER | cv2.TERM_CRITERIA_EPS,
            int(p.cornerRefinementMaxIterations),
            float(p.cornerRefinementMinAccuracy),
        )
        # In a window around the last position the marker fills a good part of the
        # image: two adaptive-threshold windows (3, 13 px) instead of three (3, 13,
        # 23) find it as reliably at half the cost.
        q = cv2.aruco.DetectorParameters()
        q.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        q.cornerRefinementWinSize = 4
        q.cornerRefinementMinAccuracy = 0.01
        q.cornerRefinementMaxIterations = 50
        q.relativeCornerRefinmentWinSize = CORNER_WINDOW_REL
        q.adaptiveThreshWinSizeMax = 13
        self._roi_detector = cv2.aruco.ArucoDetector(d, q)
        # compile track()'s kernel now, not on the first tracked pair
        f32 = np.zeros((4, 2), np.float32)
        cells = np.zeros((self._n, self._n), np.uint8)
        example = (np.zeros((8, 8), np.uint8), 0, 0, 8, 8, f32, f32, 1, np.ones(4), cells, 0.5)
        warm(marker_checks_k, *example)
        q = np.zeros((4, 2))
        warm(four_crossings_k, q, q, q, q)
        warm(diagonal_intersections_k, q[None])

    def detect_all(self, image: NDArray[np.uint8]) -> dict[int, NDArray[np.float64]]:
        """All markers of the whole image: {id: corners (4, 2)} (ids seen once only)."""
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return {}
        ids = ids.ravel().tolist()
        return {
            i: np.asarray(c, np.float64).reshape(4, 2)
            for c, i in zip(corners, ids, strict=True)
            if ids.count(i) == 1
        }

    def detect(
        self, image: NDArray[np.uint8], marker_id: int, *, roi: Sequence[int] | None = None
    ) -> NDArray[np.float64] | None:
        """Corners (4, 2) of marker ``marker_id`` in raw pixels, or None if not found.

        image: (H, W) or (H, W, 3) uint8. roi: (x, y, w, h) search window.
        """
        x0 = y0 = 0
        sub = image
        if roi is not None:
            x0, y0, w, h = (int(v) for v in roi)
            sub = image[y0 : y0 + h, x0 : x0 + w]
        if sub.ndim == 3:
            sub = cv2.cvtColor(sub, cv2.COLOR_BGR2GRAY)
        det = self._detector if roi is None else self._roi_detector
        corners, ids, _ = det.detectMarkers(sub)
        if ids is None:
            return None
        hits = [
            np.asarray(c, np.float64).reshape(4, 2)
            for c, i in zip(corners, ids.ravel(), strict=True)
            if i == marker_id
        ]
        if len(hits) != 1:
            return None
        return hits[0] + np.array([x0, y0], np.float64)

    def _cell_classes(self, marker_id: int) -> NDArray[np.uint8]:
        """(n, n) marker ``marker_id``'s cells, 1 white, 0 black, in ArUco's
        corner order (row 0 from corner 0 to corner 1); n = S + 2 cells per side (S the
        dictionary's marker size, the border included)."""
        got = self._cells.get(marker_id)
        if got is None:
            img = cv2.aruco.generateImageMarker(self._dict, marker_id, self._n)
            got = self._cells[marker_id] = (img > 127).astype(np.uint8)
        return got

    def track(
        self,
        image: NDArray[np.uint8],
        marker_id: int,
        predicted: NDArray[np.float64],
        last: NDArray[np.float64],
    ) -> NDArray[np.float64] | None:
        """Corners (4, 2) of marker ``marker_id`` refined from ``predicted`` corners, or
        None on any doubt (then the caller detects it in a window or the whole image).

        The refinement is the detector's own (``cv2.cornerSubPix`` with the window
        ArUco's ``CORNER_REFINE_SUBPIX`` uses: ``min(4, round(0.7 module))``, the same
        criteria), started from ``predicted`` instead of the detector's polygon
        corners; both starts are within ~1.5 px of the corner and converge to the same
        point (within the 0.01 px stopping step). Accepted only when every check holds:

        - the refined corners are finite, each within the window of its prediction,
          and they moved as one (each corner's move within
          :data:`MAX_CORNER_DEVIATION_PX` of their mean move);
        - the quad is convex, each side within 15 % of ``last``'s (the previous pair's
          corners) and at least 3 px per module;
        - identity: the (S + 2)² cells (border and bits) sampled through the quad's
          homography (2 x 2 samples in the middle half of each cell) match the
          marker's pattern in its known rotation, black and white apart by at least
          20 grey levels and every cell at least 30 % of that contrast from the
          threshold halfway between the two classes' means (ArUco's own
          identification also accepts up to ``maxCorrectionBits`` wrong bits).

        image: (H, W) or (H, W, 3) uint8. predicted, last: (4, 2) raw pixels.
        """
        cells = self._cell_classes(marker_id)
        n = self._n
        H, W = image.shape[:2]
        pr = predicted.tolist()
        l0, l1, l2, l3 = last.tolist()
        dist = math.dist
        side_last = (dist(l0, l1), dist(l1, l2), dist(l2, l3), dist(l3, l0))
        module = sum(side_last) / (4 * n)
        if not module >= 3.0:
            return None
        win = min(self._win_max, max(1, round(CORNER_WINDOW_REL * module)))
        (ax, ay), (bx, by), (cx_, cy_), (dx_, dy_) = pr
        pad = win + 3
        x0, y0 = math.floor(min(ax, bx, cx_, dx_)) - pad, math.floor(min(ay, by, cy_, dy_)) - pad
        x1 = math.ceil(max(ax, bx, cx_, dx_)) + pad + 1
        y1 = math.ceil(max(ay, by, cy_, dy_)) + pad + 1
        if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
            return None
        patch = image[y0:y1, x0:x1]
        if patch.ndim == 3:
            patch = cv2.cvtColor(patch, cv2.COLOR_BGR2GRAY)
            grey, gx0, gy0 = patch, 0, 0
        elif image.flags.c_contiguous:
            grey, gx0, gy0 = image, x0, y0
        else:
            grey = patch = np.ascontiguousarray(patch)
            gx0 = gy0 = 0
        start = np.array(
            [[ax - x0, ay - y0], [bx - x0, by - y0], [cx_ - x0, cy_ - y0], [dx_ - x0, dy_ - y0]],
            np.float32,
        )
        ref = cv2.cornerSubPix(patch, start.copy(), (win, win), (-1, -1), self._criteria)
        ref = ref.reshape(4, 2)
        # the checks and the identity (the docstring), one compiled call
        sides = np.array(side_last)
        g = (grey, gx0, gy0, gx0 + x1 - x0, gy0 + y1 - y0)
        if marker_checks_k(*g, start, ref, win, sides, cells, MAX_CORNER_DEVIATION_PX):
            return None
        out = ref.astype(np.float64)
        out[:, 0] += x0
        out[:, 1] += y0
        return out


def roi_around(
    points: NDArray[np.float64], image_size: tuple[int, int], *, margin: float, min_pad: int
) -> tuple[int, int, int, int]:
    """(x, y, w, h) window around (N, 2) points, grown by ``margin`` × size (+ ``min_pad`` px).

    >>> roi_around(np.array([[100.0, 50.0], [140.0, 90.0]]), (640, 480), margin=0.5, min_pad=8)
    (72, 22, 97, 97)
    """
    xs = points[:, 0].tolist()  # plain floats: ~5x faster than numpy on 4 points
    ys = points[:, 1].tolist()
    lo_x, hi_x, lo_y, hi_y = min(xs), max(xs), min(ys), max(ys)
    pad_x = max(hi_x - lo_x, 0.0) * margin + min_pad
    pad_y = max(hi_y - lo_y, 0.0) * margin + min_pad
    W, H = image_size
    x0 = max(math.floor(lo_x - pad_x), 0)
    y0 = max(math.floor(lo_y - pad_y), 0)
    x1 = min(math.ceil(hi_x + pad_x), W - 1)
    y1 = min(math.ceil(hi_y + pad_y), H - 1)
    return x0, y0, max(x1 - x0 + 1, 1), max(y1 - y0 + 1, 1)


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_MARKER_ARG = re.compile(rf"^(\d+)(?:@({_NUM}),({_NUM}),({_NUM}))?$")


@register(
    "marker",
    syntax="marker:ID[@DX,DY,DZ]",
    help="ArUco marker ID's centre, or the point at offset (DX, DY, DZ) mm in its frame",
)
class MarkerTarget:
    """Target: ArUco marker ``marker_id`` (centre, or a point at ``offset_mm``).

    ARGUMENTS
        marker_id: the marker's id. offset_mm: optional (3,) offset in the marker frame
        (mm). name: target name (default ``marker:ID``). dictionary: ArUco dictionary.
        roi_margin: the search window around the last corners grows by this fraction of
        the marker's size on each side (+ 8 px); the marker may move that far between
        two pairs and still be found in the window (else the whole image is searched
        on the same pair).
        track: when the marker was found on the previous pair, first refine its corners
            from their constant-velocity prediction and check its identity
            (:meth:`MarkerDetector.track`, ~10x cheaper than the window's detection);
            on any doubt the window, then the whole image, is searched on the same pair.
        redetect_every: in each view, at most this many pairs in a row are tracked;
            the next is detected in its window (ArUco's full detection), whatever the
            tracking's checks say.

    ``stats``: ``full_searches`` (whole image), ``roi_hits`` (found near the last
    position: tracked or detected in the window), ``tracked`` (of those, tracked).
    """

    def __init__(
        self,
        marker_id: int,
        *,
        offset_mm: Sequence[float] | None = None,
        name: str | None = None,
        dictionary: str = "DICT_4X4_50",
        roi_margin: float = 0.75,
        track: bool = True,
        redetect_every: int = 30,
    ) -> None:
        self.marker_id = int(marker_id)
        self.offset_mm = None if offset_mm is None else np.asarray(offset_mm, np.float64).reshape(3)
        self.name = name or f"marker:{self.marker_id}"
        self.names = (self.name,)
        self.roi_margin = float(roi_margin)
        self._det = MarkerDetector(dictionary)
        self.track = bool(track)
        self.redetect_every = int(redetect_every)
        self._last: dict[str, NDArray[np.float64] | None] = {"left": None, "right": None}
        # the corners of the pair before the last (velocity), and tracked pairs in a row
        self._prev: dict[str, NDArray[np.float64] | None] = {"left": None, "right": None}
        self._run = {"left": 0, "right": 0}
        self.stats = {"roi_hits": 0, "full_searches": 0, "tracked": 0}

    kind: ClassVar[str] = "marker"
    #: ArUco detection runs on grey: the live runner may decode only the luma
    image_needs: ImageNeeds = "grey"

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> MarkerTarget:
        """``marker:ID`` or ``marker:ID@DX,DY,DZ`` (the target's name is the spec text).
        ``options``: ``dictionary`` is used, others are ignored. Raises InputError."""
        m = _MARKER_ARG.match((arg or "").replace(" ", ""))
        if m is None:
            raise InputError(
                f"--targets: cannot parse 'marker:{arg or ''}' (expected marker:ID or "
                "marker:ID@DX,DY,DZ, mm)"
            )
        off = None if m.group(2) is None else tuple(float(m.group(k)) for k in (2, 3, 4))
        kw = {k: options[k] for k in ("dictionary",) if k in options}
        return cls(int(m.group(1)), offset_mm=off, name=f"marker:{arg}", **kw)

    def reset(self) -> None:
        self._last = {"left": None, "right": None}
        self._prev = {"left": None, "right": None}
        self._run = {"left": 0, "right": 0}

    def _find(self, image: NDArray[np.uint8], side: str) -> NDArray[np.float64] | None:
        last = self._last[side]
        prev = self._prev[side]
        self._prev[side] = last
        size = (image.shape[1], image.shape[0])
        if last is not None and self.track and self._run[side] < self.redetect_every:
            pred = last if prev is None else 2.0 * last - prev
            c = self._det.track(image, self.marker_id, pred, last)
            if c is not None:
                self.stats["roi_hits"] += 1
                self.stats["tracked"] += 1
                self._run[side] += 1
                self._last[side] = c
                return c
        self._run[side] = 0
        if last is not None:
            roi = roi_around(last, size, margin=self.roi_margin, min_pad=8)
            c = self._det.detect(image, self.marker_id, roi=roi)
            if c is not None:
                self.stats["roi_hits"] += 1
                self._last[side] = c
                return c
        self.stats["full_searches"] += 1
        c = self._det.detect(image, self.marker_id)
        self._last[side] = c
        if c is None:
            self._prev[side] = None
        return c

    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: SparseStereo
    ) -> list[Observation]:
        """One observation: the marker centre (or offset point), see the module docstring."""
        cl = self._find(left, "left")
        cr = self._find(right, "right")
        obs = Observation(self.name, kind=self.kind, sigma_px=CENTRE_SIGMA_PX)
        if cl is None or cr is None:
            obs.left_px = None if cl is None else cl.mean(axis=0)
            obs.right_px = None if cr is None else cr.mean(axis=0)
            obs.note = "marker not detected"
            return [obs]
        # the centre in the rectified views; and its raw pixel, for the message and the
        # error propagation: the raw diagonals' intersection (within ~0.01 px of the
        # exact unrectified centre, the distortion being smooth over a marker; the 3D
        # point uses the exact one)
        m = four_crossings_k(stereo.rectify_left(cl), stereo.rectify_right(cr), cl, cr)
        obs.rect_left, obs.rect_right, obs.left_px, obs.right_px = m
        obs.extra = {"corners_left": cl, "corners_right": cr}
        if self.offset_mm is not None:
            p, cov, side = offset_point(stereo, cl, cr, self.offset_mm)
            obs.xyz_mm, obs.cov_mm = p, cov
            obs.extra["marker_side_mm"] = side
            obs.left_px = stereo.rig.left.project(p[None])[0]
            obs.right_px = stereo.rig.right.project((stereo.rig.R @ p + stereo.rig.T)[None])[0]
        return [obs]
