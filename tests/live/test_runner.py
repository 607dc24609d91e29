"""The runner reads what sources and publishers declare (no kind strings, no hasattr)."""

from __future__ import annotations

import threading
import time

from stereodist.live.runner import run_live
from stereodist.outputs.base import PublisherBase


class Collect(PublisherBase):
    """A publisher that keeps what it gets (and from which thread)."""

    def __init__(self) -> None:
        self.msgs: list[dict] = []
        self.pairs: list = []
        self.recorded: list[int] = []
        self.record_threads: set[str] = set()

    def publish(self, msg, *, pair=None):
        self.msgs.append(msg)
        self.pairs.append(pair)

    def record(self, pair):
        self.recorded.append(pair.index)
        self.record_threads.add(threading.current_thread().name)

    def close(self):
        pass


class Recorder(Collect):
    records_pairs = True


def _frames(clip, n):
    return list(zip(clip.left[:n], clip.right[:n], strict=True))


def test_publishers_get_the_measured_pair_and_only_recorders_get_every_pair(clip, list_source):
    class Fast(list_source):
        @property
        def is_live(self):  # a camera-like source 100x faster than the pipeline: drops
            return True

    src = Fast(_frames(clip, 6) * 10, fps=3000.0)
    plain, rec = Collect(), Recorder()
    summary = run_live(src, clip.rig, "red-circles", publishers=[plain, rec])
    assert summary.dropped > 0  # the declaration made the runner drop stale pairs
    # every pair read reached the recorder (dropped ones too), from the capture thread
    assert rec.recorded == list(range(60)) and rec.record_threads == {"stereodist-capture"}
    assert plain.recorded == []  # record() is only called for records_pairs publishers
    # publish() got each measured pair with its message
    for msg, pair in zip(plain.msgs, plain.pairs, strict=True):
        assert pair is not None and pair.index == msg["frame"]
    assert len(plain.msgs) == summary.pairs == 60 - summary.dropped


def test_a_source_that_is_not_live_has_every_pair_measured(clip, list_source):
    src = list_source(_frames(clip, 6) * 5, fps=3000.0)  # declared not live (a replay)
    out = Collect()
    summary = run_live(src, clip.rig, "red-circles", publishers=[out])
    assert summary.dropped == 0 and [m["frame"] for m in out.msgs] == list(range(30))


def test_latency_counts_from_capture_only_for_a_monotonic_clock(clip, list_source):
    """Timestamps 0.4 s in the past on the monotonic clock: latency >= 400 ms; the same
    timestamps declared as a stream clock: latency from arrival, far below 400 ms."""
    from stereodist.sources.base import FramePair

    def make(clock_kind):
        class Old(list_source):
            @property
            def clock(self):
                return clock_kind

            def _read(self, index):
                pair = super()._read(index)
                t = time.monotonic() - 0.4
                return FramePair(
                    index=index, left=pair.left, right=pair.right, t_left_s=t, t_right_s=t
                )

        return Old(_frames(clip, 4))

    lat = {}
    for clock_kind in ("monotonic", "stream"):
        out = Collect()
        run_live(make(clock_kind), clip.rig, "red-circles", publishers=[out])
        lat[clock_kind] = [m["latency_ms"] for m in out.msgs]
    assert min(lat["monotonic"]) >= 400.0
    # one pair of red circles takes ~10 ms; 400 ms would mean the clock was misread
    assert max(lat["stream"]) < 300.0


def test_no_deadline_no_watchdog(clip, list_source):
    """A 0.8 s stall with a 200 ms watchdog: stale alarms only when a deadline applies."""
    from stereodist.live.safety import SafetyConfig

    def run(deadline):
        class Src(list_source):
            @property
            def has_deadline(self):
                return deadline

        src = Src(_frames(clip, 4), stall_at=2, stall_s=0.8)
        return run_live(
            src, clip.rig, "red-circles", safety=SafetyConfig(stale_after_ms=200.0)
        ).stale_alarms

    assert run(True) >= 2 and run(False) == 0
