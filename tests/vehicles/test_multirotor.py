"""Point-mass multirotor and its PX4-like velocity loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.sim.integrate import run_vehicle
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import CALM, Environment
from flexfollow.vehicles.multirotor import (
    IRIS,
    PX4_GAINS,
    G,
    MultirotorGains,
    MultirotorModel,
    MultirotorParams,
    MultirotorVelocityAutopilot,
    multirotor,
)

FloatArray = np.ndarray

TAU_V_REF = 0.6  # equivalent first-order velocity time constant [s] (vehicle notes)


class FixedInput:
    """An 'autopilot' that always sends the same actuator command."""

    def __init__(self, u: list[float]) -> None:
        self.u = np.array(u, dtype=float)

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        return self.u.copy()


def constant(v: list[float]):
    vel = np.array(v, dtype=float)
    return lambda t, s: Command.from_velocity(t, vel)


def crossing(t: FloatArray, y: FloatArray, level: float) -> float:
    """First time y reaches ``level`` (linear interpolation)."""
    k = int(np.argmax(y >= level))
    assert y[k] >= level, f"never reaches {level}"
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1]))


def linear_loop_step(kp: float, ki: float, kd: float, tau: float, t_end: float = 12.0):
    """Unit-step response of the ideal linear loop: v̇ = a, τ ȧ = a_c − a,
    a_c = K_P e + K_I ∫e − K_D v̇, e = 1 − v (no drag, no saturation, no filter,
    continuous; Euler at 10 µs): an independent reference for the simulation."""
    h = 1e-5
    n = int(t_end / h)
    v = a = integ = 0.0
    out = np.empty(n)
    for k in range(n):
        out[k] = v
        e = 1.0 - v
        a_c = kp * e + integ - kd * a
        integ += ki * e * h
        v += a * h
        a += (a_c - a) / tau * h
    return np.arange(n) * h, out


T0 = 1.0  # steps start at T0, after the command delay FIFO has been primed


def step_run(v_sp: list[float], duration: float = 15.0, dt: float = 0.01, delay: float = 0.0):
    veh = multirotor(command_delay=delay)
    x0 = veh.model.initial_state(np.zeros(3))
    vel = np.array(v_sp, dtype=float)

    def setpoint(t: float, s: VehicleState) -> Command:
        return Command.from_velocity(t, vel if t >= T0 - 1e-9 else np.zeros(3))

    return run_vehicle(veh, x0, setpoint, duration + T0, dt=dt)


def test_horizontal_step_matches_the_reference_time_constant() -> None:
    step = 2.0  # small enough that the 5 m/s² limit is not reached
    run = step_run([0.0, step, 0.0])
    y = run.velocity[:, 1] / step
    t63 = crossing(run.time, y, 1.0 - math.exp(-1.0)) - T0
    rise = crossing(run.time, y, 0.9) - crossing(run.time, y, 0.1)
    # Equivalent first-order time constant (63 % time) ≈ τ_v = 0.6 s within 20 %.
    assert abs(t63 - TAU_V_REF) <= 0.2 * TAU_V_REF, t63
    # The 10→90 % rise time is that of the PX4 PI-D loop, whose zero makes it
    # faster than a first-order lag's 2.2 τ_v = 1.32 s: compare with the ideal
    # linear loop instead.
    tl, yl = linear_loop_step(PX4_GAINS.kp_xy, PX4_GAINS.ki_xy, PX4_GAINS.kd_xy, IRIS.tau_att)
    rise_lin = crossing(tl, yl, 0.9) - crossing(tl, yl, 0.1)
    assert abs(rise - rise_lin) <= 0.2 * rise_lin, (rise, rise_lin)
    assert y.max() < 1.15  # modest overshoot from the integrator
    assert abs(y[-1] - 1.0) < 0.01
    assert np.allclose(run.velocity[:, [0, 2]], 0.0, atol=1e-9)


def test_vertical_step_follows_the_z_gains() -> None:
    run = step_run([0.0, 0.0, -1.0], duration=10.0)
    y = -run.velocity[:, 2]
    rise = crossing(run.time, y, 0.9) - crossing(run.time, y, 0.1)
    tl, yl = linear_loop_step(PX4_GAINS.kp_z, PX4_GAINS.ki_z, PX4_GAINS.kd_z, IRIS.tau_att)
    rise_lin = crossing(tl, yl, 0.9) - crossing(tl, yl, 0.1)
    assert abs(rise - rise_lin) <= 0.2 * rise_lin, (rise, rise_lin)
    assert abs(y[-1] - 1.0) < 0.01


def test_command_delay_shifts_the_response() -> None:
    y0 = step_run([2.0, 0.0, 0.0], duration=5.0).velocity[:, 0]
    y1 = step_run([2.0, 0.0, 0.0], duration=5.0, delay=0.3).velocity[:, 0]
    t = np.arange(y0.size) * 0.01
    # The onset moves by the delay (later on the delayed loop, which has been
    # integrating a larger error, catches up a little).
    assert crossing(t, y1, 0.1) - crossing(t, y0, 0.1) == pytest.approx(0.3, abs=0.01)
    assert crossing(t, y1, 1.0) > crossing(t, y0, 1.0)


def test_twelve_metres_per_second_is_reachable_and_limited() -> None:
    run = step_run([30.0, 0.0, 0.0], duration=30.0, dt=0.02)  # clipped to 12 m/s
    speed = np.hypot(run.velocity[:, 0], run.velocity[:, 1])
    assert speed[-1] == pytest.approx(PX4_GAINS.max_xy_speed, rel=0.01)
    assert speed.max() <= PX4_GAINS.max_xy_speed * 1.02
    cmd = run.command[:-1]
    a_cmd = np.hypot(cmd[:, 0], cmd[:, 1])
    a_state = np.hypot(run.state[:, 6], run.state[:, 7])
    limit = min(G * math.tan(math.radians(IRIS.tilt_max_deg)), IRIS.acc_hor_max)
    assert a_cmd.max() <= limit + 1e-9
    assert a_state.max() <= limit + 1e-9
    assert a_cmd.max() >= 0.99 * limit  # a big step saturates
    tilt = np.degrees(np.arctan2(a_state, G))
    assert tilt.max() <= IRIS.tilt_max_deg
    # Acceleration-limited: never faster than the limit allows.
    dv = np.diff(speed) / 0.02
    assert dv.max() <= limit + 1e-6


@pytest.mark.parametrize(("vz", "expected"), [(-10.0, -3.0), (10.0, 1.5)])
def test_vertical_speed_limits(vz: float, expected: float) -> None:
    run = step_run([0.0, 0.0, vz], duration=10.0)
    assert run.velocity[-1, 2] == pytest.approx(expected, rel=0.01)
    assert np.abs(run.velocity[:, 2]).max() <= abs(expected) * 1.2


def test_heading_follows_course_and_holds_when_slow() -> None:
    veh = multirotor()
    x0 = veh.model.initial_state(np.zeros(3), heading=0.0)
    run = run_vehicle(veh, x0, constant([0.0, 5.0, 0.0]), 10.0, dt=0.02)
    assert run.heading[-1] == pytest.approx(math.pi / 2, abs=1e-3)
    r = np.abs(run.state[:, 10])
    assert r.max() <= math.radians(PX4_GAINS.yaw_rate_max_deg) + 1e-9
    slow = run_vehicle(veh, x0, constant([0.0, 0.5, 0.0]), 10.0, dt=0.02)
    assert np.abs(slow.heading).max() < 1e-9


def test_coasting_slows_down() -> None:
    veh = multirotor()
    x0 = veh.model.initial_state(np.zeros(3), heading=0.3, speed=10.0)
    run = run_vehicle(veh, x0, constant([0, 0, 0]), 20.0, dt=0.05, autopilot=FixedInput([0] * 4))
    speed = np.linalg.norm(run.velocity, axis=1)
    assert np.all(np.diff(speed) <= 1e-12)
    assert speed[-1] < 0.5 * speed[0]


def test_wind_pushes_downwind_and_the_loop_rejects_it() -> None:
    wind = Environment(wind=np.array([0.0, 6.0, 0.0]))
    veh = multirotor()
    x0 = veh.model.initial_state(np.zeros(3))
    free = run_vehicle(veh, x0, constant([0, 0, 0]), 60.0, env=wind, autopilot=FixedInput([0] * 4))
    ve = free.velocity[:, 1]
    assert np.all(np.diff(ve) >= -1e-12) and ve[-1] > 0.5 * 6.0
    assert ve.max() <= 6.0  # drag cannot push it faster than the wind
    held = run_vehicle(veh, x0, constant([0, 0, 0]), 60.0, env=wind)
    assert held.position[:, 1].max() > 0.0  # blown downwind at first...
    assert np.abs(held.velocity[-1]).max() < 0.02  # ...then the integrator holds it


def test_external_force_accelerates_along_it() -> None:
    veh = multirotor()
    env = Environment(force=np.array([0.0, 0.0, -3.0]))  # 3 N upward
    x0 = veh.model.initial_state(np.zeros(3))
    dx = veh.model.derivative(0.0, x0, np.zeros(4), env)
    assert dx[5] == pytest.approx(-3.0 / IRIS.mass)


def test_random_setpoints_stay_finite_and_inside_the_envelope() -> None:
    rng = np.random.default_rng(20240611)
    sps = rng.uniform(-20.0, 20.0, size=(40, 3))
    sps[:, 2] = rng.uniform(-6.0, 6.0, size=40)
    veh = multirotor(command_delay=0.1)
    x0 = veh.model.initial_state(np.zeros(3), heading=1.0, speed=3.0)

    def setpoint(t: float, s: VehicleState) -> Command:
        return Command.from_velocity(t, sps[min(int(t / 1.5), 39)])

    env = Environment(wind=np.array([2.0, -3.0, 0.5]))
    run = run_vehicle(veh, x0, setpoint, 60.0, dt=0.05, env=env)
    assert np.all(np.isfinite(run.state))
    cmd = run.command[:-1]
    assert np.all(np.isfinite(cmd))
    assert np.hypot(cmd[:, 0], cmd[:, 1]).max() <= IRIS.a_xy_max + 1e-9
    assert cmd[:, 2].min() >= -IRIS.a_up_max - 1e-9
    assert cmd[:, 2].max() <= IRIS.a_down_max + 1e-9
    assert np.abs(cmd[:, 3]).max() <= math.radians(PX4_GAINS.yaw_rate_max_deg) + 1e-9
    assert np.hypot(run.state[:, 6], run.state[:, 7]).max() <= IRIS.a_xy_max + 1e-9


def test_model_contract() -> None:
    model = MultirotorModel()
    x0 = model.initial_state(np.array([1.0, 2.0, -10.0]), heading=0.5, speed=4.0)
    assert len(model.state_names) == x0.size
    assert all("[" in n and "]" in n for n in model.state_names + model.input_names)
    u = np.array([1.0, -1.0, 0.5, 0.2])
    x_copy, u_copy = x0.copy(), u.copy()
    dx = model.derivative(0.0, x0, u, CALM)
    assert dx.shape == x0.shape
    assert np.array_equal(x0, x_copy) and np.array_equal(u, u_copy)
    # Trimmed: level flight at the initial speed does not decelerate.
    assert np.allclose(dx[3:6], 0.0, atol=1e-12)
    obs = model.observe(x0, CALM)
    assert obs.velocity == pytest.approx([4.0 * math.cos(0.5), 4.0 * math.sin(0.5), 0.0])
    assert obs.heading == pytest.approx(0.5)
    # The envelope is enforced inside f even for absurd commands.
    dx = model.derivative(
        0.0, model.initial_state(np.zeros(3)), np.array([100, 100, -100, 9]), CALM
    )
    assert math.hypot(dx[6], dx[7]) * IRIS.tau_att == pytest.approx(IRIS.a_xy_max)
    assert dx[8] * IRIS.tau_att == pytest.approx(-IRIS.a_up_max)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mass": 0.0}, "MultirotorParams.mass"),
        ({"drag_coefficient": -0.1}, "MultirotorParams.drag_coefficient"),
        ({"tilt_max_deg": 95.0}, "MultirotorParams.tilt_max_deg"),
        ({"tau_att": float("nan")}, "MultirotorParams.tau_att"),
        ({"thrust_to_weight": 0.9}, "MultirotorParams.thrust_to_weight"),
        ({"thrust_min": 0.6}, "MultirotorParams.thrust_min"),
        ({"tow_point": [0.0, 0.0]}, "MultirotorParams.tow_point"),
    ],
)
def test_bad_params_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        MultirotorParams(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kp_xy": 0.0}, "MultirotorGains.kp_xy"),
        ({"ki_z": -1.0}, "MultirotorGains.ki_z"),
        ({"max_down_speed": -1.5}, "MultirotorGains.max_down_speed"),
    ],
)
def test_bad_gains_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        MultirotorGains(**kwargs)  # type: ignore[arg-type]


def test_autopilot_is_fresh_per_run() -> None:
    veh = multirotor()
    a, b = veh.make_autopilot(), veh.make_autopilot()
    assert a is not b and isinstance(a, MultirotorVelocityAutopilot)
