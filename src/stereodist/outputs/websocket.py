"""WebSocket stream: broadcast each measurement message to every connected client.

The server runs in a background thread with its own asyncio event loop (the
``websockets`` package). ``publish()`` never blocks the caller: it drops the message
into a small bounded buffer and wakes the loop. Each client has its own bounded queue
(default 8 messages) that drops the OLDEST message when full, and its own sender task,
so a slow or stalled client loses old messages (counted in ``dropped``) but never
delays the pipeline or the other clients.

Bound to 127.0.0.1 by default; another address (e.g. 0.0.0.0) only with a shared-secret
token, which every client must then present, either in the URL
(``ws://host:port/?token=SECRET``) or as its first message (the bare token, or
``{"token": "SECRET"}``) within ``auth_timeout_s``; otherwise the server closes the
connection with code 1008 (policy violation). A token can be required on loopback too.
Connection attempts are rate-limited per client address (20 at once, then 5 per
second; HTTP 429 beyond).

SYNOPSIS
    >>> from websockets.sync.client import connect
    >>> with WebSocketPublisher("127.0.0.1", 0) as pub:
    ...     with connect(f"ws://127.0.0.1:{pub.port}/") as ws:
    ...         _ = pub.wait_for_clients(1, timeout_s=5)
    ...         pub.publish({"frame": 0})
    ...         print(ws.recv(timeout=5))
    {"frame":0}
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Any
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode

from stereodist.errors import InputError, StreamLostError
from stereodist.outputs.base import PublisherBase
from stereodist.outputs.guard import RateLimiter, ServerThread
from stereodist.outputs.net import check_exposure
from stereodist.outputs.schema import to_json

if TYPE_CHECKING:
    from stereodist.sources.base import FramePair


class _Client:
    __slots__ = ("conn", "dropped", "queue", "sent", "wake")

    def __init__(self, conn: ServerConnection, size: int) -> None:
        self.conn = conn
        self.queue: deque[str] = deque(maxlen=size)
        self.wake = asyncio.Event()
        self.dropped = 0
        self.sent = 0

    def put(self, text: str) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1  # deque drops the oldest
        self.queue.append(text)
        self.wake.set()


class WebSocketPublisher(ServerThread, PublisherBase):
    """A WebSocket server that broadcasts every published message.

    ARGUMENTS
        host: (str)
            Address to bind (default loopback). A non-loopback address needs ``token``.
        port: (int)
            Port; 0 picks a free one (see :attr:`port`).
        token: (str, optional)
            Shared secret every client must present.
        queue_size: (int)
            Per-client queue length; older messages are dropped beyond it.
        auth_timeout_s: (float)
            How long a client has to send the token as its first message.

    RAISES
        InputError
            Non-loopback address without a token, or the address cannot be bound.
    """

    #: only the messages: the runner may decode grey images for grey-only targets
    uses_images = False

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 9871,
        *,
        token: str | None = None,
        queue_size: int = 8,
        auth_timeout_s: float = 2.0,
    ) -> None:
        check_exposure(host, token, what="--ws")
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        self.host = host
        self._token = token
        self._queue_size = queue_size
        self._auth_timeout_s = auth_timeout_s
        self._clients: set[_Client] = set()
        self._lock = threading.Lock()
        self._pending: deque[str] = deque(maxlen=queue_size)
        self._wake_scheduled = False
        self._dropped_closed = 0
        self._dropped_pending = 0
        self.rejected = 0
        self._limiter = RateLimiter(rate_per_s=5.0, burst=20)
        self.published = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Future[None] | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.port = port
        self._thread = threading.Thread(
            target=self._run, name=f"stereodist-ws-{host}:{port}", daemon=True
        )
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise InputError(f"--ws {host}:{port}: cannot serve ({self._error})") from self._error
        if not self._ready.is_set():
            raise InputError(f"--ws {host}:{port}: server did not start within 10 s")

    # -- public API (any thread) -----------------------------------------------------------
    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """Queue a message for every connected client; returns at once."""
        text = to_json(msg)
        loop = self._loop
        if self._error is not None:
            raise StreamLostError(f"--ws {self.host}:{self.port}: server failed ({self._error})")
        if loop is None or loop.is_closed():
            return
        with self._lock:
            if len(self._pending) == self._pending.maxlen:
                self._dropped_pending += 1  # the loop is behind: every client loses the oldest
            self._pending.append(text)
            self.published += 1
            schedule = not self._wake_scheduled
            self._wake_scheduled = True
        if schedule:
            with contextlib.suppress(RuntimeError):  # loop closing: nothing to deliver to
                loop.call_soon_threadsafe(self._fan_out)

    @property
    def clients(self) -> int:
        """Number of connected (and, with a token, authenticated) clients."""
        return len(self._clients)

    @property
    def dropped(self) -> int:
        """Messages dropped so far (oldest first): per slow client, summed over clients,
        plus those every client lost because the server loop itself fell behind."""
        return (
            self._dropped_pending
            + self._dropped_closed
            + sum(c.dropped for c in list(self._clients))
        )

    def client_stats(self) -> list[dict[str, int]]:
        """Per connected client: messages ``sent``, ``dropped`` and still ``queued``."""
        return [
            {"sent": c.sent, "dropped": c.dropped, "queued": len(c.queue)}
            for c in list(self._clients)
        ]

    def wait_for_clients(self, n: int, *, timeout_s: float = 5.0) -> bool:
        """Block until ``n`` clients are connected (for tests and tools); True if reached."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.clients >= n:
                return True
            time.sleep(0.005)
        return self.clients >= n

    # -- event loop side -------------------------------------------------------------------

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = self._loop.create_future()
        async with serve(
            self._handle,
            self.host,
            self.port,
            close_timeout=1.0,
            max_size=4096,  # clients only ever send a token
            process_request=self._rate_limit,
        ) as server:
            self.port = int(next(iter(server.sockets)).getsockname()[1])
            self._ready.set()
            await self._stop

    def _rate_limit(self, conn: ServerConnection, request: Any) -> Any:
        """Connection attempts per client address (HTTP 429 beyond the limiter's rate)."""
        peer = conn.remote_address[0] if conn.remote_address else "?"
        if not self._limiter.allow(str(peer)):
            self.rejected += 1
            return conn.respond(429, "too many connection attempts\n")
        return None

    def _fan_out(self) -> None:
        with self._lock:
            items = list(self._pending)
            self._pending.clear()
            self._wake_scheduled = False
        for client in list(self._clients):
            for text in items:
                client.put(text)

    async def _authenticate(self, conn: ServerConnection) -> bool:
        if self._token is None:
            return True
        query = parse_qs(urlsplit(conn.request.path).query) if conn.request else {}
        tokens = query.get("token")
        presented = tokens[0] if tokens else None
        if presented is None:
            try:
                first = await asyncio.wait_for(conn.recv(), self._auth_timeout_s)
            except (TimeoutError, ConnectionClosed):
                first = None
            if isinstance(first, bytes):
                first = first.decode(errors="replace")
            presented = first
            if isinstance(first, str) and first.lstrip().startswith("{"):
                try:
                    presented = str(json.loads(first).get("token"))
                except (ValueError, AttributeError):
                    presented = None
        return isinstance(presented, str) and hmac.compare_digest(
            presented.encode(), self._token.encode()
        )

    async def _handle(self, conn: ServerConnection) -> None:
        if not await self._authenticate(conn):
            self.rejected += 1
            await conn.close(CloseCode.POLICY_VIOLATION, "missing or wrong token")
            return
        client = _Client(conn, self._queue_size)
        self._clients.add(client)
        sender = asyncio.create_task(self._send_loop(client))
        closed = asyncio.create_task(conn.wait_closed())
        try:
            await asyncio.wait({sender, closed}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            sender.cancel()
            closed.cancel()
            self._clients.discard(client)
            self._dropped_closed += client.dropped

    @staticmethod
    async def _send_loop(client: _Client) -> None:
        try:
            while True:
                await client.wake.wait()
                client.wake.clear()
                while client.queue:
                    await client.conn.send(client.queue.popleft())
                    client.sent += 1
        except ConnectionClosed:
            pass
