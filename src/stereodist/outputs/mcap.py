"""MCAP recording of a live run: every frame pair and every measurement message.

The file opens in Foxglove (and any MCAP reader). Channels, all with ``json`` message
encoding and ``jsonschema`` schemas (Foxglove decodes JSON messages against a JSON
schema; ``bytes`` fields are base64 strings):

============================  ==========================  ===================================
topic                         schema                      content
============================  ==========================  ===================================
``/stereodist/left/image``    ``foxglove.CompressedImage``  left image, JPEG (default) or PNG
``/stereodist/right/image``   ``foxglove.CompressedImage``  right image
``/stereodist/pair``          ``stereodist.frame_pair/1``   index, exact float timestamps,
                                                            image format, source digests,
                                                            sim truth (if any), meta
``/stereodist/event``         ``stereodist.event/1``        a camera lost (``SideLostError``,
                                                            ``StreamLostError``) at an index
``/stereodist/measurement``   ``stereodist.measurement/1``  every published message
============================  ==========================  ===================================

Metadata: ``stereodist.recording`` (version, image format), ``stereodist.source`` (the
source's properties) and ``stereodist.rig`` (``{"yaml": ...}``: the rig the run measured
with, as the text of its rig file, so a replay measures with the same rig without
``--calib``; :func:`stereodist.sources.mcap.recording_rig` reads it back).

Crash safety: messages go into compressed chunks of at most ``chunk_size`` bytes, and
the chunk in progress is written and flushed to the OS at least every ``flush_s``
seconds (default 0.5 s). A run killed without warning (SIGKILL, power cut: the OS has
the data unless the machine itself stops) loses at most the last ``flush_s`` seconds;
the file then has no summary and no footer, and
:func:`stereodist.sources.mcap.iter_records` reads it in
recovery mode (record by record from the start, up to the last complete chunk).
SIGTERM and Ctrl-C close the recorder normally (``stereodist live``).

Per pair the writer emits left image, right image, then the pair record, all with
``log_time`` = the left capture time in ns; replay (``stereodist.sources.mcap``) reads in
file order and rebuilds the same :class:`~stereodist.sources.base.FramePair` objects:
same index, same float timestamps, same truth; images bit-identical to the originals
with ``image_format="png"``, and to ``cv2.imdecode`` of the recorded JPEG (the same bytes
each time) with ``"jpeg"``. A live run whose measurements must replay exactly should be
recorded in PNG, or measured on the decoded JPEG.

SYNOPSIS
    >>> from stereodist.outputs.mcap import McapRecorder
    >>> with McapRecorder("run.mcap") as rec:                # doctest: +SKIP
    ...     rec.record(pair)            # a FramePair
    ...     rec.publish(message)        # a measurement message dict
"""

from __future__ import annotations

import base64
import json
import threading
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import cv2
from mcap.writer import CompressionType, Writer

import stereodist
from stereodist.errors import InputError, StreamLostError
from stereodist.outputs.base import PublisherBase
from stereodist.outputs.schema import (
    FRAME_PAIR_SCHEMA,
    FRAME_PAIR_SCHEMA_NAME,
    MEASUREMENT_SCHEMA,
    SCHEMA_NAME,
    to_json,
)
from stereodist.sources.mcap import (
    EVENT_SCHEMA_NAME,
    RIG_METADATA,
    TOPIC_EVENT,
    TOPIC_LEFT,
    TOPIC_MEASUREMENT,
    TOPIC_PAIR,
    TOPIC_RIGHT,
)

if TYPE_CHECKING:
    from stereodist.rig import StereoRig
    from stereodist.sources.base import FramePair


#: Foxglove's CompressedImage, JSON-schema form (bytes as base64).
COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}

EVENT_SCHEMA: dict[str, Any] = {
    "title": EVENT_SCHEMA_NAME,
    "type": "object",
    "required": ["schema", "kind", "index", "message"],
    "properties": {
        "schema": {"const": EVENT_SCHEMA_NAME},
        "kind": {"enum": ["side_lost", "stream_lost"]},
        "side": {"enum": ["left", "right", None]},
        "index": {"type": "integer"},
        "message": {"type": "string"},
    },
}


