"""MOOS-IvP BHV_Trail baseline: trail point, regions, extrapolation, closed loop.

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
    Gains,
    LeaderMeasurement,
    Limits,
    MeasurementVerdict,
    VehicleState,
    guidance,
)
from flexfollow.baselines.moos import (
    MoosTrail,
    MoosTrailParams,
    TrailRegion,
    closing_heading,
    extrapolate_contact,
    trail_point,
)
from flexfollow.geometry import ned_to_enu, wrap_pi
from strategies import formations, limits

S = FollowerStatus
V = MeasurementVerdict
R = TrailRegion
L = Limits(6.0)
G = Gains.paper()  # only for guidance(...).equilibrium, which does not depend on gains

Leader = Callable[[float], tuple[np.ndarray, np.ndarray]]


def own(p: list[float] | np.ndarray, v: list[float] | np.ndarray | None = None) -> VehicleState:
    return VehicleState(np.asarray(p, dtype=float), np.zeros(3) if v is None else np.asarray(v))


def straight(v: tuple[float, float, float], p0: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    pv, vv = np.array(p0), np.array(v)
    return lambda t: (pv + vv * t, vv.copy())


def north_contact(c: MoosTrail, p: list[float], *, speed: float = 2.0, t: float = 0.0) -> Command:
    """One update with a contact at the origin heading north at ``speed``."""
    m = LeaderMeasurement(t, [0.0, 0.0, 0.0], [speed, 0.0, 0.0], heading=0.0)
    return c.update(t, own(p), m)


def fly(
    c: MoosTrail,
    leader: Leader,
    p0: list[float],
    duration: float,
    *,
    dt: float = 0.1,
    with_velocity: bool = True,
    tau_v: float = 1.0,
    silent: tuple[float, float] = (math.inf, math.inf),
) -> tuple[list[float], list[np.ndarray], list[Command]]:
    """Closed loop, a report every step; returns times, slot errors (true E − p), commands."""
    p, v = np.array(p0, dtype=float), np.zeros(3)
    ts, errs, cmds = [], [], []
    for k in range(round(duration / dt)):
        t = k * dt
        lp, lv = leader(t)
        m = None
        if not silent[0] <= t < silent[1]:
            heading = math.atan2(lv[1], lv[0]) if with_velocity else None
            m = LeaderMeasurement(t, lp, lv if with_velocity else None, heading=heading)
        cmd = c.update(t, own(p, v), m)
        e = guidance(p, lp, lv, c.formation, G, c.limits, planar=c.planar).equilibrium - p
        ts.append(t)
        errs.append(e)
        cmds.append(cmd)
        v = v + dt * (cmd.velocity - v) / tau_v
        p = p + dt * v
    return ts, errs, cmds


# -- the trail point -------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 90.0, 180.0, 270.0])
@pytest.mark.parametrize("course_deg", [0.0, 30.0, 200.0])
def test_trail_point_matches_the_followers_equilibrium(angle: float, course_deg: float) -> None:
    chi = math.radians(course_deg)
    lp = np.array([10.0, -20.0, 0.0])
    lv = np.array([3.0 * math.cos(chi), 3.0 * math.sin(chi), 0.0])
    f = Formation(40.0, angle)
    e = guidance([300.0, 300.0, 0.0], lp, lv, f, G, L, planar=True).equilibrium
    assert trail_point(tuple(lp), chi, 40.0, angle) == pytest.approx(tuple(e), abs=1e-9)
    c = MoosTrail(f, L, planar=True)
    c.update(3.0, own([300.0, 300.0, 0.0]), LeaderMeasurement(3.0, lp, lv, heading=chi))
    assert c.target == pytest.approx(tuple(e), abs=1e-9)


@pytest.mark.parametrize("angle", [0.0, 90.0, 180.0, 270.0])
def test_trail_point_at_depth_matches_the_equilibrium_of_a_3d_formation(angle: float) -> None:
    f = Formation(40.0, angle, -20.0)  # 20° below the leader
    lp, lv = np.array([10.0, -20.0, 5.0]), np.array([1.0, 2.0, 0.0])
    c = MoosTrail(f, L)
    assert c.params.trail_range == pytest.approx(40.0 * math.cos(math.radians(20.0)))
    c.update(0.0, own([300.0, 300.0, 0.0]), LeaderMeasurement(0.0, lp, lv))
    e = guidance([300.0, 300.0, 0.0], lp, lv, f, G, L).equilibrium
    assert c.target == pytest.approx(tuple(e), abs=1e-9)


def test_trail_point_is_the_moos_compass_formula_in_ned() -> None:
    """MOOS: θ = cnh + trail_angle, x_east = cnx + R sinθ, y_north = cny + R cosθ."""
    cnx, cny, cnh, r, ang = 7.0, -3.0, 65.0, 50.0, 150.0  # MOOS's own numbers (ENU, compass)
    th = math.radians(cnh + ang)
    east, north = cnx + r * math.sin(th), cny + r * math.cos(th)
    ned = trail_point((cny, cnx, 0.0), math.radians(cnh), r, ang)
    np.testing.assert_allclose(ned_to_enu(np.array(ned)), [east, north, 0.0], atol=1e-12)
    # the four cardinal angles behind a north-bound contact: ahead, starboard, astern, port
    for a, want in [(0, (50, 0)), (90, (0, 50)), (180, (-50, 0)), (270, (0, -50))]:
        assert trail_point((0.0, 0.0, 0.0), 0.0, 50.0, a)[:2] == pytest.approx(want, abs=1e-12)


def test_the_reported_heading_places_the_trail_point() -> None:
    """BHV_Trail trails by the contact's heading, even when it crabs (course ≠ heading)."""
    c = MoosTrail(Formation(30.0, 180.0), L, planar=True)
    m = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [2.0, 0.0, 0.0], heading=math.pi / 2)
    c.update(0.0, own([100.0, 100.0, 0.0]), m)
    assert c.target == pytest.approx((0.0, -30.0, 0.0), abs=1e-9)  # astern of east, not south


