"""The formation benchmark: scoring from the true leader, the suite's structure, reports."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexfollow.bench import runner, situations, suite, tune
from flexfollow.bench.controllers import REGISTRY, make_factory
from flexfollow.bench.runner import Outcome, Spec, grid, run_many, run_spec, true_formation_error
from flexfollow.bench.situations import (
    EVALUATION_SEEDS,
    PROFILES,
    SITUATIONS_QUICK,
    SUITE_VERSION,
    TRAINING,
    TRAINING_QUICK,
    TUNING_SITUATIONS,
    Situation,
    VehicleKind,
    build_case,
)
from flexfollow.demo import build as build_demo


def test_true_error_matches_the_law_for_a_follower_that_trusts_perfect_data() -> None:
    r = build_demo(seed=1).run(200.0)
    ours = true_formation_error(r, planar=True)
    lead, fol = r["leader"], r["follower"]
    k = 3000
    course = np.arctan2(lead.velocity[k, 1], lead.velocity[k, 0])
    psi = np.radians(fol.reference[k, 1])
    d = fol.reference[k, 0]
    e = lead.position[k, :2] + d * np.array([np.cos(course + psi), np.sin(course + psi)])
    assert ours[k] == pytest.approx(np.linalg.norm(e - fol.position[k, :2]), abs=1e-9)


def test_suite_structure_seeds_are_disjoint_and_every_column_has_five() -> None:
    assert SUITE_VERSION == "2"
    assert len(EVALUATION_SEEDS) >= 5 and len(set(EVALUATION_SEEDS)) == len(EVALUATION_SEEDS)
    for training in (TRAINING, TRAINING_QUICK):
        seeds = [s for _, s in training]
        assert not set(seeds) & set(EVALUATION_SEEDS)
    assert len({s for s, _ in TRAINING}) >= 3  # several situations ...
    assert len({k for _, k in TRAINING}) >= 3  # ... and several seeds
    assert {Situation.MOOS_TURN, Situation.SURVEY} <= set(Situation)
    held_out = set(Situation) - {s for s, _ in TRAINING}
    assert len(held_out) >= 6


def test_seeds_change_the_start_the_link_and_the_disturbance() -> None:
    factory = make_factory("flexfollow", {})
    a = build_case(Situation.STRAIGHT, VehicleKind.OTTER, factory, seed=0, quick=True)
    b = build_case(Situation.STRAIGHT, VehicleKind.OTTER, factory, seed=1, quick=True)
    fa, fb = a.world.bodies[1], b.world.bodies[1]
    assert not np.array_equal(fa.position, fb.position) and fa.heading != fb.heading
    assert fa.link is not None and fb.link is not None
    assert a.world.current is not None and b.world.current is not None
    assert not np.allclose(a.world.current.value(100.0), b.world.current.value(100.0))
    c = build_case(Situation.STRAIGHT, VehicleKind.OTTER, factory, seed=0, quick=True)
    assert np.array_equal(fa.position, c.world.bodies[1].position)  # and seeded


def test_every_situation_builds_for_every_vehicle() -> None:
    factory = make_factory("flexfollow", {})
    for sit in Situation:
        for kind in VehicleKind:
            case = build_case(sit, kind, factory, seed=0, quick=True, replay=False)
            assert case.window[0] < case.window[1] <= case.duration
            assert case.distance == PROFILES[kind].distance


@pytest.mark.parametrize("situation", [Situation.MOOS_TURN, Situation.STEPS])
def test_the_replayed_leader_gives_bit_identical_runs(situation: Situation) -> None:
    factory = make_factory("constant_bearing", {})
    runs = []
    for replay in (False, True):
        case = build_case(situation, VehicleKind.SIMPLE_MARINE, factory, seed=2, quick=True,
                          replay=replay)  # fmt: skip
        runs.append(case.world.run(case.duration))
    for name in ("leader", "follower"):
        assert np.array_equal(runs[0][name].position, runs[1][name].position)
        assert np.array_equal(runs[0][name].velocity, runs[1][name].velocity)


def test_moos_turn_is_the_literal_example_for_simple_marine() -> None:
    case = build_case(Situation.MOOS_TURN, VehicleKind.SIMPLE_MARINE,
                      make_factory("flexfollow", {}), seed=0, replay=False)  # fmt: skip
    route = case.world.bodies[0].controller
    wp = np.asarray(route.waypoints)  # type: ignore[union-attr]
    assert np.allclose(wp[:, :2], [[0.0, 0.0], [400.0, 0.0], [400.0, 400.0]])
    assert case.world.bodies[1].controller.formation.bearing_deg == 270.0  # type: ignore[union-attr]


def test_run_spec_scores_a_run_and_reports_failures() -> None:
    ok = run_spec(Spec("flexfollow", (), Situation.STRAIGHT, VehicleKind.OTTER, quick=True))
    assert ok.error is None and ok.rms_error is not None and ok.rms_error < 3.0
    assert ok.p95_error is not None and ok.max_error is not None
    assert ok.rms_error <= ok.max_error and ok.p95_error <= ok.max_error
    assert ok.min_separation is not None and ok.min_separation > 20.0 and not ok.collided
    assert ok.effort is not None and ok.effort > 0.0 and ok.cpu_time > 0.0
    bad = run_spec(Spec("flexfollow", (("nope", 1.0),), Situation.STRAIGHT, VehicleKind.OTTER))
    assert bad.error is not None and "nope" in bad.error and bad.rms_error is None
    wrapped = run_spec(Spec("flexfollow", (), Situation.STRAIGHT, VehicleKind.OTTER, wrapper="x"))
    assert wrapped.error is not None and "unknown wrapper 'x'" in wrapped.error


def test_an_outcome_names_the_run_that_gave_it() -> None:
    """Outcome.spec, also from a stored row (Outcome(**row)), is the spec that ran,
    on another seed when asked: the stored benchmark's runs can be repeated."""
    spec = Spec("moos_trail", (("radius", 4.0), ("nm", 2.0)), Situation.STEPS,
                VehicleKind.OTTER, 3, False, "moos_trail+safe@tuned", "safe")  # fmt: skip
    row = Outcome(controller="moos_trail", label=spec.label, situation="steps",
                  vehicle="otter", seed=3, params={"radius": 4.0, "nm": 2.0},
                  wrapper="safe").to_dict()  # fmt: skip
    assert Outcome(**row).spec() == replace(spec, params=(("nm", 2.0), ("radius", 4.0)))
    assert Outcome(**row).spec(7, quick=True).seed == 7
    assert Outcome(**row).spec(7, quick=True).quick


