"""uSimMarine-like simple marine vehicle and its pMarinePID-like autopilot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.sim.integrate import run_vehicle
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import CALM, Environment
from flexfollow.vehicles.simple_marine import (
    USIM_MARINE,
    MarinePIDGains,
    SimpleMarineModel,
    SimpleMarineParams,
    simple_marine,
)

FloatArray = np.ndarray


class FixedInput:
    def __init__(self, u: list[float]) -> None:
        self.u = np.array(u, dtype=float)

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        return self.u.copy()


def constant(v: list[float]):
    vel = np.array(v, dtype=float)
    return lambda t, s: Command.from_velocity(t, vel)


def usim_speed(thrust: float, rudder: float) -> float:
    """uSimMarine's steady speed: thrust/20 × (1 − 0.85 |rudder|/100)."""
    return thrust / 20.0 * (1.0 - 0.85 * abs(rudder) / 100.0)


def usim_turn_rate(thrust: float, rudder: float) -> float:
    """uSimMarine's heading rate [deg/s]: rudder · 70/100 · (1 + (thrust − 50)/50)."""
    return rudder * 0.70 * (1.0 + (thrust - 50.0) / 50.0)


def open_loop(thrust: float, rudder: float, duration: float, speed: float = 0.0, env=CALM):
    veh = simple_marine()
    x0 = veh.model.initial_state(np.zeros(3), heading=0.0, speed=speed)
    pilot = FixedInput([thrust, rudder])
    return run_vehicle(veh, x0, constant([0, 0, 0]), duration, dt=0.02, env=env, autopilot=pilot)


@pytest.mark.parametrize(
    ("thrust", "rudder"), [(100.0, 0.0), (60.0, 0.0), (80.0, 50.0), (40.0, -100.0), (25.0, 10.0)]
)
def test_steady_speed_and_turn_rate_follow_usim_marine(thrust: float, rudder: float) -> None:
    run = open_loop(thrust, rudder, 15.0, speed=1.0)
    assert run.state[-1, 3] == pytest.approx(usim_speed(thrust, rudder), rel=1e-4)
    # Heading rate over the last 5 s.
    k = int(5.0 / 0.02)
    psi = np.degrees(np.unwrap(run.heading))
    rate = (psi[-1] - psi[-1 - k]) / 5.0
    assert rate == pytest.approx(usim_turn_rate(thrust, rudder), rel=1e-4, abs=1e-9)
    obs = simple_marine().model.observe(run.state[-1], CALM)
    assert math.degrees(obs.yaw_rate) == pytest.approx(usim_turn_rate(thrust, rudder), rel=1e-6)


def test_full_thrust_gives_five_metres_per_second() -> None:
    assert simple_marine().max_speed == pytest.approx(usim_speed(100.0, 0.0))


def test_coasting_decelerates_within_the_limit() -> None:
    run = open_loop(0.0, 0.0, 15.0, speed=5.0)
    u = run.state[:, 3]
    du = np.diff(u) / 0.02
    assert np.all(du <= 1e-12)  # coasting only slows down
    assert du.min() >= -USIM_MARINE.max_decel - 1e-9
    assert u[int(5.0 / 0.02)] == pytest.approx(5.0 - 5.0 * USIM_MARINE.max_decel, rel=0.02)
    assert u[-1] == pytest.approx(0.0, abs=1e-3)
    assert u.min() >= 0.0


def test_acceleration_is_limited() -> None:
    run = open_loop(100.0, 0.0, 10.0)
    du = np.diff(run.state[:, 3]) / 0.02
    assert du.max() <= USIM_MARINE.max_accel + 1e-9
    assert du.max() >= 0.99 * USIM_MARINE.max_accel


def test_no_turning_at_rest() -> None:
    run = open_loop(0.0, 100.0, 5.0)
    assert np.abs(run.heading - run.heading[0]).max() == 0.0
    assert np.abs(run.position).max() == 0.0


def test_current_drifts_the_vehicle_downstream() -> None:
    env = Environment(current=np.array([-0.3, 0.4, 0.0]))
    run = open_loop(0.0, 0.0, 10.0, env=env)
    assert run.position[-1] == pytest.approx([-3.0, 4.0, 0.0], abs=1e-9)
    assert run.velocity[-1] == pytest.approx([-0.3, 0.4, 0.0])


