"""``stereodist live``: argument errors are one line; sim without --calib; JSON lines."""

from __future__ import annotations

import pytest

from stereodist.cli.main import main


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--source", "sim", "--targets", "marker:7"], "exactly two"),
        (["--source", "video:a.avi,b.avi"], "--calib"),
        (["--source", "nonsense:1"], "nonsense"),
        (["--source", "sim", "--depth-range-mm", "x"], "--depth-range-mm"),
        (["--source", "sim", "--udp", "10.1.2.3:9000"], "token"),
    ],
)
def test_bad_input_is_one_line_and_exit_1(args, needle, capsys):
    assert main(["live", *args, "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_status_line_on_a_pipe_is_plain_lines():
    import io

    from stereodist.cli.live import StatusLine

    buf = io.StringIO()  # not a terminal: full lines, no carriage returns
    st = StatusLine(buf, period_s=0.0)
    msg = {"frame": 3, "fps": 29.8, "latency_ms": 4.2, "state": "INVALID", "distance_mm": None}
    st({**msg, "reasons": ["skew: |skew| 25.0 ms > 10.0 ms"]})
    st({**msg, "frame": 4, "state": "VALID", "distance_mm": 61.25, "reasons": []})
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and "\r" not in buf.getvalue()
    assert "29.8 fps" in lines[0] and "INVALID" in lines[0] and "skew" in lines[0]
    assert "61.25 mm" in lines[1] and "VALID" in lines[1]
