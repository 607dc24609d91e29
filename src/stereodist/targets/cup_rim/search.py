"""The whole-image search's candidates: ellipses in both raw views, paired.

EdgeDrawing's ellipses (``cv2.ximgproc.createEdgeDrawing().detectEllipses()``, the
most accurate of OpenCV's detectors, FACTS.md) in each whole image, paired by their
extent in rectified rows (the top and bottom of a circle's images agree in y after
rectification), a plausible disparity and a similar width; the target fits each pair
and tells the lip's edges apart (:mod:`.ring`).

SYNOPSIS
    views = ImageEdges(left), ImageEdges(right)     # EdgeDrawing once per image and setting
    pairs = ellipse_pairs(*views, rim_rig(stereo), stereo.disparity_px_range)
    for el, er in pairs[:4]: ...
    views[0].ellipses(sensitive=True), views[0].arcs()   # the same detection again
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.targets.cup_rim.edges import RimRig, ellipse_curve

__all__ = [
    "MAX_AXIS_RATIO",
    "MIN_AXIS_PX",
    "ImageEdges",
    "arc_ellipses",
    "ellipse_pairs",
    "ellipses",
]

MAX_AXIS_RATIO = 8.0  # flattest rim ellipse searched for (a rim seen 83° off its axis)
MIN_AXIS_PX = 5.0  # smallest semi-axis
# EdgeDrawing's gradient and anchor thresholds of the sensitive pass (a dark cup, a dim
# room: its defaults, 20 and 0, miss the rim's ellipse in one view or both)
SENSITIVE_GRADIENT = 8
SENSITIVE_ANCHOR = 4
# an arc (one EdgeDrawing segment) this long may be part of the rim's ellipse: near the
# lips the far arc merges with the face's outline and EdgeDrawing closes no ellipse,
# while the front arc (the rim's top against the wall or the drink) is one long segment
ARC_MIN_POINTS = 120
ARCS = 3  # per view, the longest arcs tried


def _edge_drawing(image: NDArray[np.uint8], sensitive: bool) -> tuple[NDArray[np.uint8], Any]:
    """The grey image and EdgeDrawing with its edges detected on it (``sensitive``: the
    lower thresholds :data:`SENSITIVE_GRADIENT`, :data:`SENSITIVE_ANCHOR`)."""
    g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    ed = cv2.ximgproc.createEdgeDrawing()
    if sensitive:
        prm = cv2.ximgproc_EdgeDrawing_Params()
        prm.GradientThresholdValue = SENSITIVE_GRADIENT
        prm.AnchorThresholdValue = SENSITIVE_ANCHOR
        ed.setParams(prm)
    ed.detectEdges(g)
    return g, ed


class ImageEdges:
    """EdgeDrawing of one raw image (grey or BGR), run at most once per threshold set
    (the defaults, the sensitive ones) however often a whole-image search asks for its
    ellipses or its arcs: the search's ellipse pairs, its sensitive pass, the one-view
    seeds and the arcs all read the same detection of one image (they ran it up to
    three times per image and pass before).

    SYNOPSIS
        im = ImageEdges(left)
        im.ellipses()                 # EdgeDrawing's defaults
        im.ellipses(sensitive=True)   # the sensitive thresholds (detected once) ...
        im.arcs()                     # ... whose longest segments give these
    """

    def __init__(self, image: NDArray[np.uint8]) -> None:
        self.image = image
        self._ed: dict[bool, tuple[NDArray[np.uint8], Any]] = {}
        self._ellipses: dict[bool, list[NDArray[np.float64]]] = {}
        self._arcs: dict[int, list[NDArray[np.float64]]] = {}

    def _detected(self, sensitive: bool) -> tuple[NDArray[np.uint8], Any]:
        if sensitive not in self._ed:
            self._ed[sensitive] = _edge_drawing(self.image, sensitive)
        return self._ed[sensitive]

    def ellipses(self, sensitive: bool = False) -> list[NDArray[np.float64]]:
        """:func:`ellipses` of the image (computed once per ``sensitive``)."""
        if sensitive not in self._ellipses:
            self._ellipses[sensitive] = _kept_ellipses(self._detected(sensitive)[1])
        return self._ellipses[sensitive]

    def arcs(self, n: int = ARCS) -> list[NDArray[np.float64]]:
        """:func:`arc_ellipses` of the image (the sensitive detection; once per ``n``)."""
        if n not in self._arcs:
            g, ed = self._detected(True)
            self._arcs[n] = _arc_fits(g, ed, n)
        return self._arcs[n]


def _axes_ok(row: NDArray[np.float64], min_axis: float = MIN_AXIS_PX) -> bool:
    a, b = (row[2], row[2]) if row[2] > 0 else (row[3], row[4])
    return bool(min(a, b) >= min_axis and max(a, b) <= MAX_AXIS_RATIO * min(a, b) + 1)


def _kept_ellipses(ed: Any, min_axis: float = MIN_AXIS_PX) -> list[NDArray[np.float64]]:
    e = ed.detectEllipses()
    e = np.zeros((0, 6)) if e is None else e.reshape(-1, 6)
    return [row for row in e if _axes_ok(row, min_axis)]


def _arc_fits(g: NDArray[np.uint8], ed: Any, n: int) -> list[NDArray[np.float64]]:
    segs = sorted((s for s in ed.getSegments() if len(s) >= ARC_MIN_POINTS), key=len, reverse=True)
    h, w = g.shape[:2]
    out = []
    for seg in segs[:n]:
        (cx, cy), (da, db), ang = cv2.fitEllipse(seg.reshape(-1, 2).astype(np.float32))
        a, b = 0.5 * da, 0.5 * db
        if not (np.isfinite(a) and np.isfinite(b) and 0 <= cx < w and 0 <= cy < h):
            continue
        if min(a, b) < MIN_AXIS_PX or max(a, b) > MAX_AXIS_RATIO * min(a, b) + 1 or max(a, b) > w:
            continue
        out.append(np.array([cx, cy, 0.0, a, b, ang]))
    return out


def ellipses(image: NDArray[np.uint8], *, sensitive: bool = False) -> list[NDArray[np.float64]]:
    """EdgeDrawing's ellipses of a raw image (grey or BGR), each (6,) ``(cx, cy, r, a,
    b, angle_deg)`` (r > 0 for a circle), of semi-axes >= :data:`MIN_AXIS_PX` and an
    axis ratio <= :data:`MAX_AXIS_RATIO`; ``sensitive``: with the lower thresholds
    :data:`SENSITIVE_GRADIENT`, :data:`SENSITIVE_ANCHOR` (more edges: weak rims)."""
    return ImageEdges(image).ellipses(sensitive)


def arc_ellipses(
    image: NDArray[np.uint8], *, sensitive: bool = True, n: int = ARCS
) -> list[NDArray[np.float64]]:
    """Ellipses fitted (``cv2.fitEllipse``, algebraic) to the ``n`` longest EdgeDrawing
    segments of at least :data:`ARC_MIN_POINTS` px of a raw image, in
    :func:`ellipses`' format ``(cx, cy, 0, a, b, angle_deg)``, with its size and axis
    bounds and the centre inside the image: seeds for a rim whose ellipse EdgeDrawing
    did not close (a partial arc gives a rough ellipse; the seed's fit settles it)."""
    g, ed = _edge_drawing(image, sensitive)
    return _arc_fits(g, ed, n)


def ellipse_pairs(
    left: NDArray[np.uint8] | ImageEdges,
    right: NDArray[np.uint8] | ImageEdges,
    rr: RimRig,
    disparity_px_range: tuple[float, float] = (1.0, 1e9),
    *,
    sensitive: bool = False,
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Left/right ellipse pairs that may be one circle, the largest first (module
    docstring); ``left``, ``right``: the raw images or their :class:`ImageEdges` (the
    detection shared with the rest of a search); ``sensitive``: see :func:`ellipses`."""
    views = [v if isinstance(v, ImageEdges) else ImageEdges(v) for v in (left, right)]
    cands = [views[0].ellipses(sensitive), views[1].ellipses(sensitive)]
    if not cands[0] or not cands[1]:
        return []
    tables = rr.tables
    if tables is None:
        return []
    # rectified extent of each candidate: (ymin, ymax, xmean, size)
    ext = []
    for side, cs in enumerate(cands):
        rows: list[tuple[float, float, float, float] | None] = []
        for row in cs:
            q = ellipse_curve(row, 24)
            ok = tables[side].inside(q)
            if ok.sum() < 12:
                rows.append(None)
                continue
            u, _ = tables[side](q[ok])
            rows.append((u[:, 1].min(), u[:, 1].max(), u[:, 0].mean(), np.ptp(u[:, 0])))
        ext.append(rows)
    dmin, dmax = disparity_px_range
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
    return [(cands[0][i], cands[1][j]) for _s, _d, i, j in pairs]
