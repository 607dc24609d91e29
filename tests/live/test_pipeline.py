"""The pipeline: no image remap in the measurement path, latest-frame slot, watchdog."""

from __future__ import annotations

import threading
import time

import cv2
import pytest

from stereodist.live.pipeline import MeasurementPipeline
from stereodist.live.runner import LatestSlot, run_live
from stereodist.live.safety import SafetyConfig
from stereodist.outputs.schema import validate


class CallCounter:
    """Spy: records the output size of each call and forwards it to the real function."""

    def __init__(self, fn):
        self.fn, self.sizes = fn, []

    def __call__(self, *a, **k):
        out = self.fn(*a, **k)
        first = out[0] if isinstance(out, tuple) else out
        self.sizes.append(int(first.shape[0] * first.shape[1]) if first.ndim >= 2 else 0)
        return out


def test_measurement_path_never_remaps_whole_images(sim_source, monkeypatch):
    """No whole-image remap/undistort/warp: at most small local resamplings.

    The circle refinement samples radial intensity profiles with ``cv2.remap`` on maps
    of a few hundred points; anything above 1/16 of the 640x480 image would be an image
    remap and fails the test (so would any rectification map being built)."""
    spies = {
        name: CallCounter(getattr(cv2, name))
        for name in ("remap", "initUndistortRectifyMap", "undistort", "warpPerspective")
    }
    for name, spy in spies.items():
        monkeypatch.setattr(cv2, name, spy)
    src = sim_source()
    src.open()
    frames = src._frames
    x, y = frames[0][2]["targets"]["mouth"]["left_px"]
    from stereodist.sources.base import FramePair

    for spec in ("red-circles", f"marker:7@0,-10,0,point:{x},{y}"):
        pipe = MeasurementPipeline(src.rig, spec)
        for k in range(3):  # clean frames (no fault before pair 3)
            left, right, _ = frames[k]
            pair = FramePair(index=k, left=left, right=right, t_left_s=k / 30, t_right_s=k / 30)
            msg = pipe.process(pair)
            validate(msg)
            assert msg["state"] in ("VALID", "DEGRADED"), msg["reasons"]
    src.close()
    limit = 640 * 480 // 16
    assert {n: max(s.sizes, default=0) for n, s in spies.items() if n != "remap"} == {
        "initUndistortRectifyMap": 0,
        "undistort": 0,
        "warpPerspective": 0,
    }
    assert max(spies["remap"].sizes, default=0) < limit, spies["remap"].sizes


def test_latest_slot_drops_stale_items_and_counts_them():
    slot = LatestSlot(drop_stale=True)
    for i in range(5):
        slot.put(i)
    assert slot.get(0.01) == 4 and slot.dropped == 4
    assert slot.get(0.01) is None


def test_slot_without_dropping_waits_for_the_consumer():
    slot = LatestSlot(drop_stale=False)
    got: list[int] = []

    def consume():
        for _ in range(3):
            time.sleep(0.02)
            got.append(slot.get(1.0))

    th = threading.Thread(target=consume)
    th.start()
    for i in range(3):
        slot.put(i)
    th.join()
    assert got == [0, 1, 2] and slot.dropped == 0


def test_watchdog_reports_stale_and_the_stale_value_is_never_valid(clip, list_source):
    frames = list(zip(clip.left[:10], clip.right[:10], strict=True))

    class Src(list_source):  # a source with a deadline (as a camera has)
        @property
        def has_deadline(self):
            return True

    src = Src(frames, stall_at=6, stall_s=1.0)
    msgs: list[dict] = []
    run_live(
        src,
        clip.rig,
        "red-circles",
        safety=SafetyConfig(stale_after_ms=300.0),
        drop_stale=False,
        on_message=msgs.append,
    )
    stale = [i for i, m in enumerate(msgs) if m["reasons"] and m["reasons"][0].startswith("stale")]
    for i in stale:  # every stale message: INVALID, no distance
        validate(msgs[i])
        assert msgs[i]["state"] == "INVALID" and msgs[i]["distance_mm"] is None
    during = [i for i in stale if msgs[i]["frame"] == 5]
    assert len(during) >= 2  # 1 s stall after pair 5, 300 ms timeout: repeated alarms
    # the first real pair after the stall is never VALID (filter and hysteresis restart)
    after = next(m for m in msgs[during[-1] + 1 :] if m["t_capture_s"] is not None)
    assert after["frame"] == 6 and after["state"] == "DEGRADED"
    assert after["reasons"][0].startswith("recovering")
    assert [m["frame"] for m in msgs if m["t_capture_s"] is not None] == list(range(10))


def test_latest_frame_semantics_bound_latency(clip, list_source):
    # a source 10x faster than the pipeline: pairs are dropped, latency stays bounded
    frames = list(zip(clip.left[:8], clip.right[:8], strict=True)) * 40

    class Fast(list_source):
        kind = "usb-like"

    src = Fast(frames, fps=3000.0)
    msgs: list[dict] = []
    summary = run_live(src, clip.rig, "red-circles", drop_stale=True, on_message=msgs.append)
    assert summary.dropped > 0
    assert summary.pairs + summary.dropped >= len(frames) - 2
    lat = [m["latency_ms"] for m in msgs if m["latency_ms"] is not None]
    # latency counted from the pair's arrival: at most one pair's processing behind
    assert max(lat) < 1000.0 * summary.wall_s / max(summary.pairs, 1) * 5 + 50


def test_two_target_points_required(clip):
    from stereodist.errors import InputError
    from stereodist.targets.markers import MarkerTarget

    with pytest.raises(InputError, match="exactly two"):
        MeasurementPipeline(clip.rig, [MarkerTarget(3)])


def test_a_target_that_raises_makes_its_pair_invalid_and_the_next_pair_measures(sim_source, capsys):
    """A target's bug (here OpenCV's real error on an empty image, as a cup-rim ring
    outside the frame raised once) does not end the run: that pair is INVALID with the
    error as its reason (the message valid against the schema), the traceback goes to
    stderr once, the target is reset, and the next pair is measured again."""
    import numpy as np

    from stereodist.sources.base import FramePair

    src = sim_source()
    src.open()
    frames = src._frames
    pipe = MeasurementPipeline(src.rig, "red-circles")
    target = pipe.targets[0]
    real = target.locate

    def broken(left, right, stereo):
        cv2.remap(np.empty((0, 0), np.uint8), np.zeros((1, 1), np.float32), None, cv2.INTER_LINEAR)
        return real(left, right, stereo)

    msgs = []
    for k in range(3):
        target.locate = broken if k == 1 else real
        left, right, _ = frames[k]
        pair = FramePair(index=k, left=left, right=right, t_left_s=k / 30, t_right_s=k / 30)
        msgs.append(pipe.process(pair))
        validate(msgs[-1])
    src.close()
    assert msgs[0]["state"] in ("VALID", "DEGRADED"), msgs[0]["reasons"]
    assert msgs[1]["state"] == "INVALID" and msgs[1]["distance_mm"] is None
    assert any("internal error" in r and "error" in r for r in msgs[1]["reasons"]), msgs[1]
    assert msgs[2]["state"] in ("VALID", "DEGRADED") and msgs[2]["distance_mm"] is not None
    assert pipe.target_errors == {target.kind: 1}
    err = capsys.readouterr().err
    assert err.count("Traceback") == 1 and "cv2.error" in err
