"""The stateful Follower: closed loop, status and failsafes, run-time changes,
the equilibrium feed-forward, and robustness to whatever it is fed.

The closed-loop tests use a test double for the vehicle: the follower's
velocity tracks the command through a first-order lag (time constant T_v),
integrated with explicit Euler in this file. Every random run is seeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexfollow import (
    Command,
    Failsafe,
    Feedforward,
    Follower,
    FollowerStatus,
    Formation,
    Gains,
    LeaderMeasurement,
    Limits,
    MeasurementVerdict,
    Repulsion,
    VehicleState,
    guidance,
)
from flexfollow.sim.leaders import Circle, ConstantVelocity, Trajectory
from strategies import formations, gains, limits

G = Gains(k0=5.0, kl=10.0, kp=0.5, ks=20.0)
L = Limits(u_max=4.0)
S = FollowerStatus


# -- the test double and a closed-loop runner -------------------------------------


@dataclass
class Run:
    """What a closed-loop run recorded, one row per control step."""

    t: list[float] = field(default_factory=list)
    cmds: list[Command] = field(default_factory=list)
    error: list[np.ndarray] = field(default_factory=list)
    """True l = E − r_f, E from the leader's *true* state (not the estimate)."""
    leader_dir: list[np.ndarray] = field(default_factory=list)

    def norms(self, t_from: float) -> np.ndarray:
        return np.array(
            [np.linalg.norm(e) for t, e in zip(self.t, self.error, strict=True) if t >= t_from]
        )

    def statuses(self) -> list[FollowerStatus]:
        return [c.status for c in self.cmds]


def fly(
    follower: Follower,
    leader: Trajectory,
    p0: list[float],
    duration: float,
    *,
    dt: float = 0.1,
    report_every: int = 10,
    sigma_p: float = 0.0,
    sigma_v: float | None = None,
    latency_steps: int = 0,
    silent: tuple[float, float] = (math.inf, math.inf),
    seed: int = 0,
    tau_v: float = 1.0,
) -> Run:
    """Fly ``follower`` behind ``leader`` for ``duration`` seconds.

    Every ``report_every`` steps the leader sends a report (position, plus
    velocity when ``sigma_v`` is given), delivered ``latency_steps`` steps
    later; none is sent while ``silent[0] ≤ t < silent[1]``.
    """
    rng = np.random.default_rng(seed)
    p, v = np.array(p0, dtype=float), np.zeros(3)
    queue: list[tuple[int, LeaderMeasurement]] = []
    run = Run()
    for k in range(round(duration / dt)):
        t = k * dt
        if k % report_every == 0 and not silent[0] <= t < silent[1]:
            s = leader.state(t)
            noise = rng.normal(0.0, sigma_p, 3) if sigma_p > 0.0 else 0.0
            vel = None
            if sigma_v is not None:
                vel = s.velocity + (rng.normal(0.0, sigma_v, 3) if sigma_v > 0.0 else 0.0)
            queue.append(
                (
                    k + latency_steps,
                    LeaderMeasurement(
                        t,
                        s.position + noise,
                        vel,
                        position_std=max(sigma_p, 0.1),
                        velocity_std=None if sigma_v is None else max(sigma_v, 0.05),
                    ),
                )
            )
        arrived = [m for due, m in queue if due <= k]
        queue = [(due, m) for due, m in queue if due > k]
        cmd = follower.update(t, VehicleState(p.copy(), v.copy()), arrived or None)
        truth = leader.state(t)
        g = guidance(
            p,
            truth.position,
            truth.velocity,
            follower.formation,
            follower.gains,
            follower.limits,
            planar=follower.planar,
            frame=follower.frame,
        )
        run.t.append(t)
        run.cmds.append(cmd)
        run.error.append(g.error)
        run.leader_dir.append(g.leader_direction)
        v = v + dt * (cmd.velocity - v) / tau_v  # first-order lag, explicit Euler
        p = p + dt * v
    return run


