"""Benchmarks of the viewers' servers: a stalled client, and a soak with churning clients.

:func:`slow_client` measures what a client that stops reading costs the measurement
loop. The live runner measures pre-rendered marker pairs as fast as it can (a source
that never drops: every pair is measured, so the loop's rate is the figure), publishing
to the dashboard, the Foxglove server and the WebSocket stream, each with one client
that reads everything. Chunks of ``pairs`` pairs alternate between

- **A**: those readers only;
- **B**: the same, plus on each server a client that connected, subscribed (Foxglove:
  to every channel) and then stopped reading (a 4 KB receive buffer, so its TCP window
  closes at once; the servers' per-client queues then drop for it);

and the ratio of the loop's pairs/s B / A (median over rounds) is the result: 1.0 means
the stalled clients cost nothing; the target is >= 0.95.

:func:`soak` runs the runner in real time (``fps``, a paced live-like source) with the
dashboard, Foxglove and WebSocket servers, a page and a Foxglove client that stay open
and read everything, and two more clients that connect and disconnect every
``churn_s`` seconds (alternating dashboard and Foxglove), and samples memory (RSS,
tracemalloc) and latency like :func:`stereodist.bench.live.soak`.

The clients run in this process (threads): on a 2-core machine they compete with the
loop for CPU, so the figures are an upper bound of what remote clients would cost.
"""

from __future__ import annotations

import json
import socket
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from stereodist.bench.live import (
    TARGET_SPECS,
    SoakResult,
    SoakSampler,
    frames_cached,
)
from stereodist.sources.memory import PlayedPairs


# ------------------------------------------------------------------------------ clients
class _Reader(threading.Thread):
    """A client that reads everything (dashboard, WebSocket: plain; Foxglove: after
    subscribing to every advertised channel)."""

    def __init__(self, url: str, *, foxglove: bool = False) -> None:
        super().__init__(daemon=True, name="bench-reader")
        self.url, self.foxglove = url, foxglove
        self.stop = threading.Event()
        self.frames = 0
        self.ready = threading.Event()
        self.error = ""

    def run(self) -> None:
        from websockets.sync.client import connect

        try:
            protos = ["foxglove.sdk.v1"] if self.foxglove else None
            with connect(self.url, subprotocols=protos, max_size=None, open_timeout=10) as ws:  # type: ignore[arg-type]
                if self.foxglove:
                    _subscribe_all(ws)
                self.ready.set()
                while not self.stop.is_set():
                    try:
                        ws.recv(timeout=0.2)
                        self.frames += 1
                    except TimeoutError:
                        continue
        except Exception as exc:  # reported in the figures, never hidden
            self.error = repr(exc)
            self.ready.set()


def _subscribe_all(ws: Any, timeout_s: float = 5.0) -> None:
    channels: dict[int, str] = {}
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            frame = ws.recv(timeout=0.3)
        except TimeoutError:
            if channels:
                break
            continue
        if isinstance(frame, str):
            op = json.loads(frame)
            if op.get("op") == "advertise":
                channels.update({c["id"]: c["topic"] for c in op["channels"]})
    subs = [{"id": k, "channelId": cid} for k, cid in enumerate(sorted(channels))]
    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def stalled_client(host: str, port: int, path: str, *, foxglove: int = 0) -> socket.socket:
    """A raw TCP client: WebSocket handshake (``foxglove=N``: the Foxglove subprotocol,
    then a subscribe to channel ids 1..N), then it never reads again. 4 KB receive
    buffer."""
    import base64
    import os

    s = socket.create_connection((host, port))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    extra = "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n" if foxglove else ""
    s.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            f"Sec-WebSocket-Version: 13\r\n{extra}\r\n"
        ).encode()
    )
    s.settimeout(5.0)
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = s.recv(1)
        if not chunk:
            raise ConnectionError(f"{host}:{port}{path}: closed during the handshake")
        head += chunk
    if foxglove:
        body = json.dumps(
            {
                "op": "subscribe",
                "subscriptions": [{"id": k, "channelId": k} for k in range(1, foxglove + 1)],
            }
        ).encode()
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(body))
        n = len(body)
        header = (
            bytes([0x81, 0x80 | 126]) + n.to_bytes(2, "big")
            if n >= 126
            else bytes([0x81, 0x80 | n])
        )
        s.sendall(header + mask + masked)
    return s


# ------------------------------------------------------------------------- the servers
@dataclass
class _Servers:
    dashboard: Any
    foxglove: Any
    websocket: Any

    @property
    def publishers(self) -> list[Any]:
        return [self.dashboard, self.foxglove, self.websocket]

    def urls(self) -> dict[str, tuple[str, bool]]:
        return {
            "dashboard": (f"ws://127.0.0.1:{self.dashboard.port}/ws", False),
            "foxglove": (f"ws://127.0.0.1:{self.foxglove.port}/", True),
            "websocket": (f"ws://127.0.0.1:{self.websocket.port}/", False),
        }

    def close(self) -> None:
        for p in self.publishers:
            p.close()


