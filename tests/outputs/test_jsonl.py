"""JSON lines to a real file and to a stream."""

from __future__ import annotations

import io
import json

import pytest

from stereodist.errors import InputError
from stereodist.outputs.jsonl import JsonLinesPublisher
from stereodist.outputs.schema import validate


def test_file_gets_one_valid_line_per_message(tmp_path, message_factory):
    path = tmp_path / "m.jsonl"
    with JsonLinesPublisher(path) as pub:
        for i in range(5):
            pub.publish(message_factory(i, state="VALID" if i % 2 else "INVALID"))
        # flushed per line: a reader sees every line before close
        assert len(path.read_text().splitlines()) == 5
    lines = path.read_text().splitlines()
    msgs = [json.loads(line) for line in lines]
    assert [m["frame"] for m in msgs] == list(range(5))
    for m in msgs:
        validate(m)
    with JsonLinesPublisher(path, append=True) as pub:
        pub.publish(message_factory(5))
    assert len(path.read_text().splitlines()) == 6


def test_stream_is_not_closed():
    buf = io.StringIO()
    with JsonLinesPublisher(buf) as pub:
        pub.publish({"frame": 1})
    assert not buf.closed and buf.getvalue() == '{"frame":1}\n'


def test_unwritable_path(tmp_path):
    with pytest.raises(InputError, match="cannot open"):
        JsonLinesPublisher(tmp_path / "no" / "such" / "dir.jsonl")


def test_dash_is_standard_output(capsys, message_factory):
    with JsonLinesPublisher("-") as pub:
        pub.publish(message_factory(9))
    out = capsys.readouterr().out
    assert out.endswith("\n") and json.loads(out)["frame"] == 9
