"""Leaders for the simulator: behaviours that steer a model, and prescribed tracks.

Two kinds of leader:

* **Behaviours** (:class:`WaypointRoute`, :class:`Lawnmower`, :class:`Scripted`)
  implement :class:`~flexfollow.controller.Controller`. They steer a leader
  *vehicle model* through its autopilot, exactly as a follower's controller
  does, and ignore the ``leader`` argument. They are stateful (active leg) and
  must be fed the leader's own state every step.
* **Prescribed trajectories** (:class:`ConstantVelocity`, :class:`Circle`,
  :class:`RecordedTrack`) have no dynamics: exact kinematics, for analytic
  cross-checks and for replaying recorded tracks. They satisfy the small
  :class:`Trajectory` protocol (``state(t)`` and vectorised ``sample(times)``).

Frames: NED (x north, y east, z down), SI units; course and heading are
radians clockwise from north (degrees only where a name says ``_deg``).

Path following uses the lookahead-based line-of-sight (LOS) guidance law of
Fossen (2021), *Handbook of Marine Craft Hydrodynamics and Motion Control*,
2nd ed., Wiley, ch. 12 "Guidance Systems" (lookahead-based LOS steering
for straight-line paths between waypoints): with path-tangential angle π_p of the leg from
waypoint p_k to p_{k+1} and cross-track error
``e = −(x − x_k) sin π_p + (y − y_k) cos π_p`` (positive to starboard of the
leg), the desired course is ``χ_d = π_p + atan(−e/Δ)`` with lookahead
distance Δ > 0 (Fossen suggests Δ ≈ 1.5-2.5 vehicle lengths).
"""

from __future__ import annotations

import bisect
import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from os import PathLike
from pathlib import Path
from typing import Protocol, cast, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks, defaults
from flexfollow.controller import LeaderInput
from flexfollow.geodesy import as_reference, geodetic_to_local_level, local_level_to_geodetic
from flexfollow.state import Command, VehicleState

FloatArray = _checks.FloatArray

_TWO_PI = 2.0 * math.pi
_EPS_SPEED = 1e-9


# --------------------------------------------------------------------------
def _vehicle_state(
    position: tuple[float, float, float],
    velocity: tuple[float, float, float],
    heading: float,
    yaw_rate: float,
) -> VehicleState:
    """States built here are finite by construction (inputs validated once, t checked)."""
    return VehicleState.unchecked(np.array(position), np.array(velocity), heading, yaw_rate)


def _horizontal_share(speed: float, vz: float) -> float:
    """Horizontal speed left when a vertical rate vz is taken out of ``speed``
    (|ν| stays at the ordered speed, as a vehicle at constant speed through
    the water climbs or dives)."""
    rest = speed * speed - vz * vz
    return math.sqrt(rest) if rest > 0.0 else 0.0


def _clamp(value: float, limit: float) -> float:
    return limit if value > limit else -limit if value < -limit else value


def _time(where: str, t: float) -> float:
    if not math.isfinite(t):
        raise ValueError(f"{where} must be finite, got {t!r}")
    return float(t)


# ==========================================================================
# Behaviours
# ==========================================================================


@dataclass(frozen=True)
class _Leg:
    x0: float
    y0: float
    z0: float
    x1: float
    y1: float
    z1: float
    cos: float
    sin: float
    length: float
    """Horizontal length [m]."""
    slope: float
    """dz per metre of horizontal travel."""
    course: float
    """Path-tangential angle π_p [rad] in [0, 2π)."""
    speed: float


