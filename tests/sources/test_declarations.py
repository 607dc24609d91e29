"""Each backend declares its clock, whether it is live, and whether a watchdog deadline
applies (the live runner reads these instead of deciding by kind). Files and recordings
have no wall-clock deadline: they are read as fast as the machine goes, and a replay's
states must not depend on the machine's load."""

from __future__ import annotations

import pytest

from stereodist.sources import open_source


@pytest.mark.parametrize(
    ("spec", "clock", "live", "deadline"),
    [
        ("usb:0,1", "monotonic", True, True),  # devices: timestamps at grab, frames keep coming
        ("sbs:0", "monotonic", True, True),
        ("sbs:pair.avi", "stream", False, False),  # a side-by-side *file*: not live, no deadline
        ("video:l.avi,r.avi", "stream", False, False),
        ("images:'l/*.png','r/*.png'", "stream", False, False),
        ("images:l/%04d.png,r/%04d.png", "stream", False, False),
        ("mcap:run.mcap", "recorded", False, False),
        ("sim:n_frames=2", "sim", False, False),  # renders slower than real time
        ("sim:n_frames=2,realtime=true", "sim", True, True),
    ],
)
def test_declared_clock_liveness_and_deadline(spec, clock, live, deadline):
    src = open_source(spec)  # declarations need no open device or file
    assert (src.clock, src.is_live, src.has_deadline) == (clock, live, deadline)


def test_a_backend_that_does_not_declare_liveness_keeps_the_watchdog():
    """A new camera backend that forgets ``is_live`` must not silently lose the
    watchdog (a stalled camera would leave its last VALID reading standing): the
    deadline then applies. Declaring ``is_live`` (either way) decides it."""
    from stereodist.sources.base import Source

    class Undeclared(Source):
        kind = "undeclared"

        def _open(self) -> None:
            pass

        def _close(self) -> None:
            pass

        def _read(self, index):
            raise NotImplementedError

        def _properties(self):
            return {}

    class Replay(Undeclared):
        @property
        def is_live(self) -> bool:
            return False

    assert (Undeclared().is_live, Undeclared().has_deadline) == (False, True)
    assert (Replay().is_live, Replay().has_deadline) == (False, False)
