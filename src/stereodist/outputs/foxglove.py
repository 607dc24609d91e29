"""Foxglove live view (``stereodist live ... --foxglove HOST:PORT``).

A Foxglove WebSocket server (the ``foxglove-sdk`` package, MIT; subprotocol
``foxglove.sdk.v1``) with these channels:

======================================  =========================  ========================
topic                                   schema (encoding)          content
======================================  =========================  ========================
``/stereodist/measurement``             ``stereodist.measurement/1``  every message, the same
                                        (json)                     JSON text as JSON lines
``/stereodist/safety``                  ``stereodist.safety/1``    state, level 0/1/2, reasons
                                        (json)                     and one line of text
``/stereodist/distance``                ``stereodist.distance/1``  distance and distance
                                        (json)                     ± 2σ (the plot's band), mm
``/stereodist/mouth``                   ``stereodist.mouth/1``     the mouth's inner-lip gap
                                        (json)                     ± 2σ, mm, and its state
                                                                   (open 1 / closed 0), when
                                                                   the message carries them
``/stereodist/scene``                   ``foxglove.SceneUpdate``   targets as spheres, a
                                                                   circle primitive as a
                                                                   ring, the distance as a
                                                                   line with its ± as text
``/tf``                                 ``foxglove.FrameTransforms`` the rig frames, 1 Hz
``/stereodist/left/image``,             ``foxglove.CompressedImage`` JPEG, at most
``/stereodist/right/image``                                        ``image_fps`` and
                                                                   ``image_max_width`` px
``/stereodist/left/annotations``,       ``foxglove.ImageAnnotations`` the targets on the
``/stereodist/right/annotations``                                  sent images
``/stereodist/left/calibration``,       ``foxglove.CameraCalibration`` the cameras, scaled to
``/stereodist/right/calibration``                                  the sent image size
======================================  =========================  ========================

The 3D scene is in metres (Foxglove and ROS convention; stereodist's millimetres are
converted here), in the frames of :mod:`stereodist.outputs.ros2` (left optical frame =
stereodist's frame L, right optical frame, a REP-103 body frame ``stereodist_rig``).
Foxglove timestamps are the wall clock at publishing (``t_capture_s`` stays in the
measurement message).

``docs/foxglove/stereodist-layout.json`` (:func:`layout`) opens everything in one
import: both images with the target overlays, the 3D scene, a plot of the distance with
its ±2σ band over the last 10 s, and the safety state as a coloured indicator.

Cost on the measurement thread: the JSON channels and the scene are logged in
``publish`` (tens of µs; nothing is built for a channel nobody subscribed to); images
are encoded by a worker thread from a one-place mailbox (the latest pair), so encoding
can fall behind without slowing the loop. The SDK keeps a bounded queue per client
(``message_backlog_size``, here 64 messages) and drops the oldest message for a slow
client.

Security: bound to a loopback address the SDK server listens directly. Bound to
another address, the SDK server listens on 127.0.0.1 (a free port) and a relay
(:class:`~stereodist.outputs.guard.GuardedServer`) on ``HOST:PORT`` admits only clients
presenting the token (``ws://HOST:PORT/?token=...``; HTTP 401 otherwise), rate-limits
each client address, negotiates the same subprotocol, and forwards with a bounded
per-client queue that drops the oldest data frames (control frames are never dropped;
a client 256 control frames behind is disconnected).

SYNOPSIS
    >>> with FoxglovePublisher("127.0.0.1", 0, rig) as fox:      # doctest: +SKIP
    ...     print(fox.url)                                      # ws://127.0.0.1:PORT
    ...     fox.publish(message, pair=pair)
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from stereodist.errors import InputError
from stereodist.geometry.plane_kernels import plane_basis_k
from stereodist.outputs.base import Latest, PublisherBase, image_limits, rate_limited_loop
from stereodist.outputs.guard import GuardedServer, RateLimiter, server_token
from stereodist.outputs.net import is_loopback
from stereodist.outputs.ros2 import (
    FRAME_LEFT,
    FRAME_RIG,
    FRAME_RIGHT,
    M_PER_MM,
    Q_BODY_OPTICAL,
    rotation_to_quaternion,
)
from stereodist.outputs.schema import MEASUREMENT_SCHEMA, to_json
from stereodist.rig import StereoRig

if TYPE_CHECKING:
    from stereodist.sources.base import FramePair

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
TOPIC_MEASUREMENT = "/stereodist/measurement"
TOPIC_SAFETY = "/stereodist/safety"
TOPIC_DISTANCE = "/stereodist/distance"
TOPIC_MOUTH = "/stereodist/mouth"
TOPIC_SCENE = "/stereodist/scene"
TOPIC_TF = "/tf"
TOPIC_IMAGE = {"left": "/stereodist/left/image", "right": "/stereodist/right/image"}
TOPIC_ANNOTATIONS = {
    "left": "/stereodist/left/annotations",
    "right": "/stereodist/right/annotations",
}
TOPIC_CALIBRATION = {
    "left": "/stereodist/left/calibration",
    "right": "/stereodist/right/calibration",
}
LEVELS = {"VALID": 0, "DEGRADED": 1, "INVALID": 2}
#: state colours (r, g, b) in 0-1, the same as the dashboard's banner
COLOURS = {
    "VALID": (0.16, 0.65, 0.27),
    "DEGRADED": (0.96, 0.62, 0.04),
    "INVALID": (0.86, 0.15, 0.15),
}
HEX = {k: "#{:02x}{:02x}{:02x}".format(*(round(255 * c) for c in v)) for k, v in COLOURS.items()}

SAFETY_SCHEMA: dict[str, Any] = {
    "title": "stereodist.safety/1",
    "type": "object",
    "properties": {
        "frame": {"type": "integer"},
        "state": {"enum": list(LEVELS)},
        "level": {"type": "integer", "description": "0 VALID, 1 DEGRADED, 2 INVALID"},
        "reasons": {"type": "array", "items": {"type": "string"}},
        "text": {"type": "string"},
    },
}
DISTANCE_SCHEMA: dict[str, Any] = {
    "title": "stereodist.distance/1",
    "type": "object",
    "properties": {
        "frame": {"type": "integer"},
        "distance_mm": {"type": ["number", "null"]},
        "sigma_mm": {"type": ["number", "null"]},
        "minus_2sigma_mm": {"type": ["number", "null"]},
        "plus_2sigma_mm": {"type": ["number", "null"]},
        "state": {"enum": list(LEVELS)},
    },
}


def _fg() -> Any:
    import foxglove

    return foxglove


def ring_points(centre_mm: Any, normal: Any, radius_mm: float, n: int = 48) -> np.ndarray:
    """``n`` points (n, 3) on a 3D circle (mm): ``c + r (cos t u + sin t v)``, with
    ``u, v`` an orthonormal basis of the plane normal to ``normal``.

    >>> p = ring_points([0, 0, 100], [0, 0, 1], 10.0, n=4)
    >>> np.round(np.linalg.norm(p - [0, 0, 100], axis=1), 9).tolist()
    [10.0, 10.0, 10.0, 10.0]
    """
    c = np.asarray(centre_mm, dtype=np.float64)
    nrm = np.asarray(normal, dtype=np.float64)
    nrm = nrm / max(float(np.linalg.norm(nrm)), 1e-12)
    u, v = plane_basis_k(nrm)
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return c + float(radius_mm) * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)


def safety_message(msg: dict[str, Any]) -> dict[str, Any]:
    """The ``/stereodist/safety`` message of a measurement message."""
    reasons = [str(r) for r in msg.get("reasons", [])]
    state = str(msg["state"])
    return {
        "frame": int(msg.get("frame", -1)),
        "state": state,
        "level": LEVELS[state],
        "reasons": reasons,
        "text": state + (": " + "; ".join(reasons) if reasons else ""),
    }


def distance_message(msg: dict[str, Any]) -> dict[str, Any]:
    """The ``/stereodist/distance`` message: distance and the ±2σ band, mm (None when
    not measured)."""
    d, s = msg.get("distance_mm"), msg.get("sigma_mm")
    return {
        "frame": int(msg.get("frame", -1)),
        "distance_mm": d,
        "sigma_mm": s,
        "minus_2sigma_mm": d - 2 * s if d is not None and s is not None else None,
        "plus_2sigma_mm": d + 2 * s if d is not None and s is not None else None,
        "state": msg["state"],
    }


MOUTH_SCHEMA: dict[str, Any] = {
    "title": "stereodist.mouth/1",
    "type": "object",
    "properties": {
        "frame": {"type": "integer"},
        "mouth_open_mm": {"type": ["number", "null"]},
        "mouth_open_sigma_mm": {"type": ["number", "null"]},
        "minus_2sigma_mm": {"type": ["number", "null"]},
        "plus_2sigma_mm": {"type": ["number", "null"]},
        "mouth_state": {"enum": ["open", "closed", None]},
        "open": {"type": ["integer", "null"], "description": "1 open, 0 closed (plots)"},
    },
}


def mouth_message(msg: dict[str, Any]) -> dict[str, Any] | None:
    """The ``/stereodist/mouth`` message of a measurement message (None when the message
    has no mouth fields: no face-mouth target or check runs)."""
    if "mouth_state" not in msg:
        return None
    g, s = msg.get("mouth_open_mm"), msg.get("mouth_open_sigma_mm")
    st = msg.get("mouth_state")
    return {
        "frame": int(msg.get("frame", -1)),
        "mouth_open_mm": g,
        "mouth_open_sigma_mm": s,
        "minus_2sigma_mm": g - 2 * s if g is not None and s is not None else None,
        "plus_2sigma_mm": g + 2 * s if g is not None and s is not None else None,
        "mouth_state": st,
        "open": None if st is None else int(st == "open"),
    }


def layout() -> dict[str, Any]:
    """The Foxglove layout (``docs/foxglove/stereodist-layout.json``): left and right
    images with the target overlays, the 3D scene, the distance plot with ±2σ (last
    10 s), the safety state indicator and its reasons."""
    rules = [
        {"operator": "=", "rawValue": s, "color": HEX[s], "label": s}
        for s in ("VALID", "DEGRADED", "INVALID")
    ]

    def image(side: str) -> dict[str, Any]:
        return {
            "cameraState": {},
            "imageMode": {
                "imageTopic": TOPIC_IMAGE[side],
                "calibrationTopic": TOPIC_CALIBRATION[side],
                "annotations": {TOPIC_ANNOTATIONS[side]: {"visible": True}},
            },
        }

    series = [
        ("distance_mm", "distance (mm)", "#1f77b4", 2),
        ("plus_2sigma_mm", "+2σ", "#9ecae1", 1),
        ("minus_2sigma_mm", "−2σ", "#9ecae1", 1),
    ]
    return {
        "configById": {
            "Image!left": image("left"),
            "Image!right": image("right"),
            "3D!scene": {
                "followTf": FRAME_RIG,
                "scene": {"transforms": {"showLabel": True}},
                "topics": {TOPIC_SCENE: {"visible": True}},
                "transforms": {},
                "layers": {
                    "grid": {
                        "layerId": "foxglove.Grid",
                        "visible": True,
                        "size": 1,
                        "divisions": 20,
                    }
                },
                "cameraState": {"distance": 0.6, "targetOffset": [0.15, 0, 0], "phi": 60},
            },
            "Plot!distance": {
                "paths": [
                    {
                        "value": f"{TOPIC_DISTANCE}.{field}",
                        "enabled": True,
                        "timestampMethod": "receiveTime",
                        "label": label,
                        "color": colour,
                        "lineSize": width,
                        "showLine": True,
                    }
                    for field, label, colour, width in series
                ],
                "showXAxisLabels": True,
                "showYAxisLabels": True,
                "showLegend": True,
                "legendDisplay": "floating",
                "isSynced": True,
                "xAxisVal": "timestamp",
                "followingViewWidth": 10,
                "sidebarDimension": 240,
                "title": "distance ± 2σ (mm), last 10 s",
            },
            "Indicator!state": {
                "path": f"{TOPIC_SAFETY}.state",
                "style": "background",
                "fontSize": 36,
                "rules": rules,
                "fallbackColor": "#808080",
                "fallbackLabel": "no data",
            },
            "RawMessages!reasons": {
                "topicPath": f"{TOPIC_SAFETY}.text",
                "diffEnabled": False,
                "expansion": "all",
                "fontSize": 16,
            },
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "direction": "row",
            "first": {
                "direction": "column",
                "first": "Image!left",
                "second": "Image!right",
                "splitPercentage": 50,
            },
            "second": {
                "direction": "column",
                "first": {
                    "direction": "row",
                    "first": "Indicator!state",
                    "second": "RawMessages!reasons",
                    "splitPercentage": 40,
                },
                "second": {
                    "direction": "column",
                    "first": "Plot!distance",
                    "second": "3D!scene",
                    "splitPercentage": 45,
                },
                "splitPercentage": 18,
            },
            "splitPercentage": 45,
        },
    }


def _stamp(t_ns: int) -> Any:
    return _fg().messages.Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


class FoxglovePublisher(PublisherBase):
    """Serve the live view to Foxglove (see the module docstring).

    ARGUMENTS
        host, port: (str, int)
            Where to listen (``port=0``: a free port, see :attr:`port`).
        rig: (StereoRig)
            The rig measured with (frames, calibration).
        token: (str, optional)
            Required from clients when ``host`` is not loopback (made up when not given:
            :attr:`token`, and in :attr:`url`).
        image_fps, image_max_width, jpeg_quality
            Image rate and size limits (both cameras).
        backlog: (int)
            Per-client message queue of the SDK server (oldest dropped beyond it).

    RAISES
        InputError
            Bad limits, or the address cannot be bound.
    """

    def __init__(
        self,
        host: str,
        port: int,
        rig: StereoRig,
        *,
        token: str | None = None,
        image_fps: float = 5.0,
        image_max_width: int = 480,
        jpeg_quality: int = 70,
        backlog: int = 64,
    ) -> None:
        limits = image_limits("--foxglove", image_fps, image_max_width, jpeg_quality)
        fg = _fg()
        import foxglove.channels as fch

        self.token = server_token(host, token, what="--foxglove")
        self.rig = rig
        self.image_fps, self.image_max_width, self.jpeg_quality = limits
        self._ctx = fg.Context()
        ctx = self._ctx
        self._meas = fg.Channel(
            TOPIC_MEASUREMENT, schema=MEASUREMENT_SCHEMA, message_encoding="json", context=ctx
        )
        self._safety = fg.Channel(
            TOPIC_SAFETY, schema=SAFETY_SCHEMA, message_encoding="json", context=ctx
        )
        self._distance = fg.Channel(
            TOPIC_DISTANCE, schema=DISTANCE_SCHEMA, message_encoding="json", context=ctx
        )
        self._mouth = fg.Channel(
            TOPIC_MOUTH, schema=MOUTH_SCHEMA, message_encoding="json", context=ctx
        )
        self._scene = fch.SceneUpdateChannel(TOPIC_SCENE, context=ctx)
        self._tf = fch.FrameTransformsChannel(TOPIC_TF, context=ctx)
        self._img = {
            s: fch.CompressedImageChannel(TOPIC_IMAGE[s], context=ctx) for s in TOPIC_IMAGE
        }
        self._ann = {
            s: fch.ImageAnnotationsChannel(TOPIC_ANNOTATIONS[s], context=ctx) for s in TOPIC_IMAGE
        }
        self._cal = {
            s: fch.CameraCalibrationChannel(TOPIC_CALIBRATION[s], context=ctx) for s in TOPIC_IMAGE
        }
        direct = self.token is None and is_loopback(host)
        try:
            self._server = fg.start_server(
                name="stereodist",
                host=host if direct else "127.0.0.1",
                port=port if direct else 0,
                context=ctx,
                message_backlog_size=backlog,
            )
        except Exception as exc:  # the SDK raises its own RuntimeError kinds
            raise InputError(f"--foxglove {host}:{port}: cannot serve ({exc})") from exc
        self._relay: _Relay | None = None
        if direct:
            self.host, self.port = host, int(self._server.port)
        else:
            self._relay = _Relay(host, port, upstream_port=int(self._server.port), token=self.token)
            self.host, self.port = host, self._relay.port
        self.published = 0
        self.images_sent = 0
        self.image_errors = 0
        self.last_image_error = ""
        self._tf_t = -math.inf
        self._box = Latest()
        self._worker = threading.Thread(target=self._image_loop, name="stereodist-foxglove-img")
        self._worker.daemon = True
        self._worker.start()

    @property
    def url(self) -> str:
        """The WebSocket URL to open in Foxglove (with the token when required)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    # -- measurement thread ---------------------------------------------------------------
    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """Log the JSON channels and the scene; hand the pair to the image worker."""
        now = time.time_ns()
        if self._meas.has_sinks():
            self._meas.log(to_json(msg), log_time=now)
        if self._safety.has_sinks():
            self._safety.log(json.dumps(safety_message(msg)), log_time=now)
        if self._distance.has_sinks():
            self._distance.log(to_json(distance_message(msg)), log_time=now)
        if (
            "mouth_state" in msg
            and self._mouth.has_sinks()
            and (mouth := mouth_message(msg)) is not None  # not None: mouth_state is there
        ):
            self._mouth.log(to_json(mouth), log_time=now)
        if self._scene.has_sinks():
            self._scene.log(self._scene_update(msg, now), log_time=now)
        if now * 1e-9 - self._tf_t >= 1.0 and self._tf.has_sinks():
            self._tf_t = now * 1e-9
            self._tf.log(self._transforms(now), log_time=now)
        if pair is not None:
            self._box.put((pair, msg))
        self.published += 1

    def _transforms(self, t_ns: int) -> Any:
        m = _fg().messages
        R = np.asarray(self.rig.R, dtype=np.float64)
        t_right = -R.T @ np.asarray(self.rig.T, dtype=np.float64).ravel() * M_PER_MM
        qx, qy, qz, qw = rotation_to_quaternion(R.T)
        bx, by, bz, bw = Q_BODY_OPTICAL
        return m.FrameTransforms(
            transforms=[
                m.FrameTransform(
                    timestamp=_stamp(t_ns),
                    parent_frame_id=FRAME_RIG,
                    child_frame_id=FRAME_LEFT,
                    translation=m.Vector3(x=0.0, y=0.0, z=0.0),
                    rotation=m.Quaternion(x=bx, y=by, z=bz, w=bw),
                ),
                m.FrameTransform(
                    timestamp=_stamp(t_ns),
                    parent_frame_id=FRAME_LEFT,
                    child_frame_id=FRAME_RIGHT,
                    translation=m.Vector3(x=t_right[0], y=t_right[1], z=t_right[2]),
                    rotation=m.Quaternion(x=qx, y=qy, z=qz, w=qw),
                ),
            ]
        )

    def _scene_update(self, msg: dict[str, Any], t_ns: int) -> Any:
        m = _fg().messages
        r, g, b = COLOURS[msg["state"]]
        colour = m.Color(r=r, g=g, b=b, a=1.0)
        ident = m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        spheres, lines, texts = [], [], []
        points = []
        for t in msg.get("targets", []):
            xyz = t.get("xyz_mm")
            if xyz is None:
                continue
            p = [float(v) * M_PER_MM for v in xyz]
            points.append(p)
            spheres.append(
                m.SpherePrimitive(
                    pose=m.Pose(position=m.Vector3(x=p[0], y=p[1], z=p[2]), orientation=ident),
                    size=m.Vector3(x=0.006, y=0.006, z=0.006),
                    color=colour,
                )
            )
            texts.append(
                m.TextPrimitive(
                    pose=m.Pose(
                        position=m.Vector3(x=p[0], y=p[1] - 0.008, z=p[2]), orientation=ident
                    ),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                    text=str(t.get("name", "")),
                )
            )
            prim = t.get("primitive")
            if isinstance(prim, dict) and prim.get("type") == "circle":
                try:
                    ring = ring_points(prim["centre_mm"], prim["normal"], float(prim["radius_mm"]))
                except (KeyError, TypeError, ValueError):
                    ring = None  # a malformed primitive is not drawn, the point still is
                if ring is not None and np.all(np.isfinite(ring)):
                    lines.append(
                        m.LinePrimitive(
                            type=m.LinePrimitiveLineType.LineLoop,
                            pose=m.Pose(position=m.Vector3(), orientation=ident),
                            thickness=3.0,
                            scale_invariant=True,
                            points=[m.Point3(x=x, y=y, z=z) for x, y, z in ring * M_PER_MM],
                            color=colour,
                        )
                    )
        d, s = msg.get("distance_mm"), msg.get("sigma_mm")
        if len(points) == 2:
            lines.append(
                m.LinePrimitive(
                    type=m.LinePrimitiveLineType.LineStrip,
                    pose=m.Pose(position=m.Vector3(), orientation=ident),
                    thickness=2.0,
                    scale_invariant=True,
                    points=[m.Point3(x=p[0], y=p[1], z=p[2]) for p in points],
                    color=colour,
                )
            )
            mid = [(a + b_) / 2 for a, b_ in zip(*points, strict=True)]
            label = (
                f"{d:.1f} ± {2 * s:.1f} mm (2σ)"
                if d is not None and s is not None
                else msg["state"] + (f": {msg['reasons'][0]}" if msg.get("reasons") else "")
            )
            texts.append(
                m.TextPrimitive(
                    pose=m.Pose(
                        position=m.Vector3(x=mid[0], y=mid[1], z=mid[2]), orientation=ident
                    ),
                    billboard=True,
                    font_size=18.0,
                    scale_invariant=True,
                    color=colour,
                    text=label,
                )
            )
        entity = m.SceneEntity(
            timestamp=_stamp(t_ns),
            frame_id=FRAME_LEFT,
            id="stereodist",
            spheres=spheres,
            lines=lines,
            texts=texts,
        )
        return m.SceneUpdate(entities=[entity])

    # -- image worker ---------------------------------------------------------------------
    def _image_loop(self) -> None:
        rate_limited_loop(self._box, self.image_fps, self._send_images_counted)

    def _send_images_counted(self, item: tuple[FramePair, dict[str, Any]]) -> None:
        try:
            self._send_images(*item)
        except (cv2.error, ValueError, TypeError, RuntimeError, AttributeError) as exc:
            # the view only: counted and kept, the measurement stream does not depend on it
            self.image_errors += 1
            self.last_image_error = repr(exc)

    def _send_images(self, pair: FramePair, msg: dict[str, Any]) -> None:
        m = _fg().messages
        t_ns = time.time_ns()
        r, g, b = COLOURS[msg["state"]]
        colour = m.Color(r=r, g=g, b=b, a=1.0)
        for side, img, cam in (
            ("left", pair.left, self.rig.left),
            ("right", pair.right, self.rig.right),
        ):
            if not (self._img[side].has_sinks() or self._ann[side].has_sinks()):
                continue
            h, w = img.shape[:2]
            s = min(1.0, self.image_max_width / w)
            small = (
                img if s == 1.0 else cv2.resize(img, (round(w * s), round(h * s)), cv2.INTER_AREA)
            )
            ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if not ok:
                continue
            frame = FRAME_LEFT if side == "left" else FRAME_RIGHT
            self._img[side].log(
                m.CompressedImage(
                    timestamp=_stamp(t_ns), frame_id=frame, data=buf.tobytes(), format="jpeg"
                ),
                log_time=t_ns,
            )
            circles, texts = [], []
            for t in msg.get("targets", []):
                px = t.get(f"{side}_px")
                if px is None:
                    continue
                # stereodist pixel centres are integers; Foxglove's origin is the corner
                x, y = (px[0] + 0.5) * s, (px[1] + 0.5) * s
                pos = m.Point2(x=x, y=y)
                circles.append(
                    m.CircleAnnotation(
                        timestamp=_stamp(t_ns),
                        position=pos,
                        diameter=16.0,
                        thickness=2.0,
                        outline_color=colour,
                        fill_color=m.Color(r=r, g=g, b=b, a=0.2),
                    )
                )
                texts.append(
                    m.TextAnnotation(
                        timestamp=_stamp(t_ns),
                        position=m.Point2(x=x + 10, y=y - 10),
                        text=str(t.get("name", "")),
                        font_size=12.0,
                        text_color=m.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                        background_color=m.Color(r=0.0, g=0.0, b=0.0, a=0.5),
                    )
                )
            self._ann[side].log(m.ImageAnnotations(circles=circles, texts=texts), log_time=t_ns)
            K = np.asarray(cam.K, dtype=np.float64)
            Ks = K.copy()
            Ks[0, 0] *= s
            Ks[1, 1] *= s
            Ks[0, 1] *= s
            Ks[0, 2] = (K[0, 2] + 0.5) * s - 0.5
            Ks[1, 2] = (K[1, 2] + 0.5) * s - 0.5
            P = np.hstack([Ks, np.zeros((3, 1))])
            d = [float(v) for v in np.ravel(cam.dist)]
            self._cal[side].log(
                m.CameraCalibration(
                    timestamp=_stamp(t_ns),
                    frame_id=frame,
                    width=small.shape[1],
                    height=small.shape[0],
                    distortion_model="plumb_bob" if len(d) <= 5 else "rational_polynomial",
                    D=(d + [0.0] * 5)[:5] if len(d) <= 5 else d[:8],
                    K=[float(v) for v in Ks.ravel()],
                    R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                    P=[float(v) for v in P.ravel()],
                ),
                log_time=t_ns,
            )
        self.images_sent += 1

    def close(self) -> None:
        """Stop the worker and the server(s) (idempotent)."""
        self._box.close()
        self._worker.join(2.0)
        if self._relay is not None:
            self._relay.close()
            self._relay = None
        if self._server is not None:
            self._server.stop()
            self._server = None


