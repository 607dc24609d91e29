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
    from stereodist.outputs.schema import validate

    d, true = files
    code, out, _err = _run(
        capsys,
        "--calib",
        d / "rig.yaml",
        "--left",
        d / "L.png",
        "--right",
        d / "R.png",
        "--target",  # the old spelling of --targets
        "red-circles",
        "--json",
    )
    assert code == 0
    obj = json.loads(out)  # exactly one JSON object, nothing else on stdout
    validate(obj)  # the live measurement message, stereodist.measurement/1
    assert obj["state"] == "VALID" and obj["reasons"] == []
    # exact rig, 30° tilted sheet at 12 cm: pixel-level errors only (measured ~0.01 mm)
    assert abs(obj["distance_mm"] - true) < 0.08
    assert 0 < obj["sigma_mm"] < 0.1
    assert abs(obj["distance_mm"] - true) < 4 * obj["sigma_mm"]
    assert obj["closing_speed_mm_s"] is None  # one pair, no filter: no speed
    assert [t["name"] for t in obj["targets"]] == ["red-circle-1", "red-circle-2"]
    for p in obj["targets"]:
        assert p["kind"] == "red-circles" and p["primitive"]["type"] == "point"
        assert 100 < p["xyz_mm"][2] < 140 and p["disparity_px"] > 0


def test_same_sigma_and_message_as_one_live_pair(files, capsys) -> None:
    """measure is one step of the live pipeline with the filter off: the same number."""
    import cv2

    from stereodist.live.filter import FilterConfig
    from stereodist.live.pipeline import MeasurementPipeline
    from stereodist.rig import StereoRig
    from stereodist.sources.base import FramePair

    d, _ = files
    _code, out, _ = _run(
        capsys, "--calib", d / "rig.yaml", "--left", d / "L.png", "--right", d / "R.png", "--json"
    )
    obj = json.loads(out)
    pipe = MeasurementPipeline(
        StereoRig.load(d / "rig.yaml"), "red-circles", filter=FilterConfig(enabled=False)
    )
    L, R = cv2.imread(str(d / "L.png")), cv2.imread(str(d / "R.png"))
    msg = pipe.process(FramePair(index=0, left=L, right=R, t_left_s=0.0, t_right_s=0.0))
    assert (obj["distance_mm"], obj["sigma_mm"]) == (msg["distance_mm"], msg["sigma_mm"])


def test_any_targets_marker_and_point(files, capsys) -> None:
    d, _ = files
    code, out, _ = _run(
        capsys,
        "--calib",
        d / "rig.yaml",
        "--left",
        d / "L.png",
        "--right",
        d / "R.png",
        "--targets",
        "marker:7,point:320,200",
        "--json",
    )
    obj = json.loads(out)
    # no marker in the scene: a normal outcome, INVALID with the reason, exit 0
    assert code == 0 and obj["state"] == "INVALID" and obj["distance_mm"] is None
    assert any(r.startswith("lost:marker:7") for r in obj["reasons"]), obj["reasons"]


def test_human_output(files, capsys) -> None:
    d, _ = files
    code, out, _ = _run(
        capsys, "--calib", d / "rig.yaml", "--left", d / "L.png", "--right", d / "R.png"
    )
    assert code == 0 and "distance:" in out and "mm" in out


def test_no_circles_in_one_view_is_invalid_exit_0(files, capsys) -> None:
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
    assert obj["state"] == "INVALID" and obj["distance_mm"] is None
    # blank left image, the discs in the right one: seen in one view only
    assert obj["reasons"] == [
        "one-view:red-circle-1 (right only)",
        "one-view:red-circle-2 (right only)",
    ]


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
    assert code == 1 and out == ""
    assert len(err.strip().splitlines()) == 1 and "640x480" in err and "Traceback" not in err
    code, out, err = _run(
        capsys, "--calib", d / "rig.yaml", "--left", d / "nope.png", "--right", d / "R.png"
    )
    assert code == 1 and "not found" in err and len(err.strip().splitlines()) == 1


def test_cup_rim_on_one_pair_is_first_sight_degraded(tmp_path, capsys) -> None:
    """``measure`` with ``cup-rim`` (one pair: a whole-image search, nothing tracked):
    the distance and σ are given and right (within 0.5 mm and 3σ of the exact truth
    of a rendered 40 mm cup; measured ~0.05 mm), the state DEGRADED with the single
    reason ``rim: first sight ...``: a circle found on one pair is confirmed only by a
    tracked pair (docs/cup-rim.md, "First sight"), which one pair cannot give."""
    from stereodist.geometry.primitives import point_circle_distance
    from stereodist.sim import Effects, render_pair, seed_rig
    from stereodist.sim.cup import Cup, cup_pose, rim_truth
    from stereodist.targets.cup_rim.params import FIRST_SIGHT

    rig = seed_rig()
    rig.save(tmp_path / "rig.yaml")
    scene = [(Cup(radius_mm=40.0), cup_pose((0.0, 60.0, 200.0), (0.0, -1.0, -0.6)))]
    rp = render_pair(rig, scene, effects=Effects(noise_sigma_dn=1.0, jpeg_quality=90))
    cv2.imwrite(str(tmp_path / "L.png"), rp.left)
    cv2.imwrite(str(tmp_path / "R.png"), rp.right)
    t = rim_truth(rig, scene)
    mouth = np.asarray(t.centre_L) + np.array([0.0, -20.0, -30.0])
    true, _ = point_circle_distance(mouth, t.centre_L, t.normal_L, t.radius_mm)
    code, out, _err = _run(
        capsys,
        "--calib",
        tmp_path / "rig.yaml",
        "--left",
        tmp_path / "L.png",
        "--right",
        tmp_path / "R.png",
        "--targets",
        "cup-rim,fixed:{:.3f},{:.3f},{:.3f}".format(*mouth),
        "--json",
    )
    assert code == 0
    obj = json.loads(out)
    assert obj["state"] == "DEGRADED" and obj["reasons"] == [FIRST_SIGHT], obj["reasons"]
    err = abs(obj["distance_mm"] - true)
    assert err < min(0.5, 3 * obj["sigma_mm"]), (err, obj["sigma_mm"])
