"""The contract every controller must pass (flexfollow.controller.Controller).

Every controller registered in :data:`flexfollow.registry.CONTROLLERS` is
picked up by itself (:func:`_registered`): with its defaults, and with every
categorical option (feed-forwards, frames, flags) switched away from its
default, on a vehicle it suits. ``CONTROLLERS`` below adds hand-written
configurations: ``factory`` builds a fresh controller, ``limit`` reads the
speed limit [m/s] the controller declares (never a number copied by hand).

The contract: it is a ``Controller``; a call with no leader data returns a
command; over a seeded random run every command is finite, its horizontal
speed and |ν| never exceed the limit, and its ``t`` is the call's ``t``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from flexfollow import (
    Command,
    Follower,
    Formation,
    Gains,
    LeaderMeasurement,
    Limits,
    Repulsion,
    VehicleState,
)
from flexfollow.baselines import (
    ArduPilotFollow,
    ArduPilotParams,
    ConstantBearing,
    ConstantBearingParams,
    MoosTrail,
    MoosTrailParams,
    PurePursuit,
    PurePursuitParams,
    PX4FollowTarget,
    PX4FollowTargetParams,
)
from flexfollow.controller import Controller, FormationKeeper, Planar, Reformable
from flexfollow.registry import CONTROLLERS as REGISTERED
from flexfollow.registry import VEHICLES
from flexfollow.safety import SafeController, SafetyConfig
from flexfollow.sim.leaders import Lawnmower, Scripted, ScriptEntry, WaypointRoute

Factory = Callable[[], Any]
Limit = Callable[[Any], float]


def U_MAX(c: Any) -> float:
    """Follower: ``limits.u_max``."""
    return float(c.limits.u_max)


def MAX_SPEED(c: Any) -> float:
    """Leader behaviours: ``max_speed``, "the largest speed this behaviour ever commands"."""
    return float(c.max_speed)


class NuExceedsLimit(AssertionError):
    """|ν| above the controller's declared limit."""


_G = Gains(k0=5.0, kl=10.0, kp=0.5, ks=20.0)

