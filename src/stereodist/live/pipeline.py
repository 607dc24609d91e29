"""The per-pair measurement: latest frame in, one measurement out.

:class:`MeasurementPipeline` processes one :class:`~stereodist.sources.base.FramePair`
synchronously: frozen-frame check, target detection in the *raw* images (in a small
window around the last position when the target was seen on the previous pair),
sparse rectification of the detected points only, triangulation, distance and its
σ, the safety rules, and the temporal filter. No image is ever remapped.

The real-time runner (capture thread, latest-frame slot, watchdog, publishers) is
:func:`stereodist.live.runner.run_live`; ``run_live``, ``LatestSlot`` and
``LiveSummary`` are still importable from this module.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereodist.errors import InputError
from stereodist.live.filter import DistanceFilter, FilterConfig
from stereodist.live.measurement import measurement, target_entry
from stereodist.live.safety import (
    INVALID,
    PairFacts,
    SafetyConfig,
    SafetyMonitor,
    TargetFacts,
    check_pair,
)
from stereodist.live.stereo import SparseStereo
from stereodist.rig import StereoRig
from stereodist.targets.registry import LiveTarget, PointObservation, build_targets, parse_targets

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
        targets: two target specs as for ``--targets`` (a string) or live target
            objects whose names give exactly two points.
        safety, filter: configurations.
    """

    def __init__(
        self,
        rig: StereoRig,
        targets: str | Sequence[LiveTarget],
        *,
        safety: SafetyConfig | None = None,
        filter: FilterConfig | None = None,
    ) -> None:
        self.safety_config = safety or SafetyConfig()
        self.stereo = SparseStereo(rig, depth_range_mm=self.safety_config.depth_range_mm)
        if isinstance(targets, str):
            targets = build_targets(parse_targets(targets))
        self.targets: list[LiveTarget] = list(targets)
        self.names = [n for t in self.targets for n in t.names]
        if len(self.names) != 2:
            raise InputError(f"the live pipeline needs exactly two target points, got {self.names}")
        self.monitor = SafetyMonitor(
            self.safety_config, f_px=self.stereo.f_px, baseline_mm=self.stereo.baseline_mm
        )
        self.filter = DistanceFilter(filter or FilterConfig())
        self.timer = StageTimer()
        self._prev_hash: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        self._found_last = dict.fromkeys(self.names, True)  # no "recovered" on the first pair
        self._stale = threading.Event()
        from stereodist.geometry.uncertainty import calibration_covariance

        self._has_cal_sigma = calibration_covariance(rig) is not None
        self._cal_rel = 0.0
        self._cal_t: float | None = None
        self.last_frame = -1

    def _calibration_rel_sigma(
        self, obs: list[PointObservation], distance_mm: float, t_s: float
    ) -> float:
        """Relative 1-σ of the distance from the calibration's own uncertainty.

        Systematic (the same error on every pair), so it is added *after* filtering.
        It changes slowly with the targets' positions: recomputed with
        ``geometry.uncertainty.distance_sigma`` at most once per ``CAL_SIGMA_PERIOD_S``.
        """
        if not self._has_cal_sigma:
            return 0.0
        if self._cal_t is not None and abs(t_s - self._cal_t) < CAL_SIGMA_PERIOD_S:
            return self._cal_rel
        from stereodist.geometry.uncertainty import distance_sigma

        pl = np.array([self.stereo.unrectify(o.rect_left, side="left") for o in obs])
        pr = np.array([self.stereo.unrectify(o.rect_right, side="right") for o in obs])
        s = distance_sigma(self.stereo.rig, pl, pr, 0.0, 0.0, include_calibration=True)
        if np.isfinite(s.calibration_mm) and distance_mm > 0:
            self._cal_rel = float(s.calibration_mm) / distance_mm
            self._cal_t = t_s
        return self._cal_rel

    # -- state changes from outside ----------------------------------------------------
    def mark_stale(self) -> None:
        """The watchdog fired: the next pair restarts the filter and the hysteresis."""
        self._stale.set()

    def _invalid_reset(self, reason: str) -> None:
        self.filter.reset()
        self.monitor.invalidate(reason)
        for t in self.targets:
            t.reset()

    # -- messages without a pair ---------------------------------------------------------
    def stopped_message(
        self, index: int, side: str, detail: str, *, t_now: float, fps: float | None = None
    ) -> dict[str, Any]:
        """INVALID message for a pair that could not be read (one or both cameras stopped)."""
        reason = f"stopped:{side}: {detail}"
        self._invalid_reset(reason)
        self._prev_hash = (None, None)
        self.last_frame = max(self.last_frame, index)
        return measurement(
            frame=index,
            t_capture_s=None,
            latency_ms=None,
            distance_mm=None,
            sigma_mm=None,
            state=INVALID,
            reasons=[reason],
            targets=[target_entry(n) for n in self.names],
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
            state=INVALID,
            reasons=[f"stale: no new pair for {ms_since:.0f} ms"],
            targets=[target_entry(n) for n in self.names],
            skew_ms=None,
            fps=fps,
            distance_raw_mm=None,
        )

    # -- steps of process() ---------------------------------------------------------------
    def _frozen(self, pair: Any) -> tuple[bool, bool]:
        """1. Is each view bit-identical (on the sampled rows) to its previous image?"""
        h = (_sample(pair.left), _sample(pair.right))
        p = self._prev_hash
        self._prev_hash = h
        return (
            p[0] is not None and np.array_equal(h[0], p[0]),
            p[1] is not None and np.array_equal(h[1], p[1]),
        )

    def _rectify(self, obs: list[PointObservation]) -> None:
        """3. Rectified coordinates of the points found in both views (in place)."""
        both = [o for o in obs if o.in_both]
        need_l = [o for o in both if o.rect_left is None]
        need_r = [o for o in both if o.rect_right is None]
        if need_l:
            rl = self.stereo.rectify_left(np.array([o.left_px for o in need_l]))
            for o, r in zip(need_l, rl, strict=True):
                o.rect_left = r
        if need_r:
            rr = self.stereo.rectify_right(np.array([o.right_px for o in need_r]))
            for o, r in zip(need_r, rr, strict=True):
                o.rect_right = r

    def _triangulate(
        self, obs: list[PointObservation]
    ) -> tuple[dict[str, np.ndarray], float | None, float | None]:
        """4. 3D points (frame L) by name, the raw distance and its pixel-noise σ."""
        both = [o for o in obs if o.in_both]
        if not both:
            return {}, None, None
        st = self.stereo
        RL = np.array([o.rect_left for o in both])
        RR = np.array([o.rect_right for o in both])
        X = st.triangulate(RL, RR)
        # raw pixels of the triangulated points (a marker offset point is not one)
        pl = [
            o.left_px if o.xyz_mm is None else st.unrectify(o.rect_left, side="left") for o in both
        ]
        pr = [
            o.right_px if o.xyz_mm is None else st.unrectify(o.rect_right, side="right")
            for o in both
        ]
        C = st.covariance(np.array(pl), np.array(pr), RL, RR, np.array([o.sigma_px for o in both]))
        xyz = {
            o.name: (o.xyz_mm if o.xyz_mm is not None else x) for o, x in zip(both, X, strict=True)
        }
        cov = {o.name: c for o, c in zip(both, C, strict=True)}
        a, b = self.names
        if a not in xyz or b not in xyz or not np.all(np.isfinite([*xyz[a], *xyz[b]])):
            return xyz, None, None
        diff = xyz[a] - xyz[b]
        d = float(np.linalg.norm(diff))
        g = diff / max(d, 1e-9)
        return xyz, d, float(np.sqrt(max(g @ (cov[a] + cov[b]) @ g, 0.0)))

    def _target_facts(self, obs: list[PointObservation]) -> list[TargetFacts]:
        """5. What the safety rules need of each target (updates "found last pair")."""
        out = []
        for o in obs:
            found = o.in_both
            out.append(
                TargetFacts(
                    name=o.name,
                    in_left=o.left_px is not None,
                    in_right=o.right_px is not None,
                    ambiguous=o.ambiguous,
                    disparity_px=float(o.rect_left[0] - o.rect_right[0]) if found else None,
                    dy_px=float(o.rect_left[1] - o.rect_right[1]) if found else None,
                    recovered=found and not self._found_last.get(o.name, True),
                )
            )
            self._found_last[o.name] = found
        return out

    # -- the per-pair path ---------------------------------------------------------------
    def process(
        self,
        pair: Any,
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
        """
        clock = time.perf_counter
        if t_ref_s is None:
            t_ref_s = time.monotonic()
        if self._stale.is_set():
            self._stale.clear()
            self._invalid_reset("stale")
        self.last_frame = int(pair.index)
        frozen_l, frozen_r = self._frozen(pair)
        t0 = clock()
        obs: list[PointObservation] = []  # 2. detection in the raw images
        for t in self.targets:
            obs += t.locate(pair.left, pair.right, self.stereo)
        t1 = clock()
        self._rectify(obs)  # 3. the detected points only
        t2 = clock()
        xyz, raw_d, raw_sigma = self._triangulate(obs)  # 4.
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
        )
        bad, _ = check_pair(
            facts, self.safety_config, disparity_px_range=self.monitor.disparity_px_range
        )
        # 6. temporal filter (reset on INVALID: nothing from before a fault survives it)
        dist = sigma = None
        if bad or raw_d is None or raw_sigma is None:
            self.filter.reset()
        else:
            f = self.filter.update(raw_d, raw_sigma, t_s=float(pair.t_left_s))
            rel = self._calibration_rel_sigma(obs, raw_d, float(pair.t_left_s))
            dist = f.distance_mm
            sigma = float(np.hypot(f.sigma_mm, rel * f.distance_mm))
            facts = dataclasses.replace(facts, sigma_mm=sigma, filter_reset=f.reset)
        assessment = self.monitor.assess(facts)
        if assessment.state == INVALID:
            for t in self.targets:  # a target not seen in both views: search everywhere
                if any(not o.in_both for o in obs if o.name in t.names):
                    t.reset()
        t4 = clock()
        entries = [
            target_entry(
                o.name,
                xyz_mm=xyz.get(o.name),
                left_px=o.left_px,
                right_px=o.right_px,
                disparity_px=tf.disparity_px,
                dy_px=tf.dy_px,
            )
            for o, tf in zip(obs, tfacts, strict=True)
        ]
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
            distance_raw_mm=raw_d,
            **(extra or {}),
        )


def _sample(img: np.ndarray) -> np.ndarray:
    """The frozen-frame rule's view of an image: every 16th row (30 rows of a 640x480
    frame, contiguous, ~10 µs to copy). A new frame of a real camera differs from the
    previous one in these rows by sensor noise alone; a repeated frame is
    bit-identical in all of them."""
    return img[::16].copy()


# The real-time runner lives in stereodist.live.runner; these names stay importable from
# here (``from stereodist.live.pipeline import run_live``), resolved lazily (PEP 562)
# because the runner imports this module.
_RUNNER_NAMES = ("LatestSlot", "LiveSummary", "run_live")


def __getattr__(name: str) -> Any:
    if name in _RUNNER_NAMES:
        from stereodist.live import runner

        return getattr(runner, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