def _finite_and_limited(cmd: Command, u_max: float) -> None:
    assert np.all(np.isfinite(cmd.velocity)), cmd
    assert math.isfinite(cmd.speed) and math.isfinite(cmd.course)
    assert math.isfinite(cmd.vertical_rate)
    assert float(np.linalg.norm(cmd.velocity)) <= u_max * (1.0 + 1e-12), cmd
    assert cmd.speed <= u_max * (1.0 + 1e-12), cmd


# -- convergence ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("planar", "formation", "leader_velocity", "sigma", "mean_bound", "max_bound"),
    [
        # noise-free reports: the loop converges exactly (measured |l| ≈ 1e-11 m)
        pytest.param(True, Formation(20.0, 180.0), (1.5, 0.5, 0.0), 0.0, 1e-3, 1e-3, id="usv"),
        # σ = 0.5 m GNSS: measured mean 0.37 m, max 0.81 m over the last 100 s
        pytest.param(True, Formation(20.0, 180.0), (1.5, 0.5, 0.0), 0.5, 0.8, 1.6, id="usv-noisy"),
        # a multirotor 25 m behind-left and 30° above a slowly climbing leader
        pytest.param(
            False, Formation(25.0, 225.0, 30.0), (2.0, -1.0, -0.2), 0.0, 1e-3, 1e-3, id="3d"
        ),
    ],
)
def test_closed_loop_converges_to_E_behind_a_constant_velocity_leader(
    planar: bool,
    formation: Formation,
    leader_velocity: tuple[float, float, float],
    sigma: float,
    mean_bound: float,
    max_bound: float,
) -> None:
    """Position-only reports at 1 Hz, a follower starting 100+ m from E."""
    follower = Follower(formation, G, L, planar=planar, profile="paper")
    leader = ConstantVelocity((0.0, 0.0, -10.0), leader_velocity)
    run = fly(follower, leader, [-80.0, 90.0, -20.0], 300.0, sigma_p=sigma, seed=4)
    assert run.norms(0.0)[0] > 100.0
    tail = run.norms(200.0)
    assert tail.mean() < mean_bound
    assert tail.max() < max_bound
    # 1 Hz reports with stale_after = 1 s: always tracking once the first report is in
    assert set(run.statuses()) == {S.TRACKING}


# -- status, timeout, failsafes, recovery ---------------------------------------------


def _silence_run(follower: Follower, leader: Trajectory) -> Run:
    """10 Hz position+velocity reports, none for 20 s ≤ t < 30 s (noise-free)."""
    return fly(
        follower,
        leader,
        [-25.0, 0.0, 0.0],
        75.0,
        report_every=1,
        sigma_v=0.0,
        silent=(20.0, 30.0),
    )


def _phase(run: Run, t0: float, t1: float) -> list[int]:
    return [i for i, t in enumerate(run.t) if t0 <= t < t1]


def test_status_goes_tracking_predicting_lost_and_recovers() -> None:
    follower = Follower(Formation(20.0, 180.0), G, L, timeout=3.0, stale_after=1.0, profile="paper")
    run = _silence_run(follower, ConstantVelocity((0.0, 0.0, 0.0), (2.0, 0.0, 0.0)))
    last_stamp = 19.9  # newest report before the silence
    for i, t in enumerate(run.t):
        if 20.0 <= t < 30.0:
            age = t - last_stamp
            if age <= 1.0 + 1e-9:
                want = S.TRACKING
            elif age <= 3.0 + 1e-9:
                want = S.PREDICTING
            else:
                want = S.LOST
        else:
            want = S.TRACKING
        assert run.cmds[i].status is want, (t, run.cmds[i].status)
        assert (run.cmds[i].guidance is None) == (want is S.LOST)
    # the data came back after more than the timeout: the filter restarted once
    counts = follower.estimator.counts
    assert counts[MeasurementVerdict.INITIALISED] == 2
    assert counts[MeasurementVerdict.OUTLIER] == 0
    # and the loop converges again (linear time constant k_s/(k_p·u_max) = 10 s)
    assert run.norms(30.5)[0] > 5.0
    assert run.norms(70.0).max() < 0.5