class WaypointRoute:
    """Follow straight legs between waypoints with Fossen's LOS guidance.

    Args:
        waypoints: (N, 2) or (N, 3) NED waypoints [m], N ≥ 2. With two
            columns the route is horizontal and ``vertical_rate`` is always 0.
            With three, the depth set-point is interpolated along each leg
            (by along-track fraction) and tracked with a limited vertical rate.
        speeds: horizontal speed [m/s] > 0, one for all legs or one per leg
            (N − 1 legs, or N when ``loop`` adds the closing leg back to
            waypoint 0).
        lookahead: LOS lookahead distance Δ [m] > 0.
        acceptance_radius: R [m] > 0: the active leg switches when the vehicle
            is within R of the leg's end waypoint. It also switches when the
            along-track distance passes the leg's end (the vehicle missed the
            circle), so a wide turn never makes it circle back.
        loop: after the last waypoint, continue with waypoint 0 forever.
        vertical_gain: k_z [1/s] of the depth loop (3-column waypoints).
        max_vertical_rate: |vertical_rate| limit [m/s] (3-column waypoints).

    The route starts on leg 0 wherever the vehicle is: LOS converges onto the
    (infinite) line of leg 0 and runs along it towards waypoint 1.

    End of a non-looping route: once the last waypoint is reached
    (``finished`` becomes True) the command is **zero horizontal velocity
    with the last leg's course** (``Command.course`` = that course), and,
    for 3-D routes, a vertical rate holding the last waypoint's depth.

    ``update`` is ≈ 5 µs (pure ``math`` on floats).
    """

    def __init__(
        self,
        waypoints: ArrayLike,
        speeds: float | Sequence[float],
        lookahead: float,
        acceptance_radius: float,
        loop: bool = False,
        *,
        vertical_gain: float = 0.2,
        max_vertical_rate: float = 0.5,
    ) -> None:
        try:
            wp = np.asarray(waypoints, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"WaypointRoute.waypoints must be an (N, 2|3) array of numbers, got {waypoints!r}"
            ) from None
        if wp.ndim != 2 or wp.shape[1] not in (2, 3) or wp.shape[0] < 2:
            raise ValueError(
                f"WaypointRoute.waypoints must have shape (N, 2) or (N, 3) with N ≥ 2, "
                f"got shape {wp.shape}"
            )
        if not np.all(np.isfinite(wp)):
            raise ValueError(f"WaypointRoute.waypoints must be finite, got {wp.tolist()!r}")
        self._has_z = wp.shape[1] == 3
        if not self._has_z:
            wp = np.column_stack([wp, np.zeros(wp.shape[0])])
        self.lookahead = _checks.at_least("WaypointRoute.lookahead", lookahead, 0.0, strict=True)
        self.acceptance_radius = _checks.at_least(
            "WaypointRoute.acceptance_radius", acceptance_radius, 0.0, strict=True
        )
        self.loop = bool(loop)
        self.vertical_gain = _checks.at_least(
            "WaypointRoute.vertical_gain", vertical_gain, 0.0, strict=True
        )
        self.max_vertical_rate = _checks.at_least(
            "WaypointRoute.max_vertical_rate", max_vertical_rate, 0.0, strict=True
        )
        n = wp.shape[0]
        n_legs = n if self.loop else n - 1
        if isinstance(speeds, (int, float)) and not isinstance(speeds, bool):
            leg_speeds = [_checks.at_least("WaypointRoute.speeds", speeds, 0.0, strict=True)]
            leg_speeds *= n_legs
        else:
            seq = list(speeds)  # type: ignore[arg-type]
            if len(seq) != n_legs:
                raise ValueError(
                    f"WaypointRoute.speeds must be one number or {n_legs} (one per leg"
                    f"{', loop included' if self.loop else ''}), got {len(seq)} values: {seq!r}"
                )
            leg_speeds = [
                _checks.at_least(f"WaypointRoute.speeds[{i}]", s, 0.0, strict=True)
                for i, s in enumerate(seq)
            ]
        self.waypoints: FloatArray = wp
        self.waypoints.setflags(write=False)
        pts = [tuple(float(c) for c in row) for row in wp]
        legs: list[_Leg] = []
        for i in range(n_legs):
            (x0, y0, z0), (x1, y1, z1) = pts[i], pts[(i + 1) % n]
            length = math.hypot(x1 - x0, y1 - y0)
            if length < 1e-6:
                raise ValueError(
                    f"WaypointRoute.waypoints {i} and {(i + 1) % n} must differ horizontally, "
                    f"got {pts[i]!r} and {pts[(i + 1) % n]!r}"
                )
            course = math.atan2(y1 - y0, x1 - x0) % _TWO_PI
            legs.append(
                _Leg(
                    x0,
                    y0,
                    z0,
                    x1,
                    y1,
                    z1,
                    (x1 - x0) / length,
                    (y1 - y0) / length,
                    length,
                    (z1 - z0) / length,
                    course,
                    leg_speeds[i],
                )
            )
        self._legs = legs
        self._leg = 0
        self._finished = False
        self._r2 = self.acceptance_radius**2

    # -- state -------------------------------------------------------------

    @property
    def active_leg(self) -> int:
        """Index k of the active leg (from waypoint k to k + 1)."""
        return self._leg

    @property
    def n_legs(self) -> int:
        return len(self._legs)

    @property
    def finished(self) -> bool:
        """True once a non-looping route has reached its last waypoint (never for loops)."""
        return self._finished

    @property
    def max_speed(self) -> float:
        """The largest |ν| [m/s] this behaviour ever commands (a climb or dive
        takes its vertical rate out of the leg speed)."""
        top = max(leg.speed for leg in self._legs)
        return max(top, self.max_vertical_rate) if self._has_z else top

    def reset(self) -> None:
        """Restart on leg 0."""
        self._leg = 0
        self._finished = False

    def cross_track_error(self, position: ArrayLike) -> float:
        """e [m] of a position from the active leg's line (positive to starboard)."""
        x, y = (float(c) for c in np.asarray(position, dtype=np.float64)[:2])
        leg = self._legs[self._leg]
        return -(x - leg.x0) * leg.sin + (y - leg.y0) * leg.cos

    # -- Controller ----------------------------------------------------------

    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
        """LOS course and the leg's speed for the vehicle at ``own`` (``leader`` is ignored)."""
        x, y, z = own.position.tolist()
        legs = self._legs
        if not self._finished:
            for _ in range(len(legs)):
                leg = legs[self._leg]
                dx, dy = x - leg.x1, y - leg.y1
                along = (x - leg.x0) * leg.cos + (y - leg.y0) * leg.sin
                if dx * dx + dy * dy > self._r2 and along < leg.length:
                    break
                if self._leg + 1 < len(legs):
                    self._leg += 1
                elif self.loop:
                    self._leg = 0
                else:
                    self._finished = True
                    break
        leg = legs[self._leg]
        if self._finished:
            vz = 0.0
            if self._has_z:
                vz = _clamp(self.vertical_gain * (leg.z1 - z), self.max_vertical_rate)
            return Command.from_velocity(t, np.array((0.0, 0.0, vz)), fallback_course=leg.course)
        ex, ey = x - leg.x0, y - leg.y0
        e = -ex * leg.sin + ey * leg.cos
        chi = leg.course - math.atan(e / self.lookahead)
        u = leg.speed
        vz = 0.0
        if self._has_z:
            along = ex * leg.cos + ey * leg.sin
            frac = 0.0 if along <= 0.0 else 1.0 if along >= leg.length else along / leg.length
            z_d = leg.z0 + frac * (leg.z1 - leg.z0)
            feedforward = u * leg.slope if 0.0 < frac < 1.0 else 0.0
            vz = _clamp(
                self.vertical_gain * (z_d - z) + feedforward,
                self.max_vertical_rate,
            )
            u = _horizontal_share(u, vz)
        return Command.from_velocity(
            t,
            np.array((u * math.cos(chi), u * math.sin(chi), vz)),
            fallback_course=leg.course % _TWO_PI,
        )


