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
   views are averaged (the taught position and its measured scatter). A rig-fixed
   point does not move in either image. Afterwards, each pair:

   - its **left** pixel moved beyond its scatter (χ², 2 dof): the *reference* moved
     (a jaw opening, a slipped sticker) or the left camera did; it is not a knock of
     the right camera. Reason ``rig-ref:<name>: moved ...`` (DEGRADED: the witness is
     lost while it is away; no correction is estimated from it);
   - else its **right** pixel moved beyond its scatter: the right camera turned. Two
     equations give yaw and pitch (roll is held by a prior of ``prior_deg``, or taken
     from the features below).

2. **Matched features, without a reference** (every ``feature_every`` pairs, and at once
   when a measured target's vertical mismatch jumps by ``dy_trigger_px``): ORB features
   matched left-right; each match's epipolar residual under the calibrated rig is
   linear in ``w``: ``n_R^T (I + [w]x) E n_L = 0``. Pitch and roll are well determined;
   yaw only through the ``x y`` term (far corners of a wide-angle lens), so its σ is
   large unless the features cover the image (the docs say: yaw is undetectable without
   a reference on a central scene).

Response, per pair: the estimate ``w`` (with its covariance) that is significant
(χ² over its determined components > ``chi2``) gives the *implied bias* of this
reading: its two targets re-triangulated with the rig corrected by ``w``, minus the
reading. Flags (reason prefix ``rig:``):

- ``rig: right camera turned yaw Y° pitch P° roll R° (±σ); implied distance bias B mm``
  INVALID while ``|B|`` exceeds the reading's σ (a systematic error larger than the
  stated σ is a wrong number; INVALID rather than DEGRADED because the robot must not
  act on it). A significant change with ``|B|`` below σ leaves the reading VALID and is
  reported in the message's ``rig_health``.
