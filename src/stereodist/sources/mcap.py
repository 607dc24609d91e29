"""Reading an MCAP recording (``stereodist.outputs.mcap`` writes it): the replay source.

The recording's channels and metadata names are defined here (the writer imports them),
with the readers of its records (:func:`iter_records`, :func:`recording_metadata`,
:func:`recording_rig`, :func:`read_measurements`), so the sources never import the
outputs.

Gives back the recorded :class:`~stereodist.sources.base.FramePair` objects in order:
the recorded index (not renumbered, so measurements of a replay carry the frame numbers
of the live run), the exact float timestamps, the sim truth, and the images decoded
from the recorded bytes (bit-identical to the originals for a PNG recording; the same
decode of the same JPEG bytes every time otherwise). A recorded lost camera is raised
again at the same point (:class:`~stereodist.sources.base.SideLostError` /
``StreamLostError``). After the last pair, ``EndOfStreamError``.

Replay runs as fast as it is read; ``realtime=True`` paces it on the recorded
timestamps. ``rig`` is the rig the recording carries (the one the recorded run
measured with; None for a recording made before rigs were stored): ``stereodist live
--source mcap:F`` measures with it when no ``--calib`` is given.

SYNOPSIS
    >>> from stereodist.sources import open_source
    >>> with open_source("mcap:run.mcap") as src:          # doctest: +SKIP
    ...     for pair in src:
    ...         ...
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from stereodist.errors import EndOfStreamError, SourceOpenError, StreamLostError
from stereodist.sources.base import Clock, FramePair, SideLostError, Source
from stereodist.sources.pacing import Pacer

if TYPE_CHECKING:
    from stereodist.rig import StereoRig

# The recording format (written by :class:`stereodist.outputs.mcap.McapRecorder`, whose
# docstring has the channel table): channels, the event schema, the rig's metadata name.
TOPIC_LEFT = "/stereodist/left/image"
TOPIC_RIGHT = "/stereodist/right/image"
TOPIC_PAIR = "/stereodist/pair"
TOPIC_EVENT = "/stereodist/event"
TOPIC_MEASUREMENT = "/stereodist/measurement"
EVENT_SCHEMA_NAME = "stereodist.event/1"
RIG_METADATA = "stereodist.rig"


def _decode(image_msg: dict[str, Any], where: str) -> np.ndarray:
    data = np.frombuffer(base64.b64decode(image_msg["data"]), np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if img is None:
        raise StreamLostError(f"{where}: recorded image cannot be decoded")
    return img


class McapSource(Source):
    """Replay the frame pairs of a recording.

    ARGUMENTS
        path: (path)
            A ``.mcap`` file written by :class:`stereodist.outputs.mcap.McapRecorder`.
        realtime: (bool)
            Sleep so that pairs come at the recorded rate.
    """

    kind = "mcap"

    def __init__(self, path: str | Path, *, realtime: bool = False) -> None:
        super().__init__()
        self.path = Path(path)
        self.realtime = realtime
        self._it: Iterator[tuple[str, dict[str, Any]]] | None = None
        self._shape: tuple[int, int] | None = None
        self._pacer = Pacer()

    @property
    def clock(self) -> Clock:
        return "recorded"

    @property
    def rig(self) -> StereoRig | None:
        """The rig the recording carries, or None (read on first use, without opening)."""
        if not hasattr(self, "_rig"):
            if not self.path.is_file():
                raise SourceOpenError(f"mcap {self.path}: no such file")
            self._rig = recording_rig(self.path)
        return self._rig

    @property
    def is_live(self) -> bool:
        return False  # a recording: every pair measured, no wall-clock deadline

    def describe(self) -> str:
        return f"mcap source ({self.path})"

    def _open(self) -> None:
        if not self.path.is_file():
            raise SourceOpenError(f"mcap {self.path}: no such file")
        # read the first record now, so a file that is not a recording fails in open()
        it = iter_records(self.path, [TOPIC_LEFT, TOPIC_RIGHT, TOPIC_PAIR, TOPIC_EVENT])
        try:
            first = next(it)
        except StopIteration:
            raise SourceOpenError(f"mcap {self.path}: the recording has no frame pairs") from None
        self._first: tuple[str, dict[str, Any]] | None = first
        self._it = it
        self._pacer.reset()
        self._recorded = recording_metadata(self.path)

    def _close(self) -> None:
        if self._it is not None:
            self._it.close()  # type: ignore[attr-defined]
            self._it = None

    def _next_record(self) -> tuple[str, dict[str, Any]] | None:
        if self._first is not None:
            rec, self._first = self._first, None
            return rec
        assert self._it is not None
        return next(self._it, None)

    def _read(self, index: int) -> FramePair:
        images: dict[str, dict[str, Any]] = {}
        while True:
            rec = self._next_record()
            if rec is None:
                raise EndOfStreamError(f"{self.describe()}: no more pairs after {index - 1}")
            topic, msg = rec
            if topic == TOPIC_LEFT:
                images["left"] = msg
            elif topic == TOPIC_RIGHT:
                images["right"] = msg
            elif topic == TOPIC_EVENT:
                if msg.get("side") in ("left", "right"):
                    raise SideLostError(
                        f"{self.describe()}: recorded: {msg['message']}",
                        side=msg["side"],
                        index=int(msg["index"]),
                    )
                raise StreamLostError(f"{self.describe()}: recorded: {msg['message']}")
            elif topic == TOPIC_PAIR:
                break
        where = f"{self.describe()} pair {msg.get('index')}"
        if set(images) != {"left", "right"}:
            raise StreamLostError(f"{where}: images missing in the recording")
        if self.realtime:
            self._pacer.wait(float(msg["t_left_s"]))
        left = _decode(images["left"], where)
        right = _decode(images["right"], where)
        self._shape = (left.shape[1], left.shape[0])
        return FramePair(
            index=int(msg["index"]),
            left=left,
            right=right,
            t_left_s=float(msg["t_left_s"]),
            t_right_s=float(msg["t_right_s"]),
            truth=msg.get("truth"),
            meta=dict(msg.get("meta") or {}),
        )

    def _properties(self) -> dict[str, Any]:
        props: dict[str, Any] = {"backend": "mcap", "path": str(self.path), "clock": "recorded"}
        recorded = getattr(self, "_recorded", {})
        source = recorded.get("stereodist.source", {})
        for key in ("width", "height", "fps"):
            if key in source:
                props[key] = source[key]
        if self._shape:
            props.update(width=self._shape[0], height=self._shape[1])
        props["recorded"] = recorded
        return props


# -- reading a recording ------------------------------------------------------------
def iter_records(path: str | Path, topics: list[str] | None = None):
    """Yield ``(topic, decoded JSON dict)`` of a recording in file (write) order.

    A recording whose writer was killed (no summary, no footer) is read in recovery
    mode: record by record from the start, up to the last complete chunk

    RAISES
        SourceOpenError
            The file is missing or not a readable MCAP file.
    """
    p = Path(path)
    if not p.is_file():
        raise SourceOpenError(f"mcap {p}: no such file")
    yielded = 0
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(
                topics=topics, log_time_order=False
            ):
                yield channel.topic, json.loads(message.data)
                yielded += 1
        return
    except (McapError, ValueError, KeyError, OSError, EOFError, AssertionError) as exc:
        if yielded:  # damage after a good start: stop like a truncated file does
            return
        first_error = exc
    # recovery mode: no usable summary (a killed writer); stream records from the start
    n = 0
    try:
        with open(p, "rb") as f:
            reader = NonSeekingReader(f)
            msgs = reader.iter_messages(topics=topics, log_time_order=False)
            for _schema, channel, message in _until_truncated(msgs):
                yield channel.topic, json.loads(message.data)
                n += 1
    except (McapError, ValueError, KeyError, OSError, EOFError) as exc:
        raise SourceOpenError(f"mcap {p}: not a readable MCAP recording ({exc})") from exc
    if n == 0 and not _has_magic(p):
        raise SourceOpenError(f"mcap {p}: not a readable MCAP recording ({first_error})")


def _has_magic(p: Path) -> bool:
    from mcap.writer import MCAP0_MAGIC

    with open(p, "rb") as f:
        return f.read(len(MCAP0_MAGIC)) == MCAP0_MAGIC


def recording_metadata(path: str | Path) -> dict[str, dict[str, Any]]:
    """The metadata records of a recording (``stereodist.recording``, ``stereodist.source``),
    values JSON-decoded where they are JSON (a killed recording: read from the start)."""
    out: dict[str, dict[str, Any]] = {}

    def collect(records) -> None:
        for rec in records:
            vals: dict[str, Any] = {}
            for k, v in rec.metadata.items():
                try:
                    vals[k] = json.loads(v)
                except ValueError:
                    vals[k] = v
            out[rec.name] = vals

    try:
        with open(path, "rb") as f:
            collect(make_reader(f).iter_metadata())
        return out
    except (McapError, ValueError, OSError, EOFError, AssertionError) as exc:
        first_error = exc
    out.clear()
    try:
        with open(path, "rb") as f:
            collect(_until_truncated(NonSeekingReader(f).iter_metadata()))
    except (McapError, ValueError, OSError, EOFError) as exc:
        raise SourceOpenError(f"mcap {path}: not a readable MCAP recording ({exc})") from exc
    if not out and not _has_magic(Path(path)):
        raise SourceOpenError(f"mcap {path}: not a readable MCAP recording ({first_error})")
    return out


def recording_rig(path: str | Path) -> StereoRig | None:
    """The rig a recording carries (metadata ``stereodist.rig``), or None when it has
    none (recorded before the rig was stored, or written by another tool).

    Raises SourceOpenError when the file is not a readable recording, or when its rig
    metadata is not a rig file.
    """
    import tempfile

    from stereodist.errors import StereodistError
    from stereodist.rig import StereoRig

    text = recording_metadata(path).get(RIG_METADATA, {}).get("yaml")
    if not isinstance(text, str):
        return None
    with tempfile.TemporaryDirectory(prefix="stereodist-rig-") as d:
        rig_path = Path(d) / "rig.yaml"
        rig_path.write_text(text, encoding="utf-8")
        try:
            return StereoRig.load(rig_path)
        except StereodistError as exc:
            raise SourceOpenError(f"mcap {path}: the recorded rig is unreadable ({exc})") from None


def _until_truncated(it):
    """The items of ``it`` up to the first error of a truncated file."""
    while True:
        try:
            yield next(it)
        except StopIteration:
            return
        except (McapError, ValueError, KeyError, OSError, EOFError, AssertionError):
            return


def read_measurements(path: str | Path) -> list[dict[str, Any]]:
    """Every measurement message of a recording, in recording order."""
    return [msg for _t, msg in iter_records(path, [TOPIC_MEASUREMENT])]
