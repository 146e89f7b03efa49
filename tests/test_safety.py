"""The safety layer (flexfollow.safety, docs/safety.md).

* the projections: closed form against hand-derived answers and a dense grid,
  the several-constraint solve and the non-stopping (annulus) solve against
  sampled optima;
* the configuration's validation and defaults;
* a seeded property test: a kinematic follower (ṙ = ν after a set-point
  delay) driven by a reckless controller that swaps its slot across the
  leader, wrapped in the safety layer, never enters R_s under random leader
  manoeuvres, delays and report noise — while the same controller unwrapped
  does;
* follower–follower keep-out;
* on the vehicle models, benchmark situations with wrapped baselines and
  flexfollow + safety: no collision (the full table: benchmarks/safety_separation.py).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from flexfollow import (
    Command,
    Follower,
    Formation,
    Gains,
    LeaderMeasurement,
    Limits,
    SafetyAction,
    VehicleResponse,
    VehicleState,
)
from flexfollow.controller import Controller, LeaderInput, NeighbourAware
from flexfollow.safety import (
    GoAround,
    SafeController,
    SafetyConfig,
    SafetyFilter,
    SafetyLayer,
    project,
    project_min_speed,
    project_one,
)

# ----------------------------------------------------------------- projections


def test_project_one_hand_derived_cases() -> None:
    n = np.array([1.0, 0.0])
    # inside the ball: the half-space projection ν + (b − n·ν) n
    x, ok = project_one([-2.0, 0.5], n, 1.0, 3.0)
    assert ok and np.allclose(x, [1.0, 0.5])
    # already feasible: unchanged
    x, ok = project_one([2.0, -1.0], n, 1.0, 3.0)
    assert ok and np.allclose(x, [2.0, -1.0])
    # too fast but feasible direction: radial scaling
    x, ok = project_one([5.0, 5.0], n, 1.0, 3.0)
    assert ok and np.allclose(x, [3.0 / math.sqrt(2.0), 3.0 / math.sqrt(2.0)])
    # both bind: the point of the line x = 1 on the circle of radius 3, on ν's side
    x, ok = project_one([-1.0, 5.0], n, 1.0, 3.0)
    assert ok and np.allclose(x, [1.0, math.sqrt(8.0)])
    # empty set (b > u_max): the least violation, flagged
    x, ok = project_one([0.0, 0.0], n, 4.0, 3.0)
    assert not ok and np.allclose(x, [3.0, 0.0])


def _grid_2d(u_max: float, n: int = 801) -> np.ndarray:
    g = np.linspace(-u_max, u_max, n)
    xx, yy = np.meshgrid(g, g)
    pts = np.stack([xx.ravel(), yy.ravel()], axis=1)
    return pts[np.einsum("ij,ij->i", pts, pts) <= u_max * u_max]


def test_project_one_matches_a_dense_grid() -> None:
    rng = np.random.default_rng(1)
    grid = _grid_2d(2.0, 501)
    h = 4.0 / 500
    for _ in range(60):
        nu = rng.uniform(-4.0, 4.0, 2)
        ang = rng.uniform(0.0, 2.0 * math.pi)
        n = np.array([math.cos(ang), math.sin(ang)])
        b = float(rng.uniform(-2.0, 1.9))
        x, ok = project_one(nu, n, b, 2.0)
        assert ok
        assert float(n @ x) >= b - 1e-9 and float(x @ x) <= 4.0 + 1e-9
        feas = grid[grid @ n >= b]
        best = float(np.min(np.linalg.norm(feas - nu, axis=1)))
        dist = float(np.linalg.norm(x - nu))
        assert dist <= best + 1e-12  # nothing on the grid is nearer
        assert best <= dist + 4.0 * h  # and the grid optimum is as near, within its spacing


@pytest.mark.parametrize("dim", [2, 3])
def test_project_several_constraints_is_the_optimum(dim: int) -> None:
    rng = np.random.default_rng(10 + dim)
    samples = rng.normal(size=(60_000 if dim == 3 else 30_000, dim))
    samples *= (
        rng.uniform(0.0, 1.0, len(samples)) ** (1.0 / dim) / np.linalg.norm(samples, axis=1)
    )[:, None]
    checked = 0
    for _ in range(40):
        u_max = float(rng.uniform(1.0, 4.0))
        m = int(rng.integers(2, 6))
        a = rng.normal(size=(m, dim))
        a /= np.linalg.norm(a, axis=1)[:, None]
        b = rng.uniform(-1.0, 0.6, m) * u_max
        nu = rng.uniform(-2.0, 2.0, dim) * u_max
        x, ok = project(nu, a, b, u_max)
        pts = samples * u_max
        feas = pts[np.all(pts @ a.T >= b, axis=1)]
        if not ok:
            assert feas.shape[0] == 0  # claimed empty: no sample is feasible
            continue
        assert np.all(a @ x >= b - 1e-7) and float(x @ x) <= u_max * u_max * (1 + 1e-9)
        if feas.shape[0]:
            best = float(np.min(np.linalg.norm(feas - nu, axis=1)))
            assert float(np.linalg.norm(x - nu)) <= best + 1e-9
        # local optimality: small feasible moves do not get nearer
        for _k in range(200):
            y = x + rng.normal(scale=1e-3 * u_max, size=dim)
            if np.all(a @ y >= b) and float(y @ y) <= u_max * u_max:
                assert float(np.linalg.norm(y - nu)) >= float(np.linalg.norm(x - nu)) - 1e-12
        checked += 1
    assert checked >= 20


def test_project_agrees_with_the_closed_form_for_one_constraint() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        dim = int(rng.integers(2, 4))
        n = rng.normal(size=dim)
        n /= np.linalg.norm(n)
        b = float(rng.uniform(-2.0, 1.9))
        nu = rng.uniform(-5.0, 5.0, dim)
        x1, ok1 = project_one(nu, n, b, 2.0)
        x2, ok2 = project(nu, n[None, :], np.array([b]), 2.0)
        assert ok1 and ok2
        assert np.allclose(x1, x2, atol=1e-9)


def test_project_relaxes_an_empty_set_uniformly() -> None:
    # Two obstacles demand opposite motion faster than possible: |x| ≤ 1, x ≥ 0.8, −x ≥ 0.8.
    a = np.array([[1.0, 0.0], [-1.0, 0.0]])
    x, ok = project([0.3, 0.2], a, np.array([0.8, 0.8]), 1.0)
    assert not ok
    assert abs(x[0]) < 1e-5  # the relaxed set is the line x = 0 (s = 0.8)
    assert abs(x[1] - 0.2) < 1e-5


def test_project_min_speed_is_the_nearest_point_of_the_annulus_set() -> None:
    rng = np.random.default_rng(5)
    grid = _grid_2d(2.5, 501)
    r_grid = np.linalg.norm(grid, axis=1)
    spacing = 5.0 / 500
    checked = 0
    for _ in range(80):
        u_min = float(rng.uniform(0.3, 1.0))
        m = int(rng.integers(1, 3))
        ang = rng.uniform(0.0, 2.0 * math.pi, m)
        a = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        b = rng.uniform(-1.5, 1.0, m)
        nu = rng.uniform(-1.0, 1.0, 2) * 0.5 * u_min  # inside the disk: the hard case
        x, ok = project_min_speed(nu, a, b, 2.5, u_min)
        feas = grid[np.all(grid @ a.T >= b, axis=1) & (r_grid >= u_min)]
        if not ok:
            continue
        assert np.all(a @ x >= b - 1e-7)
        assert u_min - 1e-9 <= float(np.linalg.norm(x)) <= 2.5 + 1e-9
        best = float(np.min(np.linalg.norm(feas - nu, axis=1)))
        dist = float(np.linalg.norm(x - nu))
        assert dist <= best + 1e-9
        assert best <= dist + 4.0 * spacing
        checked += 1
    assert checked >= 40


# ----------------------------------------------------------------- configuration


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("radius", 0.0),
        ("radius", math.nan),
        ("margin", -1.0),
        ("decay", 0.0),
        ("delay", -0.1),
        ("time_constant", -1.0),
        ("u_min", -0.5),
        ("turn_rate", 0.0),
        ("turn_radius", -3.0),
        ("turn_delay", -1.0),
        ("clearance", -1.0),
        ("bow_length", -2.0),
        ("leader_timeout", 0.0),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=rf"SafetyConfig\.{field}"):
        SafetyConfig(**{"radius": 5.0, field: value})


def test_config_rejects_non_bool_switches() -> None:
    with pytest.raises(TypeError, match=r"SafetyConfig\.go_around"):
        SafetyConfig(5.0, go_around=1)  # type: ignore[arg-type]


def test_for_formation_defaults() -> None:
    cfg = SafetyConfig.for_formation(
        Formation(30.0, 240.0), Limits(3.0, 0.5), VehicleResponse(1.0, 0.5, 3.0)
    )
    assert cfg.radius == pytest.approx(12.0)
    assert cfg.margin == pytest.approx(1.5)
    assert cfg.go_around_radius == pytest.approx(15.0) and cfg.go_around_radius < 30.0
    assert cfg.bow_length == 0.0
    assert cfg.delay == 0.5 and cfg.time_constant == 1.0
    assert cfg.decay == pytest.approx(1.0 / 3.0)
    assert cfg.u_min == 0.5
    assert cfg.horizontal
    # a follower stacked above its leader keeps a spherical keep-out, with the floor
    above = SafetyConfig.for_formation(Formation(0.0, 0.0, 90.0), Limits(3.0))
    assert above.radius == 1.0 and not above.horizontal


# ----------------------------------------------------------------- filter details


def test_filter_leaves_a_safe_command_alone_and_counts_what_it_changes() -> None:
    f = SafetyFilter(SafetyConfig(5.0, decay=1.0), Limits(3.0), planar=True)
    own = np.array([0.0, 0.0, 0.0])
    leader = np.array([[20.0, 0.0, 0.0]])
    nu = np.array([1.0, 2.0, 0.0])
    out, act = f.filter(own, np.zeros(3), nu, leader)
    assert act is SafetyAction.NONE and np.array_equal(out, nu)
    # 6 m off a 5 m keep-out, heading at it at 3 m/s: closing may be at most α h = 1 m/s
    out, act = f.filter(np.array([14.0, 0.0, 0.0]), np.zeros(3), np.array([3.0, 0.0, 0.0]), leader)
    assert act is SafetyAction.FILTERED
    assert out[0] == pytest.approx(1.0)
    assert (f.calls, f.filtered, f.infeasible) == (2, 1, 0)


def test_filter_respects_the_minimum_speed_of_a_vehicle_that_cannot_stop() -> None:
    cfg = SafetyConfig(5.0, decay=0.5, u_min=1.0)
    f = SafetyFilter(cfg, Limits(2.5, 1.0), planar=True)
    # Leader 8 m ahead, still; nominal: full speed at it. Without u_min the answer would
    # be to slow to 1.5 m/s... with a 3 m/s decay of 0.5·3 = 1.5; ask for a harder case:
    out, act = f.filter(
        np.array([-6.0, 0.0, 0.0]), np.zeros(3), np.array([0.2, 0.0, 0.0]), np.zeros((1, 3))
    )
    assert act is SafetyAction.FILTERED
    assert math.hypot(out[0], out[1]) >= 1.0 - 1e-9  # it keeps moving...
    assert out[0] <= 0.5 * (6.0 - 5.0) + 1e-9  # ...without closing faster than α h


def test_turn_aware_check_turns_away_early_when_heading_at_the_leader() -> None:
    """A slow-turning vehicle (u_min 1 m/s, 3°/s) heading at a still obstacle 15 m off at
    2 m/s: the CBF alone accepts 'keep going' (it may close at α h = 2.7 m/s); the backup
    check does not: after the 1 s hold neither turning circle, 38 m at 2 m/s nor 19 m at
    1 m/s, clears R_s + margin = 6 m (they pass 2.2 m and 4 m off)."""
    cfg = SafetyConfig(5.0, margin=1.0, decay=0.3, u_min=1.0, turn_rate=math.radians(3.0))
    f = SafetyFilter(cfg, Limits(2.0, 1.0), planar=True)
    plain = SafetyFilter(replace(cfg, turn_rate=None), Limits(2.0, 1.0), planar=True)
    own, vel = np.zeros(3), np.array([2.0, 0.0, 0.0])
    obs = np.array([[15.0, 0.0, 0.0]])
    nu = np.array([2.0, 0.0, 0.0])
    _, act_plain = plain.filter(own, vel, nu, obs)
    assert act_plain is SafetyAction.NONE
    out, act = f.filter(own, vel, nu, obs)
    assert act is SafetyAction.FILTERED
    assert not np.allclose(out, nu)
    # 40 m off, the same command is recoverable and stays
    out40, act40 = f.filter(own, vel, nu, np.array([[40.0, 0.0, 0.0]]))
    assert act40 is SafetyAction.NONE and np.array_equal(out40, nu)


def test_prediction_replays_the_sent_setpoints_exactly_for_a_kinematic_vehicle() -> None:
    layer = SafetyLayer(SafetyConfig(1.0, delay=0.3), Limits(5.0), planar=True)
    own = VehicleState([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    far = None  # no obstacle: apply records the set-points only
    for k, v in enumerate([1.0, 2.0, 3.0]):
        layer.apply(0.1 * k, own, np.array([v, 0.0, 0.0]), far, far)
    r, v = layer.predict(0.3, np.zeros(3), np.zeros(3))
    # at t = 0.3 the set-points of 0.0, 0.1, 0.2 act over [0.3, 0.6]: 0.1·(1 + 2 + 3)
    assert r[0] == pytest.approx(0.6)
    assert v[0] == pytest.approx(3.0)


@pytest.mark.parametrize("seed", range(4))
def test_the_far_field_shortcut_returns_what_the_full_filter_returns(seed: int) -> None:
    """SafetyLayer.apply skips the prediction and the projection when no barrier
    can be active for the set-point (SafetyLayer._far); seeded random states near
    and far, with a delay and a lag: its output must be the full filter's, bit for
    bit, and the shortcut must be taken in the far cases."""
    rng = np.random.default_rng(seed)
    cfg = SafetyConfig(8.0, margin=1.0, decay=0.3, delay=0.5, time_constant=1.5)
    layer = SafetyLayer(cfg, Limits(3.0), planar=bool(seed % 2))
    shortcuts = 0
    for k in range(400):
        t = 0.1 * k
        own = VehicleState(rng.normal(0.0, 25.0, 3), rng.normal(0.0, 1.5, 3))
        lp, lv = rng.normal(0.0, 25.0, 3), rng.normal(0.0, 1.5, 3)
        nu = rng.normal(0.0, 2.0, 3)
        want, _ = layer.filter.filter(
            own.position, own.velocity, nu, lp[None, :], lv[None, :],
            predicted=layer.predict(t, own.position, own.velocity),
        )  # fmt: skip
        shortcuts += layer._far(own, layer.filter.passthrough(nu), [lp], [lv])
        got, _ = layer.apply(t, own, nu, lp, lv)
        assert np.array_equal(got, want), (k, got, want)
    assert 40 < shortcuts < 360  # both paths are exercised


@pytest.mark.parametrize("seed", range(4))
def test_the_clear_test_never_passes_a_setpoint_the_barriers_would_not(seed: int) -> None:
    """SafetyFilter._clear decides in floats, with a slack, what the filter
    otherwise decides on the constraint arrays (n̂_o·ν ≥ b_o for every o): seeded
    random states and one to three obstacles, including set-points placed on a
    barrier's boundary. It must never say clear where an array row fails, and it
    must say clear for most of the far cases (else it would save nothing)."""
    rng = np.random.default_rng(100 + seed)
    horizontal = bool(seed % 2)
    cfg = SafetyConfig(
        8.0, margin=1.0, decay=0.3, delay=0.5, time_constant=1.5, horizontal=horizontal
    )
    filt = SafetyFilter(cfg, Limits(3.0))
    clear_far = far = 0
    for k in range(600):
        r = rng.normal(0.0, 30.0, 3)
        v = rng.normal(0.0, 1.5, 3)
        m = 1 + k % 3
        obs = rng.normal(0.0, 30.0, (m, 3))
        vel = rng.normal(0.0, 1.5, (m, 3))
        predicted = (r + 0.5 * v, v + rng.normal(0.0, 0.2, 3)) if k % 2 else None
        n, b, h = filt.constraints(r, v, obs, vel, predicted)
        x = rng.normal(0.0, 2.0, 3)
        if k % 5 == 0:  # on the boundary of the first barrier: n̂·x = b exactly, or nearly
            x = x + (b[0] - float(n[0] @ x)) * n[0]
        clear = filt._clear(x, r, v, obs, vel, predicted)
        if clear:
            assert bool(np.all(n @ x >= b)), (k, n @ x - b)
        if k % 5 and bool(np.all(h > 10.0)) and bool(np.all(n @ x - b > 1e-3)):
            far += 1
            clear_far += clear
    assert far > 50
    assert clear_far == far


def test_the_far_field_shortcut_counts_unclipped_setpoints_sent_without_a_leader() -> None:
    """With no obstacle the layer records ν as given (a lost Follower continuing at
    a leader's speed above u_max): the replay then moves faster than u_max, and the
    shortcut must not assume otherwise (found in review: (3, 0, 0) passed while
    the full filter gave (2.625, 0, 0))."""
    cfg = SafetyConfig(8.0, margin=1.0, decay=0.3, delay=0.5)
    for x_leader in np.linspace(20.75, 21.75, 5):
        layer = SafetyLayer(cfg, Limits(3.0), planar=True)
        for k in range(6):
            layer.apply(0.1 * k, VehicleState(np.zeros(3), np.zeros(3)), np.array([6.0, 0, 0]),
                        None, None)  # fmt: skip
        own = VehicleState(np.zeros(3), np.zeros(3))
        lp, lv, nu = np.array([x_leader, 0.0, 0.0]), np.zeros(3), np.array([3.0, 0.0, 0.0])
        want, _ = layer.filter.filter(
            own.position, own.velocity, nu, lp[None, :], lv[None, :],
            predicted=layer.predict(0.6, own.position, own.velocity),
        )  # fmt: skip
        got, _ = layer.apply(0.6, own, nu, lp, lv)
        assert np.array_equal(got, want), (x_leader, got, want)


def test_the_far_field_shortcut_never_applies_to_a_turn_limited_vehicle() -> None:
    cfg = SafetyConfig(8.0, delay=0.5, time_constant=1.5, u_min=0.5, turn_rate=0.2)
    layer = SafetyLayer(cfg, Limits(3.0), planar=True)
    own = VehicleState([0.0, 0.0, 0.0], [1.5, 0.0, 0.0])
    far = [np.array([1000.0, 0.0, 0.0])]
    assert not layer._far(own, np.array([1.5, 0.0, 0.0]), far, [np.zeros(3)])


# ----------------------------------------------------------------- go-around


def _leader_frame_position(d: float, bearing_deg: float) -> np.ndarray:
    b = math.radians(bearing_deg)
    return np.array([d * math.cos(b), d * math.sin(b), 0.0])


def _swap_sides(cfg: SafetyConfig, t_end: float = 150.0) -> tuple[np.ndarray, Follower]:
    """A kinematic follower (ṙ = ν) with short gains and the safety layer ``cfg``,
    on the starboard beam (90°, 30 m) of a leader heading north at 1.5 m/s, told
    at t = 0 to take the slot at 300°. Returns its relative positions in the
    leader's frame (x ahead, y starboard) and the follower."""
    f = Follower(
        Formation(30.0, 300.0), Gains(5.0, 5.0, 1.0, 5.0), Limits(3.0), planar=True, safety=cfg
    )
    v_l = np.array([1.5, 0.0, 0.0])
    own = _leader_frame_position(30.0, 90.0)
    rel = []
    for k in range(int(t_end / 0.1)):
        t = 0.1 * k
        p_l = v_l * t
        cmd = f.update(t, VehicleState(own, v_l), LeaderMeasurement(t, p_l, v_l))
        own = own + cmd.velocity * 0.1
        rel.append(own - p_l - v_l * 0.1)
    return np.array(rel), f


def test_go_around_with_a_bow_line_travels_through_the_stern() -> None:
    base = SafetyConfig.for_formation(Formation(30.0, 90.0), Limits(3.0))
    cfg = replace(base, bow_length=27.0)
    path, f = _swap_sides(cfg)
    assert f.safety is not None and f.safety.go_around_shaper.activations >= 1
    bearings = np.degrees(np.arctan2(path[:, 1], path[:, 0])) % 360.0
    assert min(bearings) >= 90.0 - 1.0  # never across the bow (bearing 0)
    assert any(170.0 < b < 190.0 for b in bearings)  # through the stern
    assert float(np.hypot(path[:, 0], path[:, 1]).min()) > cfg.radius  # outside R_s
    np.testing.assert_allclose(path[-1, :2], _leader_frame_position(30.0, 300.0)[:2], atol=0.5)


def test_go_around_takes_the_faster_side_and_stays_outside_the_keep_out() -> None:
    cfg = SafetyConfig.for_formation(Formation(30.0, 90.0), Limits(3.0))
    assert cfg.bow_length == 0.0
    q, slot = _leader_frame_position(30.0, 90.0)[:2], _leader_frame_position(30.0, 300.0)[:2]
    r_go = GoAround.VIA_FACTOR * cfg.go_around_radius
    cw = GoAround.route_time(q, slot, 1.0, r_go, 1.5, 3.0)
    ccw = GoAround.route_time(q, slot, -1.0, r_go, 1.5, 3.0)
    assert ccw < cw  # 150° round the bow beats 210° round the stern here
    path, f = _swap_sides(cfg)
    assert f.safety is not None and f.safety.go_around_shaper.activations >= 1
    bearings = np.degrees(np.arctan2(path[:, 1], path[:, 0])) % 360.0
    assert not any(120.0 < b < 240.0 for b in bearings)  # it did not go round the stern
    assert float(np.hypot(path[:, 0], path[:, 1]).min()) > cfg.radius  # outside R_s
    np.testing.assert_allclose(path[-1, :2], slot, atol=0.5)


def test_route_time_matches_the_tangent_arc_tangent_length() -> None:
    # leader at rest: time = length / u_max; q and the slot opposite at ρ, circle r
    rho, r, u = 30.0, 18.0, 2.0
    length = 2.0 * math.sqrt(rho**2 - r**2) + r * (math.pi - 2.0 * math.acos(r / rho))
    t = GoAround.route_time(np.array([0.0, rho]), np.array([0.0, -rho]), 1.0, r, 0.0, u)
    # the arc is flown in 8 chords: a little shorter than the arc
    assert t == pytest.approx(length / u, rel=5e-3)
    assert t < length / u


def test_go_around_leaves_a_safe_path_alone() -> None:
    cfg = SafetyConfig.for_formation(Formation(30.0, 240.0), Limits(3.0))
    ga = GoAround(cfg, Limits(3.0))
    target = Formation(30.0, 240.0)
    own = _leader_frame_position(60.0, 200.0)  # behind, on its way to the slot
    for k in range(20):
        assert ga.shape(0.1 * k, own, np.zeros(3), np.array([1.5, 0.0, 0.0]), target) is target
    assert ga.activations == 0


# ----------------------------------------------------------------- property test


class Reckless:
    """Straight at its slot at full speed (cuts through the leader), slot swapped by a schedule."""

    def __init__(self, distance: float, u_max: float) -> None:
        self.formation = Formation(distance, 90.0)
        self.u_max = u_max
        self.limits = Limits(u_max)
        self._last: LeaderMeasurement | None = None

    def set_formation(self, formation: Formation) -> None:
        self.formation = formation

    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
        if isinstance(leader, LeaderMeasurement):
            self._last = leader
        elif leader:
            self._last = list(leader)[-1]
        if self._last is None or self._last.velocity is None:
            return Command.from_velocity(t, np.zeros(3))
        v = self._last.velocity
        course = math.atan2(v[1], v[0])
        b = course + self.formation.bearing
        slot = self._last.position + self.formation.distance * np.array(
            [math.cos(b), math.sin(b), 0.0]
        )
        e = slot - own.position
        e[2] = 0.0
        d = float(np.linalg.norm(e))
        speed = min(self.u_max, d)  # full speed until 1 s out
        return Command.from_velocity(t, e / max(d, 1e-9) * speed)


def _episode(seed: int, wrap: str) -> tuple[float, float]:
    """One random run; returns (min separation [m], R_s [m])."""
    rng = np.random.default_rng(seed)
    dt = 0.1
    delay_steps = int(rng.integers(0, 6))
    u_max = 3.0
    dist = float(rng.uniform(15.0, 40.0))
    radius = 0.4 * dist
    noise = float(rng.uniform(0.0, 0.3))
    cfg = SafetyConfig(
        radius=radius,
        margin=1.0,
        decay=float(rng.uniform(0.2, 1.0)),
        delay=delay_steps * dt,
        clearance=0.15 * dist,
        bow_length=0.9 * dist,
    )
    lim = Limits(u_max)
    ctrl: Controller
    if wrap == "none":
        ctrl = Reckless(dist, u_max)
    elif wrap == "wrapper":
        ctrl = SafeController(Reckless(dist, u_max), cfg, lim, planar=True)
    else:  # flexfollow with pure-pursuit-like short gains, with its safety layer
        ctrl = Follower(
            Formation(dist, 90.0), Gains(1.0, 1.0, 1.0, 5.0), lim, planar=True, safety=cfg
        )
    lp = np.zeros(3)
    heading = 0.0
    speed = float(rng.uniform(0.0, 0.5 * u_max))
    rate = 0.0
    own_p = lp + np.array([0.0, dist, 0.0])
    pipe: deque[np.ndarray] = deque([np.zeros(3)] * delay_steps)
    t = 0.0
    min_sep = math.inf
    next_swap = float(rng.uniform(10.0, 40.0))
    for _ in range(int(150.0 / dt)):
        if t >= next_swap:  # reckless reference change, usually across the leader
            ctrl_f = ctrl.formation  # type: ignore[attr-defined]
            new_b = (ctrl_f.bearing_deg + float(rng.uniform(120.0, 240.0))) % 360.0
            ctrl.set_formation(Formation(dist, new_b))  # type: ignore[attr-defined]
            next_swap = t + float(rng.uniform(10.0, 40.0))
        if rng.random() < 0.02:  # random manoeuvres: turn rate and speed changes
            rate = float(rng.uniform(-0.15, 0.15))
        if rng.random() < 0.01:
            speed = float(rng.uniform(0.0, 0.5 * u_max))
        lv = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
        report = LeaderMeasurement(
            t,
            lp + np.clip(rng.normal(0.0, noise, 3), -3 * noise, 3 * noise) * [1, 1, 0],
            lv + np.clip(rng.normal(0.0, 0.1 * noise, 3), -0.3 * noise, 0.3 * noise) * [1, 1, 0],
        )
        own_v = pipe[0] if pipe else np.zeros(3)
        cmd = ctrl.update(t, VehicleState(own_p.copy(), own_v.copy()), report)
        assert math.hypot(*cmd.velocity) <= u_max * (1 + 1e-12)
        pipe.append(cmd.velocity.copy())
        applied = pipe.popleft()
        own_p = own_p + applied * dt
        heading += rate * dt
        lp = lp + lv * dt
        t += dt
        min_sep = min(min_sep, float(np.linalg.norm((own_p - lp)[:2])))
    return min_sep, radius


def test_reckless_controller_enters_the_keep_out_without_the_layer() -> None:
    """The property test below can fail: without the layer, the same runs go inside R_s."""
    inside = sum(s < r for s, r in (_episode(seed, "none") for seed in range(8)))
    assert inside >= 4


@pytest.mark.parametrize("wrap", ["wrapper", "follower"])
def test_kinematic_follower_never_enters_the_keep_out(wrap: str) -> None:
    worst = math.inf
    for seed in range(16):
        sep, radius = _episode(seed, wrap)
        worst = min(worst, sep - radius)
        assert sep >= radius, (seed, sep, radius)
    assert worst < 5.0  # the filter was really tested near its boundary


def _unicycle_episode(seed: int, wrap: bool) -> tuple[float, float]:
    """A vehicle that cannot stop (u_min) and turns at most ω, after a set-point delay."""
    rng = np.random.default_rng(100 + seed)
    dt = 0.1
    delay_steps = int(rng.integers(0, 6))
    u_min, u_max, w = 0.8, 2.5, math.radians(float(rng.uniform(3.0, 10.0)))
    dist = float(rng.uniform(25.0, 40.0))
    radius = 0.4 * dist
    cfg = SafetyConfig(
        radius=radius, margin=1.0, decay=0.3, delay=delay_steps * dt, u_min=u_min, turn_rate=w
    )
    lim = Limits(u_max, u_min)
    ctrl: Controller = Reckless(dist, u_max)
    if wrap:
        ctrl = SafeController(ctrl, cfg, lim, planar=True)
    lp, heading = np.zeros(3), 0.0
    speed = float(rng.uniform(u_min, 1.5))
    rate = 0.0
    own_p = np.array([0.0, dist, 0.0])
    chi, s_own = 0.0, speed
    pipe: deque[np.ndarray] = deque([np.array([speed, 0.0, 0.0])] * delay_steps)
    min_sep = math.inf
    next_swap = float(rng.uniform(10.0, 40.0))
    t = 0.0
    for _ in range(int(200.0 / dt)):
        if t >= next_swap:
            b = (ctrl.formation.bearing_deg + float(rng.uniform(120.0, 240.0))) % 360.0  # type: ignore[attr-defined]
            ctrl.set_formation(Formation(dist, b))  # type: ignore[attr-defined]
            next_swap = t + float(rng.uniform(20.0, 50.0))
        if rng.random() < 0.01:
            rate = float(rng.uniform(-0.03, 0.03))
        lv = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
        own_v = s_own * np.array([math.cos(chi), math.sin(chi), 0.0])
        cmd = ctrl.update(t, VehicleState(own_p.copy(), own_v), LeaderMeasurement(t, lp, lv))
        pipe.append(cmd.velocity.copy())
        applied = pipe.popleft()
        if math.hypot(applied[0], applied[1]) > 1e-9:
            err = math.remainder(math.atan2(applied[1], applied[0]) - chi, 2.0 * math.pi)
            chi += max(-w * dt, min(w * dt, err))
        s_own = min(max(math.hypot(applied[0], applied[1]), u_min), u_max)
        own_p = own_p + s_own * np.array([math.cos(chi), math.sin(chi), 0.0]) * dt
        heading += rate * dt
        lp = lp + lv * dt
        t += dt
        min_sep = min(min_sep, float(np.linalg.norm((own_p - lp)[:2])))
    return min_sep, radius


def test_non_stopping_slow_turning_vehicle_never_enters_the_keep_out() -> None:
    bare = [_unicycle_episode(seed, False) for seed in range(6)]
    assert sum(s < r for s, r in bare) >= 3  # the test can fail: unwrapped, it goes inside
    for seed in range(6):
        sep, radius = _unicycle_episode(seed, True)
        assert sep >= radius, (seed, sep, radius)


# ----------------------------------------------------------------- follower-follower


def test_followers_keep_out_of_each_other() -> None:
    """Two wrapped reckless followers swap sides through each other; neighbours keep them apart."""
    dt = 0.1
    lim = Limits(3.0)
    cfg = SafetyConfig(radius=6.0, margin=1.0, decay=0.5, delay=0.2)
    a = SafeController(Reckless(20.0, 3.0), cfg, lim, planar=True)
    b = SafeController(Reckless(20.0, 3.0), cfg, lim, planar=True)
    assert isinstance(a, NeighbourAware)
    a.controller.set_formation(Formation(20.0, 90.0))  # type: ignore[attr-defined]
    b.controller.set_formation(Formation(20.0, 180.0))  # type: ignore[attr-defined]
    pa, pb = np.array([0.0, 20.0, 0.0]), np.array([-20.0, 0.0, 0.0])
    pipes = [deque([np.zeros(3)] * 2), deque([np.zeros(3)] * 2)]
    lp = np.zeros(3)
    lv = np.array([1.0, 0.0, 0.0])
    min_ab = math.inf
    for k in range(1500):
        t = k * dt
        if k == 100:  # swap: each one's new slot is the other's old one
            a.set_formation(Formation(20.0, 180.0))
            b.set_formation(Formation(20.0, 90.0))
        rep = LeaderMeasurement(t, lp.copy(), lv.copy())
        ca = a.update(t, VehicleState(pa.copy(), pipes[0][0]), rep, neighbours=[pb])
        cb = b.update(t, VehicleState(pb.copy(), pipes[1][0]), rep, neighbours=[pa])
        pipes[0].append(ca.velocity)
        pipes[1].append(cb.velocity)
        pa = pa + pipes[0].popleft() * dt
        pb = pb + pipes[1].popleft() * dt
        lp = lp + lv * dt
        min_ab = min(min_ab, float(np.linalg.norm(pa - pb)))
    assert a.filtered > 0 and b.filtered > 0
    assert min_ab >= 6.0


# ----------------------------------------------------------------- vehicle models


def _vehicle_factory(name: str) -> Any:
    """flexfollow (vehicle gains) with its layer, or a registry baseline wrapped."""
    from flexfollow.bench.controllers import make_factory
    from flexfollow.vehicles.auv import AUVModel

    def safety(f: Formation, lim: Limits, vehicle: Any) -> SafetyConfig:
        if isinstance(vehicle.model, AUVModel):  # rate-limited reference, rudder-limited circle
            p = vehicle.model.params
            return SafetyConfig.for_formation(
                f,
                lim,
                vehicle.response,
                turn_rate=math.radians(5.0),
                turn_radius=p.u_ref / (p.nomoto_k * p.rudder_max),
                turn_delay=10.0,
            )
        return SafetyConfig.for_formation(f, lim, vehicle.response)

    if name == "flexfollow":

        def build_ff(f: Formation, lim: Limits, vehicle: Any) -> Controller:
            return Follower(
                f,
                Gains.for_vehicle(vehicle.response),
                lim,
                planar=vehicle.planar,
                safety=safety(f, lim, vehicle),
            )

        return build_ff
    base = make_factory(name, {})

    def build(f: Formation, lim: Limits, vehicle: Any) -> Controller:
        return SafeController(
            base(f, lim, vehicle), safety(f, lim, vehicle), lim, planar=vehicle.planar
        )

    return build


@pytest.mark.parametrize(
    ("situation", "kind", "name"),
    [
        *(
            ("reckless_bearing", kind, "flexfollow")
            for kind in ("otter", "remus100", "multirotor", "simple_marine")
        ),
        ("reckless_bearing", "otter", "pure_pursuit"),  # bare: 0.94 m
        ("gnss_noise", "remus100", "flexfollow"),
    ],
)
def test_no_collision_on_the_vehicle_models(situation: str, kind: str, name: str) -> None:
    """The benchmark's quick runs, wearing the layer: never below the collision radius."""
    from flexfollow.bench.situations import Situation, VehicleKind, build_case

    case = build_case(Situation(situation), VehicleKind(kind), _vehicle_factory(name), quick=True)
    body = case.world.bodies[1]
    assert body.vehicle is not None
    result = case.world.run(case.duration)
    rel = result["follower"].position - result["leader"].position
    if body.vehicle.planar:
        rel = rel[:, :2]
    sep = float(np.min(np.linalg.norm(rel, axis=1)))
    assert sep >= case.collision_radius, sep


def test_turn_rate_is_the_smaller_of_the_rate_and_the_circle_limit() -> None:
    cfg = SafetyConfig(5.0, turn_rate=0.1, turn_radius=20.0)
    assert cfg.rate_at(1.0) == pytest.approx(0.05)  # the circle binds at low speed
    assert cfg.rate_at(3.0) == pytest.approx(0.1)  # the rate limit at high speed
    assert SafetyConfig(5.0, turn_radius=20.0).rate_at(2.0) == pytest.approx(0.1)
    assert SafetyConfig(5.0).rate_at(2.0) == math.inf and not SafetyConfig(5.0).turn_limited


def test_the_neighbour_capability_is_what_the_simulator_checks() -> None:
    """World hands ``avoid`` positions to NeighbourAware controllers only."""
    from flexfollow.baselines import PurePursuit

    base = PurePursuit(Formation(20.0, 180.0), Limits(3.0))
    assert not isinstance(base, NeighbourAware)
    assert isinstance(SafeController(base, SafetyConfig(5.0), Limits(3.0)), NeighbourAware)
    assert isinstance(Follower(Formation(20.0, 180.0), Gains.paper(), Limits(3.0)), NeighbourAware)


def test_go_around_reach_moves_the_aim_out_along_the_same_ray() -> None:
    cfg = SafetyConfig.for_formation(Formation(30.0, 90.0), Limits(3.0))
    own, target = _leader_frame_position(30.0, 90.0), Formation(30.0, 300.0)
    v_l = np.array([1.5, 0.0, 0.0])
    near = GoAround(cfg, Limits(3.0)).shape(0.0, own, np.zeros(3), v_l, target)
    far = GoAround(cfg, Limits(3.0)).shape(0.0, own, np.zeros(3), v_l, target, reach=80.0)
    a = _leader_frame_position(near.distance, near.bearing_deg)[:2] - own[:2]
    b = _leader_frame_position(far.distance, far.bearing_deg)[:2] - own[:2]
    assert np.linalg.norm(b) == pytest.approx(80.0)
    assert float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)) == pytest.approx(1.0)
    assert np.linalg.norm(a) < 80.0
    # the via point itself lies on the via circle
    r_v = GoAround.VIA_FACTOR * cfg.go_around_radius
    assert near.distance == pytest.approx(r_v)


