"""Sweep-cable tow: elastic law, momentum balance, drag, stability and the coupled pair.

Expected numbers are derived here from the formulas of the module docstring
(k = EA / L, segment stiffness EA / l₀, damping BA / l₀, drag ∝ U²), not
read back from the implementation. Random configurations are seeded.
"""

from __future__ import annotations

import dataclasses
import math
import timeit

import numpy as np
import pytest

from flexfollow.sim.integrate import rk4_step
from flexfollow.sim.tow import (
    SweepCable,
    TowPoint,
    cable_derivative,
    cable_forces,
    cable_rk4_step,
    initial_nodes,
    rk4_step_towed_pair,
    tow_point_motion,
)
from flexfollow.state import Command
from flexfollow.vehicles.base import CALM, Environment, VehicleModel
from flexfollow.vehicles.usv import USVModel, otter, surge_trim_force

DT = 0.05
P = SweepCable.otter_sweep()
ZERO = np.zeros(3)


def _at_rest(position: tuple[float, float, float]) -> TowPoint:
    return TowPoint(np.array(position, dtype=float), np.zeros(3))


def _straight(a: np.ndarray, b: np.ndarray, p: SweepCable = P, velocity: float = 0.0) -> np.ndarray:
    """Nodes evenly spaced on the chord a → b, all moving north at ``velocity``."""
    n = p.nodes
    pos = [a[:2] + (b[:2] - a[:2]) * i / (n + 1) for i in range(1, n + 1)]
    return np.concatenate([np.concatenate(pos), np.tile([velocity, 0.0], n)])


# ---------------------------------------------------------------- elastic law


def test_slack_line_carries_no_tension() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        chord = rng.uniform(0.0, 0.95 * P.length)
        psi = rng.uniform(0.0, 2.0 * math.pi)
        a = np.array([rng.normal(0, 50), rng.normal(0, 50), 0.0])
        b = a + chord * np.array([math.cos(psi), math.sin(psi), 0.0])
        # Nodes bunched on the chord, plus a random wiggle that keeps every segment slack.
        x = _straight(a, b)
        x[: 2 * P.nodes] += rng.uniform(-0.2, 0.2, 2 * P.nodes)
        f = cable_forces(x, _at_rest(tuple(a)), _at_rest(tuple(b)), ZERO, P)
        assert f.tension_a == f.tension_b == f.tension_max == f.stretch == 0.0
        assert np.all(f.force_a == 0.0) and np.all(f.force_b == 0.0)
        assert np.all(cable_derivative(0.0, x, (a, ZERO), (b, ZERO), ZERO, P) == 0.0)


@pytest.mark.parametrize("stretch", [0.01, 0.3, 1.5])
def test_taut_tension_is_k_times_stretch_and_ends_are_equal_and_opposite(stretch: float) -> None:
    k = P.stiffness / P.length  # 333.3 N/m
    rng = np.random.default_rng(2)
    for _ in range(5):
        psi = rng.uniform(0.0, 2.0 * math.pi)
        u = np.array([math.cos(psi), math.sin(psi), 0.0])
        a = rng.normal(0.0, 30.0, 3) * [1, 1, 0]
        b = a + (P.length + stretch) * u
        f = cable_forces(_straight(a, b), (a, ZERO), (b, ZERO), ZERO, P)
        assert f.tension_a == pytest.approx(k * stretch, rel=1e-9)
        assert f.tension_b == pytest.approx(k * stretch, rel=1e-9)
        assert f.stretch == pytest.approx(stretch, rel=1e-9)
        assert f.chord == pytest.approx(P.length + stretch)
        np.testing.assert_allclose(f.force_a, k * stretch * u, atol=1e-9)  # A pulled towards B
        np.testing.assert_allclose(f.force_a + f.force_b, 0.0, atol=1e-9)  # line at rest
        # The evenly stretched line at rest is in equilibrium.
        xd = cable_derivative(0.0, _straight(a, b), (a, ZERO), (b, ZERO), ZERO, P)
        np.testing.assert_allclose(xd, 0.0, atol=1e-9)