def _ns(t_s: float) -> int:
    return max(0, round(t_s * 1e9))


def encode_image(image: Any, fmt: str, *, jpeg_quality: int = 90) -> bytes:
    """Encode a BGR image as JPEG or PNG bytes."""
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    elif fmt == "png":
        ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        raise InputError(f"image format must be 'jpeg' or 'png', got {fmt!r}")
    if not ok:
        raise InputError(f"cannot encode a {getattr(image, 'shape', '?')} image as {fmt}")
    return buf.tobytes()


class McapRecorder(PublisherBase):
    """Record frame pairs and measurement messages to an MCAP file.

    ARGUMENTS
        path: (path)
            The ``.mcap`` file (created / truncated).
        image_format: ({"jpeg", "png"})
            JPEG (small, lossy) or PNG (lossless, ~5x larger, slower to encode).
        jpeg_quality: (int)
            1-100.
        source_properties: (dict, optional)
            Stored as MCAP metadata ``stereodist.source``.
        rig: (StereoRig, optional)
            The rig the run measures with, stored as metadata ``stereodist.rig`` (the text
            of its rig file): a replay then needs no ``--calib``.
        exclusive: (bool)
            Create the file only if it does not exist (``open(path, "xb")``); default:
            create or truncate.
        chunk_size: (int)
            Bytes of (uncompressed) messages per chunk before it is written.
        flush_s: (float)
            Longest time (s, wall clock) a message waits in memory before its chunk is
            written and flushed: what a crash can lose.

    NOTES
    Thread-safe: ``record`` (capture side) and ``publish`` (measurement side) may be
    called from different threads.
    """

    records_pairs = True

    def __init__(
        self,
        path: str | Path,
        *,
        image_format: str = "jpeg",
        jpeg_quality: int = 90,
        source_properties: dict[str, Any] | None = None,
        rig: StereoRig | None = None,
        exclusive: bool = False,
        chunk_size: int = 256 * 1024,
        flush_s: float = 0.5,
    ) -> None:
        if not flush_s > 0 or chunk_size < 1:
            raise InputError(
                f"--record: need flush_s > 0 and chunk_size >= 1, got {flush_s}, {chunk_size}"
            )
        self.flush_s = float(flush_s)
        if image_format not in ("jpeg", "png"):
            raise InputError(f"--record: image format must be jpeg or png, got {image_format!r}")
        if not 1 <= jpeg_quality <= 100:
            raise InputError(f"--record: jpeg quality must be 1-100, got {jpeg_quality}")
        self.path = Path(path)
        self.image_format = image_format
        self.jpeg_quality = jpeg_quality
        rig_text = rig_file_text(rig) if rig is not None else None  # before the file exists
        try:
            self._file: IO[bytes] = open(self.path, "xb" if exclusive else "wb")
        except FileExistsError:
            raise InputError(
                f"--record {self.path}: exists (created by another process after the check)"
            ) from None
        except OSError as exc:
            raise InputError(f"--record {self.path}: cannot create ({exc.strerror})") from exc
        self._lock = threading.Lock()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, chunk_size=chunk_size)
        self._writer.start(profile="", library=f"stereodist {stereodist.__version__}")
        img = self._writer.register_schema(
            "foxglove.CompressedImage", "jsonschema", json.dumps(COMPRESSED_IMAGE_SCHEMA).encode()
        )
        pair = self._writer.register_schema(
            FRAME_PAIR_SCHEMA_NAME, "jsonschema", json.dumps(FRAME_PAIR_SCHEMA).encode()
        )
        event = self._writer.register_schema(
            EVENT_SCHEMA_NAME, "jsonschema", json.dumps(EVENT_SCHEMA).encode()
        )
        meas = self._writer.register_schema(
            SCHEMA_NAME, "jsonschema", json.dumps(MEASUREMENT_SCHEMA).encode()
        )
        self._ch = {
            TOPIC_LEFT: self._writer.register_channel(TOPIC_LEFT, "json", img),
            TOPIC_RIGHT: self._writer.register_channel(TOPIC_RIGHT, "json", img),
            TOPIC_PAIR: self._writer.register_channel(TOPIC_PAIR, "json", pair),
            TOPIC_EVENT: self._writer.register_channel(TOPIC_EVENT, "json", event),
            TOPIC_MEASUREMENT: self._writer.register_channel(TOPIC_MEASUREMENT, "json", meas),
        }
        self._writer.add_metadata(
            "stereodist.recording",
            {"version": stereodist.__version__, "image_format": image_format},
        )
        if source_properties:
            self._writer.add_metadata(
                "stereodist.source", {k: json.dumps(v) for k, v in source_properties.items()}
            )
        if rig_text is not None:
            self._writer.add_metadata(RIG_METADATA, {"yaml": rig_text})
        self._seq = 0
        self.pairs = 0
        self.messages = 0
        self._closed = False
        self._writer.flush()  # header, schemas, channels, metadata: on disk at once
        self._flushed_at = time.monotonic()

    def _add(self, topic: str, payload: str, t_ns: int) -> None:
        self._writer.add_message(
            channel_id=self._ch[topic],
            log_time=t_ns,
            publish_time=t_ns,
            data=payload.encode(),
            sequence=self._seq,
        )
        self._seq += 1
        now = time.monotonic()
        if now - self._flushed_at >= self.flush_s:
            self._writer.flush()  # the chunk in progress, to the OS (module docstring)
            self._flushed_at = now

    def record(self, pair: FramePair) -> None:
        """Record one :class:`~stereodist.sources.base.FramePair` (images + pair record)."""
        fmt = self.image_format
        left = encode_image(pair.left, fmt, jpeg_quality=self.jpeg_quality)
        right = encode_image(pair.right, fmt, jpeg_quality=self.jpeg_quality)
        t_ns = _ns(pair.t_left_s)
        record = {
            "schema": FRAME_PAIR_SCHEMA_NAME,
            "index": int(pair.index),
            "t_left_s": float(pair.t_left_s),
            "t_right_s": float(pair.t_right_s),
            "format": fmt,
            "source_left_hash": pair.left_hash,
            "source_right_hash": pair.right_hash,
            "truth": pair.truth,
            "meta": pair.meta,
        }
        images = []
        for side, data, t in (("left", left, pair.t_left_s), ("right", right, pair.t_right_s)):
            ns = _ns(t)
            images.append(
                json.dumps(
                    {
                        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
                        "frame_id": side,
                        "data": base64.b64encode(data).decode(),
                        "format": fmt,
                    }
                )
            )
        record_text = to_json(record)
        with self._lock:
            self._check_open()
            self._add(TOPIC_LEFT, images[0], t_ns)
            self._add(TOPIC_RIGHT, images[1], t_ns)
            self._add(TOPIC_PAIR, record_text, t_ns)
            self.pairs += 1

    def record_lost(self, exc: StreamLostError, *, t_s: float = 0.0) -> None:
        """Record a lost camera/stream (replay raises the same exception at that index)."""
        side = getattr(exc, "side", None)
        index = getattr(exc, "index", None)
        event = {
            "schema": EVENT_SCHEMA_NAME,
            "kind": "side_lost" if side else "stream_lost",
            "side": side,
            "index": int(index) if index is not None else -1,
            "message": str(exc),
        }
        with self._lock:
            self._check_open()
            self._add(TOPIC_EVENT, to_json(event), _ns(t_s))

    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """Record one measurement message (``log_time`` = capture time + latency)."""
        t = float(msg.get("t_capture_s") or 0.0) + float(msg.get("latency_ms") or 0.0) / 1e3
        text = to_json(msg)
        with self._lock:
            self._check_open()
            self._add(TOPIC_MEASUREMENT, text, _ns(t))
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
            self._writer.finish()
            self._file.close()


def rig_file_text(rig: StereoRig) -> str:
    """The text of ``rig``'s rig file (OpenCV YAML, as :meth:`StereoRig.save` writes it)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="stereodist-rig-") as d:
        path = Path(d) / "rig.yaml"
        rig.save(path)
        return path.read_text(encoding="utf-8")
