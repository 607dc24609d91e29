"""Robust rules that find calibration pairs which do not fit the rest.

Three kinds of bad pair occur in practice and each leaves a different trace:

- **motion blur**: detection fails (the pair is skipped), or the edges are wide
  (``Detection.edge_width_px`` far above the set's median) and the corners noisy;
- **board moved between the left and right exposures** (unsynchronised cameras):
  each image fits its own camera, but the pair's relative pose (right board pose ∘
  inverse left board pose) differs from the rig's R, T, so the joint solve leaves a
  large per-pair stereo RMS;
- **mis-paired files**: the same, grossly.

The rules compare a value with ``median + k · 1.4826 · MAD`` of the set (a robust
z-score of ``k``), with a floor relative to the median so that a very tight set of
good pairs does not reject its own members.

SYNOPSIS
    >>> import numpy as np
    >>> robust_outliers(np.array([0.20, 0.21, 0.19, 0.22, 0.20, 1.5]), k=5.0, ratio=1.5)
    array([False, False, False, False, False,  True])
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

MAD_TO_SIGMA = 1.4826


def robust_threshold(values: ArrayLike, *, k: float, ratio: float, excess: float = 0.0) -> float:
    """``max(median + k·1.4826·MAD, ratio·median, median + excess)`` (NaNs ignored)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("inf")
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    return max(med + k * MAD_TO_SIGMA * mad, ratio * med, med + excess)


def robust_outliers(
    values: ArrayLike, *, k: float = 5.0, ratio: float = 1.5, excess: float = 0.0
) -> NDArray[np.bool_]:
    """(N,) bool: ``values`` above :func:`robust_threshold` (one-sided, large is bad)."""
    v = np.asarray(values, np.float64)
    return v > robust_threshold(v, k=k, ratio=ratio, excess=excess)


def relative_poses(
    rvecs_left: ArrayLike, tvecs_left: ArrayLike, rvecs_right: ArrayLike, tvecs_right: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-pair rig pose from the two board poses: ``x_R = R_i x_L + T_i``.

    ARGUMENTS
        rvecs_left, tvecs_left, rvecs_right, tvecs_right: (N, 3) board poses
        (Rodrigues, mm) in each camera, e.g. from ``solvePnP`` or ``calibrateCamera``.

    RETURNED VALUE
        rvecs (N, 3) and T (N, 3) mm of the per-pair relative pose.
    """
    rl, tl = np.asarray(rvecs_left).reshape(-1, 3), np.asarray(tvecs_left).reshape(-1, 3)
    rr, tr = np.asarray(rvecs_right).reshape(-1, 3), np.asarray(tvecs_right).reshape(-1, 3)
    rv, T = np.zeros_like(rl), np.zeros_like(tl)
    for i in range(len(rl)):
        RL, RR = cv2.Rodrigues(rl[i])[0], cv2.Rodrigues(rr[i])[0]
        Ri = RR @ RL.T
        rv[i] = cv2.Rodrigues(Ri)[0].ravel()
        T[i] = tr[i] - Ri @ tl[i]
    return rv, T


def pose_deviation(
    rvecs: ArrayLike, T: ArrayLike, R_ref: ArrayLike, T_ref: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Angle (deg) and translation distance (mm) of each per-pair pose from a reference.

    rvecs, T: (N, 3); R_ref: (3, 3); T_ref: (3,). Returns two (N,) arrays.
    """
    rv, T = np.asarray(rvecs).reshape(-1, 3), np.asarray(T).reshape(-1, 3)
    ang = np.zeros(len(rv))
    for i in range(len(rv)):
        d = cv2.Rodrigues(rv[i])[0] @ np.asarray(R_ref).T
        ang[i] = np.degrees(np.linalg.norm(cv2.Rodrigues(d)[0]))
    return ang, np.linalg.norm(T - np.asarray(T_ref).reshape(1, 3), axis=1)
