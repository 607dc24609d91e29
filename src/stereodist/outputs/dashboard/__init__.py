"""The bedside dashboard (``stereodist live ... --dashboard HOST:PORT``).

One page, served by the live process itself: plain HTML/JS/CSS shipped in this package
(``index.html``, ``app.js``, ``style.css``; no build step, no library), readable at arm's
length on a 390x844 phone screen and laid out in two columns on a laptop:

- what is measured, in words (``"cup rim → mouth"``, :func:`~.draw.pair_label`);
- the state as a colour banner (VALID green, DEGRADED amber, INVALID red, grey when
  no data arrives) with one line in plain words and the technical reasons one tap away;
- the distance in large digits with its ± (2σ, 95 %);
- the motion in words ("approaching 25 mm/s", "moving away 113 mm/s", "still") and the
  time to contact, or why there is none (``motion``, ``time_to_contact_reason``);
- the mouth's state when the message carries it (``mouth_state``, ``mouth_open_mm``);
- a chart of the last 60 s (distance in mm, its ±2σ band, the state as a strip),
  history included: the server keeps the last ``history_s`` and sends it on connecting;
- the left image of a measured pair with the targets drawn where they are (the rim's
  fitted circle projected on the rim, the mouth point: :mod:`.draw`), in the colour of
  that pair's own state; the page marks it stale whenever it is not the picture of the
  state shown;
- the rig's calibration verdict (``stereodist.calib.report.verdict``).

Protocol (``ws://HOST:PORT/ws``): text frames ``{"type": "hello", ...}`` (verdict, image
rate, history span) and ``{"type": "history", "points": [[age_s, distance_mm, sigma_mm,
state], ...]}`` on connecting, ``{"type": "labels", "pair": "cup rim → mouth", "names":
{name: words}}`` whenever the targets change, then every measurement message as its
JSON text (the same text as JSON lines) as a text frame, and pictures as binary
frames: ``uint32`` (big-endian) length N, N bytes of a UTF-8 JSON header (the ``frame``,
``state`` and ``t_capture_s`` of the pair's message), then the JPEG
(:func:`picture_frame`). The picture of a pair follows its message by the time the
worker takes to draw and encode it; a pair gets one whenever the worker is idle (every
pair up to ``image_fps``) and the page has acknowledged its last picture (the page
sends ``"ack"`` as one arrives: pictures never queue up for a page that cannot take
them as fast). The page shows the state at once and marks the picture stale until the
picture of that pair is there (docs/views.md). The page also treats "no
message for 1 s" as a fault (grey banner "no data", no speed, no picture), so a dead
link never looks VALID.

Slow clients: each client has a bounded queue of messages (``queue_size``, the oldest
dropped) and a one-image slot (a new picture replaces one not yet sent); the measurement
thread only hands the message text to the server's loop (``publish`` never waits on a
client). Pictures are drawn and encoded by a worker thread.

Security (``stereodist.outputs.guard``): 127.0.0.1 by default; bound elsewhere a token
is required (generated when not given, shown once in the URLs the CLI prints; the page
response sets it as an HttpOnly cookie for the page's script and WebSocket), clients
without it get HTTP 401; only the three assets are served, from a dict (any other path,
``..`` included, is 404); requests and connection attempts are rate-limited per client
address (HTTP 429); at most ``max_clients`` pages at once; a client sending more than a
few messages per second is disconnected (the page sends only its picture acks).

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
from collections.abc import Callable
from importlib import resources
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from websockets.exceptions import ConnectionClosed

from stereodist.errors import InputError, StereodistError
from stereodist.outputs.base import PublisherBase, image_limits
from stereodist.outputs.dashboard.draw import DRAW_BGR, draw_targets, pair_label, target_label
from stereodist.outputs.guard import Asset, GuardedServer, RateLimiter, server_token
from stereodist.outputs.schema import to_json
from stereodist.rig import StereoRig
from stereodist.state import STATES

if TYPE_CHECKING:
    from stereodist.sources.base import FramePair

ASSETS = {
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
__all__ = ["DRAW_BGR", "DashboardPublisher", "calibration_verdict", "load_assets", "picture_frame"]
#: the states in the history points (index)
#: a page that has not acknowledged a picture for this long gets the next one anyway
ACK_TIMEOUT_S = 2.0


def picture_frame(msg: dict[str, Any], jpeg: bytes) -> bytes:
    """The binary WebSocket frame of a picture: ``uint32`` big-endian length N of a UTF-8
    JSON header ``{"frame", "state", "t_capture_s"}`` (those of the pair's message), the
    header, the JPEG bytes."""
    head = {k: msg.get(k) for k in ("frame", "state", "t_capture_s")}
    b = json.dumps(head).encode("utf-8")
    return len(b).to_bytes(4, "big") + b + jpeg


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
    __slots__ = (
        "awaiting",
        "conn",
        "dropped",
        "image",
        "images_dropped",
        "queue",
        "sent",
        "sent_at",
        "wake",
    )

    def __init__(self, conn: Any, size: int) -> None:
        self.conn = conn
        self.queue: deque[str] = deque(maxlen=size)
        self.image: bytes | None = None
        self.wake = asyncio.Event()
        self.dropped = 0
        self.images_dropped = 0
        self.sent = 0
        self.awaiting = False  # a picture is on its way and not acknowledged yet
        self.sent_at = 0.0

    def put_text(self, text: str) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1  # the deque drops the oldest
        self.queue.append(text)
        self.wake.set()

    def put_picture(self, data: bytes) -> None:
        """A picture, unless the page has not acknowledged the last one yet
        (``ACK_TIMEOUT_S`` at most): a page gets pictures as fast as it takes them,
        never a backlog of them."""
        if self.awaiting and time.monotonic() - self.sent_at < ACK_TIMEOUT_S:
            self.images_dropped += 1
            return
        if self.image is not None:  # not sent yet: replaced by the newer one
            self.images_dropped += 1
        self.image = data
        self.awaiting, self.sent_at = True, time.monotonic()
        self.wake.set()


class _DashboardServer(GuardedServer):
    what = "dashboard"

    def __init__(
        self,
        host: str,
        port: int,
        *,
        token: str | None,
        greeting: Callable[[], list[str]],
        queue_size: int,
        max_clients: int,
    ) -> None:
        self.greeting = greeting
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
        client = _Client(conn, max(self.queue_size, 4))
        for text in self.greeting():  # hello, history, labels: before any message
            client.put_text(text)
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
        """The page sends only ``"ack"`` once it shows a picture; anything else, or an
        ack for no picture, counts, and a client sending more than 10 such messages in
        a second is disconnected (rate limit on what a client may make the server do)."""
        times: deque[float] = deque(maxlen=10)
        with contextlib.suppress(ConnectionClosed):
            async for data in client.conn:
                if data == "ack" and client.awaiting:
                    client.awaiting = False
                    continue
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

    def fan_out_picture(self, data: bytes) -> None:
        for c in list(self.clients):
            c.put_picture(data)


class DashboardPublisher(PublisherBase):
    """Serve the dashboard page and stream to it (see the module docstring).

    ARGUMENTS
        host, port: (str, int)
            Where to listen (``port=0``: a free port; see :attr:`port`).
        rig: (StereoRig)
            The rig measured with (its calibration verdict is shown; its left camera
            projects the targets into the picture).
        token: (str, optional)
            Required from clients when ``host`` is not loopback (generated when not given).
        image_fps, image_max_width, jpeg_quality
            The pictures' rate (at most; a picture goes with every message while the
            worker keeps up), size and quality.
        queue_size, max_clients
            Per-client message queue (oldest dropped) and the number of pages at once.
        history_s
            How much of the past a page gets when it connects (s; the chart's span).

    RAISES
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
        image_fps: float = 30.0,
        image_max_width: int = 480,
        jpeg_quality: int = 70,
        queue_size: int = 16,
        max_clients: int = 8,
        history_s: float = 60.0,
    ) -> None:
        limits = image_limits("--dashboard", image_fps, image_max_width, jpeg_quality)
        self.image_fps, self.image_max_width, self.jpeg_quality = limits
        if queue_size < 1 or max_clients < 1:
            raise InputError("--dashboard: queue_size and max_clients must be >= 1")
        if not history_s > 0:
            raise InputError(f"--dashboard: history_s must be > 0, got {history_s}")
        self.token = server_token(host, token, what="--dashboard")
        self.rig = rig
        self.verdict = calibration_verdict(rig)
        self.history_s = float(history_s)
        self.hello = {
            "type": "hello",
            "verdict": self.verdict,
            "image_fps": self.image_fps,
            "history_s": self.history_s,
            "baseline_mm": float(rig.baseline_mm),
        }
        self._lock = threading.Lock()
        # (monotonic s, distance, sigma, state index) of every message of the last history_s
        self._history: deque[tuple[float, float | None, float | None, int]] = deque()
        self._labels_text: str | None = None
        self._names: tuple[str, ...] = ()
        self._server = _DashboardServer(
            host,
            port,
            token=self.token,
            greeting=self._greeting,
            queue_size=queue_size,
            max_clients=max_clients,
        )
        self.host, self.port = host, self._server.port
        # shared hand-over to the loop: overflows only if the loop stalls for 256 messages
        self._pending: deque[str] = deque(maxlen=256)
        self._scheduled = False
        self.published = 0
        self.images_sent = 0
        # the picture worker: one job at a time (pair, message)
        self._job: tuple[FramePair, dict[str, Any]] | None = None
        self._idle = True
        self._next_image_t = 0.0
        self._wake = threading.Event()
        self._closed = False
        self._worker = threading.Thread(
            target=self._image_loop, name="stereodist-dashboard-img", daemon=True
        )
        self._worker.start()

    @property
    def url(self) -> str:
        """The page's URL as bound (with the token when one is required)."""
        return self._server.url("http", "/")

    def urls(self) -> list[str]:
        """URLs another device can open (:func:`~.urls.reachable_hosts`): for a
        wildcard bind (``0.0.0.0``) one per network address of this machine (none when
        it has no network address), else :attr:`url`; each with the token."""
        from stereodist.outputs.dashboard.urls import reachable_hosts

        query = f"?token={self.token}" if self.token else ""
        out = []
        for h in reachable_hosts(self.host):
            hh = f"[{h}]" if ":" in h else h
            out.append(f"http://{hh}:{self.port}/{query}")
        return out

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

    def _greeting(self) -> list[str]:  # in the server's loop, for a new page
        now = time.monotonic()
        with self._lock:
            pts = [
                [round(now - t, 3), d, s, STATES[k]]
                for t, d, s, k in self._history
                if now - t <= self.history_s
            ]
            labels = self._labels_text
        texts = [json.dumps(self.hello), json.dumps({"type": "history", "points": pts})]
        return texts + ([labels] if labels else [])

    # -- measurement thread ---------------------------------------------------------------
    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """Queue the message for every page (returns at once), and hand the pair to the
        picture worker when it is idle and a page is connected (the picture follows the
        message: the state is never held back for a picture)."""
        text = to_json(msg)
        now = time.monotonic()
        state = STATES.index(msg["state"]) if msg.get("state") in STATES else 2
        targets = msg.get("targets") or []
        names = tuple(str(t.get("name", "")) for t in targets)
        with self._lock:
            h = self._history
            h.append((now, msg.get("distance_mm"), msg.get("sigma_mm"), state))
            while h and now - h[0][0] > self.history_s:
                h.popleft()
            labels = None
            if names and names != self._names:
                self._names = names
                labels = json.dumps(
                    {
                        "type": "labels",
                        "pair": pair_label(targets),
                        "names": {str(t.get("name", "")): target_label(t) for t in targets},
                    }
                )
                self._labels_text = labels
                self._pending.append(labels)
            picture = (
                pair is not None
                and self._idle
                and self._server.clients
                and now >= self._next_image_t
                and not self._closed
            )
            if picture:
                self._idle = False
                self._next_image_t = now + 1.0 / self.image_fps
                self._job = (pair, msg)  # type: ignore[assignment]
            self._pending.append(text)  # bounded: the loop is behind, the oldest goes
            schedule = not self._scheduled
            if schedule:
                self._scheduled = True
        if schedule:
            self._server.call_soon(self._flush)
        if picture:
            self._wake.set()
        self.published += 1

    def _flush(self) -> None:  # in the server's loop
        with self._lock:
            texts = list(self._pending)
            self._pending.clear()
            self._scheduled = False
        self._server.fan_out(texts)

    # -- picture worker -------------------------------------------------------------------
    def _image_loop(self) -> None:
        while not self._closed:
            self._wake.wait(0.2)
            self._wake.clear()
            with self._lock:
                job, self._job = self._job, None
            if job is None:
                continue
            pair, msg = job
            try:
                data = self.render_image(pair, msg)
            finally:
                with self._lock:
                    self._idle = True
            if data is not None:
                self._server.call_soon(self._server.fan_out_picture, picture_frame(msg, data))
                self.images_sent += 1

    def render_image(self, pair: FramePair, msg: dict[str, Any]) -> bytes | None:
        """The left image, at most ``image_max_width`` wide, with each target drawn
        where it is (:func:`~.draw.draw_targets`), as JPEG bytes (None if encoding
        fails)."""
        img = pair.left
        h, w = img.shape[:2]
        s = min(1.0, self.image_max_width / w)
        small = cv2.resize(
            np.asarray(img), (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA
        )
        if small.ndim == 2:
            small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
        draw_targets(small, s, msg, self.rig)
        ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        return buf.tobytes() if ok else None

    def close(self) -> None:
        """Stop the worker and the server (idempotent)."""
        self._closed = True
        self._wake.set()
        self._worker.join(2.0)
        self._server.close()