def test_a_registered_wrapper_wraps_the_baselines_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = []

    def wrap(ctrl, formation, limits, vehicle):  # type: ignore[no-untyped-def]
        seen.append(type(ctrl).__name__)
        return ctrl

    monkeypatch.setitem(runner.WRAPPERS, "safe", wrap)
    rows = suite.labels_for("px4")
    assert ("px4+safe", "safe", "default") in rows and len(rows) == 3  # defaults only
    assert all(w == "" for _, w, _ in suite.labels_for("flexfollow"))  # the subject is not wrapped
    o = run_spec(Spec("px4", (), Situation.STRAIGHT, VehicleKind.MULTIROTOR, quick=True,
                      label="px4+safe", wrapper="safe"))  # fmt: skip
    assert o.error is None and o.wrapper == "safe" and seen == ["PX4FollowTarget"]
    assert runner.parse_label("px4+safe@tuned") == ("px4", "safe")


def test_parallel_and_serial_runs_agree_and_duplicates_run_once() -> None:
    specs = [
        Spec("flexfollow", (("k0", k0),), Situation.STRAIGHT, VehicleKind.MULTIROTOR, quick=True)
        for k0 in (10.0, 40.0)
    ]
    serial = run_many(specs, processes=1)
    parallel = run_many([*specs, specs[0]], processes=2)
    for a, b in zip(serial, parallel, strict=False):
        assert a.rms_error == b.rms_error and a.min_separation == b.min_separation
    assert parallel[2].rms_error == parallel[0].rms_error


