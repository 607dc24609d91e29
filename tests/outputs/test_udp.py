"""UDP stream with a real receiving socket on 127.0.0.1."""

from __future__ import annotations

import json
import socket

import pytest

from stereodist.outputs.net import open_envelope
from stereodist.outputs.schema import validate
from stereodist.outputs.udp import UdpPublisher

TOKEN = "udp-shared-secret-0001"


@pytest.fixture
def receiver():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    yield rx
    rx.close()


def test_client_receives_valid_messages(receiver, message_factory):
    port = receiver.getsockname()[1]
    with UdpPublisher("127.0.0.1", port) as pub:
        for i in range(20):
            pub.publish(message_factory(i, state="VALID" if i < 10 else "INVALID"))
        assert pub.sent == 20
    got = [json.loads(receiver.recv(65536)) for _ in range(20)]
    # loopback UDP does not reorder or lose 20 small datagrams
    assert [m["frame"] for m in got] == list(range(20))
    for m in got:
        validate(m)
    assert got[15]["state"] == "INVALID" and got[15]["distance_mm"] is None


def test_token_signs_every_datagram(receiver, message_factory):
    port = receiver.getsockname()[1]
    with UdpPublisher("127.0.0.1", port, token=TOKEN) as pub:
        pub.publish(message_factory(3))
    data = receiver.recv(65536)
    msg = json.loads(open_envelope(data, TOKEN))
    validate(msg)
    assert msg["frame"] == 3


def test_no_listener_is_not_an_error(message_factory):
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nobody listens on this port now
    with UdpPublisher("127.0.0.1", port) as pub:
        for i in range(5):
            pub.publish(message_factory(i))
        assert pub.sent + pub.dropped == 5