def test_a_new_reference_during_a_go_around_starts_it_afresh_and_it_ends() -> None:
    cfg = SafetyConfig.for_formation(Formation(30.0, 90.0), Limits(3.0))
    f = Follower(
        Formation(30.0, 300.0), Gains(5.0, 5.0, 1.0, 5.0), Limits(3.0), planar=True, safety=cfg
    )
    v_l = np.array([1.5, 0.0, 0.0])
    own = _leader_frame_position(30.0, 90.0)
    assert f.safety is not None
    for k in range(2000):
        t = 0.1 * k
        if k == 60:  # mid-manoeuvre: a slot on the other side again
            assert f.safety.go_around_shaper.active
            f.set_formation(Formation(30.0, 200.0))
        p_l = v_l * t
        cmd = f.update(t, VehicleState(own, v_l), LeaderMeasurement(t, p_l, v_l))
        own = own + cmd.velocity * 0.1
    rel = own - v_l * 199.9
    np.testing.assert_allclose(rel[:2], _leader_frame_position(30.0, 200.0)[:2], atol=0.5)
    assert not f.safety.go_around_shaper.active


def test_no_go_around_for_a_slot_inside_the_go_around_radius() -> None:
    cfg = SafetyConfig.for_formation(Formation(30.0, 90.0), Limits(3.0))
    ga = GoAround(cfg, Limits(3.0))
    # 85° elevation: the slot's horizontal distance 2.6 m is inside R_go = 15 m
    target = Formation(30.0, 270.0, 85.0)
    own = _leader_frame_position(30.0, 90.0)
    assert ga.shape(0.0, own, np.zeros(3), np.array([1.5, 0.0, 0.0]), target) is target
    assert ga.activations == 0


