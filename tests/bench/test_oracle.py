"""The oracle (physical limit per column): an analytic optimum, the envelope, the bound."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("casadi", reason="the oracle needs CasADi (pip install 'flexfollow[oracle]')")

from flexfollow.bench import oracle
from flexfollow.bench.controllers import REGISTRY
from flexfollow.bench.runner import Spec, run_many, true_formation_error
from flexfollow.bench.situations import SUITE_VERSION, Situation, VehicleKind
from flexfollow.vehicles.simple_marine import USIM_MARINE


def _catch_up(lag: float, u: float, v_max: float, a_max: float, horizon: float,
              step: float) -> tuple[oracle.Problem, float]:  # fmt: skip
    """A slot moving north at u; the follower starts ``lag`` behind it at speed u."""
    t = np.arange(0.0, horizon + 1e-9, 0.05)
    slot = np.stack([u * t, np.zeros_like(t)], axis=1)
    leader = slot + np.array([50.0, 0.0])
    env = oracle.Envelope(v_max, 0.0, math.inf, math.inf, math.inf, math.inf, a_max)
    problem = oracle.Problem(
        time=t, slot=slot, leader=leader, window=(0.0, horizon),
        start_position=np.array([-lag, 0.0]), start_velocity=np.array([u, 0.0]),
        envelope=env, drift=np.zeros(2),
    )  # fmt: skip
    # Velocity-controlled follower with |v| ≤ v_max (a relaxation of the point mass):
    # it closes at v_max − u, e(t) = lag − (v_max − u) t until it arrives, so
    # ∫e² = lag³ / (3 (v_max − u)) and the RMS over the horizon is its root mean.
    exact = math.sqrt(lag**3 / (3.0 * (v_max - u)) / horizon)
    return problem, exact


def test_a_slot_faster_than_the_follower_gives_the_closed_form_optimum() -> None:
    # The slot runs north at 4 m/s; the follower (|v| ≤ 3 m/s) starts on it at
    # 3 m/s. Nothing beats full speed along the line, so e(t) = (4 − 3) t: the
    # score (RMS over the samples t_j of [0, T]) is √(mean t_j²) ≈ T/√3.
    horizon = 30.0
    t = np.arange(0.0, horizon + 1e-9, 0.05)
    slot = np.stack([4.0 * t, np.zeros_like(t)], axis=1)
    env = oracle.Envelope(3.0, 0.0, 1.0, 1.0, 1.0, 0.5, math.inf)
    problem = oracle.Problem(
        time=t, slot=slot, leader=slot + np.array([30.0, 0.0]), window=(0.0, horizon),
        start_position=np.zeros(2), start_velocity=np.array([3.0, 0.0]),
        envelope=env, drift=np.zeros(2), keep_out=3.0,
    )  # fmt: skip
    sol = oracle.solve(problem)
    assert sol.success, sol.status
    exact = math.sqrt(float(np.mean(t**2)))
    assert sol.rms == pytest.approx(exact, rel=1e-5)
    assert sol.p95 == pytest.approx(float(np.percentile(t, 95.0)), rel=1e-5)
    # In a current of 0.5 m/s from astern the envelope holds through the water:
    # the follower makes 3.5 m/s over ground and falls behind at 0.5 m/s.
    drifted = replace(problem, drift=np.array([0.5, 0.0]), start_velocity=np.array([3.5, 0.0]))
    sol = oracle.solve(drifted)
    assert sol.success, sol.status
    assert sol.rms == pytest.approx(0.5 * exact, rel=1e-5)


def test_the_acceleration_limit_costs_what_the_ramp_says() -> None:
    # A slot 20 m ahead at 1 m/s; the follower (|v| ≤ 3 m/s, |a| ≤ 0.5 m/s²)
    # starts at 1 m/s. Without the acceleration limit it would close at 2 m/s
    # (the closed form of _catch_up, a lower bound); with it, it needs 4 s to
    # reach 3 m/s and as long to slow down, so it must do clearly worse.
    problem, exact = _catch_up(20.0, 1.0, 3.0, 0.5, 40.0, 0.5)
    sol = oracle.solve(problem)
    assert sol.success, sol.status
    assert sol.rms > 1.1 * exact
    acc = np.linalg.norm(np.diff(sol.velocity, axis=0), axis=1) / 0.05
    assert acc.max() <= 0.5 * (1.0 + 1e-4)


def test_the_keep_out_radius_holds() -> None:
    # The slot runs through the leader's keep-out circle: the oracle stays out.
    t = np.arange(0.0, 40.0 + 1e-9, 0.05)
    leader = np.stack([t, np.zeros_like(t)], axis=1)
    slot = leader + np.array([0.0, 1.0])  # 1 m abeam, inside a 5 m keep-out
    env = oracle.Envelope(3.0, 0.0, 2.0, 2.0, 2.0, 1.0, math.inf)
    problem = oracle.Problem(
        time=t, slot=slot, leader=leader, window=(10.0, 40.0),
        start_position=np.array([0.0, 10.0]), start_velocity=np.array([1.0, 0.0]),
        envelope=env, drift=np.zeros(2), keep_out=5.0,
    )  # fmt: skip
    sol = oracle.solve(problem)
    assert sol.success, sol.status
    assert sol.min_separation >= 5.0 - 0.05  # imposed at the 0.5 s nodes
    assert sol.rms == pytest.approx(4.0, abs=0.05)  # on the circle, 4 m from the slot


def test_envelope_names_a_bad_field() -> None:
    with pytest.raises(ValueError, match="a_lat"):
        oracle.Envelope(3.0, 0.0, 1.0, 1.0, -1.0, 1.0, math.inf)
    with pytest.raises(ValueError, match="v_min"):
        oracle.Envelope(3.0, 4.0, 1.0, 1.0, 1.0, 1.0, math.inf)


def test_identification_recovers_the_simple_marine_acceleration_limit() -> None:
    env = oracle.identify(VehicleKind.SIMPLE_MARINE)
    # uSimMarine-like: acceleration capped at max_accel; the envelope is that
    # times the margin (at least, and not much more).
    assert env.a_acc >= USIM_MARINE.max_accel
    assert env.a_acc <= USIM_MARINE.max_accel * oracle.MARGIN * 1.01
    assert env.v_max >= 4.0  # commanded u_max is reached
    assert env.v_min == 0.0 and math.isinf(env.a_max)


@pytest.fixture(scope="module")
def quick_column() -> tuple[oracle.Column, oracle.Solution]:
    col = oracle.column_problem(Situation.SHARP_TURN, VehicleKind.SIMPLE_MARINE, quick=True)
    return col, oracle.solve(col.problem)


def test_slot_track_is_the_benchmark_slot() -> None:
    from flexfollow.bench.situations import build_case

    case = build_case(Situation.SHARP_TURN, VehicleKind.SIMPLE_MARINE,
                      oracle._reference_controller, 0, quick=True)  # fmt: skip
    r = case.world.run(case.duration)
    slot = oracle.slot_track(r)
    mine = np.linalg.norm(slot[:, :2] - r["follower"].position[:, :2], axis=1)
    theirs = true_formation_error(r, planar=True)
    ok = np.isfinite(theirs)
    np.testing.assert_allclose(mine[ok], theirs[ok], atol=1e-9)


def test_the_oracle_is_below_every_controller_on_a_quick_column(
    quick_column: tuple[oracle.Column, oracle.Solution],
) -> None:
    col, sol = quick_column
    assert sol.success, sol.status
    assert sol.min_separation >= PROFILE_RADIUS
    specs = [
        Spec(name, tuple(sorted(entry.defaults.items())), SHARP, SIMPLE, 0, True, name)
        for name, entry in REGISTRY.items()
        if VehicleKind.SIMPLE_MARINE in entry.vehicles
    ]
    outcomes = run_many(specs, processes=1)
    scores = {o.controller: o.rms_error for o in outcomes if o.rms_error is not None}
    assert len(scores) == len(specs)
    assert all(sol.rms <= rms for rms in scores.values()), (sol.rms, scores)
    assert sol.rms > 0.0  # a turn costs even the oracle something
    assert sol.rms <= col.reference_rms


SHARP, SIMPLE = Situation.SHARP_TURN, VehicleKind.SIMPLE_MARINE
PROFILE_RADIUS = 3.0 - 0.05  # simple_marine's collision radius, less the node slack


def test_stored_values_cover_the_suite_and_are_bounds() -> None:
    path = oracle.OUT
    if not path.exists():
        pytest.skip(f"{path.name} not generated for suite version {SUITE_VERSION}")
    data = json.loads(path.read_text())
    assert data["suite_version"] == SUITE_VERSION
    for key, entry in data["columns"].items():
        assert entry["success"], key
        assert entry["rms"] <= entry["reference_rms"] + 1e-3, key


def test_stored_values_are_below_every_controller_in_the_published_benchmark() -> None:
    bench = Path(__file__).parents[2] / "docs" / "benchmark.json"
    if not oracle.OUT.exists() or not bench.exists():
        pytest.skip("no stored oracle or no published benchmark")
    data = json.loads(oracle.OUT.read_text())["columns"]
    published = json.loads(bench.read_text())
    if published["suite_version"] != SUITE_VERSION or published["quick"]:
        pytest.skip("the published benchmark is not the full run of this suite version")
    checked = 0
    for o in published["outcomes"]:
        key = f"{o['vehicle']}/{o['situation']}"
        if key in data and o["rms_error"] is not None and o["seed"] == published["seed"]:
            assert data[key]["rms"] <= o["rms_error"] + 1e-3, (key, o["label"], o["rms_error"])
            checked += 1
    assert checked > 0


def _straight_intercept(d0: np.ndarray, u: np.ndarray, v: float, r: float, delay: float) -> float:
    """Earliest τ ≥ delay with |d0 + u τ| ≤ r + v (τ − delay), by bisection (|u| < v:
    the left side grows slower than the right, so the crossing is unique)."""
    lo, hi = delay, 1e4
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if float(np.linalg.norm(d0 + u * mid)) <= r + v * (mid - delay):
            hi = mid
        else:
            lo = mid
    return hi


@pytest.mark.parametrize("delay", [0.0, 0.5, 2.0])
def test_min_time_to_a_moving_slot_is_the_straight_intercept(delay: float) -> None:
    # The slot runs east at 2 m/s from 40 m north of the follower, which moves
    # north at 2 m/s and holds that for the delay; with no keep-out the fastest
    # arrival is the straight line at v_max from where the delay leaves it.
    t = np.arange(0.0, 120.0 + 1e-9, 0.05)
    u = np.array([0.0, 2.0])
    slot = np.array([40.0, 0.0]) + t[:, None] * u
    v0 = np.array([2.0, 0.0])
    res = oracle.min_time_to_slot(
        t, slot, slot + np.array([0.0, 30.0]), np.zeros(2), v0,
        v_max=3.0, radius=6.0, delay=delay, guess=20.0,
    )  # fmt: skip
    assert res.success, res.status
    d0 = np.array([40.0, 0.0]) - delay * v0
    assert res.time == pytest.approx(_straight_intercept(d0, u, 3.0, 6.0, delay), rel=1e-4)


def test_min_time_round_a_keep_out_is_tangent_arc_tangent() -> None:
    # A still slot 100 m north, a still leader half-way with a 20 m keep-out: the
    # shortest path is two tangents of √(50² − 20²) and the arc between them,
    # R (π − 2 acos(R / 50)); at 3 m/s that length takes length / 3 seconds.
    t = np.arange(0.0, 80.0 + 1e-9, 0.05)
    slot = np.tile([100.0, 0.0], (t.size, 1))
    leader = np.tile([50.0, 0.0], (t.size, 1))
    res = oracle.min_time_to_slot(
        t, slot, leader, np.zeros(2), np.zeros(2), v_max=3.0, radius=1e-3, keep_out=20.0,
        guess=40.0,
    )  # fmt: skip
    assert res.success, res.status
    length = 2.0 * math.sqrt(50.0**2 - 20.0**2) + 20.0 * (math.pi - 2.0 * math.acos(20.0 / 50.0))
    assert res.time == pytest.approx(length / 3.0, rel=2e-3)
    assert res.min_separation >= 20.0 - 1e-6
    # the straight line would have taken 100 / 3 s: the keep-out costs time
    assert res.time > 100.0 / 3.0 + 2.0


def test_min_time_names_a_bad_argument() -> None:
    t = np.arange(0.0, 10.0, 0.05)
    z = np.zeros((t.size, 2))
    with pytest.raises(ValueError, match=r"v_max must be > 0, got -1\.0"):
        oracle.min_time_to_slot(t, z, z, np.zeros(2), np.zeros(2), v_max=-1.0, radius=1.0)
    with pytest.raises(ValueError, match="inside keep_out"):
        oracle.min_time_to_slot(
            t, z, z, np.zeros(2), np.zeros(2), v_max=1.0, radius=1.0, keep_out=5.0, guess=5.0
        )


@pytest.mark.parametrize(("delay", "expected"), [(0.0, 49.0 / 3.0), (2.0, 49.0 / 3.0 + 2.0)])
def test_reentry_after_a_slot_that_outruns_the_follower(delay: float, expected: float) -> None:
    # The slot sits on the follower for 1 s, runs north at 5 m/s (> v_max = 3) for
    # 10 s, then stops 50 m away. Within r = 1 m: lost once 5 (t − 1) − 1 > 3 t, so
    # from t = 3 s (later with a held still start); back when 50 − 1 = 3 (t − delay).
    t = np.arange(0.0, 40.0 + 1e-9, 0.05)
    north = np.clip(5.0 * (t - 1.0), 0.0, 50.0)
    slot = np.stack([north, np.zeros_like(t)], axis=1)
    res = oracle.reentry_time(t, slot, np.zeros(2), np.zeros(2), v_max=3.0, radius=1.0,
                              delay=delay)  # fmt: skip
    assert res.reentry == pytest.approx(expected, abs=1e-6)
    assert res.escape is not None and res.escape == pytest.approx(
        3.0 if delay == 0.0 else 1.2, abs=1e-6
    )  # with the delay: 5 (t − 1) − 1 > 0 while it still stands at the origin


def test_reentry_is_after_the_last_escape_not_the_first() -> None:
    # Out at 5 m/s for 10 s (to 50 m), still until t = 30 s (a follower at 3 m/s can be
    # back within 1 m at 49/3 s), then 5 m/s again for 40 s (to 250 m: it outruns the
    # reach 1 + 3 t from t = 50.5 s), then still: back for good when 249 = 3 t, at
    # t = 83 s, not 16.3 s.
    t = np.arange(0.0, 100.0 + 1e-9, 0.05)
    north = np.clip(5.0 * (t - 1.0), 0.0, 50.0) + np.clip(5.0 * (t - 30.0), 0.0, 200.0)
    slot = np.stack([north, np.zeros_like(t)], axis=1)
    res = oracle.reentry_time(t, slot, np.zeros(2), np.zeros(2), v_max=3.0, radius=1.0)
    assert res.escape == pytest.approx(3.0, abs=1e-6)
    assert res.reentry == pytest.approx(83.0, abs=1e-6)


def test_reentry_none_when_the_follower_can_keep_up() -> None:
    t = np.arange(0.0, 20.0, 0.05)
    slot = np.stack([2.0 * t, np.zeros_like(t)], axis=1)  # 2 m/s < v_max
    res = oracle.reentry_time(t, slot, np.zeros(2), np.array([2.0, 0.0]), v_max=3.0, radius=1.0)
    assert res == oracle.Reentry(None, None)
    with pytest.raises(ValueError, match="radius must be > 0"):
        oracle.reentry_time(t, slot, np.zeros(2), np.zeros(2), v_max=3.0, radius=0.0)
    with pytest.raises(ValueError, match=r"start_position must be a finite \(2,\) vector"):
        oracle.reentry_time(t, slot, np.zeros(3), np.zeros(2), v_max=3.0, radius=1.0)


def test_the_docs_tables_are_the_stored_oracle_s() -> None:
    """docs/benchmark-oracle.md's envelope and values tables are generated from the
    stored oracle of this suite version and the published benchmark (no suite-v1
    figures left behind, none typed by hand)."""
    docs = Path(__file__).resolve().parents[2] / "docs"
    text = (docs / "benchmark-oracle.md").read_text(encoding="utf-8")
    bench = json.loads((docs / "benchmark.json").read_text())
    assert bench["suite_version"] == SUITE_VERSION
    assert text == oracle.update_docs(text, oracle.stored(), bench), (
        "python -m flexfollow.bench.oracle --docs docs/benchmark-oracle.md"
    )
    values = text.split("<!-- oracle:values -->\n", 1)[1].split("<!-- oracle:values end -->")[0]
    assert values.count("\n|") == 2 + len(oracle.stored()) - 1
    assert f"best in benchmark v{SUITE_VERSION}" in values


def test_only_this_suite_version_s_oracle_is_shipped() -> None:
    shipped = sorted(p.name for p in oracle.OUT.parent.glob("oracle_v*.json"))
    assert shipped == [f"oracle_v{SUITE_VERSION}.json"]