class Side(StrEnum):
    """Which side of the first leg a lawnmower's later legs lie on."""

    STARBOARD = "starboard"
    PORT = "port"


class Lawnmower(WaypointRoute):
    """A boustrophedon survey: ``n_legs`` parallel legs joined by short transfers.

    Args:
        origin: (2,) or (3,) NED start of the first leg [m]; with three values
            every waypoint is at that depth (a 3-D route).
        heading_deg: direction of the first leg [deg], clockwise from north.
            Legs alternate between this direction and its reverse.
        leg_length: length of each survey leg [m] > 0.
        spacing: distance between adjacent legs [m] > 0 (the transfer length).
        n_legs: number of survey legs ≥ 1.
        speed: survey speed [m/s] > 0.
        lookahead, acceptance_radius: as for :class:`WaypointRoute`.
        side: ``"starboard"`` (later legs to the right of the first leg's
            direction) or ``"port"``.
        transfer_speed: speed on the transfers [m/s] (default: ``speed``).

    Waypoints: leg i runs from ``o + i s n`` to ``o + i s n + L f`` for even
    i and back for odd i (f: unit vector along ``heading_deg``, n: unit
    vector to ``side``), so there are 2·n_legs waypoints and 2·n_legs − 1 legs.
    """

    def __init__(
        self,
        origin: ArrayLike,
        heading_deg: float,
        leg_length: float,
        spacing: float,
        n_legs: int,
        speed: float,
        *,
        lookahead: float,
        acceptance_radius: float,
        side: Side | str = Side.STARBOARD,
        transfer_speed: float | None = None,
        vertical_gain: float = 0.2,
        max_vertical_rate: float = 0.5,
    ) -> None:
        o = np.asarray(origin, dtype=np.float64)
        if o.shape not in ((2,), (3,)) or not np.all(np.isfinite(o)):
            raise ValueError(f"Lawnmower.origin must be 2 or 3 finite numbers, got {origin!r}")
        psi = math.radians(_checks.finite("Lawnmower.heading_deg", heading_deg))
        length = _checks.at_least("Lawnmower.leg_length", leg_length, 0.0, strict=True)
        gap = _checks.at_least("Lawnmower.spacing", spacing, 0.0, strict=True)
        if isinstance(n_legs, bool) or not isinstance(n_legs, int) or n_legs < 1:
            raise ValueError(f"Lawnmower.n_legs must be an integer ≥ 1, got {n_legs!r}")
        u = _checks.at_least("Lawnmower.speed", speed, 0.0, strict=True)
        u_t = (
            u
            if transfer_speed is None
            else _checks.at_least("Lawnmower.transfer_speed", transfer_speed, 0.0, strict=True)
        )
        self.side = _checks.choice("Lawnmower.side", side, Side)
        sign = 1.0 if self.side is Side.STARBOARD else -1.0
        fwd = np.array([math.cos(psi), math.sin(psi)])
        nrm = sign * np.array([-math.sin(psi), math.cos(psi)])
        pts = []
        for i in range(n_legs):
            start = o[:2] + i * gap * nrm
            end = start + length * fwd
            pts.extend([start, end] if i % 2 == 0 else [end, start])
        wp = np.array(pts)
        if o.shape == (3,):
            wp = np.column_stack([wp, np.full(wp.shape[0], o[2])])
        speeds = [u if k % 2 == 0 else u_t for k in range(wp.shape[0] - 1)]
        self.heading_deg = math.degrees(psi)
        self.leg_length = length
        self.spacing = gap
        self.survey_legs = n_legs
        super().__init__(
            wp,
            speeds,
            lookahead,
            acceptance_radius,
            loop=False,
            vertical_gain=vertical_gain,
            max_vertical_rate=max_vertical_rate,
        )