# -- the three regions -----------------------------------------------------------------------


def test_shadow_region_matches_the_contact_heading_and_speed() -> None:
    c = MoosTrail(Formation(50.0, 180.0), L, planar=True)
    cmd = north_contact(c, [-49.0, 2.0, 0.0])  # 2.2 m from the trail point (-50, 0)
    assert c.region is R.SHADOW
    np.testing.assert_allclose(cmd.velocity, [2.0, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    ("p", "ahead_by", "aim"),
    [
        ([-60.0, 5.0, 0.0], -10.0, (-30.0, 0.0)),  # behind and to starboard: faster
        ([-42.0, -3.0, 0.0], 8.0, (-30.0, 0.0)),  # ahead and to port: slower
    ],
)
def test_near_region_heads_nm_radius_ahead_at_the_ahead_by_speed(
    p: list[float], ahead_by: float, aim: tuple[float, float]
) -> None:
    c = MoosTrail(Formation(50.0, 180.0), L, planar=True)
    cmd = north_contact(c, p)
    assert c.region is R.NEAR
    assert cmd.course == pytest.approx(math.atan2(aim[1] - p[1], aim[0] - p[0]) % (2 * math.pi))
    assert cmd.speed == pytest.approx(2.0 * (1.0 - 0.5 * ahead_by / 20.0))


def test_near_region_speed_is_clamped_to_u_max() -> None:
    c = MoosTrail(Formation(50.0, 180.0), Limits(2.2), planar=True)
    cmd = north_contact(c, [-60.0, 5.0, 0.0])  # 2.5 m/s wanted
    assert cmd.speed == pytest.approx(2.2)


def test_region_boundaries() -> None:
    c = MoosTrail(Formation(50.0, 0.0), L, planar=True)  # trail point (50, 0), exactly
    north_contact(c, [50.0, 5.0, 0.0])  # d = radius: shadow
    assert c.region is R.SHADOW
    north_contact(c, [50.0, 5.0 + 1e-9, 0.0], t=0.1)
    assert c.region is R.NEAR
    north_contact(c, [50.0, 20.0, 0.0], t=0.2)  # d = nm_radius: near
    assert c.region is R.NEAR
    north_contact(c, [50.0, 20.0 + 1e-9, 0.0], t=0.3)
    assert c.region is R.CLOSING


def _min_range(rx: float, ry: float, vx: float, vy: float, u: float, chi: float, h: float) -> float:
    """Closest approach within the horizon for ownship at speed u on heading chi."""
    wx, wy = vx - u * math.cos(chi), vy - u * math.sin(chi)
    w2 = wx * wx + wy * wy
    t = 0.0 if w2 == 0.0 else min(max(-(rx * wx + ry * wy) / w2, 0.0), h)
    return math.hypot(rx + wx * t, ry + wy * t)


@pytest.mark.parametrize(
    ("r", "v", "u"),
    [
        pytest.param((200.0, -100.0), (2.0, 0.0), 6.0, id="slow-contact-intercept"),
        pytest.param((-80.0, 60.0), (1.0, 2.5), 3.0, id="ahead-intercept"),
        pytest.param((-150.0, 10.0), (-5.0, 0.0), 3.0, id="faster-contact-coming-at-us"),
        pytest.param((1000.0, 400.0), (2.0, 0.0), 3.0, id="beyond-the-horizon"),
    ],
)
def test_closing_heading_maximises_closure_within_the_horizon(
    r: tuple[float, float], v: tuple[float, float], u: float
) -> None:
    chi, tau = closing_heading(*r, *v, u, 60.0)
    best = min(_min_range(*r, *v, u, math.radians(a / 20), 60.0) for a in range(7200))
    assert _min_range(*r, *v, u, chi, 60.0) <= best + 1e-6
    if tau is not None:  # an intercept: ownship and the moving point meet at τ
        meet_own = np.array([u * math.cos(chi), u * math.sin(chi)]) * tau
        np.testing.assert_allclose(meet_own, np.add(r, np.multiply(v, tau)), atol=1e-9)
        assert 0.0 < tau <= 60.0
    else:  # unreachable in time: aim at where the point will be at the horizon
        want = math.atan2(r[1] + 60.0 * v[1], r[0] + 60.0 * v[0])
        assert wrap_pi(chi - want) == pytest.approx(0.0, abs=1e-12)


def test_closing_heading_is_continuous_at_the_horizon_and_handles_a_runaway() -> None:
    r, v, u = (300.0, 50.0), (1.0, 1.0), 4.0
    _, tau = closing_heading(*r, *v, u, 1e9)
    assert tau is not None
    a, _ = closing_heading(*r, *v, u, tau * (1.0 + 1e-9))
    b, none = closing_heading(*r, *v, u, tau * (1.0 - 1e-9))
    assert none is None
    assert abs(wrap_pi(a - b)) < 1e-6
    # a faster contact running away: never reachable, aim at its point at the horizon
    chi, tau = closing_heading(100.0, 0.0, 5.0, 1.0, 3.0, 60.0)
    assert tau is None
    assert chi == pytest.approx(math.atan2(60.0, 400.0))


def test_closing_region_runs_at_full_speed_on_the_intercept_course() -> None:
    c = MoosTrail(Formation(50.0, 180.0), L, planar=True)
    cmd = north_contact(c, [-250.0, 100.0, 0.0])
    assert c.region is R.CLOSING
    assert cmd.speed == pytest.approx(L.u_max)
    chi, tau = closing_heading(200.0, -100.0, 2.0, 0.0, L.u_max, 60.0)
    assert tau is not None and c.intercept_time == pytest.approx(tau)
    assert cmd.course == pytest.approx(chi % (2 * math.pi))


# -- extrapolation ------------------------------------------------------------------------------


def test_extrapolation_full_speed_then_decaying_to_zero() -> None:
    assert extrapolate_contact(10.0, 2.0, 15.0, 30.0) == pytest.approx((20.0, 2.0))
    assert extrapolate_contact(15.0, 2.0, 15.0, 30.0) == pytest.approx((30.0, 2.0))
    assert extrapolate_contact(22.5, 2.0, 15.0, 30.0) == pytest.approx((41.25, 1.0))
    assert extrapolate_contact(30.0, 2.0, 15.0, 30.0) == pytest.approx((45.0, 0.0))
    assert extrapolate_contact(400.0, 2.0, 15.0, 30.0) == pytest.approx((45.0, 0.0))
    assert extrapolate_contact(-0.5, 2.0, 15.0, 30.0) == pytest.approx((-1.0, 2.0))
    assert extrapolate_contact(20.0, 2.0, 15.0, 15.0) == pytest.approx((30.0, 0.0))  # no decay
    # the distance is the integral of the speed
    ages = np.linspace(0.0, 40.0, 40_001)
    speeds = np.array([extrapolate_contact(a, 2.0, 15.0, 30.0)[1] for a in ages])
    integral = float(np.sum(0.5 * (speeds[1:] + speeds[:-1]) * np.diff(ages)))
    assert integral == pytest.approx(45.0, abs=1e-6)


def test_controller_extrapolates_along_the_heading_with_decay() -> None:
    c = MoosTrail(Formation(20.0, 180.0), L, MoosTrailParams(timeout=60.0), planar=True)
    m = LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [0.0, 2.0, 0.0], heading=math.pi / 2)  # east
    c.update(0.0, own([0.0, -100.0, 0.0]), m)
    for age, east, speed in [(10.0, 20.0, 2.0), (22.5, 41.25, 1.0), (30.0, 45.0, 0.0)]:
        cmd = c.update(age, own([0.0, -100.0, 0.0]), None)
        assert c.contact_position == pytest.approx((0.0, east, 0.0), abs=1e-9)
        assert c.contact_speed == pytest.approx(speed)
        assert c.target == pytest.approx((0.0, east - 20.0, 0.0), abs=1e-9)
        assert cmd.status is S.PREDICTING
    cmd = c.update(59.0, own([0.0, 25.0, 0.0]), None)  # frozen contact, ownship on the point
    assert c.region is R.SHADOW and cmd.speed == 0.0
    assert c.update(60.5, own([0.0, 25.0, 0.0]), None).status is S.LOST


