"""Rig health: a knocked or creeping camera must not turn into confident wrong millimetres.

A light knock turns one camera by a few tenths of a degree. A *yaw* (about the camera's
vertical axis) changes every disparity by about ``f·δ`` and leaves no vertical mismatch,
so every per-pair rule passes while each reading is biased by many σ. This module
watches the rig's geometry from two kinds of evidence and turns a change into safety
flags (pure logic, like :mod:`stereodist.live.safety`; the pipeline hook is
:meth:`stereodist.live.pipeline.MeasurementPipeline.process`, step "rig health").

Model: the right camera turned about its centre by a small rotation vector
``w = (pitch, yaw, roll)`` (rad, right camera frame): true ``R' = dR R``, ``T' = dR T``
(``stereodist.sim.knock``). Its image moves by the rotation's motion field (normalised
coordinates ``(x, y)``)::

    dx = -x y w_p + (1 + x²) w_y - y w_r        dy = -(1 + y²) w_p + x y w_y + x w_r

Evidence:

1. **A reference fixed to the rig** (``--rig-reference T``: any target spec seen in both
   views, e.g. a small fiducial on the helmet brim ``marker:9``, or the mouth of a face
   riding with the helmet). Over the first ``teach_pairs`` pairs its raw pixels in both
   views are averaged (the taught position and its measured scatter), or they come
   from a taught file (:func:`load_taught`). A rig-fixed point does not move in either
   image. Afterwards, each pair:

   - its **left** pixel moved beyond its scatter (χ², 2 dof): the *reference* moved
     (a jaw opening, a slipped sticker) or the left camera did; it is not a knock of
     the right camera. Reason ``rig-ref:<name>: moved ...`` (DEGRADED: the witness is
     lost while it is away; no estimate is made from it);
   - else its **right** pixel moved beyond its scatter: the right camera turned. Two
     equations give yaw and pitch; the roll is held at 0 ± ``roll_prior_deg`` (one
     point cannot tell a roll from a yaw) unless the features find a significant one.

2. **Matched features** (every ``feature_every`` pairs, at once when a measured
   target's vertical mismatch jumps by ``dy_trigger_px`` or the reference first shows a
   change, and on every pair while a change is being resolved, pooling the matches):
   ORB features matched left-right; each match's epipolar residual under the rig is
   linear in ``w``: ``n_R^T (I + [w]x) E n_L = 0``. Pitch and roll are determined
   (σ inflated by ``FEATURE_COV_INFLATION`` with a floor ``FEATURE_FLOOR_DEG``); their
   yaw (only through the ``x y`` term of a wide-angle lens) is biased by the features'
   uneven spread and is not used.

3. **Known sizes** (no reference, ``sizes="auto"``: every marker among the measured
   targets, and those named by ``live --rig-size``). A yaw ``δ`` offsets every
   disparity by about ``f δ``, so depth and every reconstructed length scale by
   ``d / (d + f δ)``: a marker's side, triangulated each pair from its raw corners
   (:func:`marker_sides_mm`), is the yaw's witness. Its side is taught over its first
   ``teach_pairs`` sightings (the rig healthy then), not taken from the printed size:
   the detector measures a marker 0.7-2.2 % small depending on its size in pixels
   (its corners' inward shift; 16 mm reads 15.83 mm at 205 mm on the renders), which
   would be a 0.1-0.3° yaw. So the taught side is kept as a function of the pixel size
   (``_SizeTaught``: checked sightings consistent with it extend it as the marker
   moves); outside the taught sizes the marker checks nothing, but a change it found
   is held until a check clears it. Per pair one row ``g · w = S_taught - S``
   (``g = dS/dw``, :func:`size_rows`) with the side's σ scaled by the marker's pixel
   size, solved with the priors (the roll held as with a reference); a significant
   change is re-solved at the estimate. **Without a reference and without a marker in
   view a yaw is not detected.**

Response, per pair: an estimate ``w`` whose explained χ² exceeds ``chi2`` is a
*significant change*; it gives the *implied bias* ``B`` of this reading (its two targets
re-triangulated with the rig corrected by ``w``, minus the reading) and its σ ``S``
(through the estimate's covariance). Reasons and states:

- ``rig: right camera turned yaw Y±s° ...; implied distance bias B±S mm``: INVALID while
  ``|B| + 2 S`` exceeds the reading's σ (the last reported σ). INVALID rather than
  DEGRADED: a systematic error larger than the stated σ is a wrong number, which the
  robot must not act on. A significant change below that leaves the reading VALID; the
  estimate is in the message's ``rig_health``.
- with ``apply_correction=True`` (``live --rig-correct``) and a reference: once
  ``window`` consecutive combined estimates agree and the features checked since the
  change found no significant roll, the correction is applied (the pipeline's rig
  becomes ``dR R, dR T``) and reported in every message as ``rig_correction`` (never
  silently). A roll is not corrected (the features fix it to ~0.1° only, and through a
  reference off the image centre a roll error leaks into the yaw): INVALID stays.
- ``rig: corrected ...: checking k of n`` (DEGRADED) on the pairs after a correction
  until ``consistent_pairs`` pairs show no remaining significant change; then VALID.
- ``rig-ref:<name>: moved ...`` (DEGRADED, above) and ``rig-ref:<name>: not seen in
  both views; rig unchecked`` (DEGRADED: the witness is missing on this pair).

Without a reference (``--rig-check``) the features and the known sizes are used; a
size-based estimate is never applied as a correction (INVALID stays until the rig is
re-calibrated or a reference fixes it).

SYNOPSIS
    >>> import numpy as np
    >>> J = motion_jacobian(np.array([[0.0, 0.0]]))   # at the image centre
    >>> J[0].round(3).tolist()
    [[-0.0, 1.0, -0.0], [-1.0, 0.0, 0.0]]
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.rig import StereoRig

DEGRADED = "DEGRADED"
INVALID = "INVALID"
AXES = ("pitch", "yaw", "roll")
# Per-match σ floor (px) and covariance inflation of the feature estimate: on the
# rendered animated scene, repeated checks scatter ~1.4x more than the fit's σ says.
FEATURE_MIN_SIGMA_PX = 0.2
FEATURE_COV_INFLATION = 2.0
# Systematic floor (deg) of the features' (pitch, roll), added in quadrature: pooling
# matches of many pairs of a static scene does not average ORB's localisation bias.
FEATURE_FLOOR_DEG = (0.02, 0.05)


@dataclass(frozen=True)
class RigHealthConfig:
    """Bounds of the rig-health rules (keyword, validated).

    teach_pairs: pairs averaged into the reference's taught position.
    chi2: significance of a change (χ²; 16 ≈ 4σ in one dimension, p ≈ 3e-4 in two).
    min_sigma_px: floor of the reference's per-axis pixel scatter (px).
    prior_deg: prior 1-σ of each angle (deg) for components the evidence leaves open.
    roll_prior_deg: prior 1-σ of the roll when only the reference is seen (one point
        cannot tell a roll from a yaw; the features fix the roll when they run).
    feature_every: run the feature check every N pairs (0: only when triggered).
    dy_trigger_px: a measured target's vertical mismatch jumping by this much from its
        running mean triggers a feature check on that pair.
    max_features: ORB features per image.
    window: per-pair reference estimates averaged into a correction.
    apply_correction: apply the estimated correction (explicit opt-in, reported).
    consistent_pairs: after a correction, pairs without a significant residual change
        before VALID again.
    sizes: ``"auto"``: without a reference, the sides of the marker targets measured
        (their reconstructed side is fixed; a yaw scales it) are the yaw's witness,
        each taught over its first ``teach_pairs`` sightings; ``"off"``: not used.
    min_size_sigma_px: floor of a marker side's per-pair scatter, as a length in
        pixels of its image (σ_side / side = min_size_sigma_px / side_px).
    """

    teach_pairs: int = 10
    chi2: float = 16.0
    min_sigma_px: float = 0.03
    prior_deg: float = 1.0
    roll_prior_deg: float = 0.01
    feature_every: int = 90
    dy_trigger_px: float = 0.25
    max_features: int = 400
    window: int = 8
    apply_correction: bool = False
    consistent_pairs: int = 5
    sizes: str = "auto"
    min_size_sigma_px: float = 0.02

    def __post_init__(self) -> None:
        if self.sizes not in ("auto", "off"):
            raise InputError(f"rig health sizes: expected 'auto' or 'off', got {self.sizes!r}")
        if not float(self.min_size_sigma_px) > 0:
            raise InputError(
                f"rig health min_size_sigma_px: must be > 0, got {self.min_size_sigma_px}"
            )
        for name in ("teach_pairs", "window", "consistent_pairs", "max_features"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"rig health {name}: must be >= 1, got {getattr(self, name)}")
        if self.feature_every < 0:
            raise InputError(f"rig health feature_every: must be >= 0, got {self.feature_every}")
        for name in ("chi2", "min_sigma_px", "prior_deg", "dy_trigger_px"):
            if not float(getattr(self, name)) > 0:
                raise InputError(f"rig health {name}: must be > 0, got {getattr(self, name)}")


# -- pure geometry ------------------------------------------------------------------------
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


def _normalised(cam: Any, px: ArrayLike) -> NDArray[np.float64]:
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
    cov = np.linalg.inv(H)
    w = cov @ (A.T @ b)
    det = np.sqrt(np.diag(cov)) < 0.5 * pr
    r = A @ w - b
    return Estimate(w, cov, det, len(b), source, float(b @ b - r @ r))


def reference_rows(
    rig: StereoRig,
    taught_right_px: ArrayLike,
    right_px: ArrayLike,
    sigma_px: float,
    *,
    applied: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rows ``(A (2, 3), b (2,))`` for the residual rotation from one rig-fixed
    reference: its taught right pixel (under the rig corrected by ``applied``, rad)
    against its pixel now, in units of ``sigma_px``."""
    cam = rig.right
    n0 = _normalised(cam, taught_right_px)[0]
    if applied is not None and np.any(applied):
        dR = cv2.Rodrigues(np.asarray(applied, np.float64).reshape(3, 1))[0]
        m = dR @ np.array([n0[0], n0[1], 1.0])
        n0 = m[:2] / m[2]
    n1 = _normalised(cam, right_px)[0]
    f = 0.5 * (cam.fx + cam.fy)
    J = motion_jacobian(n0[None])[0]
    s = sigma_px / f  # normalised units
    return J / s, (n1 - n0) / s


