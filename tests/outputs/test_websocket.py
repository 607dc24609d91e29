"""WebSocket stream with real websockets clients on 127.0.0.1."""

from __future__ import annotations

import base64
import json
import os
import socket
import time

import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from stereodist.outputs.schema import validate
from stereodist.outputs.websocket import WebSocketPublisher

TOKEN = "ws-shared-secret-000001"


@pytest.fixture
def server():
    pub = WebSocketPublisher("127.0.0.1", 0, queue_size=8)
    yield pub
    pub.close()


def test_two_clients_receive_every_message_in_order(server, message_factory):
    url = f"ws://127.0.0.1:{server.port}/"
    with connect(url) as a, connect(url) as b:
        assert server.wait_for_clients(2)
        for i in range(5):
            server.publish(message_factory(i))
            time.sleep(0.01)  # below the queue size: nothing is dropped
        for ws in (a, b):
            got = [json.loads(ws.recv(timeout=5)) for _ in range(5)]
            assert [m["frame"] for m in got] == list(range(5))
            for m in got:
                validate(m)
    assert server.dropped == 0


def test_token_in_query_or_first_message(message_factory):
    with WebSocketPublisher("127.0.0.1", 0, token=TOKEN) as pub:
        base = f"ws://127.0.0.1:{pub.port}/"
        with connect(f"{base}?token={TOKEN}") as a, connect(base) as b:
            b.send(json.dumps({"token": TOKEN}))
            assert pub.wait_for_clients(2)
            pub.publish(message_factory(11))
            for ws in (a, b):
                assert json.loads(ws.recv(timeout=5))["frame"] == 11


@pytest.mark.parametrize("how", ["none", "wrong-query", "wrong-first-message"])
def test_missing_or_wrong_token_is_closed_with_policy_violation(how):
    with WebSocketPublisher("127.0.0.1", 0, token=TOKEN, auth_timeout_s=0.3) as pub:
        base = f"ws://127.0.0.1:{pub.port}/"
        url = f"{base}?token=nope" if how == "wrong-query" else base
        with connect(url) as ws:
            if how == "wrong-first-message":
                ws.send("not-the-token")
            with pytest.raises(ConnectionClosed) as info:
                ws.recv(timeout=5)
        assert info.value.rcvd is not None and info.value.rcvd.code == 1008
        assert pub.rejected == 1 and pub.clients == 0


def _stalled_client(port: int) -> socket.socket:
    """A real WebSocket client that completes the handshake, then never reads again."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += sock.recv(1)  # byte by byte: read nothing past the handshake
    assert head.startswith(b"HTTP/1.1 101"), head
    return sock


def test_slow_client_never_blocks_publish(server):
    pad = "x" * 20_000
    stalled = _stalled_client(server.port)
    try:
        with connect(f"ws://127.0.0.1:{server.port}/") as fast:
            assert server.wait_for_clients(2)
            n = 1500  # 30 MB in total: far beyond the socket buffers of the stalled client
            worst = 0.0
            got: list[int] = []
            for i in range(n):
                t = time.perf_counter()
                server.publish({"frame": i, "pad": pad})
                worst = max(worst, time.perf_counter() - t)
                # a reading client, paced like a consumer of a fast pipeline
                got.append(json.loads(fast.recv(timeout=5))["frame"])
            stats = sorted(server.client_stats(), key=lambda c: c["dropped"])
    finally:
        stalled.close()
    # the reading client got every message, in order; the stalled one dropped old ones
    assert got == list(range(n))
    assert stats[0]["dropped"] == 0  # (its "sent" counter may lag the last recv by a hair)
    assert stats[1]["dropped"] > n // 2 and stats[1]["sent"] < n // 2
    # Non-blocking, not a speed claim: a publish() that waited for the stalled client
    # would hang until its close timeout or forever; 0.25 s is far above a queue append
    # even on a loaded machine.
    assert worst < 0.25, f"a publish() call took {worst:.3f} s"


def test_disconnected_clients_are_forgotten(server, message_factory):
    url = f"ws://127.0.0.1:{server.port}/"
    with connect(url) as ws:
        assert server.wait_for_clients(1)
        server.publish(message_factory(0))
        assert json.loads(ws.recv(timeout=5))["frame"] == 0
    deadline = time.monotonic() + 5
    while server.clients and time.monotonic() < deadline:
        time.sleep(0.01)
    assert server.clients == 0
    server.publish(message_factory(1))  # nobody connected: not an error


def test_port_in_use_is_an_input_error(server):
    from stereodist.errors import InputError

    with pytest.raises(InputError, match=f"--ws 127.0.0.1:{server.port}: cannot serve"):
        WebSocketPublisher("127.0.0.1", server.port)


def test_connection_attempts_are_rate_limited_per_client():
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    statuses = []
    with WebSocketPublisher("127.0.0.1", 0) as pub:
        for _ in range(24):  # burst 20, then 5 per second
            try:
                with connect(f"ws://127.0.0.1:{pub.port}/", open_timeout=5):
                    statuses.append(101)
            except InvalidStatus as err:
                statuses.append(err.response.status_code)
    assert statuses[:20] == [101] * 20 and 429 in statuses[20:]
