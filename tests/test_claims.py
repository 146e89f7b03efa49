"""The paper's claims (C1-C6, listed in docs/paper-reproduction.md), each run from
its shipped scenario file and asserted as a measured property.

docs/paper-reproduction.md reports the same numbers with their figures
(regenerate with ``python scripts/reproduce_paper.py``).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from flexfollow import metrics
from flexfollow.cli import shipped_scenarios
from flexfollow.guidance import Phase
from flexfollow.metrics import Quantity
from flexfollow.scenario import build_world, load
from flexfollow.sim.world import SimResult, distance

FORMATION = int(Phase.FORMATION)


def run(file: str, variant: str = "base") -> SimResult:
    return _run(file, variant)


@cache
def _run(file: str, variant: str) -> SimResult:
    sc = load(shipped_scenarios()[file])
    sc = sc.variant(variant) if variant != "base" else sc
    return build_world(sc).run(sc.scenario.duration_s)


def leg_switches(result: SimResult, name: str = "leader") -> list[float]:
    """Times the leader's route switched legs (the last sample has no command)."""
    leg = result[name].leg[:-1]
    return [float(result.time[k]) for k in np.flatnonzero(np.diff(leg) != 0) + 1]


def late_error(result: SimResult, follower: str = "follower") -> np.ndarray:
    """|l| over the second half of the run."""
    e = metrics.error_norm(result, follower)[:-1]
    return e[e.size // 2 :]


# -- C1: gain study (Fig. 4) ------------------------------------------------------

FIG4 = "fig4_gain_study.toml"


def test_c1a_pure_pursuit_does_not_settle() -> None:
    pp, hybrid = late_error(run(FIG4, "pure pursuit")), late_error(run(FIG4, "hybrid"))
    # Persistent oscillation: metres of error in the second half, never inside ε_f.
    assert pp.mean() > 2.0 and pp.min() > 1.0
    assert metrics.settled_time(run(FIG4, "pure pursuit"), "follower") is None
    assert pp.std() > 20 * hybrid.std()


def test_c1b_long_lookahead_closes_in_at_an_angle_and_assembles_slower() -> None:
    long_, hybrid = run(FIG4, "long fixed"), run(FIG4, "hybrid")
    t_long = metrics.first_assembly_time(long_, "follower")
    t_hybrid = metrics.first_assembly_time(hybrid, "follower")
    assert t_long is not None and t_hybrid is not None
    assert t_long > 1.2 * t_hybrid
    d_long = distance(long_, "follower", "leader").min()
    d_hybrid = distance(hybrid, "follower", "leader").min()
    assert d_long < 0.6 * d_hybrid  # closer to the leader than the 30 m asked for
    assert late_error(long_).max() < 0.1  # but stable


def test_c1c_hybrid_is_fast_and_stable() -> None:
    times = {
        v: metrics.first_assembly_time(run(FIG4, v), "follower")
        for v in ("short fixed", "long fixed", "hybrid")
    }
    fixed = [t for v, t in times.items() if v != "hybrid" and t is not None]
    hybrid = times["hybrid"]
    assert hybrid is not None and hybrid <= 1.10 * min(fixed)
    assert late_error(run(FIG4, "hybrid")).std() <= late_error(run(FIG4, "long fixed")).std()


def test_c1_three_phases_appear_in_order() -> None:
    phase = run(FIG4, "hybrid")["follower"].phase[:-1]
    phase = phase[phase >= 0]
    first = {p: int(np.argmax(phase == p)) for p in (0, 1, 2)}
    assert np.all(np.isin([0, 1, 2], phase))
    assert first[0] < first[1] < first[2]


# -- C2: stepwise reference changes (Fig. 5) ----------------------------------------

FIG5 = "fig5_reference_changes.toml"


def fig5_changes() -> tuple[metrics.ReferenceChange, ...]:
    r = run(FIG5)
    return metrics.reference_changes(r, "follower", boundaries=leg_switches(r))


def test_c2a_every_change_is_smooth_with_at_most_one_small_overshoot() -> None:
    changes = fig5_changes()
    assert {c.quantity for c in changes} == {Quantity.DISTANCE, Quantity.BEARING}
    assert len(changes) == 8  # 2 D on leg 1, 2 Ψ on leg 2, 2 + 2 on leg 3
    for c in changes:
        assert c.crossings <= 1, c
        assert c.overshoot < 10.0, c


def test_c2b_formation_holds_until_the_next_change() -> None:
    for c in fig5_changes():
        assert c.settled, c
    r = run(FIG5)
    # Leg 4 has no change: in formation along it (after the turn's transient).
    t = r.time
    last_turn = leg_switches(r)[-1]
    e = metrics.error_norm(r, "follower")
    hold = (t > last_turn + 150.0) & (t < t[-1] - 150.0)
    assert e[hold].max() < 1.0


def test_c2c_speed_adapts_quickly() -> None:
    for c in fig5_changes():
        assert c.settling_time is not None and c.settling_time < 200.0, c
    r = run(FIG5)
    speed = metrics.ground_speed(r, "follower", horizontal=True)
    assert speed.max() > 2.5  # it uses the speed it has (u_max = 3 m/s)


def test_c2d_minimum_separation_at_each_turn_is_reported_and_positive() -> None:
    r = run(FIG5)
    d = distance(r, "follower", "leader")
    closer = []
    for turn in leg_switches(r):
        window = (r.time > turn - 60.0) & (r.time < turn + 200.0)
        d_min = d[window].min()
        ref = float(np.nanmin(r["follower"].reference[window, 0]))
        assert d_min > 5.0  # no collision
        closer.append(d_min / ref)
    # Reported in docs/paper-reproduction.md: the outside follower cuts the
    # corner and closes in at the first turn (the paper's remark), modestly.
    assert len(closer) == 3 and min(closer) < 0.97


# -- C3: side-by-side USVs (Fig. 6) ----------------------------------------------

FIG6 = "fig6_side_by_side.toml"


def test_c3a_every_distance_change_is_smooth() -> None:
    r = run(FIG6)
    changes = metrics.reference_changes(r, "follower")
    assert len(changes) == 4 and all(c.quantity is Quantity.DISTANCE for c in changes)
    for c in changes:
        assert c.crossings <= 1 and c.overshoot < 10.0 and c.settled, c


def test_c3b_speed_steady_except_around_changes() -> None:
    r = run(FIG6)
    t = r.time
    speed = metrics.ground_speed(r, "follower", horizontal=True)
    quiet = np.ones_like(t, dtype=bool)
    for c in (300.0, 600.0, 900.0, 1200.0):
        quiet &= ~((t >= c) & (t < c + 150.0))
    quiet &= t > 150.0
    # "Steady": within 5 % of the 1.5 m/s speed (1 σ), with 0.3 m GNSS noise on both boats.
    assert np.std(speed[quiet]) < 0.05 * 1.5
    assert abs(np.mean(speed[quiet]) - 1.5) < 0.05


def test_c3c_course_and_bearing_steady_on_the_straight_line() -> None:
    r = run(FIG6)
    window = (900.0 + 150.0, 1200.0)
    align = metrics.course_alignment(r, "follower", window=window)
    bearing = metrics.bearing_error(r, "follower", window=window)
    assert align.rms < 2.0 and bearing.rms < 1.0  # degrees


# -- C4: UAV with collision avoidance (Fig. 7) -------------------------------------

FIG7 = "fig7_uav_avoidance.toml"


def min_distance_after_change(result: SimResult) -> float:
    d = distance(result, "follower", "leader")
    return float(d[result.time > 60.0].min())


def test_c4a_reckless_change_without_avoidance_dips_close() -> None:
    d_min = min_distance_after_change(run(FIG7, "no avoidance"))
    assert d_min < 0.35 * 20.0  # the paper: down to 5 m from the leader at D = 20 m


def test_c4b_paper_repulsion_keeps_it_further_away() -> None:
    plain = min_distance_after_change(run(FIG7, "no avoidance"))
    pushed = min_distance_after_change(run(FIG7, "paper repulsion"))
    assert pushed > 1.3 * plain


def test_c4c_paper_form_leaves_an_offset_the_bounded_form_removes() -> None:
    end = (140.0, 160.0)
    paper = metrics.distance_error(run(FIG7, "paper repulsion"), "follower", window=end)
    bounded = metrics.distance_error(run(FIG7, "bounded repulsion"), "follower", window=end)
    plain = metrics.distance_error(run(FIG7, "no avoidance"), "follower", window=end)
    assert paper.mean > 2.0  # standing offset of metres: the push never vanishes
    assert abs(bounded.mean) < 0.1 and abs(plain.mean) < 0.1
    assert min_distance_after_change(
        run(FIG7, "bounded repulsion")
    ) > 1.2 * min_distance_after_change(run(FIG7, "no avoidance"))


# -- C5: USV above a surveying AUV ---------------------------------------------------


def c5_offsets(variant: str) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal USV-AUV offset on the survey legs and on the turns (after 200 s)."""
    r = run("usv_over_auv.toml", variant)
    offset = distance(r, "usv", "auv", horizontal=True)
    leg = r["auv"].leg
    settled = r.time > 200.0
    return offset[settled & (leg % 2 == 0)], offset[settled & (leg % 2 == 1)]


def test_c5_usv_stays_above_the_auv() -> None:
    straight, turning = c5_offsets("nav data")  # odd legs are the transfers
    assert np.median(straight) < 2.5
    assert np.percentile(straight, 95) < 6.0
    assert turning.max() < 10.0


def test_c5_position_only_fixes_cost_accuracy() -> None:
    # Measured, reported in docs/paper-reproduction.md: a USBL-like 2 m fix
    # without velocity roughly doubles the typical offset.
    nav, _ = c5_offsets("nav data")
    fix, turning = c5_offsets("position only")
    assert np.median(fix) > 1.5 * np.median(nav)
    assert np.median(fix) < 6.0 and turning.max() < 20.0


# -- C6: towing pair ------------------------------------------------------------------


def test_c6_towing_pair_holds_formation_and_reports_tension() -> None:
    r = run("towing_pair.toml")
    tow = r.tows[0]
    t = r.time
    turn = leg_switches(r)[0]
    straight = (t > 150.0) & (t < turn)
    d = distance(r, "follower", "leader")
    assert np.all(np.abs(d[straight] - 20.0) < 1.0)
    assert np.all(np.isfinite(tow.tension_a)) and np.all(tow.stretch >= 0.0)
    assert 10.0 < np.median(tow.tension_a[straight]) < 200.0
    # Near-fixed at all times, the wide turn included: within 20 % of D, the
    # line never pulled straight (chord < length).
    after = t > 150.0
    assert np.all(np.abs(d[after][:-1] - 20.0) < 4.0)
    assert np.nanmax(tow.chord[after]) < 30.0


# -- the other shipped scenarios run and behave ----------------------------------------


def test_v_formation_assembles_without_collisions() -> None:
    r = run("v_formation.toml")
    for name in ("starboard", "port", "tail"):
        assert metrics.settled_time(r, name) is not None, name
    sep = metrics.separation(r, window=(100.0, r.time[-1]))
    assert sep.closest is not None and sep.closest.distance > 10.0


def test_chain_second_follower_follows_the_first() -> None:
    r = run("chain.toml")
    first_turn = leg_switches(r)[0]
    for name in ("first", "second"):
        assert metrics.settled_time(r, name, window=(0.0, first_turn - 30.0)) is not None, name
    # Measured: the turn disturbs the second link *less* than the first (the
    # first follower's path is a smoothed copy of the leader's): no amplification.
    t = r.time
    turn = (t > first_turn - 30.0) & (t < first_turn + 300.0)
    e1 = metrics.error_norm(r, "first")[turn]
    e2 = metrics.error_norm(r, "second")[turn]
    assert e2.max() < e1.max()
    back = (t > first_turn + 300.0) & (t < leg_switches(r)[1] - 30.0)
    assert metrics.error_norm(r, "second")[back].max() < 1.0


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_every_shipped_scenario_runs(name: str) -> None:
    sc = load(shipped_scenarios()[name])
    for variant in sc.variant_names():
        result = run(name, variant)
        for track in result.tracks:
            assert np.all(np.isfinite(track.position))
