"""The follower node's configuration file (TOML), validated like scenario files.

Frozen pydantic models with ``extra="forbid"``, strict numbers (``"1"`` and
``true`` are not numbers, NaN and infinity are refused), units in the key
names. Every problem is reported at once with the file and the key path
(:class:`ConfigError`). docs/runtime.md is the reference of every key.
"""

from __future__ import annotations

import dataclasses
import tomllib
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from flexfollow import _checks, defaults
from flexfollow.parameters import Gains, VehicleResponse
from flexfollow.runtime.mav import Autopilot, Frame
from flexfollow.state import Failsafe

Float = Annotated[float, Field(strict=True, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0)]
Fraction = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1.0)]
Latitude = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-90.0, le=90.0)]
Elevation = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-90.0, le=90.0)]
SysId = Annotated[int, Field(strict=True, ge=1, le=255)]
CompId = Annotated[int, Field(strict=True, ge=0, le=255)]
Bool = Annotated[bool, Field(strict=True)]
Url = Annotated[str, Field(strict=True, min_length=3)]


class ConfigError(ValueError):
    """Everything wrong with a node configuration, each problem with its key path."""

    def __init__(self, source: str, problems: list[tuple[str, str]]) -> None:
        self.source = source
        self.problems = tuple(dict.fromkeys(problems))
        lines = [f"{p}: {m}" if p else m for p, m in self.problems]
        if len(lines) == 1:
            text = f"{source}: {lines[0]}"
        else:
            text = f"{source}: {len(lines)} errors:\n" + "\n".join(f"  {x}" for x in lines)
        super().__init__(text)


class LeaderSource(StrEnum):
    """Which MAVLink message carries the leader."""

    GLOBAL_POSITION_INT = "global_position_int"
    """GLOBAL_POSITION_INT sent by system ``leader.sysid`` (as ArduPilot's FOLL_SYSID)."""
    FOLLOW_TARGET = "follow_target"
    """FOLLOW_TARGET (#144) sent by system ``leader.sysid``."""
    NMEA = "nmea"
    """NMEA 0183 GGA / RMC / VTG lines in UDP datagrams (a GNSS on the leader)."""
    AIS = "ais"
    """AIS ``!AIVDM`` position reports of ``leader.mmsi`` in UDP datagrams (a ship)."""
    ZENOH = "zenoh"
    """The versioned JSON state on ``flexfollow/<fleet>/<vehicle>/state`` (Zenoh 1.x)."""


class OffsetFrame(StrEnum):
    """What the formation bearing is measured from (ArduPilot's FOLL_OFS_TYPE)."""

    COURSE = "course"
    """Ψ from the leader's course (the paper's frame; FOLL_OFS_TYPE 1)."""
    NORTH_EAST = "north_east"
    """Ψ from north: a fixed north/east offset (FOLL_OFS_TYPE 0)."""


class YawDemand(StrEnum):
    """The yaw the node asks for along with the velocity."""

    NONE = "none"
    """No yaw in the set-point (the autopilot points along its course)."""
    FACE_LEADER = "face_leader"
    LEADER_HEADING = "leader_heading"
    PATH = "path"
    """Along the commanded velocity."""


class Handback(StrEnum):
    HOLD = "hold"
    RTL = "rtl"


class Toggle(StrEnum):
    AUTO = "auto"
    ON = "on"
    OFF = "off"


