"""ROS 2 recording of a live run (``stereodist live --record F.mcap --ros2``).

An MCAP file with profile ``ros2``: every message CDR-encoded against a ``ros2msg``
schema (the concatenated message definitions ``ros2 bag record`` writes), so that
``ros2 bag play F.mcap`` (rosbag2's MCAP storage plugin), Foxglove and the ``mcap``
library's ROS 2 decoder (``mcap_ros2.decoder.DecoderFactory``) read it. Encoding uses
``mcap_ros2``'s dynamic serialiser (``mcap_ros2._dynamic.serialize_dynamic``, the one its
own ``Writer`` uses) over the ``mcap`` writer, because the ``Writer`` wrapper cannot
attach the QoS metadata ``/tf_static`` needs (transient local, so a late subscriber gets
the rig frames).

Topics:

- ``/tf_static`` (``tf2_msgs/msg/TFMessage``): the rig frames, once, at the first pair;
- ``/stereodist/left/image_raw/compressed``, ``/stereodist/right/image_raw/compressed``
  (``sensor_msgs/msg/CompressedImage``, ``jpeg`` or ``png``): every pair read from the
  source (also those the live runner dropped);
- ``/stereodist/left/camera_info``, ``/stereodist/right/camera_info``
  (``sensor_msgs/msg/CameraInfo``): with each image, same stamp;
- ``/stereodist/targets/<name>/point`` (``geometry_msgs/msg/PointStamped``): each
  measurement message in which the target was triangulated (:func:`topic_name`);
- ``/stereodist/distance`` (``stereodist_msgs/msg/Distance``): every measurement message.

Units and frames (REP 103 / REP 105): **metres** and seconds. stereodist works in
millimetres; this writer converts (``xyz_mm * 1e-3``, the right projection's ``Tx``,
the rig translation) and is the only place that does. Frames:

- ``stereodist_left_optical_frame``: the left camera = stereodist's rig frame L (x
  right, y down, z forward: the ROS optical-frame convention already). Points and the
  left image are in it.
- ``stereodist_right_optical_frame``: the right camera; its pose in the left frame is
  ``x_L = R^T x_R - R^T T`` (from ``x_R = R x_L + T``).
- ``stereodist_rig``: a REP-103 body frame at the left camera (x forward, y left, z up),
  parent of the left optical frame (the usual camera_link -> optical rotation,
  quaternion (x, y, z, w) = (-0.5, 0.5, -0.5, 0.5)). Attach it to the robot's tree.

CameraInfo comes from the rig's rectification as the ROS calibrator writes it
(:func:`stereodist.rigio.ros.rig_camera_infos`: Bouguet, uncropped): ``k`` = K, ``d`` =
the distortion (``plumb_bob``: 5 coefficients, a 4-coefficient rig padded with k3 = 0;
``rational_polynomial``: 8), ``r`` = R1 / R2, ``p`` = P1 / P2 with ``P2[0, 3] = -fx' B``
and B in metres.

Header stamps are the source's capture times (``t_capture_s``: the source clock, see
``docs/stream-schema.md``; ``time.monotonic()`` for cameras, not the epoch); log times
are the same, in ns.

``stereodist_msgs/msg/Distance`` (no standard message carries a distance with its σ
and a safety state; ``sensor_msgs/Range`` has neither) is defined by
:data:`DISTANCE_MSGDEF`, stored in the file's schema (so every reader decodes it) and
in ``docs/ros2/stereodist_msgs/msg/Distance.msg`` (build it to ``ros2 bag play`` that
topic; the other topics play with stock ROS 2 packages).

SYNOPSIS
    >>> from stereodist.outputs.ros2 import Ros2McapRecorder
    >>> with Ros2McapRecorder("run.mcap", rig) as rec:          # doctest: +SKIP
    ...     rec.record(pair)       # images + camera_info (+ /tf_static once)
    ...     rec.publish(message)   # PointStamped per target + Distance
"""

from __future__ import annotations

import json
import math
import re
import threading
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from mcap.writer import CompressionType, Writer
from mcap_ros2._dynamic import serialize_dynamic

