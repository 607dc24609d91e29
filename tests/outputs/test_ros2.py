"""``--record F.mcap --ros2``: read back with the MCAP library's ROS 2 decoder."""

from __future__ import annotations

import json
import math
from collections import defaultdict

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from stereodist.outputs import ros2
from stereodist.rig import StereoRig
from stereodist.rigio.ros import rig_camera_infos


@pytest.fixture(scope="module")
def ros2_run(marker_clip, tmp_path_factory):
    """One CLI run writing JSON lines and a ROS 2 recording (PNG images) of the clip."""
    from stereodist.cli.main import main

    d = tmp_path_factory.mktemp("ros2_run")
    out, rec = d / "out.jsonl", d / "run.mcap"
    rc = main(
        [
            "live",
            "--source",
            marker_clip.source,
            "--calib",
            str(marker_clip.rig_path),
            "--targets",
            marker_clip.targets,
            "--json-lines",
            str(out),
            "--record",
            str(rec),
            "--ros2",
            "--record-format",
            "png",
            "--quiet",
        ]
    )
    assert rc == 0
    msgs = [json.loads(line) for line in out.read_text().splitlines()]
    decoded = defaultdict(list)
    with open(rec, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, ros_msg in reader.iter_decoded_messages(log_time_order=False):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            decoded[channel.topic].append((schema.name, message, ros_msg))
    return msgs, decoded, StereoRig.load(marker_clip.rig_path), rec


def test_every_message_decodes_with_its_ros2_type(ros2_run, marker_clip):
    msgs, decoded, _, _ = ros2_run
    n = len(marker_clip.frames)
    assert len(msgs) == n
    types = {topic: {s for s, _, _ in v} for topic, v in decoded.items()}
    assert types == {
        "/tf_static": {"tf2_msgs/msg/TFMessage"},
        "/stereodist/left/image_raw/compressed": {"sensor_msgs/msg/CompressedImage"},
        "/stereodist/right/image_raw/compressed": {"sensor_msgs/msg/CompressedImage"},
        "/stereodist/left/camera_info": {"sensor_msgs/msg/CameraInfo"},
        "/stereodist/right/camera_info": {"sensor_msgs/msg/CameraInfo"},
        "/stereodist/targets/marker_3/point": {"geometry_msgs/msg/PointStamped"},
        "/stereodist/targets/marker_7/point": {"geometry_msgs/msg/PointStamped"},
        "/stereodist/distance": {"stereodist_msgs/msg/Distance"},
    }
    assert len(decoded["/tf_static"]) == 1
    for side in ("left", "right"):
        images = decoded[f"/stereodist/{side}/image_raw/compressed"]
        assert len(images) == len(decoded[f"/stereodist/{side}/camera_info"]) == n
        for k, (_, _, img) in enumerate(images):  # PNG: bit-identical to the source frames
            assert img.format == "png"
            frame = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
            assert np.array_equal(frame, marker_clip.frames[k][0 if side == "left" else 1])


def test_camera_info_is_the_rig_in_ros_units(ros2_run):
    _, decoded, rig, _ = ros2_run
    infos = dict(zip(("left", "right"), rig_camera_infos(rig), strict=True))
    for side, cam in (("left", rig.left), ("right", rig.right)):
        for _, _, ci in decoded[f"/stereodist/{side}/camera_info"]:
            assert (ci.width, ci.height) == cam.image_size
            assert ci.distortion_model == "plumb_bob" and len(ci.d) == 5
            np.testing.assert_array_equal(np.reshape(ci.k, (3, 3)), cam.K)
            np.testing.assert_array_equal(ci.d, np.ravel(cam.dist))
            np.testing.assert_array_equal(np.reshape(ci.r, (3, 3)), infos[side].R)
            P = np.reshape(ci.p, (3, 4))
            np.testing.assert_array_equal(P[:, :3], infos[side].P[:, :3])
            np.testing.assert_allclose(P[:, 3], infos[side].P[:, 3] * 1e-3, rtol=1e-15)
            assert ci.header.frame_id == (ros2.FRAME_LEFT if side == "left" else ros2.FRAME_RIGHT)
    # independent of the conversion code: ROS's Tx = -fx' * B with B in metres
    P2 = np.reshape(decoded["/stereodist/right/camera_info"][0][2].p, (3, 4))
    assert -P2[0, 3] / P2[0, 0] == pytest.approx(rig.baseline_mm * 1e-3, rel=1e-9)


def test_points_and_distance_equal_the_json_lines_stream(ros2_run):
    msgs, decoded, _, _ = ros2_run
    by_stamp = defaultdict(dict)
    for topic, name in (
        ("/stereodist/targets/marker_3/point", "marker:3"),
        ("/stereodist/targets/marker_7/point", "marker:7"),
    ):
        for _, _, ps in decoded[topic]:
            t = ps.header.stamp.sec + ps.header.stamp.nanosec * 1e-9
            assert ps.header.frame_id == ros2.FRAME_LEFT
            by_stamp[round(t, 6)][name] = (ps.point.x, ps.point.y, ps.point.z)
    dist = [m for _, _, m in decoded["/stereodist/distance"]]
    assert [d.frame for d in dist] == [m["frame"] for m in msgs]
    n_points = 0
    for m, d in zip(msgs, dist, strict=True):
        for t in m["targets"]:
            if t["xyz_mm"] is None:
                continue
            got = by_stamp[round(m["t_capture_s"], 6)][t["name"]]
            # metres on the ROS side: x_m * 1000 is the stream's mm to rounding (1e-12)
            np.testing.assert_allclose(np.array(got) * 1e3, t["xyz_mm"], rtol=1e-12)
            n_points += 1
        assert d.state == ros2.STATE_CODES[m["state"]] and list(d.reasons) == m["reasons"]
        if m["distance_mm"] is None:
            assert math.isnan(d.distance) and math.isnan(d.sigma)
        else:
            assert d.distance * 1e3 == pytest.approx(m["distance_mm"], rel=1e-12)
            assert d.sigma * 1e3 == pytest.approx(m["sigma_mm"], rel=1e-12)
        assert (d.target_a, d.target_b) == ("marker:3", "marker:7")
    assert n_points == 2 * len(msgs)  # both markers seen on every pair of this clip
    assert sum(m["state"] == "VALID" for m in msgs) >= len(msgs) - 1


def test_tf_maps_right_camera_points_into_the_left_frame(ros2_run):
    """Applying the recorded transform to points in the right camera frame gives
    ``x_L = R^T (x_R - T)`` (the rig's own extrinsics), in metres."""
    _, decoded, rig, _ = ros2_run
    tf = {t.child_frame_id: t for t in decoded["/tf_static"][0][2].transforms}
    right = tf[ros2.FRAME_RIGHT]
    assert right.header.frame_id == ros2.FRAME_LEFT
    q = right.transform.rotation
    Rq = _quat_matrix(q.x, q.y, q.z, q.w)
    t = right.transform.translation
    x_r = np.random.default_rng(0).uniform(-200, 200, (20, 3))  # mm, right frame
    x_l = (Rq @ (x_r * 1e-3).T).T + np.array([t.x, t.y, t.z])
    np.testing.assert_allclose(x_l * 1e3, (rig.R.T @ (x_r - rig.T).T).T, atol=1e-9)
    # the optical frame in the REP-103 body frame: optical z (forward) is body x,
    # optical x (right) is body -y, optical y (down) is body -z
    body = tf[ros2.FRAME_LEFT]
    assert body.header.frame_id == ros2.FRAME_RIG
    b = body.transform.rotation
    Rb = _quat_matrix(b.x, b.y, b.z, b.w)
    np.testing.assert_allclose(Rb @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(Rb @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(Rb @ [0, 1, 0], [0, 0, -1], atol=1e-12)


def test_tf_static_is_transient_local(ros2_run):
    rec = ros2_run[3]
    with open(rec, "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
    qos = {c.topic: c.metadata.get("offered_qos_profiles", "") for c in channels}
    assert "durability: 1" in qos["/tf_static"]  # 1 = transient local (rosbag2's QoS YAML)


def _quat_matrix(x, y, z, w):
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.mark.parametrize("seed", range(5))
def test_quaternion_round_trip(seed):
    R, _ = cv2.Rodrigues(np.random.default_rng(seed).uniform(-3, 3, 3))
    q = ros2.rotation_to_quaternion(R)
    assert q[3] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(_quat_matrix(*q), R, atol=1e-12)


def test_ros2_needs_record(capsys):
    from stereodist.cli.main import main

    assert main(["live", "--source", "sim:n_frames=1", "--ros2", "--quiet"]) == 1
    assert "--ros2 needs --record" in capsys.readouterr().err


def test_distortion_models(marker_clip):
    """4 coefficients: plumb_bob with k3 = 0; 8: rational_polynomial; 14: refused."""
    from stereodist.errors import InputError
    from stereodist.rig import Camera

    rig = marker_clip.rig

    def with_dist(d):
        cam = Camera(K=rig.left.K, dist=d, image_size=rig.left.image_size)
        return rig.replace(left=cam, right=cam, rectification=None)

    four = ros2.camera_info_messages(with_dist(np.array([-0.3, 0.1, 1e-4, -2e-4])))
    assert four["left"]["distortion_model"] == "plumb_bob"
    assert four["left"]["d"] == [-0.3, 0.1, 1e-4, -2e-4, 0.0]
    eight = ros2.camera_info_messages(with_dist(np.arange(1, 9) * 1e-3))
    assert eight["right"]["distortion_model"] == "rational_polynomial"
    assert eight["right"]["d"] == pytest.approx(np.arange(1, 9) * 1e-3, abs=0)
    with pytest.raises(InputError, match="14 distortion coefficients"):
        ros2.camera_info_messages(with_dist(np.zeros(14)))


def test_the_documented_msg_file_is_the_recorded_definition():
    from pathlib import Path

    doc = Path(__file__).parents[2] / "docs/ros2/stereodist_msgs/msg/Distance.msg"
    assert doc.read_text() == ros2.DISTANCE_MSG