class _Table(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class VehicleSection(_Table):
    """``[vehicle]``: the own vehicle's autopilot and link."""

    url: Url
    autopilot: Autopilot = Autopilot.ARDUPILOT
    frame: Frame = Frame.ROVER
    sysid: SysId = 1
    compid: CompId = 1
    allow_arm: Bool = False
    allow_mode_change: Bool = False
    model: str | None = None
    """A simulator model whose response sets the gains (``otter``, …)."""
    time_constant_s: Positive | None = None
    command_delay_s: NonNegative | None = None
    max_speed_mps: Positive | None = None
    """The vehicle's top speed (its WP_SPEED on ArduPilot Rover)."""
    acceleration_feedforward: Toggle = Toggle.AUTO

    @model_validator(mode="after")
    def _check(self) -> Self:
        from flexfollow.registry import VEHICLES as MODELS

        if self.model is not None and self.model not in MODELS:
            raise ValueError(f"model must be one of {sorted(MODELS)}, got {self.model!r}")
        if self.model is None and self.time_constant_s is None:
            raise ValueError(
                "give either model (a simulator model) or time_constant_s "
                "(the velocity loop's time constant) for the gains"
            )
        if (
            self.acceleration_feedforward is Toggle.ON
            and self.autopilot is Autopilot.ARDUPILOT
            and self.frame is not Frame.COPTER
        ):
            raise ValueError(
                "acceleration_feedforward = 'on' needs Copter or PX4: ArduPilot "
                f"{self.frame.value} GUIDED refuses set-points that carry an acceleration"
            )
        return self

    def response(self) -> VehicleResponse:
        from flexfollow.registry import VEHICLES as MODELS

        if self.model is not None:
            base = MODELS[self.model].factory(0.0).response
        else:
            base = VehicleResponse(1.0, 0.0, 1.0)
        # the model's whole response (its course time constant, turn limits, how its
        # autopilot steers), with the file's time constant, delay and top speed
        return dataclasses.replace(
            base,
            time_constant=(
                self.time_constant_s if self.time_constant_s is not None else base.time_constant
            ),
            command_delay=(
                self.command_delay_s if self.command_delay_s is not None else base.command_delay
            ),
            max_speed=self.max_speed_mps if self.max_speed_mps is not None else base.max_speed,
            # what this link does: an autopilot sent the acceleration needs no course lead
            accepts_acceleration=self.sends_acceleration,
        )

    @property
    def planar(self) -> bool:
        return self.frame is Frame.ROVER

    @property
    def sends_acceleration(self) -> bool:
        if self.acceleration_feedforward is Toggle.AUTO:
            return self.autopilot is Autopilot.PX4 or self.frame is Frame.COPTER
        return self.acceleration_feedforward is Toggle.ON


class LeaderSection(_Table):
    """``[leader]``: where the leader's state comes from."""

    source: LeaderSource = LeaderSource.GLOBAL_POSITION_INT
    sysid: SysId = 2
    url: Url | None = None
    """A separate link for the leader (default: the vehicle's link)."""
    latency_s: NonNegative = 0.0
    """Subtracted from the arrival time to stamp each report."""
    mmsi: Annotated[int, Field(strict=True, ge=1, le=999_999_999)] | None = None
    """The ship to follow (``source = "ais"``)."""
    zenoh_fleet: str | None = None
    zenoh_vehicle: str | None = None
    """``source = "zenoh"``: the key is ``flexfollow/<zenoh_fleet>/<zenoh_vehicle>/state``."""
    zenoh_listen: tuple[str, ...] = ()
    zenoh_connect: tuple[str, ...] = ()
    """Zenoh endpoints (``tcp/127.0.0.1:7447``); multicast scouting is off."""
    signing_key_file: str | None = None
    """MAVLink 2 signing: a file holding the 32-byte secret key as 64 hex digits
    (relative to the config file). With a key, unsigned, badly signed and
    replayed leader messages are rejected and counted."""

    @property
    def is_text(self) -> bool:
        return self.source in (LeaderSource.NMEA, LeaderSource.AIS)

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.is_text:
            if self.url is None or not self.url.startswith("udp:"):
                raise ValueError(
                    f"source {self.source.value!r} reads UDP datagrams: give url = "
                    f"'udp:HOST:PORT', got {self.url!r}"
                )
            if self.signing_key_file is not None:
                raise ValueError("signing_key_file applies to MAVLink sources only")
        if self.source is LeaderSource.ZENOH:
            if self.zenoh_fleet is None or self.zenoh_vehicle is None:
                raise ValueError("source 'zenoh' needs zenoh_fleet and zenoh_vehicle")
            if not (self.zenoh_listen or self.zenoh_connect):
                raise ValueError("source 'zenoh' needs zenoh_listen or zenoh_connect endpoints")
            from flexfollow.runtime.zenoh_io import state_key

            state_key(self.zenoh_fleet, self.zenoh_vehicle)
            if self.signing_key_file is not None:
                raise ValueError("signing_key_file applies to MAVLink sources only")
        if self.source is LeaderSource.AIS and self.mmsi is None:
            raise ValueError("source 'ais' needs mmsi, the ship to follow")
        if self.signing_key_file is not None and self.url is None:
            raise ValueError(
                "signing_key_file needs a separate leader link (url): the vehicle's link "
                "carries the autopilot's own unsigned traffic"
            )
        return self


class FormationSection(_Table):
    """``[formation]``: D, Ψ, Φ and the frame Ψ is measured in."""

    distance_m: NonNegative
    bearing_deg: Float
    elevation_deg: Elevation = 0.0
    offset_frame: OffsetFrame = OffsetFrame.COURSE
    yaw: YawDemand = YawDemand.NONE


class GainsSection(_Table):
    k0_m: NonNegative
    kl_m: NonNegative
    kp: Fraction
    ks_m: Positive

    def gains(self) -> Gains:
        return Gains(k0=self.k0_m, kl=self.kl_m, kp=self.kp, ks=self.ks_m)


class LimitsSection(_Table):
    """``[limits]``: speed caps of the set-points."""

    max_speed_mps: Positive
    min_speed_mps: NonNegative = 0.0
    max_vertical_speed_mps: Positive | None = None
    cruise_speed_mps: Positive | None = None
    """The cruise speed the gains are scaled for (default: half the top speed)."""

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.min_speed_mps > self.max_speed_mps:
            raise ValueError(
                f"min_speed_mps ({self.min_speed_mps}) must be ≤ max_speed_mps "
                f"({self.max_speed_mps})"
            )
        return self


class GeofenceSection(_Table):
    """``[geofence]``: a circle the follower's set-points keep it inside."""

    center_lat_deg: Latitude
    center_lon_deg: Float
    radius_m: Positive
    max_depth_m: Positive | None = None


class FailsafeSection(_Table):
    """``[failsafe]``: what happens when the leader falls silent."""

    timeout_s: Positive = defaults.TIMEOUT
    stale_after_s: NonNegative = defaults.STALE_AFTER
    action: Failsafe = Failsafe.STOP
    handback_after_s: Positive | None = None
    handback_mode: Handback = Handback.HOLD

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.stale_after_s > self.timeout_s:
            raise ValueError(
                f"stale_after_s ({self.stale_after_s}) must be ≤ timeout_s ({self.timeout_s})"
            )
        return self


class NodeSection(_Table):
    """``[node]``: the node's own identity, rate, clock and outputs."""

    sysid: SysId = 1
    compid: CompId = 191
    """MAV_COMP_ID_ONBOARD_COMPUTER."""
    rate_hz: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=2.0, le=50.0)] = 10.0
    speedup: Positive = 1.0
    """Vehicle seconds per wall second (a simulator run faster than real time)."""
    record: str | None = None
    """MCAP file of everything received and sent (relative to the config file)."""
    status_interval_s: Positive = 1.0
    duration_s: Positive | None = None
    """Stop after this long (node time); None runs until SIGINT/SIGTERM."""
    prestream_s: NonNegative = 1.0
    """Set-points streamed before a mode switch (PX4 needs ≥ 1 s above 2 Hz)."""