@dataclass(frozen=True)
class ScriptEntry:
    """One change of a :class:`Scripted` leader's orders.

    Attributes:
        t: time [s] from which the entry applies.
        course_deg: course over ground [deg], clockwise from north.
        speed: horizontal speed [m/s] ≥ 0.
        depth: target depth z [m] (NED, positive down), or None to keep the
            previous entry's depth target (no depth control if none was set).
    """

    t: float
    course_deg: float
    speed: float
    depth: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", _checks.finite("ScriptEntry.t", self.t))
        object.__setattr__(
            self, "course_deg", _checks.finite("ScriptEntry.course_deg", self.course_deg)
        )
        object.__setattr__(self, "speed", _checks.at_least("ScriptEntry.speed", self.speed, 0.0))
        if self.depth is not None:
            object.__setattr__(self, "depth", _checks.finite("ScriptEntry.depth", self.depth))


class Scripted:
    """Course / speed / depth orders that change at given times.

    Args:
        schedule: :class:`ScriptEntry` list with strictly increasing ``t``.
            At time t the latest entry with ``entry.t ≤ t`` applies; before
            the first entry the command is zero horizontal speed on the first
            entry's course.
        depth_gain: k_z [1/s] of the depth loop; default 0.1 (10 s time constant).
        max_vertical_rate: |vertical_rate| limit [m/s]; default 0.3 m/s
            (a REMUS-100-class AUV changes depth 30 m in ≈ 110 s, design
            notes "AUV").

    While a depth target is active, ``vertical_rate = clamp(k_z (depth − z),
    ±max_vertical_rate)``; without one it is 0.
    """

    def __init__(
        self,
        schedule: Sequence[ScriptEntry],
        *,
        depth_gain: float = 0.1,
        max_vertical_rate: float = 0.3,
    ) -> None:
        entries = list(schedule)
        if not entries:
            raise ValueError("Scripted.schedule must hold at least one ScriptEntry, got []")
        for i, e in enumerate(entries):
            if not isinstance(e, ScriptEntry):
                raise TypeError(f"Scripted.schedule[{i}] must be a ScriptEntry, got {e!r}")
            if i and e.t <= entries[i - 1].t:
                raise ValueError(
                    f"Scripted.schedule times must be strictly increasing, got "
                    f"schedule[{i}].t = {e.t!r} after {entries[i - 1].t!r}"
                )
        self.schedule: tuple[ScriptEntry, ...] = tuple(entries)
        self.depth_gain = _checks.at_least("Scripted.depth_gain", depth_gain, 0.0, strict=True)
        self.max_vertical_rate = _checks.at_least(
            "Scripted.max_vertical_rate", max_vertical_rate, 0.0, strict=True
        )
        self._times = [e.t for e in entries]
        self._course = [math.radians(e.course_deg) % _TWO_PI for e in entries]
        self._speed = [e.speed for e in entries]
        depth: list[float | None] = []
        current: float | None = None
        for e in entries:
            current = e.depth if e.depth is not None else current
            depth.append(current)
        self._depth = depth

    @property
    def max_speed(self) -> float:
        """The largest |ν| [m/s] this behaviour ever commands (a depth change
        takes its vertical rate out of the ordered speed)."""
        top = max(self._speed)
        has_depth = any(d is not None for d in self._depth)
        return max(top, self.max_vertical_rate) if has_depth else top

    def entry_at(self, t: float) -> ScriptEntry | None:
        """The entry in force at ``t`` (None before the first)."""
        i = bisect.bisect_right(self._times, t) - 1
        return self.schedule[i] if i >= 0 else None

    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
        """The orders in force at ``t`` (``leader`` is ignored)."""
        i = bisect.bisect_right(self._times, t) - 1
        if i < 0:
            return Command.from_velocity(t, np.zeros(3), fallback_course=self._course[0])
        chi, u, depth = self._course[i], self._speed[i], self._depth[i]
        vz = 0.0
        if depth is not None:
            vz = _clamp(self.depth_gain * (depth - float(own.position[2])), self.max_vertical_rate)
            u = _horizontal_share(u, vz)
        return Command.from_velocity(
            t, np.array((u * math.cos(chi), u * math.sin(chi), vz)), fallback_course=chi
        )


# ==========================================================================
# Prescribed trajectories
# ==========================================================================


@runtime_checkable
class Trajectory(Protocol):
    """A leader moving on a prescribed path, with exact kinematics.

    ``state(t)`` gives position, velocity, heading (= course over ground) and
    yaw rate (= course rate); ``sample(times)`` gives (T, 3) positions and
    (T, 3) velocities in one vectorised call.
    """

    def state(self, t: float) -> VehicleState: ...

    def sample(self, times: ArrayLike) -> tuple[FloatArray, FloatArray]: ...


def _course_of(vx: float, vy: float, fallback: float = 0.0) -> float:
    return math.atan2(vy, vx) % _TWO_PI if math.hypot(vx, vy) > _EPS_SPEED else fallback


