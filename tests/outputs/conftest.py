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
