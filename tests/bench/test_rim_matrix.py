"""The cup-rim matrix function (``bench.rim_matrix``) on a short piece of the approach.

Two looks, 8 pairs (the first 0.5 s of the 15 fps approach, 81.5 -> ~80 mm), one
cold start per row: ~20 s CPU. The figures of the whole matrix are in
docs/rim-matrix.md (``scripts/bench/rim_matrix.py``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereodist.bench.rim_matrix import format_table, rim_matrix
from stereodist.errors import InputError

PAIRS = 8


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    cache = tmp_path_factory.mktemp("rim_matrix")
    rows = rim_matrix(
        ["white", "navy"], pairs=PAIRS, radius_known=(False, True), cache_dir=cache, cold_starts=1
    )
    return cache, rows


def test_rows_follow_from_their_readings(matrix):
    """Every summary figure is what the per-pair readings say."""
    _, rows = matrix
    assert [(r["look"], r["radius_known"]) for r in rows] == [
        ("white", False),
        ("white", True),
        ("navy", False),
        ("navy", True),
    ]
    for r in rows:
        per = r["per_pair"]
        assert len(per) == r["pairs"] == PAIRS
        valid = [(p[1], p[2]) for p in per if p[0] == "VALID"]
        assert r["valid"] == len(valid) and r["valid_share"] == len(valid) / PAIRS
        if valid:
            errs = [abs(e) for e, _ in valid]
            assert r["worst_err_mm"] == pytest.approx(max(errs))
            assert r["worst_err_sigma"] == pytest.approx(max(abs(e) / s for e, s in valid))
            assert r["off"] == sum(abs(e) > 0.5 or abs(e) > 4 * s for e, s in valid)
        assert r["cold_right"] + r["cold_none"] + r["cold_wrong"] == r["cold_starts"] == 1
        assert r["states"] == "".join(p[0][0] for p in per)
        assert r["targets"] == ("cup-rim:40" if r["radius_known"] else "cup-rim")
    # the true distances are the approach's first 0.5 s
    d = [p[4] for p in rows[0]["per_pair"]]
    assert d[0] > 80.0 and np.all(np.diff(d) < 0)
    assert "| white | cup-rim |" in format_table(rows)


def test_white_cup_is_measured_as_today(matrix):
    """The white cup (the look the detector was built on): every pair VALID but the
    first (a whole-image search's first sight: DEGRADED, for that reason only), within
    0.3 mm (the issue's white-cup bound), its cold start right and the pair after it,
    tracked from it, VALID."""
    from stereodist.targets.cup_rim.params import FIRST_SIGHT

    _, rows = matrix
    for r in rows[:2]:
        assert r["states"] == "D" + "V" * (PAIRS - 1), r["states"]
        assert r["reasons"] == [f"{FIRST_SIGHT} (1)"], r["reasons"]
        assert r["cold_next"] == r["cold_next_valid"] == 1 and r["cold_next_wrong_valid"] == 0
        assert r["worst_err_mm"] < 0.3
        assert r["cold_right"] == 1
        assert r["radius_mm"] == pytest.approx(40.0, abs=0.3)


def test_renders_are_cached_by_parameters(matrix):
    """A second run reuses the renders (same directories, render.json untouched) and
    gives the same rows."""
    cache, rows = matrix
    stamps = {p: p.stat().st_mtime_ns for p in cache.glob("*/render.json")}
    assert len(stamps) == 2
    again = rim_matrix(["white"], pairs=PAIRS, radius_known=False, cache_dir=cache, cold_starts=1)
    assert {p: p.stat().st_mtime_ns for p in cache.glob("*/render.json")} == stamps
    assert again[0]["per_pair"] == rows[0]["per_pair"]


def test_unknown_look_is_refused_before_rendering(tmp_path):
    with pytest.raises(InputError, match="unknown cup look"):
        rim_matrix(["white", "chartreuse"], pairs=PAIRS, cache_dir=tmp_path)
    assert not any(tmp_path.iterdir())


def test_script_prints_the_table_and_writes_json(matrix, tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    cache, _ = matrix
    path = Path(__file__).resolve().parents[2] / "scripts" / "bench" / "rim_matrix.py"
    spec = importlib.util.spec_from_file_location("rim_matrix_script", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "m.json"
    argv = ["--looks", "white", "--pairs", str(PAIRS), "--no-radius", "--cold-starts", "1"]
    assert mod.main([*argv, "--cache", str(cache), "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0].startswith("| look | targets | VALID")
    assert json.loads(out.read_text())[0]["look"] == "white"
    assert mod.main(["--looks", "nope", "--cache", str(cache)]) == 1
    assert "unknown cup look 'nope'" in capsys.readouterr().err


def test_rendered_pairs_are_the_cached_videos(matrix):
    from stereodist.bench.rim_matrix import rendered_pairs

    cache, _ = matrix
    pairs, truth, root = rendered_pairs("navy", cache, pairs=PAIRS)
    assert root.parent == cache and len(pairs) == truth["n_pairs"] == PAIRS
    assert pairs[0].left.shape == (480, 640)  # grey, as live decodes for cup-rim
    assert truth["scene"]["look"]["name"] == "navy"
    bgr, _, _ = rendered_pairs("navy", cache, pairs=PAIRS, decode="bgr")
    assert bgr[3].right.shape == (480, 640, 3)
