"""The tuner: the unit cube, the budget, and a synthetic optimum it must find."""

from __future__ import annotations

import math

import pytest

from flexfollow.bench import suite, tune
from flexfollow.bench.controllers import REGISTRY
from flexfollow.bench.situations import VehicleKind

SPACE = tune.Space(
    {"a": (0.0, 10.0), "b": (1.0, 100.0)}, choices={"kind": ("x", "y", "z")}
)  # b is log-scaled


def bowl(p: dict) -> float:
    """Minimum 0 at a = 7, b = 20, kind = "y"."""
    return (
        ((p["a"] - 7.0) / 10.0) ** 2
        + (math.log(p["b"] / 20.0) / math.log(100.0)) ** 2
        + (0.0 if p["kind"] == "y" else 0.5)
    )


def test_the_cube_round_trips_and_scales_logarithmically() -> None:
    p = {"a": 2.5, "b": 10.0, "kind": "z"}
    x = SPACE.encode(p)
    assert x[0] == pytest.approx(0.25) and x[1] == pytest.approx(0.5)  # 10 is mid-decade of 1-100
    back = SPACE.decode(x)
    assert back["a"] == pytest.approx(2.5) and back["b"] == pytest.approx(10.0)
    assert back["kind"] == "z"
    assert SPACE.decode([0.0, 1.0, 0.0]) == {"a": 0.0, "b": pytest.approx(100.0), "kind": "x"}
    with pytest.raises(ValueError, match="kind"):
        SPACE.encode({"a": 1.0, "b": 2.0, "kind": "w"})
    with pytest.raises(ValueError, match="low < high"):
        tune.Space({"a": (1.0, 1.0)})


def test_integer_parameters_are_whole_numbers() -> None:
    s = tune.Space({"n": (1.0, 9.0)}, integer=frozenset({"n"}))
    assert s.decode([0.52]) == {"n": 5}


def test_the_budget_is_eight_evaluations_per_parameter_in_whole_generations() -> None:
    start = {"a": 1.0, "b": 80.0, "kind": "x"}
    problem = tune.Problem("p", SPACE, start)
    assert problem.evaluations == 24
    calls = []

    def evaluate(reqs: list[tune.Request]) -> list[float]:
        calls.append(len(reqs))
        return [bowl(p) for _, p in reqs]

    r = tune.minimize([problem], evaluate, seed=1)["p"]
    lam = tune.population(3)
    assert len(r.trials) == tune.planned_evaluations(problem) == 1 + lam * math.ceil(23 / lam)
    assert calls[0] == 1 and all(c == lam for c in calls[1:])
    assert r.default_score == bowl(start) and r.score <= r.default_score
    assert r.trials[0][0] == start


def test_cma_es_finds_the_optimum_of_a_known_bowl() -> None:
    start = {"a": 1.0, "b": 80.0, "kind": "x"}
    r = tune.minimize([tune.Problem("p", SPACE, start, budget=200)],
                      lambda reqs: [bowl(p) for _, p in reqs], seed=0)["p"]  # fmt: skip
    assert r.params["kind"] == "y"
    assert r.params["a"] == pytest.approx(7.0, abs=0.3)
    assert r.params["b"] == pytest.approx(20.0, rel=0.1)
    assert r.score < 2e-3


def test_problems_run_in_lock_step_and_one_dimension_works() -> None:
    one = tune.Space({"g": (0.0, 1.0)})
    problems = [
        tune.Problem("bowl", SPACE, {"a": 1.0, "b": 80.0, "kind": "x"}, budget=60),
        tune.Problem("line", one, {"g": 0.9}, budget=40),
    ]
    seen: list[set] = []

    def evaluate(reqs: list[tune.Request]) -> list[float]:
        seen.append({k for k, _ in reqs})
        return [bowl(p) if k == "bowl" else (p["g"] - 0.3) ** 2 for k, p in reqs]

    out = tune.minimize(problems, evaluate, seed=2)
    assert seen[0] == {"bowl", "line"} and seen[1] == {"bowl", "line"}
    assert out["line"].params["g"] == pytest.approx(0.3, abs=0.05)
    again = tune.minimize(problems, evaluate, seed=2)
    assert again["bowl"].params == out["bowl"].params  # seeded


def test_one_problems_tuning_does_not_depend_on_the_others() -> None:
    """cma draws from numpy's global generator; in lock-step a second problem (or
    a change of its dimension) must not change the first one's trials."""
    one = tune.Space({"g": (0.0, 1.0)})
    three = tune.Space({"g": (0.0, 1.0), "h": (0.0, 1.0), "i": (0.0, 1.0)})
    bowl_p = tune.Problem("bowl", SPACE, {"a": 1.0, "b": 80.0, "kind": "x"}, budget=60)

    def evaluate(reqs: list[tune.Request]) -> list[float]:
        return [bowl(p) if k == "bowl" else (p["g"] - 0.3) ** 2 for k, p in reqs]

    alone = tune.minimize([bowl_p], evaluate, seed=2)["bowl"]
    with_one = tune.minimize([bowl_p, tune.Problem("x", one, {"g": 0.9})], evaluate, seed=2)
    with_three = tune.minimize(
        [tune.Problem("x", three, {"g": 0.9, "h": 0.5, "i": 0.5}), bowl_p], evaluate, seed=2
    )
    assert with_one["bowl"].trials == alone.trials
    assert with_three["bowl"].trials == alone.trials


def test_every_registry_entry_has_a_space_holding_its_defaults() -> None:
    for kind in VehicleKind:
        for name, entry in REGISTRY.items():
            defaults = suite.defaults_for(name, kind)
            space = tune.space_of(entry)
            assert space.dimension >= 1, name
            assert set(space.names) <= set(defaults), name
            tuned = {k for k, p in entry.params.items() if p.tuned and (p.tune or p.choices)}
            assert set(space.names) == tuned, name  # every tunable option is in the space
            x = space.encode(defaults)
            assert ((x >= 0.0) & (x <= 1.0)).all(), name
            for k, v in space.decode(x).items():  # the defaults survive the round trip
                if isinstance(v, float):
                    assert v == pytest.approx(float(defaults[k]), rel=1e-9, abs=1e-9), (name, k)
                else:
                    assert v == defaults[k], (name, k)


def test_explain_recovers_the_collisions_and_the_geometric_mean_error() -> None:
    """Three runs at 0.3, 3 and 30 m RMS (D = 30 m), one of them collided: the
    objective says 1 collided run and a geometric mean of RMS + 0.03 m of
    ((0.33)(3.03)(30.03))^(1/3) m."""
    d = 30.0
    runs = [tune.run_value(r, d, collided=c, failed=False)
            for r, c in ((0.3, False), (3.0, True), (30.0, False))]  # fmt: skip
    bad, gm = tune.explain(tune.objective(runs), d)
    floor = tune.OBJECTIVE_FLOOR * d
    assert bad == 1
    assert gm == pytest.approx(((0.3 + floor) * (3.0 + floor) * (30.0 + floor)) ** (1 / 3))
    assert tune.explain(
        tune.objective([tune.run_value(0.0, d, collided=False, failed=False)]), d
    ) == (0, pytest.approx(floor))
    assert tune.explain(math.inf, d) == (0, math.inf)