- with ``apply_correction=True`` (``live --rig-correct``) and a reference: once
  ``window`` consecutive per-pair estimates agree, the correction is applied (the
  pipeline's rig becomes ``dR R, dR T``), reported in every message as
  ``rig_correction`` (never silently) and the pairs after it are DEGRADED ``rig:
  corrected ...: checking k of n`` until ``consistent_pairs`` pairs show no remaining
  significant change; then VALID again (``rig_correction`` stays in the message).

``rig-ref:`` prefixes (DEGRADED): ``rig-ref:<name>: moved`` (above), ``rig-ref:<name>:
not seen`` (the reference is not found in both views this pair: the rig is unchecked
on this pair, the reading keeps its state otherwise... it is DEGRADED, the witness is
missing).

SYNOPSIS
    >>> import numpy as np
    >>> J = motion_jacobian(np.array([[0.0, 0.0]]))   # at the image centre
    >>> J[0].round(3).tolist()
    [[-0.0, 1.0, -0.0], [-1.0, 0.0, 0.0]]
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.rig import StereoRig

DEGRADED = "DEGRADED"
INVALID = "INVALID"
AXES = ("pitch", "yaw", "roll")
# Per-match σ floor (px) and covariance inflation of the feature estimate: on the
# rendered drinking scene, repeated checks scatter ~2x more than the fit's σ says.
FEATURE_MIN_SIGMA_PX = 0.2
FEATURE_COV_INFLATION = 4.0


@dataclass(frozen=True)
class RigHealthConfig:
    """Bounds of the rig-health rules (keyword, validated).

    teach_pairs: pairs averaged into the reference's taught position.
    chi2: significance of a change (χ²; 16 ≈ 4σ in one dimension, p ≈ 3e-4 in two).
    min_sigma_px: floor of the reference's per-axis pixel scatter (px).
    prior_deg: prior 1-σ of each angle (deg) for components the evidence leaves open.
    roll_prior_deg: prior 1-σ of the roll when only the reference is seen (one point
        cannot tell a roll from a yaw; the features fix the roll when they run).
    feature_every: run the feature check every N pairs (0: never).
    dy_trigger_px: a measured target's vertical mismatch jumping by this much from its
        running mean triggers a feature check on that pair.
    max_features: ORB features per image.
    window: per-pair reference estimates averaged into a correction.
    apply_correction: apply the estimated correction (explicit opt-in, reported).
    consistent_pairs: after a correction, pairs without a significant residual change
        before VALID again.
    """

    teach_pairs: int = 10
    chi2: float = 16.0
    min_sigma_px: float = 0.03
    prior_deg: float = 1.0
    roll_prior_deg: float = 0.05
    feature_every: int = 90
    dy_trigger_px: float = 0.25
    max_features: int = 400
    window: int = 8
    apply_correction: bool = False
    consistent_pairs: int = 5

    def __post_init__(self) -> None:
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

    @property
    def sigma(self) -> NDArray[np.float64]:
        return np.sqrt(np.diag(self.cov))

    def chi2(self) -> float:
        """Significance of the change: the χ² the rotation explains (the evidence's χ²
        at w = 0 minus at ``w``), independent of how the angles are parametrised."""
        return float(self.explained)

    def to_dict(self) -> dict[str, Any]:
        deg = np.degrees(self.w)
        sd = np.degrees(self.sigma)
        out: dict[str, Any] = {
            f"{a}_deg": round(float(v), 4) for a, v in zip(AXES, deg, strict=True)
        }
        out["sigma_deg"] = [round(float(v), 4) for v in sd]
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
    est.cov = est.cov * FEATURE_COV_INFLATION
    est.explained /= FEATURE_COV_INFLATION
    est.determined = np.sqrt(np.diag(est.cov)) < 0.5 * prior
    return est


def implied_bias_mm(
    rig: StereoRig, w_rad: ArrayLike, left_px: ArrayLike, right_px: ArrayLike
) -> float:
    """The distance bias (mm) of two points seen at raw pixels ``left_px``/``right_px``
    (2, 2) when the true rig is ``rig`` turned by ``w_rad``: distance measured with
    ``rig`` minus distance with the turned rig (linear triangulation, both exact)."""
    from stereodist.geometry.triangulation import triangulate_midpoint

    pl = np.asarray(left_px, np.float64).reshape(2, 2)
    pr = np.asarray(right_px, np.float64).reshape(2, 2)
    a = triangulate_midpoint(rig, pl, pr)
    b = triangulate_midpoint(rotate_right(rig, w_rad), pl, pr)
    return float(np.linalg.norm(a[0] - a[1]) - np.linalg.norm(b[0] - b[1]))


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

    @property
    def rig(self) -> StereoRig:
        """The rig measured with now (the calibration, after any applied correction)."""
        return rotate_right(self.rig0, self.applied) if np.any(self.applied) else self.rig0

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
        l0, r0, sl, sr = self.taught
        n = len(self._teach_l) or cfg.teach_pairs
        k = np.sqrt(1.0 + 1.0 / n)
        dl = np.asarray(obs.left_px, float) - l0
        chi_l = float(np.sum((dl / (k * sl)) ** 2))
        ref_msg: dict[str, Any] = {"name": name, "left_shift_px": [round(float(v), 3) for v in dl]}
        st.message["reference"] = ref_msg
        if chi_l > cfg.chi2:
            st.flags.append(
                (
                    DEGRADED,
                    f"rig-ref:{name}: moved {np.hypot(*dl):.2f} px in the left view "
                    "(the reference moved, not the right camera); rig unchecked",
                )
            )
            ref_msg["phase"] = "moved"
            return None
        s = float(np.max(sr)) * k
        A, b = reference_rows(self.rig0, r0, obs.right_px, s, applied=self.applied)
        prior = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
        est = solve_rotation(A, b, prior_rad=prior, source="reference")
        ref_msg["phase"] = "checked"
        ref_msg["right_shift_px"] = [round(float(v), 3) for v in b * s]
        return est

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
        if est is not None:  # corrections come from the reference alone
            self._recent.append(est.w.copy())
        if self._feature_check(pair, obs, frame) and cfg.feature_every >= 0:
            pl, pr = match_features(pair.left, pair.right, max_features=cfg.max_features)
            fe = estimate_from_features(self.rig, pl, pr, prior_deg=cfg.prior_deg)
            self._features = fe
            st.message["features_checked"] = True
        fe = self._features
        if fe is not None:
            st.message["features"] = {**fe.to_dict(), "matches": fe.n}
        # combine: the reference fixes yaw/pitch, features fix pitch/roll
        if est is not None and fe is not None and fe.determined[2]:
            # the features' roll replaces the reference's roll prior
            p = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
            H = np.linalg.inv(est.cov) - np.diag(1.0 / p**2) + np.linalg.inv(fe.cov)
            cov = np.linalg.inv(H)
            w = cov @ (np.linalg.solve(est.cov, est.w) + np.linalg.solve(fe.cov, fe.w))
            est = Estimate(
                w,
                cov,
                est.determined | fe.determined,
                est.n + fe.n,
                "reference+features",
                est.explained + fe.explained,
            )
        elif est is None:
            est = fe
        if est is None:
            return self._finish(st, None)
        st.message["estimate"] = est.to_dict()
        significant = est.chi2() > cfg.chi2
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
        if targets_px is not None:
            bias = implied_bias_mm(self.rig, est.w, *targets_px)
            st.message["implied_bias_mm"] = round(bias, 4)
        # correction from the reference's recent agreeing estimates
        if cfg.apply_correction and est.source.startswith("reference"):
            self._maybe_correct(st, frame)
        limit = sigma_mm if sigma_mm is not None else 0.0
        if bias is None or abs(bias) > limit:
            btxt = f"{bias:+.2f} mm" if bias is not None else "unknown (no reading)"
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
) -> RigHealth:
    """A :class:`RigHealth` with the reference given as a ``--targets``-style spec
    (``marker:9``, ``red-circle-1``, ``point:321,147``) or None (features only). A spec
    naming one of a kind's names (``red-circle-1``) uses that name."""
    if reference is None:
        return RigHealth(rig, None, config=config)
    from stereodist.targets.base import _REGISTRY, split_specs

    spec = reference.strip()
    name = None
    if spec.startswith("red-circle-"):  # one disc of the pair
        name, spec = spec, "red-circles"
    opts = {"image_size": rig.image_size, **(target_options or {})}
    targets = [_REGISTRY[s.kind].from_spec(s.arg, **opts) for s in split_specs(spec)]
    if len(targets) != 1:
        raise InputError(f"--rig-reference {reference!r}: expected one target, got {len(targets)}")
    return RigHealth(rig, targets[0], reference_name=name, config=config)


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
