"""The slot profile's elements one by one, the paper profile's invariance, and
the physical ranges on the law's inputs (docs/guidance-law.md §8).

Every random run is seeded; the bounds name the figure measured at writing.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from flexfollow import (
    EstimatorConfig,
    Follower,
    Formation,
    Gains,
    LeaderEstimator,
    LeaderMeasurement,
    Limits,
    MeasurementVerdict,
    Repulsion,
    VehicleState,
    guidance,
)
from flexfollow.parameters import IntegralAction, LookAhead, VehicleResponse
from flexfollow.registry import VEHICLES
from flexfollow.state import Command
from flexfollow.vehicles.multirotor import IRIS, PX4_GAINS, MultirotorVelocityAutopilot

V = MeasurementVerdict
F, G, L = Formation(20.0, 270.0), Gains.paper(), Limits(8.0)


# -- the turn-rate estimate (G21) -------------------------------------------------


def _circle(t: float, u: float = 3.0, rho: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    a = u / rho * t
    p = np.array([rho * math.sin(a), rho * (1.0 - math.cos(a)), 0.0])
    return p, np.array([u * math.cos(a), u * math.sin(a), 0.0])


def test_turn_rate_is_zero_on_a_straight_leg_and_tracks_a_turn() -> None:
    # Exact data on a straight leg: exactly zero.
    est = LeaderEstimator()
    for k in range(400):
        t = 0.05 * k
        est.add(LeaderMeasurement(t, [3.0 * t, 0.0, 0.0], [3.0, 0.0, 0.0]))
        assert est.turn_rate == 0.0
    # Noisy velocity (σ 0.05 m/s reported, 20 Hz, 3 m/s): zero mean, within its own σ.
    rng = np.random.default_rng(5)
    est = LeaderEstimator()
    rates, stds = [], []
    for k in range(2400):
        t = 0.05 * k
        v = np.array([3.0, 0.0, 0.0]) + rng.normal(0.0, 0.05, 3)
        est.add(LeaderMeasurement(t, np.array([3.0 * t, 0.0, 0.0]), v, velocity_std=0.05))
        e = est.predict(t)
        if t > 30.0 and e is not None:
            rates.append(e.turn_rate)
            stds.append(e.turn_rate_std)
    rates_a = np.array(rates)
    assert abs(rates_a.mean()) < 2e-3  # measured 1e-4 rad/s
    assert rates_a.std() < 1.5 * np.mean(stds)  # consistent: measured 0.010 vs σ 0.012
    # A 0.03 rad/s starboard turn, exact data: within 10 % after 5 s.
    est = LeaderEstimator()
    errs = []
    for k in range(1200):
        t = 0.05 * k
        p, v = _circle(t)
        est.add(LeaderMeasurement(t, p, v))
        if t >= 5.0:
            errs.append(abs(est.turn_rate - 0.03))
    assert max(errs) < 0.003


def test_turn_model_predicts_along_the_arc() -> None:
    plain, arc = LeaderEstimator(), LeaderEstimator(EstimatorConfig(turn_model=True))
    for k in range(400):
        t = 0.05 * k
        p, v = _circle(t)
        plain.add(LeaderMeasurement(t, p, v))
        arc.add(LeaderMeasurement(t, p, v))
    truth, _ = _circle(19.95 + 3.0)
    e_plain, e_arc = plain.predict(22.95), arc.predict(22.95)
    assert e_plain is not None and e_arc is not None
    err_plain = float(np.linalg.norm(e_plain.position - truth))
    err_arc = float(np.linalg.norm(e_arc.position - truth))
    assert err_arc < 0.02 < 0.3 < err_plain  # measured 0.002 m and 0.40 m after 3 s


# -- recorded tracks (track_jumps) ------------------------------------------------


def test_a_track_corner_is_fused_not_fought() -> None:
    """A piecewise-linear replay: the velocity turns 90° at a fix, the position agrees."""
    cfg = dict(track_jumps=True)
    est = LeaderEstimator(EstimatorConfig(**cfg))  # type: ignore[arg-type]
    old = LeaderEstimator()
    for e in (est, old):
        for k in range(20):
            t = 0.1 * k
            e.add(LeaderMeasurement(t, [5.0 * t, 0.0, 0.0], [5.0, 0.0, 0.0]))
    corner = [
        LeaderMeasurement(2.0 + 0.1 * k, [10.0, 0.5 * k, 0.0], [0.0, 5.0, 0.0]) for k in range(8)
    ]
    new_verdicts = [est.add(m) for m in corner]
    old_verdicts = [old.add(m) for m in corner]
    assert all(v is V.ACCEPTED for v in new_verdicts)
    assert V.OUTLIER in old_verdicts  # the constant-velocity gate fights the corner
    e = est.predict(2.7)
    assert e is not None and np.allclose(e.velocity, [0.0, 5.0, 0.0], atol=0.1)


def test_sparse_position_fixes_restart_with_the_chord_velocity() -> None:
    est = LeaderEstimator(EstimatorConfig(track_jumps=True))
    assert est.add(LeaderMeasurement(0.0, [0.0, 0.0, 0.0])) is V.INITIALISED
    assert est.add(LeaderMeasurement(120.0, [600.0, 0.0, 0.0])) is V.INITIALISED  # 2 min gap
    e = est.predict(120.0)
    assert e is not None and np.allclose(e.velocity, [5.0, 0.0, 0.0])
    plain = LeaderEstimator()
    plain.add(LeaderMeasurement(0.0, [0.0, 0.0, 0.0]))
    plain.add(LeaderMeasurement(120.0, [600.0, 0.0, 0.0]))
    e = plain.predict(120.0)
    assert e is not None and np.allclose(e.velocity, 0.0)  # the old behaviour: no motion


# -- look-ahead and feed-forward ------------------------------------------------


def test_slot_lookahead_is_the_papers_when_the_leader_does_not_turn() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        rf, rl = rng.uniform(-100, 100, 3), rng.uniform(-100, 100, 3)
        vl = rng.normal(0.0, 3.0, 3)
        a = guidance(rf, rl, vl, F, G, L)
        b = guidance(rf, rl, vl, F, G, L, lookahead=LookAhead.SLOT, turn_rate=0.0)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        np.testing.assert_array_equal(a.follow_point, b.follow_point)


def test_at_the_slot_in_a_turn_the_command_is_the_slot_velocity() -> None:
    p, v = _circle(0.0)
    w = 0.03
    g0 = guidance([0.0, 0.0, 0.0], p, v, F, G, L, planar=True)
    e = g0.equilibrium
    g = guidance(e, p, v, F, G, L, planar=True, lookahead="slot", turn_rate=w)
    d = g.formation_vector
    v_e = v + w * np.array([-d[1], d[0], 0.0])
    np.testing.assert_allclose(g.slot_velocity, v_e, atol=1e-12)
    np.testing.assert_allclose(g.velocity, v_e, atol=1e-12)


def test_paper_profile_ignores_every_slot_element() -> None:
    paper = Follower(F, G, L, planar=True, profile="paper")
    assert paper.lookahead is LookAhead.LEADER and paper.integral is None
    assert paper.lead_time == 0.0 and not paper.acceleration_feedforward
    for k in range(400):
        t = 0.05 * k
        p, v = _circle(t)
        cmd = paper.update(
            t, VehicleState(p + np.array([0.0, -20.0, 0.0]), v), LeaderMeasurement(t, p, v)
        )
        assert cmd.acceleration is None


def test_slot_profile_command_carries_the_turn_acceleration() -> None:
    slot = Follower(F, G, L, planar=True)
    cmd = None
    for k in range(400):
        t = 0.05 * k
        p, v = _circle(t)
        cmd = slot.update(
            t, VehicleState(p + np.array([0.0, -20.0, 0.0]), v), LeaderMeasurement(t, p, v)
        )
    assert cmd is not None and cmd.acceleration is not None
    w = 0.03
    expected = w * np.array([-cmd.velocity[1], cmd.velocity[0], 0.0])
    np.testing.assert_allclose(cmd.acceleration, expected, atol=2e-3)


def test_lead_turns_the_set_point_ahead_in_a_turn_only() -> None:
    resp = VehicleResponse(1.0, 0.5, 8.0, course_time_constant=4.0)
    assert resp.lead_time == 4.5
    # the lead alone: without the safety layer, whose defaults also follow the response
    led = Follower(F, G, L, planar=True, response=resp, safety=False)
    plain = Follower(F, G, L, planar=True, safety=False)
    assert led.lead_time == 4.5 and plain.lead_time == 0.0
    own = VehicleState(np.array([0.0, -20.0, 0.0]), np.array([3.0, 0.0, 0.0]))
    for k in range(400):  # straight: no lead at all
        t = 0.05 * k
        m = LeaderMeasurement(t, np.array([3.0 * t, 0.0, 0.0]), np.array([3.0, 0.0, 0.0]))
        a, b = led.update(t, own, m), plain.update(t, own, m)
        np.testing.assert_array_equal(a.velocity, b.velocity)
    led.reset()
    plain.reset()
    for k in range(1200):  # a steady 0.03 rad/s turn
        t = 0.05 * k
        p, v = _circle(t)
        own = VehicleState(p + np.array([0.0, -20.0, 0.0]), v)
        a, b = (
            led.update(t, own, LeaderMeasurement(t, p, v)),
            plain.update(t, own, LeaderMeasurement(t, p, v)),
        )
    turn = math.remainder(a.course - b.course, 2 * math.pi)
    # ω̄ T_lead = 0.03 · 4.5 = 0.135 rad once ω̄ has settled.
    assert turn == pytest.approx(0.135, abs=0.005)
    assert np.linalg.norm(a.velocity) == pytest.approx(np.linalg.norm(b.velocity))


# -- integral action (G16) ------------------------------------------------------


def test_integral_removes_a_steady_velocity_disturbance_and_resets_on_a_new_reference() -> None:
    """Kinematic follower that drifts at 0.5 m/s across a straight track."""
    drift = np.array([0.0, 0.5, 0.0])

    def run(follower: Follower, t_end: float) -> np.ndarray:
        rf = np.array([0.0, -20.0, 0.0])
        out = []
        for k in range(int(t_end / 0.05)):
            t = 0.05 * k
            p, v = np.array([3.0 * t, 0.0, 0.0]), np.array([3.0, 0.0, 0.0])
            cmd = follower.update(t, VehicleState(rf, v), LeaderMeasurement(t, p, v))
            rf = rf + (cmd.velocity + drift) * 0.05
            out.append(np.linalg.norm(cmd.guidance.error) if cmd.guidance else np.nan)
        return np.array(out)

    # the integral alone: without it the drift pushes the follower to 8.3 m from
    # the leader, inside R_go, where the safety layer's go-around would take over
    with_i = run(Follower(F, G, L, planar=True, safety=False), 600.0)
    without = run(Follower(F, G, L, planar=True, integral=False, safety=False), 600.0)
    # A3: l⊥ ≈ K⊥ w = (70 / 3) · 0.5 = 11.7 m without; measured 0.00 m with.
    assert without[-200:].mean() > 8.0
    assert with_i[-200:].max() < 0.05
    f = Follower(F, G, L, planar=True, integral=IntegralAction(time_factor=2.0))
    run(f, 600.0)
    assert any(c != 0.0 for c in f._c)
    f.set_formation(Formation(30.0, 270.0))
    assert f._c == [0.0, 0.0, 0.0]


def test_integral_runs_inside_the_tolerance_band_despite_report_noise() -> None:
    """A follower held 0.5 m outboard of its slot (inside ε_f = 1 m) beside a
    leader whose reports carry the benchmark's noise (0.3 m, 0.05 m/s at 10 Hz):
    the integrator must build up against the offset. The rate-of-change test
    used to block it there (it measured only the noise)."""
    rng = np.random.default_rng(7)
    f = Follower(F, G, L, planar=True, safety=False)
    u = 3.0
    k_perp = (G.k0 + G.kl) / u  # K_⊥ = Δ_E / U
    d = np.array([0.0, -F.distance, 0.0])  # Ψ = 270°: the slot is to port
    offset = np.array([0.0, -0.5, 0.0])  # 0.5 m further to port
    dt = 0.1
    for k in range(int(4.0 * k_perp / dt)):
        t = dt * k
        p, v = np.array([u * t, 0.0, 0.0]), np.array([u, 0.0, 0.0])
        noise_p = rng.normal(0.0, 0.3, 3) * [1.0, 1.0, 0.0]
        noise_v = rng.normal(0.0, 0.05, 3) * [1.0, 1.0, 0.0]
        m = LeaderMeasurement(t, p + noise_p, v + noise_v, position_std=0.3, velocity_std=0.05)
        f.update(t, VehicleState(p + d + offset, v), m)
    # ċ = l_⊥/(n K_⊥) with l_⊥ = +0.5 m east for 3 K_⊥ after the first K_⊥ of hold:
    # c_⊥ = 0.5 · 3/n if it integrates all the time (0.375 m with n = 4).
    expected = 0.5 * 3.0 / IntegralAction().time_factor
    assert f._c[1] > 0.8 * expected  # measured 0.42 m; with the old rate test 0.23 m


def _heading_swing_after_slot_moves_astern(**kw: Any) -> tuple[float, float]:
    """An Otter 45 m on the port bow (300°) of an Otter leader going north at
    1.5 m/s is told at t = 120 s to take 30 m on the port quarter (240°), ~37 m
    astern. Returns (largest heading deviation from north after the change [deg],
    RMS error over the 100 s after it [m])."""
    from flexfollow.metrics import error_norm
    from flexfollow.sim.leaders import WaypointRoute
    from flexfollow.sim.world import Body, FormationChange, World
    from flexfollow.vehicles.usv import otter

    fv = otter(command_delay=0.5)
    f = Follower.for_vehicle(Formation(45.0, 300.0), Limits(3.0), fv, **kw)
    route = WaypointRoute(np.array([[0.0, 0.0], [5000.0, 0.0]]), 1.5, 25.0, 10.0)
    start = np.array([22.5, -39.0, 0.0])
    w = World(
        [
            Body("leader", otter(), route, speed=1.5),
            Body("follower", fv, f, position=start, speed=1.5, leader="leader",
                 schedule=(FormationChange(Formation(30.0, 240.0), time=120.0),)),
        ],
        dt=0.05,
    )  # fmt: skip
    r = w.run(220.0)
    after = r.time >= 120.0
    dev = np.degrees(np.abs(np.angle(np.exp(1j * r["follower"].heading[after]))))
    e = error_norm(r, "follower", leader="leader", horizontal=True)[after]
    return float(dev.max()), float(np.sqrt(np.nanmean(e**2)))


def test_a_slow_turner_ahead_of_its_slot_drops_back_instead_of_turning_round() -> None:
    """(G24) The Otter (τ_χ = 6.8 s) ~37 m ahead of its new slot: dropping back at
    the leader's 1.5 m/s takes ~25 s, turning round twice ~41 s plus the run."""
    swing, rms = _heading_swing_after_slot_moves_astern()
    swing_off, rms_off = _heading_swing_after_slot_moves_astern(drop_back=False)
    # measured: 180° and 15.8 m without, 71° and 15.2 m with (the course stays
    # within 60° of the leader's, DROP_BACK_COURSE)
    assert swing_off > 150.0  # without: it turns round and races back
    assert swing < 75.0  # with: it slows and lets the leader pass
    assert rms < 0.98 * rms_off