def test_objective_penalises_collisions_and_failures() -> None:
    base = {"controller": "x", "label": "x", "situation": "straight", "seed": 0}
    good = Outcome(**base, vehicle="otter", rms_error=3.0)  # D = 30 m → 0.1
    hit = Outcome(**base, vehicle="otter", rms_error=3.0, collided=True)
    fail = Outcome(**base, vehicle="otter", error="boom")

    def squash(rms_over_d: float) -> float:
        m = math.log1p(rms_over_d / tune.OBJECTIVE_FLOOR)
        return m / (1.0 + m)

    assert suite.objective([good]) == pytest.approx(squash(0.1))
    assert suite.objective([hit]) == pytest.approx(1.0 + squash(0.1))
    assert suite.objective([fail]) == pytest.approx(1.0 + squash(10.0))
    assert suite.objective([good]) < suite.objective([hit]) < suite.objective([fail])
    assert suite.objective([]) == math.inf
    # the report's figure keeps the plain score: RMS / D, +5 per collision, 10 failed
    assert [suite.score(o) for o in (good, hit, fail)] == pytest.approx([0.1, 5.1, 10.0])


def test_no_tracking_gain_in_the_other_runs_buys_a_collision() -> None:
    """Four training runs: one collision with the other three perfect is worse
    than no collision with those three at 1 D; one collision is better than two."""
    base = {"controller": "x", "label": "x", "seed": 0, "vehicle": "otter"}
    d = PROFILES[VehicleKind.OTTER].distance

    def run(rms_over_d: float, collided: bool = False) -> Outcome:
        return Outcome(**base, situation="straight", rms_error=rms_over_d * d, collided=collided)

    colliding = [run(0.1, collided=True), run(0.0), run(0.0), run(0.0)]
    clean_but_poor = [run(0.1), run(1.0), run(1.0), run(1.0)]
    assert suite.objective(clean_but_poor) < suite.objective(colliding)
    twice = [run(0.0, collided=True), run(0.0, collided=True), run(0.0), run(0.0)]
    assert suite.objective(colliding) < suite.objective(twice)
    failed = Outcome(**base, situation="straight", error="boom")
    assert suite.objective([run(5.0, collided=True)]) < suite.objective([failed]) < 2.0


def test_objective_rates_a_relative_improvement_the_same_in_every_run() -> None:
    """Halving a steady run's 0.3 m error is worth as much as halving a transient's
    30 m (up to the floor): a plain mean of RMS / D would value the first ~100
    times less, and the tuner would trade steady-state precision away."""
    base = {"controller": "x", "label": "x", "seed": 0, "vehicle": "otter"}

    def runs(steady: float, transient: float) -> list[Outcome]:
        return [
            Outcome(**base, situation="cross_current", rms_error=steady),
            Outcome(**base, situation="sharp_turn", rms_error=transient),
        ]

    def mean_log(rows: list[Outcome]) -> float:  # undo the squash m / (1 + m)
        q = suite.objective(rows)
        return q / (1.0 - q)

    start = mean_log(runs(0.3, 30.0))
    steady_gain = start - mean_log(runs(0.15, 30.0))
    transient_gain = start - mean_log(runs(0.3, 15.0))
    f = tune.OBJECTIVE_FLOOR  # D = 30 m: 0.01 D → 0.005 D, 1 D → 0.5 D
    assert steady_gain == pytest.approx(0.5 * math.log((f + 0.01) / (f + 0.005)))
    assert transient_gain == pytest.approx(0.5 * math.log((f + 1.0) / (f + 0.5)))
    assert steady_gain > 0.85 * transient_gain  # a plain mean of RMS / D: 0.01 times
    # a trade that halves the transient at the price of a steady state 3 times worse loses
    assert suite.objective(runs(0.9, 15.0)) > suite.objective(runs(0.3, 30.0))


