"""A reference fixed to the rig as evidence of rig health: yaw and pitch of the right camera.

``--rig-reference T`` names any target spec seen in both views: a small fiducial on the
helmet brim (``marker:9``), or the mouth of a face riding with the helmet. Over its
first ``teach_pairs`` sightings its raw pixels in both views are averaged (the taught
position and its measured scatter), or they come from a taught file
(:mod:`~stereodist.live.righealth.taught`). A rig-fixed point does not move in either
image. Afterwards, each pair (:meth:`ReferenceWitness.check`):

- its **left** pixel moved beyond its scatter (χ², 2 dof): the *reference* moved (a jaw
  opening, a slipped sticker) or the left camera did; it is not a knock of the right
  camera: ``rig-ref:<name>: moved ...`` (DEGRADED: the witness is lost while it is
  away; no estimate is made from it);
- else its **right** pixel moved beyond its scatter: the right camera turned. Two
  equations give yaw and pitch (:func:`reference_rows`); the roll is held at
  0 ± ``roll_prior_deg`` (one point cannot tell a roll from a yaw) unless the features
  find a significant one.

:class:`ReferenceSolver` is the per-pair fast path of :func:`reference_rows` +
:func:`~stereodist.live.righealth.model.solve_rotation`, :class:`CombineCache` that of
:func:`~stereodist.live.righealth.model.combine` with a feature estimate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.live.righealth.config import RigHealthConfig
from stereodist.live.righealth.model import (
    FAST_UNDISTORT,
    Estimate,
    combine,
    motion_jacobian,
    normalised,
    solve_rotation,
)
from stereodist.rig import StereoRig
from stereodist.state import State

if TYPE_CHECKING:
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sources.base import FramePair
    from stereodist.targets.base import Observation, Target

__all__ = ["CombineCache", "ReferenceSolver", "ReferenceWitness", "reference_rows"]

Taught = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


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
    n0 = normalised(cam, taught_right_px)[0]
    if applied is not None and np.any(applied):
        dR = cv2.Rodrigues(np.asarray(applied, np.float64).reshape(3, 1))[0]
        m = dR @ np.array([n0[0], n0[1], 1.0])
        n0 = m[:2] / m[2]
    n1 = normalised(cam, right_px)[0]
    f = 0.5 * (cam.fx + cam.fy)
    J = motion_jacobian(n0[None])[0]
    s = sigma_px / f  # normalised units
    return J / s, (n1 - n0) / s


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
        n_r0 = normalised(cam, r0)[0]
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


class CombineCache:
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


class ReferenceWitness:
    """The rig-fixed reference of a :class:`~stereodist.live.righealth.monitor.RigHealth`:
    where to find it, its taught position, and its per-pair check (module docstring).

    ARGUMENTS
        target: the reference's :class:`~stereodist.targets.base.Target` (anything with
            ``names`` and ``locate(left, right, stereo)``). name: which of its names.
        config: the bounds (``teach_pairs``, ``chi2``, ``min_sigma_px``, the priors).
    """

    def __init__(self, target: Target, name: str, config: RigHealthConfig) -> None:
        self.target = target
        self.name = name
        self.config = config
        self._teach_l: list[NDArray[np.float64]] = []  # sightings while teaching
        self._teach_r: list[NDArray[np.float64]] = []
        self.taught: Taught | None = None
        self.taught_pairs = 0  # the sightings averaged into ``taught``
        self._solver_cache: tuple[Any, Any] | None = None
        self._checked = 0  # pairs checked while teaching (its window, teach_window)

    # -- locating -----------------------------------------------------------------------
    def locate(
        self,
        left: NDArray[np.uint8],
        right: NDArray[np.uint8],
        stereo: SparseStereo,
        obs: Iterable[Observation] = (),
    ) -> Observation | None:
        """The reference's Observation in a pair (None: not found): the measured
        target of that name when it is among ``obs``, else located in the images."""
        same = [o for o in obs if o.name == self.name]
        if same:
            return same[0]
        found = self.target.locate(left, right, stereo)
        return next((o for o in found if o.name == self.name), None)

    def pixels(
        self, pairs: Iterable[FramePair], stereo: SparseStereo
    ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """``(left_px (2,), right_px (2,))`` raw pixels of the reference in each of
        ``pairs`` (FramePairs) where it is seen in both views."""
        out = []
        for p in pairs:
            o = self.locate(p.left, p.right, stereo)
            if o is not None and o.left_px is not None and o.right_px is not None:
                out.append((np.asarray(o.left_px, float), np.asarray(o.right_px, float)))
        return out

    # -- teaching -----------------------------------------------------------------------
    def teach(self, left_px: Sequence[ArrayLike], right_px: Sequence[ArrayLike]) -> None:
        """Set the taught reference from raw pixels of several pairs (each (2,)): the
        mean and the per-axis scatter (floor ``min_sigma_px``) in each view."""
        L = np.asarray(left_px, np.float64).reshape(-1, 2)
        R = np.asarray(right_px, np.float64).reshape(-1, 2)
        floor = self.config.min_sigma_px
        sl = np.maximum(L.std(axis=0, ddof=1) if len(L) > 2 else floor, floor)
        sr = np.maximum(R.std(axis=0, ddof=1) if len(R) > 2 else floor, floor)
        self.taught = (L.mean(axis=0), R.mean(axis=0), sl, sr)
        self.taught_pairs = len(L)

    def set_taught(self, taught: Taught, pairs: int) -> None:
        """Set the taught reference (left, right mean pixels and their scatter, each (2,))
        averaged from ``pairs`` sightings (a taught file)."""
        self.taught = taught
        self.taught_pairs = int(pairs)

    def teach_from(
        self, pairs: Sequence[FramePair], stereo: SparseStereo, *, min_pairs: int = 3
    ) -> int:
        """Teach the reference from the pairs where it is seen in both views; returns
        how many. Raises InputError when fewer than ``min_pairs``."""
        got = self.pixels(pairs, stereo)
        if len(got) < min_pairs:
            raise InputError(
                f"seen in both views in {len(got)} of {len(pairs)} pairs "
                f"(at least {min_pairs} needed)"
            )
        self.teach([a for a, _ in got], [b for _, b in got])
        return len(got)

    # -- the per-pair check ---------------------------------------------------------------
    def check(
        self, obs: Observation | None, rig0: StereoRig, applied: NDArray[np.float64]
    ) -> tuple[Estimate | None, list[tuple[State, str]], dict[str, Any]]:
        """One pair's evidence from the reference's Observation ``obs`` (None: not
        found) with the calibrated rig ``rig0`` corrected by ``applied`` (rad).

        RETURNED VALUE
            ``(estimate or None, flags [(state, reason)], the message's "reference")``.
        """
        cfg = self.config
        name = self.name
        # the reference's raw pixels (left, right) when seen in both views, unambiguous
        px = None
        if obs is not None and obs.left_px is not None and obs.right_px is not None:
            if not getattr(obs, "ambiguous", False):
                px = (obs.left_px, obs.right_px)
        if self.taught is None:
            self._checked += 1
            if px is not None:
                self._teach_l.append(np.asarray(px[0], float))
                self._teach_r.append(np.asarray(px[1], float))
            k = len(self._teach_l)
            if k >= cfg.teach_pairs:
                self.teach(self._teach_l, self._teach_r)
                return None, [], {"name": name, "phase": "taught", "seen_pairs": k}
            msg: dict[str, Any] = {"name": name, "phase": "teaching", "seen_pairs": k}
            if self._checked < cfg.teach_window_pairs:
                return None, [], msg
            # the teaching window is over: the witness the user named is missing, so
            # the yaw is unchecked (as with a taught reference not seen: DEGRADED);
            # it is still taught when it comes (the rig taken as healthy then)
            msg.update(phase="not taught", pairs=self._checked)
            flag = (
                State.DEGRADED,
                f"rig-ref:{name}: not taught: seen in both views on {k} of "
                f"{self._checked} pairs ({cfg.teach_pairs} needed); rig unchecked",
            )
            return None, [flag], msg
        if px is None:
            flag = (State.DEGRADED, f"rig-ref:{name}: not seen in both views; rig unchecked")
            return None, [flag], {"name": name, "phase": "not-seen"}
        solver, (l0x, l0y, ilx, ily), s = self.solver(rig0, applied)
        lx, ly = (float(v) for v in np.asarray(px[0], np.float64).reshape(2))
        dlx, dly = lx - l0x, ly - l0y
        chi_l = (dlx * ilx) ** 2 + (dly * ily) ** 2
        msg = {"name": name, "left_shift_px": [round(dlx, 3), round(dly, 3)]}
        if chi_l > cfg.chi2:
            flag = (
                State.DEGRADED,
                f"rig-ref:{name}: moved {math.hypot(dlx, dly):.2f} px in the left view "
                "(the reference moved, not the right camera); rig unchecked",
            )
            msg["phase"] = "moved"
            return None, [flag], msg
        est, (b0, b1) = solver.estimate(px[1])
        msg["phase"] = "checked"
        msg["right_shift_px"] = [round(b0 * s, 3), round(b1 * s, 3)]
        return est, [], msg

    def solver(
        self, rig0: StereoRig, applied: NDArray[np.float64]
    ) -> tuple[ReferenceSolver, tuple[float, float, float, float], float]:
        """The reference path's constants for the taught reference and the applied
        correction (rebuilt when either changes): the solver, the left view's taught
        pixel and inverse scatter (χ² of a move), and the right pixel σ (px)."""
        key = (self.taught, tuple(applied.tolist()), self.taught_pairs)
        c = self._solver_cache
        if c is not None and c[0][0] is key[0] and c[0][1:] == key[1:]:
            return c[1]
        cfg = self.config
        l0, r0, sl, sr = self.taught  # type: ignore[misc]
        n = self.taught_pairs or cfg.teach_pairs
        k = math.sqrt(1.0 + 1.0 / n)
        s = float(np.max(sr)) * k
        prior = np.radians([cfg.prior_deg, cfg.prior_deg, cfg.roll_prior_deg])
        solver = ReferenceSolver(rig0, r0, s, prior, applied=applied)
        inv = 1.0 / (k * np.broadcast_to(np.asarray(sl, np.float64), (2,)))
        left = (float(l0[0]), float(l0[1]), float(inv[0]), float(inv[1]))
        self._solver_cache = (key, (solver, left, s))
        return solver, left, s