def test_drop_back_never_waits_on_the_leaders_track() -> None:
    """(G24) only off the leader's track by R_go: ahead of the bow the follower
    must not slow down in the leader's path."""
    from flexfollow.guidance import guidance
    from flexfollow.vehicles.usv import otter

    form = Formation(30.0, 240.0)
    f = Follower.for_vehicle(form, Limits(3.0), otter(command_delay=0.5))
    v = np.array([1.5, 0.0, 0.0])
    f.update(0.0, VehicleState([40.0, -30.0, 0.0], v), LeaderMeasurement(0.0, np.zeros(3), v))
    est = f.estimator.predict(0.0)
    assert est is not None
    nu = np.array([-1.0, -0.5, 0.0])  # against the leader's course
    for own, changed in (([40.0, -30.0, 0.0], True), ([40.0, -2.0, 0.0], False)):
        p = np.array(own)
        g = guidance(p, est.position, est.velocity, form, f.gains, f.limits, planar=True)
        out = f._drop_back(nu, g, p, est, form)
        assert (out is not nu) == changed, own
        if changed:  # no component against t̂, course within 60° of it
            assert out[0] > 0.0
            assert abs(math.degrees(math.atan2(out[1], out[0]))) <= 60.0 + 1e-9


def test_integral_action_refuses_bad_values_naming_the_field() -> None:
    for field, value in (("time_factor", 0.5), ("gate", 0.0), ("limit", -1.0)):
        with pytest.raises(ValueError, match=rf"IntegralAction\.{field}"):
            IntegralAction(**{field: value})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="integral"):
        Follower(F, G, L, integral="yes")  # type: ignore[arg-type]


