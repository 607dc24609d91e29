"""``stereodist demo --quick``: the whole chain, its messages and outputs."""

from __future__ import annotations

import csv
import json

from stereodist.cli.main import main


def test_demo_quick(tmp_path, capsys) -> None:
    out = tmp_path / "demo"
    code = main(["demo", "--quick", "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    for step in ("Step 1/5", "Step 2/5", "Step 3/5", "Step 4/5", "Step 5/5"):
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

    # Step 5, the live run: the injected right-camera freeze (pairs 12-14) turns the
    # stream INVALID with its reason; every VALID reading is within the live issue's
    # 0.3 mm of the simulator's truth (the demo prints the comparison).
    msgs = [json.loads(line) for line in (out / "live.jsonl").read_text().splitlines()]
    assert len(msgs) >= 24
    by_frame = {m["frame"]: m for m in msgs if m["frame"] >= 0}
    assert any(by_frame[i]["state"] == "INVALID" for i in (12, 13, 14))
    assert any("frozen:right" in r for i in (12, 13, 14) for r in by_frame[i]["reasons"])
    assert by_frame[23]["state"] == "VALID"
    assert "live run: 24 pairs" in cap.out
    line = next(x for x in cap.out.splitlines() if "VALID readings" in x)
    assert float(line.split("max ")[1].split(" mm")[0]) <= 0.3
