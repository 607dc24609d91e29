"""The watchdog: the stream says INVALID when nothing new arrives.

A thread that wakes up every few milliseconds; when no measurement has been emitted
for ``timeout_ms`` (the source stalled, or processing hangs), it calls ``on_stale``
with the time since the last emission, and again every ``timeout_ms`` while the
silence lasts. The live runner turns that into an INVALID ``stale: ...`` message with
a null distance, and marks the pipeline so the next real pair restarts the filter
and the recovery hysteresis: a stale value is never repeated as VALID.

SYNOPSIS
    >>> import time
    >>> calls = []
    >>> with Watchdog(timeout_ms=20, on_stale=calls.append):
    ...     time.sleep(0.1)
    >>> len(calls) >= 2 and calls[0] >= 20
    True
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from types import TracebackType


class Watchdog:
    """Calls ``on_stale(ms_since_last_kick)`` when :meth:`kick` was not called for
    ``timeout_ms`` (then every ``timeout_ms`` while the silence lasts).

    ARGUMENTS
        timeout_ms: the silence that counts as stale (ms).
        on_stale: callback, run on the watchdog's thread.
        clock: monotonic clock in seconds (``time.monotonic``).
    """

    def __init__(
        self,
        *,
        timeout_ms: float,
        on_stale: Callable[[float], None],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.timeout_s = float(timeout_ms) / 1000.0
        self.on_stale = on_stale
        self.clock = clock
        self._last = clock()
        self._last_alarm: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.alarms = 0

    def kick(self) -> None:
        """Something new was emitted: restart the timeout."""
        self._last = self.clock()
        self._last_alarm = None

    def check(self) -> float | None:
        """One check (the thread calls it): ms of silence if an alarm is due, else None."""
        now = self.clock()
        ref = self._last if self._last_alarm is None else self._last_alarm
        if now - ref >= self.timeout_s:
            self._last_alarm = now
            self.alarms += 1
            return 1000.0 * (now - self._last)
        return None

    def _run(self) -> None:
        period = min(self.timeout_s / 5.0, 0.02)
        while not self._stop.wait(period):
            ms = self.check()
            if ms is not None:
                self.on_stale(ms)

    def start(self) -> Watchdog:
        self.kick()
        self._thread = threading.Thread(target=self._run, name="stereodist-watchdog", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)

    def __enter__(self) -> Watchdog:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