# -- the PX4-like autopilot takes the acceleration (PX4 OFFBOARD) --------------------


def test_multirotor_adds_the_acceleration_feed_forward() -> None:
    state = VehicleState(np.zeros(3), np.array([5.0, 0.0, 0.0]))
    v = np.array([5.0, 0.0, 0.0])
    plain = MultirotorVelocityAutopilot(IRIS, PX4_GAINS).command(
        0.0, 0.05, state, Command.from_velocity(0.0, v)
    )
    ff = MultirotorVelocityAutopilot(IRIS, PX4_GAINS).command(
        0.0, 0.05, state, Command.from_velocity(0.0, v, acceleration=np.array([0.0, 1.5, 0.0]))
    )
    assert plain[1] == pytest.approx(0.0, abs=1e-12)
    assert ff[1] == pytest.approx(1.5)


# -- physical ranges (the library half of issue "validate means run") ------------------


def test_tiny_ks_is_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match=r"Gains\.ks must be ≥ 0\.001 m .*underflows"):
        Gains(k0=1.0, kl=1.0, kp=1.0, ks=1e-200)
    Gains(k0=1.0, kl=1.0, kp=1.0, ks=1e-3)  # the edge is accepted


def test_tiny_repulsion_radius_is_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match=r"Repulsion\.radius must be ≥ 0\.001 m"):
        Repulsion(10.0, "bounded", 1e-200)
    with pytest.raises(ValueError, match=r"Repulsion\.radius must be ≥ 0\.001 m"):
        Repulsion(10.0, "paper", 1e-200)


