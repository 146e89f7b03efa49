"""Leader behaviours (LOS routes, lawnmower, scripted) and prescribed trajectories."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from flexfollow.controller import Controller
from flexfollow.geodesy import geodetic_to_ned, local_level_to_geodetic
from flexfollow.sim.leaders import (
    Circle,
    ConstantVelocity,
    Lawnmower,
    RecordedTrack,
    Scripted,
    ScriptEntry,
    TrackFormatError,
    Trajectory,
    WaypointRoute,
)
from flexfollow.state import Command, VehicleState

# --------------------------------------------------------------------------
# Test doubles: kinematic vehicles integrated with explicit Euler.


def _state(p: np.ndarray, v: np.ndarray, heading: float = 0.0) -> VehicleState:
    return VehicleState(p.copy(), v.copy(), heading, 0.0)


def fly_point(
    behaviour: WaypointRoute | Scripted, p0: list[float], duration: float, dt: float = 0.1
) -> tuple[np.ndarray, list[Command]]:
    """A point whose velocity equals the command instantly."""
    p = np.array(p0, dtype=float)
    v = np.zeros(3)
    path, cmds = [p.copy()], []
    for k in range(round(duration / dt)):
        cmd = behaviour.update(k * dt, _state(p, v), None)
        v = cmd.velocity.copy()
        p = p + dt * v
        path.append(p.copy())
        cmds.append(cmd)
    return np.array(path), cmds


def fly_unicycle(
    route: WaypointRoute,
    p0: list[float],
    heading: float,
    duration: float,
    r_max: float,
    dt: float = 0.05,
) -> tuple[np.ndarray, list[tuple[int, np.ndarray]]]:
    """Constant-speed-command unicycle whose course turns at most r_max [rad/s]."""
    p = np.array(p0, dtype=float)
    psi = heading
    switches: list[tuple[int, np.ndarray]] = []
    path = [p.copy()]
    leg = route.active_leg
    for k in range(round(duration / dt)):
        v = np.array([math.cos(psi), math.sin(psi), 0.0])
        cmd = route.update(k * dt, _state(p, v, psi), None)
        if route.active_leg != leg or (route.finished and leg >= 0):
            switches.append((leg, p.copy()))
            leg = -1 if route.finished else route.active_leg
        err = (cmd.course - psi + math.pi) % (2 * math.pi) - math.pi
        psi += max(-r_max * dt, min(r_max * dt, err))
        p = p + dt * cmd.speed * np.array([math.cos(psi), math.sin(psi), 0.0])
        path.append(p.copy())
        if route.finished:
            break
    return np.array(path), switches


# --------------------------------------------------------------------------
# WaypointRoute


def test_route_is_a_controller() -> None:
    route = WaypointRoute([[0, 0], [100, 0]], 1.0, 10.0, 5.0)
    assert isinstance(route, Controller)
    assert isinstance(Scripted([ScriptEntry(0.0, 0.0, 1.0)]), Controller)


@pytest.mark.parametrize("offset", [-30.0, 25.0])
def test_los_converges_to_the_path(offset: float) -> None:
    lookahead, speed = 12.0, 2.0
    route = WaypointRoute([[0, 0], [400, 400]], speed, lookahead, 5.0)
    direction = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    normal = np.array([-1.0, 1.0, 0.0]) / math.sqrt(2.0)  # starboard of a NE leg
    start = offset * normal
    path, cmds = fly_point(route, list(start), 150.0)
    e = (path - 0.0) @ normal
    assert abs(e[0] - offset) < 1e-9
    # LOS: ė = −U e / √(e² + Δ²): |e| decreases monotonically, no overshoot.
    assert np.all(np.diff(np.abs(e)) <= 1e-9)
    assert np.all(np.sign(e[np.abs(e) > 1e-6]) == np.sign(offset))
    assert abs(e[-1]) < 0.05
    # First command: course = path angle + atan(−e/Δ).
    expected = math.atan2(1.0, 1.0) + math.atan(-offset / lookahead)
    assert cmds[0].course == pytest.approx(expected % (2 * math.pi), abs=1e-12)
    assert cmds[0].speed == pytest.approx(speed)
    # Along-track progress is made throughout.
    assert np.all(np.diff(path @ direction) > 0.0)


def test_turns_at_waypoints_within_acceptance_radius() -> None:
    radius = 8.0
    wps = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 150.0], [0.0, 150.0], [0.0, 40.0]])
    route = WaypointRoute(wps, 2.0, 15.0, radius)
    path, switches = fly_unicycle(route, [0.0, -5.0, 0.0], 0.0, 800.0, math.radians(10.0))
    assert route.finished
    assert [leg for leg, _ in switches] == list(range(len(wps) - 1))
    for leg, where in switches:
        assert np.hypot(*(where[:2] - wps[leg + 1])) <= radius + 2.0 * 0.05  # one step of travel
    # The vehicle actually went round: each waypoint was passed closely.
    for wp in wps[1:]:
        assert np.min(np.hypot(*(path[:, :2] - wp).T)) <= radius


def test_finished_route_holds_last_course_at_zero_speed() -> None:
    route = WaypointRoute([[0, 0], [50, 0], [50, 50]], 1.5, 10.0, 3.0)
    _, cmds = fly_point(route, [0.0, 0.0, 0.0], 120.0)
    assert route.finished
    last = cmds[-1]
    assert last.speed == 0.0
    assert last.course == pytest.approx(math.pi / 2)
    assert np.all(last.velocity == 0.0)
    route.reset()
    assert not route.finished and route.active_leg == 0


def test_loop_route_wraps_and_never_finishes() -> None:
    sq = [[0, 0], [60, 0], [60, 60], [0, 60]]
    route = WaypointRoute(sq, [1.0, 2.0, 3.0, 4.0], 8.0, 4.0, loop=True)
    legs = []
    p = np.zeros(3)
    for k in range(3000):
        cmd = route.update(k * 0.1, _state(p, np.zeros(3)), None)
        legs.append(route.active_leg)
        assert cmd.speed == pytest.approx([1.0, 2.0, 3.0, 4.0][route.active_leg])
        p = p + 0.1 * cmd.velocity
    assert not route.finished
    transitions = [b for a, b in itertools.pairwise(legs) if a != b]
    assert transitions[:5] == [1, 2, 3, 0, 1]


def test_missed_acceptance_circle_still_switches() -> None:
    route = WaypointRoute([[0, 0], [100, 0], [100, 100]], 1.0, 10.0, 1.0)
    # Beyond the end of leg 0, far outside its acceptance circle.
    route.update(0.0, _state(np.array([130.0, -40.0, 0.0]), np.zeros(3)), None)
    assert route.active_leg == 1


def test_three_d_route_tracks_depth_with_limited_rate() -> None:
    max_rate = 0.3
    route = WaypointRoute(
        [[0, 0, 0], [300, 0, 30], [600, 0, 30]], 1.5, 10.0, 5.0, max_vertical_rate=max_rate
    )
    path, cmds = fly_point(route, [0.0, 0.0, 5.0], 390.0)
    rates = np.array([c.vertical_rate for c in cmds])
    assert np.max(np.abs(rates)) <= max_rate + 1e-12
    # Near the middle of the slope leg the depth follows the interpolated profile.
    k = int(np.argmin(np.abs(path[:, 0] - 250.0)))
    assert path[k, 2] == pytest.approx(30.0 * path[k, 0] / 300.0, abs=0.2)
    # On the level leg it settles at the waypoint depth.
    assert path[-1, 2] == pytest.approx(30.0, abs=0.05)


def test_two_column_route_commands_no_vertical_rate() -> None:
    route = WaypointRoute([[0, 0], [100, 0]], 1.0, 10.0, 5.0)
    cmd = route.update(0.0, _state(np.array([0.0, 3.0, 12.0]), np.zeros(3)), None)
    assert cmd.vertical_rate == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"speeds": [1.0, 2.0]}, r"speeds.*1 .*got 2"),
        ({"speeds": -1.0}, r"WaypointRoute\.speeds.*-1"),
        ({"lookahead": 0.0}, r"WaypointRoute\.lookahead.*0"),
        ({"acceptance_radius": float("nan")}, r"acceptance_radius.*nan"),
        ({"waypoints": [[0, 0]]}, r"waypoints.*shape"),
        ({"waypoints": [[0, 0], [0, 0]]}, r"waypoints 0 and 1 must differ"),
    ],
)
def test_route_validation_names_the_field(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {
        "waypoints": [[0, 0], [10, 0]],
        "speeds": 1.0,
        "lookahead": 5.0,
        "acceptance_radius": 2.0,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        WaypointRoute(**args)  # type: ignore[arg-type]


# --------------------------------------------------------------------------
# Lawnmower


@pytest.mark.parametrize("side", ["starboard", "port"])
def test_lawnmower_geometry(side: str) -> None:
    heading, length, spacing, n = 30.0, 120.0, 25.0, 5
    origin = np.array([10.0, -20.0])
    mower = Lawnmower(
        origin,
        heading,
        length,
        spacing,
        n,
        1.2,
        lookahead=10.0,
        acceptance_radius=4.0,
        side=side,
    )
    wp = mower.waypoints[:, :2]
    assert wp.shape == (2 * n, 2)
    np.testing.assert_allclose(wp[0], origin)
    fwd = np.array([math.cos(math.radians(heading)), math.sin(math.radians(heading))])
    for i in range(n):
        leg = wp[2 * i + 1] - wp[2 * i]
        assert np.linalg.norm(leg) == pytest.approx(length)
        np.testing.assert_allclose(leg / length, fwd * (1 if i % 2 == 0 else -1), atol=1e-12)
    for i in range(n - 1):
        transfer = wp[2 * i + 2] - wp[2 * i + 1]
        assert np.linalg.norm(transfer) == pytest.approx(spacing)
        assert abs(transfer @ fwd) < 1e-9
        # z of fwd × transfer (NED, z down): positive when the transfer goes to starboard.
        cross_down = fwd[0] * transfer[1] - fwd[1] * transfer[0]
        assert (cross_down > 0) == (side == "starboard")
    assert mower.n_legs == 2 * n - 1


def test_lawnmower_is_a_followable_route() -> None:
    mower = Lawnmower(
        [0.0, 0.0, 4.0],
        0.0,
        60.0,
        20.0,
        3,
        1.0,
        lookahead=8.0,
        acceptance_radius=3.0,
        transfer_speed=0.5,
    )
    assert mower.waypoints.shape == (6, 3) and np.all(mower.waypoints[:, 2] == 4.0)
    path, cmds = fly_point(mower, [0.0, 0.0, 4.0], 400.0)
    assert mower.finished
    assert {round(c.speed, 9) for c in cmds} == {1.0, 0.5, 0.0}
    assert np.hypot(*(path[-1, :2] - mower.waypoints[-1, :2])) <= 3.0 + 1e-9


def test_lawnmower_validation() -> None:
    with pytest.raises(ValueError, match=r"Lawnmower\.n_legs.*0"):
        Lawnmower([0, 0], 0, 10, 5, 0, 1.0, lookahead=5, acceptance_radius=2)
    with pytest.raises(ValueError, match=r"Lawnmower\.side.*'left'"):
        Lawnmower([0, 0], 0, 10, 5, 2, 1.0, lookahead=5, acceptance_radius=2, side="left")


# --------------------------------------------------------------------------
# Scripted


def test_scripted_orders_change_at_their_times() -> None:
    script = Scripted(
        [
            ScriptEntry(5.0, 90.0, 1.0, depth=10.0),
            ScriptEntry(20.0, 180.0, 2.0),
            ScriptEntry(40.0, 45.0, 0.5, depth=2.0),
        ],
        depth_gain=0.2,
        max_vertical_rate=0.25,
    )
    own = _state(np.array([0.0, 0.0, 0.0]), np.zeros(3))
    before = script.update(1.0, own, None)
    assert before.speed == 0.0 and before.course == pytest.approx(math.pi / 2)
    for t, course, speed in [
        (5.0, 90.0, 1.0),
        (19.9, 90.0, 1.0),
        (20.0, 180.0, 2.0),
        (41.0, 45.0, 0.5),
    ]:
        cmd = script.update(t, own, None)
        assert cmd.course == pytest.approx(math.radians(course))
        # The ordered speed is |ν|: a depth change takes its share from the horizontal.
        assert math.hypot(cmd.speed, cmd.vertical_rate) == pytest.approx(speed)
    # Depth: limited rate far away, proportional close by, target kept when None.
    assert script.update(6.0, own, None).vertical_rate == pytest.approx(0.25)
    near = _state(np.array([0.0, 0.0, 9.5]), np.zeros(3))
    assert script.update(25.0, near, None).vertical_rate == pytest.approx(0.2 * 0.5)
    deep = _state(np.array([0.0, 0.0, 9.5]), np.zeros(3))
    assert script.update(45.0, deep, None).vertical_rate == pytest.approx(-0.25)


def test_scripted_depth_converges_for_a_kinematic_auv() -> None:
    script = Scripted([ScriptEntry(0.0, 0.0, 1.0, depth=15.0)], max_vertical_rate=0.3)
    path, cmds = fly_point(script, [0.0, 0.0, 0.0], 200.0)
    assert path[-1, 2] == pytest.approx(15.0, abs=0.01)
    assert max(abs(c.vertical_rate) for c in cmds) <= 0.3


def test_scripted_validation() -> None:
    with pytest.raises(ValueError, match=r"strictly increasing.*schedule\[1\]\.t = 5\.0"):
        Scripted([ScriptEntry(5.0, 0.0, 1.0), ScriptEntry(5.0, 10.0, 1.0)])
    with pytest.raises(ValueError, match=r"ScriptEntry\.speed.*-2"):
        ScriptEntry(0.0, 0.0, -2.0)
    with pytest.raises(ValueError, match="at least one"):
        Scripted([])


# --------------------------------------------------------------------------
# Prescribed trajectories


def test_constant_velocity_is_exact() -> None:
    traj = ConstantVelocity((1.0, 2.0, 3.0), (0.5, -1.5, 0.1), t0=2.0)
    assert isinstance(traj, Trajectory)
    st = traj.state(12.0)
    np.testing.assert_allclose(st.position, [1.0 + 5.0, 2.0 - 15.0, 3.0 + 1.0])
    np.testing.assert_allclose(st.velocity, [0.5, -1.5, 0.1])
    assert st.heading == pytest.approx(math.atan2(-1.5, 0.5) % (2 * math.pi))
    assert st.yaw_rate == 0.0
    times = np.linspace(0.0, 30.0, 7)
    pos, vel = traj.sample(times)
    for k, t in enumerate(times):
        np.testing.assert_allclose(pos[k], traj.state(float(t)).position)
    assert np.all(vel == np.array([0.5, -1.5, 0.1]))


@pytest.mark.parametrize("clockwise", [True, False])
def test_circle_is_exact(clockwise: bool) -> None:
    centre, r, u = (100.0, -50.0, 2.0), 40.0, 3.0
    circ = Circle(centre, r, u, clockwise=clockwise, start_angle_deg=30.0)
    assert isinstance(circ, Trajectory)
    s0 = circ.state(0.0)
    bearing = math.radians(30.0)
    np.testing.assert_allclose(
        s0.position, [100.0 + r * math.cos(bearing), -50.0 + r * math.sin(bearing), 2.0]
    )
    times = np.linspace(0.0, 200.0, 2001)
    pos, vel = circ.sample(times)
    rel = pos - np.array(centre)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), r)
    np.testing.assert_allclose(np.linalg.norm(vel, axis=1), u)
    np.testing.assert_allclose(np.sum(rel * vel, axis=1), 0.0, atol=1e-9)
    # Sense of rotation (NED seen from above: clockwise = north → east).
    cross_down = rel[:, 0] * vel[:, 1] - rel[:, 1] * vel[:, 0]
    assert np.all((cross_down > 0) == clockwise)
    # Velocity is the derivative of position.
    fd = (pos[2:] - pos[:-2]) / (times[2] - times[0])
    np.testing.assert_allclose(fd, vel[1:-1], atol=u * (u / r * 0.1) ** 2)
    # Period and scalar/vectorised agreement.
    period = 2 * math.pi * r / u
    np.testing.assert_allclose(circ.state(period).position, s0.position, atol=1e-9)
    for t in (0.0, 17.3, 123.0):
        st = circ.state(t)
        k = round(t / 0.1)
        if abs(times[k] - t) < 1e-12:
            np.testing.assert_allclose(st.position, pos[k])
        assert st.heading == pytest.approx(
            math.atan2(st.velocity[1], st.velocity[0]) % (2 * math.pi)
        )
        assert st.yaw_rate == pytest.approx((u / r) * (1 if clockwise else -1))


def test_trajectory_state_refuses_non_finite_time() -> None:
    with pytest.raises(ValueError, match="nan"):
        Circle((0, 0, 0), 5.0, 1.0).state(float("nan"))


def test_recorded_track_interpolates_a_circle_smoothly() -> None:
    circ = Circle((0.0, 0.0, 0.0), 50.0, 2.5, start_angle_deg=10.0)
    h = 0.5
    times = np.arange(0.0, 60.0 + h / 2, h)
    pos, _ = circ.sample(times)
    track = RecordedTrack(times, pos)
    mid = 0.5 * (times[10] + times[11])
    st = track.state(float(mid))
    true_p, true_v = circ.sample(np.array([mid]))
    # A cubic between fixes 1.25 m apart on a 50 m circle: mm-level position, cm/s velocity.
    assert np.linalg.norm(st.position - true_p[0]) < 2e-3
    assert np.linalg.norm(st.velocity - true_v[0]) < 0.02
    assert st.yaw_rate == pytest.approx(2.5 / 50.0, rel=0.05)
    spos, svel = track.sample(np.array([mid, times[3]]))
    np.testing.assert_allclose(spos[0], st.position)
    np.testing.assert_allclose(spos[1], pos[3], atol=1e-12)
    np.testing.assert_allclose(svel[0], st.velocity)


def _minutes_apart() -> RecordedTrack:
    """A ship's AIS-like fixes 2-5 min apart along a curving, stopping track."""
    rng = np.random.default_rng(7)
    times = np.cumsum(np.r_[0.0, rng.uniform(120.0, 300.0, 24)])
    course = np.cumsum(rng.normal(0.0, 0.5, times.size))
    steps = (
        np.column_stack([np.cos(course), np.sin(course)])
        * 5.0
        * np.r_[0.0, np.diff(times)][:, None]
    )
    steps[9] = 0.0  # a stop: two equal fixes
    return RecordedTrack(times, np.cumsum(steps, axis=0))


