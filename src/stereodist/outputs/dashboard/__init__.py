"""The bedside dashboard (``stereodist live ... --dashboard HOST:PORT``).

One page, served by the live process itself: plain HTML/JS/CSS shipped in this package
(``index.html``, ``app.js``, ``style.css``; no build step, no library), readable at arm's
length on a 390x844 phone screen:

- the state as a colour banner (VALID green, DEGRADED amber, INVALID red, grey when
  no data arrives) with the reasons in words;
- the distance in large digits with its ± (2σ, 95 %);
- closing speed and time to contact (``closing_speed_mm_s``, ``time_to_contact_s``;
  "—" when the message has none);
- a plot of the last 10 s with the ±2σ band (canvas);
- the left image with the targets drawn, a few frames per second;
- the rig's calibration verdict (``stereodist.calib.report.verdict``).

Protocol (``ws://HOST:PORT/ws``): a text frame ``{"type": "hello", ...}`` on connecting
(verdict, target names, image rate), then every measurement message as its JSON text
(the same text as JSON lines), and JPEG images as binary frames. The page itself also
treats "no message for 1 s" as a fault (grey banner "no data"), so a dead link never
looks VALID.

Slow clients: each client has a bounded queue of messages (``queue_size``, the oldest
dropped) and a one-image slot (a new image replaces one not yet sent); the measurement
thread only hands the message text to the server's loop (``publish`` never waits on a
client). Images are encoded by a worker thread from a one-place mailbox.

Security (``stereodist.outputs.guard``): 127.0.0.1 by default; bound elsewhere a token
is required (generated when not given, shown once in the URL the CLI prints; the page
response sets it as an HttpOnly cookie for the page's script and WebSocket), clients
without it get HTTP 401; only the three assets are served, from a dict (any other path,
``..`` included, is 404); requests and connection attempts are rate-limited per client
address (HTTP 429); at most ``max_clients`` pages at once; a client sending more than a
few messages per second is disconnected (the page sends none).

SYNOPSIS
    >>> with DashboardPublisher("127.0.0.1", 0, rig) as dash:   # doctest: +SKIP
    ...     print(dash.url)                                    # http://127.0.0.1:PORT/
    ...     dash.publish(message, pair=pair)
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from collections import deque
from importlib import resources
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from websockets.exceptions import ConnectionClosed

from stereodist.errors import InputError, StereodistError
from stereodist.outputs.base import Latest, PublisherBase, image_limits, rate_limited_loop
from stereodist.outputs.guard import Asset, GuardedServer, RateLimiter, server_token
from stereodist.outputs.schema import to_json
from stereodist.rig import StereoRig

if TYPE_CHECKING:
    from stereodist.sources.base import FramePair

ASSETS = {
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
#: BGR colours of the targets drawn on the image, by state (the banner's colours)
DRAW_BGR = {"VALID": (69, 166, 41), "DEGRADED": (11, 158, 245), "INVALID": (38, 38, 219)}


def load_assets() -> dict[str, Asset]:
    """The page's files from this package (read once at start)."""
    root = resources.files(__name__)
    return {
        url: Asset(root.joinpath(name).read_bytes(), ctype) for url, (name, ctype) in ASSETS.items()
    }


def calibration_verdict(rig: StereoRig) -> dict[str, Any]:
    """``{"level": "good" | "usable" | "redo" | "unknown", "reasons": [...]}`` of a rig,
    from ``stereodist.calib.report.verdict`` on what the rig file carries."""
    try:
        from stereodist.calib.report import collect, verdict

        level, rules = verdict(collect(rig))
    except (StereodistError, ValueError, KeyError, TypeError, np.linalg.LinAlgError) as exc:
        return {"level": "unknown", "reasons": [f"no verdict: {exc}"]}
    worst = [text for lv, text in rules if lv == level] or [text for _, text in rules]
    return {"level": level, "reasons": worst}


