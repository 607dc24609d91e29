"""UDP stream: one JSON datagram per measurement message.

Sent to 127.0.0.1 by default. Another destination is refused unless a shared-secret
token (at least 16 characters) is given; then every datagram is an HMAC-SHA256-signed
envelope (``stereodist.outputs.net``), which a receiver checks with
:func:`stereodist.outputs.net.open_envelope`. With a token on loopback too.

UDP has no connection: a message sent while nobody listens is lost (counted in
``dropped``), never an error, so a missing receiver cannot stall the pipeline.

SYNOPSIS
    >>> import json, socket
    >>> rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); rx.bind(("127.0.0.1", 0))
    >>> with UdpPublisher("127.0.0.1", rx.getsockname()[1]) as pub:
    ...     pub.publish({"frame": 3})
    >>> json.loads(rx.recv(65536))
    {'frame': 3}
    >>> rx.close()
"""

from __future__ import annotations

import socket
from typing import TYPE_CHECKING, Any

from stereodist.errors import InputError
from stereodist.outputs.base import PublisherBase
from stereodist.outputs.net import check_exposure, seal
from stereodist.outputs.schema import to_json

if TYPE_CHECKING:
    from stereodist.sources.base import FramePair

MAX_DATAGRAM = 65507


class UdpPublisher(PublisherBase):
    """Send each message as one UDP datagram to ``host:port``.

    ARGUMENTS
        host: (str)
            Destination; non-loopback only with ``token``.
        port: (int)
        token: (str, optional)
            Shared secret: datagrams become signed envelopes.
    """

    #: only the messages: the runner may decode grey images for grey-only targets
    uses_images = False

    def __init__(self, host: str = "127.0.0.1", port: int = 9870, *, token: str | None = None):
        check_exposure(host, token, what="--udp")
        if not 0 < port <= 65535:
            raise InputError(f"--udp {host}:{port}: port must be 1-65535")
        self.host, self.port, self._token = host, port, token
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        try:
            self._addr = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM)[0][4]
        except socket.gaierror as exc:
            raise InputError(f"--udp {host}:{port}: cannot resolve ({exc})") from exc
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.sent = 0
        self.dropped = 0

    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """Send one datagram (never blocks; a full buffer or no receiver drops it)."""
        text = to_json(msg)
        if self._token is not None:
            text = seal(text, self._token)
        data = text.encode()
        if len(data) > MAX_DATAGRAM:
            raise InputError(
                f"--udp: message frame {msg.get('frame')!r} is {len(data)} bytes, "
                f"larger than a UDP datagram ({MAX_DATAGRAM})"
            )
        try:
            self._sock.sendto(data, self._addr)
            self.sent += 1
        except (BlockingIOError, ConnectionRefusedError):
            self.dropped += 1

    def close(self) -> None:
        self._sock.close()
