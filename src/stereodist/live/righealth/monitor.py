"""The rig-health monitor: the evidence of one pair in, flags and a corrected rig out.

:class:`RigHealth` combines the evidence (a rig-fixed reference,
:mod:`~stereodist.live.righealth.reference`; matched features,
:mod:`~stereodist.live.righealth.features`; known sizes,
:mod:`~stereodist.live.righealth.sizes`) into one estimate of the right camera's turn
per pair, and turns a change into flags. The pipeline's whole contact with it is
:meth:`RigHealth.step` (one pair: its observations and the stereo model in, a
:class:`RigStatus` out, whose ``new_rig`` the pipeline applies itself).

Response, per pair: an estimate ``w`` whose explained χ² exceeds ``chi2`` is a
*significant change*; it gives the *implied bias* ``B`` of this reading (its two targets
re-triangulated with the rig corrected by ``w``, minus the reading,
:mod:`~stereodist.live.righealth.bias`) and its σ ``S`` (through the estimate's
covariance). Reasons and states:

- ``rig: right camera turned yaw Y±s° ...; implied distance bias B±S mm``: INVALID while
  ``|B| + 2 S`` exceeds the reading's σ (the last reported σ). INVALID rather than
  DEGRADED: a systematic error larger than the stated σ is a wrong number, which the
  robot must not act on. A significant change below that leaves the reading VALID; the
  estimate is in the message's ``rig_health``.
- with ``apply_correction=True`` (``live --rig-correct``) and a reference: once
  ``window`` consecutive combined estimates agree and the features checked since the
  change found no significant roll, the correction is applied (``RigStatus.new_rig``:
  ``dR R, dR T``, measured with from then on) and reported in every message as
  ``rig_correction`` (never silently). A roll is not corrected (the features fix it to
  ~0.1° only, and through a reference off the image centre a roll error leaks into the
  yaw): INVALID stays.
- ``rig: corrected ...: checking k of n`` (DEGRADED) on the pairs after a correction
  until ``consistent_pairs`` pairs show no remaining significant change; then VALID.
- ``rig-ref:<name>: moved ...`` (DEGRADED) and ``rig-ref:<name>: not seen in both views;
  rig unchecked`` (DEGRADED: the witness is missing on this pair); ``rig-ref:<name>: not
  taught ...`` (DEGRADED) on every pair after the teaching window (``teach_window``)
  until the named reference has been taught.

Without a reference (``--rig-check``) the features and the known sizes are used; a
size-based estimate is never applied as a correction (INVALID stays until the rig is
re-calibrated or a reference fixes it).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.live.righealth.bias import bias_sigma_mm, implied_bias_mm
from stereodist.live.righealth.config import RigHealthConfig
from stereodist.live.righealth.features import estimate_from_features, match_features
from stereodist.live.righealth.model import (
    AXES,
    Estimate,
    FeatureInformation,
    combine,
    combine_rows,
    rotate_right,
)
from stereodist.live.righealth.reference import CombineCache, ReferenceWitness, Taught
from stereodist.live.righealth.sizes import SizeTaught, SizeWitness
from stereodist.rig import StereoRig
from stereodist.state import State

if TYPE_CHECKING:
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sources.base import FramePair
    from stereodist.targets.base import Observation, Target

__all__ = ["RigHealth", "RigStatus"]


@dataclass
class RigStatus:
    """Result of :meth:`RigHealth.update`: ``flags`` [(state, reason)], ``message`` (the
    JSON-ready ``rig_health`` dict), ``correction`` (the applied correction's dict or
    None), ``new_rig`` (a rig to measure with from now on, or None)."""

    flags: list[tuple[State, str]] = field(default_factory=list)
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
        reference: Target | None = None,
        *,
        reference_name: str | None = None,
        config: RigHealthConfig | None = None,
    ) -> None:
        self.config = config or RigHealthConfig()
        self.rig0 = rig
        self.reference = reference
        names = list(reference.names) if reference is not None else []
        if reference_name is not None and reference_name not in names:
            raise InputError(f"--rig-reference: no target named {reference_name!r} in {names}")
        self.ref_name = reference_name or (names[0] if names else None)
        self._ref = (
            ReferenceWitness(reference, self.ref_name, self.config)
            if reference is not None and self.ref_name
            else None
        )
        self._sizes = SizeWitness(self.config)
        self.size_targets: list[Target] = []  # markers located for the size check only
        self.applied = np.zeros(3)  # rad, the correction applied so far
        self.applied_since: int | None = None
        self._recent: deque[NDArray] = deque(maxlen=self.config.window)
        self._consistent = 0
        self._pairs = 0
        # the feature check: its last estimate and when, the targets' running vertical
        # mismatch (a jump triggers a check), and the matches pooled while a change is
        # being resolved (features on every pair meanwhile)
        self._features: Estimate | None = None
        self._features_pair = -(10**9)
        self._dy_mean: dict[str, float] = {}
        self._changing = False
        self._pool: list[tuple[NDArray, NDArray]] = []
        # per-pair constants, rebuilt when their inputs change (see CombineCache)
        self._combine_cache: CombineCache | None = None
        self._features_msg: tuple[Estimate, dict[str, Any]] | None = None
        self._fe_info: tuple[Estimate, Any] | None = None
        self._rig_cache: tuple[tuple[float, ...], StereoRig] | None = None

    @property
    def rig(self) -> StereoRig:
        """The rig measured with now (the calibration, after any applied correction)."""
        if not np.any(self.applied):
            return self.rig0
        key = tuple(self.applied.tolist())
        if self._rig_cache is None or self._rig_cache[0] != key:
            self._rig_cache = (key, rotate_right(self.rig0, self.applied))
        return self._rig_cache[1]

    # -- the reference's taught position --------------------------------------------------
    @property
    def taught(self) -> Taught | None:
        """The taught reference: mean raw pixels in the left and right views and their
        per-axis scatter (px), each (2,); None before it is taught (or without one)."""
        return None if self._ref is None else self._ref.taught

    @property
    def taught_pairs(self) -> int:
        """The sightings averaged into :attr:`taught` (0 before)."""
        return 0 if self._ref is None else self._ref.taught_pairs

    def _witness(self) -> ReferenceWitness:
        if self._ref is None:
            raise InputError("rig health: no reference (--rig-reference) to teach")
        return self._ref

    def teach(self, left_px: Sequence[ArrayLike], right_px: Sequence[ArrayLike]) -> None:
        """Set the taught reference from raw pixels of several pairs (each (2,))."""
        self._witness().teach(left_px, right_px)

    def set_taught(self, taught: Taught, *, pairs: int) -> None:
        """Set the taught reference (:attr:`taught`'s four (2,) arrays), averaged from
        ``pairs`` sightings (a taught file)."""
        self._witness().set_taught(taught, pairs)

    def teach_from(
        self, pairs: Sequence[FramePair], stereo: SparseStereo, *, min_pairs: int = 3
    ) -> int:
        """Teach the reference from FramePairs (``check-rig --teach``): located in each
        (:meth:`reference_pixels`), averaged over those where it is seen in both views;
        returns their number. Raises InputError when fewer than ``min_pairs``."""
        return self._witness().teach_from(pairs, stereo, min_pairs=min_pairs)

    def reference_pixels(
        self, pairs: Sequence[FramePair], stereo: SparseStereo
    ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """The reference's raw ``(left_px, right_px)`` in each of the FramePairs where it
        is seen in both views (its target's own ``locate`` with ``stereo``)."""
        return self._witness().pixels(pairs, stereo)

    @property
    def size_taught(self) -> dict[str, SizeTaught]:
        """Each marker's taught side (the known-size evidence), by name."""
        return self._sizes.taught

    # -- the pipeline's step --------------------------------------------------------------
    def step(
        self,
        pair: FramePair,
        obs: Sequence[Observation],
        stereo: SparseStereo,
        *,
        measured: Sequence[str],
        sigma_mm: float | None,
    ) -> RigStatus:
        """The pipeline's rig-health step (after the primitives of a pair): locate the
        reference (or reuse the measured target of that name) and the ``--rig-size``
        markers, and :meth:`update` the monitor.

        ARGUMENTS
            pair: the FramePair. obs: its target observations. stereo: the pipeline's
                :class:`~stereodist.geometry.sparse_stereo.SparseStereo` (for locating).
            measured: the names of the two measured targets (their raw pixels give the
                implied bias). sigma_mm: the last reported reading's σ.

        RETURNED VALUE
            :class:`RigStatus`; its ``new_rig`` (an applied correction) is for the
            caller to measure with from now on.
        """
        ref = None
        if self._ref is not None:
            ref = self._ref.locate(pair.left, pair.right, stereo, obs)
        a, b = (next((o for o in obs if o.name == n), None) for n in measured)
        if self.size_targets and self.ref_name is None and self.config.sizes == "auto":
            have = {o.name for o in obs}
            extra = [
                o
                for t in self.size_targets
                if t.names[0] not in have
                for o in t.locate(pair.left, pair.right, stereo)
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
            px = (
                np.array([a.left_px, b.left_px], float),
                np.array([a.right_px, b.right_px], float),
            )
        return self.update(pair, obs, px, sigma_mm, reference_obs=ref)

    # -- the monitor ----------------------------------------------------------------------
    def _feature_check(self, pair: FramePair, obs: Sequence[Observation], frame: int) -> bool:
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
        pair: FramePair,
        obs: Sequence[Observation],
        targets_px: tuple[ArrayLike, ArrayLike] | None,
        sigma_mm: float | None,
        *,
        reference_obs: Observation | None = None,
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
        est = None
        if self._ref is not None:
            est, flags, ref_msg = self._ref.check(reference_obs, self.rig0, self.applied)
            st.flags += flags
            st.message["reference"] = ref_msg
        elif cfg.sizes == "auto":
            est, size_msg = self._sizes.check(obs, self.rig)
            st.message.update(size_msg)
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
                solver = self._ref.solver(self.rig0, self.applied)[0]  # type: ignore[union-attr]
                cc = self._combine_cache
                if cc is None or cc.solver is not solver or cc.fe is not fe:
                    p = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
                    cc = self._combine_cache = CombineCache(solver, fe, p)
                est = cc.apply(est)
            elif "(held" in est.source:
                p = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
                est = combine(est, fe, p)
            else:  # a marker's side: combined from its rows (they change every pair)
                p = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
                if self._fe_info is None or self._fe_info[0] is not fe:
                    self._fe_info = (fe, FeatureInformation.of(fe, p))
                rows = self._sizes.rows
                assert rows is not None  # a marker side's estimate comes with its rows
                est = combine_rows(rows[0], rows[1], est, fe, p, info=self._fe_info[1])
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
                            State.DEGRADED,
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
                    State.INVALID,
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