@pytest.mark.parametrize("build", [
    lambda: Formation(1e308, 0.0),
    lambda: Gains(1e308, 0.0, 1.0, 1.0),
    lambda: Gains(1.0, 1.0, 1.0, 1e300),
    lambda: Limits(1e300),
])  # fmt: skip
def test_absurd_sizes_are_refused(build) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="must be ≤"):
        build()


def test_coordinates_near_the_float_limit_are_refused_not_nan() -> None:
    for where, args in (
        ("follower_position", ([1e308, 0, 0], [0, 0, 0], [1, 0, 0])),
        ("leader_position", ([0, 0, 0], [-1e308, 0, 0], [1, 0, 0])),
        ("leader_velocity", ([0, 0, 0], [0, 0, 0], [1e300, 0, 0])),
    ):
        with pytest.raises(ValueError, match=rf"{where} must lie within"):
            guidance(*args, F, G, L)
        batched = tuple(np.array([a, a]) for a in args)
        with pytest.raises(ValueError, match=rf"{where} must lie within"):
            guidance(*batched, F, G, L)
    # The largest accepted coordinates give a finite command.
    g = guidance([1e9, -1e9, 0.0], [-1e9, 1e9, 0.0], [1e5, 0.0, 0.0], F, G, L)
    assert np.all(np.isfinite(g.velocity)) and np.linalg.norm(g.velocity) <= L.u_max + 1e-9


def test_batched_leader_heading_of_the_wrong_length_names_the_field() -> None:
    rf = np.zeros((3, 3))
    rl = np.ones((3, 3))
    with pytest.raises(ValueError, match=r"leader_heading must be a scalar or have shape \(3,\)"):
        guidance(rf, rl, np.zeros((3, 3)), F, G, L, leader_heading=np.zeros(2))
    with pytest.raises(ValueError, match=r"turn_rate must be a scalar or have shape \(3,\)"):
        guidance(rf, rl, np.zeros((3, 3)), F, G, L, turn_rate=np.zeros(4))
    guidance(rf, rl, np.zeros((3, 3)), F, G, L, leader_heading=np.zeros(3))  # the right length


def test_the_follower_never_divides_by_a_tiny_ks() -> None:
    """Formerly Gains(ks=1e-200) passed and Follower.update raised ZeroDivisionError."""
    f = Follower(F, Gains(50.0, 20.0, 1.0, 1e-3), L, planar=True)
    for k in range(50):
        t = 0.05 * k
        p, v = np.array([3.0 * t, 0.0, 0.0]), np.array([3.0, 0.0, 0.0])
        cmd = f.update(
            t, VehicleState(p + np.array([0.0, -20.0, 0.0]), v), LeaderMeasurement(t, p, v)
        )
        assert np.all(np.isfinite(cmd.velocity))


# -- stopped-leader hysteresis (G23) ------------------------------------------------


def _abrupt_stop(follower: Follower) -> list[Command]:
    """A leader at 5 m/s north stops at t = 10 s; its reported velocity then
    overshoots to 0.4 m/s *south* for 1 s (a filter's ringing), reads 0 until
    t = 15 s, and reverses from 5 m/s north to 0.4 south in one report at 20 s,
    for 2 s (shorter than the creep release), then reads 0."""
    cmds = []
    for k in range(600):
        t = 0.05 * k
        if t < 10.0:
            p, v = np.array([5.0 * t, 0.0, 0.0]), np.array([5.0, 0.0, 0.0])
        elif t < 15.0:
            p = np.array([50.0, 0.0, 0.0])
            v = np.array([-0.4, 0.0, 0.0]) if t < 11.0 else np.zeros(3)
        else:
            p = np.array([50.0 + 5.0 * (t - 15.0) if t < 20.0 else 75.0, 0.0, 0.0])
            v = np.array([5.0 if t < 20.0 else (-0.4 if t < 22.0 else 0.0), 0.0, 0.0])
        own = VehicleState(p + np.array([0.0, -20.0, 0.0]), np.zeros(3))
        cmds.append(follower.update(t, own, LeaderMeasurement(t, p, v)))
    return cmds


