"""The formation benchmark's situations (version 1): fixed, seeded, versioned.

A situation is a function of the vehicle type, the controller under test and
a seed that returns a :class:`Case`: a ready world plus the evaluation window.
Every controller is asked for the same thing — the same :class:`Formation`
in the same world — so the numbers compare. Changing any situation means a
new ``SUITE_VERSION``.

Per vehicle type (:data:`PROFILES`) the situations scale with the cruise speed
U and the formation distance D; the follower starts 2·D behind its
equilibrium and the evaluation window opens after the first assembly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from flexfollow.controller import Controller
from flexfollow.geometry import formation_vector, leader_frame
from flexfollow.parameters import Formation, Limits
from flexfollow.sim.disturbances import GnssNoise, OceanCurrent, Wind
from flexfollow.sim.leaders import Circle, Scripted, ScriptEntry, WaypointRoute
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, FormationChange, World
from flexfollow.vehicles.auv import remus100
from flexfollow.vehicles.base import Vehicle
from flexfollow.vehicles.multirotor import multirotor
from flexfollow.vehicles.simple_marine import simple_marine
from flexfollow.vehicles.usv import otter

SUITE_VERSION = "1"


class VehicleKind(StrEnum):
    OTTER = "otter"
    MULTIROTOR = "multirotor"
    AUV = "remus100"
    SIMPLE_MARINE = "simple_marine"


class Situation(StrEnum):
    STRAIGHT = "straight"
    STEPS = "steps"
    SUSTAINED_TURN = "sustained_turn"
    SHARP_TURN = "sharp_turn"
    RECKLESS_BEARING = "reckless_bearing"
    STOP_RESTART = "stop_restart"
    DEGRADED_LINK = "degraded_link"
    CROSS_CURRENT = "cross_current"
    GNSS_NOISE = "gnss_noise"


@dataclass(frozen=True)
class Profile:
    """How a vehicle type is asked to follow: cruise speed, limits, formation.

    Attributes:
        factory: builds the vehicle (with ``command_delay``).
        cruise: leader speed U [m/s].
        u_max, u_min: the follower's speed limits [m/s].
        distance: D [m]; bearing: Ψ [deg]; depth: z of both vehicles [m].
        delay: the follower's set-point delay [s].
        collision_radius: a separation below this counts as a collision [m].
        lookahead: the leader route's LOS look-ahead [m].
    """

    factory: Callable[..., Vehicle]
    cruise: float
    u_max: float
    u_min: float
    distance: float
    bearing: float
    depth: float
    delay: float
    collision_radius: float
    lookahead: float


PROFILES: dict[VehicleKind, Profile] = {
    VehicleKind.OTTER: Profile(otter, 1.5, 3.0, 0.0, 30.0, 240.0, 0.0, 0.5, 3.0, 25.0),
    VehicleKind.MULTIROTOR: Profile(multirotor, 5.0, 10.0, 0.0, 20.0, 240.0, -30.0, 0.1, 2.0, 30.0),
    VehicleKind.AUV: Profile(remus100, 1.5, 2.5, 0.5, 20.0, 240.0, 20.0, 0.5, 3.0, 25.0),
    VehicleKind.SIMPLE_MARINE: Profile(
        simple_marine, 2.0, 4.0, 0.0, 30.0, 240.0, 0.0, 0.5, 3.0, 25.0
    ),
}


ControllerFactory = Callable[[Formation, Limits, Vehicle], Controller]
"""Builds the controller under test from the formation asked for, the limits
and the follower's vehicle (its planarity and its response, from which
controllers may derive their gains)."""


@dataclass(frozen=True)
class Case:
    """One run of the benchmark, ready to go.

    Attributes:
        world: the world (fresh, runs once).
        duration: [s].
        window: (t0, t1) evaluation window [s].
        collision_radius: [m].
        distance: D asked for at the start [m].
        event: time [s] of the situation's disturbance (a reference change, a
            turn, the stop), which ends the first assembly; None for none.
    """

    world: World
    duration: float
    window: tuple[float, float]
    collision_radius: float
    distance: float
    event: float | None = None


SITUATIONS_QUICK = (Situation.STRAIGHT, Situation.SHARP_TURN, Situation.RECKLESS_BEARING)
"""The ``--quick`` subset."""

TUNING_SITUATIONS = (Situation.STRAIGHT, Situation.SHARP_TURN)
"""Where gains are tuned; every other situation is then held out."""


def _start(
    p: Profile, f: Formation, heading: float, origin: np.ndarray | None = None
) -> np.ndarray:
    """Follower start: 2·D behind its equilibrium at t = 0 (leader at ``origin``)."""
    t_hat = np.array([math.cos(heading), math.sin(heading), 0.0])
    x, y, z = leader_frame(t_hat, "course")
    d = formation_vector(f.distance, f.bearing, f.elevation, x, y, z)
    e = (np.array([0.0, 0.0, p.depth]) if origin is None else origin) + d
    start = e - 2.0 * f.distance * t_hat
    start[2] = p.depth
    return start


def _leader_start(body: Body, p: Profile) -> np.ndarray:
    if body.trajectory is not None:
        return np.asarray(body.trajectory.state(0.0).position, dtype=np.float64)
    return np.array([0.0, 0.0, p.depth])


def build_case(
    situation: Situation,
    kind: VehicleKind,
    controller: ControllerFactory,
    seed: int = 0,
    *,
    quick: bool = False,
) -> Case:
    """The world of ``situation`` for ``kind`` with the controller under test."""
    p = PROFILES[kind]
    u, dist = p.cruise, p.distance
    formation = Formation(dist, p.bearing)
    limits = Limits(p.u_max, p.u_min)
    leader_vehicle = p.factory()
    follower_vehicle = p.factory(command_delay=p.delay)
    z = p.depth
    scale = 0.5 if quick else 1.0
    assemble = 150.0  # s: the evaluation starts after this

    duration = 500.0
    schedule: tuple[FormationChange, ...] = ()
    link: LeaderLink | None = None
    current: OceanCurrent | None = None
    wind: Wind | None = None
    nav_noise: GnssNoise | None = None
    leader_body: Body
    length = 10_000.0

    def route(
        waypoints: list[tuple[float, float]], lookahead: float = p.lookahead
    ) -> WaypointRoute:
        pts = (
            np.array([[n, e, z] for n, e in waypoints])
            if not leader_vehicle.planar
            else np.array(waypoints)
        )
        return WaypointRoute(pts, u, lookahead, max(5.0, 0.4 * lookahead))

    def leader(ctrl: Controller) -> Body:
        return Body("leader", leader_vehicle, ctrl, position=np.array([0.0, 0.0, z]), speed=u)

    leader_body = leader(route([(0.0, 0.0), (length, 0.0)]))
    event: float | None = None
    if situation is Situation.STRAIGHT:
        duration = 400.0
    elif situation is Situation.STEPS:
        duration = 600.0
        event = 200.0
        schedule = (
            FormationChange(Formation(1.5 * dist, p.bearing), time=event),
            FormationChange(Formation(1.5 * dist, p.bearing + 60.0), time=320.0),
            FormationChange(Formation(dist, p.bearing), time=440.0),
        )
    elif situation is Situation.SUSTAINED_TURN:
        radius = 5.0 * dist
        circle = Circle((radius, 0.0, z), radius, u, clockwise=True, start_angle_deg=180.0)
        leader_body = Body("leader", trajectory=circle)
        duration = 500.0
    elif situation is Situation.SHARP_TURN:
        event = 220.0
        turn_at = u * event
        leader_body = leader(
            route([(0.0, 0.0), (turn_at, 0.0), (turn_at, length)], lookahead=0.5 * p.lookahead)
        )
        duration = 450.0
    elif situation is Situation.RECKLESS_BEARING:
        duration = 400.0
        formation = Formation(dist, 90.0)  # starboard, then across the leader to port
        event = 220.0
        schedule = (FormationChange(Formation(dist, 300.0), time=event),)
    elif situation is Situation.STOP_RESTART:
        course = 0.0
        event = 200.0
        script = Scripted([
            ScriptEntry(0.0, course, u, depth=z if not leader_vehicle.planar else None),
            ScriptEntry(event, course, 0.0),
            ScriptEntry(320.0, course, u),
        ])  # fmt: skip
        leader_body = leader(script)
        duration = 500.0
    elif situation is Situation.DEGRADED_LINK:
        link = LeaderLink(1.0, latency=0.5, loss=0.2, seed=seed + 11)
        event = 250.0
        turn_at = u * event
        leader_body = leader(route([(0.0, 0.0), (turn_at, 0.0), (turn_at + 1000.0, 1000.0)]))
        duration = 500.0
    elif situation is Situation.CROSS_CURRENT:
        flow = np.array([0.0, 0.3 * u, 0.0])
        if kind is VehicleKind.MULTIROTOR:
            wind = Wind(flow * 2.0, seed=seed + 13)  # a 3 m/s crosswind for the 5 m/s UAV
        else:
            current = OceanCurrent(flow, seed=seed + 13)
        duration = 400.0
    elif situation is Situation.GNSS_NOISE:
        link = LeaderLink(5.0, latency=0.1, position_noise=GnssNoise(1.5, 3.0, seed=seed + 17,
                          time_constant=20.0), seed=seed + 19)  # fmt: skip
        nav_noise = GnssNoise(1.5, 3.0, seed=seed + 23, time_constant=20.0)
        event = 250.0
        turn_at = u * event
        leader_body = leader(route([(0.0, 0.0), (turn_at, 0.0), (turn_at + 1000.0, 1000.0)]))
        duration = 450.0
    else:  # pragma: no cover - every member is handled above
        raise ValueError(f"unknown situation {situation!r}")

    start_course = 0.0
    if leader_body.trajectory is not None:
        v0 = leader_body.trajectory.state(0.0).velocity
        start_course = math.atan2(float(v0[1]), float(v0[0]))
    ctrl = controller(formation, limits, follower_vehicle)
    follower = Body(
        "follower",
        follower_vehicle,
        ctrl,
        position=_start(p, formation, start_course, _leader_start(leader_body, p)),
        speed=u,
        leader="leader",
        link=link,
        navigation_noise=nav_noise,
        schedule=schedule,
    )
    world = World([leader_body, follower], dt=0.05, current=current, wind=wind)
    if quick:
        duration = assemble + scale * (duration - assemble)
    return Case(
        world=world,
        duration=duration,
        window=(assemble, duration),
        collision_radius=p.collision_radius,
        distance=dist,
        event=event,
    )
