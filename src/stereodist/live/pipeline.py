"""The per-pair measurement: latest frame in, one measurement out.

:class:`MeasurementPipeline` processes one :class:`~stereodist.sources.base.FramePair`
synchronously: frozen-frame check, target detection in the *raw* images (in a small
window around the last position when the target was seen on the previous pair),
sparse rectification of the detected points only, triangulation, distance and its
σ, the safety rules, and the temporal filter. No image is ever remapped.

The seams are typed: a :class:`~stereodist.sources.base.FramePair` in, each
:class:`~stereodist.targets.base.Target` given the pair's images and the pipeline's
:class:`~stereodist.geometry.sparse_stereo.SparseStereo`, finished
:class:`~stereodist.targets.base.Observation` values back (the pipeline never changes
them: where it rectifies a target's pixels it makes new ones), the optional steps
(:class:`~stereodist.live.righealth.RigHealth`,
:class:`~stereodist.live.clearance.ClearanceStep`) given the same, a message dict out.
The safety rules run once per pair (:func:`~stereodist.live.safety.check_frame` before
the filter, :func:`~stereodist.live.safety.check_reading` after it).

The real-time runner (capture thread, latest-frame slot, watchdog, publishers) is
:func:`stereodist.live.runner.run_live`, on top of this module (it imports this one,
never the reverse).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from stereodist.errors import InputError
from stereodist.geometry.primitives import (
    Circle3D,
    Point3D,
    Primitive,
    point_circle_distance,
    primitive_distance,
)
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.live.filter import DistanceFilter, FilterConfig, closing
from stereodist.live.measurement import measurement, target_entry
from stereodist.live.pairing import PairingConfig, PairingMonitor, check_pairing
from stereodist.live.safety import (
    PairFacts,
    SafetyConfig,
    SafetyMonitor,
    TargetFacts,
    check_frame,
    check_reading,
)
from stereodist.rig import StereoRig
from stereodist.sources.base import FramePair
from stereodist.state import State
from stereodist.targets.base import ImageNeeds, Observation, Target, build_targets

if TYPE_CHECKING:
    from stereodist.live.clearance import ClearanceStep
    from stereodist.live.righealth import RigHealth

# The calibration part of sigma is recomputed at most this often (s of source time).
CAL_SIGMA_PERIOD_S = 1.0


@dataclass
class StageTimer:
    """Accumulated wall time per pipeline stage (s) and pair count."""

    totals: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    pairs: int = 0

    def add(self, stage: str, seconds: float) -> None:
        self.totals[stage] += seconds

    def per_pair_ms(self) -> dict[str, float]:
        n = max(self.pairs, 1)
        return {k: 1000.0 * v / n for k, v in self.totals.items()}


class MeasurementPipeline:
    """Per-pair measurement (see the module docstring).

    ARGUMENTS
        rig: the calibrated rig (its attached rectification is used if present).
        targets: a ``--targets`` string (built with
            :func:`~stereodist.targets.base.build_targets`, options ``image_size`` =
            the rig's and ``target_options``) or target objects whose names give
            exactly two primitives.
        safety, filter: configurations (``filter=FilterConfig(enabled=False)``: every
            pair is measured on its own, as ``stereodist measure`` does).
        target_options: extra options for the kinds' ``from_spec`` (string targets).

    What the pipeline makes of each :class:`~stereodist.targets.base.Observation`
    (one primitive per name, :meth:`primitive_of`):

    - ``image_free``: ``Point3D(xyz_mm, cov_mm)`` (both required), no image rule;
    - ``circle`` set: that :class:`~stereodist.geometry.primitives.Circle3D`; its
      ``left_px``/``right_px`` (the projections of the circle's centre) go through
      the image rules like any point;
    - ``xyz_mm`` set: ``Point3D(xyz_mm, cov_mm)`` (``cov_mm`` None: propagated from
      ``sigma_px`` at the point's projections, as if the point itself were seen);
    - otherwise the rectified pixels are triangulated, the covariance propagated
      from ``sigma_px``.

    ``rig_health``: a :class:`~stereodist.live.righealth.RigHealth` (knock checks, step
    4b of :meth:`process`: :meth:`~stereodist.live.righealth.RigHealth.step`; its flags
    join the pair's, its ``rig_health`` and ``rig_correction`` go into the message, and
    a corrected rig it returns is measured with from then on, :meth:`use_rig`).
    ``clearance``: a :class:`~stereodist.live.clearance.ClearanceStep` (step 4c: its
    flags join the pair's, its ``clearance_*`` fields go into the message).

    The distance and its pixel-noise σ are
    :func:`~stereodist.geometry.primitives.primitive_distance`; the calibration part
    is :meth:`_calibration_rel_sigma`.
    """

    def __init__(
        self,
        rig: StereoRig,
        targets: str | Sequence[Target],
        *,
        safety: SafetyConfig | None = None,
        filter: FilterConfig | None = None,
        target_options: dict[str, Any] | None = None,
        rig_health: RigHealth | None = None,
        clearance: ClearanceStep | None = None,
    ) -> None:
        self.rig_health = rig_health
        self._last_sigma: float | None = None  # the last reported reading's σ (rig health)
        self.safety_config = safety or SafetyConfig()
        self.stereo = SparseStereo(rig, depth_range_mm=self.safety_config.depth_range_mm)
        if isinstance(targets, str):
            opts = {"image_size": rig.image_size, **(target_options or {})}
            targets = build_targets(targets, **opts)
        self.targets: list[Target] = list(targets)
        for t in self.targets:
            if not isinstance(t, Target):
                raise InputError(
                    f"target {t!r} is not a Target (it needs kind, names, image_needs, "
                    "locate and reset: stereodist.targets.base.Target)"
                )
        self.names = [n for t in self.targets for n in t.names]
        if len(self.names) != 2:
            raise InputError(f"the live pipeline needs exactly two target points, got {self.names}")
        self.kinds = {n: t.kind or None for t in self.targets for n in t.names}
        # "grey" when every target needs grey images only: the runner may then decode
        # luma only
        self.image_needs: ImageNeeds = (
            "grey" if all(t.image_needs == "grey" for t in self.targets) else "colour"
        )
        self.monitor = SafetyMonitor(
            self.safety_config, f_px=self.stereo.f_px, baseline_mm=self.stereo.baseline_mm
        )
        self.filter = DistanceFilter(filter or FilterConfig())
        cfg = PairingConfig(max_driver_skew_ms=self.safety_config.max_skew_ms)
        self.pairing = PairingMonitor(cfg)  # stale pairing (a camera dropped a frame)
        self.timer = StageTimer()
        self.clearance = clearance
        if clearance is not None:
            clearance.prepare(self.stereo)
        self._prev_hash: tuple[Any, Any] = (None, None)
        self._found_last = dict.fromkeys(self.names, True)  # no "recovered" on the first pair
        #: per target kind, the pairs on which it raised (see _target_failed)
        self.target_errors: dict[str, int] = {}
        self._stale = threading.Event()
        from stereodist.geometry.uncertainty import calibration_covariance

        self._has_cal_sigma = calibration_covariance(rig) is not None
        self._cal_rel = 0.0
        self._cal_t: float | None = None
        self.last_frame = -1

    def _calibration_rel_sigma(
        self,
        prims: dict[str, Primitive],
        image_free: dict[str, bool],
        distance_mm: float,
        t_s: float,
    ) -> float:
        """Relative 1-σ of the distance from the calibration's own uncertainty.

        Systematic (the same error on every pair), so it is added *after* filtering.
        It changes slowly with the targets' positions: recomputed at most once per
        ``CAL_SIGMA_PERIOD_S``.

        Each primitive is represented by one 3D point that the calibration moves like
        a triangulated point: a point itself, a circle its point nearest to the other
        primitive (where the distance is measured). Those points' projections are
        re-triangulated with the rig's parameters moved by their σ
        (:func:`~stereodist.geometry.uncertainty.calibration_sigma`). An image-free
        primitive (a taught point) is held fixed: it was measured once, its own
        ``cov_mm`` states its σ, and the rig's calibration error does not move it
        afterwards. A point taught with the same rig shares part of the error, which
        would partly cancel in the distance; holding it fixed ignores that, so the
        stated σ is the larger one.
        """
        if not self._has_cal_sigma:
            return 0.0
        if self._cal_t is not None and abs(t_s - self._cal_t) < CAL_SIGMA_PERIOD_S:
            return self._cal_rel
        from stereodist.geometry.uncertainty import calibration_sigma

        a, b = (prims[n] for n in self.names)
        reps = [_representative(a, b), _representative(b, a)]
        seen = [i for i, n in enumerate(self.names) if not image_free[n]]
        if not seen or distance_mm <= 0:
            return 0.0
        rig = self.stereo.rig
        X = np.array([reps[i] for i in seen])
        pl = rig.left.project(X)
        pr = rig.right.project(X @ rig.R.T + rig.T)
        fixed = [reps[i] for i in range(2) if i not in seen]

        def dist(Y: np.ndarray) -> float:
            q = list(Y) + fixed
            return float(np.linalg.norm(q[0] - q[1]))

        s = calibration_sigma(rig, pl, pr, dist) if np.all(np.isfinite([pl, pr])) else np.nan
        if np.isfinite(s):
            self._cal_rel = float(s) / distance_mm
            self._cal_t = t_s
        return self._cal_rel

    # -- state changes from outside ----------------------------------------------------
    def use_rig(self, rig: StereoRig) -> None:
        """Measure with ``rig`` from now on (a correction the rig-health step applied):
        a new :class:`SparseStereo` over the same working range. Targets that keep
        tables per stereo model (the cup rim's rectify tables) build them again for it:
        its rectification differs."""
        self.stereo = SparseStereo(rig, depth_range_mm=self.safety_config.depth_range_mm)
        self.pairing.new_coordinates()
        if self.clearance is not None:  # its ROI rectifier is the old rig's
            self.clearance.prepare(self.stereo, rebuild=True)

    def mark_stale(self) -> None:
        """The watchdog fired: the next pair restarts the filter and the hysteresis."""
        self._stale.set()

    def _invalid_reset(self, reason: str, *, targets: bool = True) -> None:
        self.filter.reset()
        self.monitor.invalidate(reason)
        if targets:
            for t in self.targets:
                t.reset()

    def _empty_entries(self) -> list[dict[str, Any]]:
        return [target_entry(n, kind=self.kinds.get(n)) for n in self.names]

    # -- messages without a pair ---------------------------------------------------------
    def stopped_message(
        self, index: int, side: str, detail: str, *, t_now: float, fps: float | None = None
    ) -> dict[str, Any]:
        """INVALID message for a pair that could not be read (one or both cameras stopped)."""
        reason = f"stopped:{side}: {detail}"
        self._invalid_reset(reason)
        self.pairing.reset()
        self._prev_hash = (None, None)
        self.last_frame = max(self.last_frame, index)
        return measurement(
            frame=index,
            t_capture_s=None,
            latency_ms=None,
            distance_mm=None,
            sigma_mm=None,
            state=State.INVALID,
            reasons=[reason],
            targets=self._empty_entries(),
            skew_ms=None,
            fps=fps,
            distance_raw_mm=None,
        )

    def stale_message(self, ms_since: float, *, fps: float | None = None) -> dict[str, Any]:
        """INVALID watchdog message ``stale: no new pair for X ms``; marks the pipeline."""
        self.mark_stale()
        return measurement(
            frame=self.last_frame,
            t_capture_s=None,
            latency_ms=None,
            distance_mm=None,
            sigma_mm=None,
            state=State.INVALID,
            reasons=[f"stale: no new pair for {ms_since:.0f} ms"],
            targets=self._empty_entries(),
            skew_ms=None,
            fps=fps,
            distance_raw_mm=None,
        )

    # -- steps of process() ---------------------------------------------------------------
    def _frozen(self, pair: FramePair) -> tuple[bool, bool]:
        """1. Is each view bit-identical (on the sampled rows) to its previous image?"""
        h = (_sample(pair.left), _sample(pair.right))
        p = self._prev_hash
        self._prev_hash = h
        # bytes of the same length compare with memcmp (the shape is part of the key)
        return (p[0] is not None and h[0] == p[0], p[1] is not None and h[1] == p[1])

    def _check_size(self, pair: FramePair) -> None:
        check_image_size(self.stereo.rig, pair.left, pair.right, grey_ok=self.image_needs == "grey")

    def _rectify(self, obs: list[Observation]) -> list[Observation]:
        """3. The observations with the rectified coordinates of the image targets found
        in both views: a new :class:`Observation` (:meth:`~Observation.rectified`) for
        each one whose target left them out; the targets' own are not changed."""
        need = [
            i
            for i, o in enumerate(obs)
            if o.in_both and not o.image_free and (o.rect_left is None or o.rect_right is None)
        ]
        if not need:
            return obs
        need_l = [i for i in need if obs[i].rect_left is None]
        need_r = [i for i in need if obs[i].rect_right is None]
        rect_l = {i: obs[i].rect_left for i in need}
        rect_r = {i: obs[i].rect_right for i in need}
        if need_l:
            rl = self.stereo.rectify_left(np.array([obs[i].left_px for i in need_l]))
            rect_l.update(zip(need_l, rl, strict=True))
        if need_r:
            rr = self.stereo.rectify_right(np.array([obs[i].right_px for i in need_r]))
            rect_r.update(zip(need_r, rr, strict=True))
        out = list(obs)
        for i in need:
            out[i] = obs[i].rectified(rect_l[i], rect_r[i])
        return out

    def _target_failed(self, t: Target, exc: Exception) -> list[Observation]:
        """A target that raised on this pair (a bug, not the scene): each of its names
        INVALID with the error as the reason, the target reset (it starts over from a
        whole-image search on the next pair), the traceback on stderr the first time
        (then one line per pair), counted in :attr:`target_errors`."""
        import sys
        import traceback

        kind = getattr(t, "kind", type(t).__name__)
        n = self.target_errors.get(kind, 0) + 1
        self.target_errors[kind] = n
        cls, text = type(exc), str(exc).strip()
        qual = (
            cls.__qualname__
            if cls.__module__ == "builtins"
            else f"{cls.__module__}.{cls.__qualname__}"
        )
        what = f"{qual}: {text.splitlines()[-1] if text else ''}"
        if n == 1:
            print(f"stereodist: target {kind} failed on pair {self.last_frame}:", file=sys.stderr)
            traceback.print_exception(exc, file=sys.stderr)
        else:
            print(
                f"stereodist: target {kind} failed again on pair {self.last_frame} ({n} times): {what}",
                file=sys.stderr,
            )
        reset = getattr(t, "reset", None)
        if reset is not None:
            # (a reset that fails too: the next pair's locate reports the target again)
            with contextlib.suppress(Exception):
                reset()
        reason = f"{kind}: internal error on this pair ({what[:160]}); the target restarts"
        return [
            Observation(name=name, kind=kind, note=reason, flags=[(State.INVALID, reason)])
            for name in t.names
        ]

    def primitive_of(self, obs: list[Observation]) -> tuple[dict[str, Primitive], list[str]]:
        """4. The 3D primitive (frame L, with covariance) of each observation found, by
        name (see the class docstring), and the ``primitive:`` reasons of those found
        but not measurable."""
        st = self.stereo
        out: dict[str, Primitive] = {}
        problems: list[str] = []
        tri = [
            o
            for o in obs
            if o.in_both and not o.image_free and o.circle is None and o.xyz_mm is None
        ]
        if tri:
            X, C = st.triangulate_with_covariance(
                np.array([o.left_px for o in tri]),
                np.array([o.right_px for o in tri]),
                np.array([o.rect_left for o in tri]),
                np.array([o.rect_right for o in tri]),
                np.array([o.sigma_px for o in tri]),
            )
            for o, x, c in zip(tri, X, C, strict=True):
                out[o.name] = Point3D(x, c)
        done = {id(o) for o in tri}
        for o in obs:
            if not o.in_both or id(o) in done:
                continue
            if o.circle is not None:
                out[o.name] = o.circle
            elif o.xyz_mm is not None and o.cov_mm is not None:
                out[o.name] = Point3D(np.asarray(o.xyz_mm, float), np.asarray(o.cov_mm, float))
            elif o.xyz_mm is not None and not o.image_free:
                # a point the target computed without a covariance: as if it were seen
                # at its own projections (left_px, right_px)
                pl = np.asarray(o.left_px, float)[None]
                pr = np.asarray(o.right_px, float)[None]
                c = st.covariance(pl, pr, st.rectify_left(pl), st.rectify_right(pr), o.sigma_px)
                out[o.name] = Point3D(np.asarray(o.xyz_mm, float), c[0])
            else:
                problems.append(f"primitive:{o.name}: no covariance for its point")
        for n in list(out):
            p = out[n]
            vals = p.xyz if isinstance(p, Point3D) else p.params()
            if not (_all_finite(vals) and _all_finite(p.cov)):
                del out[n]
                problems.append(f"primitive:{n}: not finite (degenerate geometry)")
        return out, problems

    def _target_facts(self, obs: list[Observation]) -> list[TargetFacts]:
        """5. What the safety rules need of each target (updates "found last pair")."""
        out = []
        for o in obs:
            found = o.in_both
            img = (
                found and not o.image_free and o.rect_left is not None and o.rect_right is not None
            )
            out.append(
                TargetFacts(
                    name=o.name,
                    in_left=found if o.image_free else o.left_px is not None,
                    in_right=found if o.image_free else o.right_px is not None,
                    ambiguous=o.ambiguous,
                    # (img: both rectified pixels are there)
                    disparity_px=(
                        float(o.rect_left[0] - o.rect_right[0])  # type: ignore[index]
                        if img
                        else None
                    ),
                    dy_px=(
                        float(o.rect_left[1] - o.rect_right[1])  # type: ignore[index]
                        if img
                        else None
                    ),
                    recovered=found and not self._found_last.get(o.name, True),
                    image_free=o.image_free,
                    flags=tuple(o.flags),
                )
            )
            self._found_last[o.name] = found
        return out

    def _pairing(
        self, pair: FramePair, obs: list[Observation], frozen: tuple[bool, bool]
    ) -> list[str]:
        """5b. ``pairing:`` reasons: has a camera dropped a frame (live/pairing.py)?"""
        points = [(o.name, o.left_px, o.right_px) for o in obs]
        rectified = [(o.name, o.rect_left, o.rect_right) for o in obs]
        skew_ms = 1000.0 * abs(float(pair.t_right_s - pair.t_left_s))
        facts = self.pairing.update(
            int(pair.index),
            points,
            meta=pair.meta,
            frozen=frozen,
            skewed=skew_ms > self.safety_config.max_skew_ms,
            rectified=rectified,
        )
        return check_pairing(facts, self.pairing.config)

    # -- the per-pair path ---------------------------------------------------------------
    def process(
        self,
        pair: FramePair,
        *,
        t_ref_s: float | None = None,
        drop_rate: float = 0.0,
        fps: float | None = None,
        extra: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Measure one pair and return its measurement dict.

        ARGUMENTS
            pair: a FramePair (``index``, ``left``, ``right``, ``t_left_s``, ``t_right_s``).
            t_ref_s: the ``time.monotonic()`` the latency is counted from (the capture
                time for live cameras, the arrival of the pair otherwise); default: now.
            drop_rate: recent fraction of dropped pairs (for the DEGRADED rule).
            fps: measured pair rate to report.

        Raises InputError when the images do not have the rig's size (or are not BGR).
        """
        clock = time.perf_counter
        if t_ref_s is None:
            t_ref_s = time.monotonic()
        if self._stale.is_set():
            self._stale.clear()
            # the filter and the hysteresis restart; the targets keep their last
            # positions (each falls back to its whole-image search by itself when its
            # window misses). Resetting them too made a slow first search (cup-rim's
            # tables, ~0.5 s) late, hence stale, hence another whole-image search, in a
            # loop on a loaded machine.
            self._invalid_reset("stale", targets=False)
        self._check_size(pair)
        self.last_frame = int(pair.index)
        frozen_l, frozen_r = self._frozen(pair)
        t0 = clock()
        obs: list[Observation] = []  # 2. detection in the raw images
        for t in self.targets:
            timed = getattr(t, "observe_time", None)  # a target that times itself
            if timed is not None:
                timed(float(pair.t_left_s))
            try:
                obs += t.locate(pair.left, pair.right, self.stereo)
            except Exception as exc:  # a target's bug must not end the safety channel
                obs += self._target_failed(t, exc)
        t1 = clock()
        obs = self._rectify(obs)  # 3. the detected points only
        t2 = clock()
        prims, problems = self.primitive_of(obs)  # 4. primitives, distance, σ
        pair_flags: list[tuple[State, str]] = [(State.INVALID, p) for p in problems]
        raw_d: float | None
        raw_sigma: float | None
        raw_d = raw_sigma = None
        a, b = self.names
        if a in prims and b in prims:
            try:
                raw_d, raw_sigma = primitive_distance(prims[a], prims[b])
            except ValueError as exc:
                pair_flags.append((State.INVALID, f"distance: {exc}"))
            if raw_d is not None and not (
                math.isfinite(raw_d) and math.isfinite(raw_sigma)  # type: ignore[arg-type]
            ):
                pair_flags.append((State.INVALID, "distance: not finite"))
                raw_d = raw_sigma = None
        if self.rig_health is not None:  # 4b. rig health (live/righealth/)
            rig_status = self.rig_health.step(
                pair, obs, self.stereo, measured=self.names, sigma_mm=self._last_sigma
            )
            if rig_status.new_rig is not None:
                self.use_rig(rig_status.new_rig)
            pair_flags += rig_status.flags
            extra = {**(extra or {}), "rig_health": rig_status.message}
            if rig_status.correction is not None:
                extra["rig_correction"] = rig_status.correction
        if self.clearance is not None:  # 4c. clearance, intrusion (live/clearance.py)
            pair_flags += self.clearance.process(pair, self.stereo, obs).flags
        t3 = clock()
        tfacts = self._target_facts(obs)  # 5. safety facts
        skew_ms = 1000.0 * float(pair.t_right_s - pair.t_left_s)
        facts = PairFacts(
            frame=int(pair.index),
            skew_ms=skew_ms,
            frozen_left=frozen_l,
            frozen_right=frozen_r,
            targets=tfacts,
            drop_rate=drop_rate,
            flags=tuple(pair_flags),
            pairing=self._pairing(pair, obs, (frozen_l, frozen_r)),
        )
        # the rules on what the pair shows: every INVALID rule, once
        cfg = self.safety_config
        bad, soft = check_frame(facts, cfg, disparity_px_range=self.monitor.disparity_px_range)
        # 6. temporal filter (reset on INVALID: nothing from before a fault survives it)
        dist = sigma = None
        close = None
        restart: str | None = None
        if bad or raw_d is None or raw_sigma is None:
            self.filter.reset()
        else:
            f = self.filter.update(raw_d, raw_sigma, t_s=float(pair.t_left_s))
            free = {o.name: o.image_free for o in obs}
            rel = self._calibration_rel_sigma(prims, free, raw_d, float(pair.t_left_s))
            dist = f.distance_mm
            sigma = math.hypot(f.sigma_mm, rel * f.distance_mm)
            close = closing(f, calibration_rel_sigma=rel)
            restart = f.reset
            self._last_sigma = sigma
        # the rules on the reading (its σ, the drops, a filter restart), then the hysteresis
        soft += check_reading(cfg, sigma_mm=sigma, drop_rate=drop_rate, filter_reset=restart)
        assessment = self.monitor.judge(bad, soft, filter_reset=restart, sigma_mm=sigma)
        if self.clearance is not None:
            extra = {**(extra or {}), **self.clearance.message(assessment.state)}
        if assessment.state == State.INVALID:
            for t in self.targets:  # a target not seen in both views: search everywhere
                if any(not o.in_both for o in obs if o.name in t.names):
                    t.reset()
        t4 = clock()
        entries = [
            target_entry(
                o.name,
                kind=self.kinds.get(o.name) or o.kind,
                xyz_mm=_xyz_of(prims.get(o.name)),
                left_px=o.left_px,
                right_px=o.right_px,
                disparity_px=tf.disparity_px,
                dy_px=tf.dy_px,
                primitive=prims.get(o.name),
                note=o.note,
                extra=o.extra,
            )
            for o, tf in zip(obs, tfacts, strict=True)
        ]
        for o in obs:  # top-level fields the targets contribute (face-mouth's mouth state)
            if o.message:
                extra = {**(extra or {}), **o.message}
        self.timer.add("detect", t1 - t0)
        self.timer.add("rectify", t2 - t1)
        self.timer.add("triangulate", t3 - t2)
        self.timer.add("filter", t4 - t3)
        self.timer.pairs += 1
        return measurement(
            frame=int(pair.index),
            t_capture_s=float(pair.t_left_s),
            latency_ms=1000.0 * (time.monotonic() - t_ref_s),
            distance_mm=dist,
            sigma_mm=sigma,
            state=assessment.state,
            reasons=assessment.reasons,
            targets=entries,
            skew_ms=skew_ms,
            fps=fps,
            closing=close,
            distance_raw_mm=raw_d,
            **(extra or {}),
        )


def check_image_size(
    rig: StereoRig, left: np.ndarray, right: np.ndarray, *, grey_ok: bool = False
) -> None:
    """Raise InputError unless both images are (H, W, 3) BGR (or (H, W) grey when
    ``grey_ok``: every target needs grey only) of the rig's size: images of another size
    would map every pixel to the wrong ray (a configuration error, not a safety state)."""
    w, h = rig.image_size
    for side, img in (("left", left), ("right", right)):
        if grey_ok and img.ndim == 2:
            pass
        elif img.ndim != 3 or img.shape[2] != 3:
            raise InputError(f"{side} image: expected (H, W, 3) BGR, got shape {img.shape}")
        if (img.shape[1], img.shape[0]) != (w, h):
            raise InputError(
                f"{side} image is {img.shape[1]}x{img.shape[0]} but the rig was calibrated "
                f"for {w}x{h}"
            )


def _all_finite(a: Any) -> bool:
    """Are all values of ``a`` (array-like) finite? (plain floats: ~5x cheaper than
    ``np.all(np.isfinite(a))`` on the dozen numbers of a primitive)"""
    vals = a.ravel().tolist() if isinstance(a, np.ndarray) else np.ravel(a).tolist()
    return all(map(math.isfinite, vals))


def _xyz_of(p: Primitive | None) -> np.ndarray | None:
    """The ``xyz_mm`` of a target entry: a point's position, a circle's centre."""
    if p is None:
        return None
    return p.centre if isinstance(p, Circle3D) else p.xyz


def _representative(p: Primitive, other: Primitive) -> np.ndarray:
    """(3,) the point of ``p`` where its distance to ``other`` is measured: a point
    itself; for a circle, its point nearest to ``other`` (to the other's centre when
    that is a circle too)."""
    if isinstance(p, Point3D):
        return np.asarray(p.xyz, float)
    q = other.xyz if isinstance(other, Point3D) else other.centre
    return point_circle_distance(q, p.centre, p.normal, p.radius)[1]


def _sample(img: np.ndarray) -> tuple[tuple[int, ...], bytes]:
    """The frozen-frame rule's view of an image: its shape and the bytes of every 16th
    row (30 rows of a 640x480 frame, ~10 µs to copy). A new frame of a real camera
    differs from the previous one in these rows by sensor noise alone; a repeated frame
    is bit-identical in all of them. A grey image seen as BGR (``stereodist.ycbcr``: the
    three channels are one plane, stride 0) is sampled in its one plane: the same
    verdicts, without numpy's slow strided copy of the repeated channel."""
    rows = img[::16]
    if rows.ndim == 3 and rows.strides[2] == 0:
        rows = rows[:, :, 0]
    return img.shape, rows.tobytes()