def test_a_stopped_leader_keeps_its_course_through_a_velocity_overshoot() -> None:
    slot = Follower(F, G, L, planar=True, safety=False)
    assert slot.restart_speed == 2.0 * slot.stopped_speed
    dirs = [c.guidance.leader_direction for c in _abrupt_stop(slot) if c.guidance is not None]
    # the course stays north throughout: the overshoot (0.4 < v_hi = 0.6 m/s) is ignored
    assert min(float(d[0]) for d in dirs) > 0.99
    # without the hysteresis (the paper's rule, v_hi = v_lo) the formation swings round
    plain = Follower(F, G, L, planar=True, safety=False, restart_speed=slot.stopped_speed)
    flipped = [c.guidance.leader_direction for c in _abrupt_stop(plain) if c.guidance is not None]
    assert min(float(d[0]) for d in flipped) < -0.9


def test_a_restarting_leader_is_followed_once_above_the_restart_speed() -> None:
    slot = Follower(F, G, L, planar=True, safety=False)
    own = VehicleState(np.array([0.0, -20.0, 0.0]), np.zeros(3))
    for k in range(200):  # moving north, then stopped
        t = 0.05 * k
        v = np.array([5.0, 0.0, 0.0]) if t < 5.0 else np.zeros(3)
        slot.update(t, own, LeaderMeasurement(t, np.zeros(3), v))
    cmd = None
    for k in range(200, 400):  # restarts east at 1 m/s (> v_hi): the course follows
        t = 0.05 * k
        cmd = slot.update(t, own, LeaderMeasurement(t, np.zeros(3), np.array([0.0, 1.0, 0.0])))
    assert cmd is not None and cmd.guidance is not None
    assert float(cmd.guidance.leader_direction[1]) > 0.99


def test_a_leader_that_sets_off_slowly_is_followed_after_the_creep_release() -> None:
    from flexfollow.follower import CREEP_RELEASE

    slot = Follower(F, G, L, planar=True, safety=False)
    own = VehicleState(np.array([0.0, -20.0, 0.0]), np.zeros(3))
    for k in range(200):  # north, then stopped
        t = 0.05 * k
        v = np.array([5.0, 0.0, 0.0]) if t < 5.0 else np.zeros(3)
        slot.update(t, own, LeaderMeasurement(t, np.zeros(3), v))
    east = []
    for k in range(200, 600):  # sets off east at 0.4 m/s (between v_lo and v_hi)
        t = 0.05 * k
        p = np.array([0.0, 0.4 * (t - 10.0), 0.0])
        cmd = slot.update(t, own, LeaderMeasurement(t, p, np.array([0.0, 0.4, 0.0])))
        assert cmd.guidance is not None
        east.append((t - 10.0, float(cmd.guidance.leader_direction[1])))
    assert all(d < 0.1 for s, d in east if s < CREEP_RELEASE - 0.1)  # still held north
    assert all(d > 0.99 for s, d in east if s > CREEP_RELEASE + 0.1)  # then followed


def test_restart_speed_below_the_stopped_speed_is_refused() -> None:
    with pytest.raises(ValueError, match="restart_speed"):
        Follower(F, G, L, restart_speed=0.1)
    paper = Follower(F, G, L, profile="paper")
    assert paper.restart_speed == paper.stopped_speed


def test_a_stopped_leader_that_reports_its_heading_is_held_by_it() -> None:
    slot = Follower(F, G, L, planar=True, safety=False)
    own = VehicleState(np.array([0.0, -20.0, 0.0]), np.zeros(3))
    cmd = None
    for k in range(400):  # north at 5 m/s, stops at t = 10 s; heading reported 10°
        t = 0.05 * k
        v = np.array([5.0, 0.0, 0.0]) if t < 10.0 else np.zeros(3)
        m = LeaderMeasurement(t, np.zeros(3), v, heading=math.radians(10.0))
        cmd = slot.update(t, own, m)
    assert cmd is not None and cmd.guidance is not None
    d = cmd.guidance.leader_direction
    assert math.degrees(math.atan2(float(d[1]), float(d[0]))) == pytest.approx(10.0)


def test_held_lookahead_counts_only_motion_along_the_held_course() -> None:
    # held t̂ north, the leader creeping 0.2 m/s south: no look-ahead when pursuing
    args = (np.array([-25.0, -20.0, 0.0]), np.zeros(3), np.array([-0.2, 0.0, 0.0]), F, G, L)
    kw = {"last_direction": [1.0, 0.0, 0.0], "hold_direction": True}
    g = guidance(*args, **kw)
    assert g.lookahead == 0.0
    assert float(g.leader_direction[0]) == 1.0
    # a follower that steers its heading keeps Δ |v_l| / v_lo (its bow stays along t̂)
    nominal = G.k0 + G.kl * math.exp(-((25.0 / G.kl) ** 2))  # (G5) at |l| = 25 m
    keep = guidance(*args, **kw, hold_pursuit=False)
    assert keep.lookahead == pytest.approx(nominal * 0.2 / 0.3, rel=1e-9)
    # creeping forward along t̂ at half v_lo: half the look-ahead either way
    fwd = guidance(args[0], args[1], np.array([0.15, 0.0, 0.0]), F, G, L, **kw)
    assert fwd.lookahead == pytest.approx(0.5 * nominal, rel=1e-9)


# -- crab compensation (G25) ------------------------------------------------------------


def _crab_follower(**kw: Any) -> Follower:
    heading_steered = VehicleResponse(1.0, 0.5, 3.0, course_time_constant=5.0, steers_heading=True)
    kw.setdefault("response", heading_steered)
    gains = Gains.for_vehicle(kw["response"])
    return Follower(Formation(30.0, 240.0), gains, Limits(3.0), planar=True, **kw)


