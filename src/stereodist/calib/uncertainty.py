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
    rvecs: Sequence[NDArray] | NDArray,
    tvecs: Sequence[NDArray] | NDArray,
    *,
    fixed_dist: Sequence[int] = (),
) -> StereoCovariance:
    """Gauss-Newton covariance of a joint stereo calibration at its optimum.

    ARGUMENTS
        object_points: per view (N_i, 3) board points (mm).
        image_points_left, image_points_right: per view (N_i, 2) detected corners (px).
        K1, D1, K2, D2, R, T: the solution (``x_R = R x_L + T``, mm).
        rvecs, tvecs: per view board pose in the left camera (the solution's): V
            vectors of 3, or (V, 3).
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
    P = 2 * n_intr + 6  # rig parameters; each view adds its own 6 pose parameters
    om = cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel()
    T = np.asarray(T, np.float64).ravel()
    # The normal matrix is block-arrow shaped (a view's pose meets only the rig
    # parameters): accumulate A = Σ J_rigᵀJ_rig, and per view B = J_rigᵀJ_pose,
    # C = J_poseᵀJ_pose; the rig block of (JᵀJ)⁻¹ is the inverse of the Schur
    # complement A - Σ B C⁻¹ Bᵀ (exact, and O(V) instead of O(V³)).
    A = np.zeros((P, P))
    S_sub = np.zeros((P, P))
    rr, m = 0.0, 0
    K1 = np.asarray(K1, np.float64)
    K2 = np.asarray(K2, np.float64)
    for v in range(n_views):
        obj = np.asarray(object_points[v], np.float64).reshape(-1, 1, 3)
        n = obj.shape[0]
        rv = np.asarray(rvecs[v], np.float64).ravel()
        tv = np.asarray(tvecs[v], np.float64).ravel()
        Jv = np.zeros((4 * n, P + 6))
        # left camera
        q, j = cv2.projectPoints(obj, rv, tv, K1, D1)
        Jv[: 2 * n, 0:4] = j[:, 6:10]
        Jv[: 2 * n, 4:n_intr] = j[:, 10:][:, free]
        Jv[: 2 * n, P : P + 6] = j[:, 0:6]
        r_l = (q.reshape(-1, 2) - np.asarray(image_points_left[v]).reshape(-1, 2)).ravel()
        # right camera: pose composed with the rig's (om, T)
        r3, t3, dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = cv2.composeRT(
            rv, tv, om, T
        )
        q, j = cv2.projectPoints(obj, r3, t3, K2, D2)
        Jr = Jv[2 * n :]
        Jr[:, n_intr : n_intr + 4] = j[:, 6:10]
        Jr[:, n_intr + 4 : 2 * n_intr] = j[:, 10:][:, free]
        dpdr, dpdt = j[:, 0:3], j[:, 3:6]
        Jr[:, 2 * n_intr : 2 * n_intr + 3] = dpdr @ dr3dr2 + dpdt @ dt3dr2
        Jr[:, 2 * n_intr + 3 : 2 * n_intr + 6] = dpdr @ dr3dt2 + dpdt @ dt3dt2
        Jr[:, P : P + 3] = dpdr @ dr3dr1 + dpdt @ dt3dr1
        Jr[:, P + 3 : P + 6] = dpdr @ dr3dt1 + dpdt @ dt3dt1
        r_r = (q.reshape(-1, 2) - np.asarray(image_points_right[v]).reshape(-1, 2)).ravel()
        rr += float(r_l @ r_l + r_r @ r_r)
        m += 4 * n
        Jg, Jp = Jv[:, :P], Jv[:, P:]
        A += Jg.T @ Jg
        B = Jg.T @ Jp
        C = Jp.T @ Jp
        S_sub += B @ np.linalg.pinv(C) @ B.T
    dof = int(m - (P + 6 * n_views))
    s2 = rr / max(dof, 1)
    Sch = A - S_sub
    # scale for a well-conditioned inverse
    scale = np.sqrt(np.clip(np.diag(A), 0.0, None))
    scale[scale == 0] = 1.0
    cov = np.linalg.pinv(Sch / np.outer(scale, scale)) / np.outer(scale, scale) * s2
    cov = 0.5 * (cov + cov.T)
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
