"""``flexfollow follow``: the follower node between a leader's reports and an autopilot.

One loop at ``node.rate_hz`` (in vehicle time):

1. the messages read on the vehicle link and the leader link since the last
   step: the own vehicle's HEARTBEAT (mode, armed), GLOBAL_POSITION_INT
   (position, velocity), LOCAL_POSITION_NED (velocity), ATTITUDE (heading,
   yaw rate); the leader's GLOBAL_POSITION_INT or FOLLOW_TARGET from system
   ``leader.sysid``, each stamped on the node clock from its sender time and
   its arrival (:meth:`FollowNode._stamp_batch`) minus ``leader.latency_s``.
   Between steps the node waits on the links' sockets and reads each message
   as it arrives, so an arrival time is the arrival's, not the next step's
   (with 10 Hz streams locked to a 10 Hz loop a wait of up to one period
   would otherwise be a fixed, unknown part of every stamp);
2. :meth:`flexfollow.Follower.update` (estimation, latency compensation,
   outlier gate, the law, the lost-leader failsafe);
3. the geofence (outside the circle, the radial part of ν becomes a return)
   and the vertical speed cap;
4. SET_POSITION_TARGET_LOCAL_NED (velocity, with the acceleration
   feed-forward where the autopilot accepts one, and a yaw when asked);
5. the mode logic: only with ``vehicle.allow_mode_change`` does the node
   switch to GUIDED (ArduPilot) or OFFBOARD (PX4, after ``node.prestream_s``
   of set-points), and only with ``vehicle.allow_arm`` does it arm; after
   ``failsafe.handback_after_s`` with the leader lost it hands the vehicle
   back (HOLD or RTL) and stops commanding.

The node clock is the own vehicle's ``time_boot_ms`` (extrapolated between
messages by the wall clock × ``node.speedup``), so a simulator run faster
than real time is followed at its own pace; before the first message it is
the wall clock. Positions are converted to a local NED frame about the
first own fix (:mod:`flexfollow.geodesy`); set-points are velocities, so the
choice of origin does not matter to the autopilot.

SIGINT / SIGTERM: a zero-velocity set-point is sent (three times), the
recording is finished, the node exits with status 0.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import math
import select
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexfollow import geodesy
from flexfollow.angles import wrap_deg
from flexfollow.follower import Follower
from flexfollow.parameters import Formation, Limits
from flexfollow.runtime import mav
from flexfollow.runtime.config import (
    FollowConfig,
    Handback,
    LeaderSource,
    OffsetFrame,
    YawDemand,
)
from flexfollow.runtime.mav import Autopilot, Mode
from flexfollow.runtime.record import Recorder
from flexfollow.state import Command, FollowerStatus, LeaderMeasurement, VehicleState

log = logging.getLogger("flexfollow.runtime")

STOP_REPEATS = 3
"""Zero set-points sent at shutdown."""
BATCH_SPAN_MAX = 10.0
"""[s] the widest sender-time spread of one batch of leader reports trusted as such."""
CLOCK_WINDOW = 60
"""Reports (the newest of each step) over which the sender clock is fitted (_stamp_batch)."""
CLOCK_CHUNKS = 6
"""The window is cut into this many parts; the line goes through each part's least delay."""
CLOCK_RESYNC_S = 1.0
"""[s] a newest report that looks this much later than the fitted clock means the
clocks moved (a sender restart, a node clock shift): the fit starts again."""
FENCE_GAIN = 0.5
"""[1/s] return speed per metre outside the geofence."""
OWN_STALE_S = 1.0
"""[s of vehicle time, on the wall clock × ``node.speedup``] an own fix this old
stops the node commanding motion: it sends the stop set-point every step until
fixes return (the node's clock, which follows the fixes, stalls without them)."""
OWN_AGE_MAX_S = 0.5
"""[s] the most an own fix is carried forward (own_state): an older one is carried
this far and no further, so a gap in the fixes does not make the position jump back."""
STREAM_HZ = 10.0
"""Rate asked of the own vehicle's GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE."""


def build_follower(config: FollowConfig) -> Follower:
    """The node's :class:`~flexfollow.Follower` (default profile; gains from the file,
    else :meth:`~flexfollow.Gains.for_vehicle` of the vehicle's response, which the
    follower also gets: its lead in turns and crab compensation follow it)."""
    c = config
    return Follower(
        Formation(c.formation.distance_m, c.formation.bearing_deg, c.formation.elevation_deg),
        c.gains_or_default(),
        Limits(u_max=c.limits.max_speed_mps, u_min=c.limits.min_speed_mps),
        planar=c.vehicle.planar,
        timeout=c.failsafe.timeout_s,
        stale_after=c.failsafe.stale_after_s,
        failsafe=c.failsafe.action,
        response=c.response(),
    )


