"""Exposure guard for the servers (dashboard, Foxglove, WebSocket): token, rate limit.

Policy (the same for every server ``stereodist live`` starts):

- Bound to a loopback address (the default, 127.0.0.1), no token is needed: only this
  machine can connect.
- Bound to any other address, a token is required: :func:`server_token` makes one
  (``secrets.token_urlsafe(24)``, 32 characters) when none is given, the CLI prints it
  once, as part of the URL (``http://HOST:PORT/?token=...``), and a client without it
  is refused (HTTP 401 before any WebSocket upgrade or file is served).
- Every server rate-limits each client address (:class:`RateLimiter`, a token bucket
  per remote IP: connection attempts and HTTP requests), so a misbehaving page or
  script cannot load the measurement machine. A refused request gets HTTP 429.
- Slow clients never slow the measurement loop: each server gives each client a
  bounded queue that drops (each server's docstring says what).

SYNOPSIS
    >>> server_token("127.0.0.1", None) is None
    True
    >>> len(server_token("0.0.0.0", None))
    32
    >>> token_matches("abc", "abc"), token_matches(None, "abc")
    (True, False)
    >>> rl = RateLimiter(rate_per_s=1.0, burst=2)
    >>> [rl.allow("10.0.0.2", now=0.0) for _ in range(3)]
    [True, True, False]
    >>> rl.allow("10.0.0.2", now=1.0)
    True
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import secrets
import threading
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from stereodist.errors import InputError
from stereodist.outputs.net import check_exposure, is_loopback

__all__ = [
    "Asset",
    "GuardedServer",
    "RateLimiter",
    "query_token",
    "server_token",
    "token_matches",
]


def server_token(host: str, token: str | None, *, what: str = "server") -> str | None:
    """The token a server bound to ``host`` requires: ``token`` if given (checked: at
    least 16 characters), a fresh ``secrets.token_urlsafe(24)`` for a non-loopback
    address without one, None on loopback without one.
    """
    if token is None and not is_loopback(host):
        return secrets.token_urlsafe(24)
    check_exposure(host, token, what=what)
    return token


def token_matches(presented: str | None, token: str) -> bool:
    """Constant-time comparison (False for a missing token)."""
    return isinstance(presented, str) and hmac.compare_digest(presented.encode(), token.encode())


def query_token(path: str) -> str | None:
    """The ``token`` query parameter of a request path, or None."""
    values = parse_qs(urlsplit(path).query).get("token")
    return values[0] if values else None


class RateLimiter:
    """A token bucket per key (a client's IP address): ``burst`` requests at once, then
    ``rate_per_s`` per second. Thread-safe. At most ``max_keys`` keys are kept (the
    least recently used are forgotten), so the table cannot grow without bound."""

    def __init__(self, *, rate_per_s: float = 20.0, burst: int = 40, max_keys: int = 1024) -> None:
        if rate_per_s <= 0 or burst < 1:
            raise ValueError("rate_per_s must be > 0 and burst >= 1")
        self.rate_per_s, self.burst, self.max_keys = rate_per_s, burst, max_keys
        self._buckets: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()
        self.refused = 0

    def allow(self, key: str, *, now: float | None = None) -> bool:
        import time

        t = time.monotonic() if now is None else now
        with self._lock:
            level, t0 = self._buckets.pop(key, (float(self.burst), t))
            level = min(float(self.burst), level + (t - t0) * self.rate_per_s)
            ok = level >= 1.0
            if ok:
                level -= 1.0
            else:
                self.refused += 1
            self._buckets[key] = (level, t)  # re-inserted: most recently used last
            while len(self._buckets) > self.max_keys:
                self._buckets.pop(next(iter(self._buckets)))
            return ok


# ---------------------------------------------------------------------------------------
# A guarded asyncio server in its own thread (HTTP assets + WebSocket paths)
COOKIE = "stereodist_token"


@dataclass(frozen=True)
class Asset:
    """One file a server may serve: its bytes and content type."""

    body: bytes
    content_type: str


def _cookie_token(request: Request) -> str | None:
    for part in request.headers.get("Cookie", "").split(";"):
        name, _, value = part.strip().partition("=")
        if name == COOKIE:
            return value
    return None


class ServerThread:
    """The event-loop thread of a server object, shared by :class:`GuardedServer` and
    the WebSocket publisher: ``_run`` (the thread's target) runs ``self._main()`` in a
    new event loop and keeps an exception raised there in ``_error`` for the
    constructor (``_ready`` set); ``close`` resolves the ``_stop`` future in that loop
    from any thread and joins. ``_main`` sets ``_loop`` and ``_stop``."""

    _loop: Any
    _stop: Any
    _thread: threading.Thread
    _ready: threading.Event
    _error: BaseException | None

    async def _main(self) -> None:  # pragma: no cover - every server defines it
        raise NotImplementedError

    def close(self) -> None:
        """Stop the server, close every connection, join the thread (idempotent)."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(lambda: stop.done() or stop.set_result(None))
        self._thread.join(5.0)

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except Exception as exc:  # reported by the constructor
            self._error = exc
            self._ready.set()


class GuardedServer(ServerThread):
    """A ``websockets`` server on ``host:port`` in a background thread, with the
    exposure policy of this module applied to every request before anything else:

    1. rate limit per client IP (HTTP 429);
    2. with a token: the ``token`` query parameter or the ``stereodist_token`` cookie
       must match (HTTP 401); the page's response sets the cookie (HttpOnly,
       SameSite=Strict) so its scripts and WebSocket carry it;
    3. a WebSocket upgrade only on ``ws_paths`` (else 404); a plain GET only for a path
       in ``assets`` (``/`` is ``/index.html``), looked up in a dict: no file system
       access, so no path outside the assets can be named (404).

    Subclasses implement :meth:`handle` (one accepted WebSocket connection). The
    server starts in the constructor; :attr:`port` is the bound port (``port=0``
    picks a free one).

    RAISES
        InputError
            The address cannot be bound, or the server did not start within 10 s.
    """

    what = "server"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        token: str | None,
        assets: dict[str, Asset] | None = None,
        ws_paths: tuple[str, ...] = ("/",),
        subprotocols: list[str] | None = None,
        limiter: RateLimiter | None = None,
        max_message_size: int = 65536,
    ) -> None:
        self.host, self.token = host, token
        self.assets = dict(assets or {})
        self.ws_paths = ws_paths
        self.subprotocols = subprotocols
        self.limiter = limiter or RateLimiter()
        self.max_message_size = max_message_size
        self.refused: dict[int, int] = {}
        self.port = port
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Future[None] | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, name=f"stereodist-{self.what}-{host}:{port}", daemon=True
        )
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            raise InputError(f"--{self.what} {host}:{port}: cannot serve ({self._error})") from (
                self._error
            )
        if not self._ready.is_set():
            raise InputError(f"--{self.what} {host}:{port}: server did not start within 10 s")

    # -- for subclasses ------------------------------------------------------------------
    async def handle(self, conn: ServerConnection) -> None:
        raise NotImplementedError

    async def on_start(self) -> None:
        """Called in the server's loop once it is listening."""

    async def on_stop(self) -> None:
        """Called in the server's loop before it closes."""

    # -- public ------------------------------------------------------------------------
    def url(self, scheme: str = "http", path: str = "/") -> str:
        """The URL to open (with the token when one is required)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        query = f"?token={self.token}" if self.token else ""
        return f"{scheme}://{host}:{self.port}{path}{query}"

    def call_soon(self, fn: Any, *args: Any) -> None:
        """Run ``fn(*args)`` in the server's loop (from any thread; never blocks)."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # closing: nothing to deliver to
                loop.call_soon_threadsafe(fn, *args)

    # -- loop side -----------------------------------------------------------------------

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = self._loop.create_future()
        async with serve(
            self.handle,
            self.host,
            self.port,
            process_request=self._process_request,
            subprotocols=self.subprotocols,  # type: ignore[arg-type]
            max_size=self.max_message_size,
            close_timeout=1.0,
            compression=None,  # JPEG frames do not compress; deflate costs CPU per client
            server_header=None,
        ) as server:
            self.port = int(next(iter(server.sockets)).getsockname()[1])
            await self.on_start()
            self._ready.set()
            await self._stop
            await self.on_stop()

    def _refuse(self, conn: ServerConnection, status: int, text: str) -> Response:
        self.refused[status] = self.refused.get(status, 0) + 1
        return conn.respond(status, text + "\n")

    def _process_request(self, conn: ServerConnection, request: Request) -> Response | None:
        peer = conn.remote_address[0] if conn.remote_address else "?"
        if not self.limiter.allow(str(peer)):
            return self._refuse(conn, 429, "too many requests")
        presented = query_token(request.path) or _cookie_token(request)
        if self.token is not None and not token_matches(presented, self.token):
            return self._refuse(conn, 401, "missing or wrong token")
        path = urlsplit(request.path).path
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None if path in self.ws_paths else self._refuse(conn, 404, "not found")
        asset = self.assets.get("/index.html" if path == "/" else path)
        if asset is None:
            return self._refuse(conn, 404, "not found")
        headers = Headers(
            [
                ("Content-Type", asset.content_type),
                ("Content-Length", str(len(asset.body))),
                ("Cache-Control", "no-store"),
                ("X-Content-Type-Options", "nosniff"),
                ("Referrer-Policy", "no-referrer"),
                (
                    "Content-Security-Policy",
                    "default-src 'self'; img-src 'self' blob: data:; "
                    "connect-src 'self' ws: wss:; frame-ancestors 'none'",
                ),
            ]
        )
        if self.token is not None:
            headers["Set-Cookie"] = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
        return Response(200, "OK", headers, asset.body)
