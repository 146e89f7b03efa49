"""``flexfollow publish-leader``: a simulated or replayed leader, published as MAVLink.

Sources of the leader's motion (NED about ``home``):

* ``legs``: a piecewise-constant velocity, e.g. ``"2@0:200,2@90:200"`` —
  2 m/s on course 0° for 200 s, then (an abrupt turn) 2 m/s on course 90°
  for 200 s; after the last leg the leader stops;
* a recorded track (CSV, :meth:`flexfollow.sim.leaders.RecordedTrack.from_csv`);
* ``circle``: a clockwise circle of radius R at speed U, starting at the
  origin heading north;
* a body of a scenario file, run in-process first (a scenario's leader does
  not depend on its followers) and then replayed.

It is published as NMEA 0183 GGA/RMC/VTG and AIS type-1 lines over UDP
(``nmea_to``, ``ais_to``), and as GLOBAL_POSITION_INT from system ``sysid`` (what
ArduPilot's FOLLOW mode and the node's ``global_position_int`` source read)
and/or FOLLOW_TARGET (#144), at ``rate_hz``, with a HEARTBEAT at 1 Hz, to
every given link. Time runs at ``speedup`` × the wall clock.
"""

from __future__ import annotations

import math
import re
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from flexfollow import geodesy
from flexfollow.runtime import mav, nmea
from flexfollow.runtime.mav import MAV
from flexfollow.state import VehicleState


class LeaderMessage(StrEnum):
    GLOBAL_POSITION_INT = "global_position_int"
    FOLLOW_TARGET = "follow_target"
    BOTH = "both"


class Motion(Protocol):
    def state(self, t: float) -> VehicleState: ...


@dataclass(frozen=True)
class Leg:
    speed: float
    """[m/s]"""
    course_deg: float
    duration: float
    """[s]"""


_LEG = re.compile(r"^\s*([0-9.eE+-]+)\s*@\s*([0-9.eE+-]+)\s*:\s*([0-9.eE+-]+)\s*$")


def parse_legs(text: str) -> tuple[Leg, ...]:
    """``"SPEED@COURSE_DEG:DURATION_S,..."`` → legs (raises ValueError naming the bad leg)."""
    legs = []
    for i, part in enumerate(text.split(",")):
        m = _LEG.match(part)
        if m is None:
            raise ValueError(
                f"legs[{i}]: expected SPEED@COURSE_DEG:DURATION_S (e.g. 2@90:200), got {part!r}"
            )
        speed, course, duration = (float(g) for g in m.groups())
        if not (math.isfinite(speed) and speed >= 0.0):
            raise ValueError(f"legs[{i}]: speed must be ≥ 0 m/s, got {speed!r}")
        if not (math.isfinite(duration) and duration > 0.0):
            raise ValueError(f"legs[{i}]: duration must be > 0 s, got {duration!r}")
        if not math.isfinite(course):
            raise ValueError(f"legs[{i}]: course must be finite, got {course!r}")
        legs.append(Leg(speed, course, duration))
    return tuple(legs)


class Legs:
    """Piecewise-constant velocity from ``start`` (abrupt turns between legs)."""

    def __init__(self, legs: Sequence[Leg], start: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        if not legs:
            raise ValueError("Legs: at least one leg is needed")
        self.legs = tuple(legs)
        self.start = np.asarray(start, dtype=np.float64)
        self.begin = np.cumsum([0.0, *(leg.duration for leg in legs)])
        pos = [self.start]
        for leg in self.legs:
            pos.append(pos[-1] + self._velocity(leg) * leg.duration)
        self.corners = np.array(pos)

    @staticmethod
    def _velocity(leg: Leg) -> np.ndarray:
        c = math.radians(leg.course_deg)
        return np.array([leg.speed * math.cos(c), leg.speed * math.sin(c), 0.0])

    @property
    def duration(self) -> float:
        return float(self.begin[-1])

    def state(self, t: float) -> VehicleState:
        if t < 0.0:
            leg = self.legs[0]
            return VehicleState(self.start, np.zeros(3), math.radians(leg.course_deg))
        k = int(np.searchsorted(self.begin, t, side="right")) - 1
        if k >= len(self.legs):
            last = self.legs[-1]
            return VehicleState(self.corners[-1], np.zeros(3), math.radians(last.course_deg))
        leg = self.legs[k]
        v = self._velocity(leg)
        return VehicleState(
            self.corners[k] + v * (t - self.begin[k]),
            v,
            math.radians(leg.course_deg) % (2 * math.pi),
        )

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, 3) positions and velocities at ``times`` (the simulator's Trajectory)."""
        states = [self.state(float(t)) for t in np.asarray(times, dtype=np.float64)]
        return np.array([s.position for s in states]), np.array([s.velocity for s in states])


class Replay:
    """Linear interpolation of a sampled track (times, positions, velocities, headings)."""

    def __init__(
        self, times: np.ndarray, position: np.ndarray, velocity: np.ndarray, heading: np.ndarray
    ) -> None:
        self.times = np.asarray(times, dtype=np.float64)
        self.position = np.asarray(position, dtype=np.float64)
        self.velocity = np.asarray(velocity, dtype=np.float64)
        self.heading = np.unwrap(np.asarray(heading, dtype=np.float64))

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def state(self, t: float) -> VehicleState:
        tt = float(np.clip(t + self.times[0], self.times[0], self.times[-1]))
        p = np.array([np.interp(tt, self.times, self.position[:, i]) for i in range(3)])
        v = np.array([np.interp(tt, self.times, self.velocity[:, i]) for i in range(3)])
        if t + self.times[0] > self.times[-1]:
            v = np.zeros(3)
        h = float(np.interp(tt, self.times, self.heading)) % (2 * math.pi)
        return VehicleState(p, v, h)


def circle_from_start(radius: float, speed: float) -> Motion:
    """A clockwise circle that starts at the origin heading north (centre R to the east)."""
    from flexfollow.sim.leaders import Circle

    return Circle(centre=(0.0, radius, 0.0), radius=radius, speed=speed, start_angle_deg=270.0)


def from_track_csv(path: str | Path, reference: Sequence[float] | None = None) -> Replay:
    from flexfollow.sim.leaders import RecordedTrack

    track = RecordedTrack.from_csv(path, reference=reference)
    times = np.linspace(
        track.start_time, track.end_time, 1 + int((track.end_time - track.start_time) * 10)
    )
    pos, vel = track.sample(times)
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    return Replay(times, pos, vel, heading)


def from_scenario(path: str | Path, body: str) -> Replay:
    """Run the scenario in-process and return ``body``'s track for replay."""
    from flexfollow.scenario import build_world, load

    sc = load(path)
    result = build_world(sc).run(sc.scenario.duration_s)
    track = result[body]
    return Replay(result.time, track.position, track.velocity, track.heading)


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not port.isdigit():
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)


