"""Monte Carlo check of the reported calibration σ (stereo_covariance).

Exact projections of a 10-view calibration (``calibration_poses`` of the seed-like
rig) plus fresh Gaussian pixel noise, solved many times with one joint
``stereoCalibrateExtended`` started at the truth (the spread of the optimum, not the
convergence, is measured). Compares the spread (sample std) of the baseline and of
fx_left over the solves with the mean σ that ``stereo_covariance`` reports, and the
recovered residual σ with the injected noise (docs/calibration.md, "Uncertainty").

Usage: ``python scripts/calibration/sigma_monte_carlo.py [--solves 100] [--views 10]
[--noise-px 0.1]``
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.boards import Chessboard
from stereodist.calib.uncertainty import StereoCovariance, stereo_covariance
from stereodist.geometry.projection import project
from stereodist.rig import StereoRig
from stereodist.sim import Pose, calibration_poses, seed_rig

Views = tuple[list[NDArray], list[NDArray], list[NDArray]]


def noisy_views(
    rig: StereoRig, board: Chessboard, poses: list[Pose], rng: np.random.Generator, noise_px: float
) -> Views:
    """(object points, left pixels, right pixels) per view: exact projections + noise."""
    obj = board.object_points()
    O, L, R = [], [], []
    for R_L_board, t_L_board in poses:
        X = obj @ R_L_board.T + t_L_board
        ql = project(X, rig.left.K, rig.left.dist)
        qr = project(X @ rig.R.T + rig.T, rig.right.K, rig.right.dist)
        O.append(obj.astype(np.float32))
        L.append((ql + rng.normal(0, noise_px, ql.shape)).astype(np.float32))
        R.append((qr + rng.normal(0, noise_px, qr.shape)).astype(np.float32))
    return O, L, R


def solve_from_truth(views: Views, rig: StereoRig) -> tuple[float, float, StereoCovariance]:
    """One joint solve started at the true rig: (baseline mm, fx_left px, covariance)."""
    O, L, R = views
    out = cv2.stereoCalibrateExtended(
        O,
        L,
        R,
        rig.left.K.copy(),
        rig.left.dist.copy(),
        rig.right.K.copy(),
        rig.right.dist.copy(),
        rig.image_size,
        rig.R.copy(),
        rig.T.reshape(3, 1).copy(),
        flags=cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_USE_EXTRINSIC_GUESS,
    )
    _, K1, D1, K2, D2, Rr, T, _, _, rvecs, tvecs, _ = out
    cov = stereo_covariance(O, L, R, K1, D1, K2, D2, Rr, T, rvecs, tvecs)
    return float(np.linalg.norm(T)), float(K1[0, 0]), cov


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solves", type=int, default=100, help="Monte Carlo solves (default 100)")
    ap.add_argument("--views", type=int, default=10, help="board views (default 10)")
    ap.add_argument("--noise-px", type=float, default=0.1, help="pixel noise σ (default 0.1)")
    ap.add_argument("--pose-seed", type=int, default=11, help="calibration_poses seed (11)")
    ap.add_argument("--variant", type=int, default=3, help="seed_rig variant (default 3)")
    args = ap.parse_args()
    rig = seed_rig(variant=args.variant)
    board = Chessboard((9, 6), 10.0)
    poses = calibration_poses(rig, board, n=args.views, seed=args.pose_seed)
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(args.solves):
        B, fx, cov = solve_from_truth(noisy_views(rig, board, poses, rng, args.noise_px), rig)
        rows.append((B, cov.sigma["baseline_mm"], fx, cov.sigma["fx_left"], cov.residual_sigma_px))
    a = np.array(rows)
    ratio = a[:, 4] / args.noise_px
    print(f"{args.solves} solves, {args.views} views, noise {args.noise_px} px")
    print(
        f"baseline: spread {np.std(a[:, 0], ddof=1):.4f} mm, mean reported σ {a[:, 1].mean():.4f} mm"
    )
    print(f"          bias {a[:, 0].mean() - rig.baseline_mm:+.4f} mm")
    print(
        f"fx_left:  spread {np.std(a[:, 2], ddof=1):.3f} px, mean reported σ {a[:, 3].mean():.3f} px"
    )
    print(f"residual σ / injected noise: {ratio.min():.3f} .. {ratio.max():.3f}")


if __name__ == "__main__":
    main()
