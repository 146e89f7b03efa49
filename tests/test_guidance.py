"""The guidance law: hand-computed steps, the design page's invariants, batching."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from flexfollow import (
    DirectionSource,
    Formation,
    Gains,
    Limits,
    Phase,
    Repulsion,
    guidance,
)
from flexfollow.geometry import rotation_matrix
from strategies import coord, formations, gains, limits, repulsions, vec3, vel_c

G = Gains(k0=5.0, kl=10.0, kp=0.5, ks=20.0)
L = Limits(u_max=4.0)
NORTH2 = np.array([2.0, 0.0, 0.0])
ORIGIN = np.zeros(3)


# -- hand-computed cases, step by step ----------------------------------------


def test_tail_chase_along_track() -> None:
    # Leader at the origin going north at 2 m/s; E is 10 m to starboard,
    # the follower 30 m behind E on the same line: l = (30, 0, 0).
    g = guidance([-30.0, 10.0, 0.0], ORIGIN, NORTH2, Formation(10.0, 90.0), G, L)
    np.testing.assert_allclose(g.formation_vector, [0.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.equilibrium, [0.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.error, [30.0, 0.0, 0.0], atol=1e-12)
    assert g.lookahead == pytest.approx(5.0 + 10.0 * math.exp(-9.0))
    np.testing.assert_allclose(g.follow_point, [g.lookahead, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.direction, [1.0, 0.0, 0.0], atol=1e-12)
    assert g.speed == pytest.approx(2.0 + 0.5 * 4.0 * 30.0 / math.sqrt(30.0**2 + 20.0**2))
    np.testing.assert_allclose(g.velocity, [g.speed, 0.0, 0.0], atol=1e-12)
    assert g.phase is Phase.APPROACH  # |l| = 30 ≥ k0 + kl = 15
    assert g.direction_source is DirectionSource.VELOCITY


def test_lateral_offset_mixes_leader_direction_and_error() -> None:
    # Follower at the leader's position, E 10 m to starboard: l = (0, 10, 0).
    g = guidance(ORIGIN, ORIGIN, NORTH2, Formation(10.0, 90.0), G, L)
    delta = 5.0 + 10.0 * math.exp(-1.0)
    w = np.array([delta, 10.0, 0.0])
    h = w / np.linalg.norm(w)
    e = 10.0 * h[1]
    assert g.lookahead == pytest.approx(delta)
    np.testing.assert_allclose(g.direction, h, rtol=1e-12)
    u = 2.0 * h[0] + 0.5 * 4.0 * e / math.sqrt(e * e + 400.0)
    assert g.speed == pytest.approx(u)
    np.testing.assert_allclose(g.velocity, u * h, rtol=1e-12)
    assert g.phase is Phase.ASSEMBLY  # ε_f = 1 < 10 < 15


def test_bearings_follow_the_compass_convention() -> None:
    # Ψ clockwise from the leader's course: 0 ahead, 90 starboard, 180 astern, 270 port.
    east = np.array([0.0, 3.0, 0.0])  # leader heading east: starboard is south
    cases = {0.0: [0, 20, 0], 90.0: [-20, 0, 0], 180.0: [0, -20, 0], 270.0: [20, 0, 0]}
    for bearing, expected in cases.items():
        d = guidance(ORIGIN, ORIGIN, east, Formation(20.0, bearing), G, L).formation_vector
        np.testing.assert_allclose(d, expected, atol=1e-12, err_msg=f"Ψ={bearing}")


def test_elevation_is_positive_up() -> None:
    g = guidance(ORIGIN, ORIGIN, NORTH2, Formation(10.0, 180.0, 30.0), G, L)
    np.testing.assert_allclose(
        g.formation_vector, [-10 * math.cos(math.radians(30)), 0.0, -5.0], atol=1e-12
    )


def test_elevation_survives_bearing_90() -> None:
    # The [reading] of eq. 1: bearing first, then elevation, so Φ is not lost at Ψ = 90°.
    g = guidance(ORIGIN, ORIGIN, NORTH2, Formation(10.0, 90.0, 30.0), G, L)
    np.testing.assert_allclose(
        g.formation_vector, [0.0, 10 * math.cos(math.radians(30)), -5.0], atol=1e-12
    )


def test_formation_vector_is_eq1_rotation_composition() -> None:
    # 𝐃 = D R(ẑ_f × b̂, Φ) R(ẑ_f, Ψ) x̂ with b̂ = R(ẑ_f, Ψ) x̂ (paper eqs. 1-2).
    vl = np.array([1.0, 2.0, -0.5])
    for bearing, elevation in [(30.0, 10.0), (200.0, -40.0), (270.0, 85.0)]:
        for frame in ("course", "velocity"):
            g = guidance(ORIGIN, ORIGIN, vl, Formation(7.0, bearing, elevation), G, L, frame=frame)
            x = g.forward
            y = np.cross([0.0, 0.0, 1.0], x)
            y /= np.linalg.norm(y)
            z = np.cross(x, y)
            b = rotation_matrix(z, math.radians(bearing)) @ x
            d = 7.0 * rotation_matrix(np.cross(z, b), math.radians(elevation)) @ b
            np.testing.assert_allclose(g.formation_vector, d, atol=1e-12)


def test_course_and_velocity_frames_for_a_climbing_leader() -> None:
    vl = np.array([3.0, 0.0, -4.0])  # 5 m/s, climbing at 4 m/s
    course = guidance(ORIGIN, ORIGIN, vl, Formation(10.0, 180.0), G, Limits(8.0))
    velocity = guidance(
        ORIGIN, ORIGIN, vl, Formation(10.0, 180.0), G, Limits(8.0), frame="velocity"
    )
    np.testing.assert_allclose(course.forward, [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(course.formation_vector, [-10.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(velocity.forward, [0.6, 0.0, -0.8], atol=1e-12)
    np.testing.assert_allclose(velocity.formation_vector, [-6.0, 0.0, 8.0], atol=1e-12)
    for g in (course, velocity):  # at E the follower moves exactly like the leader
        at_e = guidance(
            g.equilibrium, ORIGIN, vl, Formation(10.0, 180.0), G, Limits(8.0),
            frame="velocity" if g is velocity else "course",
        )  # fmt: skip
        np.testing.assert_allclose(at_e.velocity, vl, atol=1e-12)


def test_vertical_leader_keeps_north_then_last_forward() -> None:
    vl = np.array([0.0, 0.0, -2.0])  # pure climb
    g = guidance([0.0, 10.0, 0.0], ORIGIN, vl, Formation(10.0, 90.0), G, L)
    np.testing.assert_allclose(g.forward, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(g.equilibrium, [0.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.velocity, vl, atol=1e-12)  # climbs with the leader
    east = np.array([0.0, 1.0, 0.0])
    g2 = guidance(ORIGIN, ORIGIN, vl, Formation(10.0, 90.0), G, L, last_forward=east)
    np.testing.assert_allclose(g2.forward, east)
    np.testing.assert_allclose(g2.formation_vector, [-10.0, 0.0, 0.0], atol=1e-12)


def test_stopped_leader_uses_last_then_heading_then_north() -> None:
    slow = np.array([0.1, 0.0, 0.0])  # below v_lo = 0.3
    f = Formation(10.0, 180.0)
    g = guidance([5.0, -3.0, 0.0], ORIGIN, slow, f, G, L, leader_heading=math.pi / 2)
    assert g.direction_source is DirectionSource.HEADING
    np.testing.assert_allclose(g.formation_vector, [0.0, -10.0, 0.0], atol=1e-12)
    l_norm = math.hypot(5.0, 7.0)  # E = (0, -10, 0), r_f = (5, -3, 0)
    assert g.lookahead == pytest.approx(
        (5.0 + 10.0 * math.exp(-((l_norm / 10.0) ** 2))) * 0.1 / 0.3
    )
    g = guidance(ORIGIN, ORIGIN, slow, f, G, L, leader_heading=1.0, last_direction=[0, -1, 0])
    assert g.direction_source is DirectionSource.LAST
    np.testing.assert_allclose(g.formation_vector, [0.0, 10.0, 0.0], atol=1e-12)
    g = guidance(ORIGIN, ORIGIN, np.zeros(3), f, G, L)
    assert g.direction_source is DirectionSource.DEFAULT
    np.testing.assert_allclose(g.formation_vector, [-10.0, 0.0, 0.0], atol=1e-12)
    assert g.lookahead == 0.0  # no motion, no look-ahead: straight to E


def test_planar_zeroes_every_z() -> None:
    g = guidance(
        [0.0, 0.0, 3.0], [10.0, 0.0, 50.0], [1.0, 0.0, 0.7], Formation(5.0, 90.0, 40.0), G, L,
        planar=True,
    )  # fmt: skip
    for v in (g.velocity, g.equilibrium, g.error, g.direction, g.formation_vector):
        assert v[2] == 0.0
    np.testing.assert_allclose(g.leader_direction, [1.0, 0.0, 0.0])


def test_speed_is_clamped_to_limits() -> None:
    g = guidance([-1000.0, 0.0, 0.0], ORIGIN, NORTH2, Formation(10.0, 180.0), G, Limits(2.5))
    assert g.speed == 2.5
    # Follower ahead of E with a slow leader: the law asks for less than u_min.
    g = guidance([100.0, 0.0, 0.0], ORIGIN, NORTH2, Formation(10.0, 180.0), G, Limits(3.0, 1.0))
    assert g.speed == 1.0


def test_feedforward_velocity_replaces_leader_velocity_in_speed() -> None:
    f = Formation(10.0, 90.0)
    base = guidance([0.0, 10.0, 0.0], ORIGIN, NORTH2, f, G, L)
    ff = guidance([0.0, 10.0, 0.0], ORIGIN, NORTH2, f, G, L, equilibrium_velocity=[3.0, 0.0, 0.0])
    assert base.speed == pytest.approx(2.0)
    assert ff.speed == pytest.approx(3.0)


def test_pure_pursuit_points_at_equilibrium() -> None:
    pp = Gains(0.0, 0.0, 0.8, 10.0)
    g = guidance([30.0, -40.0, 0.0], ORIGIN, NORTH2, Formation(10.0, 90.0), pp, L)
    np.testing.assert_allclose(g.direction, np.array([-30.0, 50.0, 0.0]) / math.hypot(30, 50))


def test_repulsion_pushes_away_from_leader() -> None:
    # Follower 5 m east of the leader, equilibrium on top of it (D = 0): without
    # repulsion ν points west (towards the leader); the field must push east.
    rep = Repulsion(200.0)
    f = Formation(0.0, 0.0)
    rf = [0.0, 5.0, 0.0]
    still = np.zeros(3)
    plain = guidance(rf, ORIGIN, still, f, G, Limits(10.0))
    pushed = guidance(rf, ORIGIN, still, f, G, Limits(10.0), repulsion=rep)
    assert plain.velocity[1] < 0.0
    np.testing.assert_allclose(pushed.avoidance, [0.0, 200.0 / 25.0, 0.0])
    assert pushed.velocity[1] > plain.velocity[1]
    assert np.linalg.norm(pushed.velocity) <= 10.0 + 1e-12


def test_neighbours_add_their_terms() -> None:
    rep = Repulsion(100.0, "bounded", radius=20.0)
    f = Formation(30.0, 90.0)
    one = guidance(ORIGIN, [100.0, 0, 0], NORTH2, f, G, L, repulsion=rep)
    two = guidance(ORIGIN, [100.0, 0, 0], NORTH2, f, G, L, repulsion=rep, neighbours=[[0, 10, 0]])
    np.testing.assert_allclose(one.avoidance, 0.0)  # leader beyond R
    expected = -100.0 * (1 / 100.0 - 1 / 400.0)
    np.testing.assert_allclose(two.avoidance, [0.0, expected, 0.0])


# -- bad input ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"follower_position": [np.nan, 0, 0]}, "follower_position must be finite"),
        ({"leader_position": [0, 0]}, r"leader_position must be three numbers"),
        ({"leader_velocity": np.zeros(4)}, r"leader_velocity must have shape \(3,\)"),
        ({"leader_velocity": [0, np.inf, 0]}, "leader_velocity must be finite"),
        ({"frame": "body"}, "frame must be one of 'course', 'velocity'"),
        ({"leader_heading": float("nan")}, "leader_heading must be finite"),
        ({"stopped_speed": 0.0}, "stopped_speed must be > 0"),
        ({"neighbours": [[0, 0]]}, r"neighbours must have shape \(M, 3\)"),
    ],
)
def test_bad_input_names_the_argument(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {
        "follower_position": ORIGIN,
        "leader_position": ORIGIN,
        "leader_velocity": NORTH2,
    }
    args.update({k: v for k, v in kwargs.items() if k in args})
    extra = {k: v for k, v in kwargs.items() if k not in args}
    with pytest.raises((ValueError, TypeError), match=match):
        guidance(  # type: ignore[arg-type]
            args["follower_position"], args["leader_position"], args["leader_velocity"],
            Formation(10.0, 90.0), G, L, **extra,
        )  # fmt: skip


def test_wrong_parameter_types_are_refused() -> None:
    with pytest.raises(TypeError, match="gains must be a Gains"):
        guidance(ORIGIN, ORIGIN, NORTH2, Formation(1, 0), (1, 2, 3, 4), L)  # type: ignore[arg-type]


def test_batched_rows_must_agree() -> None:
    with pytest.raises(ValueError, match="follower_position must have 3 rows"):
        guidance(np.zeros((2, 3)), np.zeros((3, 3)), NORTH2, Formation(1, 0), G, L)


# -- invariants (docs/guidance-law.md), seeded property tests ---------------------


@given(
    rf=vec3(), rl=vec3(), vl=vec3(vel_c), formation=formations(), gains=gains(),
    limits=limits(), repulsion=repulsions(), planar=st.booleans(),
    frame=st.sampled_from(["course", "velocity"]), nbs=st.lists(vec3(), max_size=3),
)  # fmt: skip
def test_velocity_is_finite_and_within_u_max(
    rf, rl, vl, formation, gains, limits, repulsion, planar, frame, nbs
) -> None:  # type: ignore[no-untyped-def]
    g = guidance(
        rf, rl, vl, formation, gains, limits, planar=planar, frame=frame, repulsion=repulsion,
        neighbours=nbs,
    )  # fmt: skip
    assert np.all(np.isfinite(g.velocity))
    assert np.linalg.norm(g.velocity) <= limits.u_max * (1 + 1e-12)


@given(
    rl=vec3(), vl=vec3(vel_c), formation=formations(), gains=gains(),
    frame=st.sampled_from(["course", "velocity"]), planar=st.booleans(),
)  # fmt: skip
def test_at_equilibrium_the_follower_moves_like_the_leader(
    rl, vl, formation, gains, frame, planar
) -> None:  # type: ignore[no-untyped-def]
    if planar:
        vl = vl * np.array([1.0, 1.0, 0.0])
    speed = float(np.linalg.norm(vl))
    assume(speed >= 0.3)
    limits = Limits(u_max=speed + 1.0, u_min=0.5 * speed)
    kw = {"planar": planar, "frame": frame}
    e = guidance(rl, rl, vl, formation, gains, limits, **kw).equilibrium
    g = guidance(e, rl, vl, formation, gains, limits, **kw)
    np.testing.assert_allclose(g.error, 0.0, atol=1e-9)
    np.testing.assert_allclose(g.velocity, vl, atol=1e-9)


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@given(
    rf=vec3(), rl=vec3(), vl=vec3(vel_c), shift=vec3(), angle=st.floats(-math.pi, math.pi),
    formation=formations(), gains=gains(), limits=limits(), repulsion=repulsions(),
    frame=st.sampled_from(["course", "velocity"]),
)  # fmt: skip
def test_rotating_and_translating_the_world_rotates_nu(
    rf, rl, vl, shift, angle, formation, gains, limits, repulsion, frame
) -> None:  # type: ignore[no-untyped-def]
    assume(np.linalg.norm(vl) >= 0.3)  # a moving leader defines the frame
    assume(np.hypot(vl[0], vl[1]) >= 1e-3)  # and its course is defined
    r = _rot_z(angle)
    kw = {"frame": frame, "repulsion": repulsion}
    g = guidance(rf, rl, vl, formation, gains, limits, **kw)
    g2 = guidance(r @ rf + shift, r @ rl + shift, r @ vl, formation, gains, limits, **kw)
    np.testing.assert_allclose(g2.velocity, r @ g.velocity, atol=1e-7)
    np.testing.assert_allclose(g2.equilibrium, r @ g.equilibrium + shift, atol=1e-7)


@given(
    rf=vec3(), rl=vec3(), speed=st.floats(0.3, 8.0), climb=st.floats(-3.0, 3.0),
    course=st.floats(-math.pi, math.pi), formation=formations(), gains=gains(),
    limits=limits(), frame=st.sampled_from(["course", "velocity"]),
)  # fmt: skip
def test_mirroring_the_bearing_mirrors_nu(
    rf, rl, speed, climb, course, formation, gains, limits, frame
) -> None:  # type: ignore[no-untyped-def]
    x = np.array([math.cos(course), math.sin(course), 0.0])
    vl = speed * x + np.array([0.0, 0.0, climb])
    n = np.array([-x[1], x[0], 0.0])  # normal of the vertical plane along the course
    m = np.eye(3) - 2.0 * np.outer(n, n)
    mirrored = Formation(formation.distance, 360.0 - formation.bearing_deg, formation.elevation_deg)
    g = guidance(rf, rl, vl, formation, gains, limits, frame=frame)
    g2 = guidance(rl + m @ (rf - rl), rl, m @ vl, mirrored, gains, limits, frame=frame)
    np.testing.assert_allclose(g2.velocity, m @ g.velocity, atol=1e-7)


@given(rf=vec3(), rl=vec3(), vl=vec3(vel_c), formation=formations(), limits=limits())
def test_zero_lookahead_is_pure_pursuit(rf, rl, vl, formation, limits) -> None:  # type: ignore[no-untyped-def]
    g = guidance(rf, rl, vl, formation, Gains(0.0, 0.0, 0.5, 10.0), limits)
    assume(np.linalg.norm(g.error) > 1e-6)
    np.testing.assert_allclose(g.direction, g.error / np.linalg.norm(g.error), atol=1e-9)


@given(
    rf=vec3(), rl=vec3(), formation=formations(), gains=gains(kp_min=0.05),
    limits=limits(), planar=st.booleans(),
)  # fmt: skip
def test_stopped_leader_error_is_a_lyapunov_function(
    rf, rl, formation, gains, limits, planar
) -> None:  # type: ignore[no-untyped-def]
    # With v_l = 0 and C = 0, E is fixed and Δ = 0, so ĥ = unit(l) and, for
    # u_min = 0, u = k_p u_max |l| / √(|l|² + k_s²) > 0: along ṙ = ν,
    # d(|l|²/2)/dt = −l·ν < 0 wherever l ≠ 0. That is convergence to E.
    limits = Limits(limits.u_max)
    g = guidance(rf, rl, np.zeros(3), formation, gains, limits, planar=planar)
    l_norm = float(np.linalg.norm(g.error))
    assume(l_norm > 1e-6)
    assert g.lookahead == 0.0
    np.testing.assert_allclose(g.direction, g.error / l_norm, atol=1e-9)
    expected = gains.kp * limits.u_max * l_norm / math.hypot(l_norm, gains.ks)
    assert g.speed == pytest.approx(expected, rel=1e-9)
    assert float(g.error @ g.velocity) > 0.0


def test_stopped_leader_followers_converge_to_equilibrium() -> None:
    # 64 seeded random starts, integrated together with the batched call.
    rng = np.random.default_rng(7)
    r = rng.uniform(-300.0, 300.0, size=(64, 3))
    rl = np.array([10.0, -20.0, 5.0])
    still = np.zeros(3)
    gains, limits, f = Gains(20.0, 10.0, 0.5, 10.0), Limits(2.0), Formation(15.0, 135.0, 20.0)
    dt = 0.1
    for _ in range(8000):
        r = r + dt * guidance(r, rl, still, f, gains, limits).velocity
    err = guidance(r, rl, still, f, gains, limits).error
    assert np.max(np.linalg.norm(err, axis=1)) < 1e-2


# -- batched evaluation ------------------------------------------------------------


FIELDS = (
    "velocity", "equilibrium", "follow_point", "error", "lookahead", "direction", "speed",
    "direction_source", "phase", "leader_direction", "forward", "formation_vector", "avoidance",
    "slot_velocity",
)  # fmt: skip


@st.composite
def batch_inputs(draw: st.DrawFn) -> dict[str, object]:
    n = draw(st.integers(1, 12))
    rows = st.lists(vec3(), min_size=n, max_size=n)
    speeds = st.sampled_from([0.0, 0.1, 0.29, 0.31, 1.0, 5.0])
    dirs = st.lists(vec3(st.floats(-1, 1)), min_size=n, max_size=n)
    vl = [
        s * d / max(np.linalg.norm(d), 1e-12)
        for s, d in zip(draw(st.lists(speeds, min_size=n, max_size=n)), draw(dirs), strict=True)
    ]
    vl[0] = np.array([0.0, 0.0, -2.0])  # one vertical leader in every batch
    out: dict[str, object] = {
        "rf": np.array(draw(rows)),
        "rl": np.array(draw(rows)),
        "vl": np.array(vl),
        "heading": draw(st.none() | st.lists(st.floats(-4, 4), min_size=n, max_size=n)),
        "last_dir": draw(st.none() | dirs),
        "last_fwd": draw(st.none() | dirs),
        "neighbours": np.array(draw(st.lists(vec3(), max_size=3))).reshape(-1, 3),
    }
    return out


@given(
    data=batch_inputs(), formation=formations(), gains=gains(), limits=limits(),
    repulsion=repulsions(), planar=st.booleans(), frame=st.sampled_from(["course", "velocity"]),
    ff=st.booleans(), slot=st.booleans(), turn=st.none() | st.floats(-0.5, 0.5),
    offset=st.booleans(),
)  # fmt: skip
def test_batched_call_equals_single_calls_row_by_row(
    data, formation, gains, limits, repulsion, planar, frame, ff, slot, turn, offset
) -> None:  # type: ignore[no-untyped-def]
    rf, rl, vl = data["rf"], data["rl"], data["vl"]
    n = rf.shape[0]
    heading, last_dir, last_fwd = data["heading"], data["last_dir"], data["last_fwd"]
    ve = vl * 1.5 if ff else None
    kw = {
        "planar": planar,
        "frame": frame,
        "repulsion": repulsion,
        "neighbours": data["neighbours"],
        "lookahead": "slot" if slot else "leader",
        "turn_rate": turn,
    }
    c = (rl - rf) * 0.1 if offset else None
    batch = guidance(
        rf, rl, vl, formation, gains, limits,
        leader_heading=None if heading is None else np.array(heading),
        last_direction=None if last_dir is None else np.array(last_dir),
        last_forward=None if last_fwd is None else np.array(last_fwd),
        equilibrium_velocity=ve, integral_offset=c, **kw,
    )  # fmt: skip
    for i in range(n):
        one = guidance(
            rf[i], rl[i], vl[i], formation, gains, limits,
            leader_heading=None if heading is None else heading[i],
            last_direction=None if last_dir is None else last_dir[i],
            last_forward=None if last_fwd is None else last_fwd[i],
            equilibrium_velocity=None if ve is None else ve[i],
            integral_offset=None if c is None else c[i], **kw,
        )  # fmt: skip
        for name in FIELDS:
            np.testing.assert_allclose(
                np.asarray(getattr(batch, name))[i], np.asarray(getattr(one, name)),
                atol=1e-9, rtol=1e-9, err_msg=f"row {i}, field {name}",
            )  # fmt: skip


def test_batched_call_broadcasts_one_leader() -> None:
    rf = np.array([[0.0, 0.0, 0.0], [-50.0, 20.0, 0.0]])
    batch = guidance(rf, ORIGIN, NORTH2, Formation(10, 90), G, L)
    assert batch.velocity.shape == (2, 3)
    assert batch.phase.dtype == np.int8
    for i in range(2):
        one = guidance(rf[i], ORIGIN, NORTH2, Formation(10, 90), G, L)
        np.testing.assert_allclose(batch.velocity[i], one.velocity, atol=1e-12)
        assert batch.phase[i] == one.phase


@given(x=coord)
def test_single_call_accepts_lists_and_arrays_alike(x: float) -> None:
    a = guidance([x, 1.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], Formation(5, 90), G, L)
    b = guidance(
        np.array([x, 1.0, 0.0]), np.zeros(3), np.array([1.0, 0, 0]), Formation(5, 90), G, L
    )
    np.testing.assert_array_equal(a.velocity, b.velocity)


@pytest.mark.parametrize("name", ["last_direction", "last_forward"])
def test_direction_memories_beyond_the_range_are_refused_by_name(name: str) -> None:
    """Regression (fuzzing): last_forward = (1e200, 0, 0) overflowed its norm to inf
    and the single-row law divided by zero; the batched law silently used a
    zero direction. Both now refuse it, naming the argument."""
    args = ([0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [0.0, 0.0, 5.0])
    kw = {name: (1e200, 0.0, 0.0)}
    with pytest.raises(ValueError, match=f"{name} must lie within"):
        guidance(*args, Formation(20.0, 180.0), Gains.paper(), Limits(4.0), **kw)
    batched = tuple(np.array([a, a]) for a in args)
    with pytest.raises(ValueError, match=f"{name} must lie within"):
        guidance(*batched, Formation(20.0, 180.0), Gains.paper(), Limits(4.0), **kw)
    # a direction of any length within the range is normalised
    g = guidance(*args, Formation(20.0, 180.0), Gains.paper(), Limits(4.0), **{name: (1e5, 0, 0)})
    assert np.all(np.isfinite(g.velocity))


def test_the_per_step_outputs_are_complete_dataclasses() -> None:
    """The law's, the estimator's and the world's per-step objects are built without
    their __init__ (flexfollow._checks.unchecked): each has every field, and equals
    the object its constructor makes from the same values (a field added later with
    a default, and not set there, would be missing)."""
    import dataclasses

    from flexfollow import Formation, Gains, Limits
    from flexfollow.estimation import LeaderEstimate, LeaderEstimator
    from flexfollow.guidance import Guidance, _guidance_one
    from flexfollow.sim.disturbances import OceanCurrent
    from flexfollow.sim.world import World
    from flexfollow.state import LeaderMeasurement
    from flexfollow.vehicles.base import Environment

    def complete(obj: object, cls: type) -> None:
        names = [f.name for f in dataclasses.fields(cls)]
        assert type(obj) is cls and sorted(vars(obj)) == sorted(names)
        again = cls(**{n: getattr(obj, n) for n in names})
        for n in names:
            a, b = getattr(obj, n), getattr(again, n)
            assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, n

    formation = Formation(30.0, 90.0)
    g = _guidance_one(
        (0.0, -40.0, 0.0), (0.0, 0.0, 0.0), (1.5, 0.2, 0.0), formation,
        Gains(10.0, 10.0, 1.0, 20.0), Limits(3.0),
        planar=True, velocity_frame=False, repulsion=None, leader_heading=None,
        neighbours=[], last_direction=None, last_forward=None, equilibrium_velocity=None,
        v_lo=0.1, eps_f=1.0,
    )  # fmt: skip
    complete(g, Guidance)
    est = LeaderEstimator()
    est.add(LeaderMeasurement(0.0, np.zeros(3), np.array([1.0, 0.0, 0.0])))
    estimate = est.predict(0.5)
    assert estimate is not None
    complete(estimate, LeaderEstimate)
    current = OceanCurrent.from_std((0.2, 0.1, 0.0), 0.05, seed=1)
    calm_wind = type("Stub", (), {"current": current, "wind": None})()  # what it reads
    complete(World._environment(calm_wind, 12.3), Environment)  # type: ignore[arg-type]
