"""``stereodist demo --quick``: the whole chain, its messages and outputs."""

from __future__ import annotations

import csv

from stereodist.cli.main import main


def test_demo_quick(tmp_path, capsys) -> None:
    out = tmp_path / "demo"
    code = main(["demo", "--quick", "--out", str(out), "--no-live"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    for step in ("Step 1/4", "Step 2/4", "Step 3/4", "Step 4/4"):
        assert step in cap.err
    for name in ("rig.yaml", "rectified_example.png", "results.csv", "results.md",
                 "error_vs_separation.png", "error_vs_depth.png", "parallel_vs_tilted.png"):  # fmt: skip
        assert (out / name).is_file(), name
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 15 and all(r["valid"] == "True" for r in rows)
    # 16 rendered calibration pairs: still within the 0.3 mm in every scene
    assert max(abs(float(r["error_mm"])) for r in rows) <= 0.3
    assert "| exp1" in cap.out and "plots:" in cap.out and "all within" in cap.out