def _start_servers(rig: Any) -> _Servers:
    from stereodist.outputs.dashboard import DashboardPublisher
    from stereodist.outputs.foxglove import FoxglovePublisher
    from stereodist.outputs.websocket import WebSocketPublisher

    return _Servers(
        DashboardPublisher("127.0.0.1", 0, rig),
        FoxglovePublisher("127.0.0.1", 0, rig),
        WebSocketPublisher("127.0.0.1", 0),
    )


def _fill(servers: _Servers, n: int = 300) -> None:
    """Publish ``n`` 30 KB messages at once (untimed): a client that does not read has
    its socket buffers full after this, as after minutes of a real stall."""
    msg = {
        "schema": "stereodist.measurement/1",
        "frame": -1,
        "state": "INVALID",
        "reasons": ["stale: benchmark fill"],
        "distance_mm": None,
        "sigma_mm": None,
        "targets": [],
        "pad": "x" * 30000,
    }
    for _ in range(n):
        for p in servers.publishers:
            p.publish(msg)
    time.sleep(0.5)


def _settle(readers: dict[str, _Reader], quiet_s: float = 0.5, timeout_s: float = 15.0) -> None:
    """Wait until the readers received nothing new for ``quiet_s`` (they are idle again:
    the next chunk does not pay for reading the fill)."""
    end = time.monotonic() + timeout_s
    last = -1
    while time.monotonic() < end:
        n = sum(r.frames for r in readers.values())
        if n == last:
            return
        last = n
        time.sleep(quiet_s)


def _drops(servers: _Servers) -> dict[str, int]:
    return {
        "dashboard": sum(c["dropped"] for c in servers.dashboard.client_stats()),
        "websocket": int(servers.websocket.dropped),
    }


# -------------------------------------------------------------------------- slow client
@dataclass
class SlowClientResult:
    """Pairs/s of the loop per chunk, A (readers only) and B (+ stalled clients)."""

    a_pairs_per_s: list[float] = field(default_factory=list)
    b_pairs_per_s: list[float] = field(default_factory=list)
    a_publish_ms: list[float] = field(default_factory=list)
    b_publish_ms: list[float] = field(default_factory=list)
    stalled_dropped: dict[str, int] = field(default_factory=dict)
    reader_frames: dict[str, int] = field(default_factory=dict)

    @property
    def ratio(self) -> float:
        """Median over rounds of B / A (each B chunk against the A chunk before it)."""
        r = [b / a for a, b in zip(self.a_pairs_per_s, self.b_pairs_per_s, strict=False)]
        return float(statistics.median(r)) if r else float("nan")

    def table(self) -> str:
        med = statistics.median
        lines = [
            f"{'':<28}{'pairs/s':>10}{'publish ms':>12}",
            f"{'A: readers only':<28}{med(self.a_pairs_per_s):>10.1f}{med(self.a_publish_ms):>12.3f}",
            f"{'B: + a stalled client each':<28}{med(self.b_pairs_per_s):>10.1f}"
            f"{med(self.b_publish_ms):>12.3f}",
            f"ratio B/A (median of {len(self.b_pairs_per_s)} rounds): {self.ratio:.3f} "
            f"(target >= 0.95)",
            "per round A: " + ", ".join(f"{v:.0f}" for v in self.a_pairs_per_s),
            "per round B: " + ", ".join(f"{v:.0f}" for v in self.b_pairs_per_s),
            f"messages dropped for the stalled clients: {self.stalled_dropped}",
            f"frames received by the readers: {self.reader_frames}",
        ]
        return "\n".join(lines)