import stereodist
from stereodist.errors import InputError, StreamLostError
from stereodist.outputs.base import PublisherBase
from stereodist.outputs.mcap import encode_image
from stereodist.rig import StereoRig

if TYPE_CHECKING:
    from stereodist.sources.base import FramePair

M_PER_MM = 1e-3
FRAME_RIG = "stereodist_rig"
FRAME_LEFT = "stereodist_left_optical_frame"
FRAME_RIGHT = "stereodist_right_optical_frame"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_IMAGE = {
    "left": "/stereodist/left/image_raw/compressed",
    "right": "/stereodist/right/image_raw/compressed",
}
TOPIC_CAMERA_INFO = {
    "left": "/stereodist/left/camera_info",
    "right": "/stereodist/right/camera_info",
}
TOPIC_DISTANCE = "/stereodist/distance"
ROS_DIST_MODELS = {5: "plumb_bob", 8: "rational_polynomial"}
#: optical frame (z forward, x right, y down) in a REP-103 body frame (x fwd, y left, z up)
Q_BODY_OPTICAL = (-0.5, 0.5, -0.5, 0.5)
STATE_CODES = {"VALID": 0, "DEGRADED": 1, "INVALID": 2}

_SEP = "=" * 80 + "\n"
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"


def _msgdef(main: str, *deps: tuple[str, str]) -> str:
    """A concatenated ROS 2 message definition (main text, then ``MSG: type`` sections)."""
    return main + "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)


