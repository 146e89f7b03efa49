"""The world: N vehicles, their controllers, links, disturbances and tows.

One :class:`World` is one run. Each simulator step (fixed ``dt``, default
0.05 s) at time t has four phases, in this order (methods of the run's
``_Run``):

1. **observe** — every body's true state (models: ``observe(x, env)``;
   prescribed trajectories: ``state(t)``);
2. **tow forces** — from the states at t (each sweep cable's lumped-mass
   line is then advanced over the step with its ends moving at their
   velocity at t: :func:`~flexfollow.sim.tow.cable_rk4_step`);
3. **control** — each follower's link is offered its leader's true state;
   every controlled body measures itself (GNSS noise on position, if set),
   receives what its link delivered by t, and its controller computes a
   velocity set-point, which reaches the autopilot after the vehicle's
   command delay; the autopilot's actuator commands pass the actuator delay;
4. **integrate** — every model is advanced by one RK4 step
   (:func:`~flexfollow.sim.integrate.stepper`) with its actuator command
   and environment (current, wind, tow force) held over the step.

On Linux with two or more cores a long run is split between two processes:
bodies that depend on no other body — a leader with no leader, link,
neighbours or tow of its own, the non-cooperating leader of the paper — are
stepped by a forked helper process, which publishes their true state and
route leg at every step through shared memory and reports its progress
every :data:`AHEAD_CHUNK` steps over a pipe; this process steps the others,
waiting for step k before it observes it. Both write their bodies' rows of
the same (shared) recorder arrays. Every body is stepped by exactly the code
and data of one process, so the result is bit for bit the same (tests
compare them, and ``World.run(parallel=False)`` keeps one process).

The final step (t = duration) is observed only. A recorder (``_Recorder``)
keeps the time series in preallocated arrays, one sample every
``output_every`` steps (default: every step), and hands them out as a
:class:`SimResult`. Every random
process (links, GNSS noise, current, wind) carries its own explicit seed,
so a world built from the same description gives bit-identical results.
"""

from __future__ import annotations

import contextlib
import math
import mmap
import multiprocessing
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection

import numpy as np