def test_autopilot_holds_speed_and_course() -> None:
    veh = simple_marine()
    x0 = veh.model.initial_state(np.zeros(3), heading=0.0, speed=1.0)
    course = math.radians(-120.0)
    v = 3.0 * np.array([math.cos(course), math.sin(course), 0.0])
    run = run_vehicle(veh, x0, constant(list(v)), 30.0, dt=0.05)
    assert math.remainder(run.heading[-1] - course, 2 * math.pi) == pytest.approx(0.0, abs=1e-3)
    assert run.velocity[-1, :2] == pytest.approx(v[:2], abs=1e-3)
    assert run.heading[0] == 0.0 and np.all(run.position[:, 2] == 0.0)


def test_turn_loss_compensation_keeps_speed_in_turns() -> None:
    x0 = SimpleMarineModel().initial_state(np.zeros(3), heading=0.0, speed=2.0)
    v = [0.0, -2.0, 0.0]  # a 90° turn to port
    slow = {}
    for comp in (True, False):
        veh = simple_marine(gains=MarinePIDGains(compensate_turn_loss=comp))
        run = run_vehicle(veh, x0, constant(v), 10.0, dt=0.05)
        slow[comp] = float(run.state[:, 3].min())
    assert slow[True] > slow[False]


def test_random_setpoints_stay_finite_and_inside_the_limits() -> None:
    rng = np.random.default_rng(123)
    n = 40
    vel = np.column_stack([rng.uniform(-8, 8, n), rng.uniform(-8, 8, n), rng.uniform(-1, 1, n)])
    veh = simple_marine(command_delay=0.2)
    x0 = veh.model.initial_state(np.zeros(3), heading=-1.0, speed=2.0)

    def setpoint(t: float, s: VehicleState) -> Command:
        return Command.from_velocity(t, vel[min(int(t / 3.0), n - 1)])

    run = run_vehicle(veh, x0, setpoint, 120.0, dt=0.05, env=Environment(current=np.ones(3)))
    cmd = run.command[:-1]
    assert np.all(np.isfinite(run.state)) and np.all(np.isfinite(cmd))
    assert cmd[:, 0].min() >= 0.0 and cmd[:, 0].max() <= 100.0
    assert np.abs(cmd[:, 1]).max() <= 100.0
    assert run.state[:, 4].min() >= 0.0 and run.state[:, 4].max() <= 100.0
    assert np.abs(run.state[:, 5]).max() <= 100.0
    assert run.state[:, 3].min() >= 0.0 and run.state[:, 3].max() <= veh.max_speed + 1e-9


def test_model_contract() -> None:
    model = SimpleMarineModel()
    x0 = model.initial_state(np.array([1.0, 2.0, 7.0]), heading=0.3, speed=2.5)
    assert len(model.state_names) == x0.size
    assert all("[" in n and "]" in n for n in model.state_names + model.input_names)
    u = np.array([x0[4], 0.0])
    xc, uc = x0.copy(), u.copy()
    dx = model.derivative(0.0, x0, u, CALM)
    assert np.array_equal(x0, xc) and np.array_equal(u, uc)
    assert np.allclose(dx[2:], 0.0)  # trimmed
    obs = model.observe(x0, CALM)
    assert obs.position[2] == 0.0  # planar
    assert obs.velocity == pytest.approx([2.5 * math.cos(0.3), 2.5 * math.sin(0.3), 0.0])
    dx = model.derivative(0.0, x0, np.array([500.0, -500.0]), CALM)
    assert dx[4] == pytest.approx((100.0 - x0[4]) / USIM_MARINE.tau_thrust)
    assert dx[5] == pytest.approx(-100.0 / USIM_MARINE.tau_rudder)


@pytest.mark.parametrize(
    ("cls", "kwargs", "field"),
    [
        (SimpleMarineParams, {"thrust_factor": 0.0}, "SimpleMarineParams.thrust_factor"),
        (SimpleMarineParams, {"turn_loss": 1.5}, "SimpleMarineParams.turn_loss"),
        (SimpleMarineParams, {"turn_rate": 120.0}, "SimpleMarineParams.turn_rate"),
        (SimpleMarineParams, {"max_decel": -0.5}, "SimpleMarineParams.max_decel"),
        (MarinePIDGains, {"max_rudder": 150.0}, "MarinePIDGains.max_rudder"),
        (MarinePIDGains, {"yaw_kp": -1.0}, "MarinePIDGains.yaw_kp"),
    ],
)
def test_bad_params_name_the_field(cls: type, kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        cls(**kwargs)
