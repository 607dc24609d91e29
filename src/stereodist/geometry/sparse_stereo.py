"""Sparse stereo: a rig's point-wise rectification and triangulation, never whole images.

:class:`SparseStereo` holds a rig and its rectification and maps *detected pixels*
(raw, distorted) to rectified coordinates, disparities, 3D points in the left camera
frame L and their covariances. Rectifying a point costs a few microseconds
(``cv2.undistortPoints`` with R, P); remapping a 640x480 image costs milliseconds
(docs/live.md has the numbers).

SYNOPSIS
    >>> import numpy as np
    >>> from stereodist.rig import Camera, StereoRig
    >>> K = np.array([[350.0, 0, 319.5], [0, 350, 239.5], [0, 0, 1]])
    >>> cam = Camera(K=K, dist=np.zeros(5), image_size=(640, 480))
    >>> rig = StereoRig(left=cam, right=cam, R=np.eye(3), T=np.array([-60.0, 0, 0]))
    >>> st = SparseStereo(rig)
    >>> X = np.array([[10.0, 5.0, 150.0]])
    >>> xl, xr = cam.project(X), cam.project(X + rig.T)
    >>> st.triangulate(st.rectify_left(xl), st.rectify_right(xr)).round(6).tolist()
    [[10.0, 5.0, 150.0]]
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.geometry.lens_kernels import lens_vector
from stereodist.geometry.sparse_stereo_kernels import (
    rectify_k,
    triangulate_cov_k,
    triangulate_k,
)
from stereodist.geometry.triangulation import FAST_UNDISTORT_CRITERIA, rectification_of
from stereodist.jit import warm
from stereodist.rig import StereoRig


def disparity_range(
    f_px: float, baseline_mm: float, depth_range_mm: tuple[float, float]
) -> tuple[float, float]:
    """Plausible rectified disparity range (px) for depths in ``depth_range_mm``.

    ``d = f·B / z``: the far end of the range gives the smallest disparity.

    >>> disparity_range(350.0, 60.0, (50.0, 300.0))
    (70.0, 420.0)
    """
    lo, hi = depth_range_mm
    fb = float(f_px) * float(baseline_mm)
    return fb / hi, fb / lo


def pack_view(cam: Any, R: ArrayLike, P: ArrayLike) -> NDArray[np.float64]:
    """(46,) one view's parameters for :func:`rectify_point_k`: the lens vector and RR."""
    P3 = np.asarray(P, np.float64)[:, :3]
    R3 = np.asarray(R, np.float64)
    # RR = P3 @ R3 summed in OpenCV's order (plain loops)
    RR = [sum(P3[a, c] * R3[c, b] for c in range(3)) for a in range(3) for b in range(3)]
    return np.concatenate([lens_vector(cam), RR])