def _times(times: ArrayLike) -> FloatArray:
    arr = np.asarray(times, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"times must be one-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"times must be finite, got {arr.tolist()!r}")
    return arr


@dataclass(frozen=True)
class ConstantVelocity:
    """Straight-line motion: ``p(t) = start + velocity · (t − t0)``.

    Attributes:
        start: (3,) NED position [m] at ``t0``.
        velocity: (3,) NED velocity [m/s].
        t0: reference time [s].
    """

    start: tuple[float, float, float]
    velocity: tuple[float, float, float]
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _checks.vector3("ConstantVelocity.start", self.start))
        object.__setattr__(
            self, "velocity", _checks.vector3("ConstantVelocity.velocity", self.velocity)
        )
        object.__setattr__(self, "t0", _checks.finite("ConstantVelocity.t0", self.t0))

    def state(self, t: float) -> VehicleState:
        dt = _time("ConstantVelocity.state t", t) - self.t0
        (px, py, pz), (vx, vy, vz) = self.start, self.velocity
        return _vehicle_state(
            (px + vx * dt, py + vy * dt, pz + vz * dt), (vx, vy, vz), _course_of(vx, vy), 0.0
        )

    def sample(self, times: ArrayLike) -> tuple[FloatArray, FloatArray]:
        dt = _times(times) - self.t0
        v = np.array(self.velocity)
        pos = np.array(self.start) + dt[:, None] * v
        return pos, np.broadcast_to(v, pos.shape).copy()


@dataclass(frozen=True)
class Circle:
    """Uniform motion on a horizontal circle.

    Attributes:
        centre: (3,) NED centre [m]; the circle lies at depth ``centre[2]``.
        radius: R [m] > 0.
        speed: tangential speed [m/s] ≥ 0.
        clockwise: True for clockwise seen from above (north → east → south).
        start_angle_deg: bearing of the leader from the centre at ``t0`` [deg],
            clockwise from north.
        t0: reference time [s].

    With θ(t) = θ₀ ± (U/R)(t − t0) (+ for clockwise), the position is
    c + R (cos θ, sin θ, 0), the velocity ±U (−sin θ, cos θ, 0), the course
    θ ± π/2 and the yaw rate ±U/R.
    """

    centre: tuple[float, float, float]
    radius: float
    speed: float
    clockwise: bool = True
    start_angle_deg: float = 0.0
    t0: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _checks.vector3("Circle.centre", self.centre))
        object.__setattr__(
            self, "radius", _checks.at_least("Circle.radius", self.radius, 0.0, strict=True)
        )
        object.__setattr__(self, "speed", _checks.at_least("Circle.speed", self.speed, 0.0))
        object.__setattr__(self, "clockwise", bool(self.clockwise))
        object.__setattr__(
            self, "start_angle_deg", _checks.finite("Circle.start_angle_deg", self.start_angle_deg)
        )
        object.__setattr__(self, "t0", _checks.finite("Circle.t0", self.t0))

    @property
    def yaw_rate(self) -> float:
        """Signed turn rate ±U/R [rad/s] (positive clockwise)."""
        omega = self.speed / self.radius
        return omega if self.clockwise else -omega

    def state(self, t: float) -> VehicleState:
        dt = _time("Circle.state t", t) - self.t0
        r = self.radius
        w = self.yaw_rate
        theta = math.radians(self.start_angle_deg) + w * dt
        c, s = math.cos(theta), math.sin(theta)
        cx, cy, cz = self.centre
        rw = r * w
        half = 0.5 * math.pi if self.clockwise else -0.5 * math.pi
        return _vehicle_state(
            (cx + r * c, cy + r * s, cz), (-rw * s, rw * c, 0.0), (theta + half) % _TWO_PI, w
        )

    def sample(self, times: ArrayLike) -> tuple[FloatArray, FloatArray]:
        dt = _times(times) - self.t0
        w = self.yaw_rate
        theta = math.radians(self.start_angle_deg) + w * dt
        c, s = np.cos(theta), np.sin(theta)
        cx, cy, cz = self.centre
        r = self.radius
        pos = np.column_stack([cx + r * c, cy + r * s, np.full_like(c, cz)])
        vel = np.column_stack([-r * w * s, r * w * c, np.zeros_like(c)])
        return pos, vel


class TrackFormatError(ValueError):
    """A malformed track file; the message names the file, line and column.

    Attributes:
        path: the file as given.
        line: 1-based line number in the file, or None for whole-file problems.
        column: the column name, or None.
    """

    def __init__(
        self, path: str, message: str, line: int | None = None, column: str | None = None
    ) -> None:
        where = path
        if line is not None:
            where += f" line {line}"
        if column is not None:
            where += f", column {column!r}"
        super().__init__(f"{where}: {message}")
        self.path = path
        self.line = line
        self.column = column


_LOCAL = ("t", "x", "y", "z")
_GEODETIC = ("t", "lat", "lon", "alt")


