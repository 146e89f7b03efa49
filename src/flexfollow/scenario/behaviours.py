"""Leader behaviours of a scenario file: their tables and what each one builds.

A *steered* behaviour (route, lawnmower, scripted) is an autopilot program
that drives a vehicle model (:func:`steered` gives its controller); a
*prescribed* one (constant velocity, circle, recorded track) is exact
kinematics without a model (:func:`trajectory`). :data:`flexfollow.registry.LEADERS`
lists them all, so the schema, the docs and the world builder agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, Self

import numpy as np
from pydantic import BeforeValidator, Field, ValidationInfo, field_validator, model_validator

from flexfollow.controller import Controller
from flexfollow.scenario.fields import (
    TIME_MAX_S,
    Angle,
    Bool,
    Coordinate,
    Count,
    PositiveLength,
    PositiveSpeed,
    Problem,
    Rate,
    Speed,
    Table,
    Vec2or3,
    Vec3,
    Velocity3,
    limit,
    one_or_many,
    raise_problems,
    resolve_path,
)
from flexfollow.sim.leaders import (
    Circle,
    ConstantVelocity,
    Lawnmower,
    RecordedTrack,
    Scripted,
    ScriptEntry,
    Trajectory,
    WaypointRoute,
)


class RouteBehaviour(Table):
    """``kind = "route"``: LOS guidance along straight legs (``WaypointRoute``)."""

    kind: Literal["route"]
    waypoints_ned_m: Annotated[tuple[Vec2or3, ...], Field(min_length=2)]
    speed_mps: Annotated[
        tuple[PositiveSpeed, ...], BeforeValidator(one_or_many), Field(min_length=1)
    ]
    lookahead_m: PositiveLength = 20.0
    acceptance_radius_m: PositiveLength = 10.0
    loop: Bool = False
    vertical_gain_per_s: Rate = 0.2
    max_vertical_rate_mps: PositiveSpeed = 0.5

    @property
    def n_legs(self) -> int:
        n = len(self.waypoints_ned_m)
        return n if self.loop else n - 1

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        widths = {len(w) for w in self.waypoints_ned_m}
        if len(widths) > 1:
            problems.append(
                (
                    ("waypoints_ned_m",),
                    "every waypoint must have the same length: all [n, e] or all [n, e, d]",
                )
            )
        n_speeds = len(self.speed_mps)
        if n_speeds not in (1, self.n_legs):
            problems.append(
                (
                    ("speed_mps",),
                    f"must be one number or one per leg ({self.n_legs} legs"
                    f"{', the closing leg of the loop included' if self.loop else ''}), "
                    f"got {n_speeds} values",
                )
            )
        wps = self.waypoints_ned_m
        for i in range(self.n_legs):
            a, b = wps[i], wps[(i + 1) % len(wps)]
            if math.hypot(b[0] - a[0], b[1] - a[1]) < 1e-6:
                problems.append(
                    (
                        ("waypoints_ned_m", (i + 1) % len(wps)),
                        f"must differ horizontally from waypoint {i}",
                    )
                )
        raise_problems(problems)
        return self


class LawnmowerBehaviour(Table):
    """``kind = "lawnmower"``: a boustrophedon survey (``Lawnmower``)."""

    kind: Literal["lawnmower"]
    origin_ned_m: Vec2or3
    heading_deg: Angle = 0.0
    leg_length_m: PositiveLength
    spacing_m: PositiveLength
    legs: Count
    speed_mps: PositiveSpeed
    transfer_speed_mps: PositiveSpeed | None = None
    lookahead_m: PositiveLength = 20.0
    acceptance_radius_m: PositiveLength = 10.0
    side: Literal["starboard", "port"] = "starboard"
    vertical_gain_per_s: Rate = 0.2
    max_vertical_rate_mps: PositiveSpeed = 0.5

    @property
    def n_legs(self) -> int:
        """Route legs: the survey legs and the transfers between them."""
        return 2 * self.legs - 1


class ScriptOrder(Table):
    """One entry of a scripted leader: from ``t_s`` on, hold this course and speed."""

    t_s: Annotated[float, Field(strict=True, allow_inf_nan=False), limit(TIME_MAX_S, "116 days")]
    course_deg: Angle
    speed_mps: Speed
    depth_m: Coordinate | None = None


class ScriptedBehaviour(Table):
    """``kind = "scripted"``: course / speed / depth orders at given times (``Scripted``)."""

    kind: Literal["scripted"]
    orders: Annotated[tuple[ScriptOrder, ...], Field(min_length=1)]
    depth_gain_per_s: Rate = 0.1
    max_vertical_rate_mps: PositiveSpeed = 0.3

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        for i in range(1, len(self.orders)):
            if self.orders[i].t_s <= self.orders[i - 1].t_s:
                problems.append(
                    (
                        ("orders", i, "t_s"),
                        f"must be after the previous order's t_s = {self.orders[i - 1].t_s:g}, "
                        f"got {self.orders[i].t_s:g}",
                    )
                )
        raise_problems(problems)
        return self


class ConstantVelocityBehaviour(Table):
    """``kind = "constant_velocity"``: prescribed straight line from ``position_ned_m``."""

    kind: Literal["constant_velocity"]
    velocity_ned_mps: Velocity3


class CircleBehaviour(Table):
    """``kind = "circle"``: prescribed uniform motion on a horizontal circle."""

    kind: Literal["circle"]
    centre_ned_m: Vec3
    radius_m: PositiveLength
    speed_mps: Speed
    clockwise: Bool = True
    start_angle_deg: Angle = 0.0


class TrackBehaviour(Table):
    """``kind = "track"``: replay a CSV track (``RecordedTrack.from_csv``)."""

    kind: Literal["track"]
    csv: Annotated[str, Field(strict=True, min_length=1)]
    reference_lat_lon_alt: Vec2or3 | None = None

    @field_validator("csv")
    @classmethod
    def _exists(cls, value: str, info: ValidationInfo) -> str:
        path = resolve_path(value, info.context)
        if not path.is_file():
            raise ValueError(f"no such file: {path}")
        return value

    @field_validator("reference_lat_lon_alt")
    @classmethod
    def _latitude(cls, value: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if value is not None and abs(value[0]) > 90.0:
            raise ValueError(f"latitude must be in [-90, 90], got {value[0]:g}")
        return value


Behaviour = Annotated[
    RouteBehaviour
    | LawnmowerBehaviour
    | ScriptedBehaviour
    | ConstantVelocityBehaviour
    | CircleBehaviour
    | TrackBehaviour,
    Field(discriminator="kind"),
]

STEERED_KINDS = frozenset({"route", "lawnmower", "scripted"})
"""Behaviours that steer a vehicle model through its autopilot."""
PRESCRIBED_KINDS = frozenset({"constant_velocity", "circle", "track"})
"""Prescribed trajectories: exact kinematics, no vehicle model."""
ROUTE_KINDS = frozenset({"route", "lawnmower"})
"""Behaviours with legs (``active_leg``), which ``leader_leg`` schedules need."""


def steered(beh: Any) -> Controller:
    """The autopilot controller a steered behaviour table describes."""
    match beh:
        case RouteBehaviour():
            speeds = beh.speed_mps[0] if len(beh.speed_mps) == 1 else list(beh.speed_mps)
            return WaypointRoute(
                np.array(beh.waypoints_ned_m),
                speeds,
                beh.lookahead_m,
                beh.acceptance_radius_m,
                beh.loop,
                vertical_gain=beh.vertical_gain_per_s,
                max_vertical_rate=beh.max_vertical_rate_mps,
            )
        case LawnmowerBehaviour():
            return Lawnmower(
                np.array(beh.origin_ned_m),
                beh.heading_deg,
                beh.leg_length_m,
                beh.spacing_m,
                beh.legs,
                beh.speed_mps,
                lookahead=beh.lookahead_m,
                acceptance_radius=beh.acceptance_radius_m,
                side=beh.side,
                transfer_speed=beh.transfer_speed_mps,
                vertical_gain=beh.vertical_gain_per_s,
                max_vertical_rate=beh.max_vertical_rate_mps,
            )
        case ScriptedBehaviour():
            return Scripted(
                [ScriptEntry(o.t_s, o.course_deg, o.speed_mps, o.depth_m) for o in beh.orders],
                depth_gain=beh.depth_gain_per_s,
                max_vertical_rate=beh.max_vertical_rate_mps,
            )
    raise TypeError(f"not a steered behaviour: {beh!r}")  # unreachable after validation


def trajectory(
    beh: Any, position_ned_m: Sequence[float], resolve: Callable[[str], Path]
) -> Trajectory:
    """The prescribed trajectory a table describes (``position_ned_m``: the
    vehicle's start, used by ``constant_velocity``; ``resolve``: a file path
    from the scenario, relative to its directory)."""
    match beh:
        case ConstantVelocityBehaviour():
            return ConstantVelocity(_vec3(position_ned_m), _vec3(beh.velocity_ned_mps))
        case CircleBehaviour():
            return Circle(
                _vec3(beh.centre_ned_m),
                beh.radius_m,
                beh.speed_mps,
                clockwise=beh.clockwise,
                start_angle_deg=beh.start_angle_deg,
            )
        case TrackBehaviour():
            ref = beh.reference_lat_lon_alt
            return RecordedTrack.from_csv(
                resolve(beh.csv), reference=None if ref is None else list(ref)
            )
    raise TypeError(f"not a prescribed trajectory: {beh!r}")  # unreachable after validation


def _vec3(v: Sequence[float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def leader_events(behaviour: Any, time: np.ndarray, position: np.ndarray) -> tuple[float, ...]:
    """Times [s] of a behaviour's events in a run: the switches of the active
    leg of a route or lawnmower, the orders after t = 0 of a scripted leader
    (none for prescribed trajectories).

    The leg switches are replayed from the recorded (true) positions with
    the route's own rule (within ``acceptance_radius_m`` of the leg's end, or
    past it along track); with navigation noise on the leader the run itself
    switched on the noisy positions, so a switch may differ by a step or two.
    """
    if isinstance(behaviour, ScriptedBehaviour):
        end = float(time[-1])
        return tuple(o.t_s for o in behaviour.orders if 0.0 < o.t_s <= end)
    if isinstance(behaviour, (RouteBehaviour, LawnmowerBehaviour)):
        route = steered(behaviour)
        assert isinstance(route, WaypointRoute)
        return leg_switches(route, time, position)
    return ()


def leg_switches(route: WaypointRoute, time: np.ndarray, position: np.ndarray) -> tuple[float, ...]:
    wp = route.waypoints
    n_wp = wp.shape[0]
    xy = position[:-1, :2]  # the world steers on every sample but the last
    events: list[float] = []
    leg, k0 = 0, 0
    r2 = route.acceptance_radius**2
    visits = 0
    while k0 < xy.shape[0] and visits <= route.n_legs:
        a, b = wp[leg, :2], wp[(leg + 1) % n_wp, :2]
        seg = b - a
        length = float(np.hypot(*seg))
        rel = xy[k0:]
        along = (rel - a) @ (seg / length)
        done = (np.sum((rel - b) ** 2, axis=1) <= r2) | (along >= length)
        hits = np.flatnonzero(done)
        if hits.size == 0:
            break
        k1 = k0 + int(hits[0])
        visits = visits + 1 if k1 == k0 else 0
        if leg + 1 < route.n_legs:
            leg += 1
        elif route.loop:
            leg = 0
        else:
            break  # finished: no leg after the last
        events.append(float(time[k1]))
        k0 = k1
    return tuple(events)
