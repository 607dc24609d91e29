"""``stereodist experiments`` through the CLI: calibrated from rendered pairs, quick plan."""

from __future__ import annotations

import csv

from stereodist.cli.main import main


def test_experiments_quick(tmp_path, capsys) -> None:
    out = tmp_path / "exp"
    code = main(["experiments", "--out", str(out), "--quick", "--pairs", "12", "--variant", "5"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    for name in ("results.csv", "results.md", "rig.yaml", "error_vs_separation.png",
                 "error_vs_depth.png", "parallel_vs_tilted.png"):  # fmt: skip
        assert (out / name).is_file(), name
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 15
    # calibrated from 12 rendered pairs: the acceptance band, 0.3 mm, holds
    assert all(r["valid"] == "True" for r in rows)
    assert max(abs(float(r["error_mm"])) for r in rows) <= 0.3
    assert "exp5" in cap.out and "plots:" in cap.out


def test_experiments_bad_args(tmp_path, capsys) -> None:
    code = main(["experiments", "--out", str(tmp_path), "--pairs", "2"])
    err = capsys.readouterr().err
    assert code == 1 and "--pairs" in err and len(err.strip().splitlines()) == 1