class PublishSection(_Table):
    """``[publish]``: the own vehicle's state for others (the next vehicle of a chain,
    a monitor) on Zenoh, as the versioned message of :mod:`flexfollow.runtime.zenoh_io`
    on ``flexfollow/<zenoh_fleet>/<zenoh_vehicle>/state``: each new own fix, at most
    ``rate_hz``, stamped on the node's clock at the fix's time."""

    zenoh_fleet: str
    zenoh_vehicle: str
    """The key is ``flexfollow/<zenoh_fleet>/<zenoh_vehicle>/state``."""
    zenoh_listen: tuple[str, ...] = ()
    """Zenoh endpoints to listen on (``tcp/127.0.0.1:7448``)."""
    zenoh_connect: tuple[str, ...] = ()
    """Zenoh endpoints to connect to."""
    rate_hz: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0, le=50.0)] = 10.0
    """At most this many states a second; never more than the own fixes arrive
    (10 Hz streams) or the node steps (``node.rate_hz``)."""

    @model_validator(mode="after")
    def _check(self) -> Self:
        if not (self.zenoh_listen or self.zenoh_connect):
            raise ValueError("publish needs zenoh_listen or zenoh_connect endpoints")
        from flexfollow.runtime.zenoh_io import state_key

        state_key(self.zenoh_fleet, self.zenoh_vehicle)
        return self


