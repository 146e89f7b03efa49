"""MCAP recording of what the node received and sent, as JSON messages.

Topics (message encoding ``json``, schema encoding ``jsonschema``; Foxglove
opens them as they are):

``/mavlink/in``
    Every MAVLink message the node received on any link, as
    ``{"link", "type", "src_system", "src_component", "fields": {...}}``,
    fields in MAVLink units (degE7, mm, cm/s, …).
``/mavlink/out``
    Every MAVLink message the node sent, in the same form.
``/follow/command``
    One per control step: node time ``t`` [s], the commanded NED velocity
    ``velocity`` [m/s], ``acceleration`` [m/s²] or null, ``yaw`` [rad] or
    null, the follower ``status``, what the geofence did, the law's error
    ``error`` = l = E − r_f [m, NED] (null while lost), the ``own_position``
    [m, NED about the first own fix] it used, and the ``safety`` action.
``/follow/event``
    The node's structured log events (mode changes, failsafes, shutdown).
``/leader/text``
    Every NMEA 0183 / AIS line received (``{"t", "line"}``).

``log_time`` and ``publish_time`` are the wall clock [ns since the epoch];
the node's own time base is the ``t`` field.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO, Any

from mcap.writer import Writer

TOPICS = ("/mavlink/in", "/mavlink/out", "/follow/command", "/follow/event", "/leader/text")
_SCHEMA = json.dumps({"type": "object"}).encode()


class Recorder:
    """Writes the node's MCAP file; :meth:`close` finishes it (safe to call twice)."""

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] | None = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library="flexfollow")
        schema = self._writer.register_schema("flexfollow.runtime.Json", "jsonschema", _SCHEMA)
        self._channels = {
            topic: self._writer.register_channel(topic, "json", schema) for topic in TOPICS
        }
        self._seq = 0
        if metadata:
            self._writer.add_metadata("flexfollow", metadata)

    def write(self, topic: str, payload: dict[str, Any]) -> None:
        if self._file is None:
            return
        ns = time.time_ns()
        self._seq += 1
        data = json.dumps(payload, separators=(",", ":"), default=_default).encode()
        self._writer.add_message(
            self._channels[topic], log_time=ns, data=data, publish_time=ns, sequence=self._seq
        )

    def close(self) -> None:
        if self._file is None:
            return
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._file.close()
        self._file = None


def _default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, bytes):
        return obj.hex()
    return str(obj)


def read(path: str | Path) -> list[tuple[str, dict[str, Any]]]:
    """Every (topic, payload) of a recording, in log order (for tests and analysis)."""
    from mcap.reader import make_reader

    out: list[tuple[str, dict[str, Any]]] = []
    with Path(path).open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            out.append((channel.topic, json.loads(message.data)))
    return out