# -- closed loop, timeout, report handling ---------------------------------------------------


@pytest.mark.parametrize(
    ("formation", "planar", "with_velocity"),
    [
        pytest.param(Formation(30.0, 180.0), True, True, id="usv-behind"),
        pytest.param(Formation(40.0, 225.0), True, False, id="usv-position-only"),
        pytest.param(Formation(30.0, 150.0, -15.0), False, True, id="auv-below"),
    ],
)
def test_closed_loop_settles_within_radius_of_the_slot(
    formation: Formation, planar: bool, with_velocity: bool
) -> None:
    c = MoosTrail(formation, Limits(3.0), planar=planar)
    leader = straight((1.2, 1.0, 0.0), (0.0, 0.0, 10.0))
    ts, errs, cmds = fly(c, leader, [-150.0, 100.0, 0.0], 500.0, with_velocity=with_velocity)
    assert np.linalg.norm(errs[0][:2]) > 150.0
    tail = [e for t, e in zip(ts, errs, strict=True) if t >= 400.0]
    horiz = np.array([np.hypot(e[0], e[1]) for e in tail])
    # BHV_Trail stops correcting inside `radius` (5 m): it shadows wherever it entered
    assert horiz.max() < c.params.radius + 0.5
    assert c.region is R.SHADOW
    assert cmds[-1].speed == pytest.approx(math.hypot(1.2, 1.0), rel=0.05)
    assert {cmd.status for cmd in cmds[1:]} == {S.TRACKING}
    if planar:
        assert all(cmd.vertical_rate == 0.0 for cmd in cmds)
    else:
        assert max(abs(e[2]) for e in tail) < 0.05  # the depth P term holds the slot depth


