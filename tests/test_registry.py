"""The registries: every controller builds, validates its parameters and runs from a file."""

from __future__ import annotations

from pathlib import Path

import pytest

from flexfollow import Follower
from flexfollow.bench import controllers as bench_controllers
from flexfollow.parameters import Formation, Gains, Limits, Profile
from flexfollow.registry import (
    CONTROLLERS,
    LEADERS,
    TABLES,
    VEHICLES,
    Entry,
    controller_table,
    make_factory,
    marker,
)
from flexfollow.scenario import ScenarioError, build_world, loads
from flexfollow.scenario.behaviours import Behaviour
from flexfollow.vehicles.usv import otter

DOCS = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def _scenario(controller: str, model: str, params: str = "", extra: str = "") -> str:
    depth = 0.0 if VEHICLES[model].factory(0.0).planar else 5.0
    return f"""
[scenario]
name = "registry"
duration_s = 6.0

[[vehicles]]
name = "leader"
model = "{model}"
position_ned_m = [0.0, 0.0, {depth}]
speed_mps = 1.5
  [vehicles.behaviour]
  kind = "route"
  waypoints_ned_m = [[0.0, 0.0, {depth}], [300.0, 0.0, {depth}]]
  speed_mps = 1.5

[[vehicles]]
name = "follower"
model = "{model}"
position_ned_m = [-25.0, 5.0, {depth}]
  [vehicles.follow]
  leader = "leader"
  controller = "{controller}"
  distance_m = 20.0
  bearing_deg = 180.0
{extra}
    [vehicles.follow.params]
{params}
"""


def test_the_bench_reads_the_same_registry() -> None:
    assert bench_controllers.REGISTRY is CONTROLLERS
    assert bench_controllers.Entry is Entry and bench_controllers.make_factory is make_factory


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_entry_is_consistent(name: str) -> None:
    e = CONTROLLERS[name]
    assert e.describes and e.vehicles <= set(VEHICLES)
    assert set(e.defaults) | set(e.space) <= set(e.params)
    for key, (lo, hi) in e.space.items():
        p = e.params[key]
        assert lo < hi
        assert p.problem(lo) is None and p.problem(hi) is None, (key, lo, hi)
        if key in e.defaults:
            assert p.problem(e.defaults[key]) is None
    for key, values in e.choices.items():
        assert e.defaults[key] in values and len(values) >= 2
    # every categorical option the entry has is tuned, unless marked as a setting
    assert set(e.choices) == {k for k, p in e.params.items() if p.choices and p.tuned}
    for kind in sorted(e.vehicles):
        vehicle = VEHICLES[kind].factory(0.2)
        assert set(e.defaults_for(vehicle)) >= set(e.space)
        e.make(Formation(15.0, 200.0), Limits(vehicle.max_speed), vehicle, {})


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_runs_from_a_scenario_file(name: str) -> None:
    model = sorted(CONTROLLERS[name].vehicles)[0]
    if "otter" in CONTROLLERS[name].vehicles:
        model = "otter"
    sc = loads(_scenario(name, model))
    result = build_world(sc).run(sc.scenario.duration_s)
    assert result.time[-1] == 6.0


def test_parameters_are_validated_by_name() -> None:
    e = CONTROLLERS["moos_trail"]
    assert e.problems({"radius": -1.0, "nm_radius": "far", "foo": 1.0}) == [
        ("radius", "must be ≥ 0, got -1"),
        ("nm_radius", 'must be a number, got "far"'),
        ("foo", "is not a parameter of this controller (it has: " + ", ".join(e.params) + ")"),
    ]
    ((_, why),) = e.problems({"nm_radus": 5.0})  # a typo gets the closest name
    assert why.startswith("is not a parameter of this controller; did you mean 'nm_radius'?")
    with pytest.raises(ValueError, match="controller 'flexfollow': parameter 'feedforward'"):
        make_factory("flexfollow", {"feedforward": "sideways"})
    with pytest.raises(ValueError, match="parameter 'offset_feedforward' must be one of"):
        make_factory("ardupilot_shaped", {"offset_feedforward": 1})


