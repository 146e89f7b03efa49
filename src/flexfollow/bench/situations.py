"""The formation benchmark's situations (version 2): fixed, seeded, versioned.

A situation is a function of the vehicle type, the controller under test and
a seed that returns a :class:`Case`: a ready world plus the evaluation window.
Every controller is asked for the same thing — the same :class:`Formation`
in the same world — so the numbers compare. Changing any situation means a
new ``SUITE_VERSION``.

Per vehicle type (:data:`PROFILES`) the situations scale with the cruise speed
U and the formation distance D; the follower starts 2·D behind its
equilibrium and the evaluation window opens at :data:`ASSEMBLE` (100 s),
after the first assembly.

**What a seed changes** (version 2; docs/benchmark.md, "Seeds"): every
situation is random in three independent ways, each drawn from its own
stream ``SeedSequence([seed, purpose])``:

* *start*: the follower starts within 0.2·D of its nominal start, heading
  within ±20° of north;
* *link*: where the situation has no link of its own, the leader's reports
  arrive over :data:`NOMINAL_LINK` (10 Hz, 0.1 s latency, 2 % loss, 0.3 m
  white position noise per axis, 0.05 m/s velocity noise);
* *disturbance*: a zero-mean Gauss-Markov current (marine, σ = 0.05 m/s,
  T = 300 s) or gusts (multirotor, σ = 0.5 m/s, T = 10 s) on top of the
  situation's own mean flow, acting on leader and follower alike.

**Leader replay.** Nothing the follower does changes the leader, so the
leader's motion for a (situation, vehicle, seed) is simulated once per
process (:func:`leader_track`) and replayed, sample for sample, as a
prescribed trajectory (:class:`Replay`) in every run that shares it. The
follower sees bit-identical leader states either way (a test checks this).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from flexfollow.controller import Controller
from flexfollow.geometry import formation_vector, leader_frame
from flexfollow.parameters import Formation, Limits
from flexfollow.registry import LEADERS, VEHICLES
from flexfollow.scenario.behaviours import steered, trajectory
from flexfollow.sim.disturbances import GnssNoise, OceanCurrent, Wind
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, FormationChange, World
from flexfollow.state import VehicleState
from flexfollow.vehicles.base import Vehicle

SUITE_VERSION = "2"

DT = 0.1
"""Simulator and guidance step of every case [s]: 10 Hz, a usual guidance
rate for these vehicles. Version 1 ran at 20 Hz; at 10 Hz the RMS errors of
the sharp-turn and steps cases agree with 20 Hz to within 1 % for every
vehicle (one chaotic AUV case aside), at half the cost (docs/benchmark.md)."""


class VehicleKind(StrEnum):
    """The benchmark's vehicle types: entries of :data:`flexfollow.registry.VEHICLES`
    by name (the suite fixes which four, and each one's :class:`Profile`)."""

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
    MOOS_TURN = "moos_turn"
    SURVEY = "survey"


@dataclass(frozen=True)
class Profile:
    """How a vehicle type is asked to follow: cruise speed, limits, formation.

    Attributes:
        factory: builds the vehicle (with ``command_delay``): the registry's
            (:data:`flexfollow.registry.VEHICLES`) entry of the same name.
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


def _vehicle(kind: VehicleKind) -> Callable[..., Vehicle]:
    return VEHICLES[kind.value].factory


PROFILES: dict[VehicleKind, Profile] = {
    VehicleKind.OTTER: Profile(
        _vehicle(VehicleKind.OTTER), 1.5, 3.0, 0.0, 30.0, 240.0, 0.0, 0.5, 3.0, 25.0
    ),
    VehicleKind.MULTIROTOR: Profile(
        _vehicle(VehicleKind.MULTIROTOR), 5.0, 10.0, 0.0, 20.0, 240.0, -30.0, 0.1, 2.0, 30.0
    ),
    VehicleKind.AUV: Profile(
        _vehicle(VehicleKind.AUV), 1.5, 2.5, 0.5, 20.0, 240.0, 20.0, 0.5, 3.0, 25.0
    ),
    VehicleKind.SIMPLE_MARINE: Profile(
        _vehicle(VehicleKind.SIMPLE_MARINE), 2.0, 4.0, 0.0, 30.0, 240.0, 0.0, 0.5, 3.0, 25.0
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


SITUATIONS_QUICK = (Situation.SHARP_TURN, Situation.RECKLESS_BEARING)
"""The ``--quick`` subset (with the otter and the multirotor only)."""

EVALUATION_SEEDS = (0, 1, 2, 3, 4)
"""The seeds every column is evaluated on (≥ 5: docs/benchmark.md, "Statistics")."""

TRAINING: tuple[tuple[Situation, int], ...] = (
    (Situation.SHARP_TURN, 1001),
    (Situation.STEPS, 1002),
    (Situation.DEGRADED_LINK, 1003),
    (Situation.CROSS_CURRENT, 1004),
)
"""The tuning set: (situation, seed) pairs. A turn, reference changes, a
lossy link and a steady run in a cross current, each with a seed of its own,
disjoint from :data:`EVALUATION_SEEDS`; every other situation is held out, and
every evaluation seed is. Without a steady-state run the tuner trades steady
precision for transients it is never shown (docs/benchmark.md, "Tuning")."""

TRAINING_QUICK: tuple[tuple[Situation, int], ...] = ((Situation.SHARP_TURN, 1001),)
"""The ``--quick`` tuning set."""

TUNING_SITUATIONS = tuple(dict.fromkeys(s for s, _ in TRAINING))
"""The situations that appear in the tuning set (marked † in the report)."""

NOMINAL_LINK = {"rate_hz": 10.0, "latency": 0.1, "loss": 0.02, "sigma": 0.3, "velocity_std": 0.05}
"""The leader link of every situation that has none of its own."""

_PURPOSE = {"start": 1, "link": 2, "link_noise": 3, "disturbance": 4, "nav": 5}


def seed_of(seed: int, purpose: str) -> np.random.SeedSequence:
    """The stream of one random process of a case (module docstring)."""
    return np.random.SeedSequence([seed, _PURPOSE[purpose]])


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


class Replay:
    """A recorded leader motion replayed exactly at the recording's sample times.

    ``state(t)`` returns the sample k = round(t/dt) (the world asks only at
    sample times); a time between samples is refused rather than guessed.
    """

    def __init__(
        self,
        dt: float,
        position: ArrayLike,
        velocity: ArrayLike,
        heading: ArrayLike,
        yaw_rate: ArrayLike,
    ) -> None:
        self.dt = float(dt)
        self.position = np.array(position, dtype=np.float64)
        self.velocity = np.array(velocity, dtype=np.float64)
        self.heading = [float(h) for h in np.asarray(heading)]
        self.yaw_rate = [float(r) for r in np.asarray(yaw_rate)]
        for a in (self.position, self.velocity):
            a.setflags(write=False)

    def _index(self, t: float) -> int:
        k = round(t / self.dt)
        if abs(k * self.dt - t) > 1e-6 or not 0 <= k < len(self.heading):
            raise ValueError(f"Replay has no sample at t={t!r} s")
        return k

    def state(self, t: float) -> VehicleState:
        k = self._index(t)
        return VehicleState.unchecked(
            self.position[k], self.velocity[k], self.heading[k], self.yaw_rate[k]
        )

    def sample(self, times: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        idx = [self._index(float(t)) for t in np.asarray(times, dtype=np.float64)]
        return self.position[idx].copy(), self.velocity[idx].copy()


@dataclass(frozen=True)
class _Scene:
    """Everything of a case except the follower's controller."""

    leader: Callable[[], Body]
    """Builds a fresh leader body (controllers hold state)."""
    behaviour: Any
    """The leader's behaviour as a scenario file gives it: an instance of its
    :data:`flexfollow.registry.LEADERS` entry's table, which builds the leader."""
    formation: Formation
    schedule: tuple[FormationChange, ...]
    link: Callable[[], LeaderLink | None]
    current: Callable[[], OceanCurrent | None]
    wind: Callable[[], Wind | None]
    nav_noise: Callable[[], GnssNoise | None]
    duration: float
    event: float | None
    planar_leader: bool


ASSEMBLE = 100.0
"""The evaluation window opens this long after the start [s]."""


def _no_files(name: str) -> Path:
    """The ``resolve`` of a bench behaviour: no situation reads a file."""
    raise ValueError(f"a benchmark situation reads no files, asked for {name!r}")


def _scene(situation: Situation, kind: VehicleKind, seed: int, quick: bool) -> _Scene:
    p = PROFILES[kind]
    u, dist = p.cruise, p.distance
    z = p.depth
    formation = Formation(dist, p.bearing)
    probe = p.factory()
    planar = probe.planar
    duration = 500.0
    schedule: tuple[FormationChange, ...] = ()
    flow = np.zeros(3)
    length = 10_000.0
    own_link: Callable[[], LeaderLink | None] | None = None
    nav: Callable[[], GnssNoise | None] = lambda: None  # noqa: E731
    event: float | None = None

    def behaviour(kind: str, **fields: Any) -> Any:
        """The leader's behaviour table, validated as a scenario file's would be."""
        return LEADERS[kind].table.model_validate({"kind": kind, **fields})

    def route(waypoints: list[tuple[float, float]], lookahead: float = p.lookahead) -> Any:
        wps = [(n, e) if planar else (n, e, z) for n, e in waypoints]
        return behaviour("route", waypoints_ned_m=wps, speed_mps=u, lookahead_m=lookahead,
                         acceptance_radius_m=max(5.0, 0.4 * lookahead))  # fmt: skip

    leader_behaviour = route([(0.0, 0.0), (length, 0.0)])
    if situation is Situation.STRAIGHT:
        duration = 250.0
    elif situation is Situation.STEPS:
        duration = 450.0
        event = 150.0
        schedule = (
            FormationChange(Formation(1.5 * dist, p.bearing), time=event),
            FormationChange(Formation(1.5 * dist, p.bearing + 60.0), time=250.0),
            FormationChange(Formation(dist, p.bearing), time=350.0),
        )
    elif situation is Situation.SUSTAINED_TURN:
        radius = 5.0 * dist
        leader_behaviour = behaviour(
            "circle", centre_ned_m=(radius, 0.0, z), radius_m=radius, speed_mps=u,
            clockwise=True, start_angle_deg=180.0,
        )  # fmt: skip

        duration = 350.0
    elif situation is Situation.SHARP_TURN:
        event = 170.0
        turn_at = u * event
        leader_behaviour = route([(0.0, 0.0), (turn_at, 0.0), (turn_at, length)], 0.5 * p.lookahead)
        duration = 350.0
    elif situation is Situation.RECKLESS_BEARING:
        duration = 300.0
        formation = Formation(dist, 90.0)  # starboard, then across the leader to port
        event = 150.0
        schedule = (FormationChange(Formation(dist, 300.0), time=event),)
    elif situation is Situation.STOP_RESTART:
        event = stop = 150.0

        leader_behaviour = behaviour("scripted", orders=[
            {"t_s": 0.0, "course_deg": 0.0, "speed_mps": u, "depth_m": None if planar else z},
            {"t_s": stop, "course_deg": 0.0, "speed_mps": 0.0},
            {"t_s": 250.0, "course_deg": 0.0, "speed_mps": u},
        ])  # fmt: skip

        duration = 400.0
    elif situation is Situation.DEGRADED_LINK:
        own_link = lambda: LeaderLink(  # noqa: E731
            1.0, latency=0.5, loss=0.2, seed=seed_of(seed, "link")
        )
        event = 200.0
        turn_at = u * event
        leader_behaviour = route([(0.0, 0.0), (turn_at, 0.0), (turn_at + 1000.0, 1000.0)])
        duration = 400.0
    elif situation is Situation.CROSS_CURRENT:
        flow = np.array([0.0, 0.3 * u, 0.0]) * (2.0 if kind is VehicleKind.MULTIROTOR else 1.0)
        duration = 300.0
    elif situation is Situation.GNSS_NOISE:
        own_link = lambda: LeaderLink(  # noqa: E731
            5.0, latency=0.1, seed=seed_of(seed, "link"), position_noise=GnssNoise(
                1.5, 3.0, seed=seed_of(seed, "link_noise"), time_constant=20.0)
        )  # fmt: skip
        nav = lambda: GnssNoise(1.5, 3.0, seed=seed_of(seed, "nav"), time_constant=20.0)  # noqa: E731
        event = 200.0
        turn_at = u * event
        leader_behaviour = route([(0.0, 0.0), (turn_at, 0.0), (turn_at + 1000.0, 1000.0)])
        duration = 350.0
    elif situation is Situation.MOOS_TURN:
        # The MOOS-IvP BHV_Trail example: 2 m/s north for 400 m, a 90° right
        # turn, east for 400 m; the follower at Ψ = 270°. Legs scale as 200 s
        # of the vehicle's cruise speed (literally 400 m for simple_marine).
        formation = Formation(dist, 270.0)
        event = 200.0
        leg = u * event
        leader_behaviour = route([(0.0, 0.0), (leg, 0.0), (leg, leg)], 0.5 * p.lookahead)
        duration = 2.0 * event
    elif situation is Situation.SURVEY:
        # A lawnmower survey: legs of 130 s at U, 3·D apart, turning to starboard;
        # the first turn ends the assembly.
        event = 130.0
        spacing = 3.0 * dist

        leader_behaviour = behaviour(
            "lawnmower", origin_ned_m=(0.0, 0.0, z) if not planar else (0.0, 0.0),
            heading_deg=0.0, leg_length_m=u * event, spacing_m=spacing, legs=3, speed_mps=u,
            lookahead_m=p.lookahead, acceptance_radius_m=max(5.0, 0.4 * p.lookahead),
        )  # fmt: skip

        duration = 400.0
    else:  # pragma: no cover - every member is handled above
        raise ValueError(f"unknown situation {situation!r}")

    if own_link is None:
        nl = NOMINAL_LINK

        def link() -> LeaderLink | None:
            noise = GnssNoise(nl["sigma"], nl["sigma"], seed=seed_of(seed, "link_noise"))
            return LeaderLink(nl["rate_hz"], latency=nl["latency"], loss=nl["loss"],
                              position_noise=noise, velocity_noise_std=nl["velocity_std"],
                              seed=seed_of(seed, "link"))  # fmt: skip
    else:
        link = own_link

    mean = flow

    def current() -> OceanCurrent | None:
        if kind is VehicleKind.MULTIROTOR:
            return None
        return OceanCurrent.from_std(mean, 0.05, 300.0, seed=seed_of(seed, "disturbance"))

    def wind() -> Wind | None:
        if kind is not VehicleKind.MULTIROTOR:
            return None
        return Wind.from_std(mean, 0.5, 10.0, seed=seed_of(seed, "disturbance"))

    if quick:
        duration = ASSEMBLE + 0.5 * (duration - ASSEMBLE)
    if LEADERS[leader_behaviour.kind].prescribed:  # exact kinematics, no vehicle
        path = trajectory(leader_behaviour, (0.0, 0.0, z), _no_files)

        def leader() -> Body:
            return Body("leader", trajectory=path)
    else:  # a vehicle of the follower's type that the behaviour steers

        def leader() -> Body:
            position = np.array([0.0, 0.0, z])
            return Body("leader", p.factory(), steered(leader_behaviour), position=position,
                        speed=u)  # fmt: skip

    return _Scene(leader, leader_behaviour, formation, schedule, link, current, wind, nav,
                  duration, event, planar)  # fmt: skip


@functools.lru_cache(maxsize=256)
def leader_track(situation: Situation, kind: VehicleKind, seed: int, quick: bool) -> Replay:
    """The leader's motion in a case, simulated alone (module docstring).

    A pure function of its arguments, memoised per process: a run that
    shares (situation, vehicle, seed) reuses it instead of simulating the
    leader again.
    """
    sc = _scene(situation, kind, seed, quick)
    world = World([sc.leader()], dt=DT, current=sc.current(), wind=sc.wind())
    r = world.run(sc.duration)["leader"]
    return Replay(DT, r.position, r.velocity, r.heading, r.yaw_rate)


def build_case(
    situation: Situation,
    kind: VehicleKind,
    controller: ControllerFactory,
    seed: int = 0,
    *,
    quick: bool = False,
    replay: bool = True,
) -> Case:
    """The world of ``situation`` for ``kind`` with the controller under test.

    ``replay`` (default) replays the leader from :func:`leader_track` instead
    of simulating it in the same world; the results are the same.
    """
    p = PROFILES[kind]
    sc = _scene(situation, kind, seed, quick)
    leader_body = sc.leader()
    if leader_body.trajectory is not None:
        s0 = leader_body.trajectory.state(0.0)
        origin = np.asarray(s0.position, dtype=np.float64)
        course = math.atan2(float(s0.velocity[1]), float(s0.velocity[0]))
    else:
        origin, course = leader_body.position, leader_body.heading
    if replay and leader_body.vehicle is not None:
        leader_body = Body("leader", trajectory=leader_track(situation, kind, seed, quick))
    formation = sc.formation
    follower_vehicle = p.factory(command_delay=p.delay)
    rng = np.random.default_rng(seed_of(seed, "start"))
    radius = 0.2 * p.distance * math.sqrt(rng.uniform())
    angle = rng.uniform(0.0, 2.0 * math.pi)
    start = _start(p, formation, course, origin)
    start[:2] += radius * np.array([math.cos(angle), math.sin(angle)])
    heading = math.radians(rng.uniform(-20.0, 20.0)) % (2.0 * math.pi)
    ctrl = controller(formation, Limits(p.u_max, p.u_min), follower_vehicle)
    follower = Body(
        "follower",
        follower_vehicle,
        ctrl,
        position=start,
        heading=heading,
        speed=p.cruise,
        leader="leader",
        link=sc.link(),
        navigation_noise=sc.nav_noise(),
        schedule=sc.schedule,
    )
    world = World([leader_body, follower], dt=DT, current=sc.current(), wind=sc.wind())
    return Case(
        world=world,
        duration=sc.duration,
        window=(ASSEMBLE, sc.duration),
        collision_radius=p.collision_radius,
        distance=p.distance,
        event=sc.event,
    )