# The per-pair paths' undistortion: 50 fixed-point iterations. geometry.projection's
# UNDISTORT_CRITERIA (COUNT|EPS, 200, 1e-14) never meets its 1e-14 px and always runs
# 200; from 40 on the result is the same to 3e-13 px over the whole image of the seed
# rig (k1 = -0.34; tests/live/test_righealth.py checks 1e-9 px), at a third of the cost.
FAST_UNDISTORT = (cv2.TERM_CRITERIA_COUNT, 50, 0.0)


class ReferenceSolver:
    """:func:`reference_rows` + :func:`solve_rotation` for one taught reference, with
    everything that does not change from pair to pair precomputed (the per-pair cost
    of the reference path).

    For a taught right pixel, its σ, the prior and an applied correction, the rows'
    matrix ``A`` (2, 3), the posterior covariance and the gain ``G = cov Aᵀ`` (3, 2)
    are constants; only ``b`` (the right pixel's normalised shift, 2 numbers) changes.
    So a pair costs one point's undistortion and a dozen scalar multiply-adds. The
    result equals the slow path's to rounding (tests/live/test_righealth.py checks it
    against :func:`reference_rows` + :func:`solve_rotation`).

    SYNOPSIS
        >>> from stereodist.sim import seed_rig
        >>> rig = seed_rig()
        >>> fast = ReferenceSolver(rig, [300.0, 150.0], 0.05, np.radians([1, 1, 0.01]))
        >>> est, b = fast.estimate(np.array([300.5, 150.0]))
        >>> round(float(np.degrees(est.w[1])), 3)   # 0.5 px right near the centre: yaw
        0.083
    """

    def __init__(
        self,
        rig: StereoRig,
        taught_right_px: ArrayLike,
        sigma_px: float,
        prior_rad: ArrayLike,
        *,
        applied: NDArray[np.float64] | None = None,
    ) -> None:
        r0 = np.asarray(taught_right_px, np.float64).reshape(2)
        A, b = reference_rows(rig, r0, r0, sigma_px, applied=applied)
        zero = solve_rotation(A, np.zeros(2), prior_rad=prior_rad, source="reference")
        cam = rig.right
        self._K = np.asarray(cam.K, np.float64)
        self._dist = np.asarray(cam.dist, np.float64).ravel()
        self.s = float(sigma_px) / (0.5 * (cam.fx + cam.fy))  # normalised units
        # n0 = n(r0) - b s: the taught pixel's normalised position under ``applied``
        n_r0 = _normalised(cam, r0)[0]
        self._n0 = (n_r0 - b * self.s).tolist()
        self._A = A.tolist()
        self._G = (zero.cov @ A.T).tolist()
        self.cov = zero.cov
        self.cov.setflags(write=False)
        self.determined = zero.determined
        self.determined.setflags(write=False)
        self.sigma_deg_rounded = [round(math.degrees(v), 4) for v in zero.sigma.tolist()]

    def estimate(self, right_px: ArrayLike) -> tuple[Estimate, tuple[float, float]]:
        """The estimate from the reference's raw right pixel now (2,), and ``b`` (its
        normalised shift in units of σ, as :func:`reference_rows`)."""
        x, y = (float(v) for v in np.asarray(right_px, np.float64).reshape(2))
        n1 = cv2.undistortPoints(
            np.array([[[x, y]]]), self._K, self._dist, criteria=FAST_UNDISTORT
        )[0, 0]
        s = self.s
        b0 = (float(n1[0]) - self._n0[0]) / s
        b1 = (float(n1[1]) - self._n0[1]) / s
        (g00, g01), (g10, g11), (g20, g21) = self._G
        w0, w1, w2 = g00 * b0 + g01 * b1, g10 * b0 + g11 * b1, g20 * b0 + g21 * b1
        (a00, a01, a02), (a10, a11, a12) = self._A
        r0 = a00 * w0 + a01 * w1 + a02 * w2 - b0
        r1 = a10 * w0 + a11 * w1 + a12 * w2 - b1
        explained = b0 * b0 + b1 * b1 - r0 * r0 - r1 * r1
        est = Estimate(
            np.array([w0, w1, w2]),
            self.cov,
            self.determined,
            2,
            "reference",
            explained,
            self.sigma_deg_rounded,
        )
        return est, (b0, b1)


class _CombineCache:
    """:func:`combine` of a reference estimate of constant covariance (one
    :class:`ReferenceSolver`) with one feature estimate: the result is linear in the
    reference's ``w``, ``w_c = M w + c``, with ``M``, ``c`` and the covariance fixed
    (computed once by :func:`combine` itself)."""

    def __init__(self, solver: ReferenceSolver, fe: Estimate, prior_rad: ArrayLike) -> None:
        self.solver, self.fe = solver, fe
        z = Estimate(np.zeros(3), solver.cov, solver.determined, 2, "reference", 0.0)
        out = combine(z, fe, prior_rad)
        self.passthrough = out is z
        if self.passthrough:
            return
        self._M = out.cov @ np.linalg.inv(solver.cov)
        self._c = out.w
        self.cov, self.determined, self.n = out.cov, out.determined, out.n
        self.source, self.fe_explained = out.source, fe.explained
        self.sigma_deg_rounded = [round(math.degrees(v), 4) for v in out.sigma.tolist()]

    def apply(self, ref: Estimate) -> Estimate:
        if self.passthrough:
            return ref
        return Estimate(
            self._M @ ref.w + self._c,
            self.cov,
            self.determined,
            self.n,
            self.source,
            ref.explained + self.fe_explained,
            self.sigma_deg_rounded,
        )


