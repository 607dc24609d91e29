"""``stereodist live``: argument errors are one line; sim without --calib; JSON lines."""

from __future__ import annotations

import json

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


def test_sim_without_calib_uses_the_true_rig(tmp_path, capsys):
    out = tmp_path / "m.jsonl"
    cache = tmp_path / "cache"
    rc = main(
        [
            "live",
            "--source",
            f"sim:n_frames=2,prerender=true,cache_dir={cache}",
            "--json-lines",
            str(out),
            "--quiet",
            "--every-pair",
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    assert "using the simulator's true rig" in err and "2 pairs" in err
    msgs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [m["frame"] for m in msgs] == [0, 1]
    assert all(m["state"] == "VALID" and m["distance_mm"] > 0 for m in msgs)
