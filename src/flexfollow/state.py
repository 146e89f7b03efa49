"""States, measurements and commands exchanged between the layers.

Frames: NED world frame (x north, y east, z down), SI units. Heading and
course are radians clockwise from north. Use :mod:`flexfollow.geometry` for
ENU conversions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from typing import TYPE_CHECKING

import numpy as np

from flexfollow import _checks

if TYPE_CHECKING:
    from flexfollow.guidance import Guidance

FloatArray = _checks.FloatArray


class FollowerStatus(StrEnum):
    """What the stateful follower knows about its leader."""

    TRACKING = "tracking"
    """Fresh leader data (younger than ``stale_after``)."""
    PREDICTING = "predicting"
    """No fresh data, but younger than the timeout: the estimate is extrapolated."""
    LOST = "lost"
    """No data for longer than the timeout (or never): the failsafe applies."""


class Failsafe(StrEnum):
    """What a follower commands while its leader is lost."""

    STOP = "stop"
    """ν = 0."""
    HOLD = "hold"
    """Keep the follower's last commanded velocity."""
    CONTINUE = "continue"
    """Move at the leader's last estimated velocity (limited to u_max)."""


class SafetyAction(IntEnum):
    """What the safety layer did to a command (docs/guidance-law.md, safety layer)."""

    NONE = 0
    """The command left the controller unchanged (no safety layer, or nothing to do)."""
    FILTERED = 1
    """The velocity safety filter changed ν to keep the keep-out radius."""
    GO_AROUND = 2
    """The reference travels around the leader on an arc instead of cutting through."""


@dataclass(frozen=True)
class VehicleState:
    """What a vehicle's navigation system reports about itself.

    Attributes:
        position: (3,) NED position [m].
        velocity: (3,) NED velocity over ground [m/s].
        heading: yaw ψ [rad], clockwise from north.
        yaw_rate: r [rad/s].
    """

    position: FloatArray
    velocity: FloatArray
    heading: float = 0.0
    yaw_rate: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _checks.vector("VehicleState.position", self.position))
        object.__setattr__(self, "velocity", _checks.vector("VehicleState.velocity", self.velocity))
        object.__setattr__(self, "heading", _checks.finite("VehicleState.heading", self.heading))
        object.__setattr__(self, "yaw_rate", _checks.finite("VehicleState.yaw_rate", self.yaw_rate))

    @classmethod
    def unchecked(
        cls, position: FloatArray, velocity: FloatArray, heading: float = 0.0, yaw_rate: float = 0.0
    ) -> VehicleState:
        """Build without validation (≈ 1 µs instead of ≈ 9 µs).

        For the simulator's per-step code, whose numbers are finite by
        construction; the arrays are used as given (float64, shape (3,)).
        Everything that comes from outside goes through the checked constructor.
        """
        return _checks.unchecked(
            cls, position=position, velocity=velocity, heading=heading, yaw_rate=yaw_rate
        )


