"""Shared fixtures. Tests mirror the package tree (tests/<subpackage>/test_<module>.py).

Real external data lives in ``../shared/data`` next to the clone (CI has it, a user's
fresh clone does not). The ONLY way tests reach it is the ``shared_data`` fixture,
which skips with a clear reason when it is absent. Override the location with
``STEREODIST_SHARED_DATA``.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# A shell without job control starts a background job (`pytest ... &`) with Ctrl-C
# ignored, and every process it starts inherits that; ``stereodist live`` then rightly
# keeps it ignored (as under nohup), and the tests that stop it with SIGINT would wait for
# the end of its stream. Here the tests, and the commands they start, get a terminal's
# Ctrl-C (a Python handler is reset to the default in a started program).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _shared_data_dir() -> Path:
    env = os.environ.get("STEREODIST_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data`` (real, externally produced datasets), or skip."""
    d = _shared_data_dir()
    if not d.is_dir():
        pytest.skip(
            f"real datasets not found at {d} (a fresh clone has no ../shared/data; "
            "set STEREODIST_SHARED_DATA to its location)"
        )
    return d


@pytest.fixture(scope="session")
def calibrate_json_keys() -> tuple[str, ...]:
    """The keys of ``stereodist calibrate --json`` (issue 2's contract plus issue 4's
    additions), written here once, independently of the code that produces them."""
    return (
        "rms_px",
        "pairs_found",
        "pairs_used",
        "rejected",
        "image_size",
        "left",
        "right",
        "R",
        "T_mm",
        "baseline_mm",
        "sigma",
        "per_pair_rms",
        "coverage",
    )
