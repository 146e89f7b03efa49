"""USV 3-DOF model, actuators and autopilot: reference responses and invariants.

Reference numbers come from docs/vehicle-models.md (Otter:
steady speed ≈ τ_X/74, top ≈ 3 m/s; CyberShip II: ≈ 1.0 m/s at ≈ 8 N;
Telemetron: U_max 10 m/s, r_max 15°/s). They are written out here, not read
from the parameter sets, so a wrong parameter fails a test.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexfollow.sim.integrate import rk4_step, run_vehicle
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import CALM, Environment, Vehicle
from flexfollow.vehicles.usv import (
    Actuation,
    USVAutopilot,
    USVAutopilotGains,
    USVModel,
    USVParams,
    cybership2,
    cybership2_params,
    otter,
    otter_params,
    telemetron,
    telemetron_params,
    usv_derivative,
)

DT = 0.05
FACTORIES: dict[str, Callable[..., Vehicle]] = {
    "otter": otter,
    "cybership2": cybership2,
    "telemetron": telemetron,
}
ALL = pytest.mark.parametrize("name", list(FACTORIES))


def _model(name: str) -> USVModel:
    model = FACTORIES[name]().model
    assert isinstance(model, USVModel)
    return model


def _open_loop(
    model: USVModel, x: np.ndarray, u: np.ndarray, duration: float, env: Environment = CALM
) -> np.ndarray:
    """(steps + 1, n) trajectory of an open-loop run with constant input."""
    steps = round(duration / DT)
    out = np.empty((steps + 1, x.size))
    out[0] = x
    for k in range(steps):
        x = rk4_step(model, k * DT, x, u, env, DT)
        out[k + 1] = x
    return out


def _const(speed: float, course: float) -> Callable[[float, VehicleState], Command]:
    cmd = Command(
        t=0.0,
        velocity=np.array([speed * math.cos(course), speed * math.sin(course), 0.0]),
        speed=speed,
        course=course,
        vertical_rate=0.0,
    )
    return lambda t, s: cmd


def _kinetic_energy(p: USVParams, nu: np.ndarray) -> float:
    m = np.array([[p.m11, 0.0, 0.0], [0.0, p.m22, p.m23], [0.0, p.m32, p.m33]])
    return float(0.5 * nu @ m @ nu)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------
# Open-loop reference responses
# --------------------------------------------------------------------------


@pytest.mark.parametrize("n", [40.0, 60.0, 80.0, 100.0])
def test_otter_steady_speed_is_tau_over_74(n: float) -> None:
    model = _model("otter")
    traj = _open_loop(model, model.initial_state(np.zeros(3)), np.array([n, n]), 25.0)
    tau_x = 2.0 * 0.01108 * n * n  # two propellers, k n|n| ahead
    speed = traj[-1, 3]
    assert abs(traj[-1, 3] - traj[-21, 3]) < 1e-4  # steady
    assert speed == pytest.approx(tau_x / 74.0, rel=0.10)
    assert abs(traj[-1, 4]) < 1e-12 and abs(traj[-1, 5]) < 1e-12  # symmetric thrust: straight


def test_otter_top_speed_is_3_m_s_and_commands_saturate() -> None:
    model = _model("otter")
    x0 = model.initial_state(np.zeros(3))
    full = _open_loop(model, x0, np.array([103.9, 103.9]), 30.0)
    beyond = _open_loop(model, x0, np.array([500.0, 500.0]), 30.0)
    assert full[-1, 3] == pytest.approx(3.0, rel=0.10)
    assert beyond[-1, 3] == pytest.approx(full[-1, 3], rel=1e-3)  # saturated at n_max
    assert beyond[:, 6].max() <= 103.95


def test_cybership2_top_speed_is_1_m_s_at_8_newton() -> None:
    model = _model("cybership2")
    traj = _open_loop(model, model.initial_state(np.zeros(3)), np.array([8.0, 0.0]), 60.0)
    assert traj[-1, 3] == pytest.approx(1.0, rel=0.10)


def test_telemetron_top_speed_and_max_yaw_rate() -> None:
    model = _model("telemetron")
    x0 = model.initial_state(np.zeros(3))
    surge = _open_loop(model, x0, np.array([1e6, 0.0]), 150.0)
    assert 9.0 <= surge[-1, 3] <= 10.0 * 1.02  # U_max ≈ 10 m/s is a bound
    turn = _open_loop(model, x0, np.array([0.0, 1e6]), 150.0)
    assert turn[-1, 5] == pytest.approx(math.radians(15.0), rel=0.05)
    assert np.max(np.abs(turn[:, 5])) <= math.radians(15.0) * 1.05
    both = _open_loop(model, x0, np.array([1e6, -1e6]), 150.0)
    assert -both[-1, 5] == pytest.approx(math.radians(15.0), rel=0.10)


def test_otter_port_thrust_turns_to_starboard() -> None:
    model = _model("otter")
    traj = _open_loop(model, model.initial_state(np.zeros(3)), np.array([100.0, 50.0]), 3.0)
    assert traj[-1, 5] > 0.05  # r > 0: bow to starboard
    assert traj[-1, 2] > 0.0


@pytest.mark.parametrize("name", ["cybership2", "telemetron"])
def test_positive_yaw_moment_turns_to_starboard(name: str) -> None:
    model = _model(name)
    x0 = model.initial_state(np.zeros(3))
    traj = _open_loop(model, x0, np.array([0.0, model.params.input_max[1]]), 3.0)
    assert traj[-1, 5] > 0.0 and traj[-1, 2] > 0.0


def test_actuator_lag_rate_limit_and_saturation() -> None:
    p = otter_params()
    x = USVModel(p).initial_state(np.zeros(3))
    lag = p.actuator_time_constant[0]
    rate = p.actuator_rate_limit[0]
    small = usv_derivative(0.0, x, np.array([10.0, -10.0]), CALM, p)
    assert small[6] == pytest.approx(10.0 / lag) and small[7] == pytest.approx(-10.0 / lag)
    big = usv_derivative(0.0, x, np.array([1e4, -1e4]), CALM, p)
    assert big[6] == pytest.approx(rate) and big[7] == pytest.approx(-rate)
    # At the limit, a command beyond it produces no further motion.
    x_top = x.copy()
    x_top[6:] = p.input_max[0]
    assert usv_derivative(0.0, x_top, np.array([1e4, 1e4]), CALM, p)[6] == 0.0


@ALL
def test_initial_state_is_trimmed(name: str) -> None:
    model = _model(name)
    speed = 0.6 * FACTORIES[name]().max_speed
    x0 = model.initial_state(np.array([10.0, -5.0, 0.0]), heading=1.0, speed=speed)
    u_hold = x0[6:].copy()  # commanding the trimmed actuator state holds it
    xdot = model.derivative(0.0, x0, u_hold, CALM)
    assert np.allclose(xdot[3:], 0.0, atol=1e-9)
    assert xdot[0] == pytest.approx(speed * math.cos(1.0))
    assert xdot[1] == pytest.approx(speed * math.sin(1.0))
    assert len(model.state_names) == x0.size and len(model.input_names) == u_hold.size


def test_derivative_does_not_mutate_and_observe_wraps_heading() -> None:
    model = _model("otter")
    x = np.array([1.0, 2.0, -0.5, 1.2, 0.1, 0.05, 50.0, 40.0])
    u = np.array([60.0, 70.0])
    env = Environment(current=np.array([0.2, -0.1, 0.0]), force=np.array([3.0, 4.0, 0.0]))
    x_copy, u_copy = x.copy(), u.copy()
    model.derivative(0.0, x, u, env)
    assert np.array_equal(x, x_copy) and np.array_equal(u, u_copy)
    obs = model.observe(x, env)
    assert obs.heading == pytest.approx(2.0 * math.pi - 0.5)
    c, s = math.cos(-0.5), math.sin(-0.5)
    assert obs.velocity == pytest.approx([c * 1.2 - s * 0.1 + 0.2, s * 1.2 + c * 0.1 - 0.1, 0.0])
    assert obs.position == pytest.approx([1.0, 2.0, 0.0])
    assert obs.yaw_rate == 0.05
    x[2] = 7.0
    assert 0.0 <= model.observe(x, env).heading < 2.0 * math.pi


# --------------------------------------------------------------------------
# Energy, rest, current, tow force
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["otter", "telemetron"])
def test_coasting_never_gains_kinetic_energy(name: str) -> None:
    model = _model(name)
    p = model.params
    rng = np.random.default_rng(7)
    top = FACTORIES[name]().max_speed
    for _ in range(4):
        x = model.initial_state(np.zeros(3), heading=rng.uniform(0, 6))
        x[3:6] = [rng.uniform(-1, 1) * top, rng.uniform(-0.3, 0.3) * top, rng.uniform(-0.5, 0.5)]
        traj = _open_loop(model, x, np.zeros(2), 20.0)
        energy = np.array([_kinetic_energy(p, row[3:6]) for row in traj])
        assert np.all(np.diff(energy) <= 1e-12 * energy[:-1] + 1e-15)
        assert energy[-1] < 0.5 * energy[0]


@ALL
def test_coasting_in_surge_slows_monotonically(name: str) -> None:
    model = _model(name)
    x = model.initial_state(np.zeros(3), speed=FACTORIES[name]().max_speed)
    x[6:] = 0.0  # engines off
    traj = _open_loop(model, x, np.zeros(2), 20.0)
    assert np.all(np.diff(traj[:, 3]) < 0.0)
    assert np.all(traj[:, 3] > 0.0)
    energy = np.array([_kinetic_energy(model.params, row[3:6]) for row in traj])
    assert np.all(np.diff(energy) < 0.0)


def test_cybership2_published_damping_is_not_passive() -> None:
    # Skjetne et al. (2004): D's linear sway-yaw block is not positive definite,
    # so some combined sway/yaw motions gain kinetic energy while coasting.
    p = cybership2_params()
    x = np.array([0.0, 0.0, 0.0, 0.0, 0.02, -0.01, 0.0, 0.0])
    nudot = usv_derivative(0.0, x, np.zeros(2), CALM, p)[3:6]
    m = np.array([[p.m11, 0.0, 0.0], [0.0, p.m22, p.m23], [0.0, p.m32, p.m33]])
    assert x[3:6] @ m @ nudot > 0.0


def test_coriolis_does_no_work_without_damping() -> None:
    # C(ν) is skew-symmetric: with all damping removed, coasting conserves ½νᵀMν.
    p = dataclasses.replace(otter_params(), X_u=0.0, Y_v=0.0, N_r=0.0, N_rr=0.0, cross_flow=0.0)
    model = USVModel(p)
    x = model.initial_state(np.zeros(3))
    x[3:6] = [2.0, 0.3, 0.4]
    traj = _open_loop(model, x, np.zeros(2), 10.0)
    energy = np.array([_kinetic_energy(p, row[3:6]) for row in traj])
    assert np.max(np.abs(energy / energy[0] - 1.0)) < 1e-5  # RK4 error only
    assert np.ptp(traj[:, 5]) > 0.01  # the motion did change (sway-yaw exchange)


def test_cross_flow_drag_is_the_strip_integral() -> None:
    p = otter_params()
    bare = dataclasses.replace(p, cross_flow=0.0)
    half = 0.5 * p.length
    xs = np.linspace(-half, half, 200_001)
    m_sub = np.array([[p.m22, p.m23], [p.m32, p.m33]])
    rng = np.random.default_rng(3)
    cases = [(0.3, 0.0), (0.0, 0.5), (0.5, 0.1), (-0.4, 0.2), (0.1, -0.8), (-0.05, -0.3)]
    cases += [tuple(rng.uniform(-1, 1, 2)) for _ in range(6)]
    for v, r in cases:
        x = np.array([0.0, 0.0, 0.0, 1.0, v, r, 0.0, 0.0])
        diff = (
            usv_derivative(0.0, x, np.zeros(2), CALM, p)[4:6]
            - usv_derivative(0.0, x, np.zeros(2), CALM, bare)[4:6]
        )
        w = v + xs * r
        expect_y = -p.cross_flow * np.trapezoid(np.abs(w) * w, xs)
        expect_n = -p.cross_flow * np.trapezoid(xs * np.abs(w) * w, xs)
        assert m_sub @ diff == pytest.approx([expect_y, expect_n], rel=1e-6, abs=1e-9)


@ALL
def test_zero_input_from_rest_stays_at_rest(name: str) -> None:
    model = _model(name)
    x0 = model.initial_state(np.array([3.0, 4.0, 0.0]), heading=2.0)
    traj = _open_loop(model, x0, np.zeros(2), 10.0)
    assert np.array_equal(traj[-1], x0)


@ALL
def test_hull_drifts_with_the_current(name: str) -> None:
    model = _model(name)
    current = np.array([0.3, -0.2, 0.0])
    env = Environment(current=current)
    x0 = model.initial_state(np.zeros(3), heading=0.7)
    traj = _open_loop(model, x0, np.zeros(2), 20.0, env)
    assert model.observe(traj[-1], env).velocity == pytest.approx(current)
    assert traj[-1, :2] == pytest.approx(20.0 * current[:2])
    assert traj[-1, 2] == pytest.approx(0.7)


def test_coasting_hull_ends_up_moving_with_the_current() -> None:
    model = _model("otter")
    env = Environment(current=np.array([-0.4, 0.25, 0.0]))
    x0 = model.initial_state(np.zeros(3), heading=0.3, speed=1.5)
    x0[6:] = 0.0
    traj = _open_loop(model, x0, np.zeros(2), 30.0, env)
    start = model.observe(x0, env).velocity
    end = model.observe(traj[-1], env).velocity
    assert np.linalg.norm(start - env.current) > 1.0
    assert end == pytest.approx(env.current, abs=1e-3)


@ALL
def test_tow_force_at_the_stern(name: str) -> None:
    model = _model(name)
    p = model.params
    assert model.tow_point[0] < 0.0  # the default tow point is the stern
    psi = math.radians(30.0)
    x = model.initial_state(np.zeros(3), heading=psi, speed=0.5 * FACTORIES[name]().max_speed)
    u = x[6:].copy()
    f = 0.1 * p.surge_force_range[1]
    ahead = np.array([math.cos(psi), math.sin(psi), 0.0])
    starboard = np.array([-math.sin(psi), math.cos(psi), 0.0])
    free = model.derivative(0.0, x, u, CALM)
    drag = model.derivative(0.0, x, u, Environment(force=-f * ahead))
    assert drag[3] - free[3] == pytest.approx(-f / p.m11)  # surge deceleration
    assert drag[5] == pytest.approx(free[5], abs=1e-12)  # on the centre line: no moment
    side = model.derivative(0.0, x, u, Environment(force=f * starboard))
    assert side[5] < free[5]  # stern pushed to starboard: bow turns to port
    assert side[4] > free[4]  # and the hull is pushed to starboard


# --------------------------------------------------------------------------
# Closed loop
# --------------------------------------------------------------------------

# name, speed step target [m/s], time to 90 % [s] (stated bound)
SPEED_STEPS = [("otter", 2.0, 6.0), ("cybership2", 0.8, 10.0), ("telemetron", 8.0, 18.0)]


@pytest.mark.parametrize(("name", "target", "t90_max"), SPEED_STEPS)
def test_speed_step(name: str, target: float, t90_max: float) -> None:
    vehicle = FACTORIES[name]()
    x0 = vehicle.model.initial_state(np.zeros(3))
    run = run_vehicle(vehicle, x0, _const(target, 0.0), 3.0 * t90_max, DT)
    sog = np.hypot(run.velocity[:, 0], run.velocity[:, 1])
    t90 = run.time[np.argmax(sog >= 0.9 * target)]
    assert sog.max() >= 0.9 * target
    assert t90 <= t90_max
    assert sog.max() < 1.10 * target  # overshoot < 10 %
    assert sog[-1] == pytest.approx(target, rel=0.02)
    assert np.max(np.abs(_wrap(run.heading))) < 0.01  # straight ahead throughout


# name, speed [m/s], settling time to within 5° of a 90° course step [s]
COURSE_STEPS = [("otter", 2.0, 20.0), ("cybership2", 0.8, 35.0), ("telemetron", 8.0, 40.0)]


@pytest.mark.parametrize(("name", "speed", "settle_max"), COURSE_STEPS)
def test_course_step_90_degrees(name: str, speed: float, settle_max: float) -> None:
    vehicle = FACTORIES[name]()
    p = vehicle.model.params
    x0 = vehicle.model.initial_state(np.zeros(3), heading=0.0, speed=speed)
    run = run_vehicle(vehicle, x0, _const(speed, math.pi / 2), 2.0 * settle_max, DT)
    assert np.all(np.isfinite(run.state))
    cmds = run.command[:-1]
    assert np.all(np.isfinite(cmds))
    assert np.all(cmds >= np.array(p.input_min)) and np.all(cmds <= np.array(p.input_max))
    course = np.arctan2(run.velocity[:, 1], run.velocity[:, 0])
    err = np.degrees(_wrap(course - math.pi / 2))
    outside = np.nonzero(np.abs(err) > 5.0)[0]
    assert run.time[outside[-1] + 1] <= settle_max
    assert err.max() < 10.0  # overshoot past the new course
    sog = np.hypot(run.velocity[:, 0], run.velocity[:, 1])
    assert sog[-1] == pytest.approx(speed, rel=0.05)


def test_otter_holds_course_over_ground_in_a_cross_current() -> None:
    vehicle = otter()
    env = Environment(current=np.array([0.0, 0.4, 0.0]))  # from the west
    x0 = vehicle.model.initial_state(np.zeros(3), heading=0.0, speed=1.5)
    run = run_vehicle(vehicle, x0, _const(1.5, 0.0), 60.0, DT, env)
    course = math.atan2(run.velocity[-1, 1], run.velocity[-1, 0])
    assert abs(math.degrees(course)) < 1.0  # the course over ground is held ...
    assert math.degrees(_wrap(np.array(run.heading[-1]))) < -10.0  # ... by crabbing into it
    assert math.hypot(*run.velocity[-1, :2]) == pytest.approx(1.5, rel=0.03)


@pytest.mark.parametrize("name", ["otter", "cybership2"])
def test_integral_action_rejects_a_constant_tow_force(name: str) -> None:
    # A drag at the stern, 30° off the track: the feed-forward alone would leave
    # the vessel slow and off course; the integrators remove both errors.
    vehicle = FACTORIES[name]()
    p = vehicle.model.params
    speed = 0.5 * vehicle.max_speed
    pull = 0.1 * p.surge_force_range[1]
    angle = math.radians(180.0 + 30.0)
    env = Environment(force=pull * np.array([math.cos(angle), math.sin(angle), 0.0]))
    x0 = vehicle.model.initial_state(np.zeros(3), heading=0.0, speed=speed)
    run = run_vehicle(vehicle, x0, _const(speed, 0.0), 120.0, DT, env)
    course = math.atan2(run.velocity[-1, 1], run.velocity[-1, 0])
    assert abs(math.degrees(course)) < 1.0
    assert math.hypot(*run.velocity[-1, :2]) == pytest.approx(speed, rel=0.01)


def test_otter_zero_speed_holds_heading_and_stops() -> None:
    vehicle = otter()
    x0 = vehicle.model.initial_state(np.zeros(3), heading=0.4, speed=2.0)
    run = run_vehicle(vehicle, x0, _const(0.0, 2.0), 30.0, DT)
    assert np.max(np.abs(_wrap(run.heading - 0.4))) < math.radians(2.0)
    assert math.hypot(*run.velocity[-1, :2]) < 0.02


@ALL
def test_random_setpoints_never_produce_nan_or_over_limit_inputs(name: str) -> None:
    vehicle = FACTORIES[name]()
    p = vehicle.model.params
    rng = np.random.default_rng(11)
    switch = np.sort(rng.uniform(0.0, 150.0, 12))
    speeds = rng.uniform(-0.2, 1.3, switch.size + 1) * vehicle.max_speed
    courses = rng.uniform(0.0, 2.0 * np.pi, switch.size + 1)
    current = np.array([*rng.normal(0.0, 0.1 * vehicle.max_speed, 2), 0.0])
    env = Environment(current=current)

    def setpoint(t: float, s: VehicleState) -> Command:
        i = int(np.searchsorted(switch, t))
        return Command(
            t=t,
            velocity=np.zeros(3),
            speed=max(speeds[i], 0.0),
            course=courses[i],
            vertical_rate=0.0,
        )

    x0 = vehicle.model.initial_state(np.zeros(3), heading=1.0, speed=0.3 * vehicle.max_speed)
    run = run_vehicle(vehicle, x0, setpoint, 150.0, DT, env)
    cmds = run.command[:-1]
    assert np.all(np.isfinite(run.state)) and np.all(np.isfinite(cmds))
    assert np.all(cmds >= np.array(p.input_min)) and np.all(cmds <= np.array(p.input_max))
    assert np.max(np.abs(run.state[:, 3])) < 1.2 * vehicle.max_speed


finite = st.floats(-1e3, 1e3, allow_nan=False)
anything = st.floats(allow_nan=True, allow_infinity=True)


@given(
    name=st.sampled_from(list(FACTORIES)),
    vel=st.tuples(finite, finite),
    heading=st.floats(-20.0, 20.0),
    yaw_rate=st.floats(-5.0, 5.0),
    speed=anything,
    course=anything,
    dts=st.lists(st.sampled_from([0.0, 0.01, 0.05, 0.5, 3.0]), min_size=1, max_size=4),
)
def test_autopilot_output_is_finite_and_within_limits(
    name: str,
    vel: tuple[float, float],
    heading: float,
    yaw_rate: float,
    speed: float,
    course: float,
    dts: list[float],
) -> None:
    vehicle = FACTORIES[name]()
    p = vehicle.model.params
    pilot = vehicle.make_autopilot()
    state = VehicleState(np.zeros(3), np.array([vel[0], vel[1], 0.0]), heading, yaw_rate)
    cmd = Command(t=0.0, velocity=np.zeros(3), speed=speed, course=course, vertical_rate=0.0)
    for k, dt in enumerate(dts):
        u = pilot.command(k * 0.05, dt, state, cmd)
        assert u.shape == (2,) and np.all(np.isfinite(u))
        assert np.all(u >= np.array(p.input_min)) and np.all(u <= np.array(p.input_max))


# --------------------------------------------------------------------------
# Factories and validation
# --------------------------------------------------------------------------


@ALL
def test_factories(name: str) -> None:
    vehicle = FACTORIES[name](command_delay=0.2)
    assert vehicle.planar and vehicle.command_delay == 0.2 and vehicle.min_speed == 0.0
    assert isinstance(vehicle.make_autopilot(), USVAutopilot)
    assert vehicle.make_autopilot() is not vehicle.make_autopilot()
    assert vehicle.source
    assert all("[" in s for s in (*vehicle.model.state_names, *vehicle.model.input_names))


def test_sources_and_labels() -> None:
    assert "Fossen" in otter().source and "otter.py" in otter().source
    assert "Skjetne" in cybership2().source
    assert "stand-in, not a waterjet model" in telemetron().source
    assert otter_params().actuation is Actuation.TWIN_PROPELLER
    assert telemetron_params().actuation is Actuation.FORCE


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("m11", -1.0),
        ("m33", 0.0),
        ("m23", 1e4),
        ("X_u", 5.0),
        ("N_rr", 1.0),
        ("cross_flow", -1.0),
        ("length", float("nan")),
        ("input_min", (10.0, -10.0)),
        ("input_max", (-1.0, 10.0)),
        ("actuator_time_constant", (0.0, 0.1)),
        ("actuator_rate_limit", (1.0,)),
        ("k_ahead", 0.0),
        ("prop_arm", -0.3),
        ("actuation", "jet"),
        ("tow_point", (1.0, 2.0)),
    ],
)
def test_bad_params_raise_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(otter_params(), **{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [("speed_bandwidth", 0.0), ("yaw_rate_max", -1.0), ("crab_max", 3.0), ("stop_speed", 0.0)],
)
def test_bad_gains_raise_naming_the_field(field: str, value: float) -> None:
    from flexfollow.vehicles.usv import OTTER_GAINS

    with pytest.raises(ValueError, match=field):
        dataclasses.replace(OTTER_GAINS, **{field: value})
    assert isinstance(OTTER_GAINS, USVAutopilotGains)
