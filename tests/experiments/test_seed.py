"""The seed's five experiments: scene plan, measurement against truth, baseline, reports."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from stereodist.experiments.seed import (
    EXPERIMENTS,
    TOLERANCE_MM,
    measure_scene,
    plan_scenes,
    run_experiments,
    summarize,
    write_outputs,
)


@pytest.fixture(scope="module")
def rig_true():
    from stereodist.sim import seed_rig

    return seed_rig(variant=4)


@pytest.fixture(scope="module")
def quick_rows(rig_true):
    """The quick plan (3 scenes per experiment) measured with the exact rig."""
    return run_experiments(rig_true, rig_true, plan_scenes(rig_true, quick=True), workers=1)


def test_plan_covers_the_five_experiments(rig_true) -> None:
    scenes = plan_scenes(rig_true)
    by = {e: [s for s in scenes if s.experiment == e] for e in EXPERIMENTS}
    for e, depth in (("exp1", 130.0), ("exp2", 80.0), ("exp3", 105.0)):
        seps = [s.separation_mm for s in by[e]]
        assert all(s.depth_mm == depth and s.tilt_deg == 0 for s in by[e])
        # 1 cm steps from 1 cm, at least up to the seed's 11 cm
        assert seps == [10.0 * (k + 1) for k in range(len(seps))] and seps[-1] >= 110
    for e, tilt in (("exp4", 0.0), ("exp5", 30.0)):
        assert [s.depth_mm for s in by[e]] == [float(d) for d in range(80, 201, 10)]
        assert all(s.separation_mm == 50 and s.tilt_deg == tilt for s in by[e])


def test_largest_separation_is_fully_seen_by_both_cameras(rig_true) -> None:
    """The renderer's own visibility (independent of the planner's check): both discs'
    true centres are visible in both images for the widest scene at 8 cm."""
    widest = [s for s in plan_scenes(rig_true) if s.experiment == "exp2"][-1]
    row = measure_scene(rig_true, rig_true, widest, seed=3)
    assert row.valid, row.reason
    assert abs(row.error_mm) < 0.1


def test_quick_plan_with_exact_rig_baseline_and_reports(quick_rows, tmp_path) -> None:
    assert len(quick_rows) == 15
    for r in quick_rows:
        assert r.valid, (r.experiment, r.depth_mm, r.separation_mm, r.reason)
        # exact rig: only pixel noise and model error; measured <= 0.03 mm (variant 3)
        assert abs(r.error_mm) < 0.1, r
        assert 0 < r.sigma_mm < 0.1
    # the textbook recipe is much worse on the tilted sheet, even with the exact rig
    tilted = [r for r in quick_rows if r.experiment == "exp5"]
    ours = max(abs(r.error_mm) for r in tilted)
    textbook = max(abs(r.textbook_error_mm) for r in tilted if r.textbook_error_mm is not None)
    # measured on variant 3 (13 tilted scenes): textbook up to 2.5 mm, ours <= 0.03 mm
    assert textbook > 0.3 and textbook > 5 * ours

    # reports (same rows: one fixture computation per xdist worker)
    paths = write_outputs(quick_rows, tmp_path / "out", header="test run")
    with paths["csv"].open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(quick_rows)
    assert {
        "experiment",
        "depth_mm",
        "separation_mm",
        "true_mm",
        "measured_mm",
        "error_mm",
        "sigma_mm",
    } <= set(rows[0])
    md = paths["markdown"].read_text()
    assert "| exp5" in md and "test run" in md
    for k in ("error_vs_separation", "error_vs_depth", "parallel_vs_tilted"):
        data = paths[k].read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    s = summarize(quick_rows)
    assert [x["experiment"] for x in s] == list(EXPERIMENTS)
    assert all(x["within_tolerance"] for x in s)
    assert all(x["max_abs_error_mm"] <= TOLERANCE_MM for x in s)
    assert np.isfinite([x["max_centre_bias_px"] for x in s]).all()