_DEP_HEADER = [("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME)]

MSGDEFS: dict[str, str] = {
    "sensor_msgs/msg/CompressedImage": _msgdef(
        "std_msgs/Header header\nstring format\nuint8[] data\n", *_DEP_HEADER
    ),
    "sensor_msgs/msg/CameraInfo": _msgdef(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
        *_DEP_HEADER,
        (
            "sensor_msgs/RegionOfInterest",
            "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
        ),
    ),
    "geometry_msgs/msg/PointStamped": _msgdef(
        "std_msgs/Header header\ngeometry_msgs/Point point\n",
        *_DEP_HEADER,
        ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    ),
    "tf2_msgs/msg/TFMessage": _msgdef(
        "geometry_msgs/TransformStamped[] transforms\n",
        (
            "geometry_msgs/TransformStamped",
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
        ),
        *_DEP_HEADER,
        (
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
        ),
        ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
        ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"),
    ),
}

#: ``stereodist_msgs/msg/Distance`` (also docs/ros2/stereodist_msgs/msg/Distance.msg).
DISTANCE_MSG = """\
# The distance between stereodist's two targets, with its 1-sigma uncertainty and the
# safety state (stereodist.measurement/1, docs/stream-schema.md), in ROS units (m, s).
# header.stamp: capture time of the pair (source clock); header.frame_id: the frame of
# the targets' points (stereodist_left_optical_frame).
std_msgs/Header header
uint8 VALID=0
uint8 DEGRADED=1
uint8 INVALID=2
uint8 state             # VALID: use distance; DEGRADED: usable with care; INVALID: do not
string[] reasons        # why the state is not VALID (stable prefixes, docs/live.md)
float64 distance        # m; NaN unless measured (always NaN when INVALID)
float64 sigma           # m, 1-sigma of distance; NaN when distance is NaN
float64 closing_speed   # m/s, positive when the targets approach; NaN when unknown
float64 time_to_contact # s; NaN when unknown
string target_a         # names of the two targets (e.g. red-circle-1, marker:7)
string target_b
int64 frame             # pair index in the source (-1: a watchdog alarm before any pair)
"""
MSGDEFS["stereodist_msgs/msg/Distance"] = _msgdef(DISTANCE_MSG, *_DEP_HEADER)

#: QoS that rosbag2 records for /tf_static: keep-last 1, reliable, transient local.
TF_STATIC_QOS = (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
    "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
    "  avoid_ros_namespace_conventions: false\n"
)


def topic_name(target: str) -> str:
    """The ROS topic of a target's point: ``/stereodist/targets/<name>/point`` with
    every character a ROS name cannot hold replaced by ``_`` (``marker:7`` -> ``marker_7``,
    ``point:320,240`` -> ``point_320_240``; a leading digit gets a ``t`` prefix).

    >>> topic_name("marker:7"), topic_name("red-circle-1")
    ('/stereodist/targets/marker_7/point', '/stereodist/targets/red_circle_1/point')
    """
    name = re.sub(r"[^A-Za-z0-9_]", "_", target) or "target"
    if name[0].isdigit():
        name = "t" + name
    return f"/stereodist/targets/{name}/point"


def rotation_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix (3, 3) as a unit quaternion ``(x, y, z, w)`` with ``w >= 0``.

    >>> rotation_to_quaternion(np.eye(3))
    (0.0, 0.0, 0.0, 1.0)
    """
    m = np.asarray(R, dtype=np.float64)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    qa = np.array(q) / np.linalg.norm(q)
    if qa[3] < 0:
        qa = -qa
    return tuple(float(v) + 0.0 for v in qa)  # type: ignore[return-value]


def _stamp(t_s: float | None) -> dict[str, int]:
    ns = max(0, round((t_s or 0.0) * 1e9))
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _ns(t_s: float | None) -> int:
    return max(0, round((t_s or 0.0) * 1e9))


def camera_info_messages(rig: StereoRig) -> dict[str, dict[str, Any]]:
    """The two ``sensor_msgs/CameraInfo`` of a rig as dicts (header stamp left zero).

    ARGUMENTS
        rig: the calibrated rig; its rectification if it covers the raw image, else
            Bouguet's with alpha 0 (``rigio.ros.rig_camera_infos``).

    RETURNED VALUE
        ``{"left": {...}, "right": {...}}`` with ``k`` (9), ``d``, ``r`` (9), ``p`` (12,
        translation in metres), ``distortion_model``, ``width``, ``height``.

    RAISES
        InputError
            A distortion model ROS cannot carry (not 4, 5 or 8 coefficients).
    """
    from stereodist.rigio.ros import rig_camera_infos

    out = {}
    for side, info, frame in zip(
        ("left", "right"), rig_camera_infos(rig), (FRAME_LEFT, FRAME_RIGHT), strict=True
    ):
        cam = info.camera
        d = np.asarray(cam.dist, dtype=np.float64).ravel()
        if d.size == 4:
            d = np.concatenate([d, [0.0]])  # plumb_bob with k3 = 0: the same model
        if d.size not in ROS_DIST_MODELS:
            raise InputError(
                f"--ros2: {side} camera has {d.size} distortion coefficients; ROS "
                "CameraInfo carries 5 (plumb_bob) or 8 (rational_polynomial)"
            )
        P = np.array(info.P, dtype=np.float64)
        P[:, 3] *= M_PER_MM
        w, h = cam.image_size
        out[side] = {
            "header": {"stamp": _stamp(0.0), "frame_id": frame},
            "height": int(h),
            "width": int(w),
            "distortion_model": ROS_DIST_MODELS[d.size],
            "d": [float(v) for v in d],
            "k": [float(v) for v in np.asarray(cam.K, dtype=np.float64).ravel()],
            "r": [float(v) for v in np.asarray(info.R, dtype=np.float64).ravel()],
            "p": [float(v) for v in P.ravel()],
            "binning_x": 0,
            "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }
    return out


def rig_transforms(rig: StereoRig, t_s: float | None = 0.0) -> dict[str, Any]:
    """The ``tf2_msgs/TFMessage`` of the rig frames (see the module docstring).

    The right camera's pose in the left frame: rotation ``R^T``, translation
    ``-R^T T`` (metres).
    """
    R = np.asarray(rig.R, dtype=np.float64)
    T = np.asarray(rig.T, dtype=np.float64).ravel()
    t_right = -R.T @ T * M_PER_MM
    qx, qy, qz, qw = rotation_to_quaternion(R.T)
    bx, by, bz, bw = Q_BODY_OPTICAL
    stamp = _stamp(t_s)
    return {
        "transforms": [
            {
                "header": {"stamp": stamp, "frame_id": FRAME_RIG},
                "child_frame_id": FRAME_LEFT,
                "transform": {
                    "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "rotation": {"x": bx, "y": by, "z": bz, "w": bw},
                },
            },
            {
                "header": {"stamp": stamp, "frame_id": FRAME_LEFT},
                "child_frame_id": FRAME_RIGHT,
                "transform": {
                    "translation": {
                        "x": float(t_right[0]),
                        "y": float(t_right[1]),
                        "z": float(t_right[2]),
                    },
                    "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
                },
            },
        ]
    }


def _nan(v: Any, scale: float = 1.0) -> float:
    return float(v) * scale if v is not None else math.nan


def distance_message(msg: dict[str, Any], names: tuple[str, str]) -> dict[str, Any]:
    """The ``stereodist_msgs/Distance`` dict of one measurement message (metres)."""
    return {
        "header": {"stamp": _stamp(msg.get("t_capture_s")), "frame_id": FRAME_LEFT},
        "state": STATE_CODES[msg["state"]],
        "reasons": [str(r) for r in msg.get("reasons", [])],
        "distance": _nan(msg.get("distance_mm"), M_PER_MM),
        "sigma": _nan(msg.get("sigma_mm"), M_PER_MM),
        "closing_speed": _nan(msg.get("closing_speed_mm_s"), M_PER_MM),
        "time_to_contact": _nan(msg.get("time_to_contact_s")),
        "target_a": names[0],
        "target_b": names[1],
        "frame": int(msg.get("frame", -1)),
    }


class Ros2McapRecorder(PublisherBase):
    """Record a live run as a ROS 2 MCAP file (see the module docstring).

    ARGUMENTS
        path: (path)
            The ``.mcap`` file (created / truncated).
        rig: (StereoRig)
            The rig measured with (CameraInfo, tf).
        image_format: ({"jpeg", "png"})
            ``sensor_msgs/CompressedImage`` format.
        jpeg_quality: (int)
            1-100.
        exclusive: (bool)
            Create the file only if it does not exist (default: create or truncate).

    NOTES
    Thread-safe: ``record`` (capture thread) and ``publish`` (measurement thread).
    """

    records_pairs = True

    def __init__(
        self,
        path: str | Path,
        rig: StereoRig,
        *,
        image_format: str = "jpeg",
        jpeg_quality: int = 90,
        exclusive: bool = False,
    ) -> None:
        if image_format not in ("jpeg", "png"):
            raise InputError(f"--record: image format must be jpeg or png, got {image_format!r}")
        self.image_format = image_format
        if not 1 <= jpeg_quality <= 100:
            raise InputError(f"--record: jpeg quality must be 1-100, got {jpeg_quality}")
        self.path = Path(path)
        self.jpeg_quality = jpeg_quality
        self._camera_info = camera_info_messages(rig)  # fails before the file is created
        self._tf = rig_transforms(rig)
        try:
            self._file: IO[bytes] = open(self.path, "xb" if exclusive else "wb")
        except FileExistsError:
            raise InputError(
                f"--record {self.path}: exists (created by another process after the check)"
            ) from None
        except OSError as exc:
            raise InputError(f"--record {self.path}: cannot create ({exc.strerror})") from exc
        self._lock = threading.Lock()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=f"stereodist {stereodist.__version__}")
        self._schemas: dict[str, int] = {}
        self._encoders: dict[str, Any] = {}
        for name, text in MSGDEFS.items():
            self._schemas[name] = self._writer.register_schema(name, "ros2msg", text.encode())
            self._encoders[name] = serialize_dynamic(name, text)[name]
        self._channels: dict[str, tuple[int, str]] = {}
        self._channel(TOPIC_TF_STATIC, "tf2_msgs/msg/TFMessage", qos=TF_STATIC_QOS)
        for side in ("left", "right"):
            self._channel(TOPIC_IMAGE[side], "sensor_msgs/msg/CompressedImage")
            self._channel(TOPIC_CAMERA_INFO[side], "sensor_msgs/msg/CameraInfo")
        self._channel(TOPIC_DISTANCE, "stereodist_msgs/msg/Distance")
        self._target_topics: dict[str, str] = {}
        self._writer.add_metadata(
            "stereodist.recording", {"version": stereodist.__version__, "profile": "ros2"}
        )
        self._seq = 0
        self._tf_written = False
        self._last_t_s = 0.0
        self.pairs = 0
        self.messages = 0
        self._closed = False

    def _channel(self, topic: str, datatype: str, *, qos: str = "") -> int:
        if topic not in self._channels:
            meta = {"offered_qos_profiles": qos} if qos else {}
            cid = self._writer.register_channel(
                topic, "cdr", self._schemas[datatype], metadata=meta
            )
            self._channels[topic] = (cid, datatype)
        return self._channels[topic][0]

    def _write(self, topic: str, message: dict[str, Any], t_ns: int) -> None:
        cid, datatype = self._channels[topic]
        self._writer.add_message(
            channel_id=cid,
            log_time=t_ns,
            publish_time=t_ns,
            data=self._encoders[datatype](message),
            sequence=self._seq,
        )
        self._seq += 1

    def _tf_once(self, t_s: float) -> None:
        if not self._tf_written:
            self._tf_written = True
            tf = json.loads(json.dumps(self._tf))
            for tr in tf["transforms"]:
                tr["header"]["stamp"] = _stamp(t_s)
            self._write(TOPIC_TF_STATIC, tf, _ns(t_s))

    def record(self, pair: FramePair) -> None:
        """Both images and both CameraInfo of one pair; /tf_static on the first."""
        data = {
            side: encode_image(img, self.image_format, jpeg_quality=self.jpeg_quality)
            for side, img in (("left", pair.left), ("right", pair.right))
        }
        with self._lock:
            self._check_open()
            self._tf_once(float(pair.t_left_s))
            for side, t in (("left", pair.t_left_s), ("right", pair.t_right_s)):
                stamp = _stamp(float(t))
                frame = FRAME_LEFT if side == "left" else FRAME_RIGHT
                self._write(
                    TOPIC_IMAGE[side],
                    {
                        "header": {"stamp": stamp, "frame_id": frame},
                        "format": self.image_format,
                        "data": data[side],
                    },
                    _ns(float(t)),
                )
                info = dict(self._camera_info[side], header={"stamp": stamp, "frame_id": frame})
                self._write(TOPIC_CAMERA_INFO[side], info, _ns(float(t)))
            self.pairs += 1

    def record_lost(self, exc: StreamLostError, *, t_s: float = 0.0) -> None:
        """Nothing to write: the INVALID ``stopped:`` Distance message follows."""

    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """A PointStamped per triangulated target and the Distance of one message."""
        targets = msg.get("targets", [])
        got = [str(t["name"]) for t in targets[:2]] + ["", ""]
        names = (got[0], got[1])
        t_s = msg.get("t_capture_s")
        with self._lock:
            self._check_open()
            if t_s is None:  # a watchdog alarm: stamped with the last capture time seen
                t_s = self._last_t_s
            else:
                self._last_t_s = t_s = float(t_s)
                self._tf_once(t_s)
            t_ns = _ns(t_s)
            for t in targets:
                xyz = t.get("xyz_mm")
                if xyz is None:
                    continue
                topic = self._target_topics.get(t["name"])
                if topic is None:
                    topic = topic_name(str(t["name"]))
                    self._target_topics[t["name"]] = topic
                    self._channel(topic, "geometry_msgs/msg/PointStamped")
                x, y, z = (float(v) * M_PER_MM for v in xyz)
                self._write(
                    topic,
                    {
                        "header": {"stamp": _stamp(t_s), "frame_id": FRAME_LEFT},
                        "point": {"x": x, "y": y, "z": z},
                    },
                    t_ns,
                )
            dist = distance_message(msg, names)
            dist["header"]["stamp"] = _stamp(t_s)
            self._write(TOPIC_DISTANCE, dist, t_ns)
            self.messages += 1

    def _check_open(self) -> None:
        if self._closed:
            raise InputError(f"--record {self.path}: recorder already closed")

    def close(self) -> None:
        """Finish the file (summary, index) and close it (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._target_topics:
                self._writer.add_metadata(
                    "stereodist.ros2.targets", {k: v for k, v in self._target_topics.items()}
                )
            self._writer.finish()
            self._file.close()
