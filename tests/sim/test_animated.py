"""The animated live scene: motion, exact truth per frame, faults, and the video writer.

Rendered frames are checked against independent computations: the scene's closed-form
positions, OpenCV's own projectPoints with the true rig, OpenCV's ArUco detector, and
the red pixels of each disc.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.rigio.opencv import read_rig
from stereodist.sim import Effects, seed_rig
from stereodist.sim.animated import (
    AnimatedScene,
    Fault,
    FrameJob,
    parse_faults,
    render_frame,
    write_videos,
)

SCENE = AnimatedScene()
FPS = 30.0


@pytest.fixture(scope="module")
def rig():
    return seed_rig()


@pytest.fixture(scope="module")
def frame_far(rig):
    """Frame 0 (objects at the start distance), default effects (noise, blur, vignetting)."""
    return render_frame(FrameJob(SCENE, rig, 0, FPS, Effects(), 0))


@pytest.fixture(scope="module")
def frame_occluded(rig):
    """Frame 60 (near the stop distance) with red-circle-2 hidden from the right camera."""
    faults = parse_faults("occlude:right:red-circle-2:60-61")
    return render_frame(FrameJob(SCENE, rig, 60, FPS, Effects(), 0, faults))


def test_motion_is_a_triangle_wave_at_the_configured_speed():
    s = AnimatedScene(speed_mm_s=25.0)
    travel = s.start_distance_mm - s.stop_distance_mm
    assert s.period_s == pytest.approx(2 * travel / 25.0)
    t = np.linspace(0, 2 * s.period_s, 401)
    d = np.array([s.distance_from_goal(x) for x in t])
    assert d.max() == pytest.approx(s.start_distance_mm) and d.min() >= s.stop_distance_mm - 1e-9
    # every moving target moves at exactly the configured speed (away from turning points)
    p0, p1 = s.positions(0.5), s.positions(0.6)
    for name in ("red-circle-1", "red-circle-2", "marker:7"):
        assert np.linalg.norm(p1[name] - p0[name]) == pytest.approx(25.0 * 0.1, rel=1e-9)
        # toward the goal (the mouth), which does not move
        g = np.asarray(s.goal_mm)
        assert np.linalg.norm(p1[name] - g) < np.linalg.norm(p0[name] - g)
    np.testing.assert_array_equal(p0["mouth"], p1["mouth"])


def test_truth_matches_independent_geometry(rig, frame_far):
    _, _, truth = frame_far
    pos = SCENE.positions(0.0)
    for name in SCENE.names:
        t = truth["targets"][name]
        # the renderer's truth is the closed-form position (float rounding only)
        np.testing.assert_allclose(t["xyz_mm"], pos[name], atol=1e-9)
        X = np.asarray(t["xyz_mm"], np.float64).reshape(1, 3)
        rvec, _ = cv2.Rodrigues(rig.R)
        pl, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), rig.left.K, rig.left.dist)
        pr, _ = cv2.projectPoints(X, rvec, rig.T.reshape(3, 1), rig.right.K, rig.right.dist)
        # exact distorted projections: agree with OpenCV to numerical precision
        np.testing.assert_allclose(t["left_px"], pl.reshape(2), atol=1e-6)
        np.testing.assert_allclose(t["right_px"], pr.reshape(2), atol=1e-6)
        assert t["in_left"] and t["in_right"]
    a, b = pos["red-circle-1"], pos["red-circle-2"]
    assert truth["distance_mm"] == pytest.approx(float(np.linalg.norm(a - b)), abs=1e-9)
    assert len(truth["distances_mm"]) == 6  # every pair of the 4 targets
    assert truth["t_left_s"] == truth["t_right_s"] == 0.0 and truth["faults"] == []


def test_marker_is_aruco_4x4_50_id_7_at_the_true_corners(frame_far):
    left, right, truth = frame_far
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
        cv2.aruco.DetectorParameters(),
    )
    for img, key in ((left, "corners_left_px"), (right, "corners_right_px")):
        corners, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
        assert ids is not None and ids.ravel().tolist() == [7]
        found = np.asarray(corners[0]).reshape(4, 2)
        # default detector (no subpixel refinement) on a noisy, blurred ~40 px marker:
        # corners land within 1.5 px of the exact projection
        np.testing.assert_allclose(found, truth["marker"][key], atol=1.5)


def _red_centroid(img: np.ndarray, near: list[float], r: int = 25) -> tuple[np.ndarray, int]:
    x, y = (round(v) for v in near)
    roi = img[y - r : y + r, x - r : x + r].astype(int)
    red = (roi[..., 2] > 120) & (roi[..., 2] - roi[..., 1] > 60)
    ys, xs = np.nonzero(red)
    return np.array([xs.mean() + x - r, ys.mean() + y - r]), int(red.sum())


def test_red_discs_are_where_the_truth_says(frame_far):
    left, right, truth = frame_far
    for name in ("red-circle-1", "red-circle-2"):
        for img, key in ((left, "left_px"), (right, "right_px")):
            c, n = _red_centroid(img, truth["targets"][name][key])
            assert n > 50  # a disc of radius ~7 px
            # the centroid of a thresholded, distorted ellipse is not the projected centre;
            # 0.5 px bounds that bias at this size
            np.testing.assert_allclose(c, truth["targets"][name][key], atol=0.5)


def test_occlusion_hides_one_target_in_one_view_only(frame_occluded):
    left, right, truth = frame_occluded
    t = truth["targets"]
    assert t["red-circle-2"]["in_left"] and not t["red-circle-2"]["in_right"]
    for name in ("red-circle-1", "marker:7", "mouth"):
        assert t[name]["in_left"] and t[name]["in_right"], name
    _, n_left = _red_centroid(left, t["red-circle-2"]["left_px"])
    assert n_left > 50  # still red in the left image
    x, y = (round(v) for v in t["red-circle-2"]["right_px"])
    roi = right[y - 8 : y + 9, x - 8 : x + 9].astype(int)
    assert not ((roi[..., 2] > 120) & (roi[..., 2] - roi[..., 1] > 60)).any()
    assert truth["faults"][0]["kind"] == "occlude"


def test_skew_renders_the_right_view_later(rig):
    faults = parse_faults("skew:300:5-6")
    job = FrameJob(SCENE, rig, 5, FPS, Effects.none(), 0, faults)
    assert job.t_right_s == pytest.approx(job.t_left_s + 0.3)
    _left, right, truth = render_frame(job)
    assert truth["t_right_s"] == pytest.approx(5 / FPS + 0.3)
    # the right image shows the scene 0.3 s later: red-circle-1 moved 6 mm toward the goal
    later = SCENE.positions(job.t_right_s)["red-circle-1"]
    X = (rig.R @ later + rig.T).reshape(1, 3)
    expect, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), rig.right.K, rig.right.dist)
    c, _ = _red_centroid(right, truth["targets"]["red-circle-1"]["right_px"])
    assert np.linalg.norm(c - expect.reshape(2)) < 0.5
    assert np.linalg.norm(c - np.asarray(truth["targets"]["red-circle-1"]["right_px"])) > 2.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("skew:abc:1-2", "value_ms='abc' is not a number"),
        ("freeze:middle:1-2", r"side='middle' is not one of left, right"),
        ("freeze:left:5-3", r"stop='3' is out of range \(> 5\)"),
        ("wobble:left:1-2", "expected skew"),
        ("occlude:left:1-2", "expected skew"),
    ],
)
def test_bad_faults(text, match):
    with pytest.raises(InputError, match=match):
        Fault.parse(text)


def test_scene_validation():
    with pytest.raises(InputError, match="speed_mm_s"):
        AnimatedScene(speed_mm_s=0.0)
    with pytest.raises(InputError, match="stop_distance_mm"):
        AnimatedScene(start_distance_mm=30.0, stop_distance_mm=40.0)


def test_write_videos_freeze_and_early_end(tmp_path, rig):
    left, right, truth_path = write_videos(
        tmp_path, 4, faults="freeze:left:2-3+stop:right:3-", effects=Effects(), workers=2
    )
    doc = json.loads(truth_path.read_text())
    assert doc["schema"] == "stereodist.sim_animation/1" and doc["n_frames"] == 4
    assert [(f["left_frame"], f["right_frame"]) for f in doc["frames"]] == [
        ("rendered", "rendered"),
        ("rendered", "rendered"),
        ("frozen", "rendered"),
        ("rendered", None),
    ]
    frames = {}
    for side, path in (("left", left), ("right", right)):
        cap = cv2.VideoCapture(str(path))
        frames[side] = []
        while True:
            ok, f = cap.read()
            if not ok:
                break
            frames[side].append(f)
    assert len(frames["left"]) == 4 and len(frames["right"]) == 3  # the right video ends early
    # the frozen frame is the same image encoded again: identical decode
    np.testing.assert_array_equal(frames["left"][2], frames["left"][1])
    assert not np.array_equal(frames["left"][3], frames["left"][2])
    back = read_rig(tmp_path / doc["rig"])
    np.testing.assert_allclose(back.T, rig.T)
    np.testing.assert_allclose(back.left.K, rig.left.K)


def test_write_videos_refuses_what_a_video_cannot_hold(tmp_path):
    with pytest.raises(InputError, match="skew"):
        write_videos(tmp_path, 3, faults="skew:20:0-2")
    with pytest.raises(InputError, match="empty right video"):
        write_videos(tmp_path, 3, faults="stop:right:0-")
    with pytest.raises(InputError, match="must run to the end"):
        write_videos(tmp_path, 5, faults="stop:left:1-2")