def test_recorded_velocity_is_the_derivative_of_the_replayed_position() -> None:
    track = _minutes_apart()
    tq = np.linspace(track.start_time + 1.0, track.end_time - 1.0, 4001)
    eps = 1e-3
    for t in tq[::40]:
        st = track.state(float(t))
        ahead, behind = track.state(float(t) + eps), track.state(float(t) - eps)
        numeric = (ahead.position - behind.position) / (2 * eps)
        np.testing.assert_allclose(st.velocity, numeric, atol=1e-5)
        course = (ahead.heading - behind.heading + math.pi) % (2 * math.pi) - math.pi
        if np.hypot(*st.velocity[:2]) > 0.1:
            assert st.yaw_rate == pytest.approx(course / (2 * eps), abs=1e-5)
    pos, vel = track.sample(tq)
    for k in (0, 1234, 4000):
        st = track.state(float(tq[k]))
        np.testing.assert_allclose(pos[k], st.position, atol=1e-9)
        np.testing.assert_allclose(vel[k], st.velocity, atol=1e-12)


def test_sparse_fixes_drive_no_loops_or_reversals() -> None:
    track = _minutes_apart()
    p = track.positions
    for i in range(p.shape[0] - 1):
        ts = np.linspace(track.times[i], track.times[i + 1], 200)
        pos, vel = track.sample(ts)
        chord = p[i + 1] - p[i]
        # Never backwards along the line between the two fixes, never outside their box.
        assert np.all(vel @ chord >= -1e-12), i
        lo, hi = np.minimum(p[i], p[i + 1]), np.maximum(p[i], p[i + 1])
        assert np.all(pos >= lo - 1e-9) and np.all(pos <= hi + 1e-9), i
    # The stop: two equal fixes hold still in between.
    _, vel = track.sample(np.linspace(track.times[8], track.times[9], 50))
    np.testing.assert_allclose(vel, 0.0, atol=1e-12)


