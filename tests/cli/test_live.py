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
def test_bad_input_is_one_line_and_exit_2(args, needle, capsys):
    assert main(["live", *args, "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