def feature_rows(
    rig: StereoRig, left_px: ArrayLike, right_px: ArrayLike, sigma_px: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Rows ``(A (N, 3), b (N,), r0 (N,))`` of matched features' epipolar residuals
    (Sampson-normalised, px, divided by ``sigma_px``); ``r0``: the residual at w = 0."""
    nl = _normalised(rig.left, left_px)
    nr = _normalised(rig.right, right_px)
    hl = np.concatenate([nl, np.ones((len(nl), 1))], axis=1)
    hr = np.concatenate([nr, np.ones((len(nr), 1))], axis=1)
    E = rig.E
    v = hl @ E.T  # E n_L
    u = hr @ E  # E^T n_R
    e0 = np.sum(hr * v, axis=1)
    g = np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2 + u[:, 0] ** 2 + u[:, 1] ** 2)
    a = np.cross(v, hr)  # d e / d w
    f = 0.5 * (rig.right.fx + rig.right.fy)
    scale = f / (g * sigma_px)
    return a * scale[:, None], -e0 * scale, e0 * f / g


def match_features(
    left: NDArray[np.uint8], right: NDArray[np.uint8], *, max_features: int = 400
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(N, 2), (N, 2) raw pixels of ORB features matched left-right (cross-checked
    Hamming matches; plausibility is left to :func:`estimate_from_features`)."""
    orb = cv2.ORB_create(nfeatures=int(max_features), fastThreshold=12)
    gl = cv2.cvtColor(left, cv2.COLOR_BGR2GRAY) if left.ndim == 3 else left
    gr = cv2.cvtColor(right, cv2.COLOR_BGR2GRAY) if right.ndim == 3 else right
    kl, dl = orb.detectAndCompute(gl, None)
    kr, dr = orb.detectAndCompute(gr, None)
    if dl is None or dr is None or len(kl) < 2 or len(kr) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    m = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(dl, dr)
    pl = np.array([kl[x.queryIdx].pt for x in m], np.float64).reshape(-1, 2)
    pr = np.array([kr[x.trainIdx].pt for x in m], np.float64).reshape(-1, 2)
    return pl, pr


def estimate_from_features(
    rig: StereoRig,
    left_px: ArrayLike,
    right_px: ArrayLike,
    *,
    prior_deg: float = 1.0,
    max_residual_px: float = 6.0,
) -> Estimate | None:
    """Robust rotation estimate from matched features: matches with an epipolar
    residual above ``max_residual_px`` are dropped, then twice those beyond 3 robust σ
    of the fit's residuals; the per-match σ is the robust scatter of the final fit.
    None with fewer than 12 matches."""
    pl = np.asarray(left_px, np.float64).reshape(-1, 2)
    pr = np.asarray(right_px, np.float64).reshape(-1, 2)
    if len(pl) < 12:
        return None
    A, b, r0 = feature_rows(rig, pl, pr, 1.0)
    keep = np.abs(r0) < max_residual_px
    prior = np.radians(prior_deg)
    s = 1.0
    for _ in range(3):
        if keep.sum() < 12:
            return None
        est = solve_rotation(A[keep], b[keep], prior_rad=prior, source="features")
        res = A @ est.w - b
        s = max(1.4826 * float(np.median(np.abs(res[keep]))), FEATURE_MIN_SIGMA_PX)
        keep = keep & (np.abs(res) < 3 * s)
    if keep.sum() < 12:
        return None
    est = solve_rotation(A[keep] / s, b[keep] / s, prior_rad=prior, source="features")
    # matches are not independent (several per textured patch, ORB's own localisation
    # bias): the covariance is inflated by FEATURE_COV_INFLATION
    return pitch_roll_only(est, inflate=FEATURE_COV_INFLATION, prior_rad=prior)


def pitch_roll_only(est: Estimate, *, inflate: float = 1.0, prior_rad: float) -> Estimate:
    """The (pitch, roll) marginal of a feature estimate, its covariance inflated by
    ``inflate``; yaw set to 0 with the prior's σ and not determined (the features' yaw,
    from the ``x y`` term only, is biased by their uneven spread)."""
    i = np.array([0, 2])
    C = est.cov[np.ix_(i, i)] * inflate + np.diag(np.radians(FEATURE_FLOOR_DEG) ** 2)
    w = np.zeros(3)
    w[i] = est.w[i]
    cov = np.diag([0.0, prior_rad**2, 0.0])
    cov[np.ix_(i, i)] = C
    det = np.zeros(3, bool)
    det[i] = np.sqrt(np.diag(C)) < 0.5 * prior_rad
    chi2 = float(w[i] @ np.linalg.solve(C, w[i]))
    return Estimate(w, cov, det, est.n, est.source, chi2)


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


class _RigArrays:
    """A rig's arrays for :func:`turned_points_mm`, converted once per rig (the last
    few rigs are kept: the pipeline measures with one rig for thousands of pairs)."""

    _cache: ClassVar[dict[int, _RigArrays]] = {}

    def __init__(self, rig: StereoRig) -> None:
        self.rig = rig
        self.Kl = np.asarray(rig.left.K, np.float64)
        self.dl = np.asarray(rig.left.dist, np.float64).ravel()
        self.Kr = np.asarray(rig.right.K, np.float64)
        self.dr = np.asarray(rig.right.dist, np.float64).ravel()
        self.Rt = np.ascontiguousarray(rig.R.T)
        self.C = -self.Rt @ rig.T
        self._Rt_list = self.Rt.tolist()
        self._C_list = self.C.tolist()

    @classmethod
    def of(cls, rig: StereoRig) -> _RigArrays:
        a = cls._cache.get(id(rig))
        if a is None or a.rig is not rig:
            if len(cls._cache) > 8:
                cls._cache.clear()
            a = cls._cache[id(rig)] = cls(rig)
        return a

    def side(self, corners_left: ArrayLike, corners_right: ArrayLike) -> tuple[float, float]:
        """``(side_mm, side_px)`` of a marker: :func:`marker_sides_mm` with the rig
        itself (the per-pair path: the same numbers in plain float arithmetic, ~5x
        cheaper than numpy on 4 points) and the mean edge length (px) of its two raw
        quads."""
        ql = np.asarray(corners_left, np.float64).reshape(4, 1, 2)
        qr = np.asarray(corners_right, np.float64).reshape(4, 1, 2)
        nl = cv2.undistortPoints(ql, self.Kl, self.dl, criteria=FAST_UNDISTORT)
        nr = cv2.undistortPoints(qr, self.Kr, self.dr, criteria=FAST_UNDISTORT)
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._Rt_list
        cx, cy, cz = self._C_list
        pts = []
        left, right = nl.reshape(4, 2).tolist(), nr.reshape(4, 2).tolist()
        for (x, y), (u, v) in zip(left, right, strict=True):
            mx = r00 * u + r01 * v + r02  # the right ray in L: Rᵀ (u, v, 1)
            my = r10 * u + r11 * v + r12
            mz = r20 * u + r21 * v + r22
            a = x * x + y * y + 1.0
            b = mx * x + my * y + mz
            c = mx * mx + my * my + mz * mz
            d = x * cx + y * cy + cz
            e = mx * cx + my * cy + mz * cz
            den = a * c - b * b
            s_ = (c * d - b * e) / den
            t_ = (b * d - a * e) / den
            pts.append((s_ * x + cx + t_ * mx, s_ * y + cy + t_ * my, s_ + cz + t_ * mz))
        side = 0.0
        for k in range(4):
            (x0, y0, z0), (x1, y1, z1) = pts[k], pts[(k + 1) % 4]
            side += math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2 + (z1 - z0) ** 2)
        spx = 0.0
        for q in (ql.reshape(4, 2).tolist(), qr.reshape(4, 2).tolist()):
            for k in range(4):
                (x0, y0), (x1, y1) = q[k], q[(k + 1) % 4]
                spx += math.hypot(x1 - x0, y1 - y0)
        return 0.125 * side, 0.125 * spx  # 0.125: the mid-point's 1/2 and the 4 edges

    def rays(self, left_px: ArrayLike, right_px: ArrayLike) -> tuple[NDArray, NDArray]:
        """(n, 3), (n, 3) homogeneous normalised rays of raw pixels (n, 2), each in
        its own camera's frame (the left camera's is L)."""
        ql = np.asarray(left_px, np.float64).reshape(-1, 1, 2)
        qr = np.asarray(right_px, np.float64).reshape(-1, 1, 2)
        nl = cv2.undistortPoints(ql, self.Kl, self.dl, criteria=FAST_UNDISTORT)
        nr = cv2.undistortPoints(qr, self.Kr, self.dr, criteria=FAST_UNDISTORT)
        n = len(ql)
        ll = np.ones((n, 3))
        ll[:, :2] = nl.reshape(n, 2)
        hr = np.ones((n, 3))
        hr[:, :2] = nr.reshape(n, 2)
        return ll, hr


