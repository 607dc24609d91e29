"""The rotation model of rig health: a small turn of the right camera and its estimates.

The right camera turned about its centre by a small rotation vector
``w = (pitch, yaw, roll)`` (rad, right camera frame): true ``R' = dR R``, ``T' = dR T``
(``stereodist.sim.knock``). Its image moves by the rotation's motion field (normalised
coordinates ``(x, y)``)::

    dx = -x y w_p + (1 + x²) w_y - y w_r        dy = -(1 + y²) w_p + x y w_y + x w_r

Every piece of evidence (a rig-fixed reference, matched features, a marker's side)
becomes rows of a weighted least-squares problem in ``w`` with a zero prior; this
module holds the estimate (:class:`Estimate`) and its solvers (general, one row in
closed form) and the combination of two estimates (a reference's or a size's with the
features').

SYNOPSIS
    >>> import numpy as np
    >>> J = motion_jacobian(np.array([[0.0, 0.0]]))   # at the image centre
    >>> J[0].round(3).tolist()
    [[-0.0, 1.0, -0.0], [-1.0, 0.0, 0.0]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.rig import StereoRig

__all__ = [
    "AXES",
    "FAST_UNDISTORT",
    "Estimate",
    "FeatureInformation",
    "combine",
    "combine_rows",
    "motion_jacobian",
    "normalised",
    "rotate_right",
    "solve_one_row",
    "solve_rotation",
]

AXES = ("pitch", "yaw", "roll")

# The per-pair paths' undistortion: 50 fixed-point iterations. geometry.projection's
# UNDISTORT_CRITERIA (COUNT|EPS, 200, 1e-14) never meets its 1e-14 px and always runs
# 200; from 40 on the result is the same to 3e-13 px over the whole image of the seed
# rig (k1 = -0.34; tests/live/test_righealth.py checks 1e-9 px), at a third of the cost.
FAST_UNDISTORT = (cv2.TERM_CRITERIA_COUNT, 50, 0.0)


def motion_jacobian(xy: ArrayLike) -> NDArray[np.float64]:
    """(N, 2, 3) d(x, y)/d(pitch, yaw, roll) of normalised image points ``xy`` (N, 2)
    under a small rotation of their camera (module docstring)."""
    p = np.asarray(xy, np.float64).reshape(-1, 2)
    x, y = p[:, 0], p[:, 1]
    J = np.empty((len(p), 2, 3))
    J[:, 0] = np.stack([-x * y, 1 + x * x, -y], axis=1)
    J[:, 1] = np.stack([-(1 + y * y), x * y, x], axis=1)
    return J


def rotate_right(rig: StereoRig, w_rad: ArrayLike) -> StereoRig:
    """``rig`` with its right camera turned by ``w_rad`` (3,) about its centre:
    ``R' = dR R``, ``T' = dR T`` (rectification and σ dropped)."""
    dR = cv2.Rodrigues(np.asarray(w_rad, np.float64).reshape(3, 1))[0]
    return rig.replace(R=dR @ rig.R, T=dR @ rig.T, rectification=None, sigma={})


def normalised(cam: Any, px: ArrayLike) -> NDArray[np.float64]:
    """(N, 2) normalised (undistorted, z = 1) coordinates of raw pixels ``px`` (N, 2)
    of camera ``cam``."""
    return np.asarray(cam.undistort(np.asarray(px, np.float64).reshape(-1, 2)), np.float64)


@dataclass
class Estimate:
    """A small-rotation estimate of the right camera: ``w`` (3,) rad, ``cov`` (3, 3)
    rad², ``determined`` (3,) bool (components the evidence fixes, not the prior),
    ``n`` evidence rows used, ``source`` ("reference", "features")."""

    w: NDArray[np.float64]
    cov: NDArray[np.float64]
    determined: NDArray[np.bool_]
    n: int
    source: str
    explained: float = 0.0
    # the rounded σ (deg) of ``to_dict``, when the caller already has it (the reference
    # path's covariance is constant between corrections: see ``_ReferenceModel``)
    sigma_deg_rounded: list[float] | None = field(default=None, repr=False, compare=False)

    @property
    def sigma(self) -> NDArray[np.float64]:
        return np.sqrt(np.diag(self.cov))

    def chi2(self) -> float:
        """Significance of the change: the χ² the rotation explains (the evidence's χ²
        at w = 0 minus at ``w``), independent of how the angles are parametrised."""
        return float(self.explained)

    def to_dict(self) -> dict[str, Any]:
        w = self.w.tolist()
        out: dict[str, Any] = {
            f"{a}_deg": round(math.degrees(v), 4) for a, v in zip(AXES, w, strict=True)
        }
        sd = self.sigma_deg_rounded
        if sd is None:
            sd = [round(math.degrees(v), 4) for v in self.sigma.tolist()]
        out["sigma_deg"] = sd
        out["source"] = self.source
        return out

    def text(self) -> str:
        deg, sd = np.degrees(self.w), np.degrees(self.sigma)
        parts = [
            f"{a} {v:+.2f}±{s:.2f}°"
            for a, v, s, d in zip(AXES, deg, sd, self.determined, strict=True)
            if d or abs(v) > 3 * s
        ]
        return " ".join(parts) or "no determined angle"


def solve_rotation(
    A: NDArray[np.float64], b: NDArray[np.float64], *, prior_rad: ArrayLike, source: str
) -> Estimate:
    """Weighted least squares ``A w = b`` (rows already divided by their σ) with a zero
    prior of σ ``prior_rad`` (scalar or (3,)) on the components. ``determined``: the
    posterior σ is below half the prior's; ``explained``: ``|b|² - |A w - b|²``."""
    A = np.asarray(A, np.float64).reshape(-1, 3)
    b = np.asarray(b, np.float64).ravel()
    pr = np.broadcast_to(np.asarray(prior_rad, np.float64), (3,))
    H = A.T @ A + np.diag(1.0 / pr**2)
    cov = np.asarray(np.linalg.inv(H), np.float64)  # float64 already: no copy
    w = cov @ (A.T @ b)
    det = np.sqrt(np.diag(cov)) < 0.5 * pr
    r = A @ w - b
    return Estimate(w, cov, det, len(b), source, float(b @ b - r @ r))