def test_recorded_track_parks_outside_its_time_span() -> None:
    track = RecordedTrack([1.0, 2.0, 4.0], [[0, 0, 0], [1, 1, 0], [3, 3, 0]])
    for t, k in [(0.0, 0), (10.0, 2)]:
        st = track.state(t)
        np.testing.assert_allclose(st.position, track.positions[k])
        assert np.all(st.velocity == 0.0)
    _, vel = track.sample([0.0, 10.0])
    assert np.all(vel == 0.0)
    np.testing.assert_allclose(track.state(4.0).velocity, track.velocities[2])


def test_recorded_track_constructor_validation() -> None:
    with pytest.raises(ValueError, match=r"strictly increasing.*times\[2\] = 1\.5"):
        RecordedTrack([0.0, 2.0, 1.5], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="T ≥ 2"):
        RecordedTrack([0.0], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="positions must have shape"):
        RecordedTrack([0.0, 1.0], np.zeros((3, 3)))


# --------------------------------------------------------------------------
# CSV files


def _ned_track() -> RecordedTrack:
    circ = Circle((200.0, 300.0, 0.0), 80.0, 3.0)
    times = np.linspace(0.0, 100.0, 41)
    pos, _ = circ.sample(times)
    pos[:, 2] = np.linspace(-2.0, 5.0, times.size)
    return RecordedTrack(times, pos)