def test_the_training_set_holds_a_steady_state_situation() -> None:
    """A tuning set of transients only lets the tuner give up steady precision
    (suite v2's first run); a straight, a sustained turn or a cross current is in it."""
    steady = {Situation.STRAIGHT, Situation.SUSTAINED_TURN, Situation.CROSS_CURRENT}
    assert steady & {s for s, _ in TRAINING}
    assert tuple(TUNING_SITUATIONS) == tuple(dict.fromkeys(s for s, _ in TRAINING))


def test_grid_pairs_controllers_with_vehicles_they_suit_over_every_seed() -> None:
    specs = grid({"flexfollow": {}, "px4@tuned": {"responsiveness": 0.5}}, [Situation.STRAIGHT],
                 list(VehicleKind), seeds=EVALUATION_SEEDS)  # fmt: skip
    assert len(specs) == (len(VehicleKind) + 1) * len(EVALUATION_SEEDS)
    assert {s.label for s in specs} == {"flexfollow", "px4@tuned"}


def _synthetic_bench(rows: dict[str, list[float]], collided: dict[str, int] | None = None) -> dict:
    outcomes = []
    for label, values in rows.items():
        for seed, v in enumerate(values):
            hit = (collided or {}).get(label, 0) > seed
            outcomes.append(Outcome(controller=label.split("@")[0], label=label,
                                    situation="straight", vehicle="otter", seed=seed,
                                    rms_error=v, p95_error=v, max_error=v, assembly_time=10.0,
                                    min_separation=1.0 if hit else 20.0, collided=hit,
                                    effort=0.1).to_dict())  # fmt: skip
    bench = {
        "suite_version": "test", "quick": True, "seed": 0, "dt": 0.1,
        "evaluation_seeds": [0, 1, 2, 3, 4], "training": [], "tuning_situations": [],
        "budget_per_parameter": 8, "nominal_link": {"rate_hz": 10.0, "latency": 0.1,
        "loss": 0.02, "sigma": 0.3, "velocity_std": 0.05}, "situations": ["straight"],
        "vehicles": ["otter"], "wrappers": [], "controllers": {}, "outcomes": outcomes,
        "wall_time_s": {"tuning": 0, "evaluation": 0, "total": 0},
        "runs": {"tuning": 0, "evaluation": len(outcomes), "total": len(outcomes)},
        "cpu_time_s": {"workers": 0, "main": 0},
    }  # fmt: skip
    bench["cells"] = suite.cells(bench)
    bench["verdicts"] = suite.verdicts(bench)
    return bench


def test_verdicts_against_the_best_baseline_and_each_baseline() -> None:
    bench = _synthetic_bench({
        "flexfollow": [1.0, 2.0, 3.0, 4.0, 5.0],
        "pure_pursuit": [2.0, 3.1, 3.9, 5.0, 6.1],  # ≈ 1 m worse seed for seed: a win
        "constant_bearing": [0.5, 4.0, 1.0, 6.0, 2.0],  # lower mean 2.7, noisy: a tie
        "ardupilot_classic": [0.1, 0.1, 0.1, 0.1, 0.1],  # best but collides
    }, collided={"ardupilot_classic": 1})  # fmt: skip
    v = bench["verdicts"]["flexfollow"]
    col = v["best_baseline"]["columns"][0]
    assert col["best"] == "constant_bearing"  # a colliding baseline is never the best
    assert col["verdict"] == "tie" and v["best_baseline"]["tally"] == {"win": 0, "tie": 1,
                                                                        "loss": 0}  # fmt: skip
    assert v["per_baseline"]["pure_pursuit"] == {"win": 1, "tie": 0, "loss": 0}
    assert v["per_baseline"]["ardupilot_classic"] == {"win": 1, "tie": 0, "loss": 0}
    cell = next(c for c in bench["cells"] if c["label"] == "flexfollow")
    assert cell["rms_error"]["mean"] == pytest.approx(3.0) and cell["rms_error"]["n"] == 5
    assert cell["oracle_ratio"] is None  # no oracle file for this version
    md = suite.markdown(bench)
    assert "| flexfollow | 3.00 ± 1.96 |" in md  # t(0.975, 4)·√2.5/√5 = 1.963
    assert "**2.70 ± " in md and "✗1" in md and "| *oracle (physical limit)* | — |" in md
    # counts in words, in their number: the tally is 0 / 1 / 0
    assert "per column: 0 wins, 1 tie, 0 losses" in md and "1 ties" not in md
    json.dumps(bench)  # machine-readable as is