def test_custom_stale_after_and_timeout_are_used() -> None:
    follower = Follower(Formation(10.0, 180.0), G, L, timeout=2.0, stale_after=0.5, profile="paper")
    own = VehicleState([-10.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    follower.update(0.0, own, LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    got = {t: follower.update(t, own, None).status for t in (0.5, 0.6, 2.0, 2.1)}
    assert got == {0.5: S.TRACKING, 0.6: S.PREDICTING, 2.0: S.PREDICTING, 2.1: S.LOST}


def test_no_leader_data_ever_is_lost_and_stops() -> None:
    for failsafe in Failsafe:
        follower = Follower(Formation(10.0, 180.0), G, L, failsafe=failsafe, profile="paper")
        cmd = follower.update(0.0, VehicleState([5.0, 5.0, 0.0], [1.0, 0.0, 0.0]), None)
        assert cmd.status is S.LOST and cmd.guidance is None
        np.testing.assert_array_equal(cmd.velocity, 0.0)  # nothing to hold or continue


def test_failsafe_stop_commands_zero() -> None:
    follower = Follower(Formation(20.0, 180.0), G, L, failsafe="stop", profile="paper")
    run = _silence_run(follower, ConstantVelocity((0.0, 0.0, 0.0), (2.0, 0.0, 0.0)))
    lost = [i for i in _phase(run, 20.0, 30.0) if run.cmds[i].status is S.LOST]
    assert len(lost) == 70  # t = 23.0 (age 3.1 s) … 29.9
    before = run.cmds[lost[0] - 1]
    for i in lost:
        np.testing.assert_array_equal(run.cmds[i].velocity, 0.0)
        assert run.cmds[i].speed == 0.0 and run.cmds[i].vertical_rate == 0.0
        assert run.cmds[i].course == pytest.approx(before.course)  # the last course is kept


def test_failsafe_hold_keeps_the_last_command() -> None:
    follower = Follower(Formation(20.0, 180.0), G, L, failsafe=Failsafe.HOLD, profile="paper")
    leader = Circle((0.0, 0.0, 0.0), 60.0, 2.0)  # turning: the held ν differs from v_l
    run = _silence_run(follower, leader)
    lost = [i for i in _phase(run, 20.0, 30.0) if run.cmds[i].status is S.LOST]
    assert lost
    held = run.cmds[lost[0] - 1]
    assert held.status is S.PREDICTING and held.speed > 0.5
    for i in lost:
        np.testing.assert_array_equal(run.cmds[i].velocity, held.velocity)
    assert run.statuses()[-1] is S.TRACKING


@pytest.mark.parametrize(
    ("planar", "leader_velocity", "expected"),
    [
        pytest.param(False, (1.0, 2.0, 0.5), (1.0, 2.0, 0.5), id="3d"),
        pytest.param(True, (1.0, 2.0, 0.5), (1.0, 2.0, 0.0), id="planar-z-zeroed"),
        # 5 m/s leader, u_max = 4 m/s: clipped along its direction
        pytest.param(False, (3.0, 4.0, 0.0), (2.4, 3.2, 0.0), id="clipped"),
        pytest.param(True, (0.0, 4.0, 3.0), (0.0, 4.0, 0.0), id="planar-clip-after-zeroing"),
    ],
)
def test_failsafe_continue_moves_at_the_leaders_last_velocity(
    planar: bool, leader_velocity: tuple[float, float, float], expected: tuple[float, ...]
) -> None:
    follower = Follower(
        Formation(20.0, 180.0), G, L, failsafe="continue", planar=planar, profile="paper"
    )
    run = _silence_run(follower, ConstantVelocity((0.0, 0.0, 0.0), leader_velocity))
    lost = [i for i in _phase(run, 20.0, 30.0) if run.cmds[i].status is S.LOST]
    assert len(lost) == 70
    for i in lost:
        np.testing.assert_allclose(run.cmds[i].velocity, expected, atol=1e-9)
    assert run.statuses()[-1] is S.TRACKING


def test_recovery_from_lost_needs_only_data() -> None:
    follower = Follower(Formation(10.0, 180.0), G, L, profile="paper")
    own = VehicleState([-10.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert follower.update(0.0, own, LeaderMeasurement(0.0, [0.0] * 3)).status is S.TRACKING
    assert follower.update(10.0, own, None).status is S.LOST
    cmd = follower.update(10.1, own, LeaderMeasurement(10.0, [50.0, 0.0, 0.0]))
    assert cmd.status is S.TRACKING
    assert cmd.guidance is not None
    np.testing.assert_allclose(cmd.guidance.equilibrium[1:], 0.0, atol=1e-9)
    assert cmd.guidance.equilibrium[0] == pytest.approx(40.0)  # north by default


# -- what is ignored, what raises ---------------------------------------------------------


def test_out_of_order_and_duplicate_reports_are_ignored_and_counted() -> None:
    """A follower fed extra old and repeated reports commands exactly what a clean twin does."""
    leader = ConstantVelocity((0.0, 0.0, 0.0), (2.0, 1.0, 0.0))
    clean = Follower(Formation(15.0, 135.0), G, L, profile="paper")
    dirty = Follower(Formation(15.0, 135.0), G, L, profile="paper")
    own = VehicleState([-30.0, -10.0, 0.0], [0.0, 0.0, 0.0])
    rng = np.random.default_rng(8)
    sent: list[LeaderMeasurement] = []
    n_old = n_dup = 0
    for k in range(40):
        t = 0.5 * k
        m = LeaderMeasurement(t, leader.state(t).position + rng.normal(0.0, 0.5, 3))
        extra: list[LeaderMeasurement] = []
        if k >= 2 and k % 3 == 0:
            extra.append(sent[int(rng.integers(0, len(sent) - 1))])  # older than the newest
            n_old += 1
        if k % 4 == 1:
            extra.append(LeaderMeasurement(t, m.position + 30.0))  # same stamp, other data
            n_dup += 1
        sent.append(m)
        a = clean.update(t, own, m)
        b = dirty.update(t, own, [m, *extra])  # arrival order: newest first, then the junk
        np.testing.assert_array_equal(a.velocity, b.velocity)
        assert a.status is b.status
    counts = dirty.estimator.counts
    assert counts[MeasurementVerdict.OUT_OF_ORDER] == n_old
    assert counts[MeasurementVerdict.DUPLICATE] == n_dup
    assert clean.estimator.counts[MeasurementVerdict.OUT_OF_ORDER] == 0


def test_reports_in_one_batch_out_of_stamp_order() -> None:
    follower = Follower(Formation(10.0, 180.0), G, L, profile="paper")
    own = VehicleState([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    batch = [LeaderMeasurement(1.0, [2.0, 0.0, 0.0]), LeaderMeasurement(0.5, [1.0, 0.0, 0.0])]
    follower.update(1.0, own, batch)
    assert follower.estimator.counts[MeasurementVerdict.OUT_OF_ORDER] == 1
    assert follower.estimator.stamp == 1.0


def test_time_going_backwards_raises_naming_t() -> None:
    follower = Follower(Formation(10.0, 180.0), G, L, profile="paper")
    own = VehicleState([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    follower.update(5.0, own, None)
    follower.update(5.0, own, None)  # equal is fine
    with pytest.raises(ValueError, match=r"Follower\.update: t must not decrease.*t=4\.9"):
        follower.update(4.9, own, None)
    with pytest.raises(ValueError, match=r"Follower\.update: t"):
        follower.update(math.nan, own, None)
    with pytest.raises(TypeError, match=r"leader\[1\]"):
        follower.update(6.0, own, [LeaderMeasurement(6.0, [0.0] * 3), "junk"])  # type: ignore[list-item]


def test_a_report_stamped_far_in_the_future_does_not_capture_the_follower() -> None:
    """One corrupt stamp (1e9 s ahead) must not make every genuine report 'out of order'."""
    follower = Follower(Formation(10.0, 180.0), G, L, profile="paper")
    own = VehicleState([-10.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    follower.update(0.0, own, LeaderMeasurement(0.0, [0.0] * 3, [1.0, 0.0, 0.0]))
    cmd = follower.update(0.1, own, LeaderMeasurement(1e9, [0.0] * 3, [1.0, 0.0, 0.0]))
    assert cmd.status is S.LOST  # not "tracking" a leader extrapolated 1e9 s back
    cmd = follower.update(0.2, own, LeaderMeasurement(0.2, [0.2, 0.0, 0.0], [1.0, 0.0, 0.0]))
    assert cmd.status is S.TRACKING
    assert cmd.guidance is not None
    np.testing.assert_allclose(cmd.guidance.equilibrium, [-9.8, 0.0, 0.0], atol=1e-9)


def test_an_estimate_that_overflows_is_lost_not_an_exception() -> None:
    follower = Follower(Formation(10.0, 180.0), G, L, profile="paper")
    own = VehicleState([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    # A report beyond the physical range (1e9 m, 1e5 m/s) is refused: lost, not NaN.
    cmd = follower.update(0.0, own, LeaderMeasurement(0.0, [1e308, 0.0, 0.0], [1e308, 0.0, 0.0]))
    assert cmd.status is S.LOST
    assert follower.estimator.counts[MeasurementVerdict.NON_FINITE] == 1
    _finite_and_limited(cmd, L.u_max)
    # In range, but the extrapolation leaves it: lost as well.
    cmd = follower.update(1.0, own, LeaderMeasurement(1.0, [9.999e8, 0.0, 0.0], [9e4, 0.0, 0.0]))
    assert cmd.status is S.TRACKING
    cmd = follower.update(3.0, own, None)  # 9.999e8 + 2 s · 9e4 m/s > 1e9 m
    assert cmd.status is S.LOST
    _finite_and_limited(cmd, L.u_max)


# -- the command ---------------------------------------------------------------------------


def test_speed_course_and_vertical_rate_agree_with_the_velocity() -> None:
    follower = Follower(Formation(25.0, 45.0, -20.0), G, L, frame="velocity", profile="paper")
    leader = Circle((0.0, 0.0, -30.0), 50.0, 2.0, clockwise=False)
    run = fly(follower, leader, [40.0, 40.0, 0.0], 120.0, report_every=2, sigma_v=0.1)
    courses = set()
    for t, cmd in zip(run.t, run.cmds, strict=True):
        assert cmd.t == t
        vx, vy, vz = cmd.velocity
        assert cmd.speed == pytest.approx(math.hypot(vx, vy), abs=1e-12)
        assert cmd.vertical_rate == vz
        assert 0.0 <= cmd.course < 2.0 * math.pi
        if cmd.speed > 1e-6:
            assert cmd.course == pytest.approx(math.atan2(vy, vx) % (2.0 * math.pi), abs=1e-9)
        courses.add(round(cmd.course, 1))
    assert len(courses) > 30  # the run really turned through many courses
    assert any(abs(c.vertical_rate) > 0.05 for c in run.cmds)  # and climbed or dived


# -- run-time changes ---------------------------------------------------------------------------


def test_set_formation_moves_E() -> None:
    follower = Follower(Formation(20.0, 180.0), G, L, planar=True, profile="paper")
    own = VehicleState([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    m = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    g = follower.update(0.0, own, m).guidance
    assert g is not None
    np.testing.assert_allclose(g.equilibrium, [-20.0, 0.0, 0.0], atol=1e-9)
    follower.set_formation(Formation(30.0, 90.0))
    g = follower.update(0.0, own, None).guidance
    assert g is not None
    np.testing.assert_allclose(g.equilibrium, [0.0, 30.0, 0.0], atol=1e-9)
    assert follower.formation == Formation(30.0, 90.0)
    with pytest.raises(TypeError, match="formation"):
        follower.set_formation((30.0, 90.0))  # type: ignore[arg-type]


def test_set_formation_at_run_time_in_closed_loop() -> None:
    """In formation 20 m astern; at t = 10 s the reference becomes 30 m to starboard."""
    leader = ConstantVelocity((0.0, 0.0, 0.0), (2.0, 0.0, 0.0))
    follower = Follower(Formation(20.0, 180.0), G, L, planar=True, profile="paper")
    own = VehicleState([-20.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    for k in range(100):  # in formation, 10 Hz
        t = 0.1 * k
        s = leader.state(t)
        own = VehicleState(s.position + np.array([-20.0, 0.0, 0.0]), s.velocity)
        follower.update(t, own, LeaderMeasurement(t, s.position, s.velocity))
    follower.set_formation(Formation(30.0, 90.0))
    p, v = own.position.copy(), own.velocity.copy()
    errs = []
    for k in range(100, 1200):
        t = 0.1 * k
        s = leader.state(t)
        cmd = follower.update(t, VehicleState(p, v), LeaderMeasurement(t, s.position, s.velocity))
        assert cmd.guidance is not None
        np.testing.assert_allclose(
            cmd.guidance.equilibrium, s.position + np.array([0.0, 30.0, 0.0]), atol=1e-9
        )
        errs.append(float(np.linalg.norm(cmd.guidance.error)))
        v = v + 0.1 * (cmd.velocity - v)
        p = p + 0.1 * v
    assert errs[0] > 30.0 and max(errs[-100:]) < 0.01


def test_set_formation_does_not_spike_the_feedforward() -> None:
    """With feedforward="equilibrium", d𝐃/dt is not differentiated across a formation jump.

    On a straight line 𝐃 is constant in the world, so d𝐃/dt = 0 and the
    equilibrium option must command exactly what the paper's option does —
    also in the steps right after set_formation (a difference across the
    20 m → 30 m jump would add ≈ 30 m/s·(dt/(τ_f + dt)) to u).
    """
    leader = ConstantVelocity((0.0, 0.0, 0.0), (2.0, 0.0, 0.0))
    lim = Limits(u_max=10.0)  # no saturation, so a spike would show
    paper = Follower(Formation(20.0, 180.0), G, lim, feedforward="leader", profile="paper")
    equil = Follower(
        Formation(20.0, 180.0), G, lim, feedforward=Feedforward.EQUILIBRIUM, profile="paper"
    )
    p = np.array([-60.0, 20.0, 0.0])
    for k in range(200):
        t = 0.1 * k
        if k == 100:
            for f in (paper, equil):
                f.set_formation(Formation(30.0, 90.0))
        s = leader.state(t)
        m = LeaderMeasurement(t, s.position, s.velocity)
        own = VehicleState(p, np.zeros(3))
        a, b = paper.update(t, own, m), equil.update(t, own, m)
        assert a.guidance is not None and b.guidance is not None
        assert b.guidance.speed == pytest.approx(a.guidance.speed, abs=1e-9), t
        np.testing.assert_allclose(b.velocity, a.velocity, atol=1e-9)
        assert a.speed < 0.9 * lim.u_max
        p = p + 0.1 * a.velocity


def test_feedforward_equilibrium_removes_the_lag_outside_a_turn() -> None:
    """Follower 30 m on the port (outside) side of a leader on a 100 m circle at 2 m/s.

    E moves at 2·(130/100) = 2.6 m/s. With v_E = v_l the closing term must
    supply the missing ω·D = 0.6 m/s: k_p·u_max·e/√(e² + k_s²) = 0.6 gives a
    standing lag e = k_s·0.3/√(1 − 0.3²) = 6.29 m. With v_E = v_l + d𝐃/dt the
    lag goes; what remains (measured 0.40 m) is the first-order filter on
    d𝐃/dt and the vehicle's lag. Same seeded noisy 10 Hz reports for both.
    """
    leader = Circle((0.0, 0.0, 0.0), 100.0, 2.0, clockwise=True)
    lag = {}
    for ff in Feedforward:
        follower = Follower(
            Formation(30.0, 270.0), G, L, planar=True, feedforward=ff, profile="paper"
        )
        run = fly(
            follower, leader, [0.0, 0.0, 0.0], 240.0, report_every=1, sigma_p=0.5, sigma_v=0.1
        )
        steady = [i for i, t in enumerate(run.t) if t >= 120.0]
        along = [float(run.error[i] @ run.leader_dir[i]) for i in steady]
        lag[ff] = (float(np.mean([np.linalg.norm(run.error[i]) for i in steady])), np.mean(along))
    predicted = 20.0 * 0.3 / math.sqrt(1.0 - 0.3**2)
    # measured: leader 6.27 m (along-track 6.26 m), equilibrium 0.40 m (0.27 m)
    assert lag[Feedforward.LEADER][0] == pytest.approx(predicted, rel=0.1)
    assert lag[Feedforward.LEADER][1] == pytest.approx(predicted, rel=0.1)  # it is along-track
    assert lag[Feedforward.EQUILIBRIUM][0] < 0.15 * lag[Feedforward.LEADER][0]
    assert lag[Feedforward.EQUILIBRIUM][0] < 1.0


# -- robustness: whatever it is fed -----------------------------------------------------------

_any_float = st.floats(allow_nan=True, allow_infinity=True)
_finite = st.floats(allow_nan=False, allow_infinity=False)
_coordinate = st.one_of(
    st.floats(-1e3, 1e3), st.sampled_from([1e6, -1e9, 1e15]), _finite, _any_float
)
_std = st.one_of(st.none(), st.floats(0.01, 10.0), _any_float)


@st.composite
def _reports(draw: st.DrawFn, t: float) -> LeaderMeasurement:
    stamp = draw(
        st.one_of(
            st.floats(-5.0, 0.5).map(lambda d: t + d),  # late, out of order, slightly early
            st.just(t),
            _any_float,  # NaN, inf, far future, far past
        )
    )
    position = [draw(_coordinate) for _ in range(3)]
    velocity = draw(st.one_of(st.none(), st.lists(_coordinate, min_size=3, max_size=3)))
    heading = draw(st.one_of(st.none(), _any_float))
    return LeaderMeasurement(stamp, position, velocity, draw(_std), draw(_std), heading)


@st.composite
def _episodes(
    draw: st.DrawFn,
) -> list[tuple[float, VehicleState, LeaderMeasurement | list[LeaderMeasurement] | None]]:
    t = draw(st.floats(-1e3, 1e3))
    steps = []
    for _ in range(draw(st.integers(1, 25))):
        t += draw(st.sampled_from([0.0, 0.05, 0.1, 1.0, 3.5]))
        own_c = st.one_of(st.floats(-1e3, 1e3), _finite)
        own = VehicleState(
            np.array([draw(own_c) for _ in range(3)]),
            np.array([draw(own_c) for _ in range(3)]),
            draw(st.floats(-10.0, 10.0)),
        )
        n = draw(st.integers(0, 3))
        leader: LeaderMeasurement | list[LeaderMeasurement] | None
        if n == 0:
            leader = None
        elif n == 1:
            leader = draw(_reports(t))
        else:
            leader = [draw(_reports(t)) for _ in range(n)]
            if draw(st.booleans()):
                leader.append(leader[0])  # a duplicate in the same batch
        steps.append((t, own, leader))
    return steps


@given(
    _episodes(),
    formations(),
    gains(),
    limits(),
    st.sampled_from(list(Failsafe)),
    st.sampled_from(list(Feedforward)),
    st.booleans(),
    st.sampled_from(["course", "velocity"]),
    st.sampled_from([None, Repulsion(200.0), Repulsion(50.0, "bounded", 30.0)]),
    st.sampled_from(["paper", "slot"]),
    st.sampled_from([0.0, 5.0]),
)
def test_every_command_is_finite_and_within_u_max_whatever_it_is_fed(
    episode: list[tuple[float, VehicleState, LeaderMeasurement | list[LeaderMeasurement] | None]],
    formation: Formation,
    gain: Gains,
    limit: Limits,
    failsafe: Failsafe,
    feedforward: Feedforward,
    planar: bool,
    frame: str,
    repulsion: Repulsion | None,
    profile: str,
    lead_time: float,
) -> None:
    follower = Follower(
        formation,
        gain,
        limit,
        failsafe=failsafe,
        feedforward=feedforward,
        planar=planar,
        frame=frame,
        repulsion=repulsion,
        profile=profile,
        lead_time=lead_time,
    )
    for t, own, leader in episode:
        cmd = follower.update(t, own, leader)
        _finite_and_limited(cmd, limit.u_max)
        assert cmd.t == t
        if planar:
            assert cmd.vertical_rate == 0.0
    assert follower.non_finite_commands >= 0


def test_command_course_is_in_zero_two_pi_for_tiny_negative_east() -> None:
    from flexfollow.state import Command

    c = Command.from_velocity(0.0, np.array([4.0, -1e-17, 0.0]))
    assert 0.0 <= c.course < 2.0 * math.pi


@pytest.mark.parametrize("profile", ["slot", "paper"])
@pytest.mark.parametrize("bad", [[[0.0, float("nan"), 0.0]], [[1.0, 2.0]], [[[0.0, 0.0, 0.0]]]])
def test_bad_neighbours_are_refused_whatever_the_follower_state(profile: str, bad: list) -> None:
    # One validation for the law and the safety layer: a NaN or misshapen
    # neighbour list is a clear error while tracking and while lost alike, and
    # the refused call changes nothing (the next good call sees the same state).
    own = VehicleState([0.0, -30.0, 0.0], [1.0, 0.0, 0.0])
    report = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    twin = Follower(Formation(30.0, 270.0), Gains.paper(), L, profile=profile)
    follower = Follower(Formation(30.0, 270.0), Gains.paper(), L, profile=profile)
    for t, leader in ((0.0, report), (10.0, None)):  # tracking, then lost (3 s timeout)
        with pytest.raises(ValueError, match="neighbours must"):
            follower.update(t, own, leader, neighbours=bad)
        expected = twin.update(t, own, leader)
        got = follower.update(t, own, leader)
        assert got.status is expected.status
        assert np.array_equal(got.velocity, expected.velocity)
    assert got.status is FollowerStatus.LOST


def test_equilibrium_feedforward_survives_two_calls_a_rounding_error_apart() -> None:
    """Regression (fuzzing): a second update 5e-324 s after the first made d𝐃/dt
    infinite, then NaN, and the follower emitted ν = 0 while saying 'tracking'
    for the rest of the run. A finite difference over less than RATE_MIN_DT is
    not taken."""
    f = Follower(
        Formation(20.0, 135.0, 10.0), Gains.paper(), Limits(4.0),
        profile="paper", feedforward="equilibrium",
    )  # fmt: skip
    own = VehicleState([13.7, -23.0, -45.9], [0.0, 0.0, 0.0])
    f.update(0.0, own, LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]))
    f.update(5e-324, own, LeaderMeasurement(5e-324, [1e-9, 0.0, 0.0], [2.0, 0.1, 0.0]))
    for k in range(1, 6):
        lead = LeaderMeasurement(0.1 * k, [0.2 * k, 0.0, 0.0], [2.0, 0.0, 0.0])
        cmd = f.update(0.1 * k, own, lead)
        assert cmd.speed > 1.0  # the slot is ~30 m away: it drives there
    assert f.non_finite_commands == 0


def test_equilibrium_rate_spans_a_call_that_came_too_soon() -> None:
    """A call 1e-7 s after the previous one takes no difference of its own, and the
    next one differentiates from the last used formation vector over both
    intervals: the change in 𝐃 at the short call is not lost (it was, when that
    call moved the reference vector on)."""
    f = Follower(
        Formation(20.0, 135.0), Gains.paper(), Limits(4.0),
        profile="paper", feedforward="equilibrium",
    )  # fmt: skip
    d0, d1, d2 = np.array([0.0, 20.0, 0.0]), np.array([3.0, 19.0, 0.0]), np.array([3.1, 18.9, 0])
    f._update_d_dot(d0, 0.0)
    f._update_d_dot(d1, 1e-7)  # too soon: nothing taken, d0 kept
    np.testing.assert_array_equal(f._d_dot, np.zeros(3))
    f._update_d_dot(d2, 0.1 - 1e-7)
    span, tau = 0.1, f.feedforward_time_constant
    np.testing.assert_allclose(f._d_dot, span / (tau + span) * (d2 - d0) / span, rtol=1e-9)


def test_neighbours_beyond_the_physical_range_are_refused_by_name() -> None:
    """A finite neighbour at 2e154 m overflowed the safety layer's squares."""
    f = Follower(Formation(20.0, 180.0), Gains.paper(), Limits(4.0))
    own = VehicleState([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    lead = LeaderMeasurement(0.0, [30.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"neighbours must lie within ±1e\+09 m"):
        f.update(0.0, own, lead, neighbours=[[2e154, 0.0, 0.0]])
    cmd = f.update(0.0, own, lead, neighbours=[[1e9, 0.0, 0.0]])  # the edge is accepted
    assert np.all(np.isfinite(cmd.velocity))