def turned_points_mm(
    rig: StereoRig, left_px: ArrayLike, right_px: ArrayLike, w_rad: ArrayLike | None
) -> NDArray[np.float64]:
    """(k, n, 3) points (mm, frame L) of raw pixels ``left_px``/``right_px`` (n, 2)
    triangulated (mid-point) with ``rig`` whose right camera is turned by each rotation
    of ``w_rad`` (k, 3) rad (None: one, the rig itself): the same as
    ``triangulate_midpoint(rotate_right(rig, w), ...)`` for each ``w`` (tested), with
    the pixels undistorted once. The right ray in L is ``Rᵀ dR(w)ᵀ n_R`` from the right
    camera's centre ``-Rᵀ T`` (a turn about that centre does not move it)."""
    ra = _RigArrays.of(rig)
    ll, hr = ra.rays(left_px, right_px)
    Rt, C = ra.Rt, ra.C
    if w_rad is None:
        m = (hr @ Rt.T)[None]  # (1, n, 3) right rays in L
    else:
        W = np.asarray(w_rad, np.float64).reshape(-1, 3)
        M = np.stack([Rt @ cv2.Rodrigues(w.reshape(3, 1))[0].T for w in W])  # (k, 3, 3)
        m = hr @ M.transpose(0, 2, 1)  # (k, n, 3) right rays in L
    a = (ll * ll).sum(axis=1)
    b = (m * ll).sum(axis=2)
    c = (m * m).sum(axis=2)
    d = ll @ C
    e = m @ C
    den = a * c - b * b
    s_ = (c * d - b * e) / den
    t_ = (b * d - a * e) / den
    return 0.5 * (s_[..., None] * ll + C + t_[..., None] * m)