def test_oracle_ratios_fill_in_when_an_oracle_exists(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(suite, "oracle", lambda version="": {"otter/straight": {"rms": 0.5}})
    bench = _synthetic_bench({"flexfollow": [1.0, 1.0, 1.0, 1.0, 1.0],
                              "pure_pursuit": [2.0, 2.0, 2.0, 2.0, 2.0]})  # fmt: skip
    cell = next(c for c in bench["cells"] if c["label"] == "flexfollow")
    assert cell["oracle_ratio"] == pytest.approx(2.0)
    assert "| *oracle (physical limit)* | 0.50 |" in suite.markdown(bench)


def test_quick_run_end_to_end_on_a_tiny_subset(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setattr(suite, "SITUATIONS_QUICK", (Situation.STRAIGHT,))
    monkeypatch.setattr(suite, "TRAINING_QUICK", ((Situation.STRAIGHT, 1001),))
    monkeypatch.setattr(suite, "EVALUATION_SEEDS", (0, 1))
    calls: list[tuple[str, int, int]] = []
    bench = suite.run_suite(quick=True, controllers=["flexfollow", "ardupilot_classic"],
                            budget_per_parameter=1, processes=2,
                            progress=lambda p, i, n: calls.append((p, i, n)))  # fmt: skip
    assert bench["vehicles"] == ["otter", "multirotor"]
    labels = {o["label"] for o in bench["outcomes"]}
    assert labels == {"flexfollow", "flexfollow@tuned", "ardupilot_classic",
                      "ardupilot_classic@tuned", "ardupilot_classic+safe"}  # fmt: skip
    assert all(o["error"] is None for o in bench["outcomes"])
    assert {p for p, _, _ in calls} == {"tuning", "evaluation"}
    assert calls[-1][1] == calls[-1][2]
    assert set(bench["verdicts"]) == {"flexfollow", "flexfollow@tuned"}
    tuned = bench["controllers"]["flexfollow"]["tuned"]["otter"]
    assert tuned["objective_tuned"] <= tuned["objective_default"]
    written = suite.write(bench, tmp_path)
    assert [p.name for p in written] == ["benchmark.json", "benchmark.md", "benchmark.png"]
    assert json.loads((tmp_path / "benchmark.json").read_text())["suite_version"] == "2"
    assert "## Where flexfollow wins, ties and loses" in (tmp_path / "benchmark.md").read_text()


def test_registry_and_quick_subset_cover_the_documented_columns() -> None:
    assert set(SITUATIONS_QUICK) <= set(Situation)
    for entry in REGISTRY.values():
        assert entry.vehicles


def test_assembly_time_is_the_first_hold_of_the_band_before_the_event() -> None:
    t = np.arange(0.0, 100.0, 0.5)
    err = np.where(t < 30.0, 10.0, 0.5)
    err[(t > 40.0) & (t < 42.0)] = 5.0  # a blip: the hold restarts after it
    assert runner.assembly_time(t, err, 1.0, None, hold=20.0) == pytest.approx(42.0)
    assert runner.assembly_time(t, err, 1.0, 60.0, hold=20.0) is None  # 42 + 20 > 60
    assert runner.assembly_time(t, np.full_like(t, 0.1), 1.0, 50.0) == 0.0
    err[t > 80.0] = 9.0  # leaving the band later (a turn) does not undo it
    assert runner.assembly_time(t, err, 1.0, None, hold=20.0) == pytest.approx(42.0)
    assert runner.assembly_time(t, np.full_like(t, np.nan), 1.0, None) is None


def test_the_benchmark_s_vehicles_are_the_registry_s() -> None:
    """One registry of vehicles: the suite picks four by name and builds them with
    the registry's factories (a vehicle fixed in the registry is fixed here)."""
    from flexfollow.bench.situations import PROFILES, VehicleKind
    from flexfollow.registry import VEHICLES

    assert set(PROFILES) == set(VehicleKind)
    for kind, profile in PROFILES.items():
        assert profile.factory is VEHICLES[kind.value].factory
    # and it names them only through the registry: no model module of its own
    source = Path(situations.__file__).read_text(encoding="utf-8")
    models = [m for m in ("usv", "auv", "multirotor", "simple_marine") if f"vehicles.{m}" in source]
    assert models == []


def test_tuning_tallies_count_tuned_against_defaults_in_training_and_held_out_columns() -> None:
    """Synthetic: the tuned row is better on every seed of the held-out column,
    worse on every seed of the training column, equal in the third column."""
    outcomes, cells = [], []
    errors = {"sharp_turn": (1.0, 1.5), "straight": (1.0, 0.5), "survey": (2.0, 2.0)}
    for sit, (default, tuned) in errors.items():
        for label, base in (("x", default), ("x@tuned", tuned)):
            cells.append({"label": label, "controller": "x", "vehicle": "otter", "situation": sit})
            for seed in range(5):
                jitter = 0.01 * seed  # the same per seed in both rows: a paired design
                outcomes.append(
                    {
                        "label": label,
                        "vehicle": "otter",
                        "situation": sit,
                        "seed": seed,
                        "collided": False,
                        "rms_error": base + jitter,
                    }
                )
    bench = {
        "cells": cells,
        "outcomes": outcomes,
        "vehicles": ["otter"],
        "situations": list(errors),
        "tuning_situations": ["sharp_turn"],
    }
    t = suite.tuning_tallies(bench)["x"]
    assert t["training"] == {"win": 0, "tie": 0, "loss": 1}
    assert t["held_out"] == {"win": 1, "tie": 1, "loss": 0}
    text = "\n".join(suite._tuning_lines(bench))
    assert "| x | 0 / 0 / 1 | 1 / 1 / 0 |" in text


@pytest.mark.parametrize("kind", list(VehicleKind))
def test_every_situations_leader_is_a_scenario_behaviour_of_the_leaders_registry(
    kind: VehicleKind,
) -> None:
    """The bench's leaders come from the registry a scenario file uses: each is an
    instance of its LEADERS entry's table, survives a round trip through that
    table's validation (as a file's ``behaviour`` would) and builds the leader."""
    from flexfollow.registry import LEADERS

    for sit in Situation:
        sc = situations._scene(sit, kind, 0, False)
        beh = sc.behaviour
        entry = LEADERS[beh.kind]
        assert isinstance(beh, entry.table)
        assert entry.table.model_validate(beh.model_dump()) == beh
        body = sc.leader()
        if entry.prescribed:
            assert body.trajectory is not None and body.vehicle is None
        else:  # a vehicle the behaviour steers (what it builds: the test below)
            assert body.controller is not None and body.vehicle is not None


def _direct_leader(sit: Situation, kind: VehicleKind) -> Any:
    """The leader of ``sit`` built from the sim.leaders classes directly (how the
    bench built it before it used the registry's tables): the cross-check."""
    from flexfollow.sim.leaders import Circle, Lawnmower, Scripted, ScriptEntry, WaypointRoute
    from flexfollow.sim.world import Body

    p = PROFILES[kind]
    u, d, z = p.cruise, p.distance, p.depth
    planar = p.factory().planar

    def route(wps: list[tuple[float, float]], look: float = p.lookahead) -> Any:
        pts = np.array(wps) if planar else np.array([[n, e, z] for n, e in wps])
        return WaypointRoute(pts, u, look, max(5.0, 0.4 * look))

    ctrl: Any
    if sit is Situation.SUSTAINED_TURN:
        circle = Circle((5.0 * d, 0.0, z), 5.0 * d, u, clockwise=True, start_angle_deg=180.0)
        return Body("leader", trajectory=circle)
    if sit is Situation.SHARP_TURN:
        ctrl = route([(0.0, 0.0), (170.0 * u, 0.0), (170.0 * u, 10_000.0)], 0.5 * p.lookahead)
    elif sit in (Situation.DEGRADED_LINK, Situation.GNSS_NOISE):
        a = 200.0 * u
        ctrl = route([(0.0, 0.0), (a, 0.0), (a + 1000.0, 1000.0)])
    elif sit is Situation.MOOS_TURN:
        a = 200.0 * u
        ctrl = route([(0.0, 0.0), (a, 0.0), (a, a)], 0.5 * p.lookahead)
    elif sit is Situation.STOP_RESTART:
        ctrl = Scripted([ScriptEntry(0.0, 0.0, u, depth=None if planar else z),
                         ScriptEntry(150.0, 0.0, 0.0), ScriptEntry(250.0, 0.0, u)])  # fmt: skip
    elif sit is Situation.SURVEY:
        origin = (0.0, 0.0) if planar else (0.0, 0.0, z)
        ctrl = Lawnmower(origin, 0.0, 130.0 * u, 3.0 * d, 3, u, lookahead=p.lookahead,
                         acceptance_radius=max(5.0, 0.4 * p.lookahead))  # fmt: skip
    else:
        ctrl = route([(0.0, 0.0), (10_000.0, 0.0)])
    return Body("leader", p.factory(), ctrl, position=np.array([0.0, 0.0, z]), speed=u)


@pytest.mark.parametrize("kind", [VehicleKind.OTTER, VehicleKind.AUV])
def test_the_registry_built_leaders_move_as_the_directly_built_ones(kind: VehicleKind) -> None:
    from flexfollow.sim.world import World

    for sit in Situation:
        sc = situations._scene(sit, kind, 0, False)
        ours = World([sc.leader()], dt=situations.DT).run(80.0)["leader"]
        theirs = World([_direct_leader(sit, kind)], dt=situations.DT).run(80.0)["leader"]
        assert np.array_equal(ours.position, theirs.position), sit
        assert np.array_equal(ours.velocity, theirs.velocity), sit


def test_within_reach_is_five_percent_or_five_millimetres() -> None:
    assert suite.within_reach(1.05, 1.0)  # 5 %, well above 5 mm
    assert suite.within_reach(1.0549, 1.0)  # 5 % + 5 mm
    assert not suite.within_reach(1.0551, 1.0)
    assert suite.within_reach(0.0149, 0.01)  # 5 mm where 5 % is 0.5 mm
    assert not suite.within_reach(0.0157, 0.01)
    assert suite.within_reach(0.5, 1.0)  # better than the best
    assert not suite.within_reach(math.nan, 1.0)
    assert not suite.within_reach(math.inf, math.inf)


def _stored(label: str, controller: str, rms: float | None, **kw: Any) -> dict[str, Any]:
    row = {
        "label": label,
        "controller": controller,
        "vehicle": "otter",
        "situation": "straight",
        "rms_error": rms,
        "collided": False,
        "min_separation": 20.0,
    }
    return row | kw


def test_best_baselines_skips_subjects_collisions_failures_and_keep_out_breaches() -> None:
    rows = [_stored("flexfollow", "flexfollow", 0.01) for _ in range(5)]
    rows += [_stored("constant_bearing", "constant_bearing", x) for x in (0.4, 0.6)]  # mean 0.5
    # better means, each disqualified by one run
    rows += [
        _stored("pure_pursuit", "pure_pursuit", 0.1),
        _stored("pure_pursuit", "pure_pursuit", 0.1, collided=True),
    ]
    rows += [_stored("px4", "px4", 0.2), _stored("px4", "px4", None, min_separation=None)]
    rows += [
        _stored("moos_trail", "moos_trail", 0.3),
        _stored("moos_trail", "moos_trail", 0.3, min_separation=5.0),
    ]
    best = suite.best_baselines(rows)
    assert best[("otter", "straight")] == suite.BestBaseline(0.3, "moos_trail")
    best = suite.best_baselines(rows, keep_out={"otter": 12.0})
    assert best[("otter", "straight")].label == "constant_bearing"
    assert best[("otter", "straight")].rms == pytest.approx(0.5)
    assert suite.best_baselines(rows[:5]) == {}  # subjects only: no baseline
