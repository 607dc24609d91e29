"""``stereodist measure`` through the real CLI entry point, on rendered PNG files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereodist.cli.main import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from stereodist.sim import DiscSheet, pose_facing, render_pair, seed_rig

    rig = seed_rig(variant=1)
    d = tmp_path_factory.mktemp("measure")
    rig.save(d / "rig.yaml")
    sheet = DiscSheet(np.array([[0.0, 0.0], [60.0, 0.0]]), radius_mm=4.0)
    rp = render_pair(
        rig, [(sheet, pose_facing([27.0, 5.0, 120.0], tilt_y_deg=30, anchor_obj=(30, 0)))], seed=4
    )
    cv2.imwrite(str(d / "L.png"), rp.left)
    cv2.imwrite(str(d / "R.png"), rp.right)
    blank = np.full_like(rp.left, 210)
    cv2.imwrite(str(d / "blank.png"), blank)
    cv2.imwrite(str(d / "small.png"), rp.left[:240, :320])
    t = rp.truth["discs"].points_L
    return d, float(np.linalg.norm(t[0] - t[1]))


def _run(capsys, *argv):
    code = main(["measure", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_distance(files, capsys) -> None:
    d, true = files
    code, out, _err = _run(
        capsys,
        "--calib",
        d / "rig.yaml",
        "--left",
        d / "L.png",
        "--right",
        d / "R.png",
        "--target",
        "red-circles",
        "--json",
    )
    assert code == 0
    obj = json.loads(out)  # exactly one JSON object, nothing else on stdout
    assert set(obj) == {"valid", "reason", "points", "distance_mm", "distance_sigma_mm"}
    assert obj["valid"] is True and obj["reason"] is None
    # exact rig, 30° tilted sheet at 12 cm: pixel-level errors only (measured ~0.01 mm)
    assert abs(obj["distance_mm"] - true) < 0.08
    assert 0 < obj["distance_sigma_mm"] < 0.1
    assert len(obj["points"]) == 2
    for p in obj["points"]:
        assert set(p) == {"xyz_mm", "left_px", "right_px", "disparity_px"}
        assert 100 < p["xyz_mm"][2] < 140 and p["disparity_px"] > 0


def test_human_output(files, capsys) -> None:
    d, _ = files
    code, out, _ = _run(
        capsys, "--calib", d / "rig.yaml", "--left", d / "L.png", "--right", d / "R.png"
    )
    assert code == 0 and "distance:" in out and "mm" in out


def test_no_circles_is_valid_false_exit_0(files, capsys) -> None:
    d, _ = files
    code, out, _ = _run(
        capsys,
        "--calib",
        d / "rig.yaml",
        "--left",
        d / "blank.png",
        "--right",
        d / "R.png",
        "--json",
    )
    assert code == 0
    obj = json.loads(out)
    assert obj["valid"] is False and obj["distance_mm"] is None and obj["reason"]


def test_wrong_size_and_missing_file(files, capsys) -> None:
    d, _ = files
    code, out, err = _run(
        capsys,
        "--calib",
        d / "rig.yaml",
        "--left",
        d / "small.png",
        "--right",
        d / "R.png",
        "--json",
    )
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "640x480" in err and "Traceback" not in err
    code, out, err = _run(
        capsys, "--calib", d / "rig.yaml", "--left", d / "nope.png", "--right", d / "R.png"
    )
    assert code == 2 and "not found" in err and len(err.strip().splitlines()) == 1
