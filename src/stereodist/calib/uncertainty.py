"""Covariance of a joint stereo calibration from the Jacobian of its residuals.

OpenCV's Python ``stereoCalibrateExtended`` returns no standard deviations, and
``calibrateCameraExtended``'s are per camera only. Here the full Gauss-Newton
covariance of the joint problem is built from ``projectPoints``' analytic Jacobians
(chained through ``composeRT`` for the right camera):

    parameters p = [fx, fy, cx, cy, dist... (left), same (right), om (3), T (3),
                    board pose rvec, tvec of each view in the left camera (6 each)]
    residuals r  = projected - detected corners, both cameras, all views
    Cov(p) = s² (JᵀJ)⁻¹,  s² = Σr² / (m - n)

i.e. scaled by the residual variance (the same scaling OpenCV's
``calibrateCameraExtended`` uses, verified in tests/calib/test_uncertainty.py), not
assuming 1-px noise. The baseline's σ comes from ``T``'s 3x3 covariance block:
``σ_B² = gᵀ Σ_T g`` with ``g = T / |T|``. docs/calibration.md compares these σ with a
Monte Carlo over rendered calibration sets.

SYNOPSIS
    cov = stereo_covariance(obj, img_l, img_r, K1, D1, K2, D2, R, T, rvecs, tvecs)
    cov.sigma["baseline_mm"]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

DIST_NAMES = (
    "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tx", "ty"
)  # fmt: skip


@dataclass(frozen=True)
class StereoCovariance:
    """Covariance of the rig parameters (views' board poses marginalised out).

    names: parameter names (``fx_left``, ..., ``rx``, ``ry``, ``rz``, ``tx_mm``,
        ``ty_mm``, ``tz_mm``). cov: (P, P) covariance in the parameters' units.
    sigma: 1-σ of every named parameter plus ``baseline_mm``.
    residual_sigma_px: s, the residual standard deviation per coordinate.
    dof: m - n, the residual degrees of freedom.
    """

    names: tuple[str, ...]
    cov: NDArray[np.float64]
    sigma: dict[str, float]
    residual_sigma_px: float
    dof: int


def _free_dist(n_dist: int, fixed: Sequence[int]) -> list[int]:
    return [i for i in range(n_dist) if i not in set(fixed)]


def stereo_covariance(
    object_points: Sequence[NDArray],
    image_points_left: Sequence[NDArray],
    image_points_right: Sequence[NDArray],
    K1: NDArray,
    D1: NDArray,
    K2: NDArray,
    D2: NDArray,
    R: NDArray,
    T: NDArray,
    rvecs: Sequence[NDArray],
    tvecs: Sequence[NDArray],
    *,
    fixed_dist: Sequence[int] = (),
) -> StereoCovariance:
    """Gauss-Newton covariance of a joint stereo calibration at its optimum.

    ARGUMENTS
        object_points: per view (N_i, 3) board points (mm).
        image_points_left, image_points_right: per view (N_i, 2) detected corners (px).
        K1, D1, K2, D2, R, T: the solution (``x_R = R x_L + T``, mm).
        rvecs, tvecs: per view board pose in the left camera (the solution's).
        fixed_dist: indices of distortion coefficients held fixed in the solve (e.g.
            (4,) for a fixed k3); they are not parameters.

    RETURNED VALUE
        :class:`StereoCovariance`.
    """
    D1 = np.asarray(D1, np.float64).ravel()
    D2 = np.asarray(D2, np.float64).ravel()
    nd = D1.size
    free = _free_dist(nd, fixed_dist)
    n_intr = 4 + len(free)
    n_views = len(object_points)
    n_par = 2 * n_intr + 6 + 6 * n_views
    om = cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel()
    T = np.asarray(T, np.float64).ravel()
    rows_J, rows_r = [], []
    icol = 2 * n_intr + 6
    for v in range(n_views):
        obj = np.asarray(object_points[v], np.float64).reshape(-1, 1, 3)
        n = obj.shape[0]
        rv = np.asarray(rvecs[v], np.float64).ravel()
        tv = np.asarray(tvecs[v], np.float64).ravel()
        # left camera
        q, j = cv2.projectPoints(obj, rv, tv, np.asarray(K1, np.float64), D1)
        Jl = np.zeros((2 * n, n_par))
        Jl[:, 0:4] = j[:, 6:10]
        Jl[:, 4:n_intr] = j[:, 10:][:, free]
        Jl[:, icol + 6 * v : icol + 6 * v + 3] = j[:, 0:3]
        Jl[:, icol + 6 * v + 3 : icol + 6 * v + 6] = j[:, 3:6]
        rows_J.append(Jl)
        rows_r.append((q.reshape(-1, 2) - np.asarray(image_points_left[v]).reshape(-1, 2)).ravel())
        # right camera: pose composed with the rig's (om, T)
        r3, t3, dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = cv2.composeRT(
            rv, tv, om, T
        )
        q, j = cv2.projectPoints(obj, r3, t3, np.asarray(K2, np.float64), D2)
        Jr = np.zeros((2 * n, n_par))
        Jr[:, n_intr : n_intr + 4] = j[:, 6:10]
        Jr[:, n_intr + 4 : 2 * n_intr] = j[:, 10:][:, free]
        dpdr, dpdt = j[:, 0:3], j[:, 3:6]
        Jr[:, 2 * n_intr : 2 * n_intr + 3] = dpdr @ dr3dr2 + dpdt @ dt3dr2
        Jr[:, 2 * n_intr + 3 : 2 * n_intr + 6] = dpdr @ dr3dt2 + dpdt @ dt3dt2
        Jr[:, icol + 6 * v : icol + 6 * v + 3] = dpdr @ dr3dr1 + dpdt @ dt3dr1
        Jr[:, icol + 6 * v + 3 : icol + 6 * v + 6] = dpdr @ dr3dt1 + dpdt @ dt3dt1
        rows_J.append(Jr)
        rows_r.append((q.reshape(-1, 2) - np.asarray(image_points_right[v]).reshape(-1, 2)).ravel())
    J = np.concatenate(rows_J)
    r = np.concatenate(rows_r)
    dof = int(J.shape[0] - n_par)
    s2 = float(r @ r) / max(dof, 1)
    # scale columns for a well-conditioned inverse
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    Js = J / scale
    cov_full = np.linalg.pinv(Js.T @ Js) / np.outer(scale, scale) * s2
    P = 2 * n_intr + 6
    cov = cov_full[:P, :P]
    names: list[str] = []
    for side in ("left", "right"):
        names += [f"{p}_{side}" for p in ("fx", "fy", "cx", "cy")]
        names += [f"{DIST_NAMES[i]}_{side}" for i in free]
    names += ["rx", "ry", "rz", "tx_mm", "ty_mm", "tz_mm"]
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    sigma = {k: float(s) for k, s in zip(names, sig, strict=True)}
    g = T / np.linalg.norm(T)
    cT = cov[P - 3 : P, P - 3 : P]
    sigma["baseline_mm"] = float(np.sqrt(max(g @ cT @ g, 0.0)))
    return StereoCovariance(
        names=tuple(names), cov=cov, sigma=sigma, residual_sigma_px=float(np.sqrt(s2)), dof=dof
    )
