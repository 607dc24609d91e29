"""Fixtures for output tests: valid measurement messages."""

from __future__ import annotations

import copy

import pytest

from stereodist.outputs.schema import example_measurement


def make_message(frame: int, *, state: str = "VALID") -> dict:
    msg = copy.deepcopy(example_measurement())
    msg["frame"] = frame
    msg["t_capture_s"] = frame / 30.0
    msg["state"] = state
    if state != "VALID":
        msg["distance_mm"] = None
        msg["sigma_mm"] = None
        msg["reasons"] = ["right camera stopped delivering"]
    return msg


@pytest.fixture
def message_factory():
    return make_message


@pytest.fixture(scope="session")
def marker_clip(tmp_path_factory):
    """One period of two ArUco markers moving smoothly at 15-17 cm (the benchmark's
    scene, ``stereodist.bench.live.render_frames("markers", n=8)``), rendered once per
    session for the seed-like rig; written as lossless PNG sequences plus ``rig.yaml``.

    Returns a namespace: ``rig``, ``frames`` [(left, right)], ``dir``, ``rig_path``,
    ``source`` (an ``images:`` spec of the PNGs), ``targets`` (``marker:3,marker:7``).
    Cycling the frames is a seamless loop (one period of the motion).
    """
    from types import SimpleNamespace

    import cv2

    from stereodist.bench.live import TARGET_SPECS, render_frames

    d = tmp_path_factory.mktemp("marker_clip")
    rig, frames = render_frames("markers", n=8)
    for side in ("left", "right"):
        (d / side).mkdir()
    for k, (left, right) in enumerate(frames):
        cv2.imwrite(str(d / "left" / f"{k:04d}.png"), left)
        cv2.imwrite(str(d / "right" / f"{k:04d}.png"), right)
    rig.save(d / "rig.yaml")
    return SimpleNamespace(
        rig=rig,
        frames=frames,
        dir=d,
        rig_path=d / "rig.yaml",
        source=f"images:{d}/left/%04d.png,{d}/right/%04d.png",
        targets=TARGET_SPECS["markers"],
    )
