"""ArduPilot Follow (classic and shaped): the laws, the lead-state handling, closed loop.

The closed-loop tests use a test double for the vehicle: its velocity tracks
the command through a first-order lag (time constant tau_v), explicit Euler,
as in tests/test_follower.py. Every random input is seeded.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexfollow import (
    FollowerStatus,
    Formation,
    Gains,
    LeaderMeasurement,
    Limits,
    MeasurementVerdict,
    VehicleState,
    guidance,
)
from flexfollow.baselines import ArduPilotFollow, ArduPilotMode, ArduPilotParams
from flexfollow.baselines.ardupilot import sqrt_controller
from strategies import formations, limits

S = FollowerStatus
G = Gains.paper()  # only for guidance(...).equilibrium, which does not depend on gains
NOJ = ArduPilotParams(jitter_correction=False)
SHAPED = ArduPilotParams(mode="shaped")


def own(p: list[float] | np.ndarray, v: list[float] | np.ndarray | None = None) -> VehicleState:
    return VehicleState(np.asarray(p, dtype=float), np.zeros(3) if v is None else v)


def fly(
    c: ArduPilotFollow,
    leader: Callable[[float], tuple[np.ndarray, np.ndarray]],
    p0: list[float],
    duration: float,
    *,
    dt: float = 0.1,
    latency: float = 0.0,
    tau_v: float = 0.5,
) -> tuple[list[float], list[np.ndarray]]:
    """Closed loop, a report every step stamped ``latency`` s before delivery.

    Returns times and the true slot errors E − p (E from the leader's true
    state: flexfollow's guidance(...).equilibrium).
    """
    p, v = np.array(p0, dtype=float), np.zeros(3)
    ts, errs = [], []
    for k in range(round(duration / dt)):
        t = k * dt
        lp, lv = leader(t - latency)
        cmd = c.update(t, own(p, v), LeaderMeasurement(t - latency, lp, lv))
        tp, tv = leader(t)
        ts.append(t)
        errs.append(guidance(p, tp, tv, c.formation, G, c.limits, planar=c.planar).equilibrium - p)
        v = v + dt * (cmd.velocity - v) / tau_v
        p = p + dt * v
    return ts, errs


def straight(v: tuple[float, float, float]) -> Callable[[float], tuple[np.ndarray, np.ndarray]]:
    vv = np.array(v)
    return lambda t: (vv * t, vv.copy())


def circle(speed: float, omega: float) -> Callable[[float], tuple[np.ndarray, np.ndarray]]:
    """Turning to starboard (course ψ = ω t) about the centre (0, 0, 0)."""
    r = speed / omega

    def state(t: float) -> tuple[np.ndarray, np.ndarray]:
        psi = omega * t
        return (
            np.array([r * math.sin(psi), -r * math.cos(psi), 0.0]),
            np.array([speed * math.cos(psi), speed * math.sin(psi), 0.0]),
        )

    return state


def tail(ts: list[float], errs: list[np.ndarray], t_from: float) -> np.ndarray:
    return np.array([np.linalg.norm(e) for t, e in zip(ts, errs, strict=True) if t >= t_from])


# -- the classic law ---------------------------------------------------------------


@pytest.mark.parametrize("bearing", [0.0, 90.0, 180.0, 270.0, 120.0])
@pytest.mark.parametrize("course_deg", [0.0, 90.0, 225.0])
@pytest.mark.parametrize("elevation", [0.0, -20.0])
def test_classic_is_v_lead_plus_p_times_error_exactly(
    bearing: float, course_deg: float, elevation: float
) -> None:
    f = Formation(20.0, bearing, elevation)
    c = ArduPilotFollow(f, Limits(50.0), NOJ)
    chi = math.radians(course_deg)
    lv = np.array([2.0 * math.cos(chi), 2.0 * math.sin(chi), -0.3])
    lp = np.array([5.0, 7.0, -3.0])
    p = np.array([-30.0, 40.0, 6.0])
    cmd = c.update(3.0, own(p), LeaderMeasurement(2.5, lp, lv))  # 0.5 s late
    lp_star = lp + 0.5 * lv
    e = guidance(p, lp_star, lv, f, G, c.limits).equilibrium
    assert c.target == pytest.approx(tuple(e), abs=1e-9)
    assert cmd.velocity == pytest.approx(lv + 0.1 * (e - p), abs=1e-12)


def test_classic_caps_the_speed_and_keeps_the_direction() -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(3.0), NOJ)
    lv = np.array([2.0, 0.0, 0.0])
    cmd = c.update(0.0, own([-10.0, 80.0, 0.0]), LeaderMeasurement(0.0, [0.0, 0.0, 0.0], lv))
    raw = lv + 0.1 * np.array([0.0, -80.0, 0.0])
    assert cmd.velocity == pytest.approx(3.0 * raw / np.linalg.norm(raw), abs=1e-12)


def test_offset_turns_with_the_reported_heading_not_the_course() -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(10.0), NOJ)
    m = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0], heading=math.pi / 2)
    c.update(0.0, own([0.0, -10.0, 0.0]), m)
    assert c.target == pytest.approx((0.0, -10.0, 0.0), abs=1e-12)  # astern of an east heading
    c.update(0.1, own([0.0, -10.0, 0.0]), LeaderMeasurement(0.1, [0.2, 0.0, 0.0], [2, 0, 0]))
    assert c.target == pytest.approx((-9.8, 0.0, 0.0), abs=1e-12)  # no heading: the course


@pytest.mark.parametrize(
    ("lead_speed", "p", "stops"),
    [
        (0.02, [-10.5, 0.0, 0.0], True),
        (0.02, [-12.0, 0.0, 0.0], False),
        (0.05, [-10.5, 0, 0], False),
    ],
)
def test_rover_stop_rule(lead_speed: float, p: list[float], stops: bool) -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0), ArduPilotParams(turn_radius=1.0))
    m = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [lead_speed, 0.0, 0.0], heading=0.0)
    cmd = c.update(0.0, own(p), m)
    assert bool(np.linalg.norm(cmd.velocity) == 0.0) is stops
    assert cmd.status is S.TRACKING
    copter = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0), ArduPilotParams(turn_radius=0.0))
    assert np.linalg.norm(copter.update(0.0, own(p), m).velocity) > 0.0


def test_dist_max_stops_following() -> None:
    m = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0))
    cmd = c.update(0.0, own([0.0, 100.5, 0.0]), m)
    assert c.out_of_range and cmd.status is S.TRACKING
    assert np.linalg.norm(cmd.velocity) == 0.0
    cmd = c.update(0.1, own([0.0, 99.5, 0.0]), None)
    assert not c.out_of_range and np.linalg.norm(cmd.velocity) > 1.0
    off = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0), ArduPilotParams(dist_max=0.0))
    assert np.linalg.norm(off.update(0.0, own([0.0, 1e4, 0.0]), m).velocity) == pytest.approx(5.0)


# -- lead reports ---------------------------------------------------------------------


def test_jitter_correction_absorbs_the_smallest_delay_and_caps_the_lag() -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0))
    o = own([-10.0, 5.0, 0.0])
    for k in range(20):
        t = 0.1 * k
        c.update(t, o, LeaderMeasurement(t - 0.3, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
        assert c.track.age(t) == pytest.approx(0.0, abs=1e-12)  # 0.3 s taken as clock offset
    c.update(2.5, o, LeaderMeasurement(2.5 - 0.45, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    assert c.track.age(2.5) == pytest.approx(0.15)
    c.update(3.5, o, LeaderMeasurement(3.5 - 1.2, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    assert c.track.age(3.5) == pytest.approx(0.5)  # lag capped at 500 ms
    plain = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0), NOJ)
    plain.update(3.5, o, LeaderMeasurement(3.5 - 1.2, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    assert plain.track.age(3.5) == pytest.approx(1.2)


def test_jitter_offset_grows_back_after_a_window() -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0))
    o = own([-10.0, 5.0, 0.0])
    ages = []
    for k in range(250):
        t = 0.1 * k
        delay = 0.1 if k == 0 else 0.3
        c.update(t, o, LeaderMeasurement(t - delay, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
        ages.append(c.track.age(t))
    assert ages[50] == pytest.approx(0.2)  # first window: offset 0.1
    assert ages[150] == pytest.approx(0.2)  # its minimum still contains the 0.1 s sample
    assert ages[249] == pytest.approx(0.0, abs=1e-9)  # second window: offset 0.3


def test_bad_reports_are_ignored_and_counted() -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0), SHAPED)
    o = own([-10.0, 5.0, 0.0])
    c.update(1.0, o, LeaderMeasurement(1.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    before = c.target
    c.update(
        1.0,
        o,
        [
            LeaderMeasurement(0.9, [50.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            LeaderMeasurement(1.0, [50.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            LeaderMeasurement(1.0, [math.nan, 0.0, 0.0]),
        ],
    )
    assert c.target == before
    counts = c.counts
    assert counts[MeasurementVerdict.OUT_OF_ORDER] == 1
    assert counts[MeasurementVerdict.DUPLICATE] == 1
    assert counts[MeasurementVerdict.NON_FINITE] == 1


@pytest.mark.parametrize("mode", ["classic", "shaped"])
def test_timeout_lost_stop_and_recovery(mode: str) -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0), ArduPilotParams(mode=mode))
    o = own([0.0, 30.0, 0.0])
    assert c.update(0.0, o, None).status is S.LOST
    seen = {}
    for k in range(100):
        t = 0.1 * k
        m = LeaderMeasurement(t, [2.0 * t, 0.0, 0.0], [2.0, 0.0, 0.0]) if k <= 30 else None
        cmd = c.update(t, o, m)
        seen[k] = (cmd.status, float(np.linalg.norm(cmd.velocity)))
    assert seen[30][0] is S.TRACKING and seen[30][1] > 1.0
    assert seen[59][0] is S.PREDICTING and seen[59][1] > 1.0
    assert seen[61] == (S.LOST, 0.0)
    assert seen[99] == (S.LOST, 0.0)
    assert c.target is None and c.estimate is None
    cmd = c.update(10.0, o, LeaderMeasurement(10.0, [20.0, 0.0, 0.0], [2.0, 0.0, 0.0]))
    assert cmd.status is S.TRACKING and np.linalg.norm(cmd.velocity) > 1.0
    assert c.target == pytest.approx((10.0, 0.0, 0.0))  # re-initialised on the report


# -- the shaped estimator ----------------------------------------------------------


def test_shaped_estimate_respects_accel_and_jerk_limits() -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(10.0), SHAPED)
    o = own([-10.0, 5.0, 0.0])
    dt = 0.1
    accels = []
    for k in range(150):
        t = k * dt
        if t < 5.0:
            lp, lv = [2.0 * t, 0.0, 0.0], [2.0, 0.0, 0.0]
        else:
            lp, lv = [10.0, 2.0 * (t - 5.0), 0.0], [0.0, 2.0, 0.0]  # a 90° turn in place
        c.update(t, o, LeaderMeasurement(t, lp, lv))
        est = c.estimate
        assert est is not None
        accels.append(np.array(est[2]))
    mags = [np.linalg.norm(a) for a in accels]
    assert max(mags) <= 2.5 + 1e-12
    assert max(mags) > 2.0  # the turn needed the limit
    jerks = [np.linalg.norm(b - a) / dt for a, b in itertools.pairwise(accels)]
    assert max(jerks) <= 5.0 + 1e-9
    est = c.estimate
    assert est is not None
    assert est[1] == pytest.approx((0.0, 2.0), abs=0.02)
    assert est[0] == pytest.approx((10.0, 2.0 * 9.9), abs=0.1)


def test_shaped_estimate_resets_on_a_big_jump_and_shapes_a_small_one() -> None:
    c = ArduPilotFollow(Formation(10.0, 180.0), Limits(10.0), SHAPED)
    o = own([-10.0, 5.0, 0.0])
    north: list[float] = []
    for k in range(101):  # a 3 m step (< 2.5·1.5² m) at t = 0.1, then 10 s of the same report
        t = 0.1 * k
        lp = [0.0 if k == 0 else 3.0, 0.0, 0.0]
        c.update(t, o, LeaderMeasurement(t, lp, [0.0, 0.0, 0.0], heading=0.0))
        est = c.estimate
        assert est is not None
        north.append(est[0][0])
    assert north[1] == 0.0 and 0.0 < north[2] < 0.01  # jerk-limited start
    assert max(north) <= 3.0  # no overshoot
    assert max(np.diff(north)) / 0.1 < 1.5  # slower than the position loop's demand k_p·3 m
    assert north[-1] == pytest.approx(3.0, abs=0.02)
    c.update(10.1, o, LeaderMeasurement(10.1, [50.0, 0.0, 0.0], [0.0, 0.0, 0.0], heading=0.0))
    est = c.estimate
    assert est is not None and est[0] == (50.0, 0.0)  # a 47 m jump: reset to the report
    assert c.target == pytest.approx((40.0, 0.0, 0.0))


def test_shaped_equals_classic_for_a_steady_straight_leader() -> None:
    m = [LeaderMeasurement(0.1 * k, [0.2 * k, 0.0, 0.0], [2.0, 0.0, 0.0]) for k in range(200)]
    a = ArduPilotFollow(Formation(10.0, 90.0), Limits(10.0), NOJ)
    b = ArduPilotFollow(Formation(10.0, 90.0), Limits(10.0), ArduPilotParams("shaped"))
    o = own([-5.0, 20.0, 1.0])
    for k, mk in enumerate(m):
        ca, cb = a.update(0.1 * k, o, mk), b.update(0.1 * k, o, mk)
    assert cb.velocity == pytest.approx(ca.velocity, abs=1e-9)


def test_offset_point_feedforward_removes_the_classic_turning_error() -> None:
    """A turning lead: classic lags its slot by ≈ |ω × r|/FOLL_POS_P; shaped does not."""
    lead = circle(2.0, 0.05)  # radius 40 m; the slot (port, 20 m) on radius 60 m
    f = Formation(20.0, 270.0)
    ts, errs = fly(ArduPilotFollow(f, Limits(5.0)), lead, [0.0, -60.0, 0.0], 250.0)
    classic = tail(ts, errs, 150.0)
    ts, errs = fly(ArduPilotFollow(f, Limits(5.0), SHAPED), lead, [0.0, -60.0, 0.0], 250.0)
    shaped = tail(ts, errs, 150.0)
    predicted = 0.05 * 20.0 / 0.1  # 10 m
    assert np.mean(classic) == pytest.approx(predicted, rel=0.15)
    assert max(shaped) < 1.5


# -- closed loop ----------------------------------------------------------------------


@pytest.mark.parametrize("mode", ["classic", "shaped"])
def test_converges_to_the_slot_behind_a_constant_velocity_leader(mode: str) -> None:
    p = ArduPilotParams(mode=mode, jitter_correction=False)
    c = ArduPilotFollow(Formation(20.0, 180.0, 10.0), Limits(5.0), p)
    ts, errs = fly(c, straight((2.0, 1.0, 0.0)), [-40.0, 50.0, 0.0], 150.0, latency=0.3)
    assert tail(ts, errs, 0.0)[0] > 40.0
    assert max(tail(ts, errs, 100.0)) < 0.1


def test_jitter_correction_leaves_the_constant_link_delay_uncompensated() -> None:
    """With a constant 0.3 s link delay, the default trails the slot by v_lead · 0.3 s."""
    c = ArduPilotFollow(Formation(20.0, 180.0), Limits(5.0), ArduPilotParams(), planar=True)
    ts, errs = fly(c, straight((2.0, 1.0, 0.0)), [-40.0, 30.0, 0.0], 150.0, latency=0.3)
    lag = np.mean([e for t, e in zip(ts, errs, strict=True) if t > 100.0], axis=0)
    assert lag == pytest.approx([0.6, 0.3, 0.0], abs=0.01)


def test_set_formation_moves_the_target() -> None:
    for mode in ArduPilotMode:
        c = ArduPilotFollow(Formation(10.0, 180.0), Limits(5.0), ArduPilotParams(mode=mode))
        m = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
        c.update(0.0, own([0.0, 30.0, 0.0]), m)
        assert c.target == pytest.approx((-10.0, 0.0, 0.0))
        c.set_formation(Formation(15.0, 270.0, 30.0))
        c.update(0.0, own([0.0, 30.0, 0.0]), None)
        want = (0.0, -15.0 * math.cos(math.radians(30.0)), -7.5)
        assert c.target == pytest.approx(want, abs=1e-9)


# -- helpers and validation -----------------------------------------------------------


def test_sqrt_controller() -> None:
    k, a = 0.5, 2.0
    lin = a / k**2  # 8 m
    assert sqrt_controller(4.0, k, a) == 2.0
    assert sqrt_controller(lin, k, a) == pytest.approx(k * lin)
    assert sqrt_controller(lin * (1 + 1e-9), k, a) == pytest.approx(k * lin)  # continuous
    assert sqrt_controller(100.0, k, a) == pytest.approx(math.sqrt(2 * a * (100.0 - lin / 2)))
    assert sqrt_controller(100.0, 0.0, a) == pytest.approx(math.sqrt(400.0))
    assert sqrt_controller(100.0, k, 0.0) == 50.0
    assert sqrt_controller(1.0, k, a, dt=4.0) == 0.25  # no overshoot within dt


def test_params_are_validated_with_the_field_named() -> None:
    assert ArduPilotParams().mode is ArduPilotMode.CLASSIC
    assert (ArduPilotParams().pos_p, ArduPilotParams().timeout) == (0.1, 3.0)
    assert (ArduPilotParams().accel_ne, ArduPilotParams().jerk_ne) == (2.5, 5.0)
    for field, value, err in [
        ("mode", "fancy", ValueError),
        ("pos_p", -0.1, ValueError),
        ("timeout", 0.0, ValueError),
        ("accel_ne", math.nan, ValueError),
        ("jerk_ne", -1.0, ValueError),
        ("jitter_window", 2.5, ValueError),
        ("jitter_correction", "yes", TypeError),
        ("stale_after", 5.0, ValueError),
        ("dist_max", "far", TypeError),
    ]:
        with pytest.raises(err, match=rf"ArduPilotParams\.{field}"):
            ArduPilotParams(**{field: value})
    with pytest.raises(TypeError, match="ArduPilotParams"):
        ArduPilotFollow(Formation(1.0, 0.0), Limits(1.0), SHAPED.__dict__)  # type: ignore[arg-type]


# -- hostile inputs ---------------------------------------------------------------------

hostile = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e6, 1e6)
huge = st.floats(-1e300, 1e300, allow_nan=False)


@st.composite
def reports(draw: st.DrawFn, t: float) -> LeaderMeasurement:
    pos = [draw(hostile | huge) for _ in range(3)]
    vel = draw(st.none() | st.lists(hostile | huge, min_size=3, max_size=3))
    stamp = t - draw(st.floats(-0.5, 4.0) | st.floats(-1e3, 1e3) | hostile)
    heading = draw(st.none() | hostile | huge)
    return LeaderMeasurement(stamp, pos, vel, heading=heading)


@given(
    st.sampled_from(list(ArduPilotMode)),
    st.booleans(),
    st.floats(0.0, 1e3),
    formations(),
    limits(),
    st.booleans(),
    st.lists(
        st.tuples(
            st.floats(0.0, 5.0) | st.floats(0.0, 1e6),
            st.lists(huge | st.floats(-1e3, 1e3), min_size=3, max_size=3),
            st.integers(0, 3),
            st.data(),
        ),
        min_size=1,
        max_size=12,
    ),
)
def test_hostile_inputs_never_give_nan_or_excess_speed(
    mode: ArduPilotMode,
    jitter: bool,
    dist_max: float,
    f: Formation,
    lim: Limits,
    planar: bool,
    steps: list,
) -> None:
    p = ArduPilotParams(mode=mode, jitter_correction=jitter, dist_max=dist_max, turn_radius=5.0)
    c = ArduPilotFollow(f, lim, p, planar=planar)
    t = 0.0
    for dt, pos, n, data in steps:
        t += dt
        batch = [data.draw(reports(t)) for _ in range(n)]
        cmd = c.update(t, own(pos), batch or None)
        assert np.all(np.isfinite(cmd.velocity))
        assert math.isfinite(cmd.course) and 0.0 <= cmd.course < 2.0 * math.pi
        assert math.hypot(*cmd.velocity) <= lim.u_max * (1.0 + 1e-12)
        if planar:
            assert cmd.velocity[2] == 0.0
    assert c.non_finite_commands == 0


def test_sqrt_controller_gain_whose_square_underflows_is_linear() -> None:
    """Regression (fuzzing): pos_p = 1e-200 (valid: ≥ 0) made k² = 0 and
    limit / k² a ZeroDivisionError; such a gain is linear everywhere."""
    assert sqrt_controller(10.0, 1e-200, 2.5) == 1e-200 * 10.0
    assert sqrt_controller(10.0, 0.0, 2.5) == math.sqrt(2.0 * 2.5 * 10.0)  # k = 0 unchanged


@pytest.mark.parametrize("name", ["accel_ne", "jerk_ne", "accel_h_deg", "jerk_h_deg"])
def test_shaping_limits_below_the_minimum_are_refused_by_name(name: str) -> None:
    """5e-324 deg/s² is 0 rad/s², and the shaper's jerk / accel divided by zero."""
    from flexfollow.baselines.ardupilot import SHAPING_MIN
    from flexfollow.registry import CONTROLLERS

    with pytest.raises(ValueError, match=f"ArduPilotParams.{name}"):
        ArduPilotParams(mode=ArduPilotMode.SHAPED, **{name: 5e-324})
    problem = CONTROLLERS["ardupilot_shaped"].params[name].problem(5e-324)
    assert problem is not None and "1e-06" in problem
    ArduPilotParams(mode=ArduPilotMode.SHAPED, **{name: SHAPING_MIN})  # the minimum is valid


@pytest.mark.parametrize(
    "params", [{"pos_p": 1e-200}, {"jerk_ne": 1e-6}, {"jerk_h_deg": 1e-6}, {"accel_h_deg": 1e-6}]
)
def test_shaped_mode_with_extreme_valid_gains_gives_finite_commands(params: dict) -> None:
    from flexfollow.registry import CONTROLLERS, VEHICLES

    c = CONTROLLERS["ardupilot_shaped"].make(
        Formation(20.0, 180.0), Limits(4.0), VEHICLES["multirotor"].factory(0.3), params
    )
    for k in range(20):
        lead = LeaderMeasurement(0.1 * k, [50.0 + 0.3 * k, 0.0, 0.0], [3.0, 0.0, 0.0])
        cmd = c.update(0.1 * k, VehicleState([0.0] * 3, [0.0] * 3), lead)
        assert np.all(np.isfinite(cmd.velocity)) and cmd.speed <= 4.0 * (1.0 + 1e-12)