def test_damping_adds_tension_while_stretching_and_removes_it_while_relaxing() -> None:
    a = np.zeros(3)
    b = np.array([0.0, P.length + 0.3, 0.0])
    x = _straight(a, b)
    static = P.stiffness / P.length * 0.3  # 100 N
    c_seg = P.damping / P.segment_length  # only the last segment's length changes
    for v in (0.05, 0.1):
        away = cable_forces(x, (a, ZERO), (b, np.array([0.0, v, 0.0])), ZERO, P)
        back = cable_forces(x, (a, ZERO), (b, np.array([0.0, -v, 0.0])), ZERO, P)
        assert away.tension_b == pytest.approx(static + c_seg * v, rel=1e-6)
        assert back.tension_b == pytest.approx(static - c_seg * v, rel=1e-6)
        assert away.tension_b > static > back.tension_b
    # Damping never pushes: a fast relaxation leaves a slack segment, not a compressed one.
    snap = cable_forces(x, (a, ZERO), (b, np.array([0.0, -5.0, 0.0])), ZERO, P)
    assert snap.tension_b == 0.0
    assert snap.force_b[1] > 0.0  # only the drag of the moving half segment remains (astern of B)


def test_added_mass_acts_normal_to_the_line_only() -> None:
    a = np.zeros(3)
    b = np.array([P.length + 0.6, 0.0, 0.0])  # taut along north
    x = _straight(a, b)
    i = 2 * (P.nodes // 2)  # the middle node
    m, ma = P.node_mass, P.node_added_mass
    # Move the middle node along and off the line: the restoring force has both parts.
    xs = x.copy()
    xs[i : i + 2] += (0.05, 0.05)  # both segments stay taut
    acc = cable_derivative(0.0, xs, (a, ZERO), (b, ZERO), ZERO, P)[2 * P.nodes :]
    # The east restoring force on the node, from the two tension vectors.
    l0 = P.segment_length
    pts = np.r_[a[:2], xs[: 2 * P.nodes], b[:2]].reshape(-1, 2)
    j = P.nodes // 2 + 1
    force = np.zeros(2)
    for other in (pts[j - 1], pts[j + 1]):
        d = other - pts[j]
        length = float(np.linalg.norm(d))
        force += P.stiffness / l0 * (length - l0) * d / length
    tangent = (pts[j] - pts[j - 1]) / np.linalg.norm(pts[j] - pts[j - 1])
    tangent += (pts[j + 1] - pts[j]) / np.linalg.norm(pts[j + 1] - pts[j])
    tangent /= np.linalg.norm(tangent)
    f_along = float(force @ tangent) * tangent
    expected = f_along / m + (force - f_along) / (m + ma)
    np.testing.assert_allclose(acc[i : i + 2], expected, rtol=1e-9, atol=1e-12)
    assert ma == pytest.approx(1025.0 * math.pi * 0.01**2 / 4.0 * P.length / P.nodes)


def test_momentum_balance_of_the_lumped_line() -> None:
    """F_A + F_B + Σ m a = Σ D (no added mass, so the node mass is isotropic)."""
    p = dataclasses.replace(P, added_mass_coefficient=0.0)
    rng = np.random.default_rng(3)
    for _ in range(30):
        a = np.array([0.0, 0.0, 0.0])
        b = np.array([rng.uniform(10, 32), rng.uniform(-10, 10), 0.0])
        x = _straight(a, b, p)
        x[: 2 * p.nodes] += rng.normal(0.0, 1.0, 2 * p.nodes)
        x[2 * p.nodes :] = rng.normal(0.0, 1.5, 2 * p.nodes)
        ea = (a, rng.normal(0.0, 1.0, 3) * [1, 1, 0])
        eb = (b, rng.normal(0.0, 1.0, 3) * [1, 1, 0])
        cur = rng.normal(0.0, 0.5, 3) * [1, 1, 0]
        f = cable_forces(x, ea, eb, cur, p)
        acc = cable_derivative(0.0, x, ea, eb, cur, p)[2 * p.nodes :].reshape(-1, 2)
        momentum_rate = p.node_mass * acc.sum(axis=0)
        np.testing.assert_allclose(
            f.force_a[:2] + f.force_b[:2] + momentum_rate, f.drag[:2], atol=1e-8
        )
        assert f.force_a[2] == f.force_b[2] == f.drag[2] == 0.0


def test_forces_turn_with_the_frame() -> None:
    """Rotating the whole configuration (and the current) rotates every force."""
    rng = np.random.default_rng(4)
    a, b = np.zeros(3), np.array([24.0, 8.0, 0.0])
    x = _straight(a, b)
    x[: 2 * P.nodes] += rng.normal(0.0, 2.0, 2 * P.nodes)
    x[2 * P.nodes :] = rng.normal(0.0, 1.0, 2 * P.nodes)
    va, vb, cur = np.array([1.0, 0.2, 0.0]), np.array([0.8, -0.3, 0.0]), np.array([0.1, 0.4, 0.0])
    f0 = cable_forces(x, (a, va), (b, vb), cur, P)
    th = 0.7
    rot = np.array(
        [[math.cos(th), -math.sin(th), 0.0], [math.sin(th), math.cos(th), 0.0], [0, 0, 1]]
    )
    xr = np.concatenate(
        [
            (x[:10].reshape(-1, 2) @ rot[:2, :2].T).ravel(),
            (x[10:].reshape(-1, 2) @ rot[:2, :2].T).ravel(),
        ]
    )
    f1 = cable_forces(xr, (rot @ a, rot @ va), (rot @ b, rot @ vb), rot @ cur, P)
    np.testing.assert_allclose(f1.force_a, rot @ f0.force_a, atol=1e-9)
    np.testing.assert_allclose(f1.force_b, rot @ f0.force_b, atol=1e-9)
    assert f1.tension_max == pytest.approx(f0.tension_max)


# ---------------------------------------------------------------- drag


def _tow(
    speed: float, current: np.ndarray = ZERO, duration: float = 40.0
) -> tuple[np.ndarray, object]:
    """Both ends moving north at ``speed``, 20 m apart, bight laid astern; the
    world's scheme (ends at constant velocity over each step)."""
    v = np.array([speed, 0.0, 0.0])
    a0, b0 = np.zeros(3), np.array([0.0, 20.0, 0.0])
    x = initial_nodes(a0, b0, P, bight=(-1.0, 0.0, 0.0), velocity=v)
    t = 0.0
    for _ in range(round(duration / DT)):
        x = cable_rk4_step(t, x, (a0 + v * t, v), (b0 + v * t, v), current, P, DT)
        t += DT
    return x, cable_forces(x, (a0 + v * t, v), (b0 + v * t, v), current, P)


def test_towed_line_pulls_both_ends_astern_and_inward_with_drag_growing_as_u_squared() -> None:
    _, slow = _tow(1.0)
    _, fast = _tow(2.0)
    for f in (slow, fast):
        assert f.force_a[0] < 0.0 and f.force_b[0] < 0.0  # astern
        assert f.force_a[1] > 0.0 > f.force_b[1]  # inward (A is west of B)
        np.testing.assert_allclose(f.force_a + f.force_b, f.drag, atol=0.01)  # steady line
        assert f.tension_a > 0.0 and f.stretch > 0.0
    # ≈ 76 N at 1 m/s for the 30 m, 10 mm sweep 20 m across (at most ½ρ C_d d W U² = 123 N).
    assert 40.0 < -slow.drag[0] < 123.0
    assert -fast.drag[0] / -slow.drag[0] == pytest.approx(4.0, rel=0.05)


def test_drag_damps_the_transverse_zigzag_of_a_taut_line() -> None:
    """Adjacent nodes swinging in anti-phase across the line: the mean velocity of
    every segment is zero, so only drag evaluated at the nodes (MoorDyn's choice)
    damps this mode; the axial damping does not see it."""
    a, b = np.zeros(3), np.array([0.0, P.length + 0.6, 0.0])
    x = _straight(a, b)
    x[2 * P.nodes :: 2] = 0.5 * (-1.0) ** np.arange(P.nodes)  # north velocities ±0.5 m/s
    still = dataclasses.replace(P, drag_coefficient=0.0, tangential_drag_coefficient=0.0)
    y = x.copy()
    peak_late = peak_still = 0.0
    for k in range(200):
        x = cable_rk4_step(0.0, x, (a, ZERO), (b, ZERO), ZERO, P, DT)
        y = cable_rk4_step(0.0, y, (a, ZERO), (b, ZERO), ZERO, still, DT)
        if k >= 150:
            peak_late = max(peak_late, float(np.abs(x[2 * P.nodes :]).max()))
            peak_still = max(peak_still, float(np.abs(y[2 * P.nodes :]).max()))
    assert peak_late < 0.1  # ≈ 0.07 m/s, from 0.5 m/s (quadratic drag fades slowly)
    assert peak_still > 0.3  # without drag the zig-zag persists


def test_current_equal_to_the_tow_velocity_gives_no_drag() -> None:
    v = np.array([1.2, -0.4, 0.0])
    a0, b0 = np.zeros(3), np.array([0.0, 20.0, 0.0])
    x0 = initial_nodes(a0, b0, P, bight=(-1.0, 0.0, 0.0), velocity=v)
    x = x0
    t = 0.0
    for _ in range(200):
        x = cable_rk4_step(t, x, (a0 + v * t, v), (b0 + v * t, v), v, P, DT)
        t += DT
    f = cable_forces(x, (a0 + v * t, v), (b0 + v * t, v), v, P)
    assert np.all(f.drag == 0.0) and np.all(f.force_a == 0.0) and f.tension_max == 0.0
    # The line drifted with the water, its shape unchanged.
    shift = np.tile(v[:2] * t, P.nodes)
    np.testing.assert_allclose(x[: 2 * P.nodes], x0[: 2 * P.nodes] + shift, atol=1e-9)


def test_towing_in_still_water_equals_holding_in_a_current() -> None:
    _, towed = _tow(1.0)
    _, held = _tow(0.0, current=np.array([-1.0, 0.0, 0.0]))
    np.testing.assert_allclose(held.force_a, towed.force_a, rtol=1e-3, atol=1e-3)
    assert held.tension_a == pytest.approx(towed.tension_a, rel=1e-3)


# ---------------------------------------------------------------- stability, energy


def test_default_line_is_stable_at_the_simulator_step() -> None:
    for speed in (0.0, 1.0, 3.0, 4.0):
        assert P.max_step(speed) > DT
    assert P.max_step(3.0) > 1.4 * DT
    assert 0.5 < P.axial_damping_ratio < 1.0


def test_max_step_predicts_where_rk4_blows_up() -> None:
    stiff = dataclasses.replace(P, stiffness=1.0e5, damping=0.0)
    h = stiff.max_step(0.0)
    n = stiff.nodes
    a, b = np.zeros(3), np.array([0.0, stiff.length + 0.5, 0.0])

    def peak(dt: float) -> float:
        """Largest node speed over 1-5 s after an alternating 1 cm axial offset."""
        x = _straight(a, b, stiff)
        x[1 : 2 * n : 2] += 0.01 * (-1.0) ** np.arange(n)  # the segment-vibration mode
        out = 0.0
        for k in range(round(5.0 / dt)):
            x = cable_rk4_step(0.0, x, (a, ZERO), (b, ZERO), ZERO, stiff, dt)
            if k * dt > 1.0:
                out = max(out, float(np.abs(x[2 * n :]).max()))
        return out

    assert h < DT  # EA = 100 kN cannot run at 0.05 s
    assert h == pytest.approx(2.0 * math.sqrt(2.0) / stiff.axial_frequency, rel=1e-6)
    assert peak(0.9 * h) < 0.1  # ≈ 0.02 m/s: the oscillation stays put
    assert peak(1.1 * h) > 1.0  # grows until slack segments cap it (≈ 3 m/s)


def test_undamped_line_conserves_energy_and_axial_damping_dissipates_it() -> None:
    rng = np.random.default_rng(5)
    base = dataclasses.replace(P, added_mass_coefficient=0.0, drag_coefficient=0.0)
    base = dataclasses.replace(base, tangential_drag_coefficient=0.0)
    a, b = np.zeros(3), np.array([0.0, P.length + 0.5, 0.0])
    x0 = _straight(a, b, base)
    x0[2 * base.nodes + 1 :: 2] = rng.normal(0.0, 0.3, base.nodes)  # along the line (east)

    def energy(x: np.ndarray, p: SweepCable) -> float:
        pts = np.r_[a[:2], x[: 2 * p.nodes], b[:2]].reshape(-1, 2)
        ext = np.maximum(np.linalg.norm(np.diff(pts, axis=0), axis=1) - p.segment_length, 0.0)
        ks = p.stiffness / p.segment_length
        return 0.5 * p.node_mass * float(x[2 * p.nodes :] @ x[2 * p.nodes :]) + 0.5 * ks * float(
            ext @ ext
        )

    rest = energy(_straight(a, b, base), base)  # the pretension's elastic energy
    for p, damped in ((dataclasses.replace(base, damping=0.0), False), (base, True)):
        x = x0.copy()
        e = [energy(x, p) - rest]
        for _ in range(500):
            x = cable_rk4_step(0.0, x, (a, ZERO), (b, ZERO), ZERO, p, 0.01)
            e.append(energy(x, p) - rest)
        if damped:
            assert e[-1] < 1e-3 * e[0]
            assert max(np.diff(e)) < 1e-6 * e[0]
        else:
            assert max(abs(v - e[0]) for v in e) < 2e-3 * e[0]


# ---------------------------------------------------------------- kinematics, set-up


def test_tow_point_motion_hand_computed_and_by_finite_differences() -> None:
    tp = tow_point_motion((10.0, 20.0, 0.0), (0.0, 1.0, 0.0), math.pi / 2.0, 0.5, (-1.0, 0.0, 0.0))
    # Heading east: the stern tow point is 1 m west; turning to starboard swings it north.
    np.testing.assert_allclose(tp.position, [10.0, 19.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tp.velocity, [0.5, 1.0, 0.0], atol=1e-12)
    rng = np.random.default_rng(6)
    for _ in range(20):
        p0, v, b = rng.normal(0, 10, 3), rng.normal(0, 2, 3), rng.normal(0, 1, 3)
        psi0, r = rng.uniform(0, 2 * math.pi), rng.normal(0.0, 0.3)
        h = 1e-5

        def pos(t: float, p0=p0, v=v, b=b, psi0=psi0, r=r) -> np.ndarray:
            return tow_point_motion(p0 + v * t, v, psi0 + r * t, r, b).position

        fd = (pos(h) - pos(-h)) / (2.0 * h)
        np.testing.assert_allclose(tow_point_motion(p0, v, psi0, r, b).velocity, fd, atol=1e-6)


def test_initial_nodes_lay_a_slack_arc_of_length_l_on_the_bight_side() -> None:
    a, b = np.array([5.0, 0.0, 0.0]), np.array([5.0, 20.0, 0.0])
    x = initial_nodes(a, b, P, bight=(-1.0, 0.3, 0.0), velocity=(1.0, 0.0, 0.0))
    pts = np.r_[a[:2], x[: 2 * P.nodes], b[:2]].reshape(-1, 2)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert np.all(seg < P.segment_length)  # every chord of the arc is slack
    np.testing.assert_allclose(seg, seg[0], rtol=1e-9)  # equal arc length between nodes
    assert 0.98 * P.length < seg.sum() < P.length  # chords of an arc of length L
    assert np.all(pts[1:-1, 0] < 5.0)  # bulging astern
    np.testing.assert_allclose(x[2 * P.nodes :], np.tile([1.0, 0.0], P.nodes))
    assert cable_forces(x, (a, ZERO), (b, ZERO), ZERO, P).tension_max == 0.0
    far = initial_nodes(a, np.array([5.0, 40.0, 0.0]), P, bight=(-1.0, 0.0, 0.0))
    np.testing.assert_allclose(far[1 : 2 * P.nodes : 2], np.arange(1, P.nodes + 1) * 40.0 / 6.0)


def test_invalid_parameters_name_field_and_value() -> None:
    with pytest.raises(ValueError, match=r"SweepCable\.length.*-1"):
        dataclasses.replace(P, length=-1.0)
    with pytest.raises(ValueError, match=r"SweepCable\.damping.*-3"):
        dataclasses.replace(P, damping=-3.0)
    with pytest.raises(ValueError, match=r"SweepCable\.nodes.*0"):
        dataclasses.replace(P, nodes=0)
    with pytest.raises(ValueError, match=r"SweepCable\.stiffness.*nan"):
        dataclasses.replace(P, stiffness=math.nan)
    with pytest.raises(ValueError, match=r"nodes_state.*\(20,\).*\(8,\)"):
        cable_derivative(0.0, np.zeros(8), (ZERO, ZERO), (ZERO, ZERO), ZERO, P)
    with pytest.raises(ValueError, match=r"initial_nodes\.bight.*parallel"):
        initial_nodes(ZERO, np.array([0.0, 10.0, 0.0]), P, bight=(0.0, 1.0, 0.0))


def test_derivative_cost_is_small() -> None:
    x = initial_nodes(ZERO, np.array([0.0, 20.0, 0.0]), P, bight=(-1, 0, 0), velocity=(1, 0, 0))
    ea = TowPoint(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    eb = TowPoint(np.array([0.0, 20.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    best = min(
        timeit.repeat(lambda: cable_derivative(0.0, x, ea, eb, ZERO, P), number=2000, repeat=5)
    )
    assert best / 2000 < 100e-6  # ≈ 11 µs on the development machine; loose for shared CI


# ---------------------------------------------------------------- coupled with two Otters


def _pair_run(
    coupled: bool, duration: float, *, autopilot: bool, monolithic: bool = False
) -> dict[str, np.ndarray]:
    """Two Otters 20 m apart heading north at 1 m/s, joined at their stern tow points.

    ``autopilot``: speed 1 m/s, course north; else constant trim thrust.
    The partitioned scheme is the world's: forces from the states at t held
    over the step for rk4_step, the line stepped with its ends moving at
    constant velocity.
    """
    va, vb = otter(), otter()
    ma: VehicleModel = va.model
    mb: VehicleModel = vb.model
    xa = ma.initial_state(np.zeros(3), 0.0, 1.0)
    xb = mb.initial_state(np.array([0.0, 20.0, 0.0]), 0.0, 1.0)
    ua, ub = xa[6:].copy(), xb[6:].copy()
    pa, pb = va.make_autopilot(), vb.make_autopilot()
    cmd = Command(t=0.0, velocity=np.array([1.0, 0, 0]), speed=1.0, course=0.0, vertical_rate=0.0)

    def ends(model: VehicleModel, x: np.ndarray) -> TowPoint:
        s = model.observe(x, CALM)
        return tow_point_motion(s.position, s.velocity, s.heading, s.yaw_rate, model.tow_point)

    xc = initial_nodes(
        ends(ma, xa).position, ends(mb, xb).position, P, bight=(-1, 0, 0), velocity=(1, 0, 0)
    )
    steps = round(duration / DT)
    log = {k: np.empty((steps + 1, 2)) for k in ("a", "b", "tension", "heading")}
    log["stretch"] = np.empty(steps + 1)
    for k in range(steps + 1):
        t = k * DT
        sa, sb = ma.observe(xa, CALM), mb.observe(xb, CALM)
        ta, tb = ends(ma, xa), ends(mb, xb)
        f = cable_forces(xc, ta, tb, ZERO, P)
        log["a"][k], log["b"][k] = sa.position[:2], sb.position[:2]
        log["tension"][k] = f.tension_a, f.tension_b
        log["heading"][k] = sa.heading, sb.heading
        log["stretch"][k] = f.stretch
        if k == steps:
            break
        if autopilot:
            ua, ub = pa.command(t, DT, sa, cmd), pb.command(t, DT, sb, cmd)
        if not coupled:
            xa, xb = rk4_step(ma, t, xa, ua, CALM, DT), rk4_step(mb, t, xb, ub, CALM, DT)
        elif monolithic:
            xa, xb, xc = rk4_step_towed_pair(ma, xa, ua, mb, xb, ub, xc, P, t, DT)
        else:
            xa_next = rk4_step(ma, t, xa, ua, Environment(force=f.force_a), DT)
            xb_next = rk4_step(mb, t, xb, ub, Environment(force=f.force_b), DT)
            xc = cable_rk4_step(t, xc, ta, tb, ZERO, P, DT)
            xa, xb = xa_next, xb_next
    return log


def test_pair_on_course_hold_is_pulled_astern_and_inward() -> None:
    free = _pair_run(False, 40.0, autopilot=True)
    towed = _pair_run(True, 40.0, autopilot=True)
    assert np.all(np.isfinite(towed["tension"]))
    assert towed["tension"].max() < 150.0  # bounded: well below twice the Otter's bollard pull
    steady = towed["tension"][-200:]
    assert steady.min() > 20.0 and steady.max() < 60.0  # ≈ 37 N: half the bight's drag each
    gap_free = free["b"][-1, 1] - free["a"][-1, 1]
    gap_towed = towed["b"][-1, 1] - towed["a"][-1, 1]
    assert gap_towed < gap_free - 0.3  # pulled inward (≈ 0.8 m)
    assert towed["a"][-1, 0] < free["a"][-1, 0] - 0.1  # and astern (≈ 0.4 m)
    assert towed["b"][-1, 0] < free["b"][-1, 0] - 0.1
    np.testing.assert_allclose(towed["tension"][:, 0], towed["tension"][:, 1], atol=1e-6)
    assert towed["stretch"][-1] > 0.0


def test_pair_at_constant_thrust_ends_in_a_tug_of_war_at_the_thrust() -> None:
    """Without steering the tow at the stern turns each hull away from its partner
    until the hulls stop and pull straight apart: the tension is then the thrust."""
    free = _pair_run(False, 60.0, autopilot=False)
    towed = _pair_run(True, 60.0, autopilot=False)
    mono = _pair_run(True, 60.0, autopilot=False, monolithic=True)
    assert np.all(np.isfinite(towed["tension"]))
    model = otter().model
    assert isinstance(model, USVModel)
    thrust = surge_trim_force(model.params, 1.0)  # ≈ 77.5 N, both propellers at trim
    assert towed["tension"].max() < 1.2 * thrust
    np.testing.assert_allclose(towed["tension"][-1], thrust, rtol=0.01)
    np.testing.assert_allclose(np.degrees(towed["heading"][-1]), [270.0, 90.0], atol=1.0)
    assert towed["a"][-1, 0] < free["a"][-1, 0] - 30.0  # held back: ≈ 12 m against 60 m
    # The world's partitioned coupling matches the monolithic RK4 of the three bodies.
    np.testing.assert_allclose(towed["a"], mono["a"], atol=0.15)
    assert np.abs(towed["tension"] - mono["tension"]).max() < 3.0  # ≈ 2 N in the first snatch