def _crabbing_run(f: Follower, beta: float, yaw_rate: float = 0.0, steps: int = 600) -> Command:
    """The follower keeps station beside a leader going north at 1.5 m/s while its own
    course over ground is north and its heading β to port of it (a current from port)."""
    v = np.array([1.5, 0.0, 0.0])
    cmd = None
    for k in range(steps):
        t = 0.1 * k
        slot = np.array([1.5 * t - 15.0, -25.98, 0.0])
        own = VehicleState(slot, v, heading=-beta, yaw_rate=yaw_rate)
        cmd = f.update(t, own, LeaderMeasurement(t, np.array([1.5 * t, 0.0, 0.0]), v, heading=0.0))
    assert cmd is not None
    return cmd


def test_crab_turns_the_set_point_by_the_measured_crab_angle() -> None:
    """(G25) heading ψ = χ − β with χ the course over ground: a heading-steered
    autopilot makes good the set-point's course only if the set-point is turned by −β."""
    beta = math.radians(12.0)
    on = _crabbing_run(_crab_follower(), beta)
    off = _crabbing_run(_crab_follower(crab=False), beta)
    # 60 s ≫ τ_β = 5 s: the set-point is the uncompensated one turned by −β, same speed
    turned = (off.course - on.course + math.pi) % (2.0 * math.pi) - math.pi
    assert turned == pytest.approx(beta, abs=1e-4)
    assert on.speed == pytest.approx(off.speed, rel=1e-12)


def test_crab_is_held_while_turning_slow_or_off_for_other_autopilots() -> None:
    beta = math.radians(12.0)
    off = _crabbing_run(_crab_follower(crab=False), beta)
    # the heading turning faster than r_β: the sideslip of a turn is not learnt
    turning = _crabbing_run(_crab_follower(), beta, yaw_rate=0.05)
    assert turning.course == off.course
    # an autopilot that regulates course over ground (the Otter's) is not compensated twice
    course_steered = VehicleResponse(1.0, 0.5, 3.0, course_time_constant=5.0)
    other = _crabbing_run(_crab_follower(response=course_steered), beta)
    ref = _crabbing_run(_crab_follower(response=course_steered, crab=False), beta)
    assert other.course == ref.course
    # the paper profile has no such element, even behind a heading autopilot
    paper = _crabbing_run(_crab_follower(profile="paper"), beta)
    paper_ref = _crabbing_run(_crab_follower(profile="paper", crab=False), beta)
    assert paper.course == paper_ref.course


def test_crab_estimate_stays_bounded_under_noise() -> None:
    """Seeded noisy velocity and heading: |β̂| ≤ 45° always, and it averages the noise."""
    rng = np.random.default_rng(11)
    f = _crab_follower()
    v0 = np.array([1.5, 0.0, 0.0])
    est = []
    for k in range(3000):
        t = 0.1 * k
        v = v0 + rng.normal(0.0, 0.3, 3)
        own = VehicleState([1.5 * t - 15.0, -26.0, 0.0], v, heading=float(rng.normal(0.0, 0.5)))
        f.update(t, own, LeaderMeasurement(t, np.array([1.5 * t, 0.0, 0.0]), v0))
        est.append(f._beta)
    assert max(abs(b) for b in est) <= math.radians(45.0)
    assert abs(float(np.mean(est[500:]))) < math.radians(3.0)


def test_crab_larger_than_its_limit_or_astern_is_not_learnt() -> None:
    """|χ − ψ| > 45° (going astern, or drifting faster than the speed through water)
    is held, not clamped and learnt; the wrap at ±π is taken the short way."""
    for beta in (math.radians(80.0), math.pi - 1e-3, -math.pi + 1e-3):
        f = _crab_follower()
        _crabbing_run(f, beta)
        assert f._beta == 0.0, beta
    # ψ just below +π, χ just above −π: 2° of crab, not 358°
    f = _crab_follower()
    v = np.array([-1.5, -0.05236, 0.0])  # course ≈ −178°
    for k in range(300):
        t = 0.1 * k
        own = VehicleState([-1.5 * t + 15.0, 26.0, 0.0], v, heading=math.radians(180.0))
        lead = LeaderMeasurement(t, np.array([-1.5 * t, 0.0, 0.0]), np.array([-1.5, 0.0, 0.0]))
        f.update(t, own, lead)
    assert math.degrees(f._beta) == pytest.approx(2.0, abs=0.05)


# -- no astern course near a stopped leader (G26) -------------------------------------


def _ahead_of_a_stopped_leader(
    follower: Follower,
    offset: tuple[float, float] = (5.0, -32.0),
    *,
    stop: float = 20.0,
    heading: float | None = None,
) -> Command:
    """The leader runs north at 1.5 m/s until ``stop`` [s] and stops (reporting
    ``heading`` if given); the follower sits at ``offset`` (north, east) from it:
    by default 5 m ahead of its slot 30 m to port, so the law pursues E astern."""
    cmd = None
    for k in range(400):
        t = 0.1 * k
        p = np.array([1.5 * min(t, stop), 0.0, 0.0])
        v = np.array([1.5, 0.0, 0.0]) if t < stop else np.zeros(3)
        own = VehicleState(p + np.array([*offset, 0.0]), np.zeros(3), heading=0.0)
        cmd = follower.update(t, own, LeaderMeasurement(t, p, v, heading=heading))
    assert cmd is not None
    return cmd


