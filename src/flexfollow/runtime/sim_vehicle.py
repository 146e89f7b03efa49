"""A simulator vehicle behind a MAVLink face that behaves like ArduPilot in GUIDED.

``flexfollow sim-vehicle`` runs one of the simulator's models
(:data:`flexfollow.registry.VEHICLES`) in real time (or ``speedup``
times faster) and answers MAVLink as ArduPilot Rover (marine models), Copter
(``multirotor``) or Sub (``remus100``) do in the parts the runtime uses:

* HEARTBEAT at 1 Hz: ``MAV_AUTOPILOT_ARDUPILOTMEGA``, the firmware's mode
  number in ``custom_mode``, ``MAV_MODE_FLAG_SAFETY_ARMED`` while armed.
* Streams at ``stream_hz`` (10 Hz by default, changeable per message with
  MAV_CMD_SET_MESSAGE_INTERVAL): GLOBAL_POSITION_INT, LOCAL_POSITION_NED
  (about the home point), ATTITUDE. ``time_boot_ms`` is the simulation time.
* Modes (MAV_CMD_DO_SET_MODE or SET_MODE): MANUAL, HOLD, GUIDED, RTL (FOLLOW
  is refused: the vehicle face has no follow mode). Arming with
  MAV_CMD_COMPONENT_ARM_DISARM. Every command is answered with COMMAND_ACK.
* SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED with velocity
  (position ignored), taken in GUIDED while armed; as on ArduPilot, the
  vehicle stops when no set-point has arrived for ``setpoint_timeout``
  (3 s). Rover takes (vx, vy) as course and speed and ignores vz; a Rover
  set-point that carries an acceleration is refused (counted), like ArduRover
  4.6's GUIDED, which only takes velocity-only masks; Copter and Sub ignore
  the acceleration (the model's autopilot has no feed-forward input).
* Not armed, MANUAL or HOLD: the demand is zero (the vehicle drifts to a stop).
  RTL: back to home at half the top speed, stopping within 2 m.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexfollow import defaults, geodesy
from flexfollow.angles import wrap_pi
from flexfollow.runtime import mav
from flexfollow.runtime.mav import MAV, Autopilot, Frame, Mode
from flexfollow.sim.integrate import stepper
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import CALM, Vehicle

DEFAULT_HOME = (-35.363261, 149.165230, 584.0)
"""ArduPilot SITL's default home (lat°, lon°, alt m AMSL), for a familiar map."""

MARINE_MODELS = frozenset({"otter", "cybership2", "telemetron", "simple_marine"})


def frame_of(model: str) -> Frame:
    """Which ArduPilot firmware the vehicle face imitates for a simulator model."""
    if model == "multirotor":
        return Frame.COPTER
    if model == "remus100":
        return Frame.SUB
    return Frame.ROVER


_MAV_TYPE = {
    Frame.ROVER: MAV.MAV_TYPE_SURFACE_BOAT,
    Frame.COPTER: MAV.MAV_TYPE_QUADROTOR,
    Frame.SUB: MAV.MAV_TYPE_SUBMARINE,
}
_STREAM_IDS = (
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    MAV.MAVLINK_MSG_ID_ATTITUDE,
)