class FollowConfig(_Table):
    """The whole file."""

    vehicle: VehicleSection
    leader: LeaderSection = LeaderSection()
    formation: FormationSection
    limits: LimitsSection
    gains: GainsSection | None = None
    geofence: GeofenceSection | None = None
    failsafe: FailsafeSection = FailsafeSection()
    node: NodeSection = NodeSection()
    publish: PublishSection | None = None
    base_dir: Annotated[Path, Field(exclude=True)] = Path(".")

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[str] = []
        pub, lead = self.publish, self.leader
        if (
            pub is not None
            and lead.source is LeaderSource.ZENOH
            and (pub.zenoh_fleet, pub.zenoh_vehicle) == (lead.zenoh_fleet, lead.zenoh_vehicle)
        ):
            problems.append("publish: the key is the leader's: the node would follow itself")
        if self.formation.yaw is not YawDemand.NONE and self.vehicle.planar:
            problems.append(
                "formation.yaw: a yaw demand needs Copter, Sub or PX4 (ArduPilot Rover steers "
                "along its course)"
            )
        if self.failsafe.handback_after_s is not None and not self.vehicle.allow_mode_change:
            problems.append(
                "failsafe.handback_after_s: a hand-back changes the mode; set "
                "vehicle.allow_mode_change = true"
            )
        if self.node.sysid == self.leader.sysid:
            problems.append("node.sysid: must differ from leader.sysid")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def gains_or_default(self) -> Gains:
        if self.gains is not None:
            return self.gains.gains()
        return Gains.for_vehicle(self.response(), self.limits.cruise_speed_mps)

    def response(self) -> VehicleResponse:
        """The vehicle's response (``[vehicle]``) with ``limits.max_speed_mps`` as its top
        speed: what the gains and the follower's lead and crab compensation follow."""
        return dataclasses.replace(self.vehicle.response(), max_speed=self.limits.max_speed_mps)

    def signing_key(self) -> bytes | None:
        """The leader link's secret key (32 bytes), or None without signing."""
        if self.leader.signing_key_file is None:
            return None
        return read_key(self.base_dir / self.leader.signing_key_file)

    def record_path(self) -> Path | None:
        if self.node.record is None:
            return None
        p = Path(self.node.record)
        return p if p.is_absolute() else self.base_dir / p


def read_key(path: Path) -> bytes:
    """A MAVLink 2 signing key: 64 hex digits (surrounding white space ignored)."""
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read the signing key {str(path)!r}: {exc}") from None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise ValueError(f"the signing key {str(path)!r} must be 64 hex digits (32 bytes)")
    return key


def _problems(exc: ValidationError) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for err in exc.errors(include_url=False):
        loc = ".".join(str(p) for p in err["loc"])
        msg = str(err["msg"])
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "required key is missing"
        elif "input" in err and err["type"] not in ("value_error",):
            msg = f"{msg}, got {err['input']!r}"
        out.append((loc, msg))
    return out


def loads(text: str, *, name: str = "<string>", base_dir: Path | None = None) -> FollowConfig:
    """Validate TOML text (see :func:`load`)."""
    try:
        raw: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(name, [("", f"TOML syntax error: {exc}")]) from None
    raw = dict(raw)
    if "base_dir" in raw:
        raise ConfigError(name, [("base_dir", "unknown key")])
    raw["base_dir"] = base_dir if base_dir is not None else Path.cwd()
    try:
        conf = FollowConfig.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(name, _problems(exc)) from None
    try:
        conf.signing_key()
    except ValueError as exc:
        raise ConfigError(name, [("leader.signing_key_file", str(exc))]) from None
    return conf


def load(path: str | Path) -> FollowConfig:
    """Read and validate a node configuration file.

    Raises:
        ConfigError: every problem, each with the file and the key path.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(str(p), [("", f"cannot read the file: {exc.strerror or exc}")]) from None
    try:  # as a scenario file: a byte-order mark is dropped, a byte not UTF-8 named
        text = _checks.utf8_text(data)
    except _checks.NotUtf8 as exc:
        raise ConfigError(str(p), [("", str(exc))]) from None
    return loads(text, name=str(p), base_dir=p.parent.resolve())


__all__ = [
    "ConfigError",
    "FollowConfig",
    "Handback",
    "LeaderSource",
    "OffsetFrame",
    "YawDemand",
    "load",
    "loads",
]
