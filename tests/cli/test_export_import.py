"""``stereodist export`` / ``import``: round trips through the CLI, one-line errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.cli.main import main
from stereodist.rig import Camera, StereoRig


@pytest.fixture
def rig_file(tmp_path):
    left = Camera(
        K=np.array([[351.2, 0, 322.4], [0, 350.7, 238.9], [0, 0, 1]]),
        dist=np.array([-0.31, 0.11, 4e-4, -3e-4, 0.0]),
        image_size=(640, 480),
    )
    right = Camera(
        K=np.array([[348.9, 0, 317.1], [0, 349.3, 241.6], [0, 0, 1]]),
        dist=np.array([-0.30, 0.10, -2e-4, 5e-4, 0.0]),
        image_size=(640, 480),
    )
    R = cv2.Rodrigues(np.array([0.004, -0.009, 0.003]))[0]
    rig = StereoRig(left=left, right=right, R=R, T=np.array([-57.3, 0.42, -0.8]))
    p = tmp_path / "rig.yaml"
    rig.save(p)
    return p


@pytest.mark.parametrize("fmt", ["ros", "kalibr"])
def test_export_then_import_reproduces_rig(rig_file, tmp_path, capsys, fmt) -> None:
    out = tmp_path / "exported"
    assert main(["export", "--format", fmt, "--calib", str(rig_file), "--out", str(out)]) == 0
    inputs = [str(out)] if fmt == "ros" else [str(out / "camchain.yaml")]
    back_path = tmp_path / "back.yaml"
    assert main(["import", "--format", fmt, *inputs, "--out", str(back_path)]) == 0
    printed = capsys.readouterr().out
    assert "wrote" in printed and "baseline 57.3" in printed
    a, b = StereoRig.load(rig_file), StereoRig.load(back_path)
    for ca, cb in ((a.left, b.left), (a.right, b.right)):
        np.testing.assert_allclose(cb.K, ca.K, rtol=1e-12)
        np.testing.assert_allclose(cb.dist, ca.dist, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.R, a.R, atol=1e-12)
    np.testing.assert_allclose(b.T, a.T, atol=1e-9)


@pytest.mark.shared_data
def test_import_middlebury(shared_data, tmp_path, capsys) -> None:
    calib = shared_data / "middlebury" / "Motorcycle_MiddEval3_Q" / "calib.txt"
    out = tmp_path / "m.yaml"
    assert main(["import", "--format", "middlebury", str(calib), "--out", str(out)]) == 0
    rig = StereoRig.load(out)
    assert rig.baseline_mm == pytest.approx(193.001, abs=1e-9)  # PROVENANCE.md
    assert rig.rectification is not None and rig.rectification.f_px == 999.421


@pytest.mark.parametrize(
    "argv_tail",
    [
        ["import", "--format", "kalibr", "{tmp}/missing.yaml", "--out", "{tmp}/r.yaml"],
        ["import", "--format", "middlebury", "{tmp}/a", "{tmp}/b", "--out", "{tmp}/r.yaml"],
        ["export", "--format", "ros", "--calib", "{tmp}/nope.yaml", "--out", "{tmp}/o"],
    ],
)
def test_bad_input_gives_one_line_and_exit_1(tmp_path, capsys, argv_tail) -> None:
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv_tail]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error" in err and "Traceback" not in err


def test_kalibr_export_refuses_k3(tmp_path, capsys) -> None:
    K = np.array([[350.0, 0, 320], [0, 350, 240], [0, 0, 1]])
    cam = Camera(K=K, dist=np.array([-0.3, 0.1, 0, 0, -0.02]), image_size=(640, 480))
    p = tmp_path / "rig.yaml"
    StereoRig(left=cam, right=cam, R=np.eye(3), T=np.array([-60.0, 0, 0])).save(p)
    argv = ["export", "--format", "kalibr", "--calib", str(p), "--out", str(tmp_path / "k")]
    assert main(argv) == 1
    assert "k3" in capsys.readouterr().err
    assert main([*argv, "--lossy"]) == 0
