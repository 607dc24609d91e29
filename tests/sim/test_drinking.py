"""The drinking sequence: truth against geometry, faults as specified, the video writer."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.geometry.primitives import point_circle_distance
from stereodist.sim import Effects
from stereodist.sim.drinking import (
    HAND_BGR,
    DrinkingFault,
    DrinkingScene,
    build_state,
    drinking_jobs,
    frame_truth,
    render_drinking_frame,
    scene_indices,
    state_truth,
    write_drinking,
)
from stereodist.sim.render import render_image


@pytest.fixture(scope="module")
def scene() -> DrinkingScene:
    return DrinkingScene()


def test_truth_distance_is_mouth_to_nearest_rim_point(rig, scene):
    # The approach: the rim's near point starts 80 mm along the path from the contact
    # point and ends there (0.5 mm in front of the lower lip's inner edge, 2.1 mm
    # below the mouth centre), so the mouth-to-rim distance goes from ~80 mm to ~3 mm.
    ts = np.linspace(0.0, scene.approach_s, 9)
    d = []
    for t in ts:
        st = build_state(scene, float(t), rig=rig)
        tr = state_truth(rig, scene, st)
        c, n, r = (np.asarray(tr["rim"][k]) for k in ("centre_mm", "normal", "radius_mm"))
        mouth = np.asarray(tr["mouth"]["xyz_mm"])
        dist, q = point_circle_distance(mouth, c, n, float(r))
        assert tr["distance_mm"] == pytest.approx(dist, abs=1e-9)
        np.testing.assert_allclose(tr["nearest_rim_point_mm"], q, atol=1e-9)
        # brute force over 36000 rim points (0.01° apart: < 1e-5 mm above the minimum)
        a = np.linspace(0, 2 * np.pi, 36000, endpoint=False)[:, None]
        e1 = np.cross(n, [1.0, 0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        rim = c + r * (np.cos(a) * e1 + np.sin(a) * e2)
        brute = np.linalg.norm(rim - mouth, axis=1).min()
        assert dist <= brute + 1e-12 and brute < dist + 1e-5
        # the mouth point is the face's, moved by the head pose
        R_H, t_H = (np.asarray(tr["head_pose"][k]) for k in ("R", "t_mm"))
        np.testing.assert_allclose(mouth, R_H @ scene.face.lip_points()["mouth"] + t_H, atol=1e-9)
        d.append(dist)
    d = np.array(d)
    assert 78 < d[0] < 84 and 0 < d[-1] < 3.0
    assert np.all(np.diff(d) < 0)  # strictly closing during the approach
    # tilting 0 -> 30° toward the face: the rim normal's angle to gravity's up
    up = scene.up_L()
    st = build_state(scene, scene.approach_s, rig=rig)
    n_end = np.asarray(state_truth(rig, scene, st)["rim"]["normal"])
    ang = np.degrees(np.arccos(n_end @ up))
    # the head rotates by up to ~1.9° (head_motion_deg) and the cup follows it
    assert abs(ang - scene.tilt_end_deg) < 2.0


def test_cup_never_enters_the_face(scene):
    # Over a whole cycle the rim and the outer wall stay in front of the face surface
    # (the face frame: z into the head), closest at contact: contact_gap_mm (0.5 mm) in
    # front of the lower lip. The cup follows the head, so head motion cannot push them
    # together.
    cup = scene.cup
    r, h = cup.radius_mm, cup.height_mm
    a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 180, endpoint=False), np.linspace(0, h, 30))
    wall = np.stack([r * np.cos(a).ravel(), r * np.sin(a).ravel(), z.ravel()], axis=1)
    local = np.concatenate([cup.rim_points(720)[0], wall])
    gaps = []
    for t in np.linspace(0, scene.period_s, 60):
        R, t_ = scene.cup_pose_H(float(t))
        P = local @ R.T + t_
        sz = scene.face.surface_z(P[:, :2])
        ok = np.isfinite(sz)
        if ok.any():
            gaps.append((sz - P[:, 2])[ok].min())
    assert min(gaps) > 0.5 - 0.05  # 720 rim samples: the closest one is within 0.02 mm


def test_clean_sequence_keeps_rim_and_mouth_in_both_views(rig, scene):
    # At the start, midway and at contact: the whole rim inside both images, seen
    # (the cup comes from below, the cameras look down on it) and the mouth seen.
    for t in (0.0, 0.5 * scene.approach_s, scene.approach_s, scene.approach_s + scene.hold_s):
        tr = state_truth(rig, scene, build_state(scene, t, rig=rig))
        for side in ("left", "right"):
            assert tr["rim"][side]["outside"] == 0.0
            assert tr["rim"][side]["visible"] > 0.95
            assert tr["cup_in_view"][side] == 1.0
        assert tr["mouth"]["in_left"] and tr["mouth"]["in_right"]
        # 10-25 cm from the cameras
        assert 100 < np.linalg.norm(tr["mouth"]["xyz_mm"]) < 250
        assert 100 < np.linalg.norm(tr["rim"]["centre_mm"]) < 250


def test_hand_hides_most_of_the_rim_in_one_view(rig, scene):
    jobs = drinking_jobs(40, scene=scene, rig=rig, effects=Effects.none(), faults="hand:left:30-40")
    tr = state_truth(
        rig, scene, build_state(scene, jobs[35].t_left_s, rig=rig, index=35, faults=jobs[35].faults)
    )
    assert tr["rim"]["left"]["occluded"] > 0.6
    assert tr["rim"]["left"]["visible"] > 0.1  # "most", not all
    assert tr["rim"]["right"]["visible"] > 0.95
    st = build_state(scene, jobs[35].t_left_s, rig=rig, index=35, faults=jobs[35].faults)
    img = render_image(rig, st.scene, "left", effects=Effects.none())
    # every rim sample the truth calls occluded, 2+ px inside the hand's image, is
    # the hand's colour (no light on it: Effects.none())
    from stereodist.sim.cup import OCCLUDED, rim_truth

    rim = rim_truth(rig, st.scene)
    q = np.rint(rim.px_left[rim.state_left == OCCLUDED]).astype(int)
    hand = np.all(img == HAND_BGR, axis=2)
    inner = cv2.erode(hand.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    assert inner[q[:, 1], q[:, 0]].mean() > 0.9
    assert hand[q[:, 1], q[:, 0]].all()
    # outside the fault: no hand
    tr0 = state_truth(
        rig, scene, build_state(scene, jobs[20].t_left_s, rig=rig, index=20, faults=jobs[20].faults)
    )
    assert tr0["rim"]["left"]["visible"] > 0.95


def test_cup_leaving_one_view_is_not_drawn_there(rig, scene):
    faults = (DrinkingFault.parse("leave:right:10-30"),)
    st = build_state(scene, 20 / 30, rig=rig, index=20, faults=faults)
    tr = state_truth(rig, scene, st)
    assert tr["cup_in_view"]["right"] == 0.0 and tr["rim"]["right"]["outside"] == 1.0
    assert tr["cup_in_view"]["left"] > 0.1  # still partly seen by the other camera
    # exactly nothing of the cup in the right image: same pixels as without the cup
    no_cup = [(o, p) for o, p in st.scene if o.name != "cup"]
    a = render_image(rig, st.scene, "right", effects=Effects.none())
    b = render_image(rig, no_cup, "right", effects=Effects.none())
    assert np.array_equal(a, b)
    # ramps: half-way in at the first frames, back at the end
    shifts = [
        abs(build_state(scene, i / 30, rig=rig, index=i, faults=faults).leave_shift_mm[0])
        for i in (9, 10, 12, 20, 29, 30)
    ]
    assert shifts[0] == 0 and 0 < shifts[1] < shifts[2] < shifts[3]
    assert 0 < shifts[4] < shifts[3] and shifts[5] == 0


def test_fault_parsing_and_frame_bookkeeping():
    f = DrinkingFault.parse("drop:left:7")
    assert (f.kind, f.side, f.start, f.stop) == ("drop", "left", 7, 8)
    assert DrinkingFault.parse("freeze:right:3-5").kind == "freeze"
    assert DrinkingFault.parse("skew:12:3-5").value_ms == 12.0
    for bad in ("drop:left:3-6", "hand:up:1-2", "leave:left", "nope:1-2"):
        with pytest.raises(InputError):
            DrinkingFault.parse(bad)
    li, ri = scene_indices(6, (DrinkingFault.parse("drop:right:2"),))
    assert li == [0, 1, 2, 3, 4, 5] and ri == [0, 1, 3, 4, 5, 6]


def test_skew_truth_gives_the_right_image_its_own_time(rig, scene):
    # in memory (not in videos): the right image is rendered 40 ms later; the truth is
    # the left image's, and right_truth the scene at the right image's time
    jobs = drinking_jobs(20, scene=scene, rig=rig, faults="skew:40:10-20")
    assert jobs[9].t_right_s == jobs[9].t_left_s
    assert jobs[12].t_right_s == pytest.approx(jobs[12].t_left_s + 0.040, abs=1e-12)
    tr = frame_truth(jobs[12])
    rt = tr["right_truth"]
    assert rt["t_s"] == jobs[12].t_right_s
    later = state_truth(rig, scene, build_state(scene, jobs[12].t_right_s, rig=rig))
    assert rt["distance_mm"] == later["distance_mm"] < tr["distance_mm"]  # still closing


def test_render_is_deterministic(rig, scene):
    job = drinking_jobs(3, scene=scene, rig=rig, effects=Effects(), seed=5)[2]
    a = render_drinking_frame(job)
    b = render_drinking_frame(job)
    assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    assert json.dumps(a[2]) == json.dumps(b[2])


def _read(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    return frames


def test_write_drinking_drop_and_freeze(tmp_path, rig):
    # 5 frames per camera; the right camera drops frame 2, the left freezes on 3. A
    # fast approach (0.5 s) so consecutive frames differ (the cup moves ~4 mm); perfect
    # images, so what separates the decoded frame from a fresh render is the MJPG round
    # trip alone (q95, chroma subsampling, limited-range YUV: 1.5 DN mean measured)
    # against the frame-to-frame change (3.7 DN mean).
    scene = DrinkingScene(approach_s=0.5)
    fx = Effects.none()
    left, right, truth_path = write_drinking(
        tmp_path,
        5,
        scene=scene,
        rig=rig,
        effects=fx,
        faults="drop:right:2+freeze:left:3-4",
        seed=1,
        workers=1,
    )
    doc = json.loads(truth_path.read_text())
    assert doc["schema"] == "stereodist.sim_drinking/1" and doc["n_pairs"] == 4
    assert (tmp_path / "rig_truth.yaml").exists()
    fl, fr = _read(left), _read(right)
    assert len(fl) == 5 and len(fr) == 4  # the dropped frame is missing from its video
    frames = doc["frames"]
    assert [f["right_index"] for f in frames] == [0, 1, 3, 4, 5]
    assert [f["right_frame"] for f in frames] == ["rendered"] * 4 + [None]
    assert [f["left_frame"] for f in frames] == ["rendered"] * 3 + ["frozen", "rendered"]
    assert "right_truth" not in frames[1] and frames[2]["right_truth"]["t_s"] == 3 / 30
    assert np.array_equal(fl[3], fl[2])  # frozen: the same decoded image
    # pair 2's right image is scene frame 3 (the one after the drop), not frame 2: the
    # decoded MJPG frame is far closer to a fresh render of frame 3
    jobs = drinking_jobs(5, scene=scene, rig=rig, effects=fx, seed=1)
    from stereodist.sim.animated import frame_seed

    def right_at(k):
        st = build_state(scene, k / 30, rig=rig, index=k)
        return render_image(rig, st.scene, "right", effects=fx, seed=frame_seed(1, k))

    err3 = np.abs(fr[2].astype(float) - right_at(3)).mean()
    err2 = np.abs(fr[2].astype(float) - right_at(2)).mean()
    assert err3 < 2.0 and err2 > 2 * err3, (err2, err3)
    assert jobs[2].right_index == 2  # without the fault, no offset
    # a skew cannot be stored in videos
    with pytest.raises(InputError):
        write_drinking(tmp_path / "x", 3, faults="skew:10:0-2", workers=1)