class _Client:
    __slots__ = ("conn", "dropped", "image", "images_dropped", "queue", "sent", "wake")

    def __init__(self, conn: Any, size: int) -> None:
        self.conn = conn
        self.queue: deque[str] = deque(maxlen=size)
        self.image: bytes | None = None
        self.wake = asyncio.Event()
        self.dropped = 0
        self.images_dropped = 0
        self.sent = 0

    def put_text(self, text: str) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1  # the deque drops the oldest
        self.queue.append(text)
        self.wake.set()

    def put_image(self, data: bytes) -> None:
        if self.image is not None:
            self.images_dropped += 1
        self.image = data
        self.wake.set()


class _DashboardServer(GuardedServer):
    what = "dashboard"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        token: str | None,
        hello: dict[str, Any],
        queue_size: int,
        max_clients: int,
    ) -> None:
        self.hello = hello
        self.queue_size = queue_size
        self.max_clients = max_clients
        self.clients: set[_Client] = set()
        self.rejected_full = 0
        self.kicked = 0
        super().__init__(
            host,
            port,
            token=token,
            assets=load_assets(),
            ws_paths=("/ws",),
            limiter=RateLimiter(rate_per_s=5.0, burst=20),
            max_message_size=4096,
        )

    async def handle(self, conn: Any) -> None:
        if len(self.clients) >= self.max_clients:
            self.rejected_full += 1
            await conn.close(1013, "too many dashboard clients")
            return
        client = _Client(conn, self.queue_size)
        client.put_text(json.dumps(self.hello))
        self.clients.add(client)
        tasks = [
            asyncio.create_task(self._send_loop(client)),
            asyncio.create_task(self._read_loop(client)),
        ]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            self.clients.discard(client)

    async def _read_loop(self, client: _Client) -> None:
        """The page sends nothing; a client sending more than 10 messages in a second is
        disconnected (rate limit on what a client may make the server do)."""
        times: deque[float] = deque(maxlen=10)
        with contextlib.suppress(ConnectionClosed):
            async for _ in client.conn:
                times.append(time.monotonic())
                if len(times) == times.maxlen and times[-1] - times[0] < 1.0:
                    self.kicked += 1
                    await client.conn.close(1008, "too many messages")
                    return

    @staticmethod
    async def _send_loop(client: _Client) -> None:
        with contextlib.suppress(ConnectionClosed):
            while True:
                await client.wake.wait()
                client.wake.clear()
                while client.queue or client.image is not None:
                    if client.queue:
                        await client.conn.send(client.queue.popleft())
                        client.sent += 1
                    else:
                        data, client.image = client.image, None
                        await client.conn.send(data)

    # -- called in the loop through call_soon ---------------------------------------------
    def fan_out(self, texts: list[str]) -> None:
        for c in list(self.clients):
            for t in texts:
                c.put_text(t)

    def fan_out_image(self, data: bytes) -> None:
        for c in list(self.clients):
            c.put_image(data)