def marker_sides_mm(
    rig: StereoRig,
    corners_left: ArrayLike,
    corners_right: ArrayLike,
    w_rad: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """(k,) mean edge length (mm) of a marker's quad, its raw corner pixels
    ``corners_left``/``corners_right`` (4, 2) (ArUco order) triangulated with ``rig``
    whose right camera is turned by each rotation of ``w_rad`` (k, 3) rad (None:
    ``rig`` itself) (:func:`turned_points_mm`)."""
    X = turned_points_mm(rig, corners_left, corners_right, w_rad)
    edges = np.roll(X, -1, axis=1) - X
    return np.sqrt((edges * edges).sum(axis=2)).mean(axis=1)


def size_rows(
    rig: StereoRig,
    corners_left: ArrayLike,
    corners_right: ArrayLike,
    taught_side_mm: float,
    sigma_mm: float,
    *,
    step_rad: float = 1e-4,
    at_rad: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """One row ``(A (1, 3), b (1,), side_mm)`` for the right camera's rotation from a
    marker of fixed side: the side measured with the turned rig must equal the taught
    side, to first order ``g · w = S_taught - S(0)`` with ``g = dS/dw`` (forward
    differences of ``step_rad``), in units of ``sigma_mm``; ``side_mm``: ``S(0)``.
    ``at_rad`` (3,): linearise at that rotation instead (a Gauss-Newton step:
    ``g · w = S_taught - S(w_at) + g · w_at``; ``side_mm`` is then ``S(w_at)``).

    A yaw ``δ`` of the right camera offsets every disparity by about ``f δ``, so depth
    and every reconstructed length scale by ``d / (d + f δ)``: a marker's side gives
    the yaw (and, through the ``x y`` and ``y`` terms, a little of pitch and roll)."""
    w0 = np.zeros(3) if at_rad is None else np.asarray(at_rad, np.float64).reshape(3)
    W = np.vstack([w0, w0 + step_rad * np.eye(3)])
    S = marker_sides_mm(rig, corners_left, corners_right, W)
    g = (S[1:] - S[0]) / step_rad
    b = (taught_side_mm - S[0] + g @ w0) / sigma_mm
    return g[None] / sigma_mm, np.array([b]), float(S[0])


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


def implied_bias_mm(
    rig: StereoRig, w_rad: ArrayLike, left_px: ArrayLike, right_px: ArrayLike
) -> float:
    """The distance bias (mm) of two points seen at raw pixels ``left_px``/``right_px``
    (2, 2) when the true rig is ``rig`` turned by ``w_rad``: distance measured with
    ``rig`` minus distance with the turned rig (mid-point triangulation, both exact)."""
    X = turned_points_mm(rig, left_px, right_px, np.vstack([np.zeros(3), w_rad]))
    d = np.linalg.norm(X[:, 0] - X[:, 1], axis=1)
    return float(d[0] - d[1])


def bias_sigma_mm(
    rig: StereoRig, est: Estimate, left_px: ArrayLike, right_px: ArrayLike, *, base: float
) -> float:
    """1-σ (mm) of :func:`implied_bias_mm` from the estimate's covariance (numerical
    gradient over the three angles; the roll always counts, with its prior σ when the
    evidence leaves it open). ``base``: :func:`implied_bias_mm` at ``est.w``."""
    h = 1e-5
    W = np.vstack([np.zeros(3), est.w + h * np.eye(3)])
    X = turned_points_mm(rig, left_px, right_px, W)
    d = np.linalg.norm(X[:, 0] - X[:, 1], axis=1)
    g = ((d[0] - d[1:]) - base) / h
    return float(np.sqrt(max(g @ est.cov @ g, 0.0)))


def max_dy_px(rig: StereoRig, w_rad: ArrayLike) -> float:
    """Largest vertical image motion (px) of the right camera's turn ``w_rad`` over a
    grid of its image (to first order): what the change adds to the rectified vertical
    mismatch of a target there."""
    cam = rig.right
    W, H = cam.image_size
    gx, gy = np.meshgrid(np.linspace(0, W - 1, 9), np.linspace(0, H - 1, 7))
    xy = _normalised(cam, np.stack([gx.ravel(), gy.ravel()], axis=1))
    dy = motion_jacobian(xy)[:, 1] @ np.asarray(w_rad, np.float64)
    return float(np.max(np.abs(dy)) * cam.fy)


def bias_at_100mm(rig: StereoRig, w_rad: ArrayLike, *, depth_mm: float = 150.0) -> float:
    """The bias (mm) of a 100 mm distance, between points at (±50, 0, ``depth_mm``) in L,
    measured with ``rig`` when the true rig is ``rig`` turned by ``w_rad``."""
    true = rotate_right(rig, w_rad)
    X = np.array([[-50.0, 0.0, depth_mm], [50.0, 0.0, depth_mm]])
    pl = true.left.project(X)
    pr = true.right.project(X @ true.R.T + true.T)
    from stereodist.geometry.triangulation import triangulate_midpoint

    Y = triangulate_midpoint(rig, pl, pr)
    return float(np.linalg.norm(Y[0] - Y[1]) - 100.0)


# -- known sizes (markers' sides) ----------------------------------------------------------
# The slope dS/dw of a marker's side is recomputed (3 more triangulations) every this
# many sightings; it changes slowly with the marker's position, and only scales the
# estimate (the significance is |S_taught - S| / σ): a significant change is re-solved
# with the exact slope.
SIZE_SLOPE_EVERY = 30
# The taught side is valid within this relative margin of the taught pixel sizes: the
# detector's relative size bias r grows as px^-1.7 (renders, docs/rig-health.md), so 5 %
# in size moves it by 8.5 % of r, ~0.1 % of the side (half the per-pair σ on renders).
SIZE_RANGE_MARGIN = 0.05
# At least this many taught sightings within the margin make a pixel size covered.
SIZE_MIN_NEAR = 3
# A checked sighting within this many σ of the taught side joins the taught ones (where
# they are sparse), up to SIZE_MAX_TAUGHT of them.
SIZE_EXTEND_SIGMA = 2.0
SIZE_MAX_TAUGHT = 400


def _upper_sigma_factor(n: int, *, z: float = 1.645) -> float:
    """Factor from a sample standard deviation of ``n`` values to its one-sided 95 %
    upper bound, ``sqrt((n-1) / χ²_0.05(n-1))`` (Wilson-Hilferty): with 10 taught
    values a 4σ rule on the sample σ alone fires ~50x too often (Student's t)."""
    k = max(n - 1, 1)
    q = k * (1 - 2 / (9 * k) - z * math.sqrt(2 / (9 * k))) ** 3
    return math.sqrt(k / max(q, 1e-9))


@dataclass
class _SizeTaught:
    """A marker's taught side, as a function of its size in pixels.

    The detector's corners sit inside the true ones by a shift that grows as the marker
    shrinks (16 mm at 140 / 200 / 280 mm reads -0.74 / -1.3 / -2.2 %: docs/rig-health.md),
    so a side taught at one distance is valid near that pixel size only. The taught
    sightings ``(side mm, side px)`` are kept; the taught side at a pixel size is the
    mean of those within ``SIZE_RANGE_MARGIN`` of it (at least ``SIZE_MIN_NEAR``, else
    the marker is outside its taught size and the yaw unchecked by it). First the
    marker's first ``teach_pairs`` sightings (the rig healthy then); afterwards a
    checked sighting consistent with the taught side (within ``SIZE_EXTEND_SIGMA``) and
    near the edge of the taught sizes joins them, so a marker moving gradually (a cup
    carried to the mouth) stays covered while a knock (a step) is caught in the range.

    ``sigma_px``: the first sightings' scatter of the side in units of the marker's size
    in pixels (a side from corners of fixed pixel noise scatters in proportion to
    ``side_mm / side_px``: twice as far, twice the scatter), its one-sided 95 % upper
    bound, times ``sqrt(1 + 1/n)`` for the taught mean's own error."""

    px: list[float]  # taught pixel sizes, sorted
    S: list[float]  # their sides (mm)
    sigma_px: float
    side_mm: float  # the first sightings' mean side (mm)
    slope: NDArray[np.float64] | None = None  # dS/dw (mm/rad), see SIZE_SLOPE_EVERY
    slope_age: int = 0

    @classmethod
    def from_sightings(cls, got: Sequence[tuple[float, float]], *, floor_px: float) -> _SizeTaught:
        v = np.asarray(got, np.float64)
        S, px = v[:, 0], v[:, 1]
        n = len(v)
        dev_px = (S / S.mean() - 1.0) * px  # relative deviation x size in px
        sd = float(dev_px.std(ddof=1)) * _upper_sigma_factor(n) if n > 2 else 0.0
        order = np.argsort(px, kind="stable")
        return cls(
            px[order].tolist(),
            S[order].tolist(),
            max(sd, floor_px) * math.sqrt(1 + 1 / n),
            float(S.mean()),
        )

    def _span(self, side_px: float, margin: float) -> tuple[int, int]:
        d = margin * side_px
        return bisect.bisect_left(self.px, side_px - d), bisect.bisect_right(self.px, side_px + d)

    def side_at(self, side_px: float) -> float | None:
        """The taught side (mm) at the pixel size ``side_px``, or None (not covered)."""
        lo, hi = self._span(side_px, SIZE_RANGE_MARGIN)
        if hi - lo < SIZE_MIN_NEAR:
            return None
        return math.fsum(self.S[lo:hi]) / (hi - lo)

    def extend(self, side_mm: float, side_px: float) -> None:
        """Add a checked, consistent sighting where the taught sizes are sparse."""
        if len(self.S) >= SIZE_MAX_TAUGHT:
            return
        lo, hi = self._span(side_px, 0.5 * SIZE_RANGE_MARGIN)
        if hi - lo >= 10:
            return
        k = bisect.bisect_left(self.px, side_px)
        self.px.insert(k, side_px)
        self.S.insert(k, side_mm)

    def sigma_mm(self, side_px: float) -> float:
        """The side's 1-σ (mm) this pair, the marker being ``side_px`` px large."""
        return self.side_mm * self.sigma_px / side_px


# -- the stateful monitor ------------------------------------------------------------------
@dataclass
class RigStatus:
    """Result of :meth:`RigHealth.update`: ``flags`` [(state, reason)], ``message`` (the
    JSON-ready ``rig_health`` dict), ``correction`` (the applied correction's dict or
    None), ``new_rig`` (a rig to measure with from the next pair on, or None)."""

    flags: list[tuple[str, str]] = field(default_factory=list)
    message: dict[str, Any] = field(default_factory=dict)
    correction: dict[str, Any] | None = None
    new_rig: StereoRig | None = None


class RigHealth:
    """The rig-health monitor (module docstring).

    ARGUMENTS
        rig: the calibrated rig (what the pipeline measures with).
        reference: the reference target (a :class:`~stereodist.targets.base.Target`)
            or None (features only). reference_name: which of its names (default: the
            first).
        config: the bounds.
    """

    def __init__(
        self,
        rig: StereoRig,
        reference: Any = None,
        *,
        reference_name: str | None = None,
        config: RigHealthConfig | None = None,
    ) -> None:
        self.config = config or RigHealthConfig()
        self.rig0 = rig
        self.reference = reference
        names = list(getattr(reference, "names", ())) if reference is not None else []
        if reference_name is not None and reference_name not in names:
            raise InputError(f"--rig-reference: no target named {reference_name!r} in {names}")
        self.ref_name = reference_name or (names[0] if names else None)
        self._teach_l: list[NDArray] = []
        self._teach_r: list[NDArray] = []
        self.taught: tuple[NDArray, NDArray, NDArray, NDArray] | None = None
        self.applied = np.zeros(3)  # rad, the correction applied so far
        self.applied_since: int | None = None
        self._recent: deque[NDArray] = deque(maxlen=self.config.window)
        self._consistent = 0
        self._features: Estimate | None = None
        self._dy_mean: dict[str, float] = {}
        self._pairs = 0
        self.last_sigma: float | None = None  # the last reported reading's σ (pipeline)
        self._features_pair = -(10**9)
        self._changing = False  # a change is being resolved (features on every pair)
        self._pool: list[tuple[NDArray, NDArray]] = []  # matches pooled meanwhile
        # per-pair constants (see _solver, _CombineCache): rebuilt when their inputs change
        self._solver_cache: tuple[Any, Any] | None = None
        self._combine_cache: _CombineCache | None = None
        self._features_msg: tuple[Estimate, dict[str, Any]] | None = None
        self._rig_cache: tuple[tuple[float, ...], StereoRig] | None = None
        # known sizes (markers' sides): sides seen while teaching, and the taught
        # (side mm, per-pair σ mm) of each marker
        self._size_teach: dict[str, list[tuple[float, float]]] = {}
        self.size_targets: list[Any] = []  # markers located for the size check only
        self._size_rows: tuple[NDArray, NDArray] | None = None  # this pair's rows
        self._fe_info: tuple[Estimate, Any] | None = None
        self._size_alarm: Estimate | None = None  # the last significant size change
        self.size_taught: dict[str, _SizeTaught] = {}

    @property
    def rig(self) -> StereoRig:
        """The rig measured with now (the calibration, after any applied correction)."""
        if not np.any(self.applied):
            return self.rig0
        key = tuple(self.applied.tolist())
        if self._rig_cache is None or self._rig_cache[0] != key:
            self._rig_cache = (key, rotate_right(self.rig0, self.applied))
        return self._rig_cache[1]

    def teach(self, left_px: Sequence[ArrayLike], right_px: Sequence[ArrayLike]) -> None:
        """Set the taught reference from raw pixels of several pairs (each (2,))."""
        L = np.asarray(left_px, np.float64).reshape(-1, 2)
        R = np.asarray(right_px, np.float64).reshape(-1, 2)
        floor = self.config.min_sigma_px
        sl = np.maximum(L.std(axis=0, ddof=1) if len(L) > 2 else floor, floor)
        sr = np.maximum(R.std(axis=0, ddof=1) if len(R) > 2 else floor, floor)
        self.taught = (L.mean(axis=0), R.mean(axis=0), sl, sr)

    # -- evidence ---------------------------------------------------------------------
    def _reference(self, obs: Any, frame: int, st: RigStatus) -> Estimate | None:
        cfg = self.config
        name = self.ref_name
        seen = obs is not None and obs.left_px is not None and obs.right_px is not None
        if seen and getattr(obs, "ambiguous", False):
            seen = False
        if self.taught is None:
            if seen:
                self._teach_l.append(np.asarray(obs.left_px, float))
                self._teach_r.append(np.asarray(obs.right_px, float))
            if len(self._teach_l) >= cfg.teach_pairs:
                self.teach(self._teach_l, self._teach_r)
            st.message["reference"] = {"name": name, "phase": "teaching"}
            return None
        if not seen:
            st.flags.append((DEGRADED, f"rig-ref:{name}: not seen in both views; rig unchecked"))
            st.message["reference"] = {"name": name, "phase": "not-seen"}
            return None
        solver, (l0x, l0y, ilx, ily), s = self._solver()
        lx, ly = (float(v) for v in np.asarray(obs.left_px, np.float64).reshape(2))
        dlx, dly = lx - l0x, ly - l0y
        chi_l = (dlx * ilx) ** 2 + (dly * ily) ** 2
        ref_msg: dict[str, Any] = {"name": name, "left_shift_px": [round(dlx, 3), round(dly, 3)]}
        st.message["reference"] = ref_msg
        if chi_l > cfg.chi2:
            st.flags.append(
                (
                    DEGRADED,
                    f"rig-ref:{name}: moved {math.hypot(dlx, dly):.2f} px in the left view "
                    "(the reference moved, not the right camera); rig unchecked",
                )
            )
            ref_msg["phase"] = "moved"
            return None
        est, (b0, b1) = solver.estimate(obs.right_px)
        ref_msg["phase"] = "checked"
        ref_msg["right_shift_px"] = [round(b0 * s, 3), round(b1 * s, 3)]
        return est

    def _solver(self) -> tuple[ReferenceSolver, tuple[float, float, float, float], float]:
        """The reference path's constants for the taught reference and the applied
        correction (rebuilt when either changes): the solver, the left view's taught
        pixel and inverse scatter (χ² of a move), and the right pixel σ (px)."""
        key = (self.taught, tuple(self.applied.tolist()), len(self._teach_l))
        c = self._solver_cache
        if c is not None and c[0][0] is key[0] and c[0][1:] == key[1:]:
            return c[1]
        cfg = self.config
        l0, r0, sl, sr = self.taught  # type: ignore[misc]
        n = len(self._teach_l) or cfg.teach_pairs
        k = math.sqrt(1.0 + 1.0 / n)
        s = float(np.max(sr)) * k
        prior = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
        solver = ReferenceSolver(self.rig0, r0, s, prior, applied=self.applied)
        inv = 1.0 / (k * np.broadcast_to(np.asarray(sl, np.float64), (2,)))
        left = (float(l0[0]), float(l0[1]), float(inv[0]), float(inv[1]))
        self._solver_cache = (key, (solver, left, s))
        self._combine_cache = None
        return solver, left, s

    def _sizes(self, obs: Sequence[Any], st: RigStatus) -> Estimate | None:
        """The yaw from the markers' sides (config ``sizes``; module docstring): each
        marker seen in both views gives one row against its taught side (its slope
        ``dS/dw`` from :func:`size_rows`, refreshed every ``SIZE_SLOPE_EVERY``
        sightings); a significant change is re-solved with the exact slope and once
        more linearised at the estimate (a 1° yaw is a 6 px disparity offset: the side
        is not linear in it to the 0.01° wanted). None when no taught marker is seen."""
        cfg = self.config
        rig = self.rig
        msg: dict[str, Any] = {}
        seen = []
        for o in obs:
            if getattr(o, "kind", None) != "marker" or getattr(o, "ambiguous", False):
                continue
            ex = getattr(o, "extra", None) or {}
            cl, cr = ex.get("corners_left"), ex.get("corners_right")
            if cl is None or cr is None:
                continue
            side, spx = _RigArrays.of(rig).side(cl, cr)
            taught = self.size_taught.get(o.name)
            if taught is None and self._size_alarm is not None:
                # no teaching on a rig with a change held: a marker taught now would
                # learn the changed rig as healthy, and its checks would clear the alarm
                msg[o.name] = {"phase": "not taught while a rig change is held"}
                continue
            if taught is None:
                got = self._size_teach.setdefault(o.name, [])
                got.append((side, spx))
                if len(got) >= cfg.teach_pairs:
                    self.size_taught[o.name] = _SizeTaught.from_sightings(
                        got, floor_px=cfg.min_size_sigma_px
                    )
                msg[o.name] = {"phase": "teaching", "side_mm": round(side, 4)}
                continue
            taught_mm = taught.side_at(spx)
            if taught_mm is None:
                msg[o.name] = {
                    "phase": "outside the taught size",
                    "side_px": round(spx, 2),
                    "taught_px": [round(taught.px[0], 2), round(taught.px[-1], 2)],
                }
                continue
            seen.append((o.name, cl, cr, side, spx, taught, taught_mm))
        if not seen:
            if msg:
                st.message["sizes"] = msg
            held = self._size_alarm
            if held is None:
                return None
            # a change found by a marker's side stays until a check shows none: the
            # marker leaving its taught size (or the view) does not clear it
            st.message["sizes_held"] = True
            return Estimate(
                held.w.copy(),
                held.cov,
                held.determined,
                held.n,
                held.source.split(" (")[0] + " (held: not checked now)",
                held.explained,
            )
        prior = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
        source = "+".join(n for n, *_ in seen) + " side"
        A = np.empty((len(seen), 3))
        b = np.empty(len(seen))
        for k, (name, cl, cr, side, spx, t, taught_mm) in enumerate(seen):
            sd = t.sigma_mm(spx)
            if t.slope is None or t.slope_age >= SIZE_SLOPE_EVERY:
                t.slope = size_rows(rig, cl, cr, t.side_mm, 1.0)[0][0]
                t.slope_age = 0
            t.slope_age += 1
            A[k] = t.slope / sd
            b[k] = (taught_mm - side) / sd
            msg[name] = {
                "phase": "checked",
                "side_mm": round(side, 4),
                "taught_mm": round(taught_mm, 4),
                "sigma_mm": round(sd, 4),
            }
        st.message["sizes"] = msg
        if len(b) == 1:
            est = solve_one_row(A[0], float(b[0]), prior_rad=prior, source=source)
        else:
            est = solve_rotation(A, b, prior_rad=prior, source=source)
        self._size_rows = (A, b)
        if est.chi2() <= cfg.chi2:
            self._size_alarm = None
            for (_, _, _, side, spx, t, _), bk in zip(seen, b, strict=True):
                if abs(bk) < SIZE_EXTEND_SIGMA:
                    t.extend(side, spx)
            return est
        # significant: exact slopes at w = 0, then once more at the estimate
        at = None
        for _ in range(2):
            rows = [
                size_rows(rig, cl, cr, tm, t.sigma_mm(spx), at_rad=at)
                for _, cl, cr, _, spx, t, tm in seen
            ]
            A = np.vstack([r[0] for r in rows])
            b = np.concatenate([r[1] for r in rows])
            new = solve_rotation(A, b, prior_rad=prior, source=source)
            if at is None:
                explained = new.explained  # the significance: at w = 0, exact
            at = new.w
        new.explained = explained
        self._size_rows = (A, b)
        self._size_alarm = new
        return new

    def _feature_check(self, pair: Any, obs: Sequence[Any], frame: int) -> bool:
        cfg = self.config
        trig = False
        for o in obs:
            if o.rect_left is None or o.rect_right is None or o.image_free:
                continue
            dy = float(o.rect_left[1] - o.rect_right[1])
            m = self._dy_mean.get(o.name)
            if m is not None and abs(dy - m) > cfg.dy_trigger_px:
                trig = True
            self._dy_mean[o.name] = dy if m is None else 0.8 * m + 0.2 * dy
        every = cfg.feature_every
        return bool(trig or (every and self._pairs % every == 1) or (every and self._pairs == 1))

    def update(
        self,
        pair: Any,
        obs: Sequence[Any],
        targets_px: tuple[ArrayLike, ArrayLike] | None,
        sigma_mm: float | None,
        *,
        reference_obs: Any = None,
    ) -> RigStatus:
        """One pair's rig-health flags.

        ARGUMENTS
            pair: the FramePair (images for the feature check; ``index``).
            obs: the pair's target observations (their vertical mismatch triggers a
                feature check).
            targets_px: raw ((2, 2) left, (2, 2) right) pixels of the two measured
                points (None when not both seen), for the implied bias.
            sigma_mm: the reading's σ to compare the implied bias with.
            reference_obs: the reference's Observation this pair (None: not found).
        """
        cfg = self.config
        self._pairs += 1
        frame = int(getattr(pair, "index", self._pairs))
        st = RigStatus()
        est = self._reference(reference_obs, frame, st) if self.ref_name else None
        if self.ref_name is None and cfg.sizes == "auto":
            est = self._sizes(obs, st)
        # a reference change with no recent feature check: check the features now
        # (they fix the roll that one reference point cannot tell from a yaw)
        # and, while a change is being resolved, on every pair, pooling the matches
        # (one check fixes the roll to ~0.1°, too little to correct a yaw through a
        # reference off the image centre)
        first = est is not None and est.chi2() > cfg.chi2 and not self._changing
        images = getattr(pair, "left", None) is not None
        if (self._feature_check(pair, obs, frame) or first or self._changing) and images:
            pl, pr = match_features(pair.left, pair.right, max_features=cfg.max_features)
            if first or self._changing:
                self._pool.append((pl, pr))
                pl = np.concatenate([a for a, _ in self._pool])
                pr = np.concatenate([b for _, b in self._pool])
            fe = estimate_from_features(self.rig, pl, pr, prior_deg=cfg.prior_deg)
            self._features = fe
            self._features_pair = self._pairs
            st.message["features_checked"] = len(self._pool) or 1
        fe = self._features
        if fe is not None:
            if self._features_msg is None or self._features_msg[0] is not fe:
                self._features_msg = (fe, {**fe.to_dict(), "matches": fe.n})
            st.message["features"] = dict(self._features_msg[1])
        # combine: the reference fixes yaw/pitch, features fix pitch/roll
        if est is not None and fe is not None and fe.determined.any():
            # the features' pitch and roll replace the reference's priors there
            # (combine(), its constants cached per solver and feature estimate)
            if est.source == "reference":
                solver = self._solver()[0]
                cc = self._combine_cache
                if cc is None or cc.solver is not solver or cc.fe is not fe:
                    p = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
                    cc = self._combine_cache = _CombineCache(solver, fe, p)
                est = cc.apply(est)
            elif "(held" in est.source:
                p = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
                est = combine(est, fe, p)
            else:  # a marker's side: combined from its rows (they change every pair)
                p = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
                if self._fe_info is None or self._fe_info[0] is not fe:
                    self._fe_info = (fe, FeatureInformation.of(fe, p))
                est = combine_rows(*self._size_rows, est, fe, p, info=self._fe_info[1])
            self._recent.append(est.w.copy())  # corrections: reference + features' roll
        elif est is None:
            est = fe
        if est is None:
            return self._finish(st, None)
        st.message["estimate"] = est.to_dict()
        significant = est.chi2() > cfg.chi2
        checking = self.applied_since is not None and self._consistent < cfg.consistent_pairs
        self._changing = significant or checking
        if not self._changing:
            self._pool.clear()
        if not significant:
            if self.applied_since is not None and self._consistent < cfg.consistent_pairs:
                self._consistent += 1
                if self._consistent < cfg.consistent_pairs:
                    st.flags.append(
                        (
                            DEGRADED,
                            f"rig: corrected {self._applied_text()}: checking "
                            f"{self._consistent} of {cfg.consistent_pairs}",
                        )
                    )
            return self._finish(st, est)
        self._consistent = 0
        bias = None
        bias_s = 0.0
        if targets_px is not None:
            bias = implied_bias_mm(self.rig, est.w, *targets_px)
            bias_s = bias_sigma_mm(self.rig, est, *targets_px, base=bias)
            st.message["implied_bias_mm"] = round(bias, 4)
            st.message["implied_bias_sigma_mm"] = round(bias_s, 4)
        # correction from the reference's recent agreeing estimates
        if cfg.apply_correction and est.source.startswith("reference"):
            self._maybe_correct(st, frame)
        limit = sigma_mm if sigma_mm is not None else 0.0
        if bias is None or abs(bias) + 2 * bias_s > limit:
            btxt = f"{bias:+.2f}±{bias_s:.2f} mm" if bias is not None else "unknown (no reading)"
            st.flags.append(
                (
                    INVALID,
                    f"rig: right camera turned {est.text()} ({est.source}); "
                    f"implied distance bias {btxt}",
                )
            )
        return self._finish(st, est)

    def _maybe_correct(self, st: RigStatus, frame: int) -> None:
        cfg = self.config
        if len(self._recent) < cfg.window:
            return
        fe = self._features
        recent = self._pairs - self._features_pair <= 2 * cfg.window
        if fe is None or not fe.determined[2] or not recent:
            return  # the roll is not checked: no correction (the reading stays INVALID)
        if abs(fe.w[2]) > 3 * fe.sigma[2]:
            return  # a roll: the features do not fix it well enough to correct (~0.1°)
        W = np.array(self._recent)
        spread = W.std(axis=0)
        mean = W.mean(axis=0)
        # the window agrees: every component's spread below 1/4 of the mean change
        if np.linalg.norm(spread[:2]) > 0.25 * np.linalg.norm(mean[:2]):
            return
        self.applied = self.applied + mean
        self.applied_since = frame
        self._consistent = 0
        self._recent.clear()
        self._features = None  # relative to the old rig: check again
        self._pool.clear()
        st.new_rig = self.rig

    def _applied_text(self) -> str:
        d = np.degrees(self.applied)
        return " ".join(f"{a} {v:+.3f}°" for a, v in zip(AXES, d, strict=True))

    def _finish(self, st: RigStatus, est: Estimate | None) -> RigStatus:
        if self.applied_since is not None:
            d = np.degrees(self.applied)
            st.correction = {
                **{f"{a}_deg": round(float(v), 4) for a, v in zip(AXES, d, strict=True)},
                "applied": True,
                "since_frame": int(self.applied_since),
            }
        elif est is not None and est.chi2() > self.config.chi2:
            d = np.degrees(est.w)
            st.correction = {
                **{f"{a}_deg": round(float(v), 4) for a, v in zip(AXES, d, strict=True)},
                "applied": False,
            }
        return st


def build_rig_health(
    rig: StereoRig,
    reference: str | None,
    *,
    config: RigHealthConfig | None = None,
    target_options: dict[str, Any] | None = None,
    sizes: Sequence[str] = (),
) -> RigHealth:
    """A :class:`RigHealth` with the reference given as a ``--targets``-style spec
    (``marker:9``, ``red-circle-1``, ``point:321,147``) or None (features only). A spec
    naming one of a kind's names (``red-circle-1``) uses that name. ``sizes``: marker
    specs (``marker:7``) located for the known-size check even when they are not
    measured (``live --rig-size``; measured markers are used anyway)."""
    from stereodist.targets.base import _REGISTRY, split_specs

    opts = {"image_size": rig.image_size, **(target_options or {})}

    def targets_of(spec: str, option: str) -> list[Any]:
        try:
            return [_REGISTRY[s.kind].from_spec(s.arg, **opts) for s in split_specs(spec)]
        except InputError as exc:  # the target's own words, under this option's name
            msg = str(exc).removeprefix("--targets: ")
            raise InputError(f"{option} {spec!r}: {msg}") from None

    size_targets = []
    for spec in sizes:
        got = targets_of(spec.strip(), "--rig-size")
        if len(got) != 1 or getattr(got[0], "kind", None) != "marker":
            raise InputError(f"--rig-size {spec!r}: expected one marker target (marker:ID)")
        size_targets.append(got[0])
    if reference is None:
        h = RigHealth(rig, None, config=config)
    else:
        spec = reference.strip()
        name = None
        if spec.startswith("red-circle-"):  # one disc of the pair
            name, spec = spec, "red-circles"
        targets = targets_of(spec, "--rig-reference")
        if len(targets) != 1:
            raise InputError(
                f"--rig-reference {reference!r}: expected one target, got {len(targets)}"
            )
        h = RigHealth(rig, targets[0], reference_name=name, config=config)
    h.size_targets = size_targets
    return h


def pipeline_step(health: RigHealth, pipe: Any, pair: Any, obs: Sequence[Any]) -> RigStatus:
    """The pipeline's rig-health step (called by ``MeasurementPipeline.process`` after
    the primitives): locate the reference (or reuse the measured target of that name),
    update the monitor, and switch the pipeline to a corrected rig when one was applied.
    """
    ref = None
    if health.reference is not None:
        same = [o for o in obs if o.name == health.ref_name]
        if same:
            ref = same[0]
        else:
            found = health.reference.locate(pair.left, pair.right, pipe.stereo)
            ref = next((o for o in found if o.name == health.ref_name), None)
    a, b = (next((o for o in obs if o.name == n), None) for n in pipe.names)
    if health.size_targets and health.ref_name is None and health.config.sizes == "auto":
        have = {o.name for o in obs}
        extra = [
            o
            for t in health.size_targets
            if t.name not in have
            for o in t.locate(pair.left, pair.right, pipe.stereo)
        ]
        obs = [*obs, *extra]
    px = None
    if (
        a is not None
        and b is not None
        and not a.image_free
        and not b.image_free
        and all(v is not None for v in (a.left_px, a.right_px, b.left_px, b.right_px))
    ):
        px = (np.array([a.left_px, b.left_px], float), np.array([a.right_px, b.right_px], float))
    st = health.update(pair, obs, px, health.last_sigma, reference_obs=ref)
    if st.new_rig is not None:
        from stereodist.live.stereo import SparseStereo

        pipe.stereo = SparseStereo(st.new_rig, depth_range_mm=pipe.safety_config.depth_range_mm)
    return st


# -- taught reference files and the offline check (``stereodist check-rig``) ---------------
TAUGHT_SCHEMA = "stereodist.rig_reference/1"


def taught_to_dict(health: RigHealth) -> dict[str, Any]:
    """The taught reference as JSON (``stereodist.rig_reference/1``): its name, mean raw
    pixels in both views and their per-axis scatter (px), and the pairs averaged."""
    if health.taught is None:
        raise InputError("the rig reference was not seen in enough pairs to teach it")
    l0, r0, sl, sr = health.taught
    return {
        "schema": TAUGHT_SCHEMA,
        "name": health.ref_name,
        "left_px": l0.tolist(),
        "right_px": r0.tolist(),
        "sigma_left_px": np.asarray(sl, float).tolist(),
        "sigma_right_px": np.asarray(sr, float).tolist(),
        "pairs": len(health._teach_l),
    }


def load_taught(health: RigHealth, doc: dict[str, Any], *, where: str = "taught file") -> None:
    """Set ``health``'s taught reference from :func:`taught_to_dict`'s JSON."""
    if doc.get("schema") != TAUGHT_SCHEMA:
        raise InputError(f"{where}: not a {TAUGHT_SCHEMA} file")
    try:
        vals = [
            np.asarray(doc[k], np.float64).reshape(2)
            for k in ("left_px", "right_px", "sigma_left_px", "sigma_right_px")
        ]
    except (KeyError, ValueError, TypeError) as exc:
        raise InputError(f"{where}: bad or missing field ({exc})") from None
    if not all(np.all(np.isfinite(v)) for v in vals):
        raise InputError(f"{where}: values must be finite")
    health.taught = (vals[0], vals[1], vals[2], vals[3])
    health._teach_l = [vals[0]] * int(doc.get("pairs", health.config.teach_pairs))


@dataclass
class RigCheck:
    """Result of :func:`check_rig`: the estimate (or None), the bias of a 100 mm
    distance at 150 mm depth (mm) and its σ, the verdict (``fine``, ``re-calibrate``,
    ``correctable``), and the evidence used."""

    estimate: Estimate | None
    bias_mm: float | None
    bias_sigma_mm: float | None
    verdict: str
    why: str
    evidence: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"verdict": self.verdict, "why": self.why, **self.evidence}
        if self.estimate is not None:
            out["estimate"] = self.estimate.to_dict()
            out["chi2"] = round(self.estimate.chi2(), 2)
        out["bias_at_100mm_mm"] = None if self.bias_mm is None else round(self.bias_mm, 4)
        out["bias_sigma_mm"] = None if self.bias_sigma_mm is None else round(self.bias_sigma_mm, 4)
        return out


def check_rig(
    rig: StereoRig,
    pairs: Sequence[Any],
    *,
    health: RigHealth | None = None,
    feature_pairs: int = 5,
    tolerance_mm: float = 0.1,
    chi2: float = 16.0,
    max_sigma_deg: float = 0.05,
    max_dy: float = 0.5,
) -> RigCheck:
    """A rig health check from a short capture without a board.

    ARGUMENTS
        pairs: FramePairs (a few dozen). health: a :class:`RigHealth` with a reference
            and its taught position (None: features only). feature_pairs: how many of
            the pairs (evenly spread) are matched for features. tolerance_mm: a bias of
            a 100 mm distance below this is ``fine`` (if also the vertical mismatch the
            change causes anywhere in the image, :func:`max_dy_px`, is below ``max_dy``
            px: a pitch barely biases a distance but fails the epipolar rule).
            max_sigma_deg: a correction is offered only when each angle that matters is
            known to this σ.

    RETURNED VALUE
        :class:`RigCheck`. Verdicts: ``fine`` (no significant change, or its bias
        below ``tolerance_mm``); ``correctable`` (significant, and the reference fixes
        yaw and pitch and the features the roll to ``max_sigma_deg``); else
        ``re-calibrate``.
    """
    if not pairs:
        raise InputError("check-rig: no pairs")
    ev: dict[str, Any] = {"pairs": len(pairs)}
    ref_est = None
    if health is not None and health.reference is not None:
        if health.taught is None:
            raise InputError("check-rig: the reference needs a taught file (--taught)")
        from stereodist.live.stereo import SparseStereo

        st = SparseStereo(rig)
        rp = []
        for p in pairs:
            o = next(
                (
                    o
                    for o in health.reference.locate(p.left, p.right, st)
                    if o.name == health.ref_name
                ),
                None,
            )
            if o is not None and o.left_px is not None and o.right_px is not None:
                rp.append((np.asarray(o.left_px, float), np.asarray(o.right_px, float)))
        ev["reference_pairs"] = len(rp)
        if len(rp) >= 3:
            l0, r0, sl, sr = health.taught
            L = np.array([a for a, _ in rp])
            R = np.array([b for _, b in rp])
            ev["reference_left_shift_px"] = (L.mean(axis=0) - l0).round(3).tolist()
            s_now = max(float(R.std(axis=0, ddof=1).max()), health.config.min_sigma_px)
            s = float(np.hypot(s_now / np.sqrt(len(R)), float(np.max(sr)) / 3.0))
            A, b = reference_rows(rig, r0, R.mean(axis=0), s)
            p3 = np.radians([1.0, 1.0, health.config.roll_prior_deg])
            ref_est = solve_rotation(A, b, prior_rad=p3, source="reference")
            dl = L.mean(axis=0) - l0
            if np.sum((dl / np.maximum(sl, health.config.min_sigma_px)) ** 2) > chi2:
                ev["reference_moved"] = True
                ref_est = None
    idx = np.unique(np.linspace(0, len(pairs) - 1, max(1, feature_pairs)).round().astype(int))
    pl_all, pr_all = [], []
    for i in idx:
        pl, pr = match_features(pairs[i].left, pairs[i].right)
        pl_all.append(pl)
        pr_all.append(pr)
    fe = estimate_from_features(rig, np.concatenate(pl_all), np.concatenate(pr_all))
    ev["feature_matches"] = int(sum(len(p) for p in pl_all))
    est = ref_est
    if ref_est is not None and fe is not None and fe.determined.any():
        p3 = np.radians([1.0, 1.0, health.config.roll_prior_deg if health else 1.0])
        est = combine(ref_est, fe, p3)
    elif est is None:
        est = fe
    if est is None:
        return RigCheck(
            None, None, None, "re-calibrate", "no evidence (no reference, no features)", ev
        )
    bias = bias_at_100mm(rig, est.w)
    # σ of the bias: numerical gradient over the angles, through the covariance
    g = np.array([(bias_at_100mm(rig, est.w + 1e-5 * e) - bias) / 1e-5 for e in np.eye(3)])
    cov_b = est.cov.copy()
    cov_b[~est.determined, :] = 0.0  # not determined (features' yaw): no σ claimed
    cov_b[:, ~est.determined] = 0.0
    bias_s = float(np.sqrt(g @ cov_b @ g))
    dy = max_dy_px(rig, est.w)
    ev["max_dy_px"] = round(dy, 3)
    small_dy = dy < max_dy
    if est.chi2() <= chi2 or (abs(bias) + 2 * bias_s < tolerance_mm and small_dy):
        why = (
            f"no significant change (χ² {est.chi2():.1f} <= {chi2:g})"
            if est.chi2() <= chi2
            else f"bias {bias:+.3f} mm below {tolerance_mm:g} mm"
        )
        if not est.source.startswith("reference"):
            why += "; yaw unchecked (features only: give a taught --rig-reference)"
        return RigCheck(est, bias, bias_s, "fine", why, ev)
    sd = np.degrees(est.sigma)
    has_ref = est.source.startswith("reference")
    roll_ok = fe is not None and bool(fe.determined[2]) and sd[2] < 3 * max_sigma_deg
    if has_ref and np.all(sd[:2] < max_sigma_deg) and roll_ok:
        return RigCheck(est, bias, bias_s, "correctable", "the evidence fixes the rotation", ev)
    why = (
        "pitch/roll changed; a correction needs a taught reference (for yaw)"
        if not has_ref
        else f"the rotation is not fixed to {max_sigma_deg:g}° (σ {np.round(sd, 3).tolist()}°)"
    )
    return RigCheck(est, bias, bias_s, "re-calibrate", why, ev)
