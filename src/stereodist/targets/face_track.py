"""``face-mouth``'s landmarks per view: the face crop tracked from pair to pair, and the
landmark model's pass left out on a face that did not change.

**The crop** (:class:`FaceTracker`): each view keeps the crop derived from the last
pair's landmarks; the face detector runs only when there is no crop or the face
presence on the carried crop falls below ``min_presence``; where the detector finds
nothing (a face larger than the image, close and tilted) :meth:`FaceModels.search`
tries crops over the image and the other view's crop. A carried crop that differs from
the one the new landmarks give by more than :data:`RECROP` (5 %) runs the model again.

**A still face** (:func:`still_view`, :func:`still_shift`): the landmarks are a
function of the crop's pixels. When a view's face has not changed since the pair the
model last ran on it, other than moving as a whole by a fraction of a pixel, its
landmarks are that run's, moved likewise (the model's forward pass is most of the
pair's time). The test is on the grey view's pixels inside the face (the convex hull
of the run's 468 landmarks, in raw pixels): both images averaged over
:data:`STILL_BLOCK_PX` px blocks (the sensor's noise averages out: σ 2 DN per pixel
leaves 0.5 DN), the face's shift between them by least squares (one Lucas-Kanade
step on the blocks), and what the shift does not explain, averaged over cells of
:data:`STILL_CELL_BLOCKS` blocks: the face is still when the shift is at most
:data:`STILL_SHIFT_PX` and no cell inside the hull is off by more than
:data:`STILL_DN` (twice what 2 DN of noise leaves). A face that turns, nods, comes
closer (1 mm at 120-250 mm: 4-15 DN) or changes (the mouth, an occluder that enters
the face: tens of DN; a light: every cell) runs the model. The comparison is always
against the run's own pixels (a slow change adds up until it shows), and at most
:data:`STILL_MAX_PAIRS` pairs in a row reuse one run. What changes outside the face
(the background, a cup below the chin) does not run the model; what enters it does.

SYNOPSIS
    >>> import cv2, numpy as np
    >>> y, x = np.mgrid[0:120, 0:160]
    >>> g = (120 + 60 * np.sin(x / 7.0) * np.cos(y / 9.0)).astype(np.uint8)
    >>> pts = np.array([[20.0, 20.0], [140.0, 20.0], [140.0, 100.0], [20.0, 100.0]])
    >>> v = still_view(g, pts)
    >>> moved = cv2.warpAffine(g, np.float32([[1, 0, 0.3], [0, 1, 0]]), (160, 120))
    >>> [round(float(s), 1) + 0.0 for s in still_shift(v, moved)]
    [0.3, 0.0]
    >>> grown = cv2.resize(g, None, fx=1.02, fy=1.02)[:120, :160]
    >>> still_shift(v, grown) is None
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.targets.face_landmarks import (
    EYE_LEFT,
    EYE_RIGHT,
    FaceCrop,
    FaceModels,
    crop_from_points,
)

RECROP = 0.05  # a carried crop off by more (size ratio, centre / size): run the model again
STILL_BLOCK_PX = 4  # the still test's block (raw px): the images are averaged over these
STILL_CELL_BLOCKS = 4  # ... and their difference over cells of 4 x 4 blocks (16 px)
STILL_DN = 1.2  # a cell's mean absolute change (grey DN) above which the face changed
STILL_MAX_PAIRS = 3  # at most this many pairs in a row reuse one run of the model
STILL_SHIFT_PX = 1.0  # ... for a face moved by at most this (raw px) since that run


@dataclass
class StillView:
    """A view's face as the model last saw it: the block means (float32) of the grey
    view over the face's bounding box from raw pixel ``(x0, y0)``, their gradients
    (the block means of the full resolution's central differences, DN per raw px),
    the cells inside the face (bool) and the flat indices of the blocks inside it,
    the inverse of the shift's normal matrix, and how many pairs reused the run since."""

    x0: int
    y0: int
    blocks: NDArray[np.float32]
    gx: NDArray[np.float32]
    gy: NDArray[np.float32]
    inside: NDArray[np.bool_]
    in_blocks: NDArray[np.intp]
    normal_inv: NDArray[np.float64]
    reused: int = 0


def _block_means(grey: NDArray[np.uint8], x0: int, y0: int, w: int, h: int) -> NDArray[np.float32]:
    b = STILL_BLOCK_PX
    roi = grey[y0 : y0 + h, x0 : x0 + w].astype(np.float32)
    return cv2.resize(roi, (w // b, h // b), interpolation=cv2.INTER_AREA)


def _blocks_and_gradient(
    grey: NDArray[np.uint8], x0: int, y0: int, w: int, h: int
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """The block means of the window ``[y0, y0 + h) x [x0, x0 + w)`` of ``grey`` (one
    pixel of the image around it is read) and those of its x and y central differences
    (DN per raw px: the block means' change per raw px of shift). A block's sum of
    central differences telescopes to its two edge columns (rows) and their outer
    neighbours: only the window's row-block and column-block means are needed."""
    b = STILL_BLOCK_PX
    nbh, nbw = h // b, w // b
    p = grey[y0 - 1 : y0 + h + 1, x0 - 1 : x0 + w + 1].astype(np.float32)
    area = cv2.INTER_AREA
    rows = cv2.resize(p[1:-1], (w + 2, nbh), interpolation=area)  # (nbh, w + 2)
    cols = cv2.resize(p[:, 1:-1], (nbw, h + 2), interpolation=area)  # (h + 2, nbw)
    blocks = cv2.resize(rows[:, 1:-1], (nbw, nbh), interpolation=area)
    k = 1.0 / (2 * b)
    gx = (rows[:, b + 1 :: b] + rows[:, b::b][:, :nbw] - rows[:, 1::b][:, :nbw]) - rows[:, 0::b][
        :, :nbw
    ]
    gy = (cols[b + 1 :: b] + cols[b::b][:nbh] - cols[1::b][:nbh]) - cols[0::b][:nbh]
    return blocks, (gx * k).astype(np.float32), (gy * k).astype(np.float32)


def still_view(grey: NDArray[np.uint8], pts: NDArray[np.float64]) -> StillView | None:
    """The still test's record of a grey view (H, W) whose face has the landmarks
    ``pts`` (N, 2, raw px); None when too little of the face is in the image."""
    cell = STILL_BLOCK_PX * STILL_CELL_BLOCKS
    H, W = grey.shape[:2]
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2)
    bx, by, bw, bh = cv2.boundingRect(hull)  # (integer: the hull's pixels)
    # (a pixel of the image all around the window: its central differences)
    x0, y0 = max(bx, 1), max(by, 1)
    nw = (min(bx + bw, W - 1) - x0) // cell
    nh = (min(by + bh, H - 1) - y0) // cell
    if nw < 2 or nh < 2:
        return None
    # the cells whose centre is inside the landmarks' hull (the hull in cell units,
    # drawn with 4 bits of sub-cell precision)
    q = np.round(((hull - [x0, y0]) / cell - 0.5) * 16).astype(np.int32)
    inside = np.zeros((nh, nw), np.uint8)
    cv2.fillConvexPoly(inside, q, 1, lineType=cv2.LINE_8, shift=4)
    k = STILL_CELL_BLOCKS
    idx = np.flatnonzero(np.repeat(np.repeat(inside, k, 0), k, 1))
    if len(idx) < 4 * k * k:
        return None
    blocks, gx, gy = _blocks_and_gradient(grey, x0, y0, nw * cell, nh * cell)
    a, c = gx.ravel()[idx].astype(np.float64), gy.ravel()[idx].astype(np.float64)
    sxx, sxy, syy = float(a @ a), float(a @ c), float(c @ c)
    det = sxx * syy - sxy * sxy
    if not det > 1e-9 * max(sxx + syy, 1.0) ** 2:
        return None  # (no texture: a shift cannot be told)
    inv = np.array([[syy, -sxy], [-sxy, sxx]]) / det
    return StillView(x0, y0, blocks, gx, gy, inside.astype(bool), idx, inv)


def still_shift(view: StillView, grey: NDArray[np.uint8]) -> NDArray[np.float64] | None:
    """How far (raw px, (2,)) the face of ``view`` moved in ``grey`` as a whole, when
    that is all that changed: the least-squares shift of the block means (one
    Lucas-Kanade step), at most :data:`STILL_SHIFT_PX`, and no cell inside the face
    off by more than :data:`STILL_DN` (mean absolute residual) after it; else None."""
    nh, nw = view.inside.shape
    b = STILL_BLOCK_PX
    h, w = view.blocks.shape
    if grey.shape[0] < view.y0 + h * b or grey.shape[1] < view.x0 + w * b:
        return None  # (another image size)
    now = _block_means(grey, view.x0, view.y0, w * b, h * b)
    d = now - view.blocks
    i = view.in_blocks
    di = d.ravel()[i].astype(np.float64)
    g = np.array([view.gx.ravel()[i] @ di, view.gy.ravel()[i] @ di])
    delta = -(view.normal_inv @ g)  # raw px: now(x) = then(x - delta)
    if float(np.hypot(*delta)) > STILL_SHIFT_PX:
        return None
    r = np.abs(d + view.gx * np.float32(delta[0]) + view.gy * np.float32(delta[1]))
    cells = cv2.resize(r, (nw, nh), interpolation=cv2.INTER_AREA)
    if not cells[view.inside].max() <= STILL_DN:
        return None
    return delta


def _crop_of(pts: NDArray[np.float64]) -> FaceCrop:
    return crop_from_points(pts, pts[EYE_LEFT], pts[EYE_RIGHT])


class FaceTracker:
    """The landmarks of each view (``"left"``, ``"right"``) pair after pair (module
    docstring): ``models`` the face models, ``min_presence`` the least face presence
    on a carried crop, ``reuse_still`` whether a still face reuses the last run.
    ``stats`` counts detections, carried crops, re-crops, searches and reused runs."""

    def __init__(self, models: FaceModels, *, min_presence: float, reuse_still: bool = True):
        self.models = models
        self.min_presence = float(min_presence)
        self.reuse_still = bool(reuse_still)
        self.crops: dict[str, FaceCrop | None] = {"left": None, "right": None}
        self._last: dict[str, tuple[FaceCrop, NDArray[np.float64], float, StillView] | None] = {
            "left": None,
            "right": None,
        }
        self.stats = {"detections": 0, "carried": 0, "recropped": 0, "searched": 0, "still": 0}

    def reset(self) -> None:
        self.crops = {"left": None, "right": None}
        self._last = {"left": None, "right": None}

    def landmarks(
        self,
        image: NDArray[np.uint8],
        side: str,
        hint: FaceCrop | None,
        grey: NDArray[np.uint8] | None = None,
    ) -> tuple[NDArray[np.float64] | None, float]:
        """(468, 2) raw pixel landmarks of one view (tracked crop, else the detector,
        else a search; a still face: the last run's) and the face presence. ``grey``:
        the view's luminance (the still test; None: no test)."""
        crop = self.crops[side]
        last = self._last[side]
        self._last[side] = None
        if crop is not None:
            shift = None
            if (
                last is not None
                and grey is not None
                and last[0] is crop
                and last[3].reused < STILL_MAX_PAIRS
            ):
                shift = still_shift(last[3], grey)
            if shift is not None and last is not None:
                last[3].reused += 1
                self.stats["still"] += 1
                self._last[side] = last
                return last[1] + shift, last[2]
            pts, pres = self.models.landmarks(image, crop)
            if pres >= self.min_presence:
                self.stats["carried"] += 1
                new = _crop_of(pts)
                moved = math.hypot(new.cx - crop.cx, new.cy - crop.cy) / crop.size
                if abs(new.size / crop.size - 1) > RECROP or moved > RECROP:
                    # the face moved or grew since the last pair: the landmarks depend
                    # on the crop, so run them again on the crop they give
                    self.stats["recropped"] += 1
                    pts2, pres2 = self.models.landmarks(image, new)
                    if pres2 >= self.min_presence:
                        pts, pres = pts2, pres2
                        new = _crop_of(pts)
                self.crops[side] = new
                self._remember(side, new, pts, pres, grey)
                return pts, pres
        found = self.models.detect(image)
        self.stats["detections"] += 1
        if found is None:
            self.stats["searched"] += 1
            found = self.models.search(image, hint=hint, min_presence=self.min_presence)
        if found is None:
            self.crops[side] = None
            return None, 0.0
        pts, pres = self.models.landmarks(image, found)
        if pres < self.min_presence:
            self.crops[side] = None
            return None, pres
        # one refinement: the landmark crop is tighter than the detector's
        pts, pres = self.models.landmarks(image, _crop_of(pts))
        self.crops[side] = _crop_of(pts)
        self._remember(side, self.crops[side], pts, pres, grey)
        return pts, pres

    def _remember(
        self,
        side: str,
        crop: FaceCrop | None,
        pts: NDArray[np.float64],
        pres: float,
        grey: NDArray[np.uint8] | None,
    ) -> None:
        """Keep this run for the still test of the next pairs (when it is on)."""
        if not self.reuse_still or grey is None or crop is None or pres < self.min_presence:
            return
        view = still_view(grey, pts)
        if view is not None:
            self._last[side] = (crop, pts, pres, view)
