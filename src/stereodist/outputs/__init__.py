"""Outputs for the robot: every publisher takes the measurement message dict.

- :class:`~stereodist.outputs.jsonl.JsonLinesPublisher`: JSON lines to stdout or a file;
- :class:`~stereodist.outputs.udp.UdpPublisher`: one JSON datagram per message;
- :class:`~stereodist.outputs.websocket.WebSocketPublisher`: a broadcast WebSocket server;
- :class:`~stereodist.outputs.mcap.McapRecorder`: frame pairs and messages to an MCAP file;
- :class:`~stereodist.outputs.ros2.Ros2McapRecorder`: a ROS 2 MCAP recording (CDR, metres);
- :class:`~stereodist.outputs.foxglove.FoxglovePublisher`: a Foxglove live view;
- :class:`~stereodist.outputs.dashboard.DashboardPublisher`: the bedside page.

Each has ``publish(msg: dict, *, pair=None) -> None`` and ``close()``, recorders also
``record(pair)`` / ``record_lost(exc)`` (capability flag ``records_pairs``), and is a
context manager: all derive from :class:`~stereodist.outputs.base.PublisherBase`
(the one publisher interface, documented there). The
message schema ``stereodist.measurement/1`` is in :mod:`stereodist.outputs.schema` and
``docs/stream-schema.md``; every server binds to 127.0.0.1 unless given (or, for the
dashboard and Foxglove, generating) a token (:mod:`stereodist.outputs.net`,
:mod:`stereodist.outputs.guard`; ``docs/views.md``).
"""

from __future__ import annotations

from stereodist.outputs.base import Publisher, PublisherBase
from stereodist.outputs.schema import SCHEMA_NAME, SchemaError, to_json, validate

__all__ = ["SCHEMA_NAME", "Publisher", "PublisherBase", "SchemaError", "to_json", "validate"]