from flexfollow import _checks, defaults
from flexfollow.controller import (
    Controller,
    FormationKeeper,
    NeighbourAware,
    OnRoute,
    Planar,
    Reformable,
)
from flexfollow.jobs import can_fork, die_with_parent
from flexfollow.parameters import Formation
from flexfollow.sim.disturbances import GnssNoise, OceanCurrent, Wind
from flexfollow.sim.integrate import CommandDelay, Stepper, stepper
from flexfollow.sim.leaders import Trajectory
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.recording import memory_problem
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
        if self.schedule and not isinstance(self.controller, Reformable):
            raise ValueError(
                f"{where}: a schedule needs a controller that holds a formation "
                f"whose reference can change (flexfollow.controller.Reformable: set_formation), "
                f"got {type(self.controller).__name__}"
            )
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
        output_every: one sample was kept every this many steps (1: every
            step); ``time`` holds the samples' times, the last interval may
            be shorter.
    """

    time: FloatArray
    dt: float
    names: tuple[str, ...]
    tracks: tuple[VehicleTrack, ...]
    link_counters: dict[str, tuple[int, int, int]]
    tows: tuple[TowTrack, ...] = ()
    output_every: int = 1

    @property
    def sample_dt(self) -> float:
        """Nominal interval between samples [s]: ``output_every · dt``."""
        return self.output_every * self.dt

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
        self.n_inputs = len(body.vehicle.model.input_names) if body.vehicle is not None else 0
        self.step: Stepper | None = None
        if body.vehicle is not None:
            self.step = stepper(body.vehicle.model)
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
        dt: float = defaults.STEP,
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
        return _checks.unchecked(  # every field: Environment(...) without its __init__
            Environment,
            current=zero if self.current is None else self.current.value(t),
            wind=zero if self.wind is None else self.wind.value(t),
            force=CALM.force,
        )

    def run(
        self,
        duration: float,
        *,
        progress: Callable[[float], None] | None = None,
        output_every: int = 1,
        parallel: bool | None = None,
    ) -> SimResult:
        """Simulate ``duration`` [s] and return the time series.

        ``output_every``: keep one sample every that many steps (and the
        final step): the output rate is 1 / (``output_every`` · dt). The
        default keeps every step. The simulation itself always steps at dt;
        only what is recorded (and so the memory a run holds) shrinks.

        ``progress``, if given, is called with the fraction done (0-1) about
        every 1 % of the run (for progress bars).

        ``parallel``: step the bodies that depend on no other (a leader that
        does not cooperate: no leader, link, neighbours or tow of its own) in
        a forked helper process, a chunk of steps ahead, while this process
        steps the rest with their states (module docstring). The result is
        bit for bit that of one process. None (default): when fork and two
        cores are available (:func:`flexfollow.jobs.can_fork`); True: also on
        one core (it needs ``fork``: Linux); False: never. Either way only runs
        of at least :data:`AHEAD_MIN_STEPS` steps with such a body. After a run
        in two processes the controllers, noise processes and vehicles' runtime
        state of the bodies the helper stepped are, in this process, as they
        were before the run (the result holds everything they did); a failure
        in the helper is raised when this process reaches the step it happened
        at (a ``SimulationError`` as in one process; anything else as a
        ``RuntimeError`` with its message).
        """
        if self._ran:
            raise SimulationError("a World runs once (controllers and links hold state)")
        if isinstance(output_every, bool) or not isinstance(output_every, int) or output_every < 1:
            raise ValueError(
                f"World.run output_every must be a positive integer, got {output_every!r}"
            )
        n_steps = round(_checks.at_least("duration", duration, 0.0, strict=True) / self.dt)
        if n_steps < 1:
            raise ValueError(
                f"World.run duration ({duration!r} s) must be at least one step "
                f"(dt = {self.dt!r} s)"
            )
        problem = memory_problem(
            n_steps, output_every, [b.vehicle for b in self.bodies], len(self.tows),
            "keep fewer samples (output_every) or shorten the run",
        )  # fmt: skip
        if problem is not None:  # before anything is allocated
            raise ValueError(f"World.run: {problem}")
        self._ran = True
        use = can_fork() if parallel is None else bool(parallel)
        ahead = self.independent() if use and n_steps >= AHEAD_MIN_STEPS else ()
        run = _Run(self, n_steps, output_every, ahead)
        helper = _Helper(self, run) if ahead else None
        try:
            self._steps(run, progress, before=None if helper is None else helper.wait)
            if helper is not None:
                helper.finish()
        finally:
            if helper is not None:
                helper.stop()
        if progress is not None:
            progress(1.0)
        return run.rec.result(self, run.rts)

    def independent(self) -> tuple[int, ...]:
        """Indices of the bodies a helper process may step ahead (:meth:`run`):
        vehicles with no leader, link, neighbours to avoid, or tow, while at
        least one other vehicle depends on something (else nothing is gained)."""
        towed = {n for tw in self.tows for n in (tw.a, tw.b)}
        # an object two bodies share (a controller, a noise process) is state both advance
        seen: dict[int, int] = {}
        for b in self.bodies:
            for obj in (b.controller, b.navigation_noise):
                if obj is not None:
                    seen[id(obj)] = seen.get(id(obj), 0) + 1
        free = tuple(
            i
            for i, b in enumerate(self.bodies)
            if b.vehicle is not None
            and b.leader is None
            and b.link is None
            and not b.avoid
            and b.name not in towed
            and all(seen[id(o)] == 1 for o in (b.controller, b.navigation_noise) if o is not None)
        )
        rest = [i for i, b in enumerate(self.bodies) if b.vehicle is not None and i not in free]
        return free if rest else ()

    def _steps(
        self,
        run: _Run,
        progress: Callable[[float], None] | None,
        *,
        before: Callable[[int], None] | None = None,
        after: Callable[[int], None] | None = None,
    ) -> None:
        """The step loop (module docstring), for this process's bodies of ``run``."""
        n_steps = run.n_steps
        dt, rec, towed = self.dt, run.rec, bool(self.tows)
        report_every = max(1, (n_steps + 1) // 100)
        for k in range(n_steps + 1):
            t = k * dt
            if progress is not None and k % report_every == 0:
                progress(k / n_steps)
            if before is not None:
                before(k)
            env = self._environment(t)
            j = rec.slot(k)
            run.observe(k, t, env, j)
            if towed and not run.publishing:  # tows join bodies the helper never steps
                run.tow_forces(k, t, env, j)
            if k < n_steps:
                run.control(k, t, j)
                run.integrate(t, env)
            if after is not None:
                after(k)


AHEAD_MIN_STEPS = 2000
"""Runs shorter than this many steps stay in one process (the fork costs ~10 ms)."""

AHEAD_CHUNK = 100
"""Steps the helper process completes between two reports to the main process."""

AHEAD_RING = 8 * AHEAD_CHUNK
"""Steps of the independent bodies' states held at once (the helper's lead at most)."""

assert AHEAD_RING >= 2 * AHEAD_CHUNK + 2, "the acknowledgements need a ring of two chunks"


def _shared(shape: tuple[int, ...], fill: float, dtype: type = np.float64) -> np.ndarray:
    """An array both sides of a later fork see (anonymous shared memory), filled."""
    size = int(np.prod(shape)) * np.dtype(dtype).itemsize
    flat: np.ndarray = np.frombuffer(
        mmap.mmap(-1, max(size, 1)), dtype=dtype, count=int(np.prod(shape))
    )
    out = flat.reshape(shape)
    out[...] = fill
    return out


class _Feed:
    """The true states, and route legs, of the bodies stepped ahead, in a ring of
    :data:`AHEAD_RING` steps (memory does not grow with the run).

    ``states[r, k % R]`` = (position, velocity, heading, yaw rate) of the r-th
    such body at step k; ``legs[r, k % R]`` its controller's ``active_leg``
    after its control at step k (−1: none); ``first_legs[r]`` the one before
    step 0. The helper writes step k only once the main process has
    acknowledged reading step k − R (:class:`_Helper`).
    """

    def __init__(self, bodies: Sequence[int]) -> None:
        self.row = {i: r for r, i in enumerate(bodies)}
        self.states = _shared((len(bodies), AHEAD_RING, 8), math.nan)
        self.legs = _shared((len(bodies), AHEAD_RING), -1.0)
        self.first_legs = _shared((len(bodies),), -1.0)

    def put_state(self, i: int, k: int, s: VehicleState) -> None:
        row = self.states[self.row[i], k % AHEAD_RING]
        row[0:3] = s.position
        row[3:6] = s.velocity
        row[6] = s.heading
        row[7] = s.yaw_rate

    def state(self, i: int, k: int) -> VehicleState:
        row = self.states[self.row[i], k % AHEAD_RING].tolist()
        return VehicleState.unchecked(np.array(row[0:3]), np.array(row[3:6]), row[6], row[7])

    def put_leg(self, i: int, k: int, route: OnRoute | None) -> None:
        leg = _leg_of(route)
        value = -1.0 if leg is None else float(leg)
        if k < 0:
            self.first_legs[self.row[i]] = value
        else:
            self.legs[self.row[i], k % AHEAD_RING] = value

    def leg(self, i: int, k: int) -> int | None:
        r = self.row[i]
        value = int(self.first_legs[r] if k < 0 else self.legs[r, k % AHEAD_RING])
        return None if value < 0 else value


def _leg_of(route: OnRoute | None) -> int | None:
    """A route's ``active_leg``, as an int; None without a route (or off it)."""
    leg = None if route is None else route.active_leg
    return None if leg is None else int(leg)


class _Helper:
    """The forked process that steps the independent bodies ahead (:meth:`World.run`).

    It reports how far it has got every :data:`AHEAD_CHUNK` steps over a pipe
    (whose system calls also order the shared-memory writes before the report);
    the main process waits for step k before it observes step k, and
    acknowledges every chunk it has read, so the helper never runs more than
    the ring (:data:`AHEAD_RING` steps) ahead. A failure in the helper (a
    non-finite state, anything raised) comes back as the same
    :class:`SimulationError` (other exceptions as a ``RuntimeError`` with their
    message) once the main process needs the step; the helper dies with the
    main process (a parent-death signal), and the main process sees a helper
    that died as the end of its pipe.
    """

    def __init__(self, world: World, run: _Run) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child = ctx.Pipe()
        self.done = -1
        self._acked = -1
        self._n = run.n_steps
        self._failure: tuple[int, str, str] | None = None
        self._proc = ctx.Process(
            target=_helper_main, args=(world, run, child, self._conn, os.getpid()), daemon=True
        )
        self._proc.start()
        child.close()

    def wait(self, k: int) -> None:
        # Steps before k − 1 are read for good (step k still reads step k − 1's leg):
        # their ring slots may be reused.
        if k - 2 >= self._acked + AHEAD_CHUNK:
            self._acked = k - 2
            with contextlib.suppress(OSError):  # a helper that died: reported below
                self._conn.send(k - 2)
        while self.done < k:
            if self._failure is not None:  # the helper failed at a step this one needs
                h, kind, text = self._failure
                raise (
                    SimulationError(text)
                    if kind == "SimulationError"
                    else RuntimeError(
                        f"the helper process stepping the independent bodies failed at step "
                        f"{h}: {text}"
                    )
                )
            try:
                msg = self._conn.recv()
            except EOFError:
                self._proc.join()
                raise SimulationError(
                    f"the helper process stepping the independent bodies ended at step "
                    f"{self.done + 1} without a report (exit code {self._proc.exitcode})"
                ) from None
            if isinstance(msg, int):
                self.done = msg
            else:  # (step, kind, text): raised once this process needs that step
                self._failure = msg

    def finish(self) -> None:
        self.wait(self._n)
        self._proc.join()

    def stop(self) -> None:
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join()
        self._conn.close()


def _helper_main(
    world: World, run: _Run, conn: Connection, parents: Connection, parent: int
) -> None:
    """The helper's side: step only the independent bodies, publish their states.

    On a failure at step k it reports steps up to k − 1 as done, then the failure
    with its step, so the main process raises it only where one process would."""
    parents.close()  # this process's copy of the main process's end
    die_with_parent(parent)
    acked = -1
    step = 0
    try:
        run.become_helper()

        def before(k: int) -> None:
            nonlocal acked, step
            step = k
            while k - AHEAD_RING > acked:  # the ring slot of step k is still to be read
                acked = conn.recv()

        def after(k: int) -> None:
            if k % AHEAD_CHUNK == AHEAD_CHUNK - 1 or k == run.n_steps:
                conn.send(k)

        world._steps(run, None, before=before, after=after)
    except EOFError:  # the main process has gone: nobody to report to
        os._exit(1)
    except BaseException as exc:  # everything goes back to the main process
        with contextlib.suppress(OSError):
            if step > 0:
                conn.send(step - 1)
            conn.send((step, type(exc).__name__, str(exc)))
        os._exit(1)
    conn.close()
    os._exit(0)


class _Recorder:
    """The run's time series, preallocated, one sample every ``every`` steps.

    Samples are taken at steps 0, e, 2e, … and at the final step (so the
    last interval is shorter when the run is not a multiple of e steps).
    With ``every = 1`` every step is kept. Memory is bounded by the number of
    samples, not of steps: this is where an output rate takes effect.
    """

    def __init__(
        self,
        world: World,
        rts: Sequence[_Runtime],
        n_steps: int,
        every: int,
        *,
        shared: bool = False,
    ) -> None:
        self.every = every
        self.n_steps = n_steps
        steps = np.arange(0, n_steps + 1, every)
        if steps[-1] != n_steps:
            steps = np.append(steps, n_steps)
        n_t = steps.size
        self.time: FloatArray = steps.astype(np.float64) * world.dt
        nv = len(rts)

        def full(shape: tuple[int, ...], fill: float, dtype: type = np.float64) -> np.ndarray:
            # shared memory when a helper process writes the rows of its bodies
            return _shared(shape, fill, dtype) if shared else np.full(shape, fill, dtype=dtype)

        self.pos = full((nv, n_t, 3), np.nan)
        self.vel = full((nv, n_t, 3), np.nan)
        self.head = full((nv, n_t), np.nan)
        self.yaw_rate = full((nv, n_t), np.nan)
        self.cmd = full((nv, n_t, 3), np.nan)
        self.status = full((nv, n_t), -1, np.int8)
        self.err = full((nv, n_t, 3), np.nan)
        self.look = full((nv, n_t), np.nan)
        self.equi = full((nv, n_t, 3), np.nan)
        self.dvec = full((nv, n_t, 3), np.nan)
        self.phase = full((nv, n_t), -1, np.int8)
        self.ref = full((nv, n_t, 3), np.nan)
        self.legs = full((nv, n_t), -1, np.int16)
        self.states = [full((n_t, rt.x.size), np.nan) for rt in rts]
        self.acts = [full((n_t, rt.n_inputs), np.nan) for rt in rts]
        self.tow_series = np.full((len(world.tows), 5, n_t), np.nan)

    def slot(self, k: int) -> int:
        """Row of step ``k`` in the series, or −1 when step k is not kept."""
        e = self.every
        if e == 1:
            return k
        if k % e == 0:
            return k // e
        return self.time.size - 1 if k == self.n_steps else -1

    def observation(self, i: int, j: int, s: VehicleState, x: FloatArray | None) -> None:
        self.pos[i, j] = s.position
        self.vel[i, j] = s.velocity
        self.head[i, j] = s.heading
        self.yaw_rate[i, j] = s.yaw_rate
        if x is not None:
            self.states[i][j] = x

    def reference(
        self, i: int, j: int, route: OnRoute | None, keeper: FormationKeeper | None
    ) -> None:
        """The controller's route leg and formation reference as it starts the step."""
        leg = _leg_of(route)
        if leg is not None:
            self.legs[i, j] = leg
        formation = None if keeper is None else keeper.formation
        if isinstance(formation, Formation):
            self.ref[i, j] = (formation.distance, formation.bearing_deg, formation.elevation_deg)

    def command(self, i: int, j: int, c: Command, u: FloatArray) -> None:
        """What the controller commanded and the actuator command applied."""
        self.cmd[i, j] = c.velocity
        self.acts[i][j] = u
        g = c.guidance
        if g is None:
            if c.status is FollowerStatus.LOST:
                self.status[i, j] = _STATUS_CODE[c.status]
            return
        self.status[i, j] = _STATUS_CODE[c.status]
        self.err[i, j] = g.error
        self.look[i, j] = g.lookahead
        self.equi[i, j] = g.equilibrium
        self.dvec[i, j] = g.formation_vector
        self.phase[i, j] = g.phase

    def result(self, world: World, rts: Sequence[_Runtime]) -> SimResult:
        tracks = []
        for i, rt in enumerate(rts):
            b = rt.body
            model = b.vehicle.model if b.vehicle is not None else None
            if isinstance(b.controller, Planar):  # once per body, at the end
                planar = b.controller.planar
            else:
                planar = bool(b.vehicle is not None and b.vehicle.planar)
            tracks.append(
                VehicleTrack(
                    name=b.name,
                    position=self.pos[i],
                    velocity=self.vel[i],
                    heading=self.head[i],
                    yaw_rate=self.yaw_rate[i],
                    command=self.cmd[i],
                    status=self.status[i],
                    error=self.err[i],
                    lookahead=self.look[i],
                    equilibrium=self.equi[i],
                    formation_vector=self.dvec[i],
                    phase=self.phase[i],
                    reference=self.ref[i],
                    leg=self.legs[i],
                    state=self.states[i],
                    actuator=self.acts[i],
                    state_names=tuple(model.state_names) if model else (),
                    actuator_names=tuple(model.input_names) if model else (),
                    leader=b.leader,
                    planar=bool(planar),
                )
            )
        counters = {
            b.name: (b.link.sent, b.link.dropped, b.link.delivered)
            for b in world.bodies
            if b.link is not None
        }
        tow_tracks = tuple(
            TowTrack(tw.a, tw.b, *(self.tow_series[j, c] for c in range(5)))
            for j, tw in enumerate(world.tows)
        )
        return SimResult(
            time=self.time,
            dt=world.dt,
            names=world.names,
            tracks=tuple(tracks),
            link_counters=counters,
            tows=tow_tracks,
            output_every=self.every,
        )


class _Run:
    """One run of a :class:`World`: the per-body runtime, the tows' cable
    states and the recorder, advanced one step at a time by named phases
    (the order of the module docstring)."""

    def __init__(
        self,
        world: World,
        n_steps: int,
        every: int,
        ahead: Sequence[int] = (),
    ) -> None:
        self.world = world
        self.dt = world.dt
        self.n_steps = n_steps
        self.rts = [_Runtime(b, world.dt) for b in world.bodies]
        index = {n: i for i, n in enumerate(world.names)}
        self.leader_idx = [None if b.leader is None else index[b.leader] for b in world.bodies]
        self.avoid_idx = [tuple(index[n] for n in b.avoid) for b in world.bodies]
        # neighbours go to a body with some to avoid whose controller takes them
        # (decided once: a Protocol isinstance costs tens of µs a step)
        self.neighbour_aware: list[NeighbourAware | None] = [
            b.controller if b.avoid and isinstance(b.controller, NeighbourAware) else None
            for b in world.bodies
        ]
        # the optional capabilities of each body's controller (controller.py), likewise
        self.keepers: list[FormationKeeper | None] = [
            b.controller if isinstance(b.controller, FormationKeeper) else None
            for b in world.bodies
        ]
        self.reformable: list[Reformable | None] = [
            b.controller if b.schedule and isinstance(b.controller, Reformable) else None
            for b in world.bodies
        ]
        self.routes: list[OnRoute | None] = [
            b.controller if isinstance(b.controller, OnRoute) else None for b in world.bodies
        ]
        self.pending = [list(b.schedule) for b in world.bodies]
        nv = len(self.rts)
        self.true_states: list[VehicleState] = [
            VehicleState.unchecked(np.zeros(3), np.zeros(3))
        ] * nv
        self.tow_idx = [(index[tw.a], index[tw.b]) for tw in world.tows]
        self.nodes: list[FloatArray | None] = [None] * len(world.tows)
        self.forces = np.zeros((nv, 3))
        self.rec = _Recorder(world, self.rts, n_steps, every, shared=bool(ahead))
        # the bodies this process steps, and those whose states a helper feeds it
        self.ahead = tuple(ahead)
        self.active = [i for i in range(nv) if i not in self.ahead]
        self.fed: list[int] = list(self.ahead)
        self.feed = _Feed(self.ahead) if ahead else None
        self.publishing = False

    def become_helper(self) -> None:
        """In the forked helper: step the independent bodies, publish their states."""
        self.active, self.fed = list(self.ahead), []
        self.publishing = True
        assert self.feed is not None
        for i in self.ahead:
            self.feed.put_leg(i, -1, self.routes[i])

    # 1. Observe every body's true state.
    def observe(self, k: int, t: float, env: Environment, j: int) -> None:
        feed = self.feed
        for i in self.active:
            rt = self.rts[i]
            b = rt.body
            if b.vehicle is not None:
                x = rt.x
                if not all(map(math.isfinite, x.tolist())):
                    raise SimulationError(
                        f"body {b.name!r}: state became non-finite at t={t:.3f} s: {x.tolist()!r}"
                    )
                s = b.vehicle.model.observe(x, env)
            else:
                assert b.trajectory is not None
                s = b.trajectory.state(t)
                x = None
            self.true_states[i] = s
            if j >= 0:
                self.rec.observation(i, j, s, x)
            if self.publishing:
                assert feed is not None
                feed.put_state(i, k, s)
        if self.fed:
            assert feed is not None
            for i in self.fed:
                self.true_states[i] = feed.state(i, k)

    # 2. Tow forces from the states at t; advance each cable over the step.
    def tow_forces(self, k: int, t: float, env: Environment, j: int) -> None:
        forces = self.forces
        forces[:] = 0.0
        current = env.current
        ts = self.true_states
        for m_tow, (tw, (ia, ib)) in enumerate(zip(self.world.tows, self.tow_idx, strict=True)):
            ends = [
                tow_point_motion(
                    ts[m].position, ts[m].velocity, ts[m].heading, ts[m].yaw_rate,
                    _model_of(self.rts[m]).tow_point,
                )
                for m in (ia, ib)
            ]  # fmt: skip
            if self.nodes[m_tow] is None:
                mean_v = 0.5 * (ends[0].velocity + ends[1].velocity)
                self.nodes[m_tow] = initial_nodes(
                    ends[0].position, ends[1].position, tw.cable, bight=tw.bight, velocity=mean_v
                )
            xn = self.nodes[m_tow]
            assert xn is not None
            if not math.isfinite(float(xn.sum())):
                raise SimulationError(
                    f"tow {tw.a!r}-{tw.b!r}: cable state became non-finite at t={t:.3f} s"
                )
            cf = cable_forces(xn, ends[0], ends[1], current, tw.cable)
            forces[ia] += cf.force_a
            forces[ib] += cf.force_b
            if j >= 0:
                self.rec.tow_series[m_tow, :, j] = (
                    cf.tension_a, cf.tension_b, cf.tension_max, cf.stretch, cf.chord
                )  # fmt: skip
            if k < self.n_steps:
                self.nodes[m_tow] = cable_rk4_step(
                    t, xn, ends[0], ends[1], current, tw.cable, self.dt
                )

    # 3. Links, schedules, controllers, set-point and actuator delays.
    def control(self, k: int, t: float, j: int) -> None:
        dt = self.dt
        ts = self.true_states
        for i in self.active:
            rt = self.rts[i]
            b = rt.body
            li = self.leader_idx[i]
            if li is not None and b.link is not None:
                b.link.offer(t, ts[li])
            if b.vehicle is None:
                continue
            assert b.controller is not None and rt.autopilot is not None
            if self.pending[i]:
                target = self.reformable[i]
                assert target is not None  # Body refuses a schedule without one
                _apply_schedule(self.pending[i], t, target, self._leader_leg(li, i, k))
            if j >= 0:
                self.rec.reference(i, j, self.routes[i], self.keepers[i])
            own = ts[i]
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
                    ls = ts[li]
                    msgs = [LeaderMeasurement(t, ls.position, ls.velocity, heading=ls.heading)]
            c = self._update(b.controller, i, t, own, msgs)
            if rt.sp_delay is None:
                rt.sp_delay = CommandDelay(b.vehicle.command_delay, dt, c)
            u = np.asarray(rt.autopilot.command(t, dt, own, rt.sp_delay.push(c)), dtype=np.float64)
            if rt.act_delay is None:
                rt.act_delay = CommandDelay(b.vehicle.actuator_delay, dt, u)
            rt.u = rt.act_delay.push(u)
            if j >= 0:
                self.rec.command(i, j, c, rt.u)
            if self.publishing:
                assert self.feed is not None
                self.feed.put_leg(i, k, self.routes[i])

    def _leader_leg(self, li: int | None, i: int, k: int) -> int | None:
        """The leader's ``active_leg`` as body i sees it at step k: after the
        leader's own control of step k when it comes first, else before it."""
        if li is None:
            return None
        if self.feed is not None and li in self.feed.row:
            return self.feed.leg(li, k if li < i else k - 1)  # k − 1 = −1: before step 0
        return _leg_of(self.routes[li])

    def _update(
        self,
        controller: Controller,
        i: int,
        t: float,
        own: VehicleState,
        msgs: list[LeaderMeasurement] | None,
    ) -> Command:
        """The controller's command; repulsion neighbours handed out here only."""
        aware = self.neighbour_aware[i]
        if aware is not None:
            nbs = np.array([self.true_states[n].position for n in self.avoid_idx[i]])
            return aware.update(t, own, msgs, neighbours=nbs)
        return controller.update(t, own, msgs)

    # 4. Advance every model by one RK4 step.
    def integrate(self, t: float, env: Environment) -> None:
        towed = bool(self.world.tows)
        for i in self.active:
            rt = self.rts[i]
            if rt.step is not None:
                env_i = env
                if towed:
                    env_i = Environment(
                        current=env.current, wind=env.wind, force=self.forces[i].copy()
                    )
                rt.x = rt.step(t, rt.x, rt.u, env_i, self.dt)


def _apply_schedule(
    pending: list[FormationChange], t: float, target: Reformable, leader_leg: int | None
) -> None:
    """Apply every due change at the head of ``pending`` (in order)."""
    while pending:
        change = pending[0]
        if change.time is not None:
            due = t >= change.time - 1e-9
        else:
            due = (
                leader_leg is not None
                and change.leader_leg is not None
                and leader_leg >= change.leader_leg
            )
        if not due:
            return
        target.set_formation(change.formation)
        pending.pop(0)


def _model_of(rt: _Runtime) -> VehicleModel:
    assert rt.body.vehicle is not None
    return rt.body.vehicle.model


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