def pchip_slopes(t: FloatArray, p: FloatArray) -> FloatArray:
    """Node slopes (T, n) of the shape-preserving piecewise-cubic Hermite
    interpolant (PCHIP) of samples ``p`` (T, n) at times ``t`` (T,), per column.

    Fritsch & Carlson (1980, SIAM J. Numer. Anal. 17(2)) with the weighted
    harmonic mean of Fritsch & Butland (1984): with h_k = t_{k+1} − t_k and
    δ_k = (p_{k+1} − p_k)/h_k, an interior slope is 0 where δ_{k−1} and δ_k
    differ in sign or either is 0, else (w₁ + w₂)/(w₁/δ_{k−1} + w₂/δ_k) with
    w₁ = 2h_k + h_{k−1}, w₂ = h_k + 2h_{k−1}; the end slopes are the
    three-point one-sided estimate, set to 0 if its sign differs from δ and
    limited to 3δ when δ changes sign (the rule SciPy's PchipInterpolator
    uses). Each column is then monotone between samples: it never goes
    beyond its two neighbouring samples. With T = 2 the slopes are δ (linear).
    """
    h = np.diff(t)[:, None]
    delta = np.diff(p, axis=0) / h
    d = np.zeros_like(p)
    if t.size == 2:
        d[0] = d[1] = delta[0]
        return d
    h0, h1 = h[:-1], h[1:]
    d0, d1 = delta[:-1], delta[1:]
    w1, w2 = 2.0 * h1 + h0, h1 + 2.0 * h0
    same = (np.sign(d0) * np.sign(d1)) > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        d[1:-1] = np.where(same, (w1 + w2) / (w1 / d0 + w2 / d1), 0.0)
    for end, (ha, hb, da, db) in (
        (0, (h[0], h[1], delta[0], delta[1])),
        (-1, (h[-1], h[-2], delta[-1], delta[-2])),
    ):
        e = ((2.0 * ha + hb) * da - ha * db) / (ha + hb)
        e = np.where(np.sign(e) != np.sign(da), 0.0, e)
        e = np.where((np.sign(da) != np.sign(db)) & (np.abs(e) > 3.0 * np.abs(da)), 3.0 * da, e)
        d[end] = e
    return d


def _utc_ns(path: str, text: str, line: int) -> int:
    """An ISO 8601 instant as ns since the Unix epoch (UTC when no offset is given)."""
    try:
        ns = defaults.utc_ns(text)
    except ValueError:
        raise TrackFormatError(
            path, f"{text!r} is not an ISO 8601 instant", line=line, column="utc"
        ) from None
    if not 0 <= ns <= defaults.LOG_END_S * 1_000_000_000:
        raise TrackFormatError(
            path,
            f"{text!r} is outside {defaults.LOG_EPOCH_UTC} to {defaults.LOG_END_UTC} "
            "(the logs' ROS 2 stamps count int32 seconds since 1970)",
            line=line,
            column="utc",
        )
    return ns


