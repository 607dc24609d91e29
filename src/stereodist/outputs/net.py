"""Network exposure policy and message authentication for the UDP and WebSocket streams.

The streams are bound to / sent to the loopback interface (127.0.0.1) by default. Any
other address is refused unless a shared-secret token is given: the robot's safety
channel must not be readable or spoofable by whoever shares the network.

- UDP: with a token, every datagram is a signed envelope
  ``{"schema": "stereodist.signed/1", "payload": "<message JSON text>",
  "hmac_sha256": "<hex>"}`` where the HMAC-SHA256 (key: the token's UTF-8 bytes) covers
  the payload's UTF-8 bytes exactly. :func:`open_envelope` checks and unwraps it.
- WebSocket: with a token, a client must present it (``?token=...`` in the URL, or as
  its first message) or the server closes the connection with code 1008 (policy
  violation).

SYNOPSIS
    >>> is_loopback("127.0.0.1"), is_loopback("localhost"), is_loopback("0.0.0.0")
    (True, True, False)
    >>> check_exposure("0.0.0.0", None, what="--ws")
    Traceback (most recent call last):
    ...
    stereodist.errors.InputError: --ws 0.0.0.0: not a loopback address; another address \
needs a shared-secret token (at least 16 characters)
    >>> env = seal('{"frame":1}', "correct horse battery staple")
    >>> open_envelope(env, "correct horse battery staple")
    '{"frame":1}'
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json

from stereodist.errors import InputError

SIGNED_SCHEMA = "stereodist.signed/1"
MIN_TOKEN_LENGTH = 16


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost`` (no name resolution is done)."""
    h = host.strip().strip("[]").lower()
    if h in ("localhost", "localhost.", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False  # a host name other than localhost: could be anything


def check_exposure(host: str, token: str | None, *, what: str) -> None:
    """Refuse a non-loopback address without a token of at least 16 characters.

    RAISES
        InputError
            Naming the option (``what``) and the address.
    """
    if token is not None and len(token) < MIN_TOKEN_LENGTH:
        raise InputError(
            f"{what} {host}: the shared-secret token is too short "
            f"({len(token)} characters, need at least {MIN_TOKEN_LENGTH})"
        )
    if not is_loopback(host) and token is None:
        raise InputError(
            f"{what} {host}: not a loopback address; another address needs a shared-secret "
            f"token (at least {MIN_TOKEN_LENGTH} characters)"
        )


def parse_host_port(text: str, *, what: str) -> tuple[str, int]:
    """``"127.0.0.1:9870"`` / ``"[::1]:9870"`` / ``":9870"`` -> (host, port).

    >>> parse_host_port(":9870", what="--udp")
    ('127.0.0.1', 9870)
    """
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise InputError(f"{what} {text!r}: expected HOST:PORT with a port 0-65535")
    host = host.strip("[]") or "127.0.0.1"
    return host, int(port)


def mac(payload: str, token: str) -> str:
    """HMAC-SHA256 of the payload's UTF-8 bytes, hex."""
    return hmac.new(token.encode(), payload.encode(), hashlib.sha256).hexdigest()


def seal(payload: str, token: str) -> str:
    """Wrap a message's JSON text in a signed envelope (JSON text)."""
    return json.dumps(
        {"schema": SIGNED_SCHEMA, "payload": payload, "hmac_sha256": mac(payload, token)},
        separators=(",", ":"),
    )


def open_envelope(data: str | bytes, token: str) -> str:
    """Check a signed envelope and return the payload text.

    RAISES
        InputError
            Not an envelope, or the MAC does not match (wrong token or tampered payload).
    """
    try:
        env = json.loads(data)
        payload, tag = env["payload"], env["hmac_sha256"]
        if env.get("schema") != SIGNED_SCHEMA or not isinstance(payload, str):
            raise KeyError("schema")
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"not a {SIGNED_SCHEMA} envelope ({exc})") from exc
    if not hmac.compare_digest(str(tag), mac(payload, token)):
        raise InputError("signed message: HMAC mismatch (wrong token or tampered message)")
    return payload
