"""``stereodist calibrate``: the JSON contract on real pairs, and every error case."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from stereodist.cli.main import main
from stereodist.rig import StereoRig


def _run(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(code, err):
    assert code != 0
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def bouguet(shared_data):
    return shared_data / "opencv_stereo_chessboard"


def test_json_contract_on_real_pairs(bouguet, tmp_path, calibrate_json_keys):
    out = tmp_path / "rig.yaml"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "stereodist",
            "calibrate",
            "--left",
            str(bouguet / "left*.jpg"),
            "--right",
            str(bouguet / "right*.jpg"),
            "--inner",
            "9x6",
            "--square-mm",
            "30",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    d = json.loads(proc.stdout)  # exactly one JSON object (json.loads rejects extra data)
    assert proc.stdout.count("\n") == 1
    for key in calibrate_json_keys:
        assert key in d, key
    assert d["pairs_found"] == d["pairs_used"] == 13 and d["rejected"] == []
    assert d["image_size"] == [640, 480]
    assert set(d["left"]) == {"fx", "fy", "cx", "cy", "dist"} and len(d["left"]["dist"]) == 5
    assert np.array(d["R"]).shape == (3, 3) and len(d["T_mm"]) == 3
    # Bouguet's published baseline 99.81 mm; ours within 0.6 mm (issue 2)
    assert abs(d["baseline_mm"] - 99.808) < 0.6
    assert d["sigma"]["baseline_mm"] > 0
    rig = StereoRig.load(out)
    assert rig.baseline_mm == pytest.approx(d["baseline_mm"])
    assert rig.sigma["fx_left"] == pytest.approx(d["sigma"]["fx_left"])


def test_human_output_and_cross_validation(bouguet, tmp_path, capsys):
    code, out, _ = _run(
        [
            "calibrate",
            "--left",
            str(bouguet / "left0*.jpg"),
            "--right",
            str(bouguet / "right0*.jpg"),
            "--inner",
            "9x6",
            "--square-mm",
            "30",
            "--out",
            str(tmp_path / "r.yaml"),
            "--cross-validate",
            "--no-progress",
        ],
        capsys,
    )
    assert code == 0
    assert "pairs: 9 found, 9 used" in out and "baseline" in out and "cross-validation" in out


def test_rejected_pair_has_its_reason(bouguet, tmp_path, capsys):
    L, R = tmp_path / "L", tmp_path / "R"
    L.mkdir(), R.mkdir()
    for i in range(1, 10):
        shutil.copy(bouguet / f"left0{i}.jpg", L / f"{i:02d}.jpg")
        shutil.copy(bouguet / f"right0{i}.jpg", R / f"{i:02d}.jpg")
    cv2.imwrite(str(L / "10.jpg"), np.full((480, 640), 128, np.uint8))  # no board
    shutil.copy(bouguet / "right11.jpg", R / "10.jpg")
    code, out, _ = _run(
        [
            "calibrate",
            "--left",
            str(L / "*.jpg"),
            "--right",
            str(R / "*.jpg"),
            "--inner",
            "9x6",
            "--square-mm",
            "30",
            "--out",
            str(tmp_path / "r.yaml"),
            "--json",
        ],
        capsys,
    )
    assert code == 0
    d = json.loads(out)
    assert d["pairs_found"] == 9
    assert d["rejected"] == [
        {
            "pair": [str(L / "10.jpg"), str(R / "10.jpg")],
            "reason": "no board in left image",
            "kind": "no_board",
        }
    ]


# -- error cases (issue 2's CLI contract) --------------------------------------------
def _write(path, img):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


BLANK = np.full((480, 640), 128, np.uint8)


def _args(tmp_path, left="L/*.png", right="R/*.png"):
    return [
        "calibrate",
        "--left",
        str(tmp_path / left),
        "--right",
        str(tmp_path / right),
        "--inner",
        "9x6",
        "--square-mm",
        "10",
        "--out",
        str(tmp_path / "rig.yaml"),
    ]


def test_missing_files(tmp_path, capsys):
    line = _one_line_error(*_run(_args(tmp_path), capsys)[::2])
    assert "no left images match" in line


def test_unreadable_file(tmp_path, capsys):
    for i in range(3):
        _write(tmp_path / f"L/{i}.png", BLANK)
        _write(tmp_path / f"R/{i}.png", BLANK)
    (tmp_path / "L/1.png").write_bytes(b"not an image")
    line = _one_line_error(*_run(_args(tmp_path), capsys)[::2])
    assert "cannot read image" in line and "1.png" in line


def test_count_mismatch(tmp_path, capsys):
    for i in range(3):
        _write(tmp_path / f"L/{i}.png", BLANK)
    for i in range(2):
        _write(tmp_path / f"R/{i}.png", BLANK)
    line = _one_line_error(*_run(_args(tmp_path), capsys)[::2])
    assert "3 left images" in line and "2 right images" in line


def test_sizes_differ_among_pairs(tmp_path, capsys):
    for i in range(3):
        img = BLANK if i else np.full((240, 320), 128, np.uint8)
        _write(tmp_path / f"L/{i}.png", img)
        _write(tmp_path / f"R/{i}.png", img)
    line = _one_line_error(*_run(_args(tmp_path), capsys)[::2])
    assert "320x240" in line and "640x480" in line


def test_sizes_differ_within_a_pair(tmp_path, capsys):
    for i in range(3):
        _write(tmp_path / f"L/{i}.png", BLANK)
        _write(tmp_path / f"R/{i}.png", BLANK if i else np.full((240, 320), 128, np.uint8))
    line = _one_line_error(*_run(_args(tmp_path), capsys)[::2])
    assert "image size differs" in line and "0.png" in line


def test_no_board_in_any_pair(tmp_path, capsys):
    for i in range(3):
        _write(tmp_path / f"L/{i}.png", BLANK)
        _write(tmp_path / f"R/{i}.png", BLANK)
    line = _one_line_error(*_run(_args(tmp_path), capsys)[::2])
    assert "no board found in any of the 3 pairs" in line


def test_too_few_usable_pairs(bouguet, tmp_path, capsys):
    args = _args(tmp_path, "x", "y")
    args[2], args[4] = str(bouguet / "left0[12].jpg"), str(bouguet / "right0[12].jpg")
    args[8] = "30"
    line = _one_line_error(*_run(args, capsys)[::2])
    assert "too few usable pairs" in line


def test_report_written_or_not_available(bouguet, tmp_path, capsys):
    args = _args(tmp_path, "x", "y")
    args[2], args[4] = str(bouguet / "left0*.jpg"), str(bouguet / "right0*.jpg")
    args[8] = "30"
    args += ["--report", str(tmp_path / "rep")]
    try:
        from stereodist.calib import report  # noqa: F401
    except ImportError:
        line = _one_line_error(*_run(args, capsys)[::2])
        assert "report not available" in line
    else:
        code, _, err = _run(args, capsys)
        assert code == 0, err
        assert (tmp_path / "rep" / "report.html").stat().st_size > 1000


def test_charuco_needs_marker_size(tmp_path, capsys):
    args = [
        "calibrate",
        "--left",
        "x",
        "--right",
        "y",
        "--board",
        "charuco",
        "--squares",
        "10x7",
        "--square-mm",
        "10",
        "--out",
        str(tmp_path / "r.yaml"),
    ]
    line = _one_line_error(*_run(args, capsys)[::2])
    assert "--marker-mm" in line


def test_three_pairs_refused_without_force(bouguet, tmp_path, capsys):
    """Three real pairs fit (RMS ~0.2 px) but are far too few: the verdict is 'redo'
    ("only 3 pairs used (at least 8)"), so no rig is written unless --force."""
    args = _args(tmp_path, "x", "y")
    args[2], args[4] = str(bouguet / "left0[123].jpg"), str(bouguet / "right0[123].jpg")
    args[8] = "30"
    line = _one_line_error(*_run(args, capsys)[::2])
    assert "redo" in line and "only 3 pairs used" in line and "--force" in line
    assert not (tmp_path / "rig.yaml").exists()
    code, out, err = _run([*args, "--force", "--json"], capsys)
    assert code == 0, err
    assert "redo" in err and "only 3 pairs used" in err
    assert json.loads(out)["verdict"]["level"] == "redo"
    assert StereoRig.load(tmp_path / "rig.yaml").baseline_mm > 0


def test_report_shows_both_sigma_and_every_model_candidate(bouguet, tmp_path, capsys):
    args = _args(tmp_path, "x", "y")
    args[2], args[4] = str(bouguet / "left*.jpg"), str(bouguet / "right*.jpg")
    args[8] = "30"
    code, out, err = _run([*args, "--report", str(tmp_path / "rep")], capsys)
    assert code == 0, err
    # human output: every candidate's held-out figures, the winner's reason, both σ
    assert "lens model " in out and all(m in out for m in ("plumb_bob", "rational", "thin_prism"))
    assert "σ used for measurement: cross-validated" in out
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "id='model-choice'" in page and "id='sigma-basis'" in page
    assert page.count("<tr><td>thin_prism</td>") == 1
    rig = StereoRig.load(tmp_path / "rig.yaml")
    assert rig.covariance is not None and rig.covariance.basis == "cross_validated"
    pix = rig.meta["sigma_pixel_noise"]["baseline_mm"]
    assert rig.sigma["baseline_mm"] == pytest.approx(
        pix * rig.meta["sigma_inflation"]["factor"], rel=1e-9
    )