@dataclass(frozen=True)
class LeaderMeasurement:
    """One report of the leader's state, as a link or a sensor delivers it.

    Attributes:
        stamp: time of validity [s], on the follower's clock (a shared GNSS
            time base, as MAVLink and ROS stamps are).
        position: (3,) NED position [m].
        velocity: (3,) NED velocity [m/s], or None for position-only reports.
        position_std: 1-σ position noise [m], or None for the estimator default.
        velocity_std: 1-σ velocity noise [m/s], or None for the default.
        heading: the leader's heading [rad], or None when not reported.

    Unlike other constructors this one does *not* raise on non-finite
    numbers: a robot must survive a corrupt packet, so the estimator rejects
    such a measurement and counts it (see :class:`MeasurementVerdict`).
    Shapes are still checked, because a wrong shape is a programming error.
    """

    stamp: float
    position: FloatArray
    velocity: FloatArray | None = None
    position_std: float | None = None
    velocity_std: float | None = None
    heading: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "stamp", float(self.stamp))
        pos = np.asarray(self.position, dtype=np.float64)
        if pos.shape != (3,):
            raise ValueError(f"LeaderMeasurement.position must have shape (3,), got {pos.shape}")
        object.__setattr__(self, "position", pos)
        if self.velocity is not None:
            vel = np.asarray(self.velocity, dtype=np.float64)
            if vel.shape != (3,):
                raise ValueError(
                    f"LeaderMeasurement.velocity must have shape (3,), got {vel.shape}"
                )
            object.__setattr__(self, "velocity", vel)

    @classmethod
    def unchecked(
        cls,
        stamp: float,
        position: FloatArray,
        velocity: FloatArray | None,
        position_std: float | None,
        velocity_std: float | None,
        heading: float | None,
    ) -> LeaderMeasurement:
        """Build without the shape checks (for the simulator's links, whose arrays
        are float64 (3,) by construction); everything from outside is checked."""
        return _checks.unchecked(
            cls,
            stamp=float(stamp),
            position=position,
            velocity=velocity,
            position_std=position_std,
            velocity_std=velocity_std,
            heading=heading,
        )

    def is_finite(self) -> bool:
        """True when every number present is finite (and stds are positive)."""
        isfinite = math.isfinite
        if not isfinite(self.stamp) or not all(map(isfinite, self.position.tolist())):
            return False
        if self.velocity is not None and not all(map(isfinite, self.velocity.tolist())):
            return False
        for std in (self.position_std, self.velocity_std):
            if std is not None and not (math.isfinite(std) and std > 0.0):
                return False
        return self.heading is None or math.isfinite(self.heading)


@dataclass(frozen=True)
class Command:
    """A velocity set-point for the vehicle's own autopilot.

    The same demand is given two ways: the NED vector ν, and speed / course /
    vertical rate, the form most marine autopilots take.

    Attributes:
        t: control time [s].
        velocity: ν, (3,) NED [m/s].
        speed: horizontal speed |ν_xy| [m/s].
        course: course over ground [rad] in [0, 2π), clockwise from north
            (the last meaningful course is repeated when ν_xy = 0).
        vertical_rate: ν_z [m/s], NED: positive *down*.
        status: what the follower knew about the leader.
        guidance: the law's internals for this step (None while lost).
        acceleration: (3,) NED acceleration feed-forward [m/s²] to send with
            ν to autopilots that accept one (PX4 OFFBOARD, ArduPilot GUIDED),
            or None when the controller gives none.
        safety: what the safety layer did to this command.
    """

    t: float
    velocity: FloatArray
    speed: float
    course: float
    vertical_rate: float
    status: FollowerStatus = FollowerStatus.TRACKING
    guidance: Guidance | None = field(default=None, compare=False, repr=False)
    acceleration: FloatArray | None = field(default=None, compare=False)
    safety: SafetyAction = SafetyAction.NONE

    @classmethod
    def from_velocity(
        cls,
        t: float,
        velocity: FloatArray,
        *,
        status: FollowerStatus = FollowerStatus.TRACKING,
        guidance: Guidance | None = None,
        fallback_course: float = 0.0,
        acceleration: FloatArray | None = None,
        safety: SafetyAction = SafetyAction.NONE,
    ) -> Command:
        """Build a command from ν, deriving speed, course and vertical rate."""
        if isinstance(velocity, np.ndarray) and velocity.dtype == np.float64:
            vx, vy, vz = velocity.tolist()  # the same floats, without a generator
        else:
            vx, vy, vz = (float(c) for c in velocity)
        speed = math.hypot(vx, vy)
        course = fallback_course
        if speed > 1e-9:
            course = math.atan2(vy, vx) % (2.0 * math.pi)
            if course >= 2.0 * math.pi:  # -1e-17 % 2π rounds to 2π itself
                course = 0.0
        # this runs once per controller step: the fields set directly (unchecked)
        return _checks.unchecked(
            cls,
            t=float(t),
            velocity=np.array([vx, vy, vz]),
            speed=speed,
            course=course,
            vertical_rate=vz,
            status=status,
            guidance=guidance,
            acceleration=acceleration,
            safety=safety,
        )