def slow_client(
    *,
    pairs: int = 400,
    rounds: int = 4,
    n_frames: int = 16,
    progress: Callable[[str], None] | None = None,
) -> SlowClientResult:
    """A/B chunks of ``pairs`` pairs, ``rounds`` times (see the module docstring)."""
    from stereodist.live.runner import run_live

    rig, frames = frames_cached("markers", n_frames, 0)
    servers = _start_servers(rig)
    readers = {k: _Reader(u, foxglove=f) for k, (u, f) in servers.urls().items()}
    res = SlowClientResult()
    try:
        for r in readers.values():
            r.start()
            r.ready.wait(10)
        spec = TARGET_SPECS["markers"]
        # warm-up: ray tables, first full-image searches, the servers' first images
        run_live(
            PlayedPairs(frames, fps=1e6),
            rig,
            spec,
            publishers=servers.publishers,
            max_pairs=100,
            drop_stale=False,
        )
        for k in range(rounds):
            for cond in ("A", "B"):
                stalled: list[socket.socket] = []
                if cond == "B":
                    stalled = [
                        stalled_client("127.0.0.1", servers.dashboard.port, "/ws"),
                        stalled_client("127.0.0.1", servers.foxglove.port, "/", foxglove=11),
                        stalled_client("127.0.0.1", servers.websocket.port, "/"),
                    ]
                    time.sleep(0.3)  # subscribed; from here on they never read
                    _fill(servers)  # their TCP windows are full: the servers now drop
                    _settle(readers)  # the readers got the fill too: let them finish it
                    before = _drops(servers)
                s = run_live(
                    PlayedPairs(frames, fps=1e6),
                    rig,
                    spec,
                    publishers=servers.publishers,
                    max_pairs=pairs,
                    drop_stale=False,
                )
                rate = s.pairs / s.wall_s
                (res.a_pairs_per_s if cond == "A" else res.b_pairs_per_s).append(rate)
                pub = float(s.stage_ms.get("publish", float("nan")))
                (res.a_publish_ms if cond == "A" else res.b_publish_ms).append(pub)
                if cond == "B":
                    after = _drops(servers)
                    for key, v in after.items():
                        res.stalled_dropped[key] = res.stalled_dropped.get(key, 0) + v - before[key]
                for sock in stalled:
                    sock.close()
                if progress:
                    progress(f"round {k + 1}/{rounds} {cond}: {rate:.0f} pairs/s")
                time.sleep(0.2)
    finally:
        for r in readers.values():
            r.stop.set()
        for r in readers.values():
            r.join(2)
        res.reader_frames = {k: r.frames for k, r in readers.items()}
        servers.close()
    return res


# --------------------------------------------------------------------------------- soak
@dataclass
class ViewsSoakResult(SoakResult):
    """:class:`~stereodist.bench.live.SoakResult` plus the client churn's counts."""

    connects: int = 0
    connect_failures: int = 0
    reader_frames: dict[str, int] = field(default_factory=dict)


def soak(
    *,
    seconds: float,
    fps: float = 30.0,
    churn_s: float = 3.0,
    n_frames: int = 16,
    sample_s: float = 2.0,
    progress: Callable[[float], None] | None = None,
) -> ViewsSoakResult:
    """Real-time run with the viewers' servers and churning clients (module docstring)."""
    import tracemalloc

    from stereodist.live.runner import run_live

    rig, frames = frames_cached("markers", n_frames, 0)
    servers = _start_servers(rig)
    urls = servers.urls()
    res = ViewsSoakResult()
    on_message = SoakSampler(res, sample_s, progress)
    stop = threading.Event()

    def churn(which: int) -> None:
        from websockets.sync.client import connect

        k = 0
        while not stop.is_set():
            name = ("dashboard", "foxglove")[(k + which) % 2]
            url, fox = urls[name]
            try:
                with connect(
                    url,
                    subprotocols=["foxglove.sdk.v1"] if fox else None,  # type: ignore[list-item]
                    max_size=None,
                    open_timeout=5,
                ) as ws:
                    res.connects += 1
                    if fox:
                        _subscribe_all(ws, timeout_s=1.0)
                    end = time.monotonic() + churn_s * (0.5 + 0.5 * which)
                    while time.monotonic() < end and not stop.is_set():
                        try:
                            ws.recv(timeout=0.2)
                        except TimeoutError:
                            pass
            except Exception:  # counted: a refused connection is a finding
                res.connect_failures += 1
            k += 1
            stop.wait(0.5)

    readers = {
        "dashboard": _Reader(urls["dashboard"][0]),
        "foxglove": _Reader(urls["foxglove"][0], foxglove=True),
    }
    churners = [threading.Thread(target=churn, args=(i,), daemon=True) for i in (0, 1)]
    try:
        for r in readers.values():
            r.start()
            r.ready.wait(10)
        spec = TARGET_SPECS["markers"]
        run_live(
            PlayedPairs(frames, fps=max(fps, 60.0)),
            rig,
            spec,
            publishers=servers.publishers,
            max_pairs=30,
            drop_stale=True,
        )
        for c in churners:
            c.start()
        tracemalloc.start()
        try:
            on_message.start()
            summary = run_live(
                PlayedPairs(frames, fps=fps),
                rig,
                spec,
                publishers=servers.publishers,
                duration_s=seconds,
                drop_stale=True,
                on_message=on_message,
            )
        finally:
            tracemalloc.stop()
    finally:
        stop.set()
        for r in readers.values():
            r.stop.set()
        for t in [*churners, *readers.values()]:
            t.join(3)
        res.reader_frames = {k: r.frames for k, r in readers.items()}
        servers.close()
    res.pairs = summary.pairs
    res.dropped = summary.dropped
    res.states = dict(summary.states)
    return res
