"""The formation benchmark: scoring from the true leader, the common tuning procedure, reports."""

from __future__ import annotations

import numpy as np
import pytest

from flexfollow.bench import suite
from flexfollow.bench.controllers import REGISTRY, make_factory
from flexfollow.bench.runner import Outcome, Spec, grid, run_many, run_spec, true_formation_error
from flexfollow.bench.situations import PROFILES, Situation, VehicleKind, build_case
from flexfollow.demo import build as build_demo


def test_true_error_matches_the_law_for_a_follower_that_trusts_perfect_data() -> None:
    # With a perfect link the Follower's own l equals the true error (course frame).
    r = build_demo(seed=1).run(200.0)
    ours = true_formation_error(r, planar=True)
    # The demo's link is noisy; compare against E recomputed from the truth by hand.
    lead, fol = r["leader"], r["follower"]
    k = 3000
    course = np.arctan2(lead.velocity[k, 1], lead.velocity[k, 0])
    psi = np.radians(fol.reference[k, 1])
    d = fol.reference[k, 0]
    e = lead.position[k, :2] + d * np.array(
        [np.cos(course + psi), np.sin(course + psi)]
    )  # bearing clockwise from the course
    assert ours[k] == pytest.approx(np.linalg.norm(e - fol.position[k, :2]), abs=1e-9)


def test_every_situation_builds_for_every_vehicle() -> None:
    factory = make_factory("flexfollow", {})
    for sit in Situation:
        for kind in VehicleKind:
            case = build_case(sit, kind, factory, seed=0, quick=True)
            assert case.window[0] < case.window[1] <= case.duration
            assert case.distance == PROFILES[kind].distance


def test_run_spec_scores_a_straight_run_and_reports_failures() -> None:
    ok = run_spec(Spec("flexfollow", (), Situation.STRAIGHT, VehicleKind.OTTER, quick=True))
    assert ok.error is None and ok.rms_error is not None and ok.rms_error < 1.0
    assert ok.min_separation is not None and ok.min_separation > 20.0 and not ok.collided
    bad = run_spec(Spec("flexfollow", (("nope", 1.0),), Situation.STRAIGHT, VehicleKind.OTTER))
    assert bad.error is not None and "nope" in bad.error and bad.rms_error is None


def test_parallel_and_serial_runs_agree() -> None:
    specs = [
        Spec("flexfollow", (("k0", k0),), Situation.STRAIGHT, VehicleKind.MULTIROTOR, quick=True)
        for k0 in (10.0, 40.0)
    ]
    serial = run_many(specs, processes=1)
    parallel = run_many(specs, processes=2)
    for a, b in zip(serial, parallel, strict=True):
        assert a.rms_error == b.rms_error and a.min_separation == b.min_separation


def test_objective_penalises_collisions_and_failures() -> None:
    base = {"controller": "x", "label": "x", "situation": "straight", "seed": 0}
    good = Outcome(**base, vehicle="otter", rms_error=3.0)  # D = 30 m → 0.1
    hit = Outcome(**base, vehicle="otter", rms_error=3.0, collided=True)
    fail = Outcome(**base, vehicle="otter", error="boom")
    assert suite.objective([good]) == pytest.approx(0.1)
    assert suite.objective([hit]) == pytest.approx(5.1)
    assert suite.objective([fail]) == pytest.approx(10.0)


def test_candidates_are_seeded_in_range_and_start_with_defaults() -> None:
    for name, entry in REGISTRY.items():
        a = suite.candidates(name, 8, seed=3)
        b = suite.candidates(name, 8, seed=3)
        assert a == b and a[0] == entry.defaults and len(a) == 8
        for c in a[1:]:
            for key, (lo, hi) in entry.space.items():
                assert lo <= c[key] <= hi
        assert suite.candidates(name, 8, seed=4) != a


def test_grid_only_pairs_controllers_with_vehicles_they_suit() -> None:
    specs = grid({"flexfollow": {}, "flexfollow@tuned": {"k0": 5.0}}, [Situation.STRAIGHT],
                 list(VehicleKind))  # fmt: skip
    assert len(specs) == 2 * len(VehicleKind)
    assert {s.label for s in specs} == {"flexfollow", "flexfollow@tuned"}


def test_markdown_marks_the_best_per_column_and_never_a_collision() -> None:
    base = {"controller": "c", "situation": "straight", "vehicle": "otter", "seed": 0}
    outcomes = [
        Outcome(**base, label="a", rms_error=0.5, collided=True).to_dict(),
        Outcome(**base, label="b", rms_error=1.0).to_dict(),
        Outcome(**base, label="c", rms_error=2.0).to_dict(),
    ]
    bench = {
        "suite_version": "1", "seed": 0, "quick": True, "runs": 3, "budget_per_controller": 1,
        "wall_time_s": {"tuning": 0, "evaluation": 0}, "tuning_situations": [],
        "situations": ["straight"], "vehicles": ["otter"], "controllers": {}, "outcomes": outcomes,
    }  # fmt: skip
    md = suite.markdown(bench)
    assert "| a | 0.50 ✗ |" in md and "| b | **1.00** |" in md and "| c | 2.00 |" in md


def test_verdict_counts_wins_ties_and_losses() -> None:
    def o(label: str, controller: str, sit: str, rms: float, collided: bool = False) -> dict:
        return Outcome(controller=controller, label=label, situation=sit, vehicle="otter",
                       seed=0, rms_error=rms, collided=collided).to_dict()  # fmt: skip

    outcomes = [
        o("flexfollow", "flexfollow", "a", 1.0), o("pp", "pp", "a", 2.0),  # win
        o("flexfollow", "flexfollow", "b", 1.05), o("pp", "pp", "b", 1.0),  # tie (±10 %)
        o("flexfollow", "flexfollow", "c", 3.0), o("pp", "pp", "c", 1.0),  # lose
        o("flexfollow", "flexfollow", "d", 0.5, True), o("pp", "pp", "d", 9.0),  # collision: lose
        o("flexfollow", "flexfollow", "e", 0.03), o("pp", "pp", "e", 0.001),  # < 0.1 m: tie
    ]  # fmt: skip
    bench = {"vehicles": ["otter"], "situations": list("abcde"), "tuning_situations": [],
             "outcomes": outcomes}  # fmt: skip
    lines = suite.verdict(bench)
    assert "**flexfollow**: 1 wins, 2 ties, 2 losses." in lines
