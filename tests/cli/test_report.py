"""``stereodist report``: a page from a rig file (with and without images), errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.cli.main import main
from stereodist.rig import Camera, StereoRig


@pytest.fixture
def rig_file(tmp_path):
    K = np.array([[350.0, 0, 319.5], [0, 350.0, 239.5], [0, 0, 1]])
    cam = Camera(K=K, dist=np.array([-0.3, 0.1, 0, 0, -0.01]), image_size=(640, 480))
    rig = StereoRig(left=cam, right=cam, R=np.eye(3), T=np.array([-60.0, 0, 0]), rms_px=0.25,
                    sigma={"baseline_mm": 0.03, "fx_left": 0.2},
                    meta={"per_pair_rms": {f"l{i}|r{i}": 0.2 + 0.01 * i for i in range(20)}})  # fmt: skip
    p = tmp_path / "rig.yaml"
    rig.save(p)
    return p


def test_report_from_rig_file(rig_file, tmp_path, capsys) -> None:
    img = np.zeros((480, 640, 3), np.uint8)
    cv2.putText(img, "stereodist", (100, 240), cv2.FONT_HERSHEY_SIMPLEX, 2, (255, 255, 255), 3)
    cv2.imwrite(str(tmp_path / "l.png"), img)
    cv2.imwrite(str(tmp_path / "r.png"), img)
    out = tmp_path / "rep"
    argv = ["report", str(rig_file), "--out", str(out), "--left", str(tmp_path / "l.png"),
            "--right", str(tmp_path / "r.png")]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert text.startswith("verdict: ") and "stereo RMS 0.25 px" in text
    html = (out / "report.html").read_text()
    assert 'alt="rectified pair with guide lines"' in html and 'alt="per-pair RMS"' in html
    assert "20 pairs used" in html


@pytest.mark.parametrize(
    "extra",
    [["--left", "{tmp}/missing.png", "--right", "{tmp}/missing.png"], ["--left", "{tmp}/x.png"]],
)
def test_errors_are_one_line(rig_file, tmp_path, capsys, extra) -> None:
    argv = ["report", str(rig_file), "--out", str(tmp_path / "o"), *extra]
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("stereodist report: error:")


def test_missing_rig_file(tmp_path, capsys) -> None:
    assert main(["report", str(tmp_path / "nope.yaml")]) == 1
    assert "nope.yaml" in capsys.readouterr().err