CONTROLLERS = [
    pytest.param(
        lambda: PurePursuit(Formation(20.0, 180.0), Limits(4.0)), U_MAX, id="pure-pursuit"
    ),
    pytest.param(
        lambda: PurePursuit(
            Formation(30.0, 270.0), Limits(3.0, 0.5), PurePursuitParams(0.8, 0.0), planar=True
        ),
        U_MAX,
        id="pure-pursuit-planar-raw",
    ),
    pytest.param(
        lambda: ConstantBearing(Formation(15.0, 45.0, 30.0), Limits(6.0)),
        U_MAX,
        id="constant-bearing",
    ),
    pytest.param(
        lambda: ConstantBearing(
            Formation(20.0, 90.0),
            Limits(4.0),
            ConstantBearingParams(delta_m=5.0, u_a_max=2.0, rotation_feedforward=True),
            planar=True,
        ),
        U_MAX,
        id="constant-bearing-planar-rotation",
    ),
    pytest.param(
        lambda: ArduPilotFollow(Formation(20.0, 180.0), Limits(4.0)), U_MAX, id="ardupilot-classic"
    ),
    pytest.param(
        lambda: ArduPilotFollow(
            Formation(10.0, 135.0),
            Limits(1.5),
            ArduPilotParams(turn_radius=3.0, dist_max=0.0),
            planar=True,
        ),
        U_MAX,
        id="ardupilot-classic-rover",
    ),
    pytest.param(
        lambda: ArduPilotFollow(
            Formation(15.0, 45.0, 30.0), Limits(6.0), ArduPilotParams(mode="shaped", dist_max=0.0)
        ),
        U_MAX,
        id="ardupilot-shaped",
    ),
    pytest.param(
        lambda: ArduPilotFollow(
            Formation(30.0, 270.0),
            Limits(3.0),
            ArduPilotParams(mode="shaped", jitter_correction=False, dist_max=0.0),
            planar=True,
        ),
        U_MAX,
        id="ardupilot-shaped-planar-no-jitter",
    ),
    pytest.param(
        lambda: PX4FollowTarget(Formation(20.0, 180.0, 20.0), Limits(4.0)), U_MAX, id="px4"
    ),
    pytest.param(
        lambda: PX4FollowTarget(
            Formation(12.0, 270.0),
            Limits(2.5),
            PX4FollowTargetParams(responsiveness=0.0, max_velocity=3.0),
            planar=True,
        ),
        U_MAX,
        id="px4-planar-deadbeat",
    ),
    pytest.param(lambda: MoosTrail(Formation(30.0, 180.0), Limits(3.0)), U_MAX, id="moos"),
    pytest.param(
        lambda: MoosTrail(
            Formation(15.0, 135.0, -20.0),
            Limits(2.0),
            MoosTrailParams(radius=3.0, nm_radius=10.0, timeout=40.0),
            planar=True,
        ),
        U_MAX,
        id="moos-planar-long-timeout",
    ),
    pytest.param(lambda: Follower(Formation(20.0, 180.0), _G, Limits(4.0)), U_MAX, id="follower"),
    pytest.param(
        lambda: Follower(
            Formation(30.0, 270.0),
            Gains.paper(),
            Limits(3.0, 0.5),
            planar=True,
            feedforward="equilibrium",
            failsafe="continue",
        ),
        U_MAX,
        id="follower-planar-equilibrium-continue",
    ),
    pytest.param(
        lambda: Follower(
            Formation(15.0, 45.0, 30.0),
            _G,
            Limits(6.0),
            frame="velocity",
            failsafe="hold",
            repulsion=Repulsion(200.0),
            timeout=1.0,
            stale_after=0.2,
        ),
        U_MAX,
        id="follower-velocity-frame-hold-repulsion",
    ),
    pytest.param(
        lambda: Follower(
            Formation(10.0, 135.0),
            Gains(0.0, 0.0, 1.0, 5.0),
            Limits(1.5),
            repulsion=Repulsion(50.0, "bounded", 25.0),
        ),
        U_MAX,
        id="follower-pure-pursuit-bounded-repulsion",
    ),
    *(
        pytest.param(
            lambda make=make, planar=planar: SafeController(
                make(),
                SafetyConfig(8.0, margin=1.0, delay=0.5, u_min=0.5),
                Limits(3.0, 0.5),
                planar=planar,
            ),
            U_MAX,
            id=f"safe-{name}",
        )
        for name, make, planar in [
            ("pure-pursuit", lambda: PurePursuit(Formation(20.0, 180.0), Limits(4.0)), False),
            ("constant-bearing", lambda: ConstantBearing(Formation(20.0, 90.0), Limits(3.0)), True),
            ("ardupilot", lambda: ArduPilotFollow(Formation(20.0, 180.0), Limits(4.0)), False),
            ("px4", lambda: PX4FollowTarget(Formation(12.0, 270.0), Limits(2.5)), True),
            ("moos", lambda: MoosTrail(Formation(30.0, 180.0), Limits(3.0)), True),
        ]
    ),
    pytest.param(
        lambda: Follower(
            Formation(30.0, 270.0),
            _G,
            Limits(3.0, 0.5),
            planar=True,
            safety=SafetyConfig.for_formation(Formation(30.0, 270.0), Limits(3.0, 0.5)),
        ),
        U_MAX,
        id="follower-planar-safety",
    ),
    pytest.param(
        lambda: WaypointRoute(
            [[0.0, 0.0], [200.0, 0.0], [200.0, 150.0], [0.0, 150.0]],
            [2.0, 3.5, 1.0, 2.5],
            lookahead=15.0,
            acceptance_radius=8.0,
            loop=True,
        ),
        MAX_SPEED,
        id="waypoint-route-loop",
    ),
    pytest.param(
        lambda: WaypointRoute([[0.0, 0.0], [60.0, 40.0]], 1.5, 10.0, 5.0),
        MAX_SPEED,
        id="waypoint-route-finishes",
    ),
    pytest.param(
        lambda: WaypointRoute(
            [[0.0, 0.0, 0.0], [150.0, 0.0, 20.0], [150.0, 150.0, 5.0]], 2.0, 12.0, 6.0
        ),
        MAX_SPEED,
        id="waypoint-route-3d",
    ),
    pytest.param(
        lambda: Lawnmower(
            [0.0, 0.0],
            30.0,
            120.0,
            25.0,
            3,
            2.0,
            lookahead=10.0,
            acceptance_radius=5.0,
            transfer_speed=1.0,
        ),
        MAX_SPEED,
        id="lawnmower",
    ),
    pytest.param(
        lambda: Lawnmower(
            [0.0, 0.0, 8.0], 0.0, 100.0, 20.0, 2, 1.8, lookahead=10.0, acceptance_radius=5.0
        ),
        MAX_SPEED,
        id="lawnmower-3d",
    ),
    pytest.param(
        lambda: Scripted(
            [
                ScriptEntry(2.0, 0.0, 1.0),
                ScriptEntry(20.0, 90.0, 2.5),
                ScriptEntry(40.0, 200.0, 0.0),
            ]
        ),
        MAX_SPEED,
        id="scripted",
    ),
    pytest.param(
        lambda: Scripted([ScriptEntry(0.0, 45.0, 1.5, depth=12.0), ScriptEntry(30.0, 0.0, 1.0)]),
        MAX_SPEED,
        id="scripted-depth",
    ),
]


