"""The real-time pipeline: latest frame in, one measurement out, per pair.

Two layers:

- :class:`MeasurementPipeline` processes one :class:`~stereodist.sources.base.FramePair`
  synchronously: frozen-frame check, target detection in the *raw* images (in a small
  window around the last position when the target was seen on the previous pair),
  sparse rectification of the detected points only, triangulation, distance and its
  σ, the safety rules, and the temporal filter. No image is ever remapped.
- :func:`run_live` runs a source through it in real time: a capture thread reads
  pairs into a :class:`LatestSlot` (capacity one; a new pair replaces a pair not yet
  taken, and the drop is counted, so latency cannot grow), the caller's thread
  processes and publishes, and a :class:`~stereodist.live.watchdog.Watchdog` emits
  INVALID ``stale`` messages when nothing new is published in time.

Finite sources (video files, image sequences, recordings) and the simulator without
real-time pacing are by default read without dropping (every pair is measured, at the
speed of the pipeline); live cameras and the real-time simulator drop stale pairs.
``drop_stale=`` overrides either.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereodist.errors import EndOfStreamError, InputError, StreamLostError
from stereodist.live.filter import DistanceFilter, FilterConfig
from stereodist.live.measurement import measurement, target_entry
from stereodist.live.pairing import PairingConfig, PairingMonitor, check_pairing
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


# Sources whose timestamps are time.monotonic() of the capture (latency from capture).
MONOTONIC_KINDS = ("usb", "sbs")
# Sources that are live (drop stale pairs by default).
LIVE_KINDS = ("usb", "sbs", "sim")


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
        cfg = PairingConfig(max_driver_skew_ms=self.safety_config.max_skew_ms)
        self.pairing = PairingMonitor(cfg)  # stale pairing (a camera dropped a frame)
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
        self.pairing.reset()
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

    def _pairing(self, pair: Any, obs: list[Any], frozen: tuple[bool, bool]) -> list[str]:
        """5b. ``pairing:`` reasons: has a camera dropped a frame (live/pairing.py)?"""
        points = [(o.name, o.left_px, o.right_px) for o in obs]
        skew_ms = 1000.0 * abs(float(pair.t_right_s - pair.t_left_s))
        facts = self.pairing.update(
            int(pair.index),
            points,
            meta=getattr(pair, "meta", None),
            frozen=frozen,
            skewed=skew_ms > self.safety_config.max_skew_ms,
        )
        return check_pairing(facts, self.pairing.config)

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
            pairing=self._pairing(pair, obs, (frozen_l, frozen_r)),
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


# ---------------------------------------------------------------------------------------
# The real-time runner
# ---------------------------------------------------------------------------------------
class LatestSlot:
    """A one-place mailbox between the capture thread and the pipeline.

    ``put`` replaces an item not yet taken (counted in :attr:`dropped`) when
    ``drop_stale``; otherwise it waits until the slot is free (no pair is lost, the
    source is paced by the pipeline).
    """

    def __init__(self, *, drop_stale: bool) -> None:
        self.drop_stale = drop_stale
        self._item: Any = None
        self._full = False
        self._cv = threading.Condition()
        self.dropped = 0
        self.put_count = 0
        self._closed = False

    def put(self, item: Any, *, force: bool = False) -> bool:
        """Store ``item``; returns False if the slot was closed. ``force`` never drops
        ``item`` but may wait (end-of-stream markers)."""
        with self._cv:
            if not self.drop_stale or force:
                while self._full and not self._closed:
                    self._cv.wait(0.05)
            if self._closed:
                return False
            if self._full:
                self.dropped += 1
            self._item = item
            self._full = True
            self.put_count += 1
            self._cv.notify_all()
            return True

    def get(self, timeout: float) -> Any:
        """The latest item, or None after ``timeout`` seconds."""
        with self._cv:
            if not self._full:
                self._cv.wait(timeout)
            if not self._full:
                return None
            item = self._item
            self._item = None
            self._full = False
            self._cv.notify_all()
            return item

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()


@dataclass
class LiveSummary:
    """What a :func:`run_live` run did."""

    pairs: int = 0
    messages: int = 0
    dropped: int = 0
    stale_alarms: int = 0
    states: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    end_reason: str = ""
    wall_s: float = 0.0
    stage_ms: dict[str, float] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return self.pairs / self.wall_s if self.wall_s > 0 else 0.0


class _Rate:
    """Pairs per second over the last ``window_s`` seconds, or over the last
    ``min_ticks`` pairs when fewer came in that window (a slow source, e.g. the
    simulator rendering ~1 pair/s, still gets its true rate), at most ``max_span_s``
    back. None until ``min_ticks`` pairs: a rate from two back-to-back pairs is noise
    (e.g. 38 000 fps on a pre-rendered source)."""

    def __init__(self, window_s: float = 1.0, min_ticks: int = 5, max_span_s: float = 30.0) -> None:
        self.window_s = window_s
        self.min_ticks = min_ticks
        self.max_span_s = max_span_s
        self._t: deque[float] = deque()

    def tick(self, t: float) -> float | None:
        self._t.append(t)
        while self._t and (
            self._t[0] < t - self.max_span_s
            or (self._t[0] < t - self.window_s and len(self._t) > self.min_ticks)
        ):
            self._t.popleft()
        if len(self._t) < self.min_ticks:
            return None
        return (len(self._t) - 1) / max(self._t[-1] - self._t[0], 1e-9)


class _DropRate:
    """Fraction of the pairs read in the last ``window_s`` seconds that were dropped."""

    def __init__(self, window_s: float = 1.0) -> None:
        self.window_s = window_s
        self._hist: deque[tuple[float, int, int]] = deque()

    def rate(self, t: float, dropped: int, read: int) -> float:
        self._hist.append((t, dropped, read))
        while len(self._hist) > 1 and self._hist[0][0] < t - self.window_s:
            self._hist.popleft()
        _, d0, r0 = self._hist[0]
        return (dropped - d0) / (read - r0) if read > r0 else 0.0


def run_live(
    source: Any,
    rig: StereoRig | None,
    targets: str | Sequence[LiveTarget],
    *,
    publishers: Iterable[Any] = (),
    duration_s: float | None = None,
    max_pairs: int | None = None,
    safety: SafetyConfig | None = None,
    filter: FilterConfig | None = None,
    drop_stale: bool | None = None,
    on_message: Callable[[dict[str, Any]], None] | None = None,
) -> LiveSummary:
    """Run a source through the live pipeline until it ends, ``duration_s`` passes, or
    ``max_pairs`` pairs were measured.

    ARGUMENTS
        source: a :class:`~stereodist.sources.base.Source` (opened here if needed; the
            caller closes it) or a source spec string for
            ``stereodist.sources.open_source`` (opened and closed here).
        rig: the calibrated rig, or None for a source that carries its true rig (the
            simulator: ``source.rig``). targets: ``--targets`` string or live targets.
        publishers: objects with ``publish(msg)`` (closed by the caller). Those that
            also have ``record(pair)`` and ``record_lost(exc, t_s=)`` (the MCAP recorder;
            they must be thread-safe: the capture thread calls them) get every pair read
            from the source, including pairs the slot drops.
        safety, filter: configurations. drop_stale: latest-frame semantics (None:
            yes for live cameras and the real-time simulator, no for files and the
            simulator rendering as fast as it can).
        on_message: called with every message after publishing (status lines, tests).

    RETURNED VALUE
        A :class:`LiveSummary`. Exceptions from the source other than end of stream and
        stream loss propagate (after the threads are stopped).
    """
    from stereodist.live.watchdog import Watchdog

    owned = isinstance(source, str)
    if owned:
        from stereodist.sources import open_source

        source = open_source(source)
    if rig is None:
        rig = getattr(source, "rig", None)  # the simulator's true rig
        if rig is None:
            raise InputError(f"{source.describe()}: a calibrated rig is required")
    safety = safety or SafetyConfig()
    pipe = MeasurementPipeline(rig, targets, safety=safety, filter=filter)
    source.open()
    props = dict(source.properties)
    kind = str(props.get("kind", getattr(source, "kind", "")))
    if drop_stale is None:  # a simulator not paced to real time behaves like a file
        drop_stale = kind in LIVE_KINDS and (kind != "sim" or bool(props.get("realtime")))
    monotonic_clock = kind in MONOTONIC_KINDS or props.get("clock") == "monotonic"
    publishers = list(publishers)
    recorders = [p for p in publishers if hasattr(p, "record") and hasattr(p, "record_lost")]
    slot = LatestSlot(drop_stale=drop_stale)
    stop = threading.Event()
    summary = LiveSummary(source=props)
    emit_lock = threading.Lock()
    rate = _Rate()
    drop_window = _DropRate()
    fps_now: list[float | None] = [None]
    capture_error: list[BaseException] = []

    def emit(msg: dict[str, Any]) -> None:
        with emit_lock:
            t0 = time.perf_counter()
            for p in publishers:
                p.publish(msg)
            pipe.timer.add("publish", time.perf_counter() - t0)
            summary.messages += 1
            summary.states[msg["state"]] += 1
            if on_message is not None:
                on_message(msg)
            dog.kick()

    def on_stale(ms: float) -> None:
        summary.stale_alarms += 1
        emit(pipe.stale_message(ms, fps=fps_now[0]))

    def capture() -> None:
        from stereodist.sources.base import SideLostError

        while not stop.is_set():
            try:
                pair = source.read()
            except SideLostError as exc:
                for r in recorders:  # recorders are thread-safe
                    r.record_lost(exc, t_s=time.monotonic())
                if not slot.put(
                    ("lost", exc.index, exc.side, str(exc), time.monotonic()), force=True
                ):
                    return
                continue
            except EndOfStreamError as exc:
                slot.put(("end", str(exc)), force=True)
                return
            except StreamLostError as exc:
                slot.put(("lost-all", str(exc)), force=True)
                return
            except BaseException as exc:  # surfaced by the caller's thread below
                capture_error.append(exc)
                slot.put(("error", repr(exc)), force=True)
                return
            t_arrival = time.monotonic()
            for r in recorders:  # every pair is recorded, also those the slot drops
                r.record(pair)
            if not slot.put(("pair", pair, t_arrival)):
                return

    # The watchdog's deadline is wall-clock time. A simulated source that renders slower
    # than real time (sim without realtime pacing) has none: no watchdog for it.
    timeout_ms = safety.stale_after_ms
    fps = props.get("fps")
    if isinstance(fps, int | float) and fps > 0:
        timeout_ms = max(timeout_ms, 3000.0 / fps)  # never less than 3 frame periods
    watch = not (props.get("clock") == "sim" and not props.get("realtime", False))
    dog = Watchdog(timeout_ms=timeout_ms, on_stale=on_stale)
    reader = threading.Thread(target=capture, name="stereodist-capture", daemon=True)
    t_start = time.monotonic()
    if watch:
        dog.start()
    reader.start()
    try:
        while True:
            if duration_s is not None and time.monotonic() - t_start >= duration_s:
                summary.end_reason = "duration"
                break
            if max_pairs is not None and summary.pairs >= max_pairs:
                summary.end_reason = "max_pairs"
                break
            item = slot.get(0.05)
            if item is None:
                continue
            kind_ = item[0]
            if kind_ == "pair":
                _, pair, t_arr = item
                fps_now[0] = rate.tick(t_arr)
                drops = slot.dropped
                drop_rate = drop_window.rate(t_arr, drops, slot.put_count)
                t_ref = pair.t_s if monotonic_clock else t_arr
                msg = pipe.process(
                    pair, t_ref_s=t_ref, drop_rate=drop_rate, fps=fps_now[0], extra={"drops": drops}
                )
                summary.pairs += 1
                emit(msg)
            elif kind_ == "lost":
                _, index, side, text, _t = item
                emit(
                    pipe.stopped_message(index, side, text, t_now=time.monotonic(), fps=fps_now[0])
                )
            elif kind_ == "lost-all":
                emit(
                    pipe.stopped_message(
                        pipe.last_frame + 1, "stream", item[1], t_now=time.monotonic()
                    )
                )
                summary.end_reason = f"stream lost: {item[1]}"
                break
            elif kind_ == "end":
                summary.end_reason = "end of stream"
                break
            else:
                summary.end_reason = f"capture failed: {item[1]}"
                break
    finally:
        stop.set()
        slot.close()
        dog.stop()
        reader.join(timeout=2.0)
        summary.wall_s = time.monotonic() - t_start
        summary.dropped = slot.dropped
        summary.stage_ms = pipe.timer.per_pair_ms()
        if owned:
            source.close()
    if capture_error:
        raise capture_error[0]
    return summary
