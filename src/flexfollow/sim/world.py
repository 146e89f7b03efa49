"""The world: N vehicles, their controllers, links, disturbances and tows.

One :class:`World` is one run. Each simulator step (fixed ``dt``, default
0.05 s) at time t:

1. every body's true state is observed (models: ``observe(x, env)``;
   prescribed trajectories: ``state(t)``);
2. each follower's link is offered its leader's true state;
3. every controlled body measures itself (GNSS noise on position, if set),
   receives what its link delivered by t, and its controller computes a
   velocity set-point, which reaches the autopilot after the vehicle's
   command delay; the autopilot's actuator commands pass the actuator delay;
4. tow forces for the step are computed from the states at t (each sweep
   cable's lumped-mass line is then advanced over the step with its ends
   moving at their velocity at t: :func:`~flexfollow.sim.tow.cable_rk4_step`);
5. every model is advanced by one RK4 step (:func:`~flexfollow.sim.integrate.rk4_step`)
   with its actuator command and environment (current, wind, tow force)
   held over the step.

Results are preallocated arrays in a :class:`SimResult`. Every random
process (links, GNSS noise, current, wind) carries its own explicit seed,
so a world built from the same description gives bit-identical results.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from flexfollow import _checks
from flexfollow.controller import Controller, NeighbourAware
from flexfollow.parameters import Formation
from flexfollow.sim.disturbances import GnssNoise, OceanCurrent, Wind
from flexfollow.sim.integrate import CommandDelay, rk4_step
from flexfollow.sim.leaders import Trajectory
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.tow import (
    SweepCable,
    cable_forces,
    cable_rk4_step,
    initial_nodes,
    tow_point_motion,
)
from flexfollow.state import Command, FollowerStatus, LeaderMeasurement, VehicleState
from flexfollow.vehicles.base import CALM, Autopilot, Environment, Vehicle, VehicleModel

FloatArray = _checks.FloatArray

_STATUS_CODE = {s: i for i, s in enumerate(FollowerStatus)}


class SimulationError(RuntimeError):
    """A run cannot go on (a state became non-finite, a name is unknown)."""


@dataclass(frozen=True)
class FormationChange:
    """A change of a follower's formation reference during a run.

    Exactly one trigger: ``time`` [s] (applied at the first step with t ≥ time)
    or ``leader_leg`` (applied when the leader's route — a controller with an
    ``active_leg`` such as :class:`~flexfollow.sim.leaders.WaypointRoute` —
    reaches that 0-based leg).
    """

    formation: Formation
    time: float | None = None
    leader_leg: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.formation, Formation):
            raise TypeError(
                f"FormationChange.formation must be a Formation, got {self.formation!r}"
            )
        if (self.time is None) == (self.leader_leg is None):
            raise ValueError("FormationChange needs exactly one of time or leader_leg")
        if self.time is not None:
            object.__setattr__(self, "time", _checks.finite("FormationChange.time", self.time))
        if self.leader_leg is not None:
            leg = _checks.at_least("FormationChange.leader_leg", self.leader_leg, 0.0)
            if leg != int(leg):
                raise ValueError(
                    f"FormationChange.leader_leg must be a whole number, got {self.leader_leg!r}"
                )
            object.__setattr__(self, "leader_leg", int(leg))


@dataclass(frozen=True)
class Body:
    """One vehicle in the world.

    Exactly one of ``vehicle`` (dynamics + autopilot, steered by
    ``controller``) or ``trajectory`` (prescribed motion, no dynamics) is given.

    Attributes:
        name: unique name (used in results and logs).
        vehicle: the simulated vehicle, or None for a prescribed trajectory.
        controller: what steers the vehicle (a leader behaviour or a follower).
        trajectory: prescribed motion, or None.
        position: initial NED position [m] (vehicles only).
        heading: initial heading [rad] (vehicles only).
        speed: initial speed through the water [m/s] (vehicles only).
        leader: name of the body this one follows, or None.
        link: how leader reports reach this body; None = a perfect report
            (true position and velocity) every step.
        navigation_noise: GNSS error on this body's own measured position.
        avoid: names of other bodies whose positions are passed to the
            controller as repulsion neighbours (the leader is always repelled
            when the follower has ``repulsion``).
        schedule: formation reference changes (the controller must have
            ``set_formation``), applied in order.
    """

    name: str
    vehicle: Vehicle | None = None
    controller: Controller | None = None
    trajectory: Trajectory | None = None
    position: FloatArray = field(default_factory=lambda: np.zeros(3))
    heading: float = 0.0
    speed: float = 0.0
    leader: str | None = None
    link: LeaderLink | None = None
    navigation_noise: GnssNoise | None = None
    avoid: tuple[str, ...] = ()
    schedule: tuple[FormationChange, ...] = ()

    def __post_init__(self) -> None:
        where = f"Body {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"Body.name must be a non-empty string, got {self.name!r}")
        if (self.vehicle is None) == (self.trajectory is None):
            raise ValueError(f"{where}: give exactly one of vehicle or trajectory")
        if self.vehicle is not None and self.controller is None:
            raise ValueError(f"{where}: a vehicle needs a controller")
        if self.trajectory is not None and self.leader is not None:
            raise ValueError(f"{where}: a prescribed trajectory cannot follow a leader")
        object.__setattr__(self, "position", _checks.vector(f"{where}.position", self.position))
        object.__setattr__(self, "heading", _checks.finite(f"{where}.heading", self.heading))
        object.__setattr__(self, "speed", _checks.finite(f"{where}.speed", self.speed))
        object.__setattr__(self, "avoid", tuple(self.avoid))
        object.__setattr__(self, "schedule", tuple(self.schedule))
        if self.schedule and not hasattr(self.controller, "set_formation"):
            raise ValueError(f"{where}: a schedule needs a controller with set_formation")
        if any(c.leader_leg is not None for c in self.schedule) and self.leader is None:
            raise ValueError(f"{where}: a leader_leg schedule needs a leader")


@dataclass(frozen=True)
class Tow:
    """A sweep cable joining the tow points of two vehicles.

    Attributes:
        a, b: names of the two bodies (vehicles, not trajectories).
        cable: the line (:class:`~flexfollow.sim.tow.SweepCable`).
        bight: (3,) NED direction the slack line is laid out towards at the
            start (e.g. astern of the pair), or None for a straight line.
    """

    a: str
    b: str
    cable: SweepCable
    bight: FloatArray | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.cable, SweepCable):
            raise TypeError(f"Tow {self.a!r}-{self.b!r}: cable must be a SweepCable")
        if self.a == self.b:
            raise ValueError(f"Tow joins {self.a!r} to itself")
        if self.bight is not None:
            object.__setattr__(self, "bight", _checks.vector("Tow.bight", self.bight))


@dataclass(frozen=True)
class TowTrack:
    """One tow's time series (T,) each: tensions [N] at each end and the
    largest segment tension, total stretch [m] and chord [m]."""

    a: str
    b: str
    tension_a: FloatArray
    tension_b: FloatArray
    tension_max: FloatArray
    stretch: FloatArray
    chord: FloatArray


@dataclass(frozen=True)
class VehicleTrack:
    """One body's time series, a view into :class:`SimResult` (NED, SI).

    Attributes:
        name: the body's name.
        position, velocity: (T, 3) true NED position [m] / velocity over ground [m/s].
        heading: (T,) [rad]; yaw_rate: (T,) [rad/s].
        command: (T, 3) the controller's ν [m/s] (NaN for trajectories).
        status: (T,) int8 index into :class:`~flexfollow.state.FollowerStatus`
            order (tracking, predicting, lost); −1 where not a follower.
        error: (T, 3) guidance error l [m]; lookahead: (T,) Δ [m];
            equilibrium: (T, 3) E [m]; formation_vector: (T, 3) 𝐃 [m];
            phase: (T,) int8 :class:`~flexfollow.guidance.Phase` (−1 when none).
        reference: (T, 3) the controller's formation reference (D [m], Ψ [deg],
            Φ [deg]) at each step; NaN where the controller has none.
        leg: (T,) int16 active leg of a route-following controller (−1 where none).
        planar: whether the body moves in the horizontal plane (its controller's
            ``planar``, else its vehicle's).
        state: (T, n) model states (columns ``state_names``), empty for trajectories.
        actuator: (T, m) actuator commands applied (after the delay).
    """

    name: str
    position: FloatArray
    velocity: FloatArray
    heading: FloatArray
    yaw_rate: FloatArray
    command: FloatArray
    status: np.ndarray
    error: FloatArray
    lookahead: FloatArray
    equilibrium: FloatArray
    formation_vector: FloatArray
    phase: np.ndarray
    reference: FloatArray
    leg: np.ndarray
    state: FloatArray
    actuator: FloatArray
    state_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    leader: str | None
    planar: bool = False


@dataclass(frozen=True)
class SimResult:
    """All time series of one run.

    Attributes:
        time: (T,) [s].
        dt: step [s].
        names: body names, in order.
        tracks: one :class:`VehicleTrack` per body.
        link_counters: per follower name, (sent, dropped, delivered).
        tows: one :class:`TowTrack` per tow.
    """

    time: FloatArray
    dt: float
    names: tuple[str, ...]
    tracks: tuple[VehicleTrack, ...]
    link_counters: dict[str, tuple[int, int, int]]
    tows: tuple[TowTrack, ...] = ()

    def __getitem__(self, name: str) -> VehicleTrack:
        try:
            return self.tracks[self.names.index(name)]
        except ValueError:
            raise KeyError(f"no body named {name!r}; bodies: {', '.join(self.names)}") from None


class _Runtime:
    """Mutable per-body state of a run (the world's bookkeeping, not API)."""

    def __init__(self, body: Body, dt: float) -> None:
        self.body = body
        self.autopilot: Autopilot | None = None
        self.x: FloatArray = np.zeros(0)
        self.sp_delay: CommandDelay[Command] | None = None
        self.act_delay: CommandDelay[FloatArray] | None = None
        self.u: FloatArray = np.zeros(0)
        if body.vehicle is not None:
            self.autopilot = body.vehicle.make_autopilot()
            self.x = np.asarray(
                body.vehicle.model.initial_state(body.position, body.heading, body.speed),
                dtype=np.float64,
            )
        self.dt = dt


class World:
    """A run of several bodies: build it, call :meth:`run` once.

    Args:
        bodies: the vehicles and trajectories; names must be unique and every
            ``leader`` / ``avoid`` name must exist.
        dt: fixed step [s] (0.05 s default: 20 Hz, a typical guidance rate).
        current: ocean current (marine models use it), or None for still water.
        wind: wind (multirotors use it), or None.
        tows: sweep cables joining pairs of vehicles.
    """

    def __init__(
        self,
        bodies: Sequence[Body],
        *,
        dt: float = 0.05,
        current: OceanCurrent | None = None,
        wind: Wind | None = None,
        tows: Sequence[Tow] = (),
    ) -> None:
        self.dt = _checks.at_least("World.dt", dt, 0.0, strict=True)
        self.bodies = tuple(bodies)
        if not self.bodies:
            raise ValueError("World.bodies must not be empty")
        names = [b.name for b in self.bodies]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"World.bodies: duplicate names {dupes}")
        for b in self.bodies:
            for ref in (b.leader, *b.avoid):
                if ref is not None and ref not in names:
                    raise ValueError(f"Body {b.name!r} refers to unknown body {ref!r}")
            if b.leader == b.name:
                raise ValueError(f"Body {b.name!r} cannot follow itself")
        self.names = tuple(names)
        self.tows = tuple(tows)
        by_name = {b.name: b for b in self.bodies}
        for tow in self.tows:
            for end in (tow.a, tow.b):
                if end not in by_name:
                    raise ValueError(f"Tow refers to unknown body {end!r}")
                if by_name[end].vehicle is None:
                    raise ValueError(f"Tow end {end!r} must be a vehicle, not a trajectory")
        self.current = current
        self.wind = wind
        self._ran = False

    def _environment(self, t: float) -> Environment:
        if self.current is None and self.wind is None:
            return CALM
        zero = CALM.current
        return Environment(
            current=zero if self.current is None else self.current.value(t),
            wind=zero if self.wind is None else self.wind.value(t),
        )

    def run(self, duration: float, *, progress: Callable[[float], None] | None = None) -> SimResult:
        """Simulate ``duration`` [s] and return the time series.

        ``progress``, if given, is called with the fraction done (0-1) about
        every 1 % of the run (for progress bars).
        """
        if self._ran:
            raise SimulationError("a World runs once (controllers and links hold state)")
        self._ran = True
        dt = self.dt
        n_steps = round(_checks.at_least("duration", duration, 0.0, strict=True) / dt)
        n_t = n_steps + 1
        rts = [_Runtime(b, dt) for b in self.bodies]
        index = {n: i for i, n in enumerate(self.names)}
        time = np.arange(n_t, dtype=np.float64) * dt
        nv = len(rts)
        pos = np.full((nv, n_t, 3), np.nan)
        vel = np.full((nv, n_t, 3), np.nan)
        head = np.full((nv, n_t), np.nan)
        yaw_rate = np.full((nv, n_t), np.nan)
        cmd = np.full((nv, n_t, 3), np.nan)
        status = np.full((nv, n_t), -1, dtype=np.int8)
        err = np.full((nv, n_t, 3), np.nan)
        look = np.full((nv, n_t), np.nan)
        equi = np.full((nv, n_t, 3), np.nan)
        dvec = np.full((nv, n_t, 3), np.nan)
        phase = np.full((nv, n_t), -1, dtype=np.int8)
        ref = np.full((nv, n_t, 3), np.nan)
        legs = np.full((nv, n_t), -1, dtype=np.int16)
        pending = [list(b.schedule) for b in self.bodies]
        states = [np.full((n_t, rt.x.size), np.nan) for rt in rts]
        acts = [
            np.full((n_t, len(rt.body.vehicle.model.input_names) if rt.body.vehicle else 0), np.nan)
            for rt in rts
        ]
        leader_idx = [None if b.leader is None else index[b.leader] for b in self.bodies]
        avoid_idx = [tuple(index[n] for n in b.avoid) for b in self.bodies]
        true_states: list[VehicleState] = [VehicleState.unchecked(np.zeros(3), np.zeros(3))] * nv
        n_tow = len(self.tows)
        tow_idx = [(index[tw.a], index[tw.b]) for tw in self.tows]
        tow_series = np.full((n_tow, 5, n_t), np.nan)
        nodes: list[FloatArray | None] = [None] * n_tow
        forces = np.zeros((nv, 3))

        report_every = max(1, n_t // 100)
        for k in range(n_t):
            t = float(time[k])
            if progress is not None and k % report_every == 0:
                progress(k / n_steps)
            env = self._environment(t)
            # 1. Observe.
            for i, rt in enumerate(rts):
                b = rt.body
                if b.vehicle is not None:
                    x = rt.x
                    if not math.isfinite(float(x.sum())):
                        raise SimulationError(
                            f"body {b.name!r}: state became non-finite at t={t:.3f} s: "
                            f"{x.tolist()!r}"
                        )
                    s = b.vehicle.model.observe(x, env)
                    states[i][k] = x
                else:
                    assert b.trajectory is not None
                    s = b.trajectory.state(t)
                true_states[i] = s
                pos[i, k] = s.position
                vel[i, k] = s.velocity
                head[i, k] = s.heading
                yaw_rate[i, k] = s.yaw_rate
            # 4. Tow forces from the states at t (recorded at every sample).
            if n_tow:
                forces[:] = 0.0
                current = env.current
                for j, (tw, (ia, ib)) in enumerate(zip(self.tows, tow_idx, strict=True)):
                    ends = [
                        tow_point_motion(
                            true_states[m].position,
                            true_states[m].velocity,
                            true_states[m].heading,
                            true_states[m].yaw_rate,
                            _model_of(rts[m]).tow_point,
                        )
                        for m in (ia, ib)
                    ]
                    if nodes[j] is None:
                        mean_v = 0.5 * (ends[0].velocity + ends[1].velocity)
                        nodes[j] = initial_nodes(
                            ends[0].position, ends[1].position, tw.cable,
                            bight=tw.bight, velocity=mean_v,
                        )  # fmt: skip
                    xn = nodes[j]
                    assert xn is not None
                    if not math.isfinite(float(xn.sum())):
                        raise SimulationError(
                            f"tow {tw.a!r}-{tw.b!r}: cable state became non-finite at t={t:.3f} s"
                        )
                    cf = cable_forces(xn, ends[0], ends[1], current, tw.cable)
                    forces[ia] += cf.force_a
                    forces[ib] += cf.force_b
                    tow_series[j, :, k] = (
                        cf.tension_a, cf.tension_b, cf.tension_max, cf.stretch, cf.chord
                    )  # fmt: skip
                    if k < n_steps:
                        nodes[j] = cable_rk4_step(t, xn, ends[0], ends[1], current, tw.cable, dt)
            if k == n_steps:
                break
            # 2-3. Links, controllers, autopilots.
            for i, rt in enumerate(rts):
                b = rt.body
                li = leader_idx[i]
                if li is not None and b.link is not None:
                    b.link.offer(t, true_states[li])
                if b.vehicle is None:
                    continue
                assert b.controller is not None and rt.autopilot is not None
                if pending[i]:
                    _apply_schedule(
                        pending[i], t, b.controller, rts[li] if li is not None else None
                    )
                leg = getattr(b.controller, "active_leg", None)
                if isinstance(leg, int):
                    legs[i, k] = leg
                formation = getattr(b.controller, "formation", None)
                if isinstance(formation, Formation):
                    ref[i, k] = (formation.distance, formation.bearing_deg, formation.elevation_deg)
                own = true_states[i]
                if b.navigation_noise is not None:
                    own = VehicleState.unchecked(
                        b.navigation_noise.apply(t, own.position),
                        own.velocity,
                        own.heading,
                        own.yaw_rate,
                    )
                msgs: list[LeaderMeasurement] | None = None
                if li is not None:
                    if b.link is not None:
                        msgs = b.link.receive(t)
                    else:
                        ls = true_states[li]
                        msgs = [LeaderMeasurement(t, ls.position, ls.velocity, heading=ls.heading)]
                if avoid_idx[i] and isinstance(b.controller, NeighbourAware):
                    nbs = np.array([true_states[j].position for j in avoid_idx[i]])
                    c = b.controller.update(t, own, msgs, neighbours=nbs)
                else:
                    c = b.controller.update(t, own, msgs)
                _record_command(c, i, k, cmd, status, err, look, equi, dvec, phase)
                if rt.sp_delay is None:
                    rt.sp_delay = CommandDelay(b.vehicle.command_delay, dt, c)
                u = np.asarray(
                    rt.autopilot.command(t, dt, own, rt.sp_delay.push(c)), dtype=np.float64
                )
                if rt.act_delay is None:
                    rt.act_delay = CommandDelay(b.vehicle.actuator_delay, dt, u)
                rt.u = rt.act_delay.push(u)
                acts[i][k] = rt.u
            # 5. Integrate.
            for i, rt in enumerate(rts):
                if rt.body.vehicle is not None:
                    env_i = env
                    if n_tow:
                        env_i = Environment(
                            current=env.current, wind=env.wind, force=forces[i].copy()
                        )
                    rt.x = rk4_step(rt.body.vehicle.model, t, rt.x, rt.u, env_i, dt)

        tracks = []
        for i, b in enumerate(self.bodies):
            model = b.vehicle.model if b.vehicle is not None else None
            tracks.append(
                VehicleTrack(
                    name=b.name,
                    position=pos[i],
                    velocity=vel[i],
                    heading=head[i],
                    yaw_rate=yaw_rate[i],
                    command=cmd[i],
                    status=status[i],
                    error=err[i],
                    lookahead=look[i],
                    equilibrium=equi[i],
                    formation_vector=dvec[i],
                    phase=phase[i],
                    reference=ref[i],
                    leg=legs[i],
                    state=states[i],
                    actuator=acts[i],
                    state_names=tuple(model.state_names) if model else (),
                    actuator_names=tuple(model.input_names) if model else (),
                    leader=b.leader,
                    planar=bool(
                        getattr(b.controller, "planar", b.vehicle.planar if b.vehicle else False)
                    ),
                )
            )
        counters = {
            b.name: (b.link.sent, b.link.dropped, b.link.delivered)
            for b in self.bodies
            if b.link is not None
        }
        if progress is not None:
            progress(1.0)
        tow_tracks = tuple(
            TowTrack(tw.a, tw.b, *(tow_series[j, c] for c in range(5)))
            for j, tw in enumerate(self.tows)
        )
        return SimResult(
            time=time,
            dt=dt,
            names=self.names,
            tracks=tuple(tracks),
            link_counters=counters,
            tows=tow_tracks,
        )


def _apply_schedule(
    pending: list[FormationChange], t: float, controller: Controller, leader: _Runtime | None
) -> None:
    """Apply every due change at the head of ``pending`` (in order)."""
    while pending:
        change = pending[0]
        if change.time is not None:
            due = t >= change.time - 1e-9
        else:
            leg = getattr(leader.body.controller, "active_leg", None) if leader else None
            due = leg is not None and leg >= change.leader_leg
        if not due:
            return
        controller.set_formation(change.formation)  # type: ignore[attr-defined]
        pending.pop(0)


def _model_of(rt: _Runtime) -> VehicleModel:
    assert rt.body.vehicle is not None
    return rt.body.vehicle.model


def _record_command(
    c: Command,
    i: int,
    k: int,
    cmd: FloatArray,
    status: np.ndarray,
    err: FloatArray,
    look: FloatArray,
    equi: FloatArray,
    dvec: FloatArray,
    phase: np.ndarray,
) -> None:
    cmd[i, k] = c.velocity
    g = c.guidance
    if g is None:
        if c.status is FollowerStatus.LOST:
            status[i, k] = _STATUS_CODE[c.status]
        return
    status[i, k] = _STATUS_CODE[c.status]
    err[i, k] = g.error
    look[i, k] = g.lookahead
    equi[i, k] = g.equilibrium
    dvec[i, k] = g.formation_vector
    phase[i, k] = g.phase


def relative_bearing(result: SimResult, follower: str, leader: str) -> FloatArray:
    """Bearing Ψ [deg, 0-360) of ``follower`` seen from ``leader``, relative to
    the leader's course over ground (the convention of :class:`~flexfollow.Formation`)."""
    f, lead = result[follower], result[leader]
    d = f.position - lead.position
    course = np.arctan2(lead.velocity[:, 1], lead.velocity[:, 0])
    absolute = np.arctan2(d[:, 1], d[:, 0])
    out: FloatArray = np.degrees(np.mod(absolute - course, 2.0 * math.pi))
    return out


def distance(result: SimResult, a: str, b: str, *, horizontal: bool = False) -> FloatArray:
    """Distance [m] between two bodies over time."""
    d = result[a].position - result[b].position
    if horizontal:
        d = d[:, :2]
    out: FloatArray = np.linalg.norm(d, axis=1)
    return out