_EXERCISE = {"dist_max": 0.0}
"""Range cut-offs switched off in the registered cases: ArduPilot stops beyond
FOLL_DIST_MAX by design, and the random run teleports 10 km away."""


def _registered() -> list[Any]:
    """One case per registered controller with its defaults, one with every
    categorical option away from its default."""
    out = []
    for name, entry in REGISTERED.items():
        vehicle = VEHICLES[sorted(entry.vehicles)[0]].factory(0.3)
        base = {k: v for k, v in _EXERCISE.items() if k in entry.params}
        other = {k: next(c for c in v if c != entry.defaults[k]) for k, v in entry.choices.items()}
        for label, params in (("defaults", base), ("options", {**base, **other})):
            if label == "options" and not other:
                continue

            def factory(e: Any = entry, v: Any = vehicle, p: Any = params) -> Any:
                return e.make(Formation(20.0, 135.0, 10.0), Limits(4.0), v, p)

            out.append(pytest.param(factory, U_MAX, id=f"registry-{name}-{label}"))
    return out


CONTROLLERS += _registered()


def test_every_registered_controller_is_exercised() -> None:
    ids = {p.id for p in CONTROLLERS}
    assert {f"registry-{name}-defaults" for name in REGISTERED} <= ids


@pytest.mark.parametrize(
    "factory",
    [pytest.param(p.values[0], id=p.id) for p in CONTROLLERS if str(p.id).startswith("registry-")],
)
def test_every_registered_controller_holds_a_formation_a_schedule_can_change(
    factory: Any,
) -> None:
    """The capability the simulator records the reference by and a scenario's
    schedule changes it through (flexfollow.controller.FormationKeeper, Reformable)."""
    controller = factory()
    assert isinstance(controller, FormationKeeper) and isinstance(controller, Reformable)
    assert isinstance(controller.formation, Formation)
    assert isinstance(controller, Planar) and isinstance(controller.planar, bool)
    controller.set_formation(Formation(35.0, 90.0))
    assert controller.formation == Formation(35.0, 90.0)