@pytest.mark.parametrize("seed", range(3))
def test_the_single_candidate_turn_check_matches_the_grid_version(seed: int) -> None:
    """The turn-rate check's first test (is the step's own set-point recoverable?)
    runs a 1-D copy of the candidate-grid arithmetic (SafetyFilter.SINGLE_CANDIDATE):
    on seeded random states, near and far, with one or two obstacles and both
    backup speeds deciding, the filter must return the same set-point bit for bit
    either way."""
    rng = np.random.default_rng(200 + seed)
    cfg = SafetyConfig(
        5.0, margin=1.0, decay=0.3, u_min=0.5, turn_rate=math.radians(6.0),
        turn_radius=8.0, delay=0.3, time_constant=1.2,
    )  # fmt: skip
    fast = SafetyFilter(cfg, Limits(2.5, 0.5), planar=bool(seed % 2))
    grid = SafetyFilter(cfg, Limits(2.5, 0.5), planar=bool(seed % 2))
    grid.SINGLE_CANDIDATE = False
    changed = 0
    for k in range(300):
        own, vel = rng.normal(0.0, 20.0, 3), rng.normal(0.0, 1.2, 3)
        m = 1 + k % 2
        obs, ovel = rng.normal(0.0, 20.0, (m, 3)), rng.normal(0.0, 1.0, (m, 3))
        nu = rng.normal(0.0, 1.5, 3)
        a, act_a = fast.filter(own, vel, nu, obs, ovel)
        b, act_b = grid.filter(own, vel, nu, obs, ovel)
        assert np.array_equal(a, b) and act_a is act_b, k
        changed += act_a is SafetyAction.FILTERED
    assert 10 < changed < 290  # both outcomes occur


