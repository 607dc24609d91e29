"""``stereodist pattern``: files at true scale, advice output, one-line errors."""

from __future__ import annotations

import re

import pytest

from stereodist.calib.pattern import MM_TO_PT
from stereodist.cli.main import main


def test_writes_pdf_and_svg(tmp_path, capsys) -> None:
    out = tmp_path / "sub" / "board"
    argv = ["pattern", "--board", "charuco", "--squares", "8x6", "--square-mm", "20"]
    assert main([*argv, "--paper", "letter", "--out", str(out)]) == 0
    pdf = (tmp_path / "sub" / "board.pdf").read_bytes().decode("latin-1")
    svg = (tmp_path / "sub" / "board.svg").read_text()
    assert "/MediaBox [0 0 612.0000 792.0000]" in pdf
    side = f"{20 * MM_TO_PT:.4f}"
    assert len(re.findall(rf" {side} {side} re f", pdf)) == 8 * 6 // 2  # black squares
    assert 'width="215.9mm"' in svg
    assert "ChArUco 8x6" in capsys.readouterr().out


def test_advise_prints_rule_and_seed_board(capsys) -> None:
    argv = ["pattern", "--advise", "--distance-mm", "100", "--f-px", "350", "--image", "640x480"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "advice: 10x7 squares of 10 mm (35 px at 100 mm)" in out
    assert ">= 15 px" in out and "60%" in out


@pytest.mark.parametrize(
    "argv",
    [
        ["pattern", "--square-mm", "40"],
        ["pattern", "--squares", "10by7"],
        ["pattern", "--advise"],
        ["pattern", "--board", "charuco", "--marker-mm", "12", "--square-mm", "10"],
    ],
)
def test_errors_are_one_line(argv, tmp_path, capsys) -> None:
    assert main([*argv, "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("stereodist pattern: error:")
    assert not (tmp_path / "b.pdf").exists()
