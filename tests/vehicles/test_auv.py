"""REMUS-100-like reduced AUV model and its speed / heading / depth autopilots."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.sim.integrate import run_vehicle
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.auv import (
    REMUS100,
    REMUS100_AUTOPILOT,
    AUVAutopilotGains,
    AUVModel,
    AUVParams,
    Remus100Autopilot,
    remus100,
)
from flexfollow.vehicles.base import CALM, Environment

FloatArray = np.ndarray

# PythonVehicleSimulator remus100 reference response times (vehicle notes).
HEADING_STEP_DEG, HEADING_T90 = 50.0, 56.0
DEPTH_STEP, DEPTH_T90 = 30.0, 110.0
CRUISE = 2.5  # m/s, the reference runs' 1525 rpm


class FixedInput:
    def __init__(self, u: list[float]) -> None:
        self.u = np.array(u, dtype=float)

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        return self.u.copy()


class Track:
    """Drives :meth:`Remus100Autopilot.track` with fixed set-points."""

    def __init__(self, speed: float, heading: float, depth: float) -> None:
        self.ap = Remus100Autopilot()
        self.sp = (speed, heading, depth)

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        return self.ap.track(dt, state, *self.sp)


def constant(v: list[float]):
    vel = np.array(v, dtype=float)
    return lambda t, s: Command.from_velocity(t, vel)


def first_time(t: FloatArray, y: FloatArray, level: float) -> float:
    k = int(np.argmax(y >= level))
    assert y[k] >= level, f"never reaches {level}"
    return float(t[k])


def test_heading_step_reference_time() -> None:
    veh = remus100()
    x0 = veh.model.initial_state(np.array([0.0, 0.0, 10.0]), heading=0.0, speed=CRUISE)
    pilot = Track(CRUISE, math.radians(HEADING_STEP_DEG), 10.0)
    run = run_vehicle(veh, x0, constant([0, 0, 0]), 120.0, dt=0.05, autopilot=pilot)
    psi = np.degrees(np.unwrap(run.heading))
    t90 = first_time(run.time, psi, 0.9 * HEADING_STEP_DEG)
    assert abs(t90 - HEADING_T90) <= 0.2 * HEADING_T90, t90
    assert psi.max() <= HEADING_STEP_DEG * 1.05
    assert psi[-1] == pytest.approx(HEADING_STEP_DEG, abs=0.5)
    assert np.abs(run.position[:, 2] - 10.0).max() < 0.05  # depth held meanwhile


def test_depth_step_reference_time() -> None:
    veh = remus100()
    x0 = veh.model.initial_state(np.array([0.0, 0.0, 10.0]), heading=0.0, speed=CRUISE)
    pilot = Track(CRUISE, 0.0, 10.0 + DEPTH_STEP)
    run = run_vehicle(veh, x0, constant([0, 0, 0]), 250.0, dt=0.05, autopilot=pilot)
    dz = run.position[:, 2] - 10.0
    t90 = first_time(run.time, dz, 0.9 * DEPTH_STEP)
    assert abs(t90 - DEPTH_T90) <= 0.2 * DEPTH_T90, t90
    assert dz.max() <= DEPTH_STEP * 1.02
    pitch = np.degrees(np.abs(run.state[:, 4]))
    assert pitch.max() <= REMUS100_AUTOPILOT.pitch_max_deg + 1.0


def test_never_below_min_speed_on_zero_speed_commands() -> None:
    veh = remus100()
    assert veh.min_speed == REMUS100_AUTOPILOT.min_speed > 0.0
    x0 = veh.model.initial_state(np.array([0.0, 0.0, 5.0]), heading=1.0, speed=CRUISE)
    run = run_vehicle(veh, x0, constant([0.0, 0.0, 0.0]), 60.0, dt=0.05)
    u = run.state[:, 5]
    assert u.min() >= veh.min_speed - 1e-9
    assert u[-1] == pytest.approx(veh.min_speed, rel=1e-3)
    rpm = run.command[:-1, 0]
    assert rpm.min() * REMUS100.speed_per_rpm >= veh.min_speed - 1e-9


@pytest.mark.parametrize(("asked", "expected"), [(1.5, 1.5), (10.0, 2.5), (0.1, 0.5)])
def test_speed_follows_the_rpm_map_within_limits(asked: float, expected: float) -> None:
    veh = remus100()
    x0 = veh.model.initial_state(np.zeros(3), heading=0.0, speed=1.0)
    run = run_vehicle(veh, x0, constant([0.0, asked, 0.0]), 200.0, dt=0.1)
    assert run.state[-1, 5] == pytest.approx(expected, rel=1e-3)
    assert run.state[-1, 8] == pytest.approx(expected / REMUS100.speed_per_rpm, rel=1e-3)
    # The heading turned to the commanded course (east), slowly at low speed
    # (rudder authority ∝ speed).
    assert run.heading[-1] == pytest.approx(math.pi / 2, abs=0.01)


def test_vertical_rate_is_integrated_into_a_depth_setpoint() -> None:
    veh = remus100()
    x0 = veh.model.initial_state(np.array([0.0, 0.0, 10.0]), heading=0.0, speed=2.0)
    rate, t_dive = 0.3, 50.0

    def setpoint(t: float, s: VehicleState) -> Command:
        return Command.from_velocity(t, np.array([2.0, 0.0, rate if t < t_dive else 0.0]))

    run = run_vehicle(veh, x0, setpoint, 120.0, dt=0.05)
    k = int(t_dive / 0.05)
    assert run.position[k, 2] - 10.0 == pytest.approx(rate * t_dive, rel=0.1)
    assert run.velocity[k // 2, 2] == pytest.approx(rate, rel=0.1)
    assert run.position[-1, 2] - 10.0 == pytest.approx(rate * t_dive, rel=0.05)  # then holds


def test_climb_stops_at_the_surface() -> None:
    veh = remus100()
    x0 = veh.model.initial_state(np.array([0.0, 0.0, 3.0]), heading=0.0, speed=2.0)
    run = run_vehicle(veh, x0, constant([2.0, 0.0, -1.0]), 120.0, dt=0.05)
    assert run.position[-1, 2] == pytest.approx(0.0, abs=0.3)
    assert run.position[:, 2].min() > -1.0


def test_cannot_turn_or_dive_without_speed() -> None:
    model = AUVModel()
    x0 = model.initial_state(np.array([0.0, 0.0, 20.0]))
    pilot = FixedInput([0.0, REMUS100.rudder_max, REMUS100.plane_max])
    run = run_vehicle(remus100(), x0, constant([0, 0, 0]), 30.0, autopilot=pilot)
    assert np.abs(run.heading - run.heading[0]).max() < 1e-12
    assert np.abs(run.position - run.position[0]).max() < 1e-12


def test_coasting_slows_down() -> None:
    veh = remus100()
    x0 = veh.model.initial_state(np.zeros(3), heading=0.0, speed=CRUISE)
    run = run_vehicle(veh, x0, constant([0, 0, 0]), 20.0, autopilot=FixedInput([0.0, 0.0, 0.0]))
    u = run.state[:, 5]
    assert np.all(np.diff(u) <= 1e-12)
    assert u[-1] < 0.05 * CRUISE
    assert np.all(u >= 0.0)


def test_current_drifts_the_vehicle_downstream() -> None:
    veh = remus100()
    current = Environment(current=np.array([0.5, -0.2, 0.0]))
    x0 = veh.model.initial_state(np.zeros(3))
    free = run_vehicle(
        veh, x0, constant([0, 0, 0]), 20.0, env=current, autopilot=FixedInput([0] * 3)
    )
    assert free.position[-1] == pytest.approx([10.0, -4.0, 0.0], abs=1e-9)
    # Under way, the ground velocity is the water velocity plus the current.
    x1 = veh.model.initial_state(np.zeros(3), heading=math.pi / 2, speed=1.5)
    run = run_vehicle(veh, x1, constant([0.0, 1.5, 0.0]), 30.0, env=current)
    assert run.velocity[-1] == pytest.approx([0.5, 1.5 - 0.2, 0.0], abs=0.02)


def test_external_force_acts_on_surge() -> None:
    model = AUVModel()
    x0 = model.initial_state(np.zeros(3), heading=0.0, speed=1.0)
    env = Environment(force=np.array([-10.0, 0.0, 0.0]))  # drag of a towed body, astern
    dx0 = model.derivative(0.0, x0, np.array([x0[8], 0.0, 0.0]), CALM)
    dx = model.derivative(0.0, x0, np.array([x0[8], 0.0, 0.0]), env)
    assert dx0[5] == pytest.approx(0.0, abs=1e-12)  # trimmed
    assert dx[5] == pytest.approx(-10.0 / REMUS100.mass)


def test_random_setpoints_stay_finite_and_inside_the_limits() -> None:
    rng = np.random.default_rng(7)
    n = 30
    vel = np.column_stack([rng.uniform(-4, 4, n), rng.uniform(-4, 4, n), rng.uniform(-1.0, 1.0, n)])
    veh = remus100(command_delay=0.2)
    x0 = veh.model.initial_state(np.array([0.0, 0.0, 30.0]), heading=2.0, speed=1.0)

    def setpoint(t: float, s: VehicleState) -> Command:
        return Command.from_velocity(t, vel[min(int(t / 10.0), n - 1)])

    env = Environment(current=np.array([0.3, 0.2, 0.0]))
    run = run_vehicle(veh, x0, setpoint, 300.0, dt=0.1, env=env)
    cmd = run.command[:-1]
    assert np.all(np.isfinite(run.state)) and np.all(np.isfinite(cmd))
    assert cmd[:, 0].min() >= 0.0 and cmd[:, 0].max() <= REMUS100.rpm_max
    assert np.abs(cmd[:, 1]).max() <= REMUS100.rudder_max + 1e-12
    assert np.abs(cmd[:, 2]).max() <= REMUS100.plane_max + 1e-12
    assert np.abs(run.state[:, 9]).max() <= REMUS100.rudder_max + 1e-12
    assert np.abs(run.state[:, 10]).max() <= REMUS100.plane_max + 1e-12
    u = run.state[:, 5]
    assert u.max() <= veh.max_speed + 1e-9
    assert u[int(5.0 / 0.1) :].min() >= veh.min_speed - 1e-9
    assert run.position[:, 2].min() > -1.0  # never flies out of the water


def test_model_contract() -> None:
    model = AUVModel()
    x0 = model.initial_state(np.array([1.0, 2.0, 3.0]), heading=0.4, speed=2.0)
    assert len(model.state_names) == x0.size
    assert all("[" in n and "]" in n for n in model.state_names + model.input_names)
    u = np.array([x0[8], 0.0, 0.0])
    xc, uc = x0.copy(), u.copy()
    dx = model.derivative(0.0, x0, u, CALM)
    assert np.array_equal(x0, xc) and np.array_equal(u, uc)
    assert np.allclose(dx[3:], 0.0, atol=1e-12)  # trimmed straight and level
    obs = model.observe(x0, CALM)
    assert obs.velocity == pytest.approx([2.0 * math.cos(0.4), 2.0 * math.sin(0.4), 0.0])
    # Saturation inside f: an absurd rudder command moves the fin at the limit rate.
    dx = model.derivative(0.0, x0, np.array([9999.0, 3.0, -3.0]), CALM)
    assert dx[9] == pytest.approx(REMUS100.rudder_max / REMUS100.t_fin)
    assert dx[10] == pytest.approx(-REMUS100.plane_max / REMUS100.t_fin)
    assert dx[8] == pytest.approx((REMUS100.rpm_max - x0[8]) / REMUS100.t_rpm)


@pytest.mark.parametrize(
    ("cls", "kwargs", "field"),
    [
        (AUVParams, {"speed_per_rpm": 0.0}, "AUVParams.speed_per_rpm"),
        (AUVParams, {"rudder_max_deg": 120.0}, "AUVParams.rudder_max_deg"),
        (AUVParams, {"nomoto_t": -1.0}, "AUVParams.nomoto_t"),
        (AUVParams, {"pitch_zeta": float("inf")}, "AUVParams.pitch_zeta"),
        (AUVAutopilotGains, {"min_speed": 0.0}, "AUVAutopilotGains.min_speed"),
        (AUVAutopilotGains, {"max_speed": 0.3}, "AUVAutopilotGains.max_speed"),
        (AUVAutopilotGains, {"pitch_max_deg": 95.0}, "AUVAutopilotGains.pitch_max_deg"),
        (AUVAutopilotGains, {"depth_tau": 0.0}, "AUVAutopilotGains.depth_tau"),
    ],
)
def test_bad_params_name_the_field(cls: type, kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        cls(**kwargs)


def test_autopilot_refuses_a_speed_the_model_cannot_reach() -> None:
    with pytest.raises(ValueError, match="max_speed"):
        Remus100Autopilot(AUVParams(rpm_max=1000.0), AUVAutopilotGains(max_speed=2.5))
