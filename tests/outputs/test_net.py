"""The exposure policy (loopback unless a token) and the signed envelope.

The refusal logic is tested on the policy function and on the publishers' constructors;
no test binds or sends to a non-loopback address.
"""

from __future__ import annotations

import json

import pytest

from stereodist.errors import InputError
from stereodist.outputs.net import (
    check_exposure,
    is_loopback,
    open_envelope,
    parse_host_port,
    seal,
)
from stereodist.outputs.udp import UdpPublisher
from stereodist.outputs.websocket import WebSocketPublisher

TOKEN = "s3cret-token-0123456789"


@pytest.mark.parametrize(
    ("host", "loop"),
    [
        ("127.0.0.1", True),
        ("127.8.9.10", True),
        ("::1", True),
        ("[::1]", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("192.168.1.20", False),
        ("robot.local", False),
        ("::", False),
    ],
)
def test_is_loopback(host, loop):
    assert is_loopback(host) is loop


def test_non_loopback_needs_a_long_enough_token():
    with pytest.raises(InputError, match="needs a shared-secret token"):
        check_exposure("0.0.0.0", None, what="--ws")
    with pytest.raises(InputError, match="too short"):
        check_exposure("0.0.0.0", "short", what="--ws")
    check_exposure("0.0.0.0", TOKEN, what="--ws")  # allowed with a token
    check_exposure("127.0.0.1", None, what="--ws")


def test_publishers_refuse_before_touching_the_network():
    # the constructors raise before any socket is bound or any datagram sent
    with pytest.raises(InputError, match=r"--udp 192\.0\.2\.7"):
        UdpPublisher("192.0.2.7", 9870)
    with pytest.raises(InputError, match=r"--ws 0\.0\.0\.0"):
        WebSocketPublisher("0.0.0.0", 0)


def test_envelope_detects_wrong_token_and_tampering():
    env = seal('{"frame":1,"distance_mm":63.1}', TOKEN)
    assert open_envelope(env, TOKEN) == '{"frame":1,"distance_mm":63.1}'
    with pytest.raises(InputError, match="HMAC mismatch"):
        open_envelope(env, TOKEN + "x")
    forged = json.loads(env)
    forged["payload"] = forged["payload"].replace("63.1", "99.9")
    with pytest.raises(InputError, match="HMAC mismatch"):
        open_envelope(json.dumps(forged), TOKEN)
    with pytest.raises(InputError, match="envelope"):
        open_envelope('{"frame":1}', TOKEN)


def test_parse_host_port():
    assert parse_host_port("127.0.0.1:9000", what="--udp") == ("127.0.0.1", 9000)
    assert parse_host_port("[::1]:80", what="--udp") == ("::1", 80)
    with pytest.raises(InputError, match="HOST:PORT"):
        parse_host_port("127.0.0.1", what="--udp")
