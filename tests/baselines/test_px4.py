"""PX4 Follow-Target baseline: α-β-γ estimator, smoothing, orbit profile, closed loop.

The closed-loop tests use a test double for the vehicle: its velocity tracks
the command through a first-order lag (time constant tau_v), explicit Euler,
as in tests/test_follower.py. Every random input is seeded.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexfollow import (
    Command,
    FollowerStatus,
    Formation,
    LeaderMeasurement,
    Limits,
    MeasurementVerdict,
    VehicleState,
)
from flexfollow.baselines.px4 import (
    MAX_TARGET_ACCELERATION,
    ORBIT_TANGENTIAL_ACCELERATION,
    ORBIT_TANGENTIAL_JERK,
    AlphaBetaGammaEstimator,
    OrbitAngleProfile,
    PX4FollowTarget,
    PX4FollowTargetParams,
    alpha_beta_gamma_gains,
    second_order_smoothing,
)
from flexfollow.geometry import wrap_pi
from strategies import formations, limits

S = FollowerStatus
V = MeasurementVerdict
L = Limits(6.0)

Leader = Callable[[float], tuple[np.ndarray, np.ndarray]]


def own(p: list[float] | np.ndarray, v: list[float] | np.ndarray | None = None) -> VehicleState:
    return VehicleState(np.asarray(p, dtype=float), np.zeros(3) if v is None else np.asarray(v))


def straight(v: tuple[float, float, float], p0: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    pv, vv = np.array(p0), np.array(v)
    return lambda t: (pv + vv * t, vv.copy())


def slot(c: PX4FollowTarget, lp: np.ndarray, lv: np.ndarray) -> np.ndarray:
    """Where PX4 should settle: d along course + FA, h above (true leader state)."""
    prm = c.params
    theta = math.atan2(lv[1], lv[0]) + math.radians(prm.follow_angle_deg)
    h = 0.0 if c.planar else prm.height
    z = 0.0 if c.planar else lp[2] - h
    return np.array(
        [lp[0] + prm.distance * math.cos(theta), lp[1] + prm.distance * math.sin(theta), z]
    )


def fly(
    c: PX4FollowTarget,
    leader: Leader,
    p0: list[float],
    duration: float,
    *,
    dt: float = 0.05,
    report_every: int = 2,
    with_velocity: bool = False,
    sigma: float = 0.0,
    tau_v: float = 0.5,
    silent: tuple[float, float] = (math.inf, math.inf),
    seed: int = 0,
    at: Callable[[float, PX4FollowTarget], None] | None = None,
) -> tuple[list[float], list[np.ndarray], list[Command], list[np.ndarray]]:
    """Closed loop; returns times, own positions, commands and true leader positions."""
    rng = np.random.default_rng(seed)
    p, v = np.array(p0, dtype=float), np.zeros(3)
    ts, ps, cmds, lps = [], [], [], []
    for k in range(round(duration / dt)):
        t = k * dt
        if at is not None:
            at(t, c)
        lp, lv = leader(t)
        m = None
        if k % report_every == 0 and not silent[0] <= t < silent[1]:
            noisy = lp + (rng.normal(0.0, sigma, 3) if sigma > 0.0 else 0.0)
            m = LeaderMeasurement(t, noisy, lv if with_velocity else None)
        cmd = c.update(t, own(p, v), m)
        ts.append(t)
        ps.append(p.copy())
        cmds.append(cmd)
        lps.append(lp)
        v = v + dt * (cmd.velocity - v) / tau_v
        p = p + dt * v
    return ts, ps, cmds, lps


# -- the α-β-γ estimator -------------------------------------------------------------------


@pytest.mark.parametrize("rs", [0.0, 0.001, 0.1, 0.5, 0.9, 0.999])
def test_gains_follow_the_formula(rs: float) -> None:
    beta = rs ** (1.0 / 3.0)
    g, h, k = alpha_beta_gamma_gains(rs)
    assert g == pytest.approx(1.0 - beta**3, abs=1e-15)
    assert h == pytest.approx(1.5 * (1.0 - beta) ** 2 * (1.0 + beta), abs=1e-15)
    assert k == pytest.approx(0.5 * (1.0 - beta) ** 3, abs=1e-15)
    assert PX4FollowTargetParams(responsiveness=rs).gains == (g, h, k)


@pytest.mark.parametrize("rs", [0.0, 0.1, 0.5, 0.9])
@pytest.mark.parametrize("dt", [0.05, 0.37, 2.0])
def test_gains_put_all_three_estimator_poles_at_beta(rs: float, dt: float) -> None:
    """Critically damped: the error transition (I − K H) F has a triple eigenvalue β."""
    g, h, k = alpha_beta_gamma_gains(rs)
    f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    gain = np.array([g, h / dt, 2.0 * k / (dt * dt)])
    m = (np.eye(3) - np.outer(gain, [1.0, 0.0, 0.0])) @ f
    beta = rs ** (1.0 / 3.0)
    np.testing.assert_allclose(np.poly(m), np.poly([beta, beta, beta]), atol=1e-12)


def test_gain_limits_at_the_edges_of_rs() -> None:
    assert alpha_beta_gamma_gains(0.0) == (1.0, 1.5, 0.5)  # dead-beat
    near_one = alpha_beta_gamma_gains(1.0 - 1e-9)
    assert all(0.0 < x < 1e-2 for x in near_one)  # β → 1: every gain → 0
    rs = np.linspace(0.0, 0.99, 50)
    gs = np.array([alpha_beta_gamma_gains(float(r)) for r in rs])
    assert np.all(np.diff(gs, axis=0) < 0.0)  # lower RS is more responsive
    with pytest.raises(ValueError, match=r"FLW_TGT_RS.*< 1"):
        alpha_beta_gamma_gains(1.0)
    for bad in (-0.01, 1.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="FLW_TGT_RS"):
            PX4FollowTargetParams(responsiveness=bad)


@pytest.mark.parametrize("rs", [0.0, 0.1, 0.5, 0.9])
def test_estimator_converges_on_a_constant_velocity_track(rs: float) -> None:
    est = AlphaBetaGammaEstimator(rs)
    p0, vel = np.array([10.0, -5.0, -20.0]), np.array([2.0, -1.0, 0.3])
    for k in range(601):  # 10 Hz for 60 s, position-only, started with v̂ = 0
        t = 0.1 * k
        est.fuse(t, tuple(p0 + vel * t))
    t = 60.0
    np.testing.assert_allclose(est.position, p0 + vel * t, atol=1e-6)
    np.testing.assert_allclose(est.velocity, vel, atol=1e-6)
    np.testing.assert_allclose(est.acceleration, 0.0, atol=1e-6)
    p, v, _ = est.predict(t + 1.5)  # prediction to a later control time
    np.testing.assert_allclose(p, p0 + vel * (t + 1.5), atol=1e-5)
    np.testing.assert_allclose(v, vel, atol=1e-6)


def test_estimator_tracks_a_constant_acceleration_without_steady_error() -> None:
    est = AlphaBetaGammaEstimator(0.1)
    acc = np.array([0.5, -0.2, 0.0])
    for k in range(301):
        t = 0.1 * k
        est.fuse(t, tuple(0.5 * acc * t * t))
    np.testing.assert_allclose(est.acceleration, acc, atol=1e-6)
    np.testing.assert_allclose(est.velocity, acc * 30.0, atol=1e-5)


def test_estimator_noise_is_filtered() -> None:
    """σ = 0.5 m positions at 10 Hz: the velocity estimate stays near the truth."""
    rng = np.random.default_rng(3)
    est = AlphaBetaGammaEstimator(0.5)
    vel = np.array([3.0, 1.0, 0.0])
    errs = []
    for k in range(1200):
        t = 0.1 * k
        est.fuse(t, tuple(vel * t + rng.normal(0.0, 0.5, 3)))
        if t > 20.0:
            errs.append(np.linalg.norm(np.subtract(est.velocity, vel)))
    # measured: mean 1.14 m/s at RS = 0.5, 0.07 m/s at RS = 0.9
    assert float(np.mean(errs)) < 2.0
    loose = AlphaBetaGammaEstimator(0.9)
    rng = np.random.default_rng(3)
    errs_loose = []
    for k in range(1200):
        t = 0.1 * k
        loose.fuse(t, tuple(vel * t + rng.normal(0.0, 0.5, 3)))
        if t > 20.0:
            errs_loose.append(np.linalg.norm(np.subtract(loose.velocity, vel)))
    assert float(np.mean(errs_loose)) < 0.5 * float(np.mean(errs))  # higher RS: smoother


def test_estimator_acceleration_is_bounded_and_close_reports_are_skipped() -> None:
    est = AlphaBetaGammaEstimator(0.0)
    est.fuse(0.0, (0.0, 0.0, 0.0))
    est.fuse(0.1, (500.0, 0.0, 0.0))  # a 500 m jump in 0.1 s
    assert math.hypot(*est.acceleration) == pytest.approx(MAX_TARGET_ACCELERATION)
    before = (est.stamp, est.position, est.velocity)
    assert not est.fuse(0.11, (0.0, 0.0, 0.0))  # 10 ms later: within PX4's 20 ms task period
    assert (est.stamp, est.position, est.velocity) == before
    assert est.fusion_skipped == 1
    est.mark_stale()
    assert est.velocity == (0.0, 0.0, 0.0) and est.acceleration == (0.0, 0.0, 0.0)
    assert est.position == before[1]  # position held


# -- second-order smoothing ----------------------------------------------------------------


def _euler_smoothing(p, v, r0, rd0, acc, dt, n=200_000):
    """Reference: the same ODE integrated with tiny semi-implicit Euler steps."""
    p, v = np.array(p, float), np.array(v, float)
    r0, rd0, acc = np.array(r0), np.array(rd0), np.array(acc)
    h = dt / n
    for i in range(n):
        tau = i * h
        r, rd = r0 + rd0 * tau + 0.5 * acc * tau * tau, rd0 + acc * tau
        a = 1.0 * (r - p) + 2.0 * 0.707 * (rd - v)
        v = v + h * a
        p = p + h * v
    return p, v


@pytest.mark.parametrize("dt", [0.1, 2.5])
def test_smoothing_is_the_exact_second_order_response(dt: float) -> None:
    args = ((1.0, -2.0, 0.5), (0.3, 0.0, -0.1), (10.0, 4.0, -3.0), (2.0, -1.0, 0.5))
    acc = (0.4, -0.3, 0.1)
    p, v = second_order_smoothing(*args, acc, dt)
    p_ref, v_ref = _euler_smoothing(*args, acc, dt)
    np.testing.assert_allclose(p, p_ref, atol=2e-4)
    np.testing.assert_allclose(v, v_ref, atol=2e-4)


def test_smoothing_step_response_overshoots_as_zeta_0707() -> None:
    """A stationary target 10 m away: peak overshoot exp(−πζ/√(1−ζ²)) ≈ 4.3 %."""
    p, v = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    xs = []
    for _ in range(400):  # 20 s
        p, v = second_order_smoothing(p, v, (10.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0,) * 3, 0.05)
        xs.append(p[0])
    zeta = 0.707
    expected = 10.0 * (1.0 + math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta)))
    assert max(xs) == pytest.approx(expected, rel=1e-3)
    assert xs[-1] == pytest.approx(10.0, abs=1e-3)


# -- the orbit-angle profile ---------------------------------------------------------------


@pytest.mark.parametrize("distance", [2.0, 8.0, 40.0])
@pytest.mark.parametrize("step_deg", [30.0, 179.0, -120.0])
@pytest.mark.parametrize("dt", [0.02, 0.1])
def test_orbit_profile_respects_jerk_acceleration_and_rate_limits(
    distance: float, step_deg: float, dt: float
) -> None:
    j_max = ORBIT_TANGENTIAL_JERK / distance
    a_max = ORBIT_TANGENTIAL_ACCELERATION / distance
    v_max = 5.0 / distance
    orbit = OrbitAngleProfile(0.3)
    target = 0.3 + math.radians(step_deg)
    thetas, rates, accs = [0.3], [0.0], [0.0]
    for _ in range(round(80.0 / dt)):
        orbit.advance(target, dt, v_max, a_max, j_max)
        thetas.append(orbit.angle)
        rates.append(orbit.rate)
        accs.append(orbit.acceleration)
        assert abs(orbit.jerk) <= j_max * (1.0 + 1e-12)
    acc, rate = np.array(accs), np.array(rates)
    assert np.max(np.abs(acc)) <= a_max * (1.0 + 1e-12)
    assert np.max(np.abs(np.diff(acc))) / dt <= j_max * (1.0 + 1e-9)  # θ⃛ from θ̈
    assert np.max(np.abs(rate)) <= v_max * 1.001
    # θ̈ is the derivative of θ̇ and θ̇ of θ (the states are consistent)
    th = np.unwrap(np.array(thetas))
    assert np.max(np.abs(np.diff(th) / dt - 0.5 * (rate[1:] + rate[:-1]))) < 0.05 * v_max
    assert abs(wrap_pi(orbit.angle - target)) < 1e-6 and abs(orbit.rate) < 1e-6
    # it goes the short way round, monotonically, without overshoot
    travel = (th - th[0]) * math.copysign(1.0, step_deg)
    assert np.all(np.diff(travel) >= -1e-12)
    assert travel.max() <= abs(math.radians(step_deg)) + 1e-9


def _fa_change_run(tau_v: float) -> tuple[PX4FollowTarget, list[float], list[tuple]]:
    """Slot behind a north-bound target, FA 180° → 0° at t = 40 s.

    Returns the controller, the horizontal follower-target distances from
    t = 35 s on, and (θ̇, θ̈, θ⃛) after the change.
    """
    c = PX4FollowTarget(Formation(8.0, 180.0), Limits(8.0), planar=True)
    leader = straight((1.5, 0.0, 0.0))
    orbit: list[tuple[float, float, float]] = []

    def change(t: float, ctrl: PX4FollowTarget) -> None:
        if abs(t - 40.0) < 1e-9:
            ctrl.set_formation(Formation(8.0, 0.0))  # from behind to ahead
        if t >= 40.0:
            orbit.append((ctrl.orbit.rate, ctrl.orbit.acceleration, ctrl.orbit.jerk))

    times, ps, _, lps = fly(
        c, leader, [-8.0, 0.0, 0.0], 80.0, dt=0.02, report_every=5, tau_v=tau_v, at=change
    )
    dists = [
        float(np.hypot(*(p - lp)[:2])) for t, p, lp in zip(times, ps, lps, strict=True) if t >= 35.0
    ]
    return c, dists, orbit


def test_follow_angle_change_travels_around_the_target() -> None:
    """A 180° FA change keeps the follower ≈ d from the target; a straight cut crosses it."""
    c, dists, orbit = _fa_change_run(tau_v=0.3)
    d = 8.0
    # measured: 8.00 m ≤ distance ≤ 8.69 m (perfect velocity tracking: 7.97-8.05 m)
    assert min(dists) > 0.9 * d
    assert max(dists) < 1.15 * d
    assert c.orbit.angle == pytest.approx(0.0, abs=1e-6)  # now ahead of a north-bound target
    j_max, a_max, v_max = 4.0 / d, 2.0 / d, 5.0 / d
    rates, accs, jerks = (np.abs(np.array(x)) for x in zip(*orbit, strict=True))
    assert accs.max() <= a_max * (1.0 + 1e-12) and accs.max() > 0.99 * a_max
    assert jerks.max() <= j_max * (1.0 + 1e-12)
    assert rates.max() <= v_max * 1.001 and rates.max() > 0.99 * v_max

    # the contrast: PX4's set-point law aimed straight at the new slot (no orbit profile)
    p, v = np.array([-8.0 + 1.5 * 35.0, 0.0]), np.array([1.5, 0.0])
    cut = []
    for k in range(round(40.0 / 0.02)):
        t = 35.0 + 0.02 * k
        lp, lv = np.array([1.5 * t, 0.0]), np.array([1.5, 0.0])
        slot_xy = lp + (np.array([-d, 0.0]) if t < 40.0 else np.array([d, 0.0]))
        nu = lv + 0.95 * (slot_xy - p)
        nu *= min(1.0, 8.0 / np.linalg.norm(nu))
        v = v + 0.02 * (nu - v) / 0.3
        p = p + 0.02 * v
        cut.append(float(np.hypot(*(p - lp))))
    assert min(cut) < 0.2 * d  # measured 0.03 m: straight through the target


def test_set_points_and_the_velocity_command_follow_the_px4_formulas() -> None:
    """p_sp = p_f + d[cosθ, sinθ] − h·ẑ, v_sp = v_f + dθ̇[−sinθ, cosθ], ν = v_sp + K(p_sp − p)."""
    c = PX4FollowTarget(Formation(10.0, 180.0, 30.0), Limits(50.0))
    leader = straight((2.0, 0.5, 0.0), (0.0, 0.0, -10.0))

    def change(t: float, ctrl: PX4FollowTarget) -> None:
        if abs(t - 30.0) < 1e-9:
            ctrl.set_formation(Formation(10.0, 60.0, 30.0))

    _, ps, cmds, _ = fly(c, leader, [-10.0, 0.0, -15.0], 33.0, at=change)
    assert c.orbit.rate != 0.0  # mid-manoeuvre
    d, h = c.params.distance, c.params.height
    th, rate = c.orbit.angle, c.orbit.rate
    pf, vf = np.array(c.smoothed_position), np.array(c.smoothed_velocity)
    psp = pf + np.array([d * math.cos(th), d * math.sin(th), -h])
    vsp = vf + d * rate * np.array([-math.sin(th), math.cos(th), 0.0])
    np.testing.assert_allclose(c.position_setpoint, psp, atol=1e-12)
    np.testing.assert_allclose(c.velocity_setpoint, vsp, atol=1e-12)
    gains = np.array([0.95, 0.95, 1.0])  # MPC_XY_P, MPC_XY_P, MPC_Z_P
    np.testing.assert_allclose(cmds[-1].velocity, vsp + gains * (psp - ps[-1]), atol=1e-9)


# -- course, formation mapping, set_formation ---------------------------------------------


def test_formation_maps_to_px4_parameters() -> None:
    c = PX4FollowTarget(Formation(20.0, 270.0, 30.0), L)
    assert c.params.distance == pytest.approx(20.0 * math.cos(math.radians(30.0)))
    assert c.params.height == pytest.approx(10.0)
    assert c.params.follow_angle_deg == pytest.approx(-90.0)  # port
    for psi, fa in [(180.0, 180.0), (-180.0, 180.0), (540.0, 180.0), (0.0, 0.0), (90.0, 90.0)]:
        assert PX4FollowTargetParams().with_formation(Formation(5.0, psi)).follow_angle_deg == fa
    back = c.params.to_formation()
    assert back.distance == pytest.approx(20.0)
    assert back.elevation_deg == pytest.approx(30.0)
    assert back.bearing_deg == pytest.approx(-90.0)
    d = PX4FollowTargetParams()  # upstream defaults
    assert (d.distance, d.height, d.follow_angle_deg) == (8.0, 8.0, 180.0)
    assert (d.max_velocity, d.responsiveness, d.position_gain) == (5.0, 0.1, 0.95)
    c2 = PX4FollowTarget.from_params(d, L)
    assert c2.params.distance == pytest.approx(8.0) and c2.params.height == pytest.approx(8.0)
    assert c2.formation.elevation_deg == pytest.approx(45.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("distance", -1.0),
        ("height", math.nan),
        ("follow_angle_deg", 181.0),
        ("max_velocity", 0.0),
        ("position_gain", -0.1),
        ("timeout", 0.0),
        ("stale_after", 5.0),
    ],
)
def test_params_are_validated_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        PX4FollowTargetParams(**{field: value})  # type: ignore[arg-type]


def test_constructor_type_errors() -> None:
    with pytest.raises(TypeError, match="params"):
        PX4FollowTarget(Formation(8.0, 180.0), L, "fast")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="limits"):
        PX4FollowTarget(Formation(8.0, 180.0), 5.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="formation"):
        PX4FollowTarget(Formation(8.0, 180.0), L).set_formation((8.0, 180.0))  # type: ignore[arg-type]


def test_course_is_updated_only_above_one_metre_per_second() -> None:
    c = PX4FollowTarget(Formation(8.0, 180.0), L, planar=True)
    slow = straight((0.0, 0.6, 0.0))  # east at 0.6 m/s
    fly(c, slow, [0.0, -8.0, 0.0], 30.0, with_velocity=True)
    assert c.course is None
    # the orbit angle has stayed at the follower's initial bearing from the target (west)
    assert c.orbit.angle == pytest.approx(-math.pi / 2.0, abs=1e-9)
    c2 = PX4FollowTarget(Formation(8.0, 180.0), L, planar=True)
    fly(c2, straight((0.0, 1.2, 0.0)), [0.0, -8.0, 0.0], 30.0, with_velocity=True)
    assert c2.course == pytest.approx(math.pi / 2.0, abs=1e-6)
    assert c2.orbit.angle == pytest.approx(-math.pi / 2.0, abs=1e-6)  # behind = west


def test_set_formation_changes_the_parameters_not_the_orbit_state() -> None:
    c = PX4FollowTarget(Formation(8.0, 180.0), L)
    fly(c, straight((2.0, 0.0, 0.0)), [-8.0, 0.0, -8.0], 20.0)
    theta = c.orbit.angle
    c.set_formation(Formation(12.0, 90.0, 0.0))
    assert c.formation == Formation(12.0, 90.0, 0.0)
    assert (c.params.distance, c.params.height, c.params.follow_angle_deg) == (12.0, 0.0, 90.0)
    assert c.orbit.angle == theta  # θ moves on the profile, it does not jump
    own_p = np.array([-8.0 + 40.0, 0.0, -8.0])
    c.update(20.05, own(own_p), None)
    assert abs(wrap_pi(c.orbit.angle - theta)) < 0.01


# -- closed loop, timeout, report handling -------------------------------------------------


@pytest.mark.parametrize(
    ("formation", "planar", "velocity", "with_velocity"),
    [
        pytest.param(Formation(20.0, 180.0, 25.0), False, (2.0, 1.0, -0.1), False, id="3d"),
        pytest.param(Formation(15.0, 120.0), True, (1.5, -1.5, 0.0), True, id="planar"),
    ],
)
def test_closed_loop_converges_to_the_slot_behind_a_constant_velocity_leader(
    formation: Formation,
    planar: bool,
    velocity: tuple[float, float, float],
    with_velocity: bool,
) -> None:
    c = PX4FollowTarget(formation, L, planar=planar)
    leader = straight(velocity, (0.0, 0.0, -10.0))
    ts, ps, cmds, lps = fly(
        c, leader, [-60.0, 80.0, -30.0], 200.0, tau_v=1.0, with_velocity=with_velocity
    )
    n = 2 if planar else 3  # a planar follower's z is not controlled
    errs = [
        np.linalg.norm((p - slot(c, lp, leader(t)[1]))[:n])
        for t, p, lp in zip(ts, ps, lps, strict=True)
    ]
    assert errs[0] > 50.0
    tail = np.array([e for t, e in zip(ts, errs, strict=True) if t >= 150.0])
    # one 0.05 s step of leader motion separates the sampled p from the sampled leader
    assert tail.max() < 0.2
    assert {cmd.status for cmd in cmds[1:]} == {S.TRACKING}
    if planar:
        assert all(cmd.vertical_rate == 0.0 for cmd in cmds)


def test_noisy_reports_converge_near_the_slot() -> None:
    c = PX4FollowTarget(Formation(10.0, 180.0, 30.0), L)
    leader = straight((2.0, 0.0, 0.0), (0.0, 0.0, -10.0))
    ts, ps, _, lps = fly(c, leader, [-30.0, 10.0, -10.0], 200.0, sigma=0.5, seed=7)
    errs = [
        np.linalg.norm(p - slot(c, lp, leader(t)[1])) for t, p, lp in zip(ts, ps, lps, strict=True)
    ]
    tail = np.array([e for t, e in zip(ts, errs, strict=True) if t >= 100.0])
    # measured: mean 1.2 m with σ = 0.5 m at 10 Hz (RS = 0.1 passes much of the noise on)
    assert tail.mean() < 2.0


def test_timeout_lost_zero_and_recovery() -> None:
    c = PX4FollowTarget(Formation(10.0, 180.0), L)
    leader = straight((2.0, 0.0, 0.0))
    ts, ps, cmds, lps = fly(c, leader, [-10.0, 0.0, -8.0], 70.0, silent=(20.0, 35.0))
    last = 19.9  # newest report before the silence
    for t, cmd in zip(ts, cmds, strict=True):
        age = t - last
        if 20.0 <= t < 35.0:
            if age <= 1.0 + 1e-9:
                assert cmd.status is S.TRACKING
            elif age <= 3.0 + 1e-9:
                assert cmd.status is S.PREDICTING
                assert np.linalg.norm(cmd.velocity) > 0.5  # still following the prediction
            elif age > 3.0 + 1e-6:
                assert cmd.status is S.LOST
                assert np.all(cmd.velocity == 0.0)
    lost = [cmd for t, cmd in zip(ts, cmds, strict=True) if 23.1 < t < 35.0]
    assert lost and all(cmd.status is S.LOST for cmd in lost)
    assert c.counts[V.INITIALISED] == 2  # the first report, and the one after the gap
    assert cmds[ts.index(35.0)].status is S.TRACKING
    errs = [
        np.linalg.norm(p - slot(c, lp, leader(t)[1])) for t, p, lp in zip(ts, ps, lps, strict=True)
    ]
    assert max(e for t, e in zip(ts, errs, strict=True) if t >= 60.0) < 0.3


def test_no_data_is_lost_and_stale_estimate_is_held() -> None:
    c = PX4FollowTarget(Formation(10.0, 180.0), L)
    cmd = c.update(0.0, own([1.0, 2.0, 3.0]), None)
    assert cmd.status is S.LOST and np.all(cmd.velocity == 0.0)
    c.update(1.0, own([0.0, 0.0, 0.0]), LeaderMeasurement(1.0, [5.0, 0.0, 0.0], [2.0, 0.0, 0.0]))
    cmd = c.update(4.5, own([0.0, 0.0, 0.0]), None)
    assert cmd.status is S.LOST and np.all(cmd.velocity == 0.0)
    assert c.estimator.velocity == (0.0, 0.0, 0.0)
    assert c.estimator.position == (5.0, 0.0, 0.0)


def test_out_of_order_duplicate_nan_and_huge_reports_are_ignored_and_counted() -> None:
    c = PX4FollowTarget(Formation(10.0, 180.0), L)
    o = own([-10.0, 0.0, 0.0])
    c.update(0.0, o, LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    c.update(1.0, o, LeaderMeasurement(1.0, [1.0, 0.0, 0.0]))
    state = (c.estimator.stamp, c.estimator.position, c.estimator.velocity)
    junk = [
        LeaderMeasurement(0.5, [99.0, 0.0, 0.0]),  # out of order
        LeaderMeasurement(1.0, [99.0, 0.0, 0.0]),  # duplicate stamp
        LeaderMeasurement(1.1, [math.nan, 0.0, 0.0]),
        LeaderMeasurement(1.1, [0.0, 0.0, 0.0], [math.inf, 0.0, 0.0]),
        LeaderMeasurement(1.1, [2e9, 0.0, 0.0]),  # beyond what the filter can carry
        LeaderMeasurement(1e9, [0.0, 0.0, 0.0]),  # far future
    ]
    cmd = c.update(1.1, o, junk)
    assert (c.estimator.stamp, c.estimator.position, c.estimator.velocity) == state
    counts = c.counts
    assert counts[V.OUT_OF_ORDER] == 1
    assert counts[V.DUPLICATE] == 1
    assert counts[V.NON_FINITE] == 3
    assert counts[V.OUTLIER] == 1
    assert counts[V.ACCEPTED] == 1 and counts[V.INITIALISED] == 1
    assert cmd.status is S.TRACKING


def test_time_must_not_decrease() -> None:
    c = PX4FollowTarget(Formation(10.0, 180.0), L)
    c.update(5.0, own([0.0, 0.0, 0.0]), None)
    with pytest.raises(ValueError, match=r"PX4FollowTarget\.update: t must not decrease"):
        c.update(4.0, own([0.0, 0.0, 0.0]), None)


# -- robustness ------------------------------------------------------------------------------

_any = st.floats(allow_nan=True, allow_infinity=True)
_finite = st.floats(allow_nan=False, allow_infinity=False)
_coord = st.one_of(st.floats(-1e3, 1e3), st.sampled_from([1e6, -1e9, 1e15, 1e308]), _finite, _any)


@st.composite
def _report(draw: st.DrawFn, t: float) -> LeaderMeasurement:
    stamp = draw(st.one_of(st.floats(-5.0, 0.5).map(lambda d: t + d), st.just(t), _any))
    vel = draw(st.one_of(st.none(), st.lists(_coord, min_size=3, max_size=3)))
    heading = draw(st.one_of(st.none(), _any))
    return LeaderMeasurement(stamp, [draw(_coord) for _ in range(3)], vel, heading=heading)


@st.composite
def _episode(draw: st.DrawFn) -> list[tuple[float, VehicleState, object]]:
    t = draw(st.floats(-1e3, 1e3))
    steps = []
    for _ in range(draw(st.integers(1, 25))):
        t += draw(st.sampled_from([0.0, 0.02, 0.1, 1.0, 3.5, 40.0]))
        c = st.one_of(st.floats(-1e3, 1e3), _finite)
        o = VehicleState(
            np.array([draw(c) for _ in range(3)]), np.array([draw(c) for _ in range(3)])
        )
        n = draw(st.integers(0, 3))
        leader = None if n == 0 else [draw(_report(t)) for _ in range(n)]
        steps.append((t, o, leader))
    return steps


@given(_episode(), formations(), limits(), st.booleans(), st.floats(0.0, 0.99))
def test_hostile_inputs_never_give_nan_or_exceed_u_max(
    episode: list[tuple[float, VehicleState, object]],
    formation: Formation,
    limit: Limits,
    planar: bool,
    rs: float,
) -> None:
    c = PX4FollowTarget(formation, limit, PX4FollowTargetParams(responsiveness=rs), planar=planar)
    for t, o, leader in episode:
        cmd = c.update(t, o, leader)  # type: ignore[arg-type]
        assert cmd.t == t
        assert np.all(np.isfinite(cmd.velocity))
        assert math.isfinite(cmd.course) and 0.0 <= cmd.course < 2.0 * math.pi
        assert math.hypot(*cmd.velocity) <= limit.u_max * (1.0 + 1e-12)
        if planar:
            assert cmd.vertical_rate == 0.0
    assert c.non_finite_commands == 0
