"""The world loop: reproducibility, closed loops for every vehicle type, failure modes."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from flexfollow import Follower, Formation, Gains, Limits
from flexfollow.demo import build as build_demo
from flexfollow.jobs import can_fork
from flexfollow.sim.disturbances import OceanCurrent
from flexfollow.sim.leaders import ConstantVelocity, WaypointRoute
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, SimulationError, World, distance, relative_bearing
from flexfollow.state import FollowerStatus, VehicleState
from flexfollow.vehicles.auv import remus100
from flexfollow.vehicles.base import Environment, Vehicle
from flexfollow.vehicles.multirotor import multirotor
from flexfollow.vehicles.simple_marine import simple_marine
from flexfollow.vehicles.usv import cybership2, otter, telemetron

LOST = list(FollowerStatus).index(FollowerStatus.LOST)


def test_same_seed_is_bit_identical_and_another_seed_differs() -> None:
    a = build_demo(seed=4).run(120.0)
    b = build_demo(seed=4).run(120.0)
    c = build_demo(seed=5).run(120.0)
    for name in a.names:
        np.testing.assert_array_equal(a[name].position, b[name].position)
        np.testing.assert_array_equal(a[name].command, b[name].command)
        np.testing.assert_array_equal(a[name].state, b[name].state)
    assert not np.array_equal(a["follower"].position, c["follower"].position)


def _straight_pair(
    factory: Callable[..., Vehicle], speed: float, dist: float, gains: Gains, depth: float = 0.0
) -> World:
    leader_v, follower_v = factory(), factory(command_delay=0.3)
    wps = np.array([[0.0, 0.0, depth], [100_000.0, 0.0, depth]])
    route = WaypointRoute(wps if not leader_v.planar else wps[:, :2], speed, 20.0, 10.0)
    limits = Limits(min(follower_v.max_speed, 2.0 * speed), follower_v.min_speed)
    follower = Follower(
        Formation(dist, 135.0), gains, limits, planar=follower_v.planar, profile="paper"
    )
    start = np.array([-1.5 * dist, 0.8 * dist, depth])
    return World(
        [
            Body("leader", leader_v, route, position=[0.0, 0.0, depth], speed=speed),
            Body(
                "follower",
                follower_v,
                follower,
                position=start,
                leader="leader",
                link=LeaderLink(2.0, latency=0.1, seed=1),
            ),
        ]
    )


# Bounds: what "holds the formation on a straight leg" means for each size.
# The CyberShip II model (yaw-unstable, 0.3 s delay) weaves ±1.5 m with
# k0 = 4 m: it needs the longer look-ahead of C1's stability argument.
PAIRS = [
    pytest.param(otter, 1.5, 30.0, Gains.paper(), 0.0, 1.0, 500.0, id="otter"),
    pytest.param(cybership2, 0.5, 4.0, Gains(8.0, 4.0, 1.0, 4.0), 0.0, 1.0, 300.0, id="cybership2"),
    pytest.param(telemetron, 5.0, 60.0, Gains(80, 40, 1.0, 40), 0.0, 3.0, 400.0, id="telemetron"),
    pytest.param(remus100, 1.5, 20.0, Gains(30, 15, 1.0, 15), 15.0, 1.0, 500.0, id="remus100"),
    pytest.param(multirotor, 5.0, 20.0, Gains(20, 10, 1.0, 10), -30.0, 1.0, 150.0, id="multirotor"),
    pytest.param(simple_marine, 2.0, 30.0, Gains.paper(), 0.0, 1.0, 400.0, id="simple_marine"),
]


@pytest.mark.parametrize(("factory", "speed", "dist", "gains", "depth", "bound", "duration"), PAIRS)
def test_every_vehicle_type_takes_station_on_a_straight_leg(
    factory: Callable[..., Vehicle],
    speed: float,
    dist: float,
    gains: Gains,
    depth: float,
    bound: float,
    duration: float,
) -> None:
    r = _straight_pair(factory, speed, dist, gains, depth).run(duration)
    err = np.linalg.norm(r["follower"].error, axis=1)
    final = err[-20:-1]
    assert np.all(final < bound), f"final |l| {final.max():.2f} m ≥ {bound} m"
    assert err[5] > 3.0 * bound  # it started well outside the bound: the test can fail
    bearing = relative_bearing(r, "follower", "leader")[-2]
    if factory().planar or abs(depth) > 0:
        # |l| < bound puts the follower within asin(bound / D) of the bearing.
        tol = np.degrees(np.arcsin(min(1.0, bound / dist)))
        assert bearing == pytest.approx(135.0, abs=tol)


def test_follower_holds_station_in_a_cross_current() -> None:
    current = OceanCurrent(np.array([0.0, 0.3, 0.0]), seed=2)  # 0.3 m/s across the track
    route = WaypointRoute(np.array([[0.0, 0.0], [50_000.0, 0.0]]), 1.5, 25.0, 10.0)
    follower = Follower(
        Formation(30.0, 270.0), Gains.paper(), Limits(3.0), planar=True, profile="paper"
    )
    world = World(
        [
            Body("leader", otter(), route, speed=1.5),
            Body("follower", otter(0.5), follower, position=[-60.0, -60.0, 0.0], leader="leader"),
        ],
        current=current,
    )
    r = world.run(500.0)
    d = distance(r, "follower", "leader")
    assert abs(d[-2] - 30.0) < 1.0
    # The hull crabs: heading differs from course over ground by the drift angle.
    f = r["follower"]
    course = np.arctan2(f.velocity[-2, 1], f.velocity[-2, 0])
    assert abs(np.degrees(course - f.heading[-2])) > 3.0


def test_lost_link_triggers_failsafe_and_the_follower_stops() -> None:
    route = WaypointRoute(np.array([[0.0, 0.0], [5000.0, 0.0]]), 1.5, 25.0, 10.0)
    follower = Follower(
        Formation(30.0, 270.0), Gains.paper(), Limits(3.0), planar=True, profile="paper"
    )
    dead = LeaderLink(2.0, loss=1.0, seed=0)
    r = World(
        [
            Body("leader", otter(), route, speed=1.5),
            Body(
                "follower",
                otter(),
                follower,
                position=[-50.0, 0, 0],
                speed=1.5,
                leader="leader",
                link=dead,
            ),
        ]
    ).run(120.0)
    f = r["follower"]
    assert np.all(f.status[:-1] == LOST)
    np.testing.assert_array_equal(f.command[:-1], 0.0)
    assert np.hypot(*f.velocity[-1, :2]) < 0.2  # coasted to (almost) a stop
    assert r.link_counters["follower"][1] == r.link_counters["follower"][0]  # all dropped


def test_multirotor_follows_a_prescribed_trajectory_in_3d() -> None:
    leader = ConstantVelocity((0.0, 0.0, -20.0), (5.0, 0.0, -0.5))
    follower = Follower(
        Formation(15.0, 90.0, 20.0), Gains(15.0, 10.0, 1.0, 10.0), Limits(10.0), profile="paper"
    )
    r = World(
        [
            Body("leader", trajectory=leader),
            Body("uav", multirotor(0.1), follower, position=[-30.0, 20.0, -10.0], leader="leader"),
        ]
    ).run(90.0)
    lead = r["leader"]
    expected = lead.position[-2] + r["uav"].formation_vector[-2]
    np.testing.assert_allclose(r["uav"].position[-2], expected, atol=1.0)
    # Above the leader (elevation 20°): z more negative.
    assert r["uav"].position[-2, 2] < lead.position[-2, 2] - 3.0


class _Exploding:
    """A model whose derivative is NaN: the world must stop with a clear error."""

    name = "exploding"
    state_names = ("x [m]",)
    input_names = ("u [-]",)
    tow_point = np.zeros(3)

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray, env: Environment) -> np.ndarray:
        return np.array([np.nan])

    def observe(self, x: np.ndarray, env: Environment) -> VehicleState:
        return VehicleState.unchecked(np.array([x[0], 0.0, 0.0]), np.zeros(3))

    def initial_state(self, position: np.ndarray, heading: float = 0.0, speed: float = 0.0):  # type: ignore[no-untyped-def]
        return np.array([0.0])


class _Pilot:
    def command(self, t, dt, state, setpoint):  # type: ignore[no-untyped-def]
        return np.zeros(1)


def test_non_finite_state_stops_the_run_naming_body_and_time() -> None:
    vehicle = Vehicle(model=_Exploding(), make_autopilot=_Pilot)
    route = WaypointRoute(np.array([[0.0, 0.0], [10.0, 0.0]]), 1.0, 5.0, 1.0)
    with pytest.raises(SimulationError, match=r"body 'boom': state became non-finite at t=0.050"):
        World([Body("boom", vehicle, route)]).run(1.0)


def test_world_description_errors_name_the_problem() -> None:
    route = WaypointRoute(np.array([[0.0, 0.0], [10.0, 0.0]]), 1.0, 5.0, 1.0)
    with pytest.raises(ValueError, match="duplicate names"):
        World([Body("a", otter(), route), Body("a", otter(), route)])
    with pytest.raises(ValueError, match="refers to unknown body 'ghost'"):
        World([Body("a", otter(), route, leader="ghost")])
    with pytest.raises(ValueError, match="give exactly one of vehicle or trajectory"):
        Body("a")
    with pytest.raises(ValueError, match="a vehicle needs a controller"):
        Body("a", otter())
    with pytest.raises(ValueError, match=r"Body 'a'.position must be finite"):
        Body("a", otter(), route, position=[np.nan, 0.0, 0.0])
    w = World([Body("a", otter(), route)])
    r = w.run(1.0)
    with pytest.raises(SimulationError, match="runs once"):
        w.run(1.0)
    with pytest.raises(KeyError, match="no body named 'b'; bodies: a"):
        r["b"]


def test_results_are_preallocated_and_labelled() -> None:
    r = build_demo(seed=1).run(10.0)
    n = len(r.time)
    assert n == 201 and r.time[-1] == pytest.approx(10.0)
    f = r["follower"]
    assert f.position.shape == (n, 3) and f.state.shape[0] == n
    assert f.state.shape[1] == len(f.state_names) and f.actuator.shape[1] == len(f.actuator_names)
    assert f.leader == "leader"
    assert r["leader"].status[0] == -1  # not a follower


def test_towing_pair_reports_tension_and_holds_formation() -> None:
    from flexfollow.sim.tow import SweepCable
    from flexfollow.sim.world import Tow

    def pair(tows: list[Tow]) -> World:
        route = WaypointRoute(np.array([[0.0, 0.0], [3000.0, 0.0]]), 1.0, 25.0, 10.0)
        f = Follower(
            Formation(20.0, 270.0), Gains.paper(), Limits(3.0), planar=True, profile="paper"
        )
        return World(
            [
                Body("leader", otter(), route, speed=1.0),
                Body("follower", otter(0.5), f, position=[0.0, -20.0, 0.0], speed=1.0,
                     leader="leader"),
            ],
            tows=tows,
        )  # fmt: skip

    cable = SweepCable.otter_sweep()
    towed = pair([Tow("leader", "follower", cable, bight=np.array([-1.0, 0.0, 0.0]))]).run(200.0)
    free = pair([]).run(200.0)
    tow = towed.tows[0]
    late = slice(len(towed.time) // 2, None)
    assert np.all(np.isfinite(tow.tension_a)) and np.all(tow.tension_a >= 0.0)
    # Towing a 30 m line at 1 m/s loads it (tens of newtons) and stretches it a little.
    assert 10.0 < np.median(tow.tension_a[late]) < 200.0
    assert 0.0 < np.median(tow.stretch[late]) < 0.05 * cable.length
    assert tow.chord[late].max() < cable.length
    # The formation still holds near 20 m, and the drag costs the leader speed or thrust.
    d = distance(towed, "follower", "leader")[late]
    assert np.all(np.abs(d - 20.0) < 1.0)
    thrust = np.nanmean(np.abs(towed["leader"].actuator[late]))
    assert thrust > np.nanmean(np.abs(free["leader"].actuator[late]))
    with pytest.raises(ValueError, match="Tow refers to unknown body 'x'"):
        World([Body("a", otter(), WaypointRoute(np.array([[0, 0], [1, 0]]), 1, 1, 1))],
              tows=[Tow("a", "x", cable)])  # fmt: skip


def test_formation_schedule_by_time_and_by_leader_leg() -> None:
    from flexfollow.sim.world import FormationChange

    route = WaypointRoute(np.array([[0.0, 0.0], [400.0, 0.0], [400.0, 4000.0]]), 1.5, 25.0, 15.0)
    follower = Follower(
        Formation(30.0, 270.0), Gains.paper(), Limits(3.0), planar=True, profile="paper"
    )
    schedule = (
        FormationChange(Formation(50.0, 270.0), time=100.0),
        FormationChange(Formation(50.0, 180.0), leader_leg=1),
    )
    r = World(
        [
            Body("leader", otter(), route, speed=1.5),
            Body(
                "follower",
                otter(0.5),
                follower,
                position=[-40.0, -30.0, 0.0],
                leader="leader",
                schedule=schedule,
            ),
        ]
    ).run(600.0)
    ref = r["follower"].reference
    t = r.time
    assert np.all(ref[t < 99.9, 0] == 30.0) and np.all(ref[(t > 100.0) & (t < 200.0), 0] == 50.0)
    switch = t[np.argmax(ref[:-1, 1] == 180.0)]
    assert 400.0 / 1.5 - 40.0 < switch < 400.0 / 1.5 + 20.0  # when the leader turned onto leg 1
    assert distance(r, "follower", "leader")[-2] == pytest.approx(50.0, abs=1.5)
    with pytest.raises(ValueError, match="exactly one of time or leader_leg"):
        FormationChange(Formation(1.0, 0.0))


def test_output_every_keeps_every_nth_step_and_the_last_bit_for_bit() -> None:
    full = build_demo(seed=2).run(10.0)
    thin = build_demo(seed=2).run(10.0, output_every=7)
    kept = np.append(np.arange(0, full.time.size, 7), full.time.size - 1)
    np.testing.assert_array_equal(thin.time, full.time[kept])
    assert thin.output_every == 7 and thin.sample_dt == pytest.approx(0.35)
    for name in full.names:
        for what in ("position", "command", "state", "actuator", "reference", "phase", "leg"):
            np.testing.assert_array_equal(
                getattr(thin[name], what), getattr(full[name], what)[kept], err_msg=what
            )


def test_output_every_and_too_short_durations_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="output_every must be a positive integer, got 0"):
        build_demo(seed=1).run(1.0, output_every=0)
    with pytest.raises(ValueError, match="at least one step"):
        build_demo(seed=1).run(0.01)


def _leg_schedule_world(leader_first: bool, current: OceanCurrent | None = None) -> World:
    """A route leader and a follower whose reference changes with the leader's leg,
    the leader listed before or after the follower (the order decides which leg the
    follower sees in a step)."""
    from flexfollow.sim.world import FormationChange

    route = WaypointRoute(np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 3000.0]]), 1.5, 25.0, 15.0)
    follower = Follower(Formation(30.0, 270.0), Gains.paper(), Limits(3.0), planar=True)
    schedule = (FormationChange(Formation(40.0, 180.0), leader_leg=1),)
    lead = Body("leader", otter(), route, speed=1.5)
    fol = Body(
        "follower", otter(0.5), follower, position=[-40.0, -30.0, 0.0], leader="leader",
        link=LeaderLink(5.0, latency=0.1, loss=0.05, seed=3), schedule=schedule,
    )  # fmt: skip
    return World([lead, fol] if leader_first else [fol, lead], current=current)


needs_fork = pytest.mark.skipif(not can_fork(), reason="the helper needs fork and two cores")


@needs_fork
@pytest.mark.parametrize("leader_first", [True, False])
def test_a_leader_stepped_ahead_in_a_helper_process_gives_the_same_bits(
    leader_first: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 300 s at 0.05 s: enough steps for the helper; a random current, a lossy link
    # and a schedule on the leader's leg all have to agree with one process.
    def current() -> OceanCurrent:
        return OceanCurrent((0.2, -0.1, 0.0), 0.1, time_constant=60.0, seed=5)

    w = _leg_schedule_world(leader_first, current())
    assert w.independent() == ((0,) if leader_first else (1,))
    one = _leg_schedule_world(leader_first, current()).run(300.0, parallel=False)
    started = _count_helpers(monkeypatch)
    two = w.run(300.0, parallel=True, output_every=3)  # 6000 steps: the ring wraps
    assert started == [1]  # it did run in two processes
    thin = _leg_schedule_world(leader_first, current())
    one_thin = thin.run(300.0, parallel=False, output_every=3)
    assert two.time.size == one_thin.time.size < one.time.size
    for name in ("leader", "follower"):
        for field in ("position", "velocity", "heading", "command", "state", "actuator",
                      "error", "reference", "leg", "status"):  # fmt: skip
            np.testing.assert_array_equal(
                getattr(two[name], field), getattr(one_thin[name], field), err_msg=field
            )
    assert two.link_counters == one_thin.link_counters
    assert np.any(two["follower"].reference[:, 1] == 180.0)  # the leg change happened


def _count_helpers(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """A list whose one entry counts the helper processes started (in this process)."""
    from flexfollow.sim import world as world_module

    started = [0]
    base = world_module._Helper

    class Counted(base):  # type: ignore[misc, valid-type]
        def __init__(self, *a: object) -> None:
            started[0] += 1
            super().__init__(*a)

    monkeypatch.setattr(world_module, "_Helper", Counted)
    return started


@needs_fork
def test_a_free_leader_beside_a_towed_pair_gives_the_same_bits(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from flexfollow.sim.tow import SweepCable
    from flexfollow.sim.world import Tow

    def world() -> World:
        route = WaypointRoute(np.array([[0.0, 0.0], [3000.0, 0.0]]), 1.5, 25.0, 15.0)
        pair = WaypointRoute(np.array([[0.0, 80.0], [3000.0, 80.0]]), 1.5, 25.0, 15.0)
        follower = Follower(Formation(20.0, 90.0), Gains.paper(), Limits(3.0), planar=True)
        return World(
            [
                Body("leader", otter(), route, speed=1.5),
                Body("a", otter(), pair, position=[0.0, 80.0, 0.0], speed=1.5),
                Body("b", otter(0.5), follower, position=[0.0, 100.0, 0.0], leader="a"),
            ],
            tows=[Tow("a", "b", SweepCable.otter_sweep())],
        )

    w = world()
    assert w.independent() == (0,)  # a is towed: it stays with b
    started = _count_helpers(monkeypatch)
    two = w.run(120.0, parallel=True)
    one = world().run(120.0, parallel=False)
    assert started == [1]
    for name in ("leader", "a", "b"):
        np.testing.assert_array_equal(two[name].state, one[name].state)
    np.testing.assert_array_equal(two.tows[0].tension_a, one.tows[0].tension_a)


def test_only_bodies_that_depend_on_nothing_are_stepped_ahead() -> None:
    route = WaypointRoute(np.array([[0.0, 0.0], [300.0, 0.0]]), 1.5, 25.0, 15.0)

    def fol(name: str, leader: str, **kw: object) -> Body:
        f = Follower(Formation(30.0, 90.0), Gains.paper(), Limits(3.0), planar=True)
        return Body(name, otter(0.5), f, position=[-40.0, 30.0, 0.0], leader=leader, **kw)  # type: ignore[arg-type]

    a = Body("a", otter(), route, speed=1.5)
    b = Body("b", otter(), WaypointRoute(np.array([[0.0, 50.0], [300.0, 50.0]]), 1.5, 25.0, 15.0),
             speed=1.5, avoid=("a",))  # fmt: skip
    w = World([a, b, fol("c", "a")])
    assert w.independent() == (0,)  # b avoids a: it depends on a's position
    assert World([a, Body("b", otter(), route, speed=1.5)]).independent() == ()  # no dependant
    # two bodies that share one controller (its state): neither may go to the helper
    shared = WaypointRoute(np.array([[0.0, 0.0], [300.0, 0.0]]), 1.5, 25.0, 15.0)
    twins = [Body("p", otter(), shared, speed=1.5), Body("q", otter(), shared, speed=1.5)]
    assert World([*twins, fol("r", "p")]).independent() == ()


class _Blows:
    """The Otter model, with a derivative that turns NaN after 60 s (a helper failure)."""

    def __init__(self) -> None:
        self._m = otter().model

    def __getattr__(self, name: str) -> object:
        return getattr(self._m, name)

    def derivative(self, t: float, x: np.ndarray, u: np.ndarray, env: Environment) -> np.ndarray:
        out = self._m.derivative(t, x, u, env)
        return out * np.nan if t > 60.0 else out


@needs_fork
def test_a_failure_in_the_helper_is_the_error_of_one_process() -> None:
    from dataclasses import replace

    def world() -> World:
        w = _leg_schedule_world(True)
        lead = replace(w.bodies[0], vehicle=replace(otter(), model=_Blows()))  # type: ignore[arg-type]
        return World([lead, w.bodies[1]])

    with pytest.raises(SimulationError) as serial:
        world().run(300.0, parallel=False)
    with pytest.raises(SimulationError) as helper:
        world().run(300.0, parallel=True)
    assert "body 'leader': state became non-finite at t=60.050 s" in str(serial.value)
    assert str(helper.value) == str(serial.value)


@needs_fork
def test_the_helper_ends_when_its_parent_is_killed(tmp_path: Path) -> None:
    # A parent killed outright (no finally runs) must not leave its helper behind.
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "parent.py"
    script.write_text(
        "from flexfollow.demo import build\n"
        "from flexfollow.sim import world as W\n"
        "orig = W._Helper.__init__\n"
        "def init(self, *a):\n"
        "    orig(self, *a)\n"
        "    print(self._proc.pid, flush=True)\n"
        "W._Helper.__init__ = init\n"
        "build(0).run(20000.0, parallel=True, output_every=100)\n"
    )
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    helper = int(proc.stdout.readline())
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    stat = Path(f"/proc/{helper}/stat")
    deadline = time.monotonic() + 5.0
    while stat.exists() and stat.read_text().split()[2] != "Z":  # gone, or ended (zombie)
        if time.monotonic() > deadline:
            os.kill(helper, signal.SIGKILL)
            raise AssertionError("the helper outlived its killed parent")
        time.sleep(0.05)


def test_a_run_that_would_not_fit_in_memory_is_refused_before_it_allocates() -> None:
    """The library's own guard (the scenario check covers the command's default
    output rate only): a World run keeps every step unless told otherwise."""
    from flexfollow.sim.leaders import ConstantVelocity

    def world() -> World:
        leader = Body("leader", trajectory=ConstantVelocity((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
        return World([leader], dt=0.05)

    with pytest.raises(ValueError, match=r"World.run: the run would record 2,000,000,001 samples"):
        world().run(1e8)
    with pytest.raises(ValueError, match=r"keep fewer samples \(output_every\)"):
        world().run(1e8, output_every=2)