def test_a_scenario_names_the_bad_parameter() -> None:
    text = _scenario("ardupilot_shaped", "otter", "    pos_p = -0.5\n    jerk_ne = true\n")
    with pytest.raises(ScenarioError) as info:
        loads(text)
    problems = dict(info.value.problems)
    assert problems["vehicles[follower].follow.params.pos_p"] == "must be ≥ 0, got -0.5"
    assert problems["vehicles[follower].follow.params.jerk_ne"].startswith("must be a number")
    assert info.value.position("vehicles[follower].follow.params.pos_p") is not None


def test_a_slot_option_on_the_paper_profile_says_which_profile_has_it() -> None:
    option = "    go_around_intercept = true\n"
    text = _scenario("flexfollow", "otter", option, '  profile = "paper"')
    with pytest.raises(ScenarioError) as info:
        loads(text)
    why = dict(info.value.problems)["vehicles[follower].follow.params.go_around_intercept"]
    assert why.startswith("is not a parameter of this controller")
    assert why.endswith('it is an option of the slot profile (profile = "slot")')


def test_flexfollow_keys_are_refused_for_a_baseline() -> None:
    text = _scenario("moos_trail", "otter", extra="  gains = { k0_m = 5.0 }")
    with pytest.raises(ScenarioError) as info:
        loads(text)
    assert (
        "only the flexfollow controllers read it"
        in dict(info.value.problems)["vehicles[follower].follow.gains"]
    )


def test_set_reaches_a_baseline_s_parameters() -> None:
    sc = loads(
        _scenario("pure_pursuit", "otter"),
        overrides=["vehicles.follower.follow.params.approach_time=7.5", "scenario.seed=3"],
    )
    controller = build_world(sc).bodies[1].controller
    assert controller.params.approach_time == 7.5  # type: ignore[union-attr]


def test_flexfollow_without_gains_gets_the_vehicle_s() -> None:
    controller = build_world(loads(_scenario("flexfollow", "otter"))).bodies[1].controller
    assert isinstance(controller, Follower)
    assert controller.gains == Gains.for_vehicle(otter().response)
    assert controller.profile is Profile.SLOT


def test_the_paper_profile_gets_the_paper_s_gains() -> None:
    for text in (
        _scenario("flexfollow_paper", "otter"),
        _scenario("flexfollow", "otter", extra='  profile = "paper"'),
    ):
        controller = build_world(loads(text)).bodies[1].controller
        assert isinstance(controller, Follower)
        assert controller.gains == Gains.paper() and controller.profile is Profile.PAPER
    with pytest.raises(ScenarioError, match="flexfollow_paper is the paper profile"):
        loads(_scenario("flexfollow_paper", "otter", extra='  profile = "slot"'))


def test_named_gains_win_and_twice_given_is_refused() -> None:
    text = _scenario("flexfollow", "otter", "    kp = 0.4\n", extra="  gains = { k0_m = 7.0 }")
    controller = build_world(loads(text)).bodies[1].controller
    assert isinstance(controller, Follower)
    assert (controller.gains.k0, controller.gains.kp) == (7.0, 0.4)
    twice = _scenario("flexfollow", "otter", "    k0 = 3.0\n", extra="  gains = { k0_m = 7.0 }")
    with pytest.raises(ScenarioError, match="given twice"):
        loads(twice)


def test_leaders_cover_the_behaviour_tables() -> None:
    members = Behaviour.__origin__.__args__  # type: ignore[attr-defined]
    assert {e.table for e in LEADERS.values()} == set(members)
    for kind, e in LEADERS.items():
        assert e.table.model_fields["kind"].annotation.__args__ == (kind,)


@pytest.mark.parametrize("name", sorted(TABLES))
def test_the_docs_tables_are_the_registry_s(name: str) -> None:
    text = DOCS.read_text(encoding="utf-8")
    begin, end = marker(name)
    assert begin in text and end in text
    table = text.split(begin, 1)[1].split(end, 1)[0]
    regenerate = "python -m flexfollow.registry docs/scenarios.md"
    assert table == TABLES[name](), regenerate
    assert table.count("\n|") >= 3


def test_the_controller_table_lists_every_parameter() -> None:
    table = controller_table()
    for name, e in CONTROLLERS.items():
        for p in e.params:
            assert f"| `{name}` | `{p}` |" in table