class JsonFormatter(logging.Formatter):
    """One JSON object per line: wall time, level, event and the event's fields."""

    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, Any] = {
            "time": round(record.created, 3),
            "level": record.levelname.lower(),
            "event": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            doc.update(fields)
        return json.dumps(doc, default=str)


class VehicleClock:
    """Node time [s] from the own vehicle's ``time_boot_ms``, extrapolated by the wall clock.

    Monotonic: a vehicle reboot (``time_boot_ms`` jumping back) shifts the offset
    so the node's time keeps increasing.
    """

    def __init__(self, speedup: float = 1.0, wall: Callable[[], float] = time.monotonic) -> None:
        self.speedup = speedup
        self.wall = wall
        """The wall clock [s] (monotonic; a test may step its own)."""
        self._wall0 = wall()
        self._offset = 0.0
        self._boot: float | None = None
        self._boot_wall = 0.0
        self._last = 0.0

    def observe(self, time_boot_ms: int) -> None:
        boot = time_boot_ms * 1e-3
        now_wall = self.wall()
        if self._boot is None:
            self._offset = self.now() - boot
        elif boot + self._offset < self._last - 5.0:  # rebooted
            self._offset = self._last - boot
        if self._boot is None or boot >= self._boot:
            self._boot, self._boot_wall = boot, now_wall

    def at(self, time_boot_ms: int) -> float:
        """Node time [s] of the vehicle's stamp ``time_boot_ms`` (after :meth:`observe`)."""
        return time_boot_ms * 1e-3 + self._offset

    def now(self) -> float:
        wall = self.wall()
        if self._boot is None:
            t = (wall - self._wall0) * self.speedup
        else:
            ahead = min((wall - self._boot_wall) * self.speedup, 1.0)
            t = self._boot + self._offset + ahead
        self._last = max(self._last, t)
        return self._last


@dataclass
class NodeCounters:
    """What the node did (the exit summary; tests read it)."""

    setpoints: int = 0
    leader_reports: int = 0
    leader_rejected: int = 0
    """Leader messages not used (wrong system, malformed)."""
    own_messages: int = 0
    own_published: int = 0
    """Own states published (``[publish]``)."""
    own_stale_steps: int = 0
    """Steps with the own fix older than OWN_STALE_S (stop set-points sent instead)."""
    geofence_clips: int = 0
    mode_requests: int = 0
    arm_requests: int = 0
    status: dict[str, int] = field(default_factory=dict)
    handed_back: bool = False


@dataclass
class _Own:
    position: np.ndarray | None = None
    fix: tuple[float, float, float, float] | None = None
    """The newest GLOBAL_POSITION_INT: (lat°, lon°, alt m AMSL, node time [s] of its stamp)."""
    fix_wall: float = -math.inf
    """The wall clock [s] when the newest GLOBAL_POSITION_INT was read."""
    velocity: np.ndarray | None = None
    lpn_velocity: np.ndarray | None = None
    lpn_t: float = -math.inf
    heading: float = 0.0
    attitude_seen: bool = False
    """An ATTITUDE has arrived (else ``heading`` is only a default)."""
    yaw_rate: float = 0.0
    mode: int | None = None
    armed: bool = False
    heartbeat_t: float = -math.inf


class FollowNode:
    """The long-running follower (see the module docstring).

    Args:
        config: the validated file.
        vehicle_conn, leader_conn: open pymavlink connections to use instead of
            the configured URLs (tests); ``leader_conn`` None with no
            ``leader.url`` reads the leader from the vehicle link.
        wall: the wall clock [s] of :class:`VehicleClock` (a test that steps the
            node, the vehicle and the leader on one clock of its own).
    """

    def __init__(
        self,
        config: FollowConfig,
        *,
        vehicle_conn: Any | None = None,
        leader_conn: Any | None = None,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        c = config
        self.autopilot = c.vehicle.autopilot
        self.frame = c.vehicle.frame
        node = c.node
        self.vehicle = (
            vehicle_conn
            if vehicle_conn is not None
            else mav.connect(c.vehicle.url, source_system=node.sysid, source_component=node.compid)
        )
        self.text_link: Any = None
        self.text_decoder: Any = None
        self.zenoh_link: Any = None
        if c.leader.source is LeaderSource.ZENOH:
            from flexfollow.runtime.zenoh_io import ZenohLeader, state_key

            assert c.leader.zenoh_fleet is not None and c.leader.zenoh_vehicle is not None
            self.zenoh_link = ZenohLeader(
                state_key(c.leader.zenoh_fleet, c.leader.zenoh_vehicle),
                listen=c.leader.zenoh_listen,
                connect=c.leader.zenoh_connect,
                clock=wall,
            )
            self.leader_link = None
        elif c.leader.is_text:
            from flexfollow.runtime import nmea

            assert c.leader.url is not None
            self.text_link = leader_conn or nmea.UdpLines(c.leader.url[len("udp:") :])
            if c.leader.source is LeaderSource.AIS:
                assert c.leader.mmsi is not None
                self.text_decoder = nmea.AisDecoder(c.leader.mmsi)
            else:
                self.text_decoder = nmea.NmeaDecoder()
            self.leader_link = None
        elif leader_conn is not None:
            self.leader_link = leader_conn
        elif c.leader.url is not None:
            self.leader_link = mav.connect(
                c.leader.url, source_system=node.sysid, source_component=node.compid
            )
        else:
            self.leader_link = None
        key = c.signing_key()
        if key is not None and self.leader_link is not None:
            # Only signed leader messages pass; pymavlink turns the others (unsigned,
            # wrong key, timestamp not newer than the stream's last: a replay) into
            # BAD_DATA, which _poll counts and never uses.
            self.leader_link.setup_signing(
                key, sign_outgoing=False, allow_unsigned_callback=_refuse_unsigned
            )
        self.clock = VehicleClock(node.speedup, wall)
        self.formation = Formation(
            c.formation.distance_m, c.formation.bearing_deg, c.formation.elevation_deg
        )
        self.follower = build_follower(c)
        self.counters = NodeCounters()
        self.reference: tuple[float, float, float] | None = None
        self.own = _Own()
        # (sender time [s] or None, read time [s], position, velocity, heading)
        self._batch: list[
            tuple[float | None, float, np.ndarray, np.ndarray | None, float | None]
        ] = []
        # (sender time, read time − sender time) of the newest report of each step
        self._clock: deque[tuple[float, float]] = deque(maxlen=CLOCK_WINDOW)
        self._fit: tuple[float, float] | None = None
        self.last_reports: list[LeaderMeasurement] = []
        """The leader reports given to the follower at the last step."""
        self._leader_velocity: np.ndarray | None = None
        self._leader_position: np.ndarray | None = None
        self._leader_heading: float | None = None
        self._fence_center: np.ndarray | None = None
        self._streaming_since: float | None = None
        self._last_mode_request = -math.inf
        self._last_arm_request = -math.inf
        self._last_heartbeat = -math.inf
        self._last_status_log = -math.inf
        self._lost_since: float | None = None
        self._handback_sent = False
        self._own_stale = False
        self._last_status: FollowerStatus | None = None
        self.last_command: Command | None = None
        path = c.record_path()
        self.recorder = (
            None
            if path is None
            else Recorder(
                path,
                {
                    "config": json.dumps(c.model_dump(mode="json")),
                    "frame": "NED about the first own fix",
                },
            )
        )
        self.stop_event = threading.Event()
        self._handback_mode = -1
        self._last_own_message = -math.inf
        self._last_stream_request = -math.inf
        if self.recorder is not None:
            self.vehicle.mav.set_send_callback(self._on_send, "vehicle")
        self.zenoh_out: Any = None
        """The own state's publisher (``[publish]``), or None: opened last, so that
        nothing above can fail with its session open."""
        self._published_stamp = -math.inf
        self._next_publish = -math.inf
        if c.publish is not None:
            from flexfollow.runtime.zenoh_io import ZenohPublisher, state_key

            self.zenoh_out = ZenohPublisher(
                state_key(c.publish.zenoh_fleet, c.publish.zenoh_vehicle),
                listen=c.publish.zenoh_listen,
                connect=c.publish.zenoh_connect,
            )

    # -- logging ---------------------------------------------------------------
    def event(self, name: str, level: int = logging.INFO, **fields: Any) -> None:
        log.log(level, name, extra={"fields": fields})
        if self.recorder is not None:
            self.recorder.write("/follow/event", {"event": name, **fields})

    def _record(self, topic: str, link: str, msg: Any) -> None:
        if self.recorder is None:
            return
        self.recorder.write(
            topic,
            {
                "t": self.clock.now(),
                "link": link,
                "type": msg.get_type(),
                "src_system": msg.get_srcSystem(),
                "src_component": msg.get_srcComponent(),
                "fields": mav.message_fields(msg),
            },
        )

    def _on_send(self, msg: Any, link: str) -> None:
        self._record("/mavlink/out", link, msg)

    # -- input -------------------------------------------------------------------
    def _to_ned(self, lat: float, lon: float, alt: float) -> np.ndarray:
        assert self.reference is not None
        out: np.ndarray = geodesy.geodetic_to_ned(lat, lon, alt, self.reference)
        return out

    def _poll(self, conn: Any, link: str) -> int:
        """Read and handle what waits on ``conn`` (at most 2000); how many were read."""
        for count in range(2000):
            msg = conn.recv_msg()
            if msg is None:
                return count
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if link == "leader" or self.leader_link is None:
                    self.counters.leader_rejected += 1
                    n = self.counters.leader_rejected
                    if n <= 10 or n % 100 == 0:  # logged, but a flood does not flood the log
                        self.event(
                            "leader_rejected",
                            level=logging.WARNING,
                            reason=str(getattr(msg, "reason", "")),
                            count=n,
                        )
                continue
            self._record("/mavlink/in", link, msg)
            src = msg.get_srcSystem()
            if link == "vehicle" and src == self.config.vehicle.sysid:
                self._own_message(msg, kind)
            if src == self.config.leader.sysid and (
                link == "leader"
                or (self.leader_link is None and self.text_link is None and self.zenoh_link is None)
            ):
                self._leader_message(msg, kind)
        return 2000

    def _own_message(self, msg: Any, kind: str) -> None:
        if msg.get_srcComponent() != self.config.vehicle.compid:
            return
        own = self.own
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV.MAV_TYPE_GCS or msg.autopilot == mav.MAV.MAV_AUTOPILOT_INVALID:
                return
            armed = bool(msg.base_mode & mav.MAV.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = int(msg.custom_mode)
            if mode != own.mode or armed != own.armed:
                self.event(
                    "vehicle_mode",
                    mode=mav.mode_name(self.autopilot, self.frame, mode),
                    custom_mode=mode,
                    armed=armed,
                )
            own.mode, own.armed = mode, armed
            own.heartbeat_t = self.clock.now()
            self._request_streams()
            return
        if kind in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE"):
            self.counters.own_messages += 1
            self.clock.observe(int(msg.time_boot_ms))
            self._last_own_message = self.clock.now()
        if kind == "GLOBAL_POSITION_INT":
            if msg.lat == 0 and msg.lon == 0:  # no fix yet
                return
            fix = mav.decode_global_position_int(msg)
            if self.reference is None:
                self.reference = (fix.lat_deg, fix.lon_deg, fix.alt_m)
                self.event("reference", lat=fix.lat_deg, lon=fix.lon_deg, alt=fix.alt_m)
                gf = self.config.geofence
                if gf is not None:
                    c = self._to_ned(gf.center_lat_deg, gf.center_lon_deg, fix.alt_m)
                    self._fence_center = c
            own.position = self._to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m)
            # stamped now, on the clock's offset of now (a later reboot moves the offset)
            own.fix = (fix.lat_deg, fix.lon_deg, fix.alt_m, self.clock.at(int(msg.time_boot_ms)))
            own.fix_wall = self.clock.wall()
            assert fix.velocity is not None
            own.velocity = np.array(fix.velocity)
        elif kind == "LOCAL_POSITION_NED":
            own.lpn_velocity = np.array([msg.vx, msg.vy, msg.vz], dtype=np.float64)
            own.lpn_t = self.clock.now()
        elif kind == "ATTITUDE":
            own.heading = float(msg.yaw) % (2.0 * math.pi)
            own.attitude_seen = True
            own.yaw_rate = float(msg.yawspeed)

    def _leader_message(self, msg: Any, kind: str) -> None:
        src = self.config.leader.source
        if kind == "GLOBAL_POSITION_INT" and src is LeaderSource.GLOBAL_POSITION_INT:
            fix = mav.decode_global_position_int(msg)
        elif kind == "FOLLOW_TARGET" and src is LeaderSource.FOLLOW_TARGET:
            fix = mav.decode_follow_target(msg)
        else:
            return
        if self.reference is None:  # no own fix yet: nothing to relate the leader to
            return
        sender_ms = msg.time_boot_ms if kind == "GLOBAL_POSITION_INT" else msg.timestamp
        pos = self._to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m)
        vel = None if fix.velocity is None else np.array(fix.velocity)
        self._batch.append((float(sender_ms) * 1e-3, self.clock.now(), pos, vel, fix.heading))
        self._leader_position = pos
        if vel is not None:
            self._leader_velocity = vel
        self._leader_heading = fix.heading

    def _poll_text(self) -> int:
        """NMEA / AIS lines: decoded, and stamped on arrival (no sender clock);
        how many lines were read."""
        if self.text_link is None or self.reference is None:
            return 0
        now = self.clock.now()
        lines = self.text_link.lines()
        for line in lines:
            if self.recorder is not None:
                self.recorder.write("/leader/text", {"t": now, "line": line})
            before = self.text_decoder.rejected
            fix = self.text_decoder.feed(line, now)
            if self.text_decoder.rejected > before:
                self.counters.leader_rejected += 1
            if fix is None:
                continue
            alt = self.reference[2] if fix.alt_m is None else fix.alt_m
            pos = self._to_ned(fix.lat_deg, fix.lon_deg, alt)
            vel = None if fix.velocity is None else np.array(fix.velocity)
            self._batch.append((None, now, pos, vel, fix.heading))
            self._leader_position = pos
            if vel is not None:
                self._leader_velocity = vel
            self._leader_heading = fix.heading
        return len(lines)

    def _poll_zenoh(self) -> None:
        """Zenoh states, read at the step but placed at their arrival (the wall
        clock zenoh's thread read when each came) on the node clock."""
        if self.zenoh_link is None:
            return
        before = self.zenoh_link.rejected
        items = self.zenoh_link.poll_arrivals()
        self.counters.leader_rejected += self.zenoh_link.rejected - before
        if self.reference is None:
            return
        now, wall = self.clock.now(), self.clock.wall()
        for arrived, stamp, fix in items:
            read_t = now - max(0.0, wall - arrived) * self.clock.speedup
            if self.recorder is not None:
                self.recorder.write(
                    "/leader/text", {"t": read_t, "zenoh": fix.__dict__, "stamp": stamp}
                )
            alt = self.reference[2] if fix.alt_m is None else fix.alt_m
            pos = self._to_ned(fix.lat_deg, fix.lon_deg, alt)
            vel = None if fix.velocity is None else np.array(fix.velocity)
            self._batch.append((stamp, read_t, pos, vel, fix.heading))
            self._leader_position = pos
            if vel is not None:
                self._leader_velocity = vel
            self._leader_heading = fix.heading

    def _sender_offset(self, newest: float, read: float) -> tuple[float, float]:
        """(a, b) with read − sender ≈ a + b·sender on the lower envelope: the sender
        clock's offset and rate against the node clock plus the least delay.

        The last CLOCK_WINDOW steps' newest reports are cut into CLOCK_CHUNKS parts
        and a line is fitted through each part's smallest (read − sender); with
        fewer than two parts, the smallest value seen. A newest report that lies
        CLOCK_RESYNC_S above the line restarts the fit (the clocks moved).
        """
        x = read - newest
        hist = self._clock
        back_jump = hist and newest < hist[-1][0] - CLOCK_RESYNC_S  # the sender restarted
        if hist and (back_jump or x - self._offset_at(newest) > CLOCK_RESYNC_S):
            hist.clear()
            self._fit = None
        hist.append((newest, x))
        n = len(hist)
        if n < 2 * CLOCK_CHUNKS:
            return self._offset_at(newest), 0.0
        pts = list(hist)
        size = n // CLOCK_CHUNKS
        parts = (pts[i * size : (i + 1) * size] for i in range(CLOCK_CHUNKS))
        mins = [min(part, key=lambda p: p[1]) for part in parts]
        ts = np.array([p[0] for p in mins])
        xs = np.array([p[1] for p in mins])
        tm = float(ts.mean())
        var = float(((ts - tm) ** 2).sum())
        b = 0.0 if var <= 0.0 else float(((ts - tm) * (xs - xs.mean())).sum()) / var
        b = min(max(b, -0.1), 0.1)  # a clock rate within ±10 % of the node's
        a = float(xs.mean()) - b * tm
        # never above any recent value: the envelope, not the mean
        a -= max(0.0, max(a + b * t - v for t, v in pts[-size:]))
        self._fit = (a, b)
        return a, b

    def _offset_at(self, sender_s: float) -> float:
        """The fitted read − sender at ``sender_s``; before a fit, the least value seen."""
        fit = self._fit
        if fit is None:  # set once the window holds 2·CLOCK_CHUNKS reports
            return min((v for _, v in self._clock), default=0.0)
        return fit[0] + fit[1] * sender_s

    def _stamp_batch(self) -> list[LeaderMeasurement]:
        """Stamp the leader reports read since the last step on the sender's clock.

        A report with a sender time (MAVLink ``time_boot_ms`` / ``timestamp``,
        Zenoh's stamp) is stamped ``sender + o(sender) − leader.latency_s``, with
        o the fitted lower envelope of (read time − sender time)
        (:meth:`_sender_offset`: the clocks' offset and rate plus the least
        delay), never later than its read time. So a report that waited in the
        socket (a backlog that built up while the node was not scheduled) is
        stamped when it was sent, not when it was read, and not mistaken for
        fresh data. A report without a sender time (NMEA, AIS), or whose time
        is not plausible (more than BATCH_SPAN_MAX before the newest of its
        step), is stamped with its read time minus ``leader.latency_s``. The
        read time is when :meth:`_poll` took the report off its link: between
        steps, as it arrived (:meth:`wait_reading`).
        """
        batch, self._batch = self._batch, []
        if not batch:
            return []
        latency = self.config.leader.latency_s
        timed = [(b[0], b[1]) for b in batch if b[0] is not None]
        newest, newest_read = max(timed, default=(0.0, 0.0))
        a = b = 0.0
        if timed:
            a, b = self._sender_offset(newest, newest_read)
        out = []
        for sender_s, read_t, pos, vel, heading in batch:
            back = -1.0 if sender_s is None else newest - sender_s
            if sender_s is not None and 0.0 <= back <= BATCH_SPAN_MAX:
                o = a + b * sender_s
                stamp = min(sender_s + o, read_t) - latency
            else:
                stamp = read_t - latency
            m = LeaderMeasurement(stamp=stamp, position=pos, velocity=vel, heading=heading)
            if not m.is_finite():
                self.counters.leader_rejected += 1
                continue
            self.counters.leader_reports += 1
            out.append(m)
        return out

    def _request_streams(self) -> None:
        """Ask for the position streams at 10 Hz until they arrive (every 5 s of silence)."""
        now = self.clock.now()
        if now - self._last_own_message < 2.0 or now - self._last_stream_request < 5.0:
            return
        self._last_stream_request = now
        v = self.config.vehicle
        for mid in (
            mav.MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
            mav.MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            mav.MAV.MAVLINK_MSG_ID_ATTITUDE,
        ):
            mav.request_message_interval(self.vehicle, v.sysid, v.compid, mid, STREAM_HZ)
        self.event("request_streams", rate_hz=STREAM_HZ)

    def _publish_own(self) -> None:
        """The newest own fix on Zenoh (``[publish]``), once, at most ``rate_hz``
        (:func:`publish_due`); the heading null until an ATTITUDE has arrived."""
        own, pub = self.own, self.config.publish
        if self.zenoh_out is None or pub is None or own.fix is None:
            return
        lat, lon, alt, stamp = own.fix
        if stamp <= self._published_stamp:
            return
        due, self._next_publish = publish_due(stamp, self._next_publish, 1.0 / pub.rate_hz)
        if not due:
            return
        from flexfollow.runtime.zenoh_io import encode_state

        state = self.own_state()
        assert state is not None  # a fix is there
        heading = own.heading if own.attitude_seen else None
        self.zenoh_out.put(encode_state(stamp, lat, lon, alt, state.velocity.tolist(), heading))
        self._published_stamp = stamp
        self.counters.own_published += 1

    def own_state(self, now: float | None = None) -> VehicleState | None:
        """The own vehicle at ``now`` (the node clock's, by default): the newest fix
        carried forward by its velocity over its age, at most OWN_AGE_MAX_S of it,
        as the leader's estimate is carried to now (a 10 Hz fix read by a 10 Hz
        loop is 0-100 ms old at the step)."""
        own = self.own
        if own.position is None or own.velocity is None:
            return None
        if now is None:
            now = self.clock.now()
        v = own.velocity
        if own.lpn_velocity is not None and now - own.lpn_t < 0.5:
            v = own.lpn_velocity
        position = own.position
        if own.fix is not None:
            age = min(now - own.fix[3], OWN_AGE_MAX_S)
            if age > 0.0:
                position = position + v * age
        return VehicleState(position, v, own.heading, own.yaw_rate)

    # -- control -------------------------------------------------------------------
    def _update_formation(self) -> None:
        """Fixed north/east offsets: Ψ from north = the configured bearing (FOLL_OFS_TYPE 0)."""
        if self.config.formation.offset_frame is not OffsetFrame.NORTH_EAST:
            return
        v = self._leader_velocity
        if v is None or math.hypot(v[0], v[1]) < 0.2:
            return
        course = math.degrees(math.atan2(v[1], v[0]))
        want = (self.config.formation.bearing_deg - course) % 360.0
        if abs(float(wrap_deg(want - self.follower.formation.bearing_deg))) > 0.5:
            f = self.follower.formation
            self.follower.set_formation(Formation(f.distance, want, f.elevation_deg))

    def _geofence(self, nu: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, bool]:
        """ν with the fence applied at the own ``position`` (the law's, carried forward)."""
        gf = self.config.geofence
        if gf is None or self._fence_center is None:
            return nu, False
        clipped = False
        r = position - self._fence_center
        r[2] = 0.0
        dist = float(np.hypot(r[0], r[1]))
        if dist > gf.radius_m:
            # Outside: the radial part of ν becomes a return at FENCE_GAIN·(excess)
            # (at most u_max) whenever ν would not bring the vehicle back faster.
            out = r / dist
            radial = float(nu @ out)
            back = -min(self.config.limits.max_speed_mps, FENCE_GAIN * (dist - gf.radius_m))
            if radial > back:
                nu = nu + (back - radial) * out
                clipped = True
        if gf.max_depth_m is not None and position[2] > gf.max_depth_m and nu[2] > 0.0:
            nu = nu.copy()
            nu[2] = 0.0
            clipped = True
        return nu, clipped

    def _yaw(self, cmd: Command, position: np.ndarray) -> float | None:
        mode = self.config.formation.yaw
        if mode is YawDemand.NONE:
            return None
        if mode is YawDemand.PATH:
            return cmd.course
        if mode is YawDemand.LEADER_HEADING:
            if self._leader_heading is not None:
                return self._leader_heading
            v = self._leader_velocity
            return None if v is None else math.atan2(v[1], v[0]) % (2 * math.pi)
        p, q = position, self._leader_position
        if q is None:
            return None
        return math.atan2(q[1] - p[1], q[0] - p[0]) % (2 * math.pi)

    def _send_setpoint(self, t: float, cmd: Command, own: VehicleState) -> None:
        nu, clipped = self._geofence(np.asarray(cmd.velocity, dtype=np.float64), own.position)
        vmax = self.config.limits.max_vertical_speed_mps
        if vmax is not None:
            nu = nu.copy()
            nu[2] = max(-vmax, min(vmax, float(nu[2])))
        if clipped:
            self.counters.geofence_clips += 1
        acc = None
        if self.config.vehicle.sends_acceleration and cmd.acceleration is not None:
            a = np.asarray(cmd.acceleration, dtype=np.float64)
            if np.all(np.isfinite(a)) and not clipped:
                acc = (float(a[0]), float(a[1]), float(a[2]))
        yaw = self._yaw(cmd, own.position)
        velocity = (float(nu[0]), float(nu[1]), float(nu[2]))
        mask = mav.send_velocity_setpoint(
            self.vehicle,
            self.config.vehicle.sysid,
            self.config.vehicle.compid,
            round(t * 1000.0),
            velocity,
            acceleration=acc,
            yaw=yaw,
        )
        self.counters.setpoints += 1
        g = cmd.guidance
        if self.recorder is not None:
            self.recorder.write(
                "/follow/command",
                {
                    "t": t,
                    "velocity": velocity,
                    "acceleration": acc,
                    "yaw": yaw,
                    "type_mask": mask,
                    "status": cmd.status.value,
                    "geofence_clipped": clipped,
                    # the law's view: l = E − r_f [m, NED] (null while lost), the
                    # own position it used and the safety layer's action
                    "error": None if g is None else [float(x) for x in g.error],
                    # E = r_l + D [m, NED] and its feed-forward velocity v_E [m/s]
                    "slot": None if g is None else [float(x) for x in g.equilibrium],
                    "slot_velocity": None
                    if g is None or g.slot_velocity is None
                    else [float(x) for x in g.slot_velocity],
                    "own_position": [float(x) for x in own.position],
                    "safety": cmd.safety.name.lower(),
                },
            )

    def _send_stop(self, t: float) -> None:
        mav.send_velocity_setpoint(
            self.vehicle,
            self.config.vehicle.sysid,
            self.config.vehicle.compid,
            round(t * 1000.0),
            (0.0, 0.0, 0.0),
        )

    def _own_fix_stale(self, t: float) -> bool:
        """With the own fix older than OWN_STALE_S: the stop set-point, counted, and
        an event when it starts and when fixes return. The law is not run on a
        position that no longer moves with the vehicle."""
        age = (self.clock.wall() - self.own.fix_wall) * self.clock.speedup
        stale = age > OWN_STALE_S
        if stale != self._own_stale:
            self._own_stale = stale
            if stale:
                self.event("own_fix_stale", level=logging.WARNING, age_s=round(age, 2))
            else:
                self.event("own_fix_back", t=round(t, 2))
        if stale:
            self.counters.own_stale_steps += 1
            self._send_stop(t)
        return stale

    def _wanted_mode(self) -> int:
        mode = Mode.OFFBOARD if self.autopilot is Autopilot.PX4 else Mode.GUIDED
        return mav.mode_number(self.autopilot, self.frame, mode)

    def _mode_logic(self, t: float) -> None:
        v = self.config.vehicle
        own = self.own
        if own.mode is None or self._handback_sent:
            return
        if self._streaming_since is None:
            return
        streamed = t - self._streaming_since
        want = self._wanted_mode()
        if (
            v.allow_mode_change
            and own.mode != want
            and streamed >= self.config.node.prestream_s
            and t - self._last_mode_request >= 1.0
        ):
            self._last_mode_request = t
            self.counters.mode_requests += 1
            mav.send_set_mode(self.vehicle, v.sysid, v.compid, self.autopilot, want)
            self.event("request_mode", mode=mav.mode_name(self.autopilot, self.frame, want))
        if (
            v.allow_arm
            and not own.armed
            and (own.mode == want or not v.allow_mode_change)
            and t - self._last_arm_request >= 1.0
        ):
            self._last_arm_request = t
            self.counters.arm_requests += 1
            mav.send_arm(self.vehicle, v.sysid, v.compid, True)
            self.event("request_arm")

    def _handback(self, t: float, status: FollowerStatus) -> None:
        fs = self.config.failsafe
        if status is not FollowerStatus.LOST:
            self._lost_since = None
            return
        if self._lost_since is None:
            self._lost_since = t
        if fs.handback_after_s is None or self._handback_sent:
            return
        if t - self._lost_since >= fs.handback_after_s and self._streaming_since is not None:
            mode = Mode.HOLD if fs.handback_mode is Handback.HOLD else Mode.RTL
            number = mav.mode_number(self.autopilot, self.frame, mode)
            v = self.config.vehicle
            mav.send_set_mode(self.vehicle, v.sysid, v.compid, self.autopilot, number)
            self._handback_sent = True
            self._handback_mode = number
            self.counters.handed_back = True
            self.event(
                "handback", level=logging.WARNING, mode=mode.value, lost_for_s=t - self._lost_since
            )

    def step(self) -> Command | None:
        """One control step: read, update, send. Returns the command (None before a fix)."""
        self._poll(self.vehicle, "vehicle")
        if self.leader_link is not None:
            self._poll(self.leader_link, "leader")
        self._poll_text()
        self._poll_zenoh()
        t = self.clock.now()
        reports = self._stamp_batch()
        self.last_reports = reports
        self._publish_own()
        if t - self._last_heartbeat >= 1.0:
            self._last_heartbeat = t
            mav.send_heartbeat_gcs(self.vehicle)
        if self._handback_sent:
            # After a hand-back the autopilot is in charge; keep a PX4 stream only
            # until it has left OFFBOARD (it would raise an offboard-loss failsafe).
            if self.autopilot is Autopilot.PX4 and self.own.mode == self._wanted_mode():
                self._send_stop(t)
            return None
        own = self.own_state(t)
        if own is None:
            return None
        if self._own_fix_stale(t):
            return None
        self._update_formation()
        cmd = self.follower.update(t, own, reports)
        if self._streaming_since is None:
            self._streaming_since = t
        self._send_setpoint(t, cmd, own)
        self.last_command = cmd
        status = cmd.status
        self.counters.status[status.value] = self.counters.status.get(status.value, 0) + 1
        if status is not self._last_status:
            level = logging.WARNING if status is FollowerStatus.LOST else logging.INFO
            self.event("leader_status", level=level, status=status.value, t=round(t, 2))
            self._last_status = status
        self._mode_logic(t)
        self._handback(t, status)
        if t - self._last_status_log >= self.config.node.status_interval_s:
            self._last_status_log = t
            g = cmd.guidance
            self.event(
                "status",
                t=round(t, 2),
                status=status.value,
                speed=round(cmd.speed, 3),
                course_deg=round(math.degrees(cmd.course), 1),
                error_m=None if g is None else round(float(np.linalg.norm(g.error)), 2),
                leader_reports=self.counters.leader_reports,
            )
        return cmd

    def run(self) -> NodeCounters:
        """Loop until ``stop_event`` (a signal) or ``node.duration_s``; then stop and close."""
        node = self.config.node
        period = 1.0 / (node.rate_hz * node.speedup)
        self.event(
            "start",
            vehicle=self.config.vehicle.url,
            leader=self.config.leader.url or "vehicle link",
            rate_hz=node.rate_hz,
            gains=repr(self.follower.gains),
        )
        t_start = self.clock.now()
        next_wall = time.monotonic()
        try:
            while not self.stop_event.is_set():
                self.step()
                if node.duration_s is not None and self.clock.now() - t_start >= node.duration_s:
                    break
                next_wall += period
                if next_wall > time.monotonic():
                    self.wait_reading(next_wall)
                else:
                    next_wall = time.monotonic()
        finally:
            self.shutdown()
        return self.counters

    def wait_reading(self, until: float) -> None:
        """Until the wall time ``until`` (``time.monotonic``) or a stop: read each
        message on the MAVLink links and the NMEA / AIS socket as it arrives.

        So its read time (:meth:`_stamp_batch`, the own vehicle's clock, the
        recording) is its arrival, within the scheduler's wake-up, not the next
        step's. Zenoh's states are taken at the step, placed at the arrival
        zenoh's thread noted; NMEA / AIS lines before the first own fix, and a
        link with no socket to wait on, are read at the step. A socket that
        reports data but yields none (a TCP peer gone) is left to the step for
        the rest of this wait; a socket that fails (closed, replaced by a
        reconnect) ends the wait in a sleep. A new own fix goes out on Zenoh
        (``[publish]``) as it is read.
        """
        quiet: set[int] = set()
        while not self.stop_event.is_set():
            left = until - time.monotonic()
            if left <= 0.0:
                return
            readers = {fd: r for fd, r in self._readers().items() if fd not in quiet}
            if not readers:
                self.stop_event.wait(left)
                return
            try:
                # at most 50 ms at a time, so a stop (a signal) is seen promptly
                ready, _, _ = select.select(list(readers), [], [], min(left, 0.05))
            except (OSError, ValueError):
                self.stop_event.wait(max(0.0, until - time.monotonic()))
                return
            for fd in ready:
                if readers[fd]() == 0:
                    quiet.add(fd)
            if ready:
                self._publish_own()

    def _readers(self) -> dict[int, Callable[[], int]]:
        """File descriptor → its reader, for the links that have a socket now (a
        reconnected TCP link has a new one)."""
        readers: dict[int, Callable[[], int]] = {}
        for conn, link in ((self.vehicle, "vehicle"), (self.leader_link, "leader")):
            fd = _link_fd(conn)
            if fd is not None:
                readers[fd] = functools.partial(self._poll, conn, link)
        # text lines are read only once there is an own fix (a reference) to place
        # them in; until then the step reads them, and waiting on them would spin
        if self.reference is not None:
            fd = _link_fd(self.text_link, "sock")
            if fd is not None:
                readers[fd] = self._poll_text
        return readers

    def shutdown(self) -> None:
        """A stop set-point (unless handed back), the recording finished, the links closed."""
        t = self.clock.now()
        if not self._handback_sent and self._streaming_since is not None:
            for _ in range(STOP_REPEATS):
                self._send_stop(t)
                time.sleep(0.02)
        self.event("shutdown", t=round(t, 2), **_summary(self.counters))
        if self.recorder is not None:
            self.recorder.close()
        for conn in (self.vehicle, self.leader_link, self.text_link, self.zenoh_link,
                     self.zenoh_out):  # fmt: skip
            if conn is not None:
                # each its own chance: a link that fails to close (OSError, or
                # zenoh's own errors) does not keep the others open
                with contextlib.suppress(Exception):
                    conn.close()


def _link_fd(conn: Any, attr: str = "port") -> int | None:
    """The file descriptor to wait on for ``conn``: its ``attr`` object's (a
    pymavlink link's socket or serial port, which a TCP reconnect replaces),
    else its ``fd``; None without one."""
    if conn is None:
        return None
    obj = getattr(conn, attr, None)
    fileno = getattr(obj, "fileno", None)
    fd: Any = getattr(conn, "fd", None)
    if callable(fileno):
        try:
            fd = fileno()
        except (OSError, ValueError):
            return None
    return fd if isinstance(fd, int) and not isinstance(fd, bool) and fd >= 0 else None


def _refuse_unsigned(mav_obj: Any, msg_id: int) -> bool:
    del mav_obj, msg_id
    return False


PUBLISH_SLACK_S = 0.05
"""[s] how early a fix may be and still take the next publishing slot: half the
period of the 10 Hz own streams, so their jitter does not drop fixes."""


def publish_due(stamp: float, next_slot: float, period: float) -> tuple[bool, float]:
    """(publish this fix?, the next slot) for fixes stamped ``stamp`` [s] and
    ``period`` = 1 / rate_hz: slots on a fixed grid, a fix taking the slot it is
    at most ``min(PUBLISH_SLACK_S, period / 2)`` early for; after a gap of more
    than a period the grid starts again at the fix."""
    slack = min(PUBLISH_SLACK_S, 0.5 * period)
    if stamp < next_slot - slack:
        return False, next_slot
    if stamp > next_slot + period:  # the first fix, or after a gap
        return True, stamp + period
    return True, next_slot + period


def _summary(c: NodeCounters) -> dict[str, Any]:
    return {
        "setpoints": c.setpoints,
        "leader_reports": c.leader_reports,
        "leader_rejected": c.leader_rejected,
        "own_published": c.own_published,
        "own_stale_steps": c.own_stale_steps,
        "geofence_clips": c.geofence_clips,
        "status_counts": dict(c.status),
        "handed_back": c.handed_back,
    }


def configure_logging(level: int = logging.INFO) -> None:
    """Structured (JSON-lines) logs on stderr for the runtime's logger."""
    handler = logging.StreamHandler()
    handler.setFormatter(JsonFormatter())
    log.handlers[:] = [handler]
    log.setLevel(level)
    log.propagate = False
