"""MAVLink plumbing shared by the follower node, the simulated vehicle and the leader publisher.

Everything here is MAVLink 2 (``MAVLINK20=1`` is set before pymavlink is
imported). Units on the wire follow the MAVLink common message set:

* ``GLOBAL_POSITION_INT`` (#33): ``lat``/``lon`` [degE7], ``alt`` [mm, AMSL],
  ``relative_alt`` [mm], ``vx``/``vy``/``vz`` [cm/s, NED], ``hdg`` [cdeg,
  65535 = unknown], ``time_boot_ms`` [ms].
* ``LOCAL_POSITION_NED`` (#32): ``x``/``y``/``z`` [m], ``vx``/``vy``/``vz`` [m/s].
* ``ATTITUDE`` (#30): ``roll``/``pitch``/``yaw`` [rad], rates [rad/s].
* ``FOLLOW_TARGET`` (#144): ``lat``/``lon`` [degE7], ``alt`` [m AMSL],
  ``vel`` [m/s NED], ``acc`` [m/s² NED], ``attitude_q`` (w, x, y, z),
  ``est_capabilities`` bits (1 position, 2 velocity, 4 acceleration,
  8 attitude, 16 rates).
* ``SET_POSITION_TARGET_LOCAL_NED`` (#84): frame ``MAV_FRAME_LOCAL_NED``,
  the velocity-only type mask :data:`MASK_VELOCITY` (3527), with
  acceleration :data:`MASK_VELOCITY_ACCEL`, each optionally with yaw.

Mode numbers are ArduPilot's (Rover, Copter, Sub) and PX4's custom modes
(main mode in bits 16-23, sub mode in bits 24-31).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # (MAVLINK20 must be set first)

MAV = mavutil.mavlink
"""The generated MAVLink 2 module (constants, message classes)."""

# --- SET_POSITION_TARGET_LOCAL_NED type masks (a set bit means "ignore") ---
_IGNORE_POS = 1 | 2 | 4
_IGNORE_VEL = 8 | 16 | 32
_IGNORE_ACC = 64 | 128 | 256
_IGNORE_YAW = 1024
_IGNORE_YAW_RATE = 2048
MASK_VELOCITY = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW | _IGNORE_YAW_RATE
"""3527: velocity only (the form ArduPilot Rover, Copter, Sub and PX4 all take)."""
MASK_VELOCITY_ACCEL = _IGNORE_POS | _IGNORE_YAW | _IGNORE_YAW_RATE
"""3079: velocity with acceleration feed-forward (Copter, PX4; Rover refuses it)."""
assert MASK_VELOCITY == 3527 and MASK_VELOCITY_ACCEL == 3079

UNKNOWN_HEADING_CDEG = 65535
"""GLOBAL_POSITION_INT.hdg when the heading is unknown."""

FT_POSITION, FT_VELOCITY, FT_ACCELERATION, FT_ATTITUDE = 1, 2, 4, 8
"""FOLLOW_TARGET.est_capabilities bits."""


def ignores_velocity(type_mask: int) -> bool:
    return bool(type_mask & _IGNORE_VEL)


def carries_position(type_mask: int) -> bool:
    return (type_mask & _IGNORE_POS) != _IGNORE_POS


def carries_acceleration(type_mask: int) -> bool:
    return (type_mask & _IGNORE_ACC) != _IGNORE_ACC


def carries_yaw(type_mask: int) -> bool:
    return not type_mask & _IGNORE_YAW


class Autopilot(StrEnum):
    """Which autopilot the node talks to."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class Frame(StrEnum):
    """Which ArduPilot firmware (mode numbers differ); PX4 uses one table."""

    ROVER = "rover"
    """ArduRover, rover or boat frame."""
    COPTER = "copter"
    SUB = "sub"


class Mode(StrEnum):
    """The modes the runtime uses, by name (numbers in :func:`mode_number`)."""

    MANUAL = "manual"
    HOLD = "hold"
    GUIDED = "guided"
    RTL = "rtl"
    FOLLOW = "follow"
    LAND = "land"
    OFFBOARD = "offboard"


_ARDUPILOT_MODES: dict[Frame, dict[Mode, int]] = {
    # ArduRover: MANUAL 0, HOLD 4, FOLLOW 6, RTL 11, GUIDED 15.
    Frame.ROVER: {Mode.MANUAL: 0, Mode.HOLD: 4, Mode.FOLLOW: 6, Mode.RTL: 11, Mode.GUIDED: 15},
    # ArduCopter: STABILIZE 0, GUIDED 4, LOITER 5 (hold), RTL 6, LAND 9, FOLLOW 23.
    Frame.COPTER: {
        Mode.MANUAL: 0,
        Mode.GUIDED: 4,
        Mode.HOLD: 5,
        Mode.RTL: 6,
        Mode.LAND: 9,
        Mode.FOLLOW: 23,
    },
    # ArduSub: MANUAL 19, GUIDED 4, POSHOLD 16 (hold), SURFACE 9 (the nearest to RTL).
    Frame.SUB: {Mode.MANUAL: 19, Mode.GUIDED: 4, Mode.HOLD: 16, Mode.RTL: 9},
}