def test_set_switches_a_shipped_file_to_a_baseline() -> None:
    from flexfollow.baselines import MoosTrail
    from flexfollow.cli import shipped_scenarios

    path = shipped_scenarios()["fig5_reference_changes.toml"]
    text = path.read_text(encoding="utf-8")
    switch = ['vehicles.follower.follow.controller="moos_trail"', "scenario.duration_s=3.0"]
    sc = loads(text, overrides=switch)  # the file's gains and profile give way
    world = build_world(sc)
    assert isinstance(world.bodies[1].controller, MoosTrail)
    world.run(3.0)
    # written in the file itself, a law-only key for a baseline is an error
    edited = text.replace('profile = "paper"', 'controller = "moos_trail"\n  profile = "paper"')
    with pytest.raises(ScenarioError, match="only the flexfollow controllers read it"):
        loads(edited)


@pytest.mark.parametrize("name", ["fig7_uav_avoidance.toml", "fig4_gain_study.toml"])
def test_set_switches_every_variant_of_a_shipped_file_to_a_baseline(name: str) -> None:
    """Regression (a new user): the variants' own law keys (repulsion, gains), set
    before the command line's switch, were kept and refused ("only the flexfollow
    controllers read it"). The switch wins over what comes before it."""
    from flexfollow.baselines import PX4FollowTarget
    from flexfollow.cli import shipped_scenarios

    text = shipped_scenarios()[name].read_text(encoding="utf-8")
    switch = ['vehicles.follower.follow.controller="px4"', "scenario.duration_s=2.0"]
    sc = loads(text, overrides=switch)
    assert sc.variants
    for v in [v.name for v in sc.variants]:
        assert isinstance(build_world(sc.variant(v)).bodies[1].controller, PX4FollowTarget)
    # a law key set on the same command line is still the user's mistake, named,
    # whichever comes first
    kp = "vehicles.follower.follow.gains.kp=0.5"
    for order in ([*switch, kp], [kp, *switch]):
        with pytest.raises(ScenarioError, match="only the flexfollow controllers read it"):
            loads(text, overrides=order)


def test_the_last_controller_switch_decides() -> None:
    """A variant that switches to a baseline, switched back on the command line:
    the file's law keys stand (they were dropped whatever came last)."""
    from flexfollow.cli import shipped_scenarios

    text = shipped_scenarios()["fig4_gain_study.toml"].read_text(encoding="utf-8")
    text += '\n[[variants]]\nname = "px"\nset = { "vehicles.follower.follow.controller" = "px4" }\n'
    sc = loads(text)
    assert type(build_world(sc.variant("px")).bodies[1].controller).__name__ == "PX4FollowTarget"
    back = loads(text, overrides=['vehicles.follower.follow.controller="flexfollow"'])
    follow = back.variant("px").vehicles[1].follow
    assert follow is not None and follow.gains == back.vehicles[1].follow.gains  # kept
    assert follow.gains.k0_m is not None


def test_a_variant_can_compare_controllers() -> None:
    text = _scenario("flexfollow", "otter", extra="  gains = { k0_m = 7.0 }")
    text += (
        '\n[[variants]]\nname = "px"\n'
        'set = { "vehicles.follower.follow.controller" = "pure_pursuit" }\n'
    )
    sc = loads(text)
    assert isinstance(build_world(sc).bodies[1].controller, Follower)
    other = build_world(sc.variant("px")).bodies[1].controller
    assert type(other).__name__ == "PurePursuit"


def test_every_parameter_the_tuner_leaves_alone_says_why() -> None:
    """Issue: every exposed option is in the tuning space, or the docs say why not."""
    from flexfollow.bench import suite

    fixed = [(n, k, p) for n, e in CONTROLLERS.items() for k, p in e.params.items()]
    untuned = [(n, k, p) for n, k, p in fixed if not p.is_tuned]
    assert untuned, "the timeouts at least are fixed"
    assert [(n, k) for n, k, p in untuned if len(p.fixed) < 10] == []
    listed = "\n".join(suite._fixed())
    for n, k, p in untuned:
        assert p.fixed in listed and (f"`{n}.{k}`" in listed or f"`{k}` of every" in listed)
    for n, k, p in fixed:  # is_tuned says what the tuner's space holds
        entry = CONTROLLERS[n]
        assert p.is_tuned == (k in entry.space or k in entry.choices), (n, k)
