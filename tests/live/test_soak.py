"""Short soak run (20 s at 30 fps): no growth of memory or latency.

The 10-minute version is ``stereodist bench --soak 600 --fps 30`` (docs/live.md).
"""

from __future__ import annotations

import pytest

from stereodist.bench.live import soak


@pytest.mark.slow
def test_no_growth_in_memory_or_latency_over_20_s():
    res = soak(seconds=20.0, fps=30.0, n_frames=8, sample_s=1.0)
    s = res.summary()
    # every frame the real-time source produced was measured or counted as dropped
    # (latest-frame semantics: nothing queues, nothing vanishes uncounted) ...
    assert res.pairs + res.dropped >= 0.9 * 20 * 30, (res.pairs, res.dropped)
    # ... and enough were measured for the statistics below (the share measured is a
    # speed figure, machine- and load-dependent: it is `stereodist bench --soak`'s to
    # report, not a unit test's to assert; seen: 100 % quiet, 82 % at load ~12)
    assert res.pairs >= 0.5 * 20 * 30, (res.pairs, res.dropped)
    assert s["states"].get("INVALID", 0) == 0
    # Tolerances: the Python heap (tracemalloc) may not grow by more than 0.2 MB over
    # the run (a leak of one 640x480 frame every few seconds would be ~6 MB); RSS by
    # not more than 8 MB from the first to the last third (allocator noise); the median
    # latency of the last third less than one frame period (33 ms) above the first's: a
    # growing queue adds a frame period per pair behind, so one pair of backlog fails
    # the test, while scheduler jitter on a shared 2-core machine (seen: +18 ms at load
    # ~17) does not. The 10-minute figures (flat to 0.5 ms) are in docs/live.md.
    traced = s["traced_mb"]
    assert traced["end"] - traced["start"] < 0.2, traced
    assert s["rss_mb"]["end"] - s["rss_mb"]["start"] < 8.0, s["rss_mb"]
    assert s["latency_ms"]["end"] - s["latency_ms"]["start"] < 1000.0 / 30.0, s["latency_ms"]