def test_timeout_lost_zero_and_recovery() -> None:
    c = MoosTrail(Formation(30.0, 180.0), Limits(3.0), planar=True)
    leader = straight((1.5, 0.0, 0.0))
    ts, errs, cmds = fly(c, leader, [-40.0, 10.0, 0.0], 200.0, silent=(100.0, 110.0))
    last = 99.9
    for t, cmd in zip(ts, cmds, strict=True):
        if 100.0 <= t < 110.0:
            age = t - last
            if age <= 1.0 + 1e-9:
                assert cmd.status is S.TRACKING
            elif age <= 3.0 + 1e-9:
                assert cmd.status is S.PREDICTING
                assert cmd.speed > 1.0  # still trailing the extrapolated contact
            elif age > 3.0 + 1e-6:
                assert cmd.status is S.LOST
                assert np.all(cmd.velocity == 0.0)
    assert cmds[ts.index(110.0)].status is S.TRACKING
    assert c.counts[V.INITIALISED] == 2
    tail = [np.hypot(e[0], e[1]) for t, e in zip(ts, errs, strict=True) if t >= 180.0]
    assert max(tail) < c.params.radius + 0.5


def test_no_data_is_lost_with_zero_velocity() -> None:
    c = MoosTrail(Formation(30.0, 180.0), L)
    for t in (0.0, 1.0, 10.0):
        cmd = c.update(t, own([1.0, 2.0, 3.0]), None)
        assert cmd.status is S.LOST and np.all(cmd.velocity == 0.0)
        assert c.region is None and c.target is None


def test_out_of_order_duplicate_nan_and_huge_reports_are_ignored_and_counted() -> None:
    c = MoosTrail(Formation(30.0, 180.0), L, planar=True)
    o = own([-100.0, 0.0, 0.0])
    c.update(0.0, o, LeaderMeasurement(0.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], heading=0.0))
    c.update(1.0, o, LeaderMeasurement(1.0, [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], heading=0.0))
    target = c.target
    junk = [
        LeaderMeasurement(0.5, [99.0, 0.0, 0.0], [1.0, 0.0, 0.0]),  # out of order
        LeaderMeasurement(1.0, [99.0, 0.0, 0.0], [1.0, 0.0, 0.0]),  # duplicate
        LeaderMeasurement(1.0 + 1e-9, [math.nan, 0.0, 0.0]),
        LeaderMeasurement(1.0 + 1e-9, [0.0, 0.0, 0.0], heading=math.inf),
        LeaderMeasurement(1.0 + 1e-9, [0.0, 2e9, 0.0]),  # beyond what we carry
        LeaderMeasurement(1e9, [0.0, 0.0, 0.0]),  # far future
    ]
    c.update(1.0, o, junk)
    assert c.target == target
    counts = c.counts
    assert counts[V.OUT_OF_ORDER] == 1 and counts[V.DUPLICATE] == 1
    assert counts[V.NON_FINITE] == 3 and counts[V.OUTLIER] == 1
    assert counts[V.ACCEPTED] == 1 and counts[V.INITIALISED] == 1


