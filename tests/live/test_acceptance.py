"""Issue 5 "Done when": ``stereodist live --json-lines`` on rendered videos with faults.

Tolerances: every VALID reading within 0.3 mm of the exact truth (the issue's bound;
the circle detector reaches ~0.05 mm on these sharp 8 mm discs at 14-18 cm), no VALID
reading beyond 1 mm in any run, and every fault INVALID within 3 pairs of its first
affected pair, with the matching reason, and VALID again after the cause goes (the
hysteresis is 2 clean DEGRADED pairs, so VALID on the 3rd clean pair).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.live.conftest import FROZEN, N_FRAMES, OCCLUDED, SHORT_END

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _check_valid_accuracy(msgs, truth, *, tol=0.3):
    errs = [
        abs(m["distance_mm"] - truth[m["frame"]])
        for m in msgs
        if m["state"] == "VALID" and m["frame"] < len(truth)
    ]
    assert errs, "no VALID reading at all"
    assert max(errs) < tol, f"VALID reading off by {max(errs):.3f} mm"
    return errs


def _by_frame(msgs):
    return {m["frame"]: m for m in msgs if m["t_capture_s"] is not None or m["reasons"]}


def test_clean_clip_every_frame_valid_and_accurate(clip, run_cli):
    msgs = run_cli("--source", clip.write("clean"), "--calib", str(clip.rig_path))
    assert [m["frame"] for m in msgs] == list(range(N_FRAMES))  # every pair measured
    for m in msgs:
        for key in ("t_capture_s", "latency_ms", "distance_mm", "sigma_mm", "state", "reasons"):
            assert key in m
        assert [t["name"] for t in m["targets"]] == ["red-circle-1", "red-circle-2"]
    assert all(m["state"] == "VALID" for m in msgs), [m["reasons"] for m in msgs if m["reasons"]]
    errs = _check_valid_accuracy(msgs, clip.truth_mm)
    # the distance really changes over the clip, so a frozen filter output would fail
    assert np.ptp(clip.truth_mm) > 10.0
    # sigma is honest to within a factor: the RMS error is not many times the stated sigma
    sig = np.array([m["sigma_mm"] for m in msgs])
    assert np.sqrt(np.mean(np.square(errs))) < 4 * np.mean(sig) + 0.02


def _fault_window(msgs, first_bad: int, prefix: str, cause_frames: range | None):
    by = {m["frame"]: m for m in msgs}
    # INVALID with the right reason within 3 pairs of the first affected pair
    hit = [
        k
        for k in range(first_bad, first_bad + 3)
        if by[k]["state"] == "INVALID" and any(r.startswith(prefix) for r in by[k]["reasons"])
    ]
    assert hit, f"no INVALID '{prefix}' within 3 pairs of frame {first_bad}: " + str(
        [(k, by[k]["state"], by[k]["reasons"]) for k in range(first_bad, first_bad + 3)]
    )
    if cause_frames is not None:
        for k in cause_frames:
            assert by[k]["state"] == "INVALID" and by[k]["distance_mm"] is None, by[k]
        after = cause_frames.stop
        # back to VALID when the cause goes (2 DEGRADED "recovering" pairs first)
        assert by[after]["state"] == "DEGRADED"
        assert by[after]["reasons"][0].startswith("recovering")
        assert by[after + 2]["state"] == "VALID", by[after + 2]


def test_frozen_left_video(clip, run_cli):
    msgs = run_cli("--source", clip.write("frozen", frozen=True), "--calib", str(clip.rig_path))
    _fault_window(msgs, FROZEN.start, "frozen:left", FROZEN)
    _check_valid_accuracy(msgs, clip.truth_mm)


def test_one_target_occluded_in_the_right_view(clip, run_cli):
    msgs = run_cli("--source", clip.write("occluded", occluded=True), "--calib", str(clip.rig_path))
    by = {m["frame"]: m for m in msgs}
    _fault_window(msgs, OCCLUDED.start, "one-view:", OCCLUDED)
    reasons = by[OCCLUDED.start]["reasons"]
    assert any("left only" in r for r in reasons), reasons
    _check_valid_accuracy(msgs, clip.truth_mm)


def test_right_video_ends_early(clip, run_cli):
    msgs = run_cli("--source", clip.write("short", short=True), "--calib", str(clip.rig_path))
    _fault_window(msgs, SHORT_END, "stopped:right", None)
    late = [m for m in msgs if m["frame"] >= SHORT_END]
    assert late and all(m["state"] == "INVALID" and m["distance_mm"] is None for m in late)
    _check_valid_accuracy(msgs, clip.truth_mm)


def test_sim_source_without_calib_uses_the_true_rig(sim_cache, tmp_path, capsys):
    from stereodist.cli.main import main

    out = tmp_path / "m.jsonl"
    spec = f"sim:n_frames=3,prerender=true,cache_dir={sim_cache}"  # frames 0-2 are cached
    rc = main(["live", "--source", spec, "--json-lines", str(out), "--quiet", "--every-pair"])
    assert rc == 0
    err = capsys.readouterr().err
    assert "using the simulator's true rig" in err and "3 pairs" in err
    msgs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [m["frame"] for m in msgs] == [0, 1, 2]
    assert all(m["state"] == "VALID" and m["distance_mm"] > 0 for m in msgs)


def test_lossless_recording_replays_to_the_same_measurements(clip, run_cli, tmp_path):
    rec = tmp_path / "run.mcap"
    src = clip.write("record", occluded=True)
    live = run_cli(
        "--source",
        src,
        "--calib",
        str(clip.rig_path),
        "--record",
        str(rec),
        "--record-format",
        "png",
    )
    replay = run_cli("--source", f"mcap:{rec}", "--calib", str(clip.rig_path))
    key = ("frame", "state", "reasons", "distance_mm", "sigma_mm", "skew_ms")
    assert [tuple(m[k] for k in key) for m in replay] == [tuple(m[k] for k in key) for m in live]


def test_udp_stream_of_a_live_run(clip, tmp_path):
    """``--udp`` to a real socket on 127.0.0.1: one schema-valid datagram per pair."""
    import socket

    from stereodist.cli.main import main
    from stereodist.outputs.schema import validate

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    port = rx.getsockname()[1]
    src = clip.write("udp")
    rc = main(
        [
            "live",
            "--source",
            src,
            "--calib",
            str(clip.rig_path),
            "--udp",
            f"127.0.0.1:{port}",
            "--quiet",
        ]
    )
    assert rc == 0
    rx.settimeout(1.0)
    got = []
    try:
        while True:
            got.append(json.loads(rx.recv(65536)))
    except TimeoutError:
        pass
    finally:
        rx.close()
    for m in got:
        validate(m)
    assert [m["frame"] for m in got] == list(range(N_FRAMES))
    assert all(m["state"] == "VALID" for m in got)