def test_csv_round_trip_local(tmp_path: Path) -> None:
    track = _ned_track()
    f = tmp_path / "track.csv"
    track.to_csv(f)
    assert f.read_text().splitlines()[0] == "t,x,y,z"
    back = RecordedTrack.from_csv(f)
    np.testing.assert_array_equal(back.times, track.times)
    np.testing.assert_array_equal(back.positions, track.positions)


def test_csv_round_trip_geodetic(tmp_path: Path) -> None:
    track = _ned_track()
    ref = (63.43, 10.39, 12.0)
    f = tmp_path / "geo.csv"
    track.to_csv(f, reference=ref)
    assert f.read_text().splitlines()[0] == "t,lat,lon,alt"
    back = RecordedTrack.from_csv(f, reference=ref)
    np.testing.assert_array_equal(back.times, track.times)
    assert np.max(np.linalg.norm(back.positions - track.positions, axis=1)) < 1e-3


def test_csv_geodetic_defaults_to_first_row_and_a_surface_track_stays_at_z0(
    tmp_path: Path,
) -> None:
    ref = (59.9, 10.7, 0.0)
    ned = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 0.0], [250.0, 80.0, 0.0]])
    lat, lon, _ = local_level_to_geodetic(ned, ref)
    f = tmp_path / "latlon.csv"
    lines = ["# recorded by a test", "T, Lat, Lon, speed"]
    lines += [
        f"{t!r},{float(a)!r},{float(o)!r},1.0"
        for t, a, o in zip([0.0, 1.0, 2.5], lat, lon, strict=True)
    ]
    f.write_text("\n".join(lines) + "\n")
    track = RecordedTrack.from_csv(f)
    np.testing.assert_allclose(track.positions, ned, atol=1e-6)
    assert track.start_utc is None