def test_a_wrapper_is_reformable_exactly_when_what_it_wraps_is() -> None:
    """A schedule around a SafeController whose controller holds no formation is
    refused when the body is built (it used to fail with TypeError at the first
    change, mid-run); around a reformable one the change reaches the controller."""
    from flexfollow.controller import Reformable
    from flexfollow.sim.world import Body, FormationChange
    from flexfollow.vehicles.multirotor import MultirotorModel

    class Fixed:  # a Controller with no formation reference
        def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
            return Command.from_velocity(t, np.zeros(3))

    cfg, lim = SafetyConfig(radius=5.0), Limits(3.0)
    plain = SafeController(Fixed(), cfg, lim)
    assert not isinstance(plain, Reformable) and not hasattr(plain, "set_formation")
    schedule = (FormationChange(Formation(20.0, 90.0), time=10.0),)
    with pytest.raises(ValueError, match="schedule needs a controller"):
        Body("f", MultirotorModel(), plain, leader="l", schedule=schedule)

    inner = Reckless(20.0, 3.0)
    wrapped = SafeController(inner, cfg, lim)
    assert isinstance(wrapped, Reformable) and isinstance(wrapped, SafeController)
    Body("f", MultirotorModel(), wrapped, leader="l", schedule=schedule)
    wrapped.set_formation(Formation(25.0, 45.0))
    assert inner.formation == Formation(25.0, 45.0)
    assert wrapped.formation == Formation(25.0, 45.0)