@pytest.mark.parametrize("model", ["otter", "remus100", "cybership2"])
def test_a_slow_turning_follower_gets_no_astern_course_from_a_stopped_leader(model: str) -> None:
    vehicle = VEHICLES[model].factory(0.5)
    form, lim = Formation(30.0, 270.0), Limits(2.0)
    held = Follower.for_vehicle(form, lim, vehicle, safety=False)
    assert held.no_astern
    cmd = _ahead_of_a_stopped_leader(held)
    assert cmd.guidance is not None and cmd.guidance.leader_direction[0] > 0.99  # held north
    assert float(cmd.velocity[0]) == 0.0  # nothing astern: it waits for the leader
    assert float(cmd.velocity[1]) > 0.0  # the correction across the course is kept
    assert cmd.acceleration is None  # the slot's acceleration no longer describes ν
    free = Follower.for_vehicle(form, lim, vehicle, safety=False, no_astern=False)
    astern = _ahead_of_a_stopped_leader(free)
    assert float(astern.velocity[0]) < -0.05  # without G26 the law pursues E astern
    assert astern.acceleration is not None
    # across the course the two agree: only the astern part was taken away
    assert float(cmd.velocity[1]) == pytest.approx(float(astern.velocity[1]), rel=1e-9)


def _otter_pair(**kw: Any) -> tuple[Follower, Follower]:
    vehicle = VEHICLES["otter"].factory(0.5)
    form, lim = Formation(30.0, 270.0), Limits(2.0)
    return (
        Follower.for_vehicle(form, lim, vehicle, **kw),
        Follower.for_vehicle(form, lim, vehicle, no_astern=False, **kw),
    )


def test_no_astern_holds_with_the_safety_layer_and_a_reported_heading() -> None:
    held, free = _otter_pair()  # the slot profile's safety layer on
    cmd = _ahead_of_a_stopped_leader(held, heading=math.radians(-10.0))
    t_hat = np.array([math.cos(math.radians(-10.0)), math.sin(math.radians(-10.0)), 0.0])
    assert cmd.guidance is not None
    assert cmd.guidance.leader_direction == pytest.approx(t_hat)  # held by the heading
    assert float(cmd.velocity @ t_hat) >= -1e-12  # nothing astern, to rounding
    astern = _ahead_of_a_stopped_leader(free, heading=math.radians(-10.0))
    assert float(astern.velocity @ t_hat) < -0.05


@pytest.mark.parametrize(
    ("case", "offset", "stop"),
    [
        ("the leader is moving", (5.0, -32.0), 1e9),
        ("still approaching: 60 m ahead of the slot", (60.0, -32.0), 20.0),
        ("on the leader's track, in front of its bow", (20.0, 0.0), 20.0),
    ],
)
def test_no_astern_leaves_nu_alone_outside_a_small_correction(
    case: str, offset: tuple[float, float], stop: float
) -> None:
    held, free = _otter_pair(safety=False)
    a = _ahead_of_a_stopped_leader(held, offset, stop=stop)
    b = _ahead_of_a_stopped_leader(free, offset, stop=stop)
    assert a.velocity.tolist() == b.velocity.tolist(), case
    if stop < 1e9:
        assert float(b.velocity[0]) < -0.05, case  # the law asks for astern: allowed


def test_no_astern_is_off_for_a_follower_that_cannot_stop() -> None:
    vehicle = VEHICLES["otter"].factory(0.5)
    form = Formation(30.0, 270.0)
    slow = Follower.for_vehicle(form, Limits(2.0, u_min=0.3), vehicle, safety=False)
    assert slow.no_astern and not slow._bow_hold  # it could not wait: it turns round


def test_a_quick_turning_follower_and_the_paper_profile_keep_astern_courses() -> None:
    """simple_marine turns round (3 τ_χ = 2.9 s) faster than its loop near a stopped
    leader closes an error (2 τ_χ' + 4 τ_d = 3.9 s): G26 does not apply."""
    form, lim = Formation(30.0, 270.0), Limits(2.0)
    quick = Follower.for_vehicle(form, lim, VEHICLES["simple_marine"].factory(0.5), safety=False)
    assert float(_ahead_of_a_stopped_leader(quick).velocity[0]) < -0.05
    paper = Follower.for_vehicle(
        form, lim, VEHICLES["otter"].factory(0.5), profile="paper", safety=False
    )
    assert not paper.no_astern


def test_without_astern_removes_only_the_component_against_the_course() -> None:
    from flexfollow.follower import _without_astern

    course = np.array([2.0, 0.0, 0.0])  # any length
    out = _without_astern(np.array([-1.0, 0.5, 0.2]), course)
    assert out.tolist() == [0.0, 0.5, 0.2]
    ahead = np.array([1.0, -0.5, 0.0])
    assert _without_astern(ahead, course) is ahead
    diagonal = _without_astern(np.array([-1.0, 1.0, 0.0]), np.array([1.0, 1.0, 0.0]))
    assert diagonal.tolist() == pytest.approx([-1.0, 1.0, 0.0])  # perpendicular: unchanged
    rand = np.random.default_rng(26)
    for _ in range(200):
        nu, c = rand.normal(size=3), rand.normal(size=3)
        c[2] = 0.0
        out = _without_astern(nu, c)
        assert float(out[:2] @ c[:2]) >= -1e-12  # never against the course
        assert np.linalg.norm(out) <= np.linalg.norm(nu) + 1e-12  # never faster


# -- the intercept course round the keep-out (G27) ---------------------------------


def _across_the_bow(follower: Follower, steps: int = 1) -> Command:
    """A leader 5 m/s north; the follower in its slot 20 m to starboard is asked
    for a slot at Ψ = 300° (port, ahead): the straight way passes 5 m from the
    leader, so the safety layer goes round. ``steps`` updates at 20 Hz after the
    change."""
    cmd = None
    for k in range(200 + steps):
        t = 0.05 * k
        if k == 200:
            follower.set_formation(Formation(20.0, 300.0))
        p = np.array([5.0 * t, 0.0, 0.0])
        own = VehicleState(p + np.array([0.0, 20.0, 0.0]), np.array([5.0, 0.0, 0.0]))
        cmd = follower.update(t, own, LeaderMeasurement(t, p, np.array([5.0, 0.0, 0.0])))
    assert cmd is not None
    return cmd


