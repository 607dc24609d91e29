"""A user-given scene point: matched left -> right by NCC along the epipolar line, tracked.

The user names a pixel of the raw left image (``point:X,Y``). On every pair:

1. **Track in the left view.** The template taken around the point on the first pair
   is searched (normalised cross-correlation, ``cv2.matchTemplate`` with
   ``TM_CCOEFF_NORMED``) in a small window around its last position; the peak is
   refined to sub-pixel by a 2D quadratic fit of the 3x3 NCC values around it.
2. **Match into the right view along the epipolar line of the rectified pair.** A small
   patch of the *rectified* left view around the point and a strip of the *rectified*
   right view along the same row (disparities of the working range, a few rows either
   side) are resampled locally from the raw images: each rectified pixel is mapped to
   its raw pixel (rotate back, distort) and sampled bilinearly. Whole images are never
   remapped. The NCC peak in the strip, refined by the same 2D quadratic fit, gives the
   disparity and the vertical mismatch (which the safety rules check).
3. A match is refused when the best NCC is below ``min_ncc`` (occluded / not seen:
   the point is in one view only) or a second peak, away from the first, comes within
   ``ambiguity_margin`` of it (repetitive texture: ambiguous).

SYNOPSIS
    >>> import numpy as np
    >>> yy, xx = np.mgrid[0:3, 0:3]
    >>> quadratic_peak(-((yy - 1.2) ** 2 + (xx - 0.9) ** 2))   # (dy, dx) from the centre
    (0.2, -0.1)
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any, ClassVar

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.geometry.image_kernels import bilinear
from stereodist.targets.base import Observation, register

if TYPE_CHECKING:
    from stereodist.geometry.sparse_stereo import SparseStereo

# Least-squares fit of f = a + b x + c y + d x² + e xy + g y² on the 3x3 grid x, y in -1..1.
_GX, _GY = np.meshgrid([-1.0, 0.0, 1.0], [-1.0, 0.0, 1.0])
_A = np.stack(
    [np.ones(9), _GX.ravel(), _GY.ravel(), _GX.ravel() ** 2, (_GX * _GY).ravel(), _GY.ravel() ** 2],
    1,
)
_PINV = np.linalg.pinv(_A)


def quadratic_peak(values: NDArray[np.floating]) -> tuple[float, float]:
    """Sub-pixel offset (dy, dx) of the extremum of a 2D quadratic fitted to (3, 3) values.

    The offset is relative to the centre sample, clipped to ±1 px (rows first, like
    the array). Falls back to separate parabolas when the 2D fit is degenerate.
    """
    v = np.asarray(values, np.float64).reshape(9)
    _, b, c, d, e, g = _PINV @ v
    H = np.array([[2 * d, e], [e, 2 * g]])
    det = np.linalg.det(H)
    if det > 1e-12 and d < 0:
        dx, dy = -np.linalg.solve(H, [b, c])
    else:  # separable parabolas
        m = np.asarray(values, np.float64).reshape(3, 3)
        den_x = m[1, 0] - 2 * m[1, 1] + m[1, 2]
        den_y = m[0, 1] - 2 * m[1, 1] + m[2, 1]
        dx = 0.5 * (m[1, 0] - m[1, 2]) / den_x if den_x < 0 else 0.0
        dy = 0.5 * (m[0, 1] - m[2, 1]) / den_y if den_y < 0 else 0.0
    return round(float(np.clip(dy, -1, 1)), 12), round(float(np.clip(dx, -1, 1)), 12)


def _gray(
    img: NDArray[np.uint8], x0: int, y0: int, x1: int, y1: int
) -> tuple[NDArray[np.float32], int, int]:
    """Float gray crop [y0:y1, x0:x1] (clipped to the image), with its origin."""
    H, W = img.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    sub = img[y0:y1, x0:x1]
    if sub.ndim == 3:
        sub = cv2.cvtColor(sub, cv2.COLOR_BGR2GRAY)
    return sub.astype(np.float32), x0, y0


def _ncc_peak(res: NDArray[np.float32]) -> tuple[int, int, float, float, float]:
    """(row, col, peak, dy, dx) of an NCC map, with a quadratic sub-pixel offset."""
    r, c = np.unravel_index(int(np.argmax(res)), res.shape)
    peak = float(res[r, c])
    dy = dx = 0.0
    if 0 < r < res.shape[0] - 1 and 0 < c < res.shape[1] - 1:
        dy, dx = quadratic_peak(res[r - 1 : r + 2, c - 1 : c + 2])
    elif 0 < c < res.shape[1] - 1:
        row = res[r, c - 1 : c + 2]
        den = row[0] - 2 * row[1] + row[2]
        dx = float(np.clip(0.5 * (row[0] - row[2]) / den, -1, 1)) if den < 0 else 0.0
    return int(r), int(c), peak, dy, dx


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_POINT_ARG = re.compile(rf"^({_NUM}),({_NUM})$")


@register(
    "point",
    syntax="point:X,Y",
    help="the scene point at raw left pixel (X, Y), matched into the right view and tracked",
)
class PointTarget:
    """Target: the scene point at raw left pixel ``(x, y)`` on the first pair.

    ARGUMENTS
        x, y: raw left pixel (px). name: target name (default ``point:X,Y``).
        patch_radius: NCC patch half-size (px); the patch is (2r+1)².
        search_radius: left-view tracking window half-size around the last position (px).
        min_ncc: a match below this NCC is "not found".
        ambiguity_margin: a second NCC peak (more than ``patch_radius`` px from the
            first) within this margin of the best makes the match ambiguous.
        rows: the right strip covers ±rows rectified rows around the epipolar line, so a
            flexed rig shows up as a vertical mismatch instead of a bad match.
        sigma_px: 1-σ of the matched positions (px) for the error propagation.
    """

    def __init__(
        self,
        x: float,
        y: float,
        *,
        name: str | None = None,
        patch_radius: int = 7,
        search_radius: int = 12,
        min_ncc: float = 0.8,
        ambiguity_margin: float = 0.05,
        rows: int = 2,
        sigma_px: float = 0.1,
    ) -> None:
        self.start = np.array([float(x), float(y)])
        self.name = name or f"point:{x:g},{y:g}"
        self.names = (self.name,)
        self.r = int(patch_radius)
        self.search = int(search_radius)
        self.min_ncc = float(min_ncc)
        self.margin = float(ambiguity_margin)
        self.rows = int(rows)
        self.sigma_px = float(sigma_px)
        self._template: NDArray[np.float32] | None = None
        self._t_offset = np.zeros(2)  # user pixel minus the template's integer centre
        self._pos: NDArray[np.float64] | None = None
        self._disp: float | None = None

    kind: ClassVar[str] = "point"

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> PointTarget:
        """``point:X,Y`` (raw left pixel; the target's name is the spec text). No
        options are used. Raises InputError."""
        m = _POINT_ARG.match((arg or "").replace(" ", ""))
        if m is None:
            raise InputError(f"--targets: cannot parse 'point:{arg or ''}' (expected point:X,Y)")
        return cls(float(m.group(1)), float(m.group(2)), name=f"point:{arg}")

    def reset(self) -> None:
        """Forget the tracked position (the template of the first pair is kept)."""
        self._pos = None
        self._disp = None

    # -- left view ---------------------------------------------------------------------
    def _track_left(self, left: NDArray[np.uint8]) -> NDArray[np.float64] | None:
        r = self.r
        if self._template is None:
            x, y = self.start
            ix, iy = round(x), round(y)
            g, _, _ = _gray(left, ix - r, iy - r, ix + r + 1, iy + r + 1)
            if g.shape != (2 * r + 1, 2 * r + 1) or float(g.std()) < 2.0:
                return None  # at the border, or no texture to track
            self._template = g
            self._pos = np.array([float(ix), float(iy)])
            self._t_offset = np.array([x - ix, y - iy])
            return self.start.copy()
        centre = self._pos if self._pos is not None else self.start
        s = self.search if self._pos is not None else 3 * self.search
        cx, cy = round(centre[0]), round(centre[1])
        g, x0, y0 = _gray(left, cx - s - r, cy - s - r, cx + s + r + 1, cy + s + r + 1)
        if g.shape[0] < 2 * r + 3 or g.shape[1] < 2 * r + 3:
            return None
        res = cv2.matchTemplate(g, self._template, cv2.TM_CCOEFF_NORMED)
        row, col, peak, dy, dx = _ncc_peak(res)
        if peak < self.min_ncc:
            self._pos = None
            return None
        pos = np.array([x0 + col + r + dx, y0 + row + r + dy])
        self._pos = pos
        return pos + self._t_offset

    # -- right view ----------------------------------------------------------------------
    def match_right(
        self,
        left: NDArray[np.uint8],
        right: NDArray[np.uint8],
        p_left: NDArray[np.float64],
        stereo: SparseStereo,
    ) -> tuple[
        NDArray[np.float64] | None,
        NDArray[np.float64] | None,
        NDArray[np.float64] | None,
        bool,
        str,
    ]:
        """Match raw left pixel ``p_left`` into the right view along the rectified row.

        RETURNED VALUE
            ``(rect_left (2,), rect_right (2,) or None, right_px (2,) or None,
            ambiguous, note)``.
        """
        r, rows = self.r, self.rows
        uL = stereo.rectify_left(p_left[None])[0]
        # left rectified patch, resampled from the raw left image
        k = np.arange(-r, r + 1, dtype=np.float64)
        gx, gy = np.meshgrid(k + uL[0], k + uL[1])
        raw = stereo.unrectify(np.stack([gx, gy], -1), side="left")
        lo = np.floor(np.nanmin(raw.reshape(-1, 2), axis=0)).astype(int) - 1
        hi = np.ceil(np.nanmax(raw.reshape(-1, 2), axis=0)).astype(int) + 2
        gL, ox, oy = _gray(left, lo[0], lo[1], hi[0], hi[1])
        patch, ok = bilinear(gL, raw - np.array([ox, oy]))
        if not ok.all() or float(patch.std()) < 2.0:
            return uL, None, None, False, "no texture / at the border"
        # right strip along the epipolar line
        dmin, dmax = stereo.disparity_px_range
        if self._disp is not None:
            dmin, dmax = max(dmin, self._disp - 12), min(dmax, self._disp + 12)
        c0 = uL[0] - dmax - r
        c1 = uL[0] - dmin + r
        cols = np.arange(np.floor(c0), np.ceil(c1) + 1)
        rws = np.arange(-r - rows, r + rows + 1, dtype=np.float64) + uL[1]
        sx, sy = np.meshgrid(cols, rws)
        raw_r = stereo.unrectify(np.stack([sx, sy], -1), side="right")
        finite = np.isfinite(raw_r).all(-1)
        if not finite.any():
            return uL, None, None, False, "epipolar strip outside the right image"
        lo = np.floor(raw_r[finite].min(axis=0)).astype(int) - 1
        hi = np.ceil(raw_r[finite].max(axis=0)).astype(int) + 2
        gR, ox, oy = _gray(right, lo[0], lo[1], hi[0], hi[1])
        if gR.size == 0:
            return uL, None, None, False, "epipolar strip outside the right image"
        strip, _ = bilinear(gR, raw_r - np.array([ox, oy]))
        if strip.shape[1] < patch.shape[1]:
            return uL, None, None, False, "epipolar strip too short"
        res = cv2.matchTemplate(strip, patch, cv2.TM_CCOEFF_NORMED)
        row, col, peak, dy, dx = _ncc_peak(res)
        if peak < self.min_ncc:
            return uL, None, None, False, f"best NCC {peak:.2f} < {self.min_ncc:.2f}"
        prof = res.max(axis=0)
        far = np.abs(np.arange(prof.size) - col) > r
        if far.any() and float(prof[far].max()) > peak - self.margin:
            return uL, None, None, True, "second NCC peak within the ambiguity margin"
        uR = np.array([cols[0] + col + r + dx, rws[0] + row + r + dy])
        uR = self._refine(stereo, right, patch, uR)
        pR = stereo.unrectify(uR[None], side="right")[0]
        self._disp = float(uL[0] - uR[0])
        return uL, uR, pR, False, ""

    def _refine(
        self,
        stereo: SparseStereo,
        right: NDArray[np.uint8],
        patch: NDArray[np.float32],
        uR: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Gauss-Newton (Lucas-Kanade) refinement of the rectified right position ``uR``.

        Minimises the difference of the gain/offset-normalised patches over a 2D
        translation; removes the peak-locking bias of the quadratic NCC fit.
        """
        r = self.r
        k = np.arange(-r, r + 1, dtype=np.float64)
        gx, gy = np.meshgrid(k, k)
        grid = np.stack([gx, gy], -1)
        pl = (patch - patch.mean()) / max(float(patch.std()), 1e-6)
        offs = np.array([[0, 0], [0.5, 0], [-0.5, 0], [0, 0.5], [0, -0.5]])
        u = uR.astype(np.float64).copy()
        for _ in range(6):
            pts = grid[None] + u + offs[:, None, None, :]
            raw = stereo.unrectify(pts, side="right")
            if not np.isfinite(raw).all():
                return uR
            lo = np.floor(raw.reshape(-1, 2).min(axis=0)).astype(int) - 1
            hi = np.ceil(raw.reshape(-1, 2).max(axis=0)).astype(int) + 2
            g, ox, oy = _gray(right, lo[0], lo[1], hi[0], hi[1])
            vals, ok = bilinear(g, raw - np.array([ox, oy]))
            if not ok.all():
                return uR
            c = vals[0]
            sd = max(float(c.std()), 1e-6)
            pn = (c - c.mean()) / sd
            J = np.stack([(vals[1] - vals[2]).ravel() / sd, (vals[3] - vals[4]).ravel() / sd], 1)
            delta, *_ = np.linalg.lstsq(J, (pl - pn).ravel(), rcond=None)
            if not np.all(np.isfinite(delta)) or np.abs(delta).max() > 1.5:
                return uR
            u += delta
            if np.abs(delta).max() < 1e-3:
                break
        if np.abs(u - uR).max() > 1.0:
            return uR
        return u

    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: SparseStereo
    ) -> list[Observation]:
        """One observation (see the module docstring)."""
        obs = Observation(self.name, kind=self.kind, sigma_px=self.sigma_px)
        pL = self._track_left(left)
        if pL is None:
            obs.note = "lost in the left view"
            self._disp = None
            return [obs]
        obs.left_px = pL
        uL, uR, pR, amb, note = self.match_right(left, right, pL, stereo)
        obs.rect_left = uL
        obs.rect_right = uR
        obs.right_px = pR
        obs.ambiguous = amb
        obs.note = note
        if pR is None:
            self._disp = None
        return [obs]