def combine(ref: Estimate, fe: Estimate, ref_prior_rad: ArrayLike) -> Estimate:
    """The reference's and the features' estimates together (information sum; the
    reference's prior on the components the features determine is removed)."""
    p = np.asarray(ref_prior_rad, np.float64)
    use = fe.determined.copy()
    # a roll that is not significant stays at the reference's prior (0 ± roll_prior):
    # through a reference off the image centre a roll error leaks into the yaw (dx =
    # yaw - y roll), and the features' roll scatters by ~0.1°
    use[2] &= bool(abs(fe.w[2]) > 3 * fe.sigma[2])
    if not use.any():
        return ref
    fe = Estimate(fe.w * use, fe.cov, use, fe.n, fe.source, fe.explained)
    drop = np.where(use, 1.0 / p**2, 0.0)
    Hr = np.linalg.inv(ref.cov) - np.diag(drop)
    Hf = np.linalg.inv(fe.cov)
    Hf = np.where(np.outer(use, use), Hf, 0.0)
    cov = np.linalg.inv(Hr + Hf)
    ir = np.linalg.solve(ref.cov, ref.w)
    w = cov @ (ir + Hf @ fe.w)
    return Estimate(
        w,
        cov,
        ref.determined | fe.determined,
        ref.n + fe.n,
        f"{ref.source}+features",
        ref.explained + fe.explained,
    )