class _Relay(GuardedServer):
    """Token-checking relay in front of the SDK server (non-loopback binding)."""

    what = "foxglove"
    DATA_QUEUE = 32
    CONTROL_LIMIT = 256

    def __init__(self, host: str, port: int, *, upstream_port: int, token: str | None) -> None:
        self.upstream_port = upstream_port
        super().__init__(
            host,
            port,
            token=token,
            ws_paths=("/",),
            subprotocols=SUBPROTOCOLS,
            limiter=RateLimiter(rate_per_s=2.0, burst=10),  # connection attempts per IP
            max_message_size=1 << 20,
        )

    async def handle(self, conn: Any) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        proto = conn.subprotocol or SUBPROTOCOLS[0]
        try:
            upstream = await connect(
                f"ws://127.0.0.1:{self.upstream_port}/",
                subprotocols=[proto],  # type: ignore[list-item]
                max_size=None,
                compression=None,
            )
        except OSError:
            await conn.close(1011, "upstream unavailable")
            return
        data: deque[bytes] = deque(maxlen=self.DATA_QUEUE)  # drops the oldest data frame
        control: deque[str] = deque()
        wake = asyncio.Event()

        async def down_reader() -> None:
            async for frame in upstream:
                if isinstance(frame, bytes):
                    data.append(frame)
                else:
                    control.append(frame)
                    if len(control) > self.CONTROL_LIMIT:
                        await conn.close(1008, "client too slow")
                        return
                wake.set()

        async def down_sender() -> None:
            while True:
                await wake.wait()
                wake.clear()
                while control or data:
                    await conn.send(control.popleft() if control else data.popleft())

        async def up() -> None:
            async for frame in conn:
                await upstream.send(frame)

        tasks = [asyncio.create_task(c()) for c in (down_reader, down_sender, up)]
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in tasks:
                t.cancel()
            with contextlib.suppress(ConnectionClosed, OSError):
                await upstream.close()