class DashboardPublisher(PublisherBase):
    """Serve the dashboard page and stream to it (see the module docstring).

    Parameters
    ----------
    host, port : str, int
        Where to listen (``port=0``: a free port; see :attr:`port`).
    rig : StereoRig
        The rig measured with (its calibration verdict is shown).
    token : str, optional
        Required from clients when ``host`` is not loopback (generated when not given).
    image_fps, image_max_width, jpeg_quality
        The left image's rate and size.
    queue_size, max_clients
        Per-client message queue (oldest dropped) and the number of pages at once.

    Raises
    ------
    InputError
        Bad limits, a bad token, or the address cannot be bound.
    """

    def __init__(
        self,
        host: str,
        port: int,
        rig: StereoRig,
        *,
        token: str | None = None,
        image_fps: float = 4.0,
        image_max_width: int = 480,
        jpeg_quality: int = 70,
        queue_size: int = 16,
        max_clients: int = 8,
    ) -> None:
        limits = image_limits("--dashboard", image_fps, image_max_width, jpeg_quality)
        self.image_fps, self.image_max_width, self.jpeg_quality = limits
        if queue_size < 1 or max_clients < 1:
            raise InputError("--dashboard: queue_size and max_clients must be >= 1")
        self.token = server_token(host, token, what="--dashboard")
        self.verdict = calibration_verdict(rig)
        hello = {
            "type": "hello",
            "verdict": self.verdict,
            "image_fps": self.image_fps,
            "baseline_mm": float(rig.baseline_mm),
        }
        self._server = _DashboardServer(
            host,
            port,
            token=self.token,
            hello=hello,
            queue_size=queue_size,
            max_clients=max_clients,
        )
        self.host, self.port = host, self._server.port
        self._lock = threading.Lock()
        # shared hand-over to the loop: overflows only if the loop stalls for 256 messages
        self._pending: deque[str] = deque(maxlen=256)
        self._scheduled = False
        self.published = 0
        self.images_sent = 0
        self._box = Latest()
        self._worker = threading.Thread(
            target=self._image_loop, name="stereodist-dashboard-img", daemon=True
        )
        self._worker.start()

    @property
    def url(self) -> str:
        """The page's URL (with the token when one is required)."""
        return self._server.url("http", "/")

    @property
    def clients(self) -> int:
        return len(self._server.clients)

    def client_stats(self) -> list[dict[str, int]]:
        """Per connected page: messages ``sent``, ``dropped``, ``queued``, images dropped."""
        return [
            {
                "sent": c.sent,
                "dropped": c.dropped,
                "queued": len(c.queue),
                "images_dropped": c.images_dropped,
            }
            for c in list(self._server.clients)
        ]

    def wait_for_clients(self, n: int, *, timeout_s: float = 5.0) -> bool:
        """Block until ``n`` pages are connected (tests and tools); True if reached."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and self.clients < n:
            time.sleep(0.005)
        return self.clients >= n

    # -- measurement thread ---------------------------------------------------------------
    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """Queue the message for every page (returns at once); hand the pair to the
        image worker."""
        text = to_json(msg)
        with self._lock:
            self._pending.append(text)  # bounded: the loop is behind, the oldest goes
            schedule = not self._scheduled
            self._scheduled = True
        if schedule:
            self._server.call_soon(self._flush)
        if pair is not None:
            self._box.put((pair, msg))
        self.published += 1

    def _flush(self) -> None:  # in the server's loop
        with self._lock:
            texts = list(self._pending)
            self._pending.clear()
            self._scheduled = False
        self._server.fan_out(texts)

    # -- image worker ---------------------------------------------------------------------
    def _image_loop(self) -> None:
        rate_limited_loop(self._box, self.image_fps, self._send_image)

    def _send_image(self, item: tuple[FramePair, dict[str, Any]]) -> None:
        if not self._server.clients:
            return
        data = self.render_image(*item)
        if data is not None:
            self._server.call_soon(self._server.fan_out_image, data)
            self.images_sent += 1

    def render_image(self, pair: FramePair, msg: dict[str, Any]) -> bytes | None:
        """The left image, at most ``image_max_width`` wide, with each target drawn (a
        ring in the state's colour and its name), as JPEG bytes."""
        img = pair.left
        h, w = img.shape[:2]
        s = min(1.0, self.image_max_width / w)
        small = cv2.resize(img, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
        if small.ndim == 2:
            small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
        colour = DRAW_BGR.get(str(msg.get("state")), (200, 200, 200))
        for t in msg.get("targets", []):
            px = t.get("left_px")
            if px is None:
                continue
            c = (round((px[0] + 0.5) * s - 0.5), round((px[1] + 0.5) * s - 0.5))
            cv2.circle(small, c, 9, (0, 0, 0), 4, cv2.LINE_AA)
            cv2.circle(small, c, 9, colour, 2, cv2.LINE_AA)
            label = str(t.get("name", ""))
            org = (c[0] + 12, c[1] - 8)
            cv2.putText(
                small, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA
            )
            cv2.putText(small, label, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        return buf.tobytes() if ok else None

    def close(self) -> None:
        """Stop the worker and the server (idempotent)."""
        self._box.close()
        self._worker.join(2.0)
        self._server.close()
