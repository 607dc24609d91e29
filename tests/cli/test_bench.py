"""``stereodist bench``: output structure (speed claims are in docs/live.md, not asserted)."""

from __future__ import annotations

import json

from stereodist.cli.main import main


def test_bench_json_has_every_stage_for_both_paths(capsys):
    rc = main(
        [
            "bench",
            "--targets",
            "markers",
            "--pairs",
            "20",
            "--frames",
            "4",
            "--one-core-only",
            "--json",
        ]
    )
    assert rc == 0
    (res,) = json.loads(capsys.readouterr().out)
    assert res["kind"] == "markers" and res["pairs"] == 20
    assert set(res["sparse"]["stage_ms"]) >= {
        "detect",
        "rectify",
        "triangulate",
        "filter",
        "publish",
    }
    assert set(res["naive"]["stage_ms"]) >= {"remap", "detect", "triangulate"}
    assert res["decode_ms"] > 0 and res["sparse"]["pairs_per_s"] > 0 and res["ratio"] > 0
    # the sparse pipeline measured on these frames (4 frames per motion period: large
    # jumps, so the filter restarts often and many readings are DEGRADED, not INVALID)
    assert res["sparse"]["stage_ms"]["measured_fraction"] > 0.9


def test_bench_rejects_bad_arguments(capsys):
    assert main(["bench", "--pairs", "3"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--pairs 3" in err[0]


def test_bench_drinking_targets_against_truth(capsys):
    """The drinking kind (cup-rim + a fixed mouth) on 4 pairs of the rendered drinking
    sequence: both paths in one run, and the target-alone figures of bench.drinking,
    whose tracked rim is compared with the simulator's truth (0.5 mm: the issue's
    bound on the distance; docs/cup-rim.md measures ~0.02 mm here)."""
    rc = main(
        [
            "bench",
            "--targets",
            "drinking",
            "--pairs",
            "20",
            "--frames",
            "4",
            "--one-core-only",
            "--json",
        ]
    )
    assert rc == 0
    (res,) = json.loads(capsys.readouterr().out)
    assert res["kind"] == "drinking" and res["targets"].startswith("cup-rim,fixed:")
    assert res["naive"]["pairs_per_s"] > 0 and res["ratio"] > 0
    assert res["sparse_cpu_pairs_per_s"] > 0
    assert res["sparse"]["stage_ms"]["measured_fraction"] > 0.9
    t = res["target_only"]
    assert t["max_dist_err_mm"] < 0.5 and t["valid_share"] > 0.9