@dataclass
class PublisherCounters:
    sent: int = 0


class LeaderPublisher:
    """Publishes ``motion`` on every connection in ``conns`` (see the module docstring)."""

    def __init__(
        self,
        motion: Motion,
        conns: Sequence[Any],
        *,
        home: Sequence[float],
        message: LeaderMessage = LeaderMessage.BOTH,
        rate_hz: float = 10.0,
        speedup: float = 1.0,
        clock: Callable[[], float] | None = None,
        nmea_to: Sequence[str] = (),
        ais_to: Sequence[str] = (),
        mmsi: int = 0,
        zenoh: Any | None = None,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        if not (math.isfinite(speedup) and speedup > 0.0):
            raise ValueError(f"speedup must be > 0, got {speedup!r}")
        self.motion = motion
        self.conns = list(conns)
        self.home = geodesy.as_reference(home)
        self.message = message
        self.rate_hz = rate_hz
        self.speedup = speedup
        self.counters = PublisherCounters()
        self.stop_event = threading.Event()
        self.clock = clock
        self.mmsi = mmsi
        self.zenoh = zenoh
        """A :class:`~flexfollow.runtime.zenoh_io.ZenohPublisher`, or None."""
        if ais_to and not (1 <= mmsi <= 999_999_999):
            raise ValueError(f"mmsi must be a 9-digit number for AIS, got {mmsi!r}")
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.nmea_to = [_address(a) for a in nmea_to]
        self.ais_to = [_address(a) for a in ais_to]
        """Leader time [s]; None: the wall clock × speedup from :meth:`run`'s start. A
        simulator's own clock keeps the leader in step with a vehicle that lags."""

    def publish(self, t: float) -> None:
        for conn in self.conns:  # a FaultyLink: its wire's clock is the leader's time
            pump = getattr(conn, "pump", None)
            if pump is not None:
                pump(t)
        s = self.motion.state(t)
        lat, lon, alt = geodesy.ned_to_geodetic(s.position, self.home)
        ms = round(t * 1000.0)
        vel = (float(s.velocity[0]), float(s.velocity[1]), float(s.velocity[2]))
        for conn in self.conns:
            if self.message in (LeaderMessage.GLOBAL_POSITION_INT, LeaderMessage.BOTH):
                mav.send_global_position_int(
                    conn, ms, float(lat), float(lon), float(alt), float(alt) - self.home[2], vel,
                    s.heading,
                )  # fmt: skip
            if self.message in (LeaderMessage.FOLLOW_TARGET, LeaderMessage.BOTH):
                mav.send_follow_target(conn, ms, float(lat), float(lon), float(alt), vel, s.heading)
        if self.nmea_to:
            lines = nmea.encode_nmea(float(lat), float(lon), float(alt), vel, t)
            data = ("\r\n".join(lines) + "\r\n").encode("ascii")
            for addr in self.nmea_to:
                self._udp.sendto(data, addr)
        if self.ais_to:
            lines = nmea.encode_ais(self.mmsi, float(lat), float(lon), vel, s.heading)
            data = ("\r\n".join(lines) + "\r\n").encode("ascii")
            for addr in self.ais_to:
                self._udp.sendto(data, addr)
        if self.zenoh is not None:
            from flexfollow.runtime.zenoh_io import encode_state

            self.zenoh.put(encode_state(t, float(lat), float(lon), float(alt), vel, s.heading))
        self.counters.sent += 1

    def close(self) -> None:
        self._udp.close()
        if self.zenoh is not None:
            self.zenoh.close()

    def heartbeat(self) -> None:
        for conn in self.conns:
            conn.mav.heartbeat_send(
                MAV.MAV_TYPE_SURFACE_BOAT, MAV.MAV_AUTOPILOT_INVALID, 0, 0, MAV.MAV_STATE_ACTIVE
            )

    def run(self, duration: float | None = None) -> PublisherCounters:
        period = 1.0 / (self.rate_hz * self.speedup)
        start = time.monotonic()
        k = 0
        next_hb = 0.0
        while not self.stop_event.is_set():
            t = (time.monotonic() - start) * self.speedup if self.clock is None else self.clock()
            if duration is not None and t > duration:
                break
            if t >= next_hb:
                next_hb = t + 1.0
                self.heartbeat()
            self.publish(t)
            for conn in self.conns:  # drain what peers send (heartbeats), never used
                for _ in range(100):
                    if conn.recv_msg() is None:
                        break
            k += 1
            delay = start + k * period - time.monotonic()
            if delay > 0:
                self.stop_event.wait(delay)
        return self.counters