def test_both_wrappers_copy_and_pickle_and_the_reformable_one_needs_a_reformable_inner() -> None:
    import copy
    import pickle

    from flexfollow.safety import ReformableSafeController

    cfg, lim = SafetyConfig(radius=5.0), Limits(3.0)
    for inner in (Reckless(20.0, 3.0), Follower(Formation(20.0, 90.0), Gains.paper(), lim)):
        w = SafeController(inner, cfg, lim)
        for twin in (copy.copy(w), copy.deepcopy(w), pickle.loads(pickle.dumps(w))):
            assert type(twin) is type(w) is ReformableSafeController
            twin.set_formation(Formation(22.0, 80.0))
            assert twin.formation == Formation(22.0, 80.0)
    with pytest.raises(TypeError, match="no formation reference"):
        ReformableSafeController(_Still(), cfg, lim)


class _Still:
    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
        return Command.from_velocity(t, np.zeros(3))


def test_project_nearly_parallel_constraints_on_a_tiny_ball_returns_a_point() -> None:
    """Regression (fuzzing): two nearly identical constraints on a 5.5e-7 m/s ball
    left every candidate of ν's enumeration outside the tolerance after the
    relaxation, and ``project`` raised AssertionError. It answers with the
    relaxed set's point (infeasible, finite) instead."""
    x, ok = project(
        [-2.638707149641288e-07, -4.81030294867482e-07],
        [
            [0.8227503839637007, 0.5684028551015409],
            [0.5347853320282131, -0.8449879576937614],
            [0.534785332027637, -0.8449879576941259],
            [-0.1874727405054102, -0.9822698058921445],
        ],
        [-1.5692081427031217, 3.675644651735789, 3.6756446517356247, 1.591567461102842],
        5.479090306416224e-07,
    )
    assert not ok
    assert np.all(np.isfinite(x))


