"""Pure pursuit and constant bearing: slot geometry, the laws, report handling, closed loop.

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
    FollowerStatus,
    Formation,
    Gains,
    LeaderMeasurement,
    Limits,
    MeasurementVerdict,
    VehicleState,
    guidance,
)
from flexfollow.baselines import (
    ConstantBearing,
    ConstantBearingParams,
    LeaderTrack,
    PurePursuit,
    PurePursuitParams,
    clip_speed,
    formation_offset,
)
from flexfollow.baselines.common import BaselineController
from flexfollow.geometry import formation_vector, leader_frame
from strategies import formations, limits

S = FollowerStatus
V = MeasurementVerdict
L = Limits(4.0)
G = Gains.paper()  # only for guidance(...).equilibrium, which does not depend on gains


def own(p: list[float] | np.ndarray, v: list[float] | None = None) -> VehicleState:
    return VehicleState(np.asarray(p, dtype=float), np.zeros(3) if v is None else v)


def report(
    t: float, p: list[float], v: list[float] | None = None, **kw: float
) -> LeaderMeasurement:
    return LeaderMeasurement(t, p, v, **kw)  # type: ignore[arg-type]


def fly(
    c: BaselineController,
    leader: Callable[[float], tuple[np.ndarray, np.ndarray]],
    p0: list[float],
    duration: float,
    *,
    dt: float = 0.1,
    latency: float = 0.0,
    tau_v: float = 0.5,
) -> tuple[list[float], list[np.ndarray], list[np.ndarray]]:
    """Closed loop: a report every step (stamped ``latency`` s before delivery).

    Returns times, true slot errors (slot from the leader's *true* state,
    flexfollow's guidance(...).equilibrium) and commands.
    """
    p, v = np.array(p0, dtype=float), np.zeros(3)
    ts, errs, cmds = [], [], []
    for k in range(round(duration / dt)):
        t = k * dt
        lp, lv = leader(t - latency)
        cmd = c.update(t, own(p, v), LeaderMeasurement(t - latency, lp, lv))
        tp, tv = leader(t)
        e = guidance(p, tp, tv, c.formation, G, c.limits, planar=c.planar).equilibrium - p
        ts.append(t)
        errs.append(e)
        cmds.append(cmd.velocity)
        v = v + dt * (cmd.velocity - v) / tau_v
        p = p + dt * v
    return ts, errs, cmds


def straight(v: tuple[float, float, float], p0: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    pv, vv = np.array(p0), np.array(v)
    return lambda t: (pv + vv * t, vv.copy())


# -- slot geometry ----------------------------------------------------------------


@pytest.mark.parametrize("bearing", [0.0, 90.0, 180.0, 270.0, 45.0, -30.0])
@pytest.mark.parametrize("course_deg", [0.0, 90.0, 200.0, 315.0])
@pytest.mark.parametrize("elevation", [0.0, 30.0])
@pytest.mark.parametrize("cls", [PurePursuit, ConstantBearing])
def test_slot_matches_the_followers_equilibrium(
    cls: type[BaselineController], bearing: float, course_deg: float, elevation: float
) -> None:
    f = Formation(25.0, bearing, elevation)
    c = cls(f, L)  # type: ignore[call-arg]
    chi = math.radians(course_deg)
    lv = np.array([3.0 * math.cos(chi), 3.0 * math.sin(chi), 0.2])
    lp = np.array([10.0, -20.0, 5.0])
    c.update(7.0, own([100.0, 100.0, 0.0]), LeaderMeasurement(7.0, lp, lv))
    e = guidance([100.0, 100.0, 0.0], lp, lv, f, G, L).equilibrium
    assert c.target == pytest.approx(tuple(e), abs=1e-9)


def test_slot_for_the_four_cardinal_bearings_north_moving_leader() -> None:
    """Ψ = 0 ahead, 90 starboard (east), 180 astern, 270 port (west) of a north-bound leader."""
    expected = {0.0: (10.0, 0.0), 90.0: (0.0, 10.0), 180.0: (-10.0, 0.0), 270.0: (0.0, -10.0)}
    for bearing, (n, e) in expected.items():
        c = PurePursuit(Formation(10.0, bearing), L)
        c.update(0.0, own([50.0, 50.0, 0.0]), report(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]))
        assert c.target == pytest.approx((n, e, 0.0), abs=1e-12)


@given(formations(), st.floats(-10.0, 10.0))
def test_formation_offset_is_flexfollows_course_frame_vector(f: Formation, course: float) -> None:
    x, y, z = leader_frame([math.cos(course), math.sin(course), 0.3])
    want = formation_vector(f.distance, f.bearing, f.elevation, x, y, z)
    assert formation_offset(f, course) == pytest.approx(tuple(want), abs=1e-9)


def test_stopped_leader_uses_reported_heading_then_the_last_course() -> None:
    c = PurePursuit(Formation(10.0, 180.0), L)
    c.update(0.0, own([50.0, 0.0, 0.0]), report(0.0, [0.0, 0.0, 0.0], [0.0, 2.0, 0.0]))
    assert c.target == pytest.approx((0.0, -10.0, 0.0))  # astern of an east-bound leader
    c.update(0.1, own([50.0, 0.0, 0.0]), report(0.1, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]))
    assert c.target == pytest.approx((0.0, -10.0, 0.0))  # stopped: the last course is kept
    c.update(
        0.2, own([50.0, 0.0, 0.0]), report(0.2, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], heading=math.pi)
    )
    assert c.target == pytest.approx((10.0, 0.0, 0.0), abs=1e-12)  # heading south: astern = north


def test_set_formation_moves_the_slot() -> None:
    for cls in (PurePursuit, ConstantBearing):
        c = cls(Formation(10.0, 180.0), L)  # type: ignore[call-arg]
        m = report(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
        c.update(0.0, own([0.0, 30.0, 0.0]), m)
        assert c.target == pytest.approx((-10.0, 0.0, 0.0))
        c.set_formation(Formation(20.0, 90.0))
        assert c.formation == Formation(20.0, 90.0)
        c.update(0.0, own([0.0, 30.0, 0.0]), None)
        assert c.target == pytest.approx((0.0, 20.0, 0.0), abs=1e-12)
        with pytest.raises(TypeError, match="Formation"):
            c.set_formation((20.0, 90.0))  # type: ignore[arg-type]


# -- the laws -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("p", "speed"),
    [([0.0, 100.0, 0.0], 4.0), ([-10.0, 3.0, -4.0], 2.5), ([-10.0, 0.0, 0.0], 0.0)],
)
def test_pure_pursuit_points_at_the_slot(p: list[float], speed: float) -> None:
    c = PurePursuit(Formation(10.0, 180.0), L, PurePursuitParams(approach_time=2.0))
    cmd = c.update(1.0, own(p), report(1.0, [0.0, 0.0, 0.0], [3.0, 0.0, 0.0]))
    e = np.array([-10.0, 0.0, 0.0]) - np.array(p)
    assert np.linalg.norm(cmd.velocity) == pytest.approx(speed, abs=1e-12)
    if speed > 0.0:
        assert cmd.velocity == pytest.approx(speed * e / np.linalg.norm(e), abs=1e-12)


def test_pure_pursuit_speed_fraction_and_raw_law() -> None:
    c = PurePursuit(Formation(10.0, 180.0), L, PurePursuitParams(0.5, 0.0))
    cmd = c.update(0.0, own([-10.0, 0.1, 0.0]), report(0.0, [0.0, 0.0, 0.0], [3.0, 0.0, 0.0]))
    assert cmd.velocity == pytest.approx([0.0, -2.0, 0.0], abs=1e-12)  # κ = 2 even 0.1 m off


@pytest.mark.parametrize("p", [[0.0, 100.0, 0.0], [-12.0, 3.0, -4.0], [300.0, -200.0, 50.0]])
def test_constant_bearing_law_bound_and_direction(p: list[float]) -> None:
    lv = np.array([1.0, 0.5, 0.0])
    c = ConstantBearing(Formation(10.0, 180.0), Limits(20.0), ConstantBearingParams(8.0, 3.0))
    cmd = c.update(0.0, own(p), LeaderMeasurement(0.0, [0.0, 0.0, 0.0], lv))
    slot = guidance(p, [0.0, 0.0, 0.0], lv, c.formation, G, c.limits).equilibrium
    pt = np.array(p) - slot
    approach = cmd.velocity - lv
    assert approach == pytest.approx(-3.0 * pt / math.sqrt(pt @ pt + 64.0), abs=1e-12)
    assert np.linalg.norm(approach) < 3.0
    assert approach @ pt / (np.linalg.norm(approach) * np.linalg.norm(pt)) == pytest.approx(-1.0)


def test_constant_bearing_defaults_to_u_max_and_rotation_feedforward() -> None:
    c = ConstantBearing(Formation(20.0, 90.0), L)
    assert c.approach_speed == 4.0
    r = ConstantBearing(
        Formation(20.0, 90.0), Limits(10.0), ConstantBearingParams(rotation_feedforward=True)
    )
    w = 0.1  # leader turning to starboard at 0.1 rad/s, heading north at t = 1
    for t in (0.0, 1.0):
        chi = w * (t - 1.0)
        m = report(t, [0.0, 0.0, 0.0], [2.0 * math.cos(chi), 2.0 * math.sin(chi), 0.0])
        cmd = r.update(t, own([0.0, 20.0, 0.0]), m)  # on the slot: no approach term
    # 𝐃 = 20 m east; ω × 𝐃 = 0.1 · (−20, 0, 0) = 2 m/s south
    assert cmd.velocity == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)


def test_clip_speed_keeps_direction_and_never_overflows() -> None:
    assert clip_speed((3.0, 4.0, 0.0), 2.5) == pytest.approx((1.5, 2.0, 0.0))
    assert clip_speed((1.0, 0.0, 0.0), 2.5) == (1.0, 0.0, 0.0)
    big = clip_speed((1e308, 1e308, -1e308), 1.0)
    assert math.hypot(*big) == pytest.approx(1.0)


def test_planar_ignores_z() -> None:
    for cls in (PurePursuit, ConstantBearing):
        c = cls(Formation(10.0, 180.0, 40.0), L, planar=True)  # type: ignore[call-arg]
        cmd = c.update(0.0, own([-10.0, 5.0, 30.0]), report(0.0, [0.0, 0.0, -8.0], [1, 0, 0.5]))
        assert cmd.vertical_rate == 0.0
        assert cmd.velocity[1] < 0.0  # still steers towards the slot horizontally


# -- leader reports -----------------------------------------------------------------


def test_latency_is_compensated_with_the_reported_velocity() -> None:
    c = PurePursuit(Formation(10.0, 180.0), L)
    c.update(10.0, own([0.0, 40.0, 0.0]), report(9.5, [0.0, 0.0, 0.0], [2.0, 1.0, 0.0]))
    chi = math.atan2(1.0, 2.0)
    slot = np.array([1.0, 0.5, 0.0]) - 10.0 * np.array([math.cos(chi), math.sin(chi), 0.0])
    assert c.target == pytest.approx(tuple(slot), abs=1e-12)


def test_bad_reports_are_ignored_and_counted() -> None:
    c = ConstantBearing(Formation(10.0, 180.0), L)
    o = own([0.0, 40.0, 0.0])
    c.update(1.0, o, report(1.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    target = c.target
    batch = [
        report(0.5, [99.0, 0.0, 0.0], [1.0, 0.0, 0.0]),  # older: out of order
        report(1.0, [77.0, 0.0, 0.0], [1.0, 0.0, 0.0]),  # same stamp: duplicate
        report(1.05, [math.nan, 0.0, 0.0]),
        report(1.05, [0.0, 0.0, 0.0], [math.inf, 0.0, 0.0]),
        report(1.05, [0.0, 0.0, 0.0], heading=math.nan),
        report(1e9, [5.0, 0.0, 0.0]),  # far in the future: corrupt
    ]
    c.update(1.0, o, batch)
    assert c.target == target
    counts = c.counts
    assert counts[V.INITIALISED] == 1
    assert counts[V.OUT_OF_ORDER] == 1
    assert counts[V.DUPLICATE] == 1
    assert counts[V.NON_FINITE] == 3
    assert counts[V.OUTLIER] == 1
    assert counts[V.ACCEPTED] == 0
    c.update(1.1, o, report(1.1, [0.1, 0.0, 0.0], [1.0, 0.0, 0.0]))
    assert c.counts[V.ACCEPTED] == 1
    with pytest.raises(TypeError, match=r"leader\[0\]"):
        c.update(1.2, o, [(1.2, [0.0, 0.0, 0.0])])  # type: ignore[list-item]


def test_position_only_reports_get_a_smoothed_finite_difference_velocity() -> None:
    track = LeaderTrack(velocity_time_constant=0.0)
    track.add(report(0.0, [0.0, 0.0, 0.0]), 0.0)
    assert track.project(1.0) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 1.0)
    track.add(report(1.0, [2.0, 1.0, 0.0]), 1.0)
    proj = track.project(1.5)
    assert proj is not None
    assert proj.velocity == pytest.approx((2.0, 1.0, 0.0))
    assert proj.position == pytest.approx((3.0, 1.5, 0.0))
    smooth = LeaderTrack(velocity_time_constant=1.0)
    smooth.add(report(0.0, [0.0, 0.0, 0.0]), 0.0)
    smooth.add(report(1.0, [2.0, 0.0, 0.0]), 1.0)
    proj = smooth.project(1.0)
    assert proj is not None
    assert proj.velocity == pytest.approx((1.0, 0.0, 0.0))  # α = Δt/(τ+Δt) = 1/2


def test_course_rate_from_successive_reports() -> None:
    track = LeaderTrack()
    track.add(report(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0]), 0.0)
    track.add(report(0.5, [1.0, 0.0, 0.0], [0.0, -2.0, 0.0]), 0.5)  # north → west: −90° in 0.5 s
    proj = track.project(0.5)
    assert proj is not None
    assert proj.direction == pytest.approx(-math.pi / 2)
    assert proj.direction_rate == pytest.approx(-math.pi)


@pytest.mark.parametrize("cls", [PurePursuit, ConstantBearing])
def test_timeout_lost_stop_and_recovery(cls: type[BaselineController]) -> None:
    c = cls(Formation(10.0, 180.0), L)  # type: ignore[call-arg]
    o = own([0.0, 50.0, 0.0])
    assert c.update(0.0, o, None).status is S.LOST  # nothing yet
    statuses = {}
    for k in range(100):
        t = 0.1 * k
        m = report(t, [2.0 * t, 0.0, 0.0], [2.0, 0.0, 0.0]) if k <= 30 else None
        cmd = c.update(t, o, m)
        statuses[round(t, 1)] = (cmd.status, np.linalg.norm(cmd.velocity))
    assert statuses[3.0][0] is S.TRACKING and statuses[3.0][1] > 1.0
    assert statuses[4.5][0] is S.PREDICTING and statuses[4.5][1] > 1.0
    assert statuses[5.9][0] is S.PREDICTING and statuses[5.9][1] > 1.0
    assert statuses[6.1] == (S.LOST, 0.0)
    assert statuses[9.9] == (S.LOST, 0.0)
    assert c.target is None
    cmd = c.update(10.0, o, report(10.0, [20.0, 0.0, 0.0], [2.0, 0.0, 0.0]))
    assert cmd.status is S.TRACKING
    assert np.linalg.norm(cmd.velocity) > 1.0
    assert c.target == pytest.approx((10.0, 0.0, 0.0))


def test_time_must_not_decrease_and_params_name_the_field() -> None:
    c = PurePursuit(Formation(10.0, 180.0), L)
    c.update(5.0, own([0.0, 0.0, 0.0]), None)
    with pytest.raises(ValueError, match="must not decrease"):
        c.update(4.0, own([0.0, 0.0, 0.0]), None)
    with pytest.raises(ValueError, match=r"PurePursuitParams\.speed_fraction"):
        PurePursuitParams(speed_fraction=1.5)
    with pytest.raises(ValueError, match=r"PurePursuitParams\.approach_time"):
        PurePursuitParams(approach_time=-1.0)
    with pytest.raises(ValueError, match=r"PurePursuitParams\.stale_after"):
        PurePursuitParams(timeout=1.0, stale_after=2.0)
    with pytest.raises(ValueError, match=r"ConstantBearingParams\.delta_m"):
        ConstantBearingParams(delta_m=0.0)
    with pytest.raises(ValueError, match=r"ConstantBearingParams\.u_a_max"):
        ConstantBearingParams(u_a_max=math.nan)
    with pytest.raises(TypeError, match=r"ConstantBearingParams\.rotation_feedforward"):
        ConstantBearingParams(rotation_feedforward=1)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="Limits"):
        ConstantBearing(Formation(10.0, 180.0), 4.0)  # type: ignore[arg-type]


# -- closed loop ----------------------------------------------------------------------


def test_pure_pursuit_trails_the_moving_slot_by_v_times_t() -> None:
    """Steady state: speed |p̃|/T = |v_l| → the follower lags the slot by v_l·T."""
    c = PurePursuit(Formation(15.0, 180.0), L, PurePursuitParams(approach_time=2.0))
    ts, errs, _ = fly(c, straight((1.5, 1.0, 0.0)), [-60.0, 40.0, 0.0], 150.0, latency=0.3)
    lag = np.mean([e for t, e in zip(ts, errs, strict=True) if t > 100.0], axis=0)
    assert lag == pytest.approx(2.0 * np.array([1.5, 1.0, 0.0]), abs=0.05)


def test_pure_pursuit_settles_on_a_stopped_slot_without_circling() -> None:
    c = PurePursuit(Formation(15.0, 90.0), L)
    ts, errs, cmds = fly(c, straight((0.0, 0.0, 0.0)), [40.0, -30.0, 0.0], 60.0)
    tail = [np.linalg.norm(e) for t, e in zip(ts, errs, strict=True) if t > 40.0]
    assert max(tail) < 0.05
    assert np.linalg.norm(cmds[-1]) < 0.05


@pytest.mark.parametrize("planar", [False, True])
def test_constant_bearing_converges_onto_the_slot(planar: bool) -> None:
    c = ConstantBearing(Formation(20.0, 135.0, 0.0 if planar else 20.0), L, planar=planar)
    ts, errs, _ = fly(c, straight((2.0, -1.0, 0.1)), [-80.0, 60.0, 10.0], 120.0, latency=0.3)
    norms = [np.linalg.norm(e[:2] if planar else e) for e in errs]
    assert norms[0] > 50.0
    assert max(n for t, n in zip(ts, norms, strict=True) if t > 80.0) < 0.1


# -- hostile inputs ---------------------------------------------------------------------

hostile = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e6, 1e6)
huge = st.floats(-1e300, 1e300, allow_nan=False)


@st.composite
def reports(draw: st.DrawFn, t: float) -> LeaderMeasurement:
    pos = [draw(hostile | huge) for _ in range(3)]
    vel = draw(st.none() | st.lists(hostile | huge, min_size=3, max_size=3))
    stamp = t - draw(st.floats(-0.5, 4.0) | st.floats(-1e3, 1e3) | hostile)
    heading = draw(st.none() | hostile)
    return LeaderMeasurement(stamp, pos, vel, heading=heading)


@given(
    st.sampled_from(["pursuit", "pursuit-raw", "cb", "cb-rot"]),
    formations(),
    limits(),
    st.booleans(),
    st.lists(
        st.tuples(
            st.floats(0.0, 5.0),
            st.lists(huge, min_size=3, max_size=3),
            st.integers(0, 3),
            st.data(),
        ),
        min_size=1,
        max_size=12,
    ),
)
def test_hostile_inputs_never_give_nan_or_excess_speed(
    kind: str, f: Formation, lim: Limits, planar: bool, steps: list
) -> None:
    c: BaselineController
    if kind == "pursuit":
        c = PurePursuit(f, lim, planar=planar)
    elif kind == "pursuit-raw":
        c = PurePursuit(f, lim, PurePursuitParams(0.7, 0.0), planar=planar)
    elif kind == "cb":
        c = ConstantBearing(f, lim, planar=planar)
    else:
        c = ConstantBearing(
            f, lim, ConstantBearingParams(0.5, 100.0, rotation_feedforward=True), planar=planar
        )
    t = 0.0
    for dt, p, n, data in steps:
        t += dt
        batch = [data.draw(reports(t)) for _ in range(n)]
        cmd = c.update(t, own(p), batch or None)
        assert np.all(np.isfinite(cmd.velocity))
        assert math.isfinite(cmd.course) and 0.0 <= cmd.course < 2.0 * math.pi
        assert math.hypot(*cmd.velocity) <= lim.u_max * (1.0 + 1e-12)
        if planar:
            assert cmd.velocity[2] == 0.0
    assert c.non_finite_commands == 0