def _multirotor(**kw: Any) -> Follower:
    vehicle = VEHICLES["multirotor"].factory(0.1)
    return Follower.for_vehicle(Formation(20.0, 90.0), Limits(10.0), vehicle, **kw)


def test_a_go_around_steers_the_intercept_course_to_its_via_point() -> None:
    """(G27) Analytic cross-check: the look-ahead is |v_E| T with T the intercept
    time |l + v_E T| = u_max T of the via point's error l and velocity v_E."""
    f = _multirotor()
    assert f.go_around_intercept and f._intercept_round
    cmd = _across_the_bow(f)
    assert f.safety is not None and f.safety.go_around_shaper.active
    g = cmd.guidance
    assert g is not None
    err, v = g.error, g.slot_velocity
    u, vv = 10.0, float(v @ v)
    lv = float(err @ v)
    t_int = (lv + math.sqrt(lv * lv + (u * u - vv) * float(err @ err))) / (u * u - vv)
    assert g.lookahead == pytest.approx(math.sqrt(vv) * t_int, rel=1e-12)
    point = err + v * t_int  # where the via point will be, relative to the follower
    assert np.linalg.norm(point) == pytest.approx(u * t_int, rel=1e-12)
    assert g.direction == pytest.approx(point / np.linalg.norm(point), abs=1e-12)
    # without G27 the law chases the via point: a shorter look-ahead, a laxer course
    chase = _across_the_bow(_multirotor(go_around_intercept=False)).guidance
    assert chase is not None and chase.lookahead < 0.5 * g.lookahead
    # the intercept course leads the leader: more speed along its course (north)
    assert float(g.velocity[0]) > float(chase.velocity[0]) + 1.0


def test_go_around_intercept_changes_nothing_outside_a_go_around() -> None:
    on, off = _multirotor(), _multirotor(go_around_intercept=False)
    for k in range(300):  # in formation, then after a change that needs no go-around
        t = 0.05 * k
        if k == 150:
            on.set_formation(Formation(30.0, 120.0))
            off.set_formation(Formation(30.0, 120.0))
        p = np.array([5.0 * t, 0.0, 0.0])
        own = VehicleState(p + np.array([1.0, 21.0, 0.0]), np.array([5.0, 0.3, 0.0]))
        m = LeaderMeasurement(t, p, np.array([5.0, 0.0, 0.0]))
        a, b = on.update(t, own, m), off.update(t, own, m)
        assert a.velocity.tolist() == b.velocity.tolist()
        assert on.safety is not None and not on.safety.go_around_shaper.active


def test_go_around_intercept_is_off_for_slow_turners_and_the_paper_profile() -> None:
    """The Otter turns round (3 τ_χ = 20.4 s) more slowly than its loop closes an
    error (15.6 s): G27 is off for it (G26's slow-turner test). At u_max 5.5 m/s
    beside a 5 m/s leader the intercept look-ahead (|v_E| T ≈ 60 m) would be
    longer than the gains' Δ_E (≈ 53 m), so G27 would change the command here."""
    vehicle = VEHICLES["otter"].factory(0.5)
    form, lim = Formation(20.0, 90.0), Limits(5.5)
    otter = Follower.for_vehicle(form, lim, vehicle)
    assert otter.go_around_intercept and not otter._intercept_round
    a = _across_the_bow(otter, steps=40)
    b = _across_the_bow(Follower.for_vehicle(form, lim, vehicle, go_around_intercept=False), 40)
    assert otter.safety is not None and otter.safety.go_around_shaper.active
    assert a.velocity.tolist() == b.velocity.tolist()
    forced = Follower.for_vehicle(form, lim, vehicle)
    forced._intercept_round = True  # what the slow-turner test keeps from the Otter
    c = _across_the_bow(forced, steps=40)
    assert c.guidance is not None and a.guidance is not None
    assert c.guidance.lookahead > a.guidance.lookahead + 1.0
    assert c.velocity.tolist() != a.velocity.tolist()
    assert not Follower(form, G, lim, profile="paper").go_around_intercept
    assert Follower(form, G, lim)._intercept_round  # no response: nothing says it is slow


@pytest.mark.parametrize("vehicle", ["multirotor", "simple_marine"])
def test_go_around_intercept_crosses_the_bow_sooner_and_outside_the_keep_out(
    vehicle: str,
) -> None:
    """The benchmark's reckless_bearing (seed 0): Ψ 90° → 300° at 150 s across the
    leader's bow. Measured at writing, multirotor / simple_marine: within 3 m of
    the new slot 7.8 / 21.6 s after the change, against 9.0 / 24.4 s without G27;
    closest 9.09 / 13.67 m (R_s = 8 / 12 m)."""
    from flexfollow.bench.runner import true_formation_error
    from flexfollow.bench.situations import Situation, VehicleKind, build_case
    from flexfollow.registry import make_factory

    out = {}
    for on in (True, False):
        factory = make_factory("flexfollow", {"go_around_intercept": on})
        case = build_case(Situation.RECKLESS_BEARING, VehicleKind(vehicle), factory, 0)
        r = case.world.run(case.duration)
        e = true_formation_error(r, True)
        after = r.time >= 150.0
        reached = r.time[after & (e <= 3.0)][0] - 150.0
        rel = r["follower"].position[:, :2] - r["leader"].position[:, :2]
        out[on] = (reached, float(np.min(np.linalg.norm(rel[after], axis=1))))
    assert out[True][0] < out[False][0] - 0.5  # measured 1.2 / 2.8 s sooner
    keep_out = 0.4 * case.distance
    assert out[True][1] > keep_out and out[False][1] > keep_out