def test_a_100_km_surface_track_without_alt_stays_on_the_surface(tmp_path: Path) -> None:
    ref = (58.0, 5.0, 0.0)
    n = 121
    ned = np.column_stack(
        [np.linspace(0.0, 90_000.0, n), np.linspace(0.0, 60_000.0, n) ** 1.02, np.zeros(n)]
    )
    assert np.linalg.norm(ned[-1, :2]) > 100_000.0
    lat, lon, _ = local_level_to_geodetic(ned, ref)
    # The tangent plane would put the last fix hundreds of metres below the surface.
    assert geodetic_to_ned(lat[-1], lon[-1], 0.0, ref)[2] > 700.0
    f = tmp_path / "long.csv"
    rows = [
        f"{60.0 * k!r},{float(a)!r},{float(o)!r}"
        for k, (a, o) in enumerate(zip(lat, lon, strict=True))
    ]
    f.write_text("t,lat,lon\n" + "\n".join(rows) + "\n")
    track = RecordedTrack.from_csv(f)
    np.testing.assert_allclose(track.positions[:, 2], 0.0, atol=1e-9)
    pos, vel = track.sample(np.linspace(0.0, track.end_time, 5000))
    np.testing.assert_allclose(pos[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(vel[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(track.positions[:, :2], ned[:, :2], atol=1e-6)
    # With an alt column the height is kept: 30 m below the reference's is z = 30.
    f.write_text("t,lat,lon,alt\n" + "\n".join(r + ",-30.0" for r in rows) + "\n")
    deep = RecordedTrack.from_csv(f, reference=ref)
    np.testing.assert_allclose(deep.positions[:, 2], 30.0, atol=1e-9)


def test_csv_utc_column_gives_seconds_and_the_start_instant(tmp_path: Path) -> None:
    f = tmp_path / "ais.csv"
    f.write_text(
        "utc,x,y\n2024-05-01T12:00:00Z,0,0\n2024-05-01T12:03:00.5+00:00,300,0\n"
        "2024-05-01T14:06:00+02:00,600,10\n"
    )
    track = RecordedTrack.from_csv(f)
    np.testing.assert_allclose(track.times, [0.0, 180.5, 360.0])
    assert track.start_utc == 1_714_564_800 * 10**9
    f.write_text("utc,x,y\n2024-05-01T12:00:00,0,0\nyesterday,1,1\n")
    with pytest.raises(TrackFormatError, match=r"line 3, column 'utc'.*not an ISO 8601"):
        RecordedTrack.from_csv(f)


def test_csv_local_without_z(tmp_path: Path) -> None:
    f = tmp_path / "xy.csv"
    f.write_text("t,x,y\n0,0,0\n1,2,0\n\n2,4,1\n")
    track = RecordedTrack.from_csv(f)
    np.testing.assert_allclose(track.positions[:, 2], 0.0)
    np.testing.assert_allclose(track.velocities[0], [2.0, 0.0, 0.0])


GOOD_ROWS = ["0,63.0,10.0,0", "1,63.0001,10.0,0", "2,63.0002,10.0,0", "3,63.0003,10.0,0"]


@pytest.mark.parametrize(
    ("lines", "bad_line", "column", "fragment"),
    [
        # Bad number on the 7th line (header + comment + 4 good rows + bad).
        (["t,lat,lon,alt", "# c", *GOOD_ROWS, "4,abc,10.0,0"], 7, "lat", "'abc' is not a number"),
        (["t,lat,lon,alt", *GOOD_ROWS, "4,63.0004,10.0,nan"], 6, "alt", "'nan' is not a finite"),
        (["t,lat,lon,alt", *GOOD_ROWS[:2], "0.5,63.0,10.0,0"], 4, "t", "strictly increasing"),
        (
            ["t,lat,lon,alt", *GOOD_ROWS[:3], "2,63.0,10.0,0"],
            5,
            "t",
            "'2' is not after '2' (line 4)",
        ),
        (["t,lat,lon,alt", GOOD_ROWS[0], "1,63.0,10.0"], 3, None, "expected 4 fields"),
        (["t,lat,lon,alt", GOOD_ROWS[0], "1,95.0,10.0,0"], 3, "lat", "outside [-90, 90]"),
        (["t,x,y", "0,0,0", "", "1,1,x1"], 4, "y", "'x1' is not a number"),
        (["t,x,z", "0,0,0", "1,1,1"], 1, None, "missing column(s) 'y'"),
        (["time,lat,lon", "0,63,10", "1,63,10"], 1, None, "missing column(s) 't'"),
        (["t,x,y,lat", "0,0,0,63", "1,1,1,63"], 1, None, "mixes local"),
    ],
)
def test_malformed_csv_names_file_line_and_column(
    tmp_path: Path, lines: list[str], bad_line: int, column: str | None, fragment: str
) -> None:
    f = tmp_path / "track.csv"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(TrackFormatError) as info:
        RecordedTrack.from_csv(f)
    msg = str(info.value)
    where = f"track.csv line {bad_line}" + (f", column {column!r}" if column else "")
    assert where in msg, msg
    assert fragment in msg, msg
    assert info.value.line == bad_line and info.value.column == column
    assert str(f) in msg


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("t,x,y\n0,1,2\n", "at least 2 data rows, got 1"),
        ("", "no header"),
        ("\n# only\n", "no header"),
    ],
)
def test_csv_whole_file_problems(tmp_path: Path, text: str, fragment: str) -> None:
    f = tmp_path / "short.csv"
    f.write_text(text)
    with pytest.raises(TrackFormatError, match=r"short\.csv") as info:
        RecordedTrack.from_csv(f)
    assert fragment in str(info.value)
    assert info.value.line is None


def test_a_follower_of_fixes_minutes_apart_holds_its_slot_without_weaving() -> None:
    from flexfollow import Follower, Formation, Gains, Limits, metrics
    from flexfollow.sim.world import Body, World
    from flexfollow.vehicles.usv import otter

    rng = np.random.default_rng(7)
    times = np.cumsum(np.r_[0.0, rng.uniform(120.0, 300.0, 12)])  # a fix every 2-5 min
    course = np.cumsum(rng.normal(0.0, 0.5, times.size))
    hops = (
        np.column_stack([np.cos(course), np.sin(course)])
        * 1.2
        * np.r_[0.0, np.diff(times)][:, None]
    )
    track = RecordedTrack(times, np.cumsum(hops, axis=0))
    follower = Follower(Formation(40.0, 270.0), Gains.paper(), Limits(2.5), planar=True)
    result = World(
        [
            Body("ship", trajectory=track),
            Body("usv", otter(0.5), follower, position=[0.0, -40.0, 0.0], speed=1.2, leader="ship"),
        ]
    ).run(float(times[-1]))
    t, vs, vf = result.time, result["ship"].velocity, result["usv"].velocity
    late = (t > 300.0) & (t < times[-1] - 1.0)
    diff = np.degrees(np.arctan2(vf[:, 1], vf[:, 0]) - np.arctan2(vs[:, 1], vs[:, 0]))
    diff = (diff + 180.0) % 360.0 - 180.0
    # Told the leader's true motion, the follower steers parallel to it (the
    # old replay, linear positions with separately interpolated velocities,
    # gave 26° and a 10.5 m RMS error here).
    assert np.max(np.abs(diff[late])) < 10.0
    err = metrics.formation_error(result, "usv", window=(300.0, float(times[-1])))
    assert err.rms is not None and err.rms < 3.0


def test_routes_have_the_leg_capability_the_world_records_and_schedules_by() -> None:
    from flexfollow.controller import OnRoute

    route = WaypointRoute(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]), 1.0, 10.0, 5.0)
    assert isinstance(route, OnRoute) and route.active_leg == 0
    survey = Lawnmower((0.0, 0.0), 0.0, 100.0, 20.0, 3, 1.0, lookahead=10.0, acceptance_radius=5.0)
    assert isinstance(survey, OnRoute)


def test_a_track_with_a_byte_order_mark_reads_its_header(tmp_path: Path) -> None:
    """Excel's "CSV UTF-8" starts with a byte-order mark: it read as part of the
    first column's name ("missing column(s) 't': header is ['\\ufefft', 'x', 'y']")."""
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbft,x,y\n0,0,0\n10,5,0\n")
    track = RecordedTrack.from_csv(path)
    np.testing.assert_array_equal(track.state(10.0).position, [5.0, 0.0, 0.0])


def test_a_track_that_is_not_utf8_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "latin1.csv"
    path.write_bytes(b"t,x,y\n0,0,0\n# caf\xe9\n10,5,0\n")
    with pytest.raises(TrackFormatError) as info:
        RecordedTrack.from_csv(path)
    assert info.value.line == 3 and info.value.path == str(path)
    assert str(info.value).startswith(f"{path} line 3: not UTF-8 text: byte 0xe9 at column 6")
    # the column counts characters: "é" (two bytes in UTF-8) before the bad byte is one
    path.write_bytes("t,x,y\n0,0,0\n# é ".encode() + b"\xff\n10,5,0\n")
    with pytest.raises(TrackFormatError, match="byte 0xff at column 5"):
        RecordedTrack.from_csv(path)