def test_follower_leader_on_top_with_a_tiny_speed_limit_stays_within_it() -> None:
    """The same failure through the default controller: u_max = 1e-6 m/s and the
    leader reported stopped at the follower's own position (AssertionError on the
    second call before)."""
    from flexfollow.registry import CONTROLLERS, VEHICLES

    c = CONTROLLERS["flexfollow"].make(
        Formation(20.0, 135.0, 10.0), Limits(1e-6), VEHICLES["otter"].factory(0.3), {}
    )
    p = [-87.0, 88.0, -9.0]
    for t in (0.0, 1.0, 2.0, 3.0):
        cmd = c.update(t, VehicleState(p, [-2.0, -2.0, 2.0]), LeaderMeasurement(t, p, [0.0] * 3))
        assert np.all(np.isfinite(cmd.velocity))
        assert cmd.speed <= 1e-6 * (1.0 + 1e-9)


def _wrapped() -> SafeController:
    from flexfollow.baselines import PurePursuit

    return SafeController(
        PurePursuit(Formation(20.0, 180.0), Limits(4.0)), SafetyConfig(8.0), Limits(3.0)
    )


@pytest.mark.parametrize(
    "report",
    [
        LeaderMeasurement(0.0, [1e300, 0.0, 0.0], [1.0, 0.0, 0.0]),  # beyond MAX_COORDINATE
        LeaderMeasurement(0.0, [10.0, 0.0, 0.0], [1e300, 0.0, 0.0]),  # beyond MAX_VELOCITY
    ],
)
def test_safe_controller_ignores_reports_beyond_the_physical_range(
    report: LeaderMeasurement,
) -> None:
    """Regression (fuzzing): SafeController's own leader track took any finite report,
    and the layer's squares overflowed (OverflowError). Such a report is ignored,
    as the Follower's estimator ignores it."""
    c = _wrapped()
    own = VehicleState([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    cmd = c.update(0.0, own, report)
    assert np.all(np.isfinite(cmd.velocity)) and cmd.speed <= 4.0  # the baseline's own limit
    assert c.leader.state(0.0) is None


def test_safe_controller_finite_difference_over_a_rounding_gap_keeps_the_velocity() -> None:
    """Position-only reports 5e-324 s apart: the finite difference is infinite
    (LinAlgError in the projection before); the previous velocity is kept."""
    c = _wrapped()
    own = VehicleState([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    c.update(0.0, own, LeaderMeasurement(0.0, [10.0, 0.0, 0.0]))
    cmd = c.update(0.0, own, LeaderMeasurement(5e-324, [12.0, 0.0, 0.0]))
    assert np.all(np.isfinite(cmd.velocity))
    state = c.leader.state(5e-324)
    assert state is not None and np.array_equal(state[1], np.zeros(3))


def test_safe_controller_own_state_beyond_the_range_stops_and_counts() -> None:
    c = _wrapped()
    lead = LeaderMeasurement(0.0, [10.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    cmd = c.update(0.0, VehicleState([2e154, 0.0, 0.0], [0.0] * 3), lead)
    assert np.array_equal(cmd.velocity, np.zeros(3)) and cmd.safety is SafetyAction.FILTERED
    assert c.out_of_range_states == 1
    cmd = c.update(0.1, VehicleState([0.0] * 3, [0.0] * 3), lead)  # back in range: filtered again
    assert c.out_of_range_states == 1 and np.all(np.isfinite(cmd.velocity))


@pytest.mark.parametrize(
    ("neighbours", "match"),
    [([[math.nan, 0.0, 0.0]], "finite"), ([[2e154, 0.0, 0.0]], "MAX_COORDINATE")],
)
def test_safe_controller_refuses_bad_neighbours_by_name(neighbours: Any, match: str) -> None:
    c = _wrapped()
    own = VehicleState([0.0] * 3, [0.0] * 3)
    with pytest.raises(ValueError, match=f"neighbours.*{match}"):
        c.update(0.0, own, LeaderMeasurement(0.0, [10.0, 0, 0], [1.0, 0, 0]), neighbours=neighbours)
