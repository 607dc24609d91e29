"""Red circular targets: detection, subpixel edge fit, perspective-correct centres, matching.

Pipeline (each step a function, usable alone):

1. :func:`find_red_circles` on one raw image (optionally a small ROI): a red mask,
   Hough circles on it as the first guess (the seed's method), then a subpixel
   refinement: the disc's antialiased edge is located along radial intensity
   profiles (the 50 % crossing between the local inner and outer levels, so
   vignetting and exposure differences cancel) and an ellipse is fitted to those
   edge points with outlier rejection. The fit's residuals give the centre's σ.
2. :func:`~stereodist.geometry.conic.true_centre_pixels` (pure conic geometry, in
   :mod:`stereodist.geometry.conic`; re-exported here): the fitted ellipse's centre is *not* the image of the
   disc's centre (perspective moves it towards the near side of a tilted disc, and
   lens distortion bends the ellipse). The edge points are undistorted to the
   normalised image plane, where the disc's image is an exact conic ``C``; the
   plane's normal ``n`` follows from ``C``'s eigen-decomposition up to a two-fold
   ambiguity that the second camera resolves, and the centre's image is the pole of
   the plane's vanishing line: ``c ~ C⁻¹ n``. This is exact under the pinhole +
   distortion model, whatever the tilt, depth or position in the image.
3. :func:`match_circles` pairs left/right circles along epipolar lines (rectified y
   within a tolerance, a positive, plausible disparity), and says why when a circle
   is seen in one image only or the match is ambiguous.
4. :func:`measure_red_circles`: all of the above for an image pair, triangulation
   (sparse path) and the distance of exactly two discs with its 1-σ.

SYNOPSIS
    circles = find_red_circles(left_bgr)                 # list[Circle], raw pixels
    m = measure_red_circles(rig, left_bgr, right_bgr)
    m.valid, m.distance_mm, m.distance_sigma_mm, m.reason

Conventions (docs/conventions.md): pixels (x, y), pixel centres at integers, mm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.conic import (
    disc_conic,
    disc_normals,
    fit_ellipse,
    true_centre_pixels,
)
from stereodist.geometry.conic import warm_kernels as conic_warm_kernels
from stereodist.geometry.triangulation import (
    rectification_of,
    rectify_points,
    triangulate,
)
from stereodist.geometry.uncertainty import distance_sigma
from stereodist.jit import warm
from stereodist.rig import StereoRig
from stereodist.targets.circles_kernels import CENTRE_SIGMA_FLOOR_PX, refine_k
from stereodist.ycbcr import YCbCrImage, bgr_pixel, bgr_window, luma_plane

__all__ = [
    "CENTRE_SIGMA_FLOOR_PX",
    "Circle",
    "CircleMatch",
    "CircleMeasurement",
    "disc_conic",
    "disc_normals",
    "find_red_circles",
    "fit_ellipse",
    "is_red_at",
    "match_circles",
    "measure_red_circles",
    "red_mask",
    "refine_circle",
    "track_red_circle",
    "true_centre_pixels",
]


@dataclass(frozen=True, eq=False)
class Circle:
    """A red disc in one raw image.

    x, y: subpixel centre of the fitted ellipse (raw, distorted pixels).
    radius: mean radius sqrt(a b) of the ellipse (px). axes: (a, b) semi-axes (px),
    angle_deg: orientation of the a axis. score: fraction of the radial profiles that
    gave an inlier edge point (0..1). sigma_px: 1-σ of the centre per axis (px).
    edge_px: (N, 2) the inlier subpixel edge points (raw pixels), for
    :func:`true_centre_pixels`.
    """

    x: float
    y: float
    radius: float
    score: float
    sigma_px: float
    axes: tuple[float, float] = (0.0, 0.0)
    angle_deg: float = 0.0
    edge_px: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)), repr=False)

    @property
    def centre(self) -> NDArray[np.float64]:
        """(2,) ellipse centre (x, y) in raw pixels."""
        return np.array([self.x, self.y])


# ----------------------------------------------------------------------------- mask + guess
def red_mask(
    image: NDArray[np.uint8], *, min_redness: int = 40, min_ratio: float = 1.5
) -> NDArray[np.uint8]:
    """Binary mask (0/255) of red pixels: ``R - max(G, B) >= min_redness`` and
    ``R >= min_ratio * max(G, B)`` (a ratio, so it holds under vignetting and gain).

    image: (H, W, 3) BGR uint8. Returns (H, W) uint8.
    """
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(f"red_mask: expected an (H, W, 3) BGR image, got shape {image.shape}")
    b, g, r = cv2.split(image)
    gb = cv2.max(g, b)
    diff = cv2.subtract(r, gb)  # saturating
    m1 = diff >= min_redness
    m2 = r.astype(np.float32) >= min_ratio * gb.astype(np.float32)
    return ((m1 & m2) * np.uint8(255)).astype(np.uint8)


def _guesses_hough(mask: NDArray[np.uint8], min_r: float, max_r: float) -> list[tuple]:
    """Hough circles on the blurred red mask (the seed's detector): (x, y, r, r, 0)."""
    blur = cv2.GaussianBlur(mask, (5, 5), 1.2)
    found = cv2.HoughCircles(
        blur,
        cv2.HOUGH_GRADIENT,
        dp=1,
        minDist=max(2.0 * min_r, 6.0),
        param1=100,
        param2=max(6.0, 0.6 * min_r),
        minRadius=max(int(min_r) - 1, 1),
        maxRadius=int(np.ceil(max_r)) + 1,
    )
    if found is None:
        return []
    return [(float(x), float(y), float(r), float(r), 0.0) for x, y, r in found.reshape(-1, 3)]


def _guesses_blobs(mask: NDArray[np.uint8], min_r: float, max_r: float) -> list[tuple]:
    """Connected components of the red mask with their moment ellipse:
    (x, y, a, b, angle_rad), largest first."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    out = []
    for i in range(1, n):
        area = stats[i, cv2.CC_STAT_AREA]
        if not (np.pi * (0.5 * min_r) ** 2 <= area <= np.pi * (1.5 * max_r) ** 2):
            continue
        x, y, w, h = stats[i, :4]
        m = cv2.moments((labels[y : y + h, x : x + w] == i).astype(np.uint8), binaryImage=True)
        cx, cy = x + m["m10"] / m["m00"], y + m["m01"] / m["m00"]
        cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
        w_, v_ = np.linalg.eigh(cov)
        ea, eb = 2.0 * np.sqrt(np.maximum(w_[::-1], 0.25))  # uniform ellipse: var = a²/4
        if eb < 0.5 * min_r or np.sqrt(ea * eb) > 1.5 * max_r:
            continue
        ang = float(np.arctan2(v_[1, 1], v_[0, 1]))
        out.append((float(cx), float(cy), float(ea), float(eb), ang, area))
    out.sort(key=lambda g: -g[5])
    return [g[:5] for g in out]


# ----------------------------------------------------------------------------- refinement
# Per disc and view: ~60 radial profiles of 25 bilinear samples, the 50 % crossings,
# an outlier-rejecting direct ellipse fit, one or two passes: one compiled call
# (circles_kernels.refine_k; in numpy each of its few hundred small operations cost
# its call overhead).


def refine_circle(
    gray: NDArray[np.float32],
    guess: tuple[float, ...],
    *,
    min_contrast: float = 15.0,
    iterations: int = 2,
) -> Circle | None:
    """Subpixel ellipse of a dark-on-light (or light-on-dark) disc near ``guess``.

    ARGUMENTS
        gray: (H, W) float32 intensity image (luminance).
        guess: (x, y, r) or (x, y, a, b, angle_rad): initial centre and radius or
            ellipse (px).
        min_contrast: smallest inner/outer level difference of a usable profile (DN).
        iterations: re-centre the profiles on the fitted ellipse this many times.

    RETURNED VALUE
        A :class:`Circle` (edge_px in ``gray``'s coordinates), or None if fewer than
        half of the profiles gave an edge or no ellipse fits.
    """
    g = [float(v) for v in guess]
    if len(g) == 3:
        g = [g[0], g[1], g[2], g[2], 0.0]
    img = gray if gray.dtype == np.uint8 else np.asarray(gray, np.float32)
    h, w = img.shape
    return _refined(img, (0, 0, w, h), g, (0.0, 0.0), min_contrast, iterations, -1.0)


def _refined(
    img: NDArray,
    window: tuple[int, int, int, int],
    guess: Sequence[float],
    offset: tuple[float, float],
    min_contrast: float,
    iterations: int,
    recentre_px: float,
) -> Circle | None:
    """:func:`refine_k` on the window (x0, y0, w, h) of ``img`` ((H, W) uint8 or
    float32, C-contiguous rows) from ``guess`` (x, y, a, b, angle_rad) in window
    coordinates; the Circle in window coordinates + ``offset``, or None."""
    par = np.array([*window, *guess, min_contrast, iterations, recentre_px, *offset], np.float64)
    res, edge = refine_k(img, par)
    if res[0] != 1.0:
        return None
    _ok, x, y, a, b, phi, score, sig = res.tolist()
    return Circle(
        x=x,
        y=y,
        radius=math.sqrt(a * b),
        score=score,
        sigma_px=sig,
        axes=(a, b),
        angle_deg=math.degrees(phi) % 180.0,
        edge_px=edge,
    )


def warm_kernels() -> None:
    """Compile (or load from the cache) the refinement's and the true centres' kernels
    now (:func:`stereodist.jit.warm`), for uint8 luminance: call from the code that
    builds a target using them, before a source starts."""
    yy, xx = np.mgrid[0:40, 0:40]
    img = np.where((xx - 20.3) ** 2 + (yy - 19.6) ** 2 < 64, 60, 220).astype(np.uint8)
    par = np.array([0, 0, 40, 40, 20, 20, 8, 8, 0, 15, 1, 0.25, 0, 0], np.float64)
    warm(refine_k, img, par)
    conic_warm_kernels()


def find_red_circles(
    image: NDArray[np.uint8],
    *,
    roi: tuple[int, int, int, int] | None = None,
    min_radius_px: float = 3.0,
    max_radius_px: float = 80.0,
    min_redness: int = 40,
    initial: str = "blobs",
    min_score: float = 0.6,
    refine_iterations: int = 2,
) -> list[Circle]:
    """Red discs in a raw BGR image, with subpixel centres.

    SYNOPSIS
        circles = find_red_circles(img)                        # whole image
        circles = find_red_circles(img, roi=(x, y, w, h))      # near a known position

    ARGUMENTS
        image: (H, W, 3) BGR uint8, or a :class:`~stereodist.ycbcr.YCbCrImage`
            (JPEG planes: the window is converted to BGR for the red mask, the edge fit
            runs on the stored luma).
        roi: optional (x, y, w, h) search window in pixels (clipped to the image);
            results are in full-image coordinates.
        min_radius_px, max_radius_px: accepted radius range of the discs.
        min_redness: the red mask's threshold on ``R - max(G, B)`` (DN).
        initial: first guess, ``"blobs"`` (connected components of the red mask with
            their moment ellipse; the default) or ``"hough"`` (Hough circles on the
            red mask, the seed's detector). Hough splits a strongly foreshortened
            disc (a 30° tilted sheet seen near the image edge) into two circles and
            costs ~1.5 ms more per 160x120 ROI; both refine to the same centre.
        min_score: smallest fraction of radial profiles that must give an inlier edge.
        refine_iterations: profile passes per disc (2: re-centred on the first fit;
            1 is ~30 % faster at 0.007 instead of 0.006 px rms on sharp discs).

    RETURNED VALUE
        list of :class:`Circle`, strongest first (by score, then radius); duplicates
        within one radius merged. An image without red discs gives an empty list.
    """
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3:
        raise InputError(
            f"find_red_circles: expected an (H, W, 3) BGR image, got "
            f"{getattr(image, 'shape', type(image))}"
        )
    if initial not in ("hough", "blobs"):
        raise InputError(f"initial must be 'hough' or 'blobs', got {initial!r}")
    H, W = image.shape[:2]
    x0 = y0 = 0
    x1, y1 = W, H
    if roi is not None:
        rx, ry, rw, rh = (round(v) for v in roi)
        x0, y0 = max(rx, 0), max(ry, 0)
        x1, y1 = min(rx + rw, W), min(ry + rh, H)
        if x1 - x0 < 4 or y1 - y0 < 4:
            return []
    plane = luma_plane(image)
    if plane is not None:
        # a JPEG's planes or its luma with colour on demand (stereodist.ycbcr): colour of
        # the window only; the edge fit runs on the stored luma (the whole plane's window)
        image = bgr_window(cast(YCbCrImage, image), x0, y0, x1, y1)
    elif roi is not None:
        image = image[y0:y1, x0:x1]
    mask = red_mask(image, min_redness=min_redness)
    if not mask.any():
        return []
    guesses = (_guesses_hough if initial == "hough" else _guesses_blobs)(
        mask, min_radius_px, max_radius_px
    )
    if not guesses:
        return []
    if plane is not None:
        gray, window = plane, (x0, y0, x1 - x0, y1 - y0)
    else:
        gray, window = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), (0, 0, x1 - x0, y1 - y0)
    found: list[Circle] = []
    for g in guesses:
        # Hough returns several circles per disc: refine each disc once
        if any(np.hypot(g[0] - o.x, g[1] - o.y) < o.radius for o in found):
            continue
        gg = (g[0], g[1], g[2], g[2], 0.0) if len(g) == 3 else g
        c = _refined(gray, window, gg, (0.0, 0.0), 15.0, refine_iterations, -1.0)
        if c is None or c.score < min_score:
            continue
        if not (min_radius_px <= c.radius <= max_radius_px):
            continue
        # the refined ellipse must be red inside (not e.g. a dark ring next to a disc)
        ix, iy = round(c.x), round(c.y)
        if not (0 <= iy < mask.shape[0] and 0 <= ix < mask.shape[1] and mask[iy, ix]):
            continue
        if any(np.hypot(c.x - o.x, c.y - o.y) < max(o.radius, c.radius) for o in found):
            continue
        found.append(c)
    found.sort(key=lambda c: (-round(c.score, 2), -c.radius))
    if x0 or y0:
        off = np.array([x0, y0], np.float64)
        found = [
            Circle(
                x=c.x + x0,
                y=c.y + y0,
                radius=c.radius,
                score=c.score,
                sigma_px=c.sigma_px,
                axes=c.axes,
                angle_deg=c.angle_deg,
                edge_px=c.edge_px + off,
            )
            for c in found
        ]
    return found


# A tracked disc is refined in one pass from its predicted ellipse, and re-centred
# once more only when the fit lands farther than this from the prediction: on the
# animated video (r = 5-8 px, constant-velocity prediction, median 0.04 px off) a
# second pass moves the centres by 0.0007 px (median), and the true-centre pixel
# error is the same (0.0146 vs 0.0144 px rms over 68 disc views); one pass is ~40 %
# of the tracked refine's instructions.
TRACK_RECENTRE_PX = 0.25


def track_red_circle(
    image: NDArray[np.uint8],
    guess: tuple[float, float, float, float, float],
    *,
    roi: tuple[int, int, int, int],
    min_radius_px: float = 3.0,
    max_radius_px: float = 80.0,
    min_redness: int = 40,
    min_score: float = 0.6,
    refine_iterations: int = 1,
    check_colour: bool = True,
) -> Circle | None:
    """A red disc refined from a known ellipse (e.g. the previous frame's), without the
    mask / blob stage of :func:`find_red_circles`.

    SYNOPSIS
        c = track_red_circle(img, (x, y, a, b, angle_rad), roi=(x0, y0, w, h))

    ARGUMENTS
        image: (H, W, 3) BGR uint8, or a :class:`~stereodist.ycbcr.YCbCrImage`
        (the fit runs on its luma plane). guess: ellipse (x, y, a, b, angle_rad) in
        full-image pixels, within about a third of the radius of the disc (the
        profiles' window is ±0.45 radius). roi: (x, y, w, h) window containing the
        disc (clipped to the image); only its pixels are read.
        check_colour: test that the fitted centre is red (:func:`is_red_at`); False
        leaves that to the caller (``targets.red_circles`` on a
        :class:`~stereodist.ycbcr.LumaImage`, whose colour costs a decode).
        Other options as in :func:`find_red_circles`.

    RETURNED VALUE
        The :class:`Circle` (full-image pixels) when the refinement passes the checks
        of :func:`find_red_circles` (score, radius range, red at the centre) and the
        centre stays inside the window; otherwise None (then search with
        :func:`find_red_circles`). Same fit as :func:`find_red_circles` started from
        its blob guess: refine_iterations passes (default one) re-centre the
        profiles; one more when the fit is farther than :data:`TRACK_RECENTRE_PX`
        from the guess, two more when farther than 0.1 radius (a disc that moved
        unpredictably).
    """
    H, W = image.shape[:2]
    rx, ry, rw, rh = (round(v) for v in roi)
    x0, y0 = max(rx, 0), max(ry, 0)
    x1, y1 = min(rx + rw, W), min(ry + rh, H)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    plane = luma_plane(image)
    gx, gy, ga, gb, gphi = guess
    if plane is not None:  # JPEG planes or luma (stereodist.ycbcr): the stored luma's window
        crop = None
        gray, window = plane, (x0, y0, x1 - x0, y1 - y0)
    else:
        crop = image[y0:y1, x0:x1]
        gray, window = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY), (0, 0, x1 - x0, y1 - y0)
    # refine_iterations passes; when the fit is farther than TRACK_RECENTRE_PX from the
    # guess (the disc moved unpredictably), one more pass re-centred on the fit, two
    # when farther than 0.1 radius (the profiles' window is ±0.45 radius; measured at
    # r = 5 px, 1.5 px off: 0.012 -> 0.008 px rms, the floor;
    # tests/targets/test_circles.py: within 0.01 px of the search): in the kernel
    c = _refined(
        gray,
        window,
        (gx - x0, gy - y0, ga, gb, gphi),
        (float(x0), float(y0)),
        15.0,
        refine_iterations,
        TRACK_RECENTRE_PX,
    )
    if c is None or c.score < min_score or not (min_radius_px <= c.radius <= max_radius_px):
        return None
    ix, iy = round(c.x), round(c.y)
    if not (0 <= iy - y0 < y1 - y0 and 0 <= ix - x0 < x1 - x0):
        return None
    if not check_colour:
        return c
    if crop is None:
        red = is_red_at(image, ix, iy, min_redness=min_redness)
    else:
        b_, g_, r_ = (int(v) for v in crop[iy - y0, ix - x0])
        red = _red(b_, g_, r_, min_redness)
    return c if red else None  # not red inside (e.g. a dark ring next to a disc)


def _red(b: int, g: int, r: int, min_redness: int) -> bool:
    gb = max(g, b)
    return r - gb >= min_redness and r >= 1.5 * gb  # red_mask's test, one pixel


def is_red_at(image: NDArray[np.uint8], x: int, y: int, *, min_redness: int = 40) -> bool:
    """:func:`red_mask`'s test at the one pixel (x, y) of a BGR image, a JPEG's planes
    or a :class:`~stereodist.ycbcr.LumaImage` (whose colour it decodes)."""
    if luma_plane(image) is not None:
        b, g, r = bgr_pixel(image, x, y)  # type: ignore[arg-type]
    else:
        b, g, r = (int(v) for v in image[y, x])
    return _red(b, g, r, min_redness)


# ----------------------------------------------------------------------------- matching
@dataclass(frozen=True)
class CircleMatch:
    """One left/right pair of circles. left, right: indices into the two lists;
    disparity_px, vertical_px: rectified ``x_l - x_r`` and ``y_l - y_r`` of the
    ellipse centres."""

    left: int
    right: int
    disparity_px: float
    vertical_px: float


def match_circles(
    rig: StereoRig,
    left: Sequence[Circle],
    right: Sequence[Circle],
    *,
    max_vertical_px: float = 2.5,
    depth_range_mm: tuple[float, float] = (30.0, 600.0),
    max_radius_ratio: float = 1.6,
) -> tuple[list[CircleMatch], list[str]]:
    """Pair circles of the left and right image along epipolar lines.

    A pair is a candidate when the rectified centres lie within ``max_vertical_px``
    of the same row, the disparity gives a depth inside ``depth_range_mm``, and the
    major semi-axes differ by less than ``max_radius_ratio``. Among one-to-one assignments of
    candidates that keep the left-to-right order of the discs in both images, the
    one with the most pairs (then the smallest vertical mismatch) wins; when two
    assignments with as many pairs remain, the ambiguous circles are not matched.

    ARGUMENTS
        rig: the calibrated rig. left, right: circles found in each raw image.

    RETURNED VALUE
        (matches, reasons): the pairs, sorted by left x; and one line of text per
        circle left unmatched or per ambiguity (empty when everything matched).
    """
    reasons: list[str] = []
    if not left and not right:
        return [], []
    rect = rectification_of(rig)
    rl = rectify_points(
        np.array([(c.x, c.y) for c in left], np.float64).reshape(-1, 2), rig.left, rect.R1, rect.P1
    )
    rr = rectify_points(
        np.array([(c.x, c.y) for c in right], np.float64).reshape(-1, 2),
        rig.right,
        rect.R2,
        rect.P2,
    )
    fB = rect.f_px * abs(rect.baseline_mm)
    d_min, d_max = fB / depth_range_mm[1], fB / depth_range_mm[0]
    cand: list[tuple[int, int, float, float]] = []
    for i, ci in enumerate(left):
        for j, cj in enumerate(right):
            d = float(rl[i, 0] - rr[j, 0])
            v = float(rl[i, 1] - rr[j, 1])
            # compare major axes: foreshortening of a tilted disc shrinks the minor
            # axis very differently in the two views, the major axis hardly
            si = ci.axes[0] if ci.axes[0] > 0 else ci.radius
            sj = cj.axes[0] if cj.axes[0] > 0 else cj.radius
            ratio = max(si, sj) / max(min(si, sj), 1e-9)
            if abs(v) <= max_vertical_px and d_min <= d <= d_max and ratio <= max_radius_ratio:
                cand.append((i, j, d, v))
    # enumerate order-preserving one-to-one assignments (few circles: brute force)
    best: list[tuple[int, float, tuple]] = []

    def extend(k: int, chosen: tuple, used_r: frozenset, cost: float) -> None:
        if k == len(cand):
            best.append((len(chosen), cost, chosen))
            return
        extend(k + 1, chosen, used_r, cost)
        i, j, _d, v = cand[k]
        if any(i == a for a, *_ in chosen) or j in used_r:
            return
        for a, b, *_ in chosen:  # order: x_left and x_right sorted alike
            if (rl[a, 0] - rl[i, 0]) * (rr[b, 0] - rr[j, 0]) <= 0:
                return
        extend(k + 1, (*chosen, cand[k]), used_r | {j}, cost + v * v)

    if len(cand) <= 16:
        extend(0, (), frozenset(), 0.0)
    else:
        reasons.append(f"too many candidate circle pairs ({len(cand)}) to match reliably")
        return [], reasons
    top_n = max(b[0] for b in best) if best else 0
    tops = [b for b in best if b[0] == top_n]
    chosen: tuple = ()
    amb_l: set[int] = set()
    amb_r: set[int] = set()
    if top_n:
        tops.sort(key=lambda b: b[1])
        chosen = tops[0][2]
        if len(tops) > 1 and tops[1][1] > 9.0 * tops[0][1] + 0.25:
            tops = tops[:1]  # the alternatives are clearly off the epipolar lines
        if len(tops) > 1:
            # keep only pairs every maximal assignment agrees on
            common = set(chosen)
            for b in tops[1:]:
                common &= set(b[2])
            amb_left = sorted({p[0] for b in tops for p in b[2]} - {p[0] for p in common})
            for i in amb_left:
                js = sorted({p[1] for b in tops for p in b[2] if p[0] == i})
                amb_r |= set(js)
                reasons.append(
                    f"ambiguous match: left circle at ({left[i].x:.1f}, {left[i].y:.1f}) fits "
                    f"right circles {', '.join(f'({right[j].x:.1f}, {right[j].y:.1f})' for j in js)} "
                    "along its epipolar line"
                )
            amb_l = set(amb_left)
            chosen = tuple(p for p in chosen if p in common)
    matched_l = {p[0] for p in chosen} | amb_l
    matched_r = {p[1] for p in chosen} | amb_r
    for i, c in enumerate(left):
        if i not in matched_l:
            reasons.append(
                f"left circle at ({c.x:.1f}, {c.y:.1f}) has no partner in the right image "
                f"(seen in one image only, or its epipolar/disparity check failed)"
            )
    for j, c in enumerate(right):
        if j not in matched_r:
            reasons.append(
                f"right circle at ({c.x:.1f}, {c.y:.1f}) has no partner in the left image "
                f"(seen in one image only, or its epipolar/disparity check failed)"
            )
    chosen = tuple(p for p in chosen if p[0] not in amb_l)
    matches = [CircleMatch(left=i, right=j, disparity_px=d, vertical_px=v) for i, j, d, v in chosen]
    matches.sort(key=lambda m: left[m.left].x)
    return matches, reasons


# ----------------------------------------------------------------------------- measurement
@dataclass(frozen=True, eq=False)
class CircleMeasurement:
    """Result of :func:`measure_red_circles`.

    valid: True iff exactly two discs were matched and triangulated.
    reason: None when valid, else one line saying why not.
    points_L: (M, 3) mm, frame L, of the M matched discs' centres (NaN if invalid).
    left_px, right_px: (M, 2) raw pixels of the discs' true centres (perspective
        corrected when asked), disparity_px, vertical_px: (M,) rectified.
    sigma_px_left, sigma_px_right: (M,) 1-σ of those pixels per axis.
    distance_mm, distance_sigma_mm: the distance of the two discs and its 1-σ
        (pixel noise + calibration σ when the rig carries it); None if not valid.
    circles_left, circles_right, matches, notes: the detections, the pairs and any
        matching notes (unmatched or ambiguous circles).
    """

    valid: bool
    reason: str | None
    points_L: NDArray[np.float64]
    left_px: NDArray[np.float64]
    right_px: NDArray[np.float64]
    disparity_px: NDArray[np.float64]
    vertical_px: NDArray[np.float64]
    sigma_px_left: NDArray[np.float64]
    sigma_px_right: NDArray[np.float64]
    distance_mm: float | None
    distance_sigma_mm: float | None
    circles_left: list[Circle]
    circles_right: list[Circle]
    matches: list[CircleMatch]
    notes: list[str]

    def to_json(self) -> dict:
        """The ``measure --json`` object: valid, reason, points, distance_mm, distance_sigma_mm."""
        pts = []
        for k in range(len(self.matches)):
            X = self.points_L[k]
            pts.append(
                {
                    "xyz_mm": [float(v) for v in X] if np.all(np.isfinite(X)) else None,
                    "left_px": [float(v) for v in self.left_px[k]],
                    "right_px": [float(v) for v in self.right_px[k]],
                    "disparity_px": float(self.disparity_px[k]),
                }
            )
        return {
            "valid": bool(self.valid),
            "reason": self.reason,
            "points": pts,
            "distance_mm": self.distance_mm,
            "distance_sigma_mm": self.distance_sigma_mm,
        }


def measure_red_circles(
    rig: StereoRig,
    left: NDArray[np.uint8],
    right: NDArray[np.uint8],
    *,
    correct_perspective: bool = True,
    include_calibration_sigma: bool = True,
    roi_left: tuple[int, int, int, int] | None = None,
    roi_right: tuple[int, int, int, int] | None = None,
    max_vertical_px: float = 2.5,
    initial: str = "blobs",
) -> CircleMeasurement:
    """Distance between the two red discs of a raw image pair, with its 1-σ.

    SYNOPSIS
        m = measure_red_circles(rig, left_bgr, right_bgr)
        if m.valid: print(m.distance_mm, m.distance_sigma_mm)

    ARGUMENTS
        rig: the calibrated rig (its image size must match the images).
        left, right: (H, W, 3) BGR raw images.
        correct_perspective: use the discs' true centres (:func:`true_centre_pixels`)
            instead of the ellipse centres.
        include_calibration_sigma: add the rig's calibration σ (``rig.sigma``) to the
            distance's σ.
        roi_left, roi_right: optional search windows (x, y, w, h).
        max_vertical_px: epipolar tolerance of the matcher.
        initial: first guess of :func:`find_red_circles`.

    RETURNED VALUE
        A :class:`CircleMeasurement`; ``valid`` is False (with a reason) unless
        exactly two discs were matched. Raises InputError for images whose size does
        not fit the rig.
    """
    w, h = rig.image_size
    for name, img in (("left", left), ("right", right)):
        if img.ndim != 3 or img.shape[2] != 3:
            raise InputError(f"{name} image: expected (H, W, 3) BGR, got shape {img.shape}")
        if (img.shape[1], img.shape[0]) != (w, h):
            raise InputError(
                f"{name} image is {img.shape[1]}x{img.shape[0]} but the rig was calibrated "
                f"for {w}x{h}"
            )
    cl = find_red_circles(left, roi=roi_left, initial=initial)
    cr = find_red_circles(right, roi=roi_right, initial=initial)
    matches, notes = match_circles(rig, cl, cr, max_vertical_px=max_vertical_px)
    M = len(matches)
    qL = np.array([cl[m.left].centre for m in matches]).reshape(-1, 2)
    qR = np.array([cr[m.right].centre for m in matches]).reshape(-1, 2)
    sL = np.array([cl[m.left].sigma_px for m in matches])
    sR = np.array([cr[m.right].sigma_px for m in matches])
    if correct_perspective:
        for k, m in enumerate(matches):
            tc = true_centre_pixels(rig, cl[m.left].edge_px, cr[m.right].edge_px)
            if tc is not None:
                qL[k], qR[k] = tc[0], tc[1]
    tri = triangulate(rig, qL, qR)
    reason: str | None = None
    if M != 2:
        if M == 0 and not cl and not cr:
            reason = "no red circles found in either image"
        else:
            reason = (
                f"expected exactly 2 matched red circles, matched {M} "
                f"(found {len(cl)} left, {len(cr)} right)"
            )
            if notes:
                reason += ": " + "; ".join(notes)
    elif not tri.valid.all():
        reason = "a matched circle pair has a non-positive disparity"
    dist = sig = None
    if reason is None:
        dist = float(np.linalg.norm(tri.points_L[0] - tri.points_L[1]))
        sig = distance_sigma(
            rig, qL, qR, sL, sR, include_calibration=include_calibration_sigma
        ).total_mm
    return CircleMeasurement(
        valid=reason is None,
        reason=reason,
        points_L=tri.points_L,
        left_px=qL,
        right_px=qR,
        disparity_px=tri.disparity_px,
        vertical_px=tri.vertical_px,
        sigma_px_left=sL,
        sigma_px_right=sR,
        distance_mm=dist,
        distance_sigma_mm=sig,
        circles_left=cl,
        circles_right=cr,
        matches=matches,
        notes=notes,
    )
