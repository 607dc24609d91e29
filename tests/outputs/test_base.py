"""PublisherBase: every publisher is one, and ``with`` closes it, also on an exception."""

from __future__ import annotations

import socket

import pytest

from stereodist.outputs import Publisher
from stereodist.outputs.base import PublisherBase
from stereodist.outputs.jsonl import JsonLinesPublisher
from stereodist.outputs.mcap import McapRecorder
from stereodist.outputs.udp import UdpPublisher
from stereodist.outputs.websocket import WebSocketPublisher


@pytest.mark.parametrize(
    "cls", [JsonLinesPublisher, UdpPublisher, WebSocketPublisher, McapRecorder]
)
def test_every_publisher_is_a_publisher_base(cls):
    assert issubclass(cls, PublisherBase)


def test_a_subclass_without_close_cannot_be_built():
    class NoClose(PublisherBase):
        def publish(self, msg):
            pass

    with pytest.raises(TypeError, match="close"):
        NoClose()


def test_with_returns_the_publisher_and_closes_it_when_the_block_raises(tmp_path):
    path = tmp_path / "m.jsonl"
    with pytest.raises(RuntimeError, match="boom"):
        with JsonLinesPublisher(path) as pub:
            assert isinstance(pub, JsonLinesPublisher) and isinstance(pub, Publisher)
            pub.publish({"frame": 0})
            raise RuntimeError("boom")
    assert pub._stream.closed
    assert path.read_text() == '{"frame":0}\n'


def test_udp_socket_is_released_on_exit():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    try:
        with UdpPublisher("127.0.0.1", rx.getsockname()[1]) as pub:
            pub.publish({"frame": 1})
        assert pub._sock.fileno() == -1  # a closed socket has no descriptor
    finally:
        rx.close()