class _Px4Main(IntEnum):
    MANUAL = 1
    POSCTL = 3
    AUTO = 4
    OFFBOARD = 6


_PX4_AUTO_LOITER, _PX4_AUTO_RTL, _PX4_AUTO_LAND, _PX4_AUTO_FOLLOW = 3, 5, 6, 8


def _px4(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


_PX4_MODES: dict[Mode, int] = {
    Mode.MANUAL: _px4(_Px4Main.MANUAL),
    Mode.HOLD: _px4(_Px4Main.AUTO, _PX4_AUTO_LOITER),
    Mode.RTL: _px4(_Px4Main.AUTO, _PX4_AUTO_RTL),
    Mode.LAND: _px4(_Px4Main.AUTO, _PX4_AUTO_LAND),
    Mode.FOLLOW: _px4(_Px4Main.AUTO, _PX4_AUTO_FOLLOW),
    Mode.OFFBOARD: _px4(_Px4Main.OFFBOARD),
    Mode.GUIDED: _px4(_Px4Main.OFFBOARD),  # PX4's equivalent of GUIDED
}


def mode_number(autopilot: Autopilot, frame: Frame, mode: Mode) -> int:
    """The ``custom_mode`` of ``mode`` (raises ValueError where the firmware has none)."""
    table = _PX4_MODES if autopilot is Autopilot.PX4 else _ARDUPILOT_MODES[frame]
    if mode not in table:
        raise ValueError(f"{autopilot.value} {frame.value} has no {mode.value} mode")
    return table[mode]


def mode_name(autopilot: Autopilot, frame: Frame, custom_mode: int) -> str:
    """A readable name for a heartbeat's ``custom_mode``."""
    table = _PX4_MODES if autopilot is Autopilot.PX4 else _ARDUPILOT_MODES[frame]
    for mode, number in table.items():
        if number == custom_mode:
            return mode.value
    return f"mode {custom_mode}"


def connect(
    url: str, *, source_system: int, source_component: int, autoreconnect: bool = True
) -> Any:
    """Open a pymavlink connection (``udpin:``, ``udpout:``, ``tcp:``, ``tcpin:``, serial)."""
    return mavutil.mavlink_connection(
        url,
        source_system=source_system,
        source_component=source_component,
        autoreconnect=autoreconnect,
        dialect="ardupilotmega",
    )


def local_port(conn: Any) -> int | None:
    """The local port a UDP or TCP connection is bound to (useful with port 0)."""
    sock = getattr(conn, "port", None)
    if sock is None or not hasattr(sock, "getsockname"):
        return None
    return int(sock.getsockname()[1])


@dataclass(frozen=True)
class GlobalFix:
    """A decoded position report (GLOBAL_POSITION_INT or FOLLOW_TARGET)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    """Altitude above mean sea level [m] (positive up)."""
    velocity: tuple[float, float, float] | None
    """NED [m/s], or None when not reported."""
    heading: float | None
    """[rad] clockwise from north, or None when unknown."""
    acceleration: tuple[float, float, float] | None = None


def decode_global_position_int(msg: Any) -> GlobalFix:
    hdg = int(msg.hdg)
    return GlobalFix(
        lat_deg=msg.lat * 1e-7,
        lon_deg=msg.lon * 1e-7,
        alt_m=msg.alt * 1e-3,
        velocity=(msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
        heading=None if hdg == UNKNOWN_HEADING_CDEG else math.radians(hdg * 0.01),
    )


def decode_follow_target(msg: Any) -> GlobalFix:
    caps = int(msg.est_capabilities)
    vel = tuple(float(v) for v in msg.vel) if caps & FT_VELOCITY else None
    acc = tuple(float(a) for a in msg.acc) if caps & FT_ACCELERATION else None
    heading = None
    if caps & FT_ATTITUDE:
        w, x, y, z = (float(q) for q in msg.attitude_q)
        heading = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)) % (2 * math.pi)
    return GlobalFix(
        lat_deg=msg.lat * 1e-7,
        lon_deg=msg.lon * 1e-7,
        alt_m=float(msg.alt),
        velocity=None if vel is None else (vel[0], vel[1], vel[2]),
        heading=heading,
        acceleration=None if acc is None else (acc[0], acc[1], acc[2]),
    )


def _clamp_int(value: float, lo: int, hi: int) -> int:
    if not math.isfinite(value):
        return 0
    return max(lo, min(hi, round(value)))


def send_global_position_int(
    conn: Any,
    time_boot_ms: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    relative_alt_m: float,
    velocity: tuple[float, float, float],
    heading: float | None,
) -> None:
    hdg = (
        UNKNOWN_HEADING_CDEG
        if heading is None
        else _clamp_int(math.degrees(heading % (2 * math.pi)) * 100.0, 0, 35999)
    )
    conn.mav.global_position_int_send(
        time_boot_ms & 0xFFFFFFFF,
        _clamp_int(lat_deg * 1e7, -900_000_000, 900_000_000),
        _clamp_int(lon_deg * 1e7, -1_800_000_000, 1_800_000_000),
        _clamp_int(alt_m * 1e3, -(2**31), 2**31 - 1),
        _clamp_int(relative_alt_m * 1e3, -(2**31), 2**31 - 1),
        _clamp_int(velocity[0] * 100.0, -32768, 32767),
        _clamp_int(velocity[1] * 100.0, -32768, 32767),
        _clamp_int(velocity[2] * 100.0, -32768, 32767),
        hdg,
    )


def send_follow_target(
    conn: Any,
    timestamp_ms: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    velocity: tuple[float, float, float],
    heading: float | None,
    acceleration: tuple[float, float, float] | None = None,
) -> None:
    caps = FT_POSITION | FT_VELOCITY
    q = [1.0, 0.0, 0.0, 0.0]
    if heading is not None:
        caps |= FT_ATTITUDE
        q = [math.cos(heading / 2.0), 0.0, 0.0, math.sin(heading / 2.0)]
    acc = [0.0, 0.0, 0.0]
    if acceleration is not None:
        caps |= FT_ACCELERATION
        acc = list(acceleration)
    conn.mav.follow_target_send(
        timestamp_ms,
        caps,
        _clamp_int(lat_deg * 1e7, -900_000_000, 900_000_000),
        _clamp_int(lon_deg * 1e7, -1_800_000_000, 1_800_000_000),
        float(alt_m),
        [float(v) for v in velocity],
        acc,
        q,
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        0,
    )


def send_velocity_setpoint(
    conn: Any,
    target_system: int,
    target_component: int,
    time_boot_ms: int,
    velocity: tuple[float, float, float],
    *,
    acceleration: tuple[float, float, float] | None = None,
    yaw: float | None = None,
) -> int:
    """SET_POSITION_TARGET_LOCAL_NED with velocity (and optionally acceleration, yaw).

    Returns the type mask sent.
    """
    mask = MASK_VELOCITY if acceleration is None else MASK_VELOCITY_ACCEL
    if yaw is not None:
        mask &= ~_IGNORE_YAW
    acc = (0.0, 0.0, 0.0) if acceleration is None else acceleration
    conn.mav.set_position_target_local_ned_send(
        time_boot_ms & 0xFFFFFFFF,
        target_system,
        target_component,
        MAV.MAV_FRAME_LOCAL_NED,
        mask,
        0.0,
        0.0,
        0.0,
        float(velocity[0]),
        float(velocity[1]),
        float(velocity[2]),
        float(acc[0]),
        float(acc[1]),
        float(acc[2]),
        0.0 if yaw is None else float(yaw),
        0.0,
    )
    return mask


def send_heartbeat_gcs(conn: Any) -> None:
    """The companion computer's heartbeat (MAV_TYPE_ONBOARD_CONTROLLER)."""
    conn.mav.heartbeat_send(MAV.MAV_TYPE_ONBOARD_CONTROLLER, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def send_set_mode(
    conn: Any, target_system: int, target_component: int, autopilot: Autopilot, custom_mode: int
) -> None:
    """MAV_CMD_DO_SET_MODE: ArduPilot takes the mode number in param 2, PX4 its main
    mode in param 2 and sub mode in param 3."""
    if autopilot is Autopilot.PX4:
        p2, p3 = float((custom_mode >> 16) & 0xFF), float((custom_mode >> 24) & 0xFF)
    else:
        p2, p3 = float(custom_mode), 0.0
    conn.mav.command_long_send(
        target_system,
        target_component,
        MAV.MAV_CMD_DO_SET_MODE,
        0,
        float(MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        p2,
        p3,
        0.0,
        0.0,
        0.0,
        0.0,
    )


def send_arm(conn: Any, target_system: int, target_component: int, arm: bool) -> None:
    conn.mav.command_long_send(
        target_system,
        target_component,
        MAV.MAV_CMD_COMPONENT_ARM_DISARM,
        0,
        1.0 if arm else 0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    )


def request_message_interval(
    conn: Any, target_system: int, target_component: int, message_id: int, rate_hz: float
) -> None:
    conn.mav.command_long_send(
        target_system,
        target_component,
        MAV.MAV_CMD_SET_MESSAGE_INTERVAL,
        0,
        float(message_id),
        1e6 / rate_hz,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    )


def message_fields(msg: Any) -> dict[str, Any]:
    """A received message as a JSON-friendly dict (for logs and MCAP)."""
    out: dict[str, Any] = {}
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, bytes):
            value = value.decode("utf-8", "replace").rstrip("\x00")
        elif isinstance(value, (list, tuple)):
            value = list(value)
        elif isinstance(value, float) and not math.isfinite(value):
            value = None
        out[name] = value
    return out