@dataclass(frozen=True)
class SimVehicleConfig:
    """What ``flexfollow sim-vehicle`` runs.

    Attributes:
        model: a simulator model name (``otter``, ``simple_marine``, ``multirotor``, …).
        url: pymavlink connection string (``udpin:127.0.0.1:14551`` listens).
        sysid: the vehicle's MAVLink system id.
        home: (lat°, lon°, alt m AMSL) of the local NED origin.
        start: (3,) NED start position [m] about ``home``.
        heading_deg: start heading [deg].
        speedup: simulated seconds per wall-clock second (> 0).
        dt: integration step [s].
        stream_hz: rate of the position streams [Hz].
        setpoint_timeout: [s] without a set-point after which GUIDED stops.
        armed: start armed (a test convenience; ArduPilot boots disarmed).
        mode: the mode at start.
    """

    model: str = "otter"
    url: str = "udpin:127.0.0.1:14551"
    sysid: int = 1
    home: tuple[float, float, float] = DEFAULT_HOME
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    heading_deg: float = 0.0
    speedup: float = 1.0
    dt: float = defaults.STEP
    stream_hz: float = 10.0
    setpoint_timeout: float = 3.0
    armed: bool = False
    mode: Mode = Mode.MANUAL

    def __post_init__(self) -> None:
        from flexfollow.registry import VEHICLES as MODELS

        if self.model not in MODELS:
            raise ValueError(f"model must be one of {sorted(MODELS)}, got {self.model!r}")
        if not (1 <= self.sysid <= 255):
            raise ValueError(f"sysid must be in 1..255, got {self.sysid!r}")
        for name in ("speedup", "dt", "stream_hz", "setpoint_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        geodesy.as_reference(self.home)
        mav.mode_number(Autopilot.ARDUPILOT, frame_of(self.model), self.mode)


@dataclass
class SimVehicleCounters:
    """What the vehicle face received (for tests and the exit summary)."""

    setpoints: int = 0
    setpoints_refused: int = 0
    setpoints_ignored: int = 0
    """Accepted on the wire but not acted on (not GUIDED or not armed)."""
    timeouts: int = 0
    commands: dict[int, int] = field(default_factory=dict)
    mode_changes: int = 0


class SimVehicle:
    """One simulated vehicle with its MAVLink face (see the module docstring)."""

    def __init__(self, config: SimVehicleConfig, *, conn: Any | None = None) -> None:
        from flexfollow.registry import VEHICLES as MODELS

        self.config = config
        self.frame = frame_of(config.model)
        self.vehicle: Vehicle = MODELS[config.model].factory(0.0)
        self.model = self.vehicle.model
        self._step = stepper(self.model)
        self.autopilot = self.vehicle.make_autopilot()
        self.x = np.asarray(
            self.model.initial_state(
                np.asarray(config.start, dtype=np.float64), math.radians(config.heading_deg), 0.0
            ),
            dtype=np.float64,
        )
        self.t = 0.0
        self.armed = config.armed
        self.mode = config.mode
        self.counters = SimVehicleCounters()
        self._setpoint: tuple[float, float, float] | None = None
        self._setpoint_t = -math.inf
        self._timed_out = True
        self._last_course = math.radians(config.heading_deg)
        self._intervals = {mid: 1.0 / config.stream_hz for mid in _STREAM_IDS}
        self._next: dict[int | str, float] = {}
        self.conn = (
            conn
            if conn is not None
            else mav.connect(config.url, source_system=config.sysid, source_component=1)
        )
        self.state: VehicleState = self.model.observe(self.x, CALM)

    # -- the MAVLink face ----------------------------------------------------
    def _mode_number(self, mode: Mode) -> int:
        return mav.mode_number(Autopilot.ARDUPILOT, self.frame, mode)

    def _mode_from_number(self, number: int) -> Mode | None:
        for mode in (Mode.MANUAL, Mode.HOLD, Mode.GUIDED, Mode.RTL):
            try:
                if self._mode_number(mode) == number:
                    return mode
            except ValueError:
                continue
        return None

    def _ack(self, command: int, result: int) -> None:
        self.conn.mav.command_ack_send(command, result)

    def _set_mode(self, number: int) -> bool:
        mode = self._mode_from_number(number)
        if mode is None:
            return False
        if mode is not self.mode:
            self.counters.mode_changes += 1
        self.mode = mode
        return True

    def handle(self, msg: Any) -> None:
        """Act on one received message."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        target = getattr(msg, "target_system", self.config.sysid)
        if target not in (0, self.config.sysid):
            return
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._handle_setpoint(msg)
        elif kind == "SET_MODE":
            self._set_mode(int(msg.custom_mode))
        elif kind == "COMMAND_LONG":
            self._handle_command(msg)

    def _handle_setpoint(self, msg: Any) -> None:
        mask = int(msg.type_mask)
        acceptable = (
            msg.coordinate_frame == MAV.MAV_FRAME_LOCAL_NED
            and not mav.ignores_velocity(mask)
            and not mav.carries_position(mask)
            and not (self.frame is Frame.ROVER and mav.carries_acceleration(mask))
        )
        values = (float(msg.vx), float(msg.vy), float(msg.vz))
        if not acceptable or not all(math.isfinite(v) for v in values):
            self.counters.setpoints_refused += 1
            return
        self.counters.setpoints += 1
        if self.mode is not Mode.GUIDED or not self.armed:
            self.counters.setpoints_ignored += 1
            return
        if self.frame is Frame.ROVER:
            values = (values[0], values[1], 0.0)
        self._setpoint = values
        self._setpoint_t = self.t
        self._timed_out = False

    def _handle_command(self, msg: Any) -> None:
        cmd = int(msg.command)
        self.counters.commands[cmd] = self.counters.commands.get(cmd, 0) + 1
        result = MAV.MAV_RESULT_ACCEPTED
        if cmd == MAV.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
            if not self.armed:
                self._setpoint = None
        elif cmd == MAV.MAV_CMD_DO_SET_MODE:
            if not self._set_mode(round(msg.param2)):
                result = MAV.MAV_RESULT_DENIED
        elif cmd == MAV.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, interval_us = round(msg.param1), msg.param2
            if mid in self._intervals and interval_us > 0:
                self._intervals[mid] = interval_us * 1e-6
            elif mid in self._intervals and interval_us < 0:
                self._intervals[mid] = math.inf
            else:
                result = MAV.MAV_RESULT_UNSUPPORTED
        elif cmd in (MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            result = MAV.MAV_RESULT_UNSUPPORTED
        else:
            result = MAV.MAV_RESULT_UNSUPPORTED
        self._ack(cmd, result)

    def _demand(self) -> tuple[float, float, float]:
        """The velocity the vehicle's own loop is asked for now (NED, m/s)."""
        if not self.armed:
            return (0.0, 0.0, 0.0)
        if self.mode is Mode.GUIDED and self._setpoint is not None:
            if self.t - self._setpoint_t > self.config.setpoint_timeout:
                if not self._timed_out:
                    self.counters.timeouts += 1
                    self._timed_out = True
                return (0.0, 0.0, 0.0)
            return self._setpoint
        if self.mode is Mode.RTL:
            to_home = -self.state.position
            if self.frame is Frame.ROVER:
                to_home[2] = 0.0
            dist = float(np.linalg.norm(to_home))
            if dist < 2.0:
                return (0.0, 0.0, 0.0)
            v = to_home * (0.5 * self.vehicle.max_speed / dist)
            return (float(v[0]), float(v[1]), float(v[2]))
        return (0.0, 0.0, 0.0)

    # -- streams -------------------------------------------------------------
    def _due(self, key: int | str, interval: float) -> bool:
        """True once per ``interval`` of simulated time (no drift from the step size)."""
        due = self._next.get(key, 0.0)
        if self.t + 1e-9 < due:
            return False
        self._next[key] = due + interval if self.t < due + interval else self.t + interval
        return True

    def _send_streams(self) -> None:
        ms = round(self.t * 1000.0)
        s = self.state
        if self._due("heartbeat", 1.0):
            base = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if self.armed:
                base |= MAV.MAV_MODE_FLAG_SAFETY_ARMED
            if self.mode is Mode.GUIDED:
                base |= MAV.MAV_MODE_FLAG_GUIDED_ENABLED
            self.conn.mav.heartbeat_send(
                _MAV_TYPE[self.frame],
                MAV.MAV_AUTOPILOT_ARDUPILOTMEGA,
                base,
                self._mode_number(self.mode),
                MAV.MAV_STATE_ACTIVE if self.armed else MAV.MAV_STATE_STANDBY,
            )
        gpi, lpn, att = _STREAM_IDS
        if self._due(gpi, self._intervals[gpi]):
            lat, lon, alt = geodesy.ned_to_geodetic(s.position, self.config.home)
            mav.send_global_position_int(
                self.conn,
                ms,
                float(lat),
                float(lon),
                float(alt),
                float(alt) - self.config.home[2],
                (float(s.velocity[0]), float(s.velocity[1]), float(s.velocity[2])),
                s.heading,
            )
        if self._due(lpn, self._intervals[lpn]):
            p, v = s.position, s.velocity
            self.conn.mav.local_position_ned_send(
                ms, float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2])
            )
        if self._due(att, self._intervals[att]):
            yaw = wrap_pi(s.heading)  # MAVLink's yaw in (−π, π]
            self.conn.mav.attitude_send(ms, 0.0, 0.0, yaw, 0.0, 0.0, s.yaw_rate)

    # -- the loop ------------------------------------------------------------
    def poll(self) -> None:
        """Handle every message waiting on the link (never blocks)."""
        for _ in range(1000):
            msg = self.conn.recv_msg()
            if msg is None:
                return
            self.handle(msg)

    def step(self) -> None:
        """Advance the simulation by one ``dt``: streams, demand, autopilot, model."""
        dt = self.config.dt
        self.state = self.model.observe(self.x, CALM)
        self._send_streams()
        v = self._demand()
        speed = math.hypot(v[0], v[1])
        if speed > 1e-6:
            self._last_course = math.atan2(v[1], v[0])
        sp = Command.from_velocity(
            self.t, np.array(v), fallback_course=self._last_course % (2 * math.pi)
        )
        u = np.asarray(self.autopilot.command(self.t, dt, self.state, sp), dtype=np.float64)
        self.x = self._step(self.t, self.x, u, CALM, dt)
        if not np.all(np.isfinite(self.x)):
            raise RuntimeError(f"sim-vehicle: the state became non-finite at t={self.t:.2f} s")
        self.t += dt

    def run(
        self,
        duration: float | None = None,
        *,
        stop: threading.Event | None = None,
        on_step: Callable[[SimVehicle], None] | None = None,
    ) -> None:
        """Run paced to the wall clock (× speedup) until ``duration`` or ``stop``."""
        dt = self.config.dt
        wall_dt = dt / self.config.speedup
        start = time.monotonic()
        k = 0
        while (duration is None or self.t < duration) and not (stop and stop.is_set()):
            self.poll()
            self.step()
            if on_step is not None:
                on_step(self)
            k += 1
            target = start + k * wall_dt
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -1.0:  # far behind (a loaded machine): do not race to catch up
                start = time.monotonic() - k * wall_dt

    def close(self) -> None:
        self.conn.close()