@dataclass
class FeatureInformation:
    """The part of a feature estimate :func:`combine` uses, for combining it with a
    row-based estimate of prior σ ``prior_rad`` (3,) (:func:`combine_rows`): ``use``
    (3,) the components it contributes (determined; the roll only when significant),
    ``Hf`` (3, 3) its information restricted to them, ``hfw = Hf w_f``, and ``G0`` the
    inverse of ``H0 = Hf + diag(1/p²)`` on the other components (the combined
    information without the rows)."""

    use: NDArray[np.bool_]
    Hf: NDArray[np.float64]
    hfw: NDArray[np.float64]
    G0: NDArray[np.float64] | None

    @classmethod
    def of(cls, fe: Estimate, prior_rad: ArrayLike) -> FeatureInformation:
        p = np.asarray(prior_rad, np.float64)
        use = fe.determined.copy()
        use[2] &= bool(abs(fe.w[2]) > 3 * fe.sigma[2])
        Hf = np.where(np.outer(use, use), np.linalg.inv(fe.cov), 0.0)
        G0 = np.linalg.inv(np.diag(np.where(use, 0.0, 1.0 / p**2)) + Hf) if use.any() else None
        return cls(use, Hf, Hf @ (fe.w * use), G0)


def combine_rows(
    A: NDArray[np.float64],
    b: NDArray[np.float64],
    ref: Estimate,
    fe: Estimate,
    prior_rad: ArrayLike,
    *,
    info: FeatureInformation | None = None,
) -> Estimate:
    """:func:`combine` ``(ref, fe, prior_rad)`` for ``ref = solve_rotation(A, b,
    prior_rad=prior_rad)`` (A (k, 3), b (k,)), from the rows themselves: the combined
    information is ``H0 + AᵀA`` (:class:`FeatureInformation`), so one row costs a
    rank-one update of ``H0⁻¹`` (Sherman-Morrison) instead of three 3x3 inverses.
    ``info``: ``FeatureInformation.of(fe, prior_rad)`` when the caller keeps it."""
    fi = FeatureInformation.of(fe, prior_rad) if info is None else info
    if fi.G0 is None:
        return ref
    if len(b) == 1:
        a = A[0]
        Ga = fi.G0 @ a
        cov = fi.G0 - np.outer(Ga, Ga) / (1.0 + float(a @ Ga))
    else:
        cov = np.linalg.inv(np.linalg.inv(fi.G0) + A.T @ A)
    w = cov @ (A.T @ b + fi.hfw)
    return Estimate(
        w,
        cov,
        ref.determined | fe.determined,
        ref.n + fe.n,
        f"{ref.source}+features",
        ref.explained + fe.explained,
    )


def solve_one_row(
    a: NDArray[np.float64], b: float, *, prior_rad: NDArray[np.float64], source: str
) -> Estimate:
    """:func:`solve_rotation` for one row ``a · w = b`` (a (3,)), in closed form
    (Sherman-Morrison: ``cov = P - P a aᵀ P / (1 + q)``, ``q = aᵀ P a``, ``P`` the
    prior's diagonal covariance; ``w = P a b / (1 + q)``; explained ``b² (1 - 1/(1+q)²)``),
    in plain floats (3-vectors: numpy's per-call overhead would dominate)."""
    P = [v * v for v in prior_rad.tolist()]
    Pa = [p * v for p, v in zip(P, a.tolist(), strict=True)]
    q = sum(x * v for x, v in zip(Pa, a.tolist(), strict=True))
    k = 1.0 / (1.0 + q)
    cov = [[(P[r] if r == c else 0.0) - Pa[r] * Pa[c] * k for c in range(3)] for r in range(3)]
    w = np.array([x * b * k for x in Pa])
    pr = prior_rad.tolist()
    det = np.array([math.sqrt(max(cov[r][r], 0.0)) < 0.5 * pr[r] for r in range(3)])
    return Estimate(w, np.array(cov), det, 1, source, b * b * (1.0 - k * k))