class RecordedTrack:
    """A leader replaying a recorded track along a smooth interpolant of its fixes.

    Args:
        times: (T,) strictly increasing sample times [s], T ≥ 2.
        positions: (T, 3) NED positions [m] (or (T, 2): z = 0).
        start_utc: the UTC instant of ``times[0]`` [ns since the Unix epoch]
            when the file said (a ``utc`` column), else None.

    Position is the shape-preserving piecewise-cubic Hermite interpolant of
    the fixes, per axis (:func:`pchip_slopes`), and the **velocity is its
    exact derivative**, the yaw rate the curvature of the same curve
    (ω = (v_N a_E − v_E a_N)/|v_xy|²): what a follower is told about the
    leader's motion is the motion the leader makes, however far apart the
    fixes are. Between two fixes each coordinate moves monotonically from
    one to the other (no overshoot), so the replayed leader never runs
    backwards along the line between consecutive fixes and draws no loops;
    a pair of equal fixes is a stop. Heading is the course of the velocity
    (the last moving course while the track stands still).
    ``velocities`` holds the slopes at the fixes.

    Outside [``start_time``, ``end_time``] the leader is parked at the first
    (last) position with zero velocity and zero yaw rate.
    """

    def __init__(
        self, times: ArrayLike, positions: ArrayLike, *, start_utc: int | None = None
    ) -> None:
        t = np.asarray(times, dtype=np.float64)
        p = np.asarray(positions, dtype=np.float64)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"RecordedTrack.times must be a (T,) array with T ≥ 2, got {t.shape}")
        if p.ndim != 2 or p.shape[0] != t.size or p.shape[1] not in (2, 3):
            raise ValueError(
                f"RecordedTrack.positions must have shape ({t.size}, 3) or ({t.size}, 2), "
                f"got {p.shape}"
            )
        if not np.all(np.isfinite(t)):
            raise ValueError(f"RecordedTrack.times must be finite, got {t.tolist()!r}")
        if not np.all(np.isfinite(p)):
            raise ValueError("RecordedTrack.positions must be finite, got non-finite values")
        steps = np.diff(t)
        if np.any(steps <= 0.0):
            k = int(np.argmax(steps <= 0.0)) + 1
            raise ValueError(
                f"RecordedTrack.times must be strictly increasing, got times[{k}] = "
                f"{float(t[k])!r} after times[{k - 1}] = {float(t[k - 1])!r}"
            )
        if p.shape[1] == 2:
            p = np.column_stack([p, np.zeros(t.size)])
        self.start_utc = start_utc
        v = pchip_slopes(t, p)
        self.times: FloatArray = t.copy()
        self.positions: FloatArray = p.copy()
        self.velocities: FloatArray = v
        for arr in (self.times, self.positions, self.velocities):
            arr.setflags(write=False)
        # Cubic per segment in s = t − t_i: p = c0 + c1 s + c2 s² + c3 s³.
        h = steps[:, None]
        delta = np.diff(p, axis=0) / h
        c2 = (3.0 * delta - 2.0 * v[:-1] - v[1:]) / h
        c3 = (v[:-1] + v[1:] - 2.0 * delta) / (h * h)
        self._coef: FloatArray = np.stack([p[:-1], v[:-1], c2, c3], axis=1)  # (T-1, 4, 3)
        # Node courses, forward-filled through stationary samples (back-filled at the start).
        speed = np.hypot(v[:, 0], v[:, 1])
        raw = np.mod(np.arctan2(v[:, 1], v[:, 0]), _TWO_PI)
        moving = speed > _EPS_SPEED
        heads = np.zeros(t.size)
        if np.any(moving):
            idx = np.where(moving, np.arange(t.size), -1)
            idx = np.maximum.accumulate(idx)
            idx[idx < 0] = int(np.argmax(moving))
            heads = raw[idx]
        # Segment courses for a stop inside a segment: the course of its chord, else the node's.
        chord = np.diff(p, axis=0)
        chord_course = np.mod(np.arctan2(chord[:, 1], chord[:, 0]), _TWO_PI)
        seg_head = np.where(
            np.hypot(chord[:, 0], chord[:, 1]) > _EPS_SPEED, chord_course, heads[:-1]
        )
        self._t: list[float] = t.tolist()
        self._c: list[list[list[float]]] = self._coef.tolist()
        self._p: list[tuple[float, float, float]] = [
            (a, b, c) for a, b, c in cast("list[list[float]]", p.tolist())
        ]
        self._v: list[tuple[float, float, float]] = [
            (a, b, c) for a, b, c in cast("list[list[float]]", v.tolist())
        ]
        self._head: list[float] = heads.tolist()
        self._seg_head: list[float] = seg_head.tolist()

    @property
    def start_time(self) -> float:
        return self._t[0]

    @property
    def end_time(self) -> float:
        return self._t[-1]

    def state(self, t: float) -> VehicleState:
        t = _time("RecordedTrack.state t", t)
        times = self._t
        if t <= times[0] or t >= times[-1]:
            k = 0 if t <= times[0] else len(times) - 1
            exact = t == times[k]
            vel = self._v[k] if exact else (0.0, 0.0, 0.0)
            return _vehicle_state(self._p[k], vel, self._head[k], 0.0)
        i = bisect.bisect_right(times, t) - 1
        s = t - times[i]
        c0, c1, c2, c3 = self._c[i]
        px, py, pz = (c0[j] + s * (c1[j] + s * (c2[j] + s * c3[j])) for j in range(3))
        vx, vy, vz = (c1[j] + s * (2.0 * c2[j] + 3.0 * s * c3[j]) for j in range(3))
        ax = 2.0 * c2[0] + 6.0 * s * c3[0]
        ay = 2.0 * c2[1] + 6.0 * s * c3[1]
        v2 = vx * vx + vy * vy
        rate = (vx * ay - vy * ax) / v2 if v2 > _EPS_SPEED * _EPS_SPEED else 0.0
        return _vehicle_state(
            (px, py, pz), (vx, vy, vz), _course_of(vx, vy, self._seg_head[i]), rate
        )

    def sample(self, times: ArrayLike) -> tuple[FloatArray, FloatArray]:
        tq = _times(times)
        i = np.clip(np.searchsorted(self.times, tq, side="right") - 1, 0, self.times.size - 2)
        s = (np.clip(tq, self.times[0], self.times[-1]) - self.times[i])[:, None]
        c = self._coef[i]
        pos = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * c[:, 3]))
        vel = c[:, 1] + s * (2.0 * c[:, 2] + 3.0 * s * c[:, 3])
        vel[(tq < self.times[0]) | (tq > self.times[-1])] = 0.0
        return pos, vel

    # -- files -----------------------------------------------------------------

    @classmethod
    def from_csv(
        cls, path: str | PathLike[str], *, reference: Sequence[float] | None = None
    ) -> RecordedTrack:
        """Read a track from a CSV file with a header row.

        Two layouts (column order free, names case-insensitive, extra columns
        ignored, blank lines and lines starting with ``#`` skipped):

        * ``t,x,y[,z]`` — local NED metres (z = 0 when absent);
        * ``t,lat,lon[,alt]`` — WGS-84 degrees and metres above the ellipsoid,
          converted to the local-level frame
          (:func:`~flexfollow.geodesy.geodetic_to_local_level`) about
          ``reference`` = (lat°, lon°[, alt m]), or about the first row when
          None: north/east on the tangent plane, z = alt₀ − alt. Without an
          ``alt`` column every fix is at the reference's height, so a surface
          track stays at z = 0 however long it is.

        Instead of ``t`` [s], the time may be a ``utc`` column of ISO 8601
        instants (``2024-05-01T12:00:03Z``; no offset means UTC): t is then
        the seconds since the first fix, and :attr:`start_utc` that fix's
        instant (the scenario's start for the logs).

        Raises:
            TrackFormatError: naming the file, line number and column, for a
                missing or ambiguous header, bytes that are not UTF-8, a row
                with the wrong number of fields, a value that is not a (finite) number, a latitude
                outside [-90, 90], a time not after the previous row's, or
                fewer than two data rows.
        """
        name = str(path)
        data = Path(path).read_bytes()
        try:
            text = _checks.utf8_text(data)
        except _checks.NotUtf8 as exc:
            raise TrackFormatError(name, exc.describe(line=False), line=exc.line) from None
        with io.StringIO(text, newline="") as fh:
            reader = csv.reader(fh)
            header: list[str] | None = None
            header_line = 0
            rows: list[tuple[int, list[str]]] = []
            for row in reader:
                if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                    continue
                if header is None:
                    header = [c.strip().lower() for c in row]
                    header_line = reader.line_num
                else:
                    rows.append((reader.line_num, row))
        if header is None:
            raise TrackFormatError(
                name, "no header; expected columns 't,x,y[,z]' or 't,lat,lon[,alt]'"
            )
        for c in set(header):
            if header.count(c) > 1 and c in _LOCAL + _GEODETIC:
                raise TrackFormatError(name, f"column {c!r} appears twice", line=header_line)
        has_local = "x" in header or "y" in header
        has_geo = "lat" in header or "lon" in header
        if has_local and has_geo:
            raise TrackFormatError(
                name,
                f"header {header!r} mixes local (x, y) and geodetic (lat, lon) columns; keep one",
                line=header_line,
            )
        layout = _GEODETIC if has_geo else _LOCAL
        utc = "t" not in header and "utc" in header
        if utc:
            header = ["t" if c == "utc" else c for c in header]
        missing = [c for c in layout[:3] if c not in header]
        if missing:
            raise TrackFormatError(
                name,
                f"missing column(s) {', '.join(repr(c) for c in missing)}: header is {header!r}, "
                "expected 't,x,y[,z]' or 't,lat,lon[,alt]'",
                line=header_line,
            )
        cols = [(c, header.index(c)) for c in layout if c in header]
        values = np.zeros((len(rows), 4))
        prev_t, prev_text, prev_line = -math.inf, "", 0
        start_ns: int | None = None
        for r, (line, row) in enumerate(rows):
            if len(row) != len(header):
                raise TrackFormatError(
                    name,
                    f"expected {len(header)} fields like the header {','.join(header)!r}, "
                    f"got {len(row)}: {row!r}",
                    line=line,
                )
            for c, j in cols:
                text = row[j].strip()
                if utc and c == "t":
                    ns = _utc_ns(name, text, line)
                    start_ns = ns if start_ns is None else start_ns
                    values[r, 0] = (ns - start_ns) * 1e-9
                    continue
                try:
                    val = float(text)
                except ValueError:
                    raise TrackFormatError(
                        name, f"{text!r} is not a number", line=line, column=c
                    ) from None
                if not math.isfinite(val):
                    raise TrackFormatError(
                        name, f"{text!r} is not a finite number", line=line, column=c
                    )
                if c == "lat" and abs(val) > 90.0:
                    raise TrackFormatError(
                        name, f"latitude {text!r} is outside [-90, 90]", line=line, column=c
                    )
                values[r, layout.index(c)] = val
            t = float(values[r, 0])
            t_text = row[header.index("t")].strip()
            if t <= prev_t:
                raise TrackFormatError(
                    name,
                    f"time {t_text!r} is not after {prev_text!r} (line {prev_line}); "
                    "times must be strictly increasing",
                    line=line,
                    column="t",
                )
            prev_t, prev_text, prev_line = t, t_text, line
        if len(rows) < 2:
            raise TrackFormatError(name, f"needs at least 2 data rows, got {len(rows)}")
        if layout is _LOCAL:
            return cls(values[:, 0], values[:, 1:], start_utc=start_ns)
        has_alt = "alt" in header
        lat0, lon0, alt0 = as_reference(
            (values[0, 1], values[0, 2], values[0, 3]) if reference is None else reference
        )
        alts = values[:, 3] if has_alt else np.full(len(rows), alt0)
        ned = geodetic_to_local_level(values[:, 1], values[:, 2], alts, (lat0, lon0, alt0))
        return cls(values[:, 0], ned, start_utc=start_ns)

    def to_csv(
        self, path: str | PathLike[str], *, reference: Sequence[float] | None = None
    ) -> None:
        """Write the track as ``t,x,y,z`` or, with ``reference``, ``t,lat,lon,alt``.

        Numbers are written with ``repr`` (round-trip exact for floats).
        """
        with Path(path).open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            if reference is None:
                w.writerow(_LOCAL)
                for t, (x, y, z) in zip(self._t, self._p, strict=True):
                    w.writerow([repr(t), repr(x), repr(y), repr(z)])
                return
            lat, lon, alt = local_level_to_geodetic(self.positions, reference)
            w.writerow(_GEODETIC)
            for row in zip(self._t, lat.tolist(), lon.tolist(), alt.tolist(), strict=True):
                w.writerow([repr(float(v)) for v in row])
