"""``stereodist simulate``: writes loadable datasets; bad arguments fail in one line."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from stereodist.cli.main import main
from stereodist.geometry.projection import project
from stereodist.rig import StereoRig


def test_writes_pairs_truth_and_rig(tmp_path, capsys):
    out = tmp_path / "set"
    argv = ["simulate", "--out", str(out), "--pairs", "2", "--inner", "7x5", "--square-mm", "12"]
    assert main([*argv, "--variant", "2", "--baseline-mm", "57", "--workers", "1"]) == 0
    assert "wrote 2 pairs" in capsys.readouterr().out
    rig = StereoRig.load(out / "rig_truth.yaml")
    assert rig.baseline_mm == pytest.approx(57.0)
    doc = json.loads((out / "truth.json").read_text())
    assert doc["board"] == {"kind": "chessboard", "inner": [7, 5], "square_mm": 12.0}
    for entry in doc["pairs"]:
        img = cv2.imread(str(out / entry["left"]))
        assert img.shape == (480, 640, 3)
        obj = entry["objects"]["board"]
        # the truth is consistent with the written rig: re-project the 3D points
        X = np.array(obj["points_L_mm"])
        np.testing.assert_allclose(project(X, rig.left.K, rig.left.dist), obj["px_left"], atol=1e-6)
        ok, _ = cv2.findChessboardCorners(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), (7, 5))
        assert ok


def test_disc_scene_records_the_true_distance(tmp_path):
    out = tmp_path / "discs"
    assert (
        main(
            [
                "simulate",
                "--out",
                str(out),
                "--scene",
                "discs",
                "--pairs",
                "2",
                "--workers",
                "1",
                "--jpeg",
                "85",
            ]
        )
        == 0
    )
    doc = json.loads((out / "truth.json").read_text())
    for entry in doc["pairs"]:
        X = np.array(entry["objects"]["discs"]["points_L_mm"])
        assert np.linalg.norm(X[0] - X[1]) == pytest.approx(entry["distance_mm"], abs=1e-9)
        assert all(entry["objects"]["discs"]["in_left"]) and all(
            entry["objects"]["discs"]["in_right"]
        )


def test_drinking_scene_writes_videos_and_truth(tmp_path, capsys):
    out = tmp_path / "drink"
    argv = ["simulate", "--out", str(out), "--scene", "drinking", "--pairs", "2"]
    assert main([*argv, "--workers", "1"]) == 0
    assert "wrote 2 frames" in capsys.readouterr().out
    rig = StereoRig.load(out / "rig_truth.yaml")
    doc = json.loads((out / "truth.json").read_text())
    assert doc["schema"] == "stereodist.sim_drinking/1" and len(doc["frames"]) == 2
    cap = cv2.VideoCapture(str(out / "left.avi"))
    ok, img = cap.read()
    cap.release()
    assert ok and img.shape == (480, 640, 3)
    for f in doc["frames"]:
        # the truth is consistent with the written rig
        X = np.array([f["mouth"]["xyz_mm"]])
        np.testing.assert_allclose(
            project(X, rig.left.K, rig.left.dist)[0], f["mouth"]["left_px"], atol=1e-6
        )
        assert 75 < f["distance_mm"] < 85  # the approach starts ~80 mm away


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--pairs", "0"], "--pairs"),
        (["--inner", "9y6"], "COLSxROWS"),
        (["--jpeg", "101"], "--jpeg"),
        (["--baseline-mm", "-5"], "--baseline-mm"),
        (["--variant", "-1"], "variant"),
        (["--square-mm", "0"], "square"),
    ],
)
def test_bad_arguments_give_one_line_errors(tmp_path, capsys, extra, message):
    assert main(["simulate", "--out", str(tmp_path / "x"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and "Traceback" not in err


def test_out_is_a_file_fails_cleanly_in_a_real_process(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = subprocess.run(
        [sys.executable, "-m", "stereodist", "simulate", "--out", str(f), "--pairs", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"stereodist simulate: error: --out {f}: exists and is not a directory"
    ]