class SparseStereo:
    """Point-wise rectification and triangulation for one rig.

    ARGUMENTS
        rig: the calibrated rig; its attached rectification is used, or a Bouguet
            rectification is computed (uncropped, so every raw pixel maps somewhere).
        depth_range_mm: the working range (min, max) of depths, which sets
            :attr:`disparity_px_range`, the plausible disparities.
    """

    def __init__(
        self, rig: StereoRig, *, depth_range_mm: tuple[float, float] = (50.0, 300.0)
    ) -> None:
        self.rig = rig
        self.rect = rectification_of(rig)
        if self.rect.method != "bouguet":
            from stereodist.errors import InputError

            raise InputError("the live path needs a Bouguet (rotation) rectification, got hartley")
        r = self.rect
        self.f_px = r.f_px
        self.baseline_mm = abs(r.baseline_mm)
        self._R1T = r.R1.T
        self.disparity_px_range = disparity_range(self.f_px, self.baseline_mm, depth_range_mm)
        self._Pinv = [np.linalg.inv(r.P1[:, :3]), np.linalg.inv(r.P2[:, :3])]
        # Triangulation as one (4, 5) matrix on [x_L', y_L', x_R', y_R', 1]: the
        # homogeneous point Q [x_L', (y_L' + y_R') / 2, x_L' - x_R', 1], its first
        # three rows rotated into frame L (R1ᵀ); and, for the covariance, the constant
        # part R1ᵀ Q[:3, :3] of dX_L / d(x, y, d) and Q's last row.
        C = np.array(
            [[1, 0, 0, 0, 0], [0, 0.5, 0, 0.5, 0], [1, 0, -1, 0, 0], [0, 0, 0, 0, 1]], np.float64
        )
        Qh = r.Q.copy()
        Qh[:3] = self._R1T @ Qh[:3]
        self._K5T = np.ascontiguousarray((Qh @ C).T)  # (5, 4)
        self._RQ = np.ascontiguousarray(self._R1T @ r.Q[:3, :3])
        self._q3 = r.Q[3, :3].copy()
        # rectification of points (rectify_point_k): per view, the lens vector and RR =
        # P[:, :3] @ R (as OpenCV computes it), packed in one (46,) array
        self._rect_pack = [
            pack_view(rig.left, r.R1, r.P1),
            pack_view(rig.right, r.R2, r.P2),
        ]
        _type, count, eps = FAST_UNDISTORT_CRITERIA
        self._crit = (int(count), float(eps))
        self._tc = np.concatenate([self._K5T.ravel(), self._RQ.ravel(), self._q3, *self._rect_pack])
        # compile the kernels now, not on the first pair
        warm(rectify_k, np.zeros((1, 2)), self._rect_pack[0], *self._crit)
        one = np.ones((1, 2))
        warm(triangulate_k, one, one, self._K5T)
        warm(triangulate_cov_k, one, one, one, one, np.ones(1), self._tc, *self._crit)

    # -- raw <-> rectified ------------------------------------------------------------
    def rectify_left(self, px: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) raw left pixels -> (N, 2) rectified left pixels."""
        return self._rectify(px, 0)

    def rectify_right(self, px: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) raw right pixels -> (N, 2) rectified right pixels."""
        return self._rectify(px, 1)

    def _rectify(self, px: ArrayLike, i: int) -> NDArray[np.float64]:
        """Raw pixels of view ``i`` (0 left, 1 right) -> rectified: what
        :func:`~stereodist.geometry.triangulation.rectify_points` gives
        (``cv2.undistortPoints`` with ``FAST_UNDISTORT_CRITERIA``), compiled
        (:func:`rectify_k`: the same iteration, ~1 µs instead of ~12 µs)."""
        p = np.ascontiguousarray(px, np.float64).reshape(-1, 2)
        return rectify_k(p, self._rect_pack[i], self._crit[0], self._crit[1])

    def unrectify(self, uv: ArrayLike, *, side: str) -> NDArray[np.float64]:
        """(..., 2) rectified pixels -> (..., 2) raw (distorted) pixels of ``side``.

        The exact inverse of :meth:`rectify_left` / :meth:`rectify_right`: a
        rectified pixel is a ray in the rectified frame, rotated back and projected
        through the camera's distortion.
        """
        uv = np.asarray(uv, np.float64)
        i = 0 if side == "left" else 1
        cam = self.rig.left if i == 0 else self.rig.right
        Rr = self.rect.R1 if i == 0 else self.rect.R2
        h = np.concatenate([uv, np.ones((*uv.shape[:-1], 1))], axis=-1)
        rays = h @ (Rr.T @ self._Pinv[i]).T
        return cam.project(rays)

    def rectify_jacobians(self, px: ArrayLike, *, side: str, h: float = 0.5) -> NDArray[np.float64]:
        """(N, 2, 2) Jacobians d(rectified)/d(raw) at raw pixels ``px`` (central differences)."""
        p = np.asarray(px, np.float64).reshape(-1, 2)
        n = len(p)
        offs = np.array([[h, 0], [-h, 0], [0, h], [0, -h]])
        q = (p[:, None, :] + offs[None]).reshape(-1, 2)
        r = (self.rectify_left(q) if side == "left" else self.rectify_right(q)).reshape(n, 4, 2)
        J = np.empty((n, 2, 2))
        J[:, :, 0] = (r[:, 0] - r[:, 1]) / (2 * h)
        J[:, :, 1] = (r[:, 2] - r[:, 3]) / (2 * h)
        return J

    # -- rectified -> 3D ----------------------------------------------------------------
    def triangulate(self, rect_left: ArrayLike, rect_right: ArrayLike) -> NDArray[np.float64]:
        """(N, 2) rectified left and right pixels -> (N, 3) points in frame L (mm).

        The rectified y of the two views is averaged; the disparity is
        ``x_L' - x_R'``. Points with zero disparity give infinities.
        """
        rl = np.ascontiguousarray(rect_left, np.float64).reshape(-1, 2)
        rr = np.ascontiguousarray(rect_right, np.float64).reshape(-1, 2)
        return triangulate_k(rl, rr, self._K5T)

    def triangulate_with_covariance(
        self,
        raw_left: ArrayLike,
        raw_right: ArrayLike,
        rect_left: ArrayLike,
        rect_right: ArrayLike,
        sigma_px: ArrayLike,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`triangulate` and :meth:`covariance` of the same points in one call:
        ``(X (N, 3), C (N, 3, 3))`` (the live path's per-pair call)."""
        rl = np.ascontiguousarray(rect_left, np.float64).reshape(-1, 2)
        rr = np.ascontiguousarray(rect_right, np.float64).reshape(-1, 2)
        n = len(rl)
        s2 = np.asarray(sigma_px, np.float64) ** 2  # () or (n,)
        s2 = np.full(n, float(s2)) if s2.ndim == 0 else np.ascontiguousarray(s2.reshape(n))
        pl = np.ascontiguousarray(raw_left, np.float64).reshape(-1, 2)
        pr = np.ascontiguousarray(raw_right, np.float64).reshape(-1, 2)
        return triangulate_cov_k(pl, pr, rl, rr, s2, self._tc, *self._crit)

    def covariance(
        self,
        raw_left: ArrayLike,
        raw_right: ArrayLike,
        rect_left: ArrayLike,
        rect_right: ArrayLike,
        sigma_px: ArrayLike,
    ) -> NDArray[np.float64]:
        """(N, 3, 3) covariances (mm²) in frame L of triangulated points.

        First-order propagation of isotropic raw-pixel noise ``sigma_px`` ((N,) or a
        scalar, px, independent in each view and coordinate) through rectification
        and triangulation: ``σ² (G_L G_Lᵀ + G_R G_Rᵀ)`` with ``G_V = M_V J_V``, J_V the
        (2, 2) rectification Jacobian of view V at the raw pixel and M_V the (3, 2)
        derivative of the frame-L point with respect to that view's rectified pixel,
        ``M = dX_L/d(x, y, d) · d(x, y, d)/d(x_L', y_L', x_R', y_R')`` with
        ``dX_L/d(x, y, d) = (R1ᵀ Q[:3, :3] - X_L Q[3, :3]) / w``; ``d(x, y, d) /
        d(x_L', y_L') = [[1, 0], [0, 1/2], [1, 0]]``, ``/ d(x_R', y_R') = [[0, 0], [0,
        1/2], [-1, 0]]`` (compiled: :func:`triangulate_cov_k`).
        """
        return self.triangulate_with_covariance(
            raw_left, raw_right, rect_left, rect_right, sigma_px
        )[1]
