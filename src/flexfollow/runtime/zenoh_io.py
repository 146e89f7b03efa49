"""Leader state over Zenoh (eclipse-zenoh 1.x): ``flexfollow/<fleet>/<vehicle>/state``.

The message, version 1, is a UTF-8 JSON object::

    {"version": 1,
     "stamp_s": 12.3,                      # sender's clock [s] (monotonic per sender)
     "lat_deg": -35.36, "lon_deg": 149.16, # WGS-84
     "alt_m": 584.0,                       # above mean sea level [m], or null
     "velocity_ned_mps": [2.0, 0.0, 0.0],  # or null
     "heading_rad": 0.0}                   # clockwise from north, or null

A message of another version, or one that does not parse, is rejected and
counted. Sessions are peers with multicast scouting off and explicit
endpoints (``tcp/127.0.0.1:7447``): nothing listens on other interfaces
unless configured. Received samples go through a queue filled by the
subscriber's callback (the session and subscriber are closed explicitly).
"""

from __future__ import annotations

import json
import math
import queue
import time
from collections.abc import Callable, Sequence
from typing import Any

from flexfollow.runtime.nmea import Fix

STATE_VERSION = 1
KEY_FORMAT = "flexfollow/{fleet}/{vehicle}/state"


def state_key(fleet: str, vehicle: str) -> str:
    for name, value in (("fleet", fleet), ("vehicle", vehicle)):
        if not value or any(c in value for c in "/*$?#"):
            raise ValueError(f"zenoh {name} must be a non-empty name without / * $ ? #")
    return KEY_FORMAT.format(fleet=fleet, vehicle=vehicle)


def encode_state(
    stamp_s: float,
    lat: float,
    lon: float,
    alt: float | None,
    velocity: Sequence[float] | None,
    heading: float | None,
) -> bytes:
    doc = {
        "version": STATE_VERSION,
        "stamp_s": stamp_s,
        "lat_deg": lat,
        "lon_deg": lon,
        "alt_m": alt,
        "velocity_ned_mps": None if velocity is None else [float(v) for v in velocity],
        "heading_rad": heading,
    }
    return json.dumps(doc, allow_nan=False).encode()


def _number(doc: dict[str, Any], key: str, optional: bool = False) -> float | None:
    value = doc.get(key)
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{key} must be a finite number, got {value!r}")
    return float(value)


def decode_state(payload: bytes) -> tuple[float, Fix]:
    """(sender stamp [s], fix) of a version-1 message; ValueError naming the field otherwise."""
    try:
        doc = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ValueError("not a JSON object")
    if doc.get("version") != STATE_VERSION:
        raise ValueError(f"version must be {STATE_VERSION}, got {doc.get('version')!r}")
    stamp = _number(doc, "stamp_s")
    lat = _number(doc, "lat_deg")
    lon = _number(doc, "lon_deg")
    assert stamp is not None and lat is not None and lon is not None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise ValueError(f"position out of range: {lat!r}, {lon!r}")
    alt = _number(doc, "alt_m", optional=True)
    v = doc.get("velocity_ned_mps")
    vel = None
    if v is not None:
        if not (isinstance(v, list) and len(v) == 3):
            raise ValueError(f"velocity_ned_mps must be [vn, ve, vd], got {v!r}")
        vel_list = [_number({"v": x}, "v") for x in v]
        vel = (float(vel_list[0] or 0.0), float(vel_list[1] or 0.0), float(vel_list[2] or 0.0))
    heading = _number(doc, "heading_rad", optional=True)
    return stamp, Fix(lat, lon, alt, vel, heading)


def session_config(listen: Sequence[str] = (), connect: Sequence[str] = ()) -> Any:
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return c


class ZenohLeader:
    """Subscribes to a leader's state key; :meth:`poll` returns what arrived.

    ``clock``: the wall clock [s] read when a sample arrives (on zenoh's
    thread), so the node can place its arrival (:meth:`poll_arrivals`)."""

    def __init__(
        self,
        key: str,
        *,
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        clock: Callable[[], float] = time.monotonic,
    ):
        import zenoh

        self.key = key
        self.rejected = 0
        self.clock = clock
        self._queue: queue.Queue[tuple[float, bytes]] = queue.Queue(maxsize=10_000)
        self.session = zenoh.open(session_config(listen, connect))
        self.subscriber = self.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            self._queue.put_nowait((self.clock(), bytes(sample.payload.to_bytes())))
        except queue.Full:
            self.rejected += 1

    def poll_arrivals(self, limit: int = 1000) -> list[tuple[float, float, Fix]]:
        """(arrival on ``clock`` [s], sender stamp [s], fix) of each state received."""
        out = []
        for _ in range(limit):
            try:
                arrived, payload = self._queue.get_nowait()
            except queue.Empty:
                break
            try:
                stamp, fix = decode_state(payload)
            except ValueError:
                self.rejected += 1
                continue
            out.append((arrived, stamp, fix))
        return out

    def poll(self, limit: int = 1000) -> list[tuple[float, Fix]]:
        """(sender stamp [s], fix) of each state received."""
        return [(stamp, fix) for _, stamp, fix in self.poll_arrivals(limit)]

    def close(self) -> None:
        self.subscriber.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


class ZenohPublisher:
    """Publishes leader states on a key (``flexfollow publish-leader --zenoh-key``)."""

    def __init__(self, key: str, *, listen: Sequence[str] = (), connect: Sequence[str] = ()):
        import zenoh

        self.session = zenoh.open(session_config(listen, connect))
        self.publisher = self.session.declare_publisher(key)

    def put(self, payload: bytes) -> None:
        self.publisher.put(payload)

    def close(self) -> None:
        self.publisher.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]
