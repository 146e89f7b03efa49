"""benchmarks/fresh_seeds.py: the law's count and the rescoring, on synthetic benchmarks."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any

import pytest

from flexfollow.bench.suite import SUITE_VERSION

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "fresh_seeds.py"


@pytest.fixture(scope="module")
def fresh() -> Any:
    spec = importlib.util.spec_from_file_location("fresh_seeds", PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["fresh_seeds"] = module
    spec.loader.exec_module(module)
    return module


def _row(label: str, controller: str, sit: str, seed: int, rms: float, collided: bool = False):
    return {
        "label": label,
        "controller": controller,
        "wrapper": "",
        "params": {},
        "vehicle": "otter",
        "situation": sit,
        "seed": seed,
        "rms_error": rms,
        "p95_error": rms,
        "max_error": rms,
        "assembly_time": 10.0,
        "min_separation": 20.0,
        "collided": collided,
        "effort": 0.1,
        "error": None,
    }


def test_law_count_follows_the_law_columns_rule(fresh: Any) -> None:
    rows = []
    for seed in range(5):
        # straight: 0.105 against 0.10 is within 5 % + 5 mm (0.11); the colliding
        # baseline's 0.01 does not count
        rows += [_row("flexfollow", "flexfollow", "straight", seed, 0.105)]
        rows += [_row("constant_bearing", "constant_bearing", "straight", seed, 0.10)]
        rows += [_row("pure_pursuit", "pure_pursuit", "straight", seed, 0.01, seed == 2)]
        # steps: 0.2 against 0.1 is lost
        rows += [_row("flexfollow", "flexfollow", "steps", seed, 0.2)]
        rows += [_row("constant_bearing", "constant_bearing", "steps", seed, 0.1)]
        # stop_restart: the law's own collision loses whatever its error
        rows += [_row("flexfollow", "flexfollow", "stop_restart", seed, 0.01, seed == 4)]
        rows += [_row("constant_bearing", "constant_bearing", "stop_restart", seed, 1.0)]
        # survey is not a suite-v1 column: not counted
        rows += [_row("flexfollow", "flexfollow", "survey", seed, 0.01)]
        rows += [_row("constant_bearing", "constant_bearing", "survey", seed, 1.0)]
    assert fresh.law_count({"outcomes": rows}) == (1, 3)
    # 5 % + 5 mm is the edge: 0.1106 loses
    for r in rows:
        if r["label"] == "flexfollow" and r["situation"] == "straight":
            r["rms_error"] = 0.1106
    assert fresh.law_count({"outcomes": rows}) == (0, 3)


def test_rescored_recomputes_cells_and_verdicts_on_the_new_seeds(fresh: Any) -> None:
    old = [_row("flexfollow", "flexfollow", "straight", s, 1.0 + 0.01 * s) for s in range(5)]
    old += [_row("constant_bearing", "constant_bearing", "straight", s, 0.5) for s in range(5)]
    bench = {
        "suite_version": SUITE_VERSION,
        "quick": False,
        "vehicles": ["otter"],
        "situations": ["straight"],
        "evaluation_seeds": [0, 1, 2, 3, 4],
        "training": [["sharp_turn", 1001]],
        "outcomes": old,
    }
    stored = fresh.rescored(bench, old)
    assert stored["verdicts"]["flexfollow"]["best_baseline"]["tally"]["loss"] == 1
    # the same configurations on other seeds, where flexfollow is better on every seed
    seeds = range(100, 105)
    new = [_row("flexfollow", "flexfollow", "straight", s, 0.2 + 0.01 * (s - 100)) for s in seeds]
    new += [_row("constant_bearing", "constant_bearing", "straight", s, 0.5) for s in seeds]
    out = fresh.rescored(bench, new)
    assert out["evaluation_seeds"] == [100, 101, 102, 103, 104]
    assert out["verdicts"]["flexfollow"]["best_baseline"]["tally"] == {
        "win": 1,
        "tie": 0,
        "loss": 0,
    }
    assert bench["outcomes"] is old  # the stored benchmark is not changed
    lines = fresh.report(stored, out, 12.0, 10)
    assert any(line.startswith("| flexfollow | 0 / 0 / 1 | **1 / 0 / 0** | - |") for line in lines)
    assert any("| otter | straight | loss | win |" in line for line in lines)


def test_configurations_keep_the_stored_parameters_and_wrappers(fresh: Any) -> None:
    rows = [_row("flexfollow@tuned", "flexfollow", "straight", s, 1.0) for s in range(5)]
    for r in rows:
        r["params"] = {"k0": 12.5}
    safe = _row("constant_bearing+safe", "constant_bearing", "straight", 0, 1.0)
    safe["wrapper"] = "safe"
    specs = fresh.configurations({"outcomes": [*rows, safe], "quick": False}, None)
    assert len(specs) == 2  # one per (label, vehicle, situation), whatever the seeds
    by_label = {s.label: s for s in specs}
    assert by_label["flexfollow@tuned"].params == (("k0", 12.5),)
    assert by_label["constant_bearing+safe"].wrapper == "safe"
    # --only keeps the named flexfollow rows and every baseline
    only = fresh.configurations({"outcomes": [*rows, safe], "quick": False}, {"flexfollow"})
    assert [s.label for s in only] == ["constant_bearing+safe"]


def test_the_committed_report_is_of_the_committed_benchmark(fresh: Any) -> None:
    """docs/benchmark-fresh-seeds.{json,md} ran exactly the configurations of
    docs/benchmark.json, on seeds disjoint from its own, and the report is the
    one its outcomes give (after a new `flexfollow bench --out docs`, run
    benchmarks/fresh_seeds.py again: its docstring)."""
    import json

    docs = PATH.parents[1] / "docs"
    stored = json.loads((docs / "benchmark.json").read_text())
    saved = json.loads((docs / "benchmark-fresh-seeds.json").read_text())
    assert fresh.same_suite(saved, stored)
    seeds = {o["seed"] for o in saved["outcomes"]}
    assert seeds == set(saved["seeds"]) and len(seeds) >= 5
    assert not seeds & set(stored["evaluation_seeds"])
    assert not seeds & {k for _, k in stored["training"]}
    assert (docs / "benchmark-fresh-seeds.md").read_text() == fresh.render(stored, saved)