def _random_run(controller: Any, seed: int, steps: int = 400) -> list[tuple[float, Command]]:
    """Drive ``controller`` with a seeded mix of sensible and hostile inputs.

    The own vehicle follows the commands (explicit Euler) with random kicks
    and occasional teleports; leader reports come from a leader weaving at
    5-6 m/s, and are sometimes missing, late, duplicated, NaN or 500 m off.
    """
    rng = np.random.default_rng(seed)
    t = float(rng.uniform(-10.0, 10.0))
    p = rng.uniform(-50.0, 50.0, 3)
    v = np.zeros(3)
    sent: list[LeaderMeasurement] = []
    out = []
    for k in range(steps):
        dt = float(rng.choice([0.0, 0.05, 0.1, 0.1, 0.1, 0.5, 2.0]))
        t += dt
        # 5-6 m/s: faster than most u_max below, so saturation and clipping are exercised
        leader_p = np.array([5.0 * t, 30.0 * math.sin(0.1 * t), -5.0 + 0.1 * t])
        leader_v = np.array([5.0, 3.0 * math.cos(0.1 * t), 0.1])
        roll = rng.random()
        leader: LeaderMeasurement | list[LeaderMeasurement] | None
        if roll < 0.2:
            leader = None
        elif roll < 0.3 and sent:
            leader = [sent[-1], sent[int(rng.integers(len(sent)))]]  # duplicate, old
        elif roll < 0.35:
            leader = LeaderMeasurement(t, [math.nan, 0.0, 0.0])
        elif roll < 0.4:
            leader = LeaderMeasurement(t, leader_p + np.array([500.0, 0.0, 0.0]))
        else:
            stamp = t - float(rng.uniform(0.0, 0.8))  # late
            vel = leader_v + rng.normal(0.0, 0.1, 3) if rng.random() < 0.5 else None
            m = LeaderMeasurement(stamp, leader_p + rng.normal(0.0, 1.0, 3), vel)
            sent.append(m)
            leader = m
        if k % 97 == 96:
            p = rng.uniform(-1e4, 1e4, 3)  # teleport: a GNSS re-fix, a reset
        own = VehicleState(p.copy(), v.copy(), float(rng.uniform(0.0, 2.0 * math.pi)))
        cmd = controller.update(t, own, leader)
        out.append((t, cmd))
        v = cmd.velocity + rng.normal(0.0, 0.2, 3)
        p = p + max(dt, 0.1) * v
    return out


@pytest.mark.parametrize(("factory", "limit"), CONTROLLERS)
def test_is_a_controller(factory: Factory, limit: Limit) -> None:
    controller = factory()
    assert isinstance(controller, Controller)
    assert limit(controller) > 0.0


@pytest.mark.parametrize(("factory", "limit"), CONTROLLERS)
def test_returns_a_command_without_leader_data(factory: Factory, limit: Limit) -> None:
    controller = factory()
    own = VehicleState([3.0, -4.0, 1.0], [0.5, 0.0, 0.0])
    for t in (0.0, 0.1, 5.0):
        cmd = controller.update(t, own, None)
        assert isinstance(cmd, Command)
        assert cmd.t == t
        assert np.all(np.isfinite(cmd.velocity))
        assert cmd.speed <= limit(controller) * (1.0 + 1e-12)
    controller.update(5.1, own, [])  # an empty batch is "no data" too


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize(("factory", "limit"), CONTROLLERS)
def test_commands_are_finite_limited_and_stamped(factory: Factory, limit: Limit, seed: int) -> None:
    controller = factory()
    u = limit(controller)
    tol = u * (1.0 + 1e-12)
    excess = []
    moving = 0
    for t, cmd in _random_run(controller, seed):
        assert isinstance(cmd, Command)
        assert cmd.t == t
        assert np.all(np.isfinite(cmd.velocity)), cmd
        for value in (cmd.speed, cmd.course, cmd.vertical_rate):
            assert math.isfinite(value), cmd
        assert 0.0 <= cmd.course < 2.0 * math.pi
        assert cmd.speed == pytest.approx(math.hypot(cmd.velocity[0], cmd.velocity[1]), abs=1e-12)
        assert cmd.vertical_rate == cmd.velocity[2]
        assert cmd.speed <= tol, (t, cmd)  # horizontal speed
        nu = math.hypot(*cmd.velocity)
        if nu > tol:
            excess.append((t, nu))
        moving += cmd.speed > 0.1 * u
    assert moving > 40  # the run exercised the controller, not just its idle branch
    if excess:
        raise NuExceedsLimit(f"|ν| > {u} m/s in {len(excess)} commands, worst {max(excess)}")