# -- configuration ----------------------------------------------------------------------------


def test_formation_maps_to_trail_parameters_and_set_formation_moves_the_point() -> None:
    c = MoosTrail(Formation(30.0, 270.0), L, planar=True)
    assert (c.params.trail_range, c.params.trail_angle_deg) == (30.0, 270.0)
    d = MoosTrailParams()  # upstream defaults
    assert (d.trail_range, d.trail_angle_deg, d.radius, d.nm_radius) == (50.0, 180.0, 5.0, 20.0)
    assert (d.decay_start, d.decay_end, d.closing_horizon) == (15.0, 30.0, 60.0)
    assert MoosTrailParams(trail_angle_deg=-90.0).trail_angle_deg == 270.0
    north_contact(c, [0.0, -100.0, 0.0])
    assert c.target == pytest.approx((0.0, -30.0, 0.0), abs=1e-9)
    c.set_formation(Formation(10.0, 90.0))
    assert c.formation == Formation(10.0, 90.0)
    assert (c.params.trail_range, c.params.trail_angle_deg) == (10.0, 90.0)
    north_contact(c, [0.0, -100.0, 0.0], t=0.1)
    assert c.target == pytest.approx((0.0, 10.0, 0.0), abs=1e-9)
    with pytest.raises(TypeError, match="formation"):
        c.set_formation("astern")  # type: ignore[arg-type]
    c2 = MoosTrail.from_params(MoosTrailParams(trail_range=25.0, trail_angle_deg=200.0), L)
    assert c2.formation == Formation(25.0, 200.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"trail_range": -1.0}, "trail_range"),
        ({"radius": -1.0}, "radius"),
        ({"nm_radius": 4.0}, "nm_radius must be ≥"),
        ({"nm_radius": 0.0, "radius": 0.0}, "nm_radius"),
        ({"decay_start": 20.0, "decay_end": 10.0}, "decay_end must be ≥"),
        ({"closing_horizon": 0.0}, "closing_horizon"),
        ({"trail_angle_deg": math.inf}, "trail_angle_deg"),
        ({"timeout": 1.0, "stale_after": 2.0}, "stale_after"),
    ],
)
def test_params_are_validated_naming_the_field(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        MoosTrailParams(**kwargs)  # type: ignore[arg-type]


def test_constructor_type_errors() -> None:
    with pytest.raises(TypeError, match="params"):
        MoosTrail(Formation(30.0, 180.0), L, {"radius": 5})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="limits"):
        MoosTrail(Formation(30.0, 180.0), 3.0)  # type: ignore[arg-type]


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
        t += draw(st.sampled_from([0.0, 0.1, 1.0, 3.5, 20.0]))
        c = st.one_of(st.floats(-1e3, 1e3), _finite)
        o = VehicleState(
            np.array([draw(c) for _ in range(3)]), np.array([draw(c) for _ in range(3)])
        )
        n = draw(st.integers(0, 3))
        leader = None if n == 0 else [draw(_report(t)) for _ in range(n)]
        steps.append((t, o, leader))
    return steps


@given(_episode(), formations(), limits(), st.booleans(), st.sampled_from([3.0, 40.0]))
def test_hostile_inputs_never_give_nan_or_exceed_u_max(
    episode: list[tuple[float, VehicleState, object]],
    formation: Formation,
    limit: Limits,
    planar: bool,
    timeout: float,
) -> None:
    c = MoosTrail(formation, limit, MoosTrailParams(timeout=timeout), planar=planar)
    for t, o, leader in episode:
        cmd = c.update(t, o, leader)  # type: ignore[arg-type]
        assert cmd.t == t
        assert np.all(np.isfinite(cmd.velocity))
        assert math.isfinite(cmd.course) and 0.0 <= cmd.course < 2.0 * math.pi
        assert math.hypot(*cmd.velocity) <= limit.u_max * (1.0 + 1e-12)
        if planar:
            assert cmd.vertical_rate == 0.0
    assert c.non_finite_commands == 0
