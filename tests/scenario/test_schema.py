"""Scenario schema: defaults, and every class of error named by file and key path."""

from __future__ import annotations

import pickle
import textwrap
from collections.abc import Callable
from pathlib import Path

import pydantic
import pytest

from flexfollow.registry import CONTROLLERS
from flexfollow.scenario import ScenarioError, load

Write = Callable[..., Path]

MINIMAL = """
[scenario]
name = "minimal"
duration_s = 10.0

[[vehicles]]
name = "leader"
model = "otter"
speed_mps = 1.5
  [vehicles.behaviour]
  kind = "route"
  waypoints_ned_m = [[0.0, 0.0], [1000.0, 0.0]]
  speed_mps = 1.5

[[vehicles]]
name = "follower"
model = "otter"
position_ned_m = [-40.0, 20.0, 0.0]
  [vehicles.follow]
  leader = "leader"
  distance_m = 30.0
  bearing_deg = 270.0
"""


@pytest.fixture
def write(tmp_path: Path) -> Write:
    def _write(text: str, name: str = "scenario.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text), encoding="utf-8")
        return path

    return _write


def _errors(path: Path, overrides: tuple[str, ...] = ()) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load(path, overrides)
    return info.value


def _replace(old: str, new: str, text: str = MINIMAL) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# -- valid files and defaults -------------------------------------------------------


def test_minimal_file_gets_the_documented_defaults(write: Write) -> None:
    sc = load(write(MINIMAL))
    assert sc.scenario.step_s == 0.05
    assert sc.scenario.seed == 0
    assert sc.environment is None
    assert sc.variant_names() == ["base"]
    f = sc.vehicle("follower").follow
    assert f is not None
    assert (f.gains.k0_m, f.gains.kl_m, f.gains.kp, f.gains.ks_m) == (None, None, None, None)
    assert f.controller == "flexfollow" and f.profile is None and f.entry_name == "flexfollow"
    assert (f.u_max_mps, f.u_min_mps, f.planar) == (None, None, None)
    assert (f.frame, f.feedforward, f.failsafe, f.timeout_s) == ("course", "leader", "stop", 3.0)
    assert f.link is None and f.repulsion is None and f.schedule == ()
    leader = sc.vehicle("leader")
    assert leader.behaviour is not None and leader.behaviour.kind == "route"
    assert sc.vehicle("follower").position_ned_m == (-40.0, 20.0, 0.0)


def test_the_model_is_frozen(write: Write) -> None:
    sc = load(write(MINIMAL))
    with pytest.raises(pydantic.ValidationError):
        sc.scenario.duration_s = 5.0  # type: ignore[misc]


def test_integers_are_accepted_where_floats_are_expected(write: Write) -> None:
    sc = load(write(_replace("duration_s = 10.0", "duration_s = 10")))
    assert sc.scenario.duration_s == 10.0
    assert isinstance(sc.scenario.duration_s, float)


# -- the message format -------------------------------------------------------------


def test_a_bad_value_names_the_file_and_the_key_path(write: Write) -> None:
    path = write(_replace("bearing_deg = 270.0", "bearing_deg = 270.0\n  gains = { kp = 1.5 }"))
    err = _errors(path)
    assert str(err) == (
        f"{path}: vehicles[follower].follow.gains.kp (line 23, column 13): must be ≤ 1 "
        "(k_p is the share of u_max the closing speed may take), got 1.5"
    )
    assert err.position("vehicles[follower].follow.gains.kp") == (23, 13)
    assert err.problems == (
        (
            "vehicles[follower].follow.gains.kp",
            "must be ≤ 1 (k_p is the share of u_max the closing speed may take), got 1.5",
        ),
    )
    assert err.source == str(path)
    assert isinstance(err, ValueError)
    copy = pickle.loads(pickle.dumps(err))
    assert str(copy) == str(err) and copy.problems == err.problems


def test_every_error_is_listed_not_just_the_first(write: Write) -> None:
    text = _replace("duration_s = 10.0", "duration_s = -1.0")
    text = _replace(
        'model = "otter"\nposition', 'model = "otter"\nheading_deg = "north"\nposition', text
    )
    text = _replace("distance_m = 30.0", "distance_m = -3.0", text)
    text = _replace('kind = "route"', 'kind = "route"\n  loop = "yes"', text)
    err = _errors(write(text))
    paths = [p for p, _ in err.problems]
    assert paths == [
        "scenario.duration_s",
        "vehicles[leader].behaviour.loop",
        "vehicles[follower].heading_deg",
        "vehicles[follower].follow.distance_m",
    ]
    assert "4 errors" in str(err)
    assert 'vehicles[follower].heading_deg (line 19, column 1): must be a number, got "north"' in (
        str(err)
    )
    assert "vehicles[leader].behaviour.loop (line 12, column 3): must be true or false" in str(err)


@pytest.mark.parametrize(
    ("old", "new", "path", "message"),
    [
        ("duration_s = 10.0", 'duration_s = "10"', "scenario.duration_s", "must be a number"),
        ("duration_s = 10.0", "duration_s = true", "scenario.duration_s", "must be a number"),
        ("duration_s = 10.0", "duration_s = inf", "scenario.duration_s", "must be finite"),
        ("duration_s = 10.0", "duration_s = 10.0\nseed = 1.5", "scenario.seed", "whole number"),
        ("duration_s = 10.0", "duration_s = 10.0\nseed = -1", "scenario.seed", "must be ≥ 0"),
        (
            "position_ned_m = [-40.0, 20.0, 0.0]",
            "position_ned_m = [-40.0, 20.0]",
            "vehicles[follower].position_ned_m",
            "must have at least 3 values, got 2",
        ),
        (
            "bearing_deg = 270.0",
            'bearing_deg = 270.0\n  frame = "body"',
            "vehicles[follower].follow.frame",
            "must be one of 'course' or 'velocity', got \"body\"",
        ),
        (
            "bearing_deg = 270.0",
            "bearing_deg = 270.0\n  elevation_deg = 95.0",
            "vehicles[follower].follow.elevation_deg",
            "must be ≤ 90, got 95",
        ),
        (
            "bearing_deg = 270.0",
            "bearing_deg = 270.0\n  gains = 5",
            "vehicles[follower].follow.gains",
            "must be a table",
        ),
        (
            "speed_mps = 1.5\n  [vehicles.behaviour]",
            "speed_mps = -1.5\n  [vehicles.behaviour]",
            "vehicles[leader].speed_mps",
            "must be ≥ 0 (a speed is not negative), got -1.5",
        ),
        (
            "  speed_mps = 1.5\n",
            "  speed_mps = [1.5, 2.0]\n",
            "vehicles[leader].behaviour.speed_mps",
            "one per leg (1 legs",
        ),
        (
            "  speed_mps = 1.5\n",
            '  speed_mps = "fast"\n',
            "vehicles[leader].behaviour.speed_mps",
            "must be a number or an array of numbers",
        ),
        (
            'name = "leader"',
            'name = "lead.er"',
            "vehicles[lead.er].name",
            "must not contain '.'",
        ),
        (
            'leader = "leader"',
            'leader = "leader"\n  stale_after_s = 5.0',
            "vehicles[follower].follow.stale_after_s",
            "must be ≤ timeout_s = 3",
        ),
        (
            'leader = "leader"',
            'leader = "leader"\n  repulsion = { strength = 200.0, kind = "bounded" }',
            "vehicles[follower].follow.repulsion.radius_m",
            'required when kind = "bounded"',
        ),
        (
            'leader = "leader"',
            'leader = "leader"\n  avoid = ["leader"]\n  repulsion = { strength = 1.0 }',
            "vehicles[follower].follow.avoid[0]",
            "always repelled",
        ),
        (
            'leader = "leader"',
            'leader = "leader"\n  link = { latency_s = 0.1 }',
            "vehicles[follower].follow.link.rate_hz",
            "required key is missing",
        ),
        (
            "waypoints_ned_m = [[0.0, 0.0], [1000.0, 0.0]]",
            "waypoints_ned_m = [[0.0, 0.0], [1000.0, 0.0, 5.0]]",
            "vehicles[leader].behaviour.waypoints_ned_m",
            "same length",
        ),
        (
            'leader = "leader"',
            'leader = "leader"\n  estimator = { noise_memory = 1.0 }',
            "vehicles[follower].follow.estimator.noise_memory",
            "a difference needs 2",
        ),
        (
            'leader = "leader"',
            'leader = "leader"\n  estimator = { adapt_noise = 1 }',
            "vehicles[follower].follow.estimator.adapt_noise",
            "must be true or false, got 1",
        ),
    ],
)
def test_wrong_types_and_bad_values(
    write: Write, old: str, new: str, path: str, message: str
) -> None:
    err = _errors(write(_replace(old, new)))
    assert [p for p, _ in err.problems] == [path], err.problems
    assert message in err.problems[0][1]


def test_a_missing_required_key(write: Write) -> None:
    err = _errors(write(_replace("  distance_m = 30.0\n", "")))
    assert err.problems == (("vehicles[follower].follow.distance_m", "required key is missing"),)


def test_toml_syntax_errors_give_line_and_column(write: Write) -> None:
    path = write("[scenario]\nname = 'x'\nduration_s = = 3\n")
    err = _errors(path)
    assert str(err).startswith(f"{path}: TOML syntax error")
    assert "line 3" in str(err) and "column" in str(err)


def test_an_unreadable_file(tmp_path: Path) -> None:
    err = _errors(tmp_path / "nope.toml")
    assert "nope.toml" in str(err) and "cannot read" in str(err)


# -- unknown keys, with the closest valid key -----------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "path", "suggestion"),
    [
        ("[scenario]", "[enviroment]\n[scenario]", "enviroment", "'environment'"),
        (
            "duration_s = 10.0",
            "duration_s = 10.0\ndurration_s = 3.0",
            "scenario.durration_s",
            "'duration_s'",
        ),
        (
            'kind = "route"',
            'kind = "route"\n  lookahed_m = 5.0',
            "vehicles[leader].behaviour.lookahed_m",
            "'lookahead_m'",
        ),
        (
            "bearing_deg = 270.0",
            "bearing_deg = 270.0\n  gains = { k0 = 1.0 }",
            "vehicles[follower].follow.gains.k0",
            "'k0_m'",
        ),
        (
            'model = "otter"\nposition',
            'model = "otter"\nheading = 3.0\nposition',
            "vehicles[follower].heading",
            "'heading_deg'",
        ),
    ],
)
def test_unknown_keys_suggest_the_closest_valid_key(
    write: Write, old: str, new: str, path: str, suggestion: str
) -> None:
    err = _errors(write(_replace(old, new)))
    assert [p for p, _ in err.problems] == [path]
    assert err.problems[0][1] == f"unknown key; did you mean {suggestion}?"


def test_an_unknown_key_far_from_any_lists_the_valid_ones(write: Write) -> None:
    err = _errors(
        write(_replace("bearing_deg = 270.0", "bearing_deg = 270.0\n  gains = { zz = 1 }"))
    )
    ((path, msg),) = err.problems
    assert path == "vehicles[follower].follow.gains.zz"
    assert msg == "unknown key; valid keys: k0_m, kl_m, kp, ks_m"


# -- names: models, controllers, vehicles ------------------------------------------------------


def test_unknown_model_and_controller(write: Write) -> None:
    text = _replace('model = "otter"', 'model = "oter"')
    text = _replace("bearing_deg = 270.0", 'bearing_deg = 270.0\n  controller = "pid"', text)
    err = _errors(write(text))
    problems = dict(err.problems)
    assert "unknown model 'oter'" in problems["vehicles[leader].model"]
    assert "'otter'" in problems["vehicles[leader].model"]
    known = ", ".join(repr(k) for k in sorted(CONTROLLERS))
    assert problems["vehicles[follower].follow.controller"] == (
        f"unknown controller 'pid'; known: {known}"
    )


def test_unknown_behaviour_kind_lists_the_kinds(write: Write) -> None:
    err = _errors(write(_replace('kind = "route"', 'kind = "spiral"')))
    ((path, msg),) = err.problems
    assert path == "vehicles[leader].behaviour.kind"
    assert msg.startswith("must be one of 'route', 'lawnmower', 'scripted'")
    assert msg.endswith('got "spiral"')


def test_unknown_vehicle_names_in_leader_avoid_and_tows(write: Write) -> None:
    text = _replace(
        'leader = "leader"',
        'leader = "boss"\n  avoid = ["ghost"]\n  repulsion = { strength = 1.0 }',
    )
    text += '\n[[tows]]\na = "leader"\nb = "nobody"\n'
    err = _errors(write(text))
    problems = dict(err.problems)
    assert problems["vehicles[follower].follow.leader"] == (
        "no vehicle named 'boss'; vehicles: leader, follower"
    )
    assert problems["vehicles[follower].follow.avoid[0]"].startswith("no vehicle named 'ghost'")
    assert problems["tows[0].b"].startswith("no vehicle named 'nobody'")


def test_duplicate_names_self_following_and_cycles(write: Write) -> None:
    text = _replace('name = "follower"', 'name = "leader"')
    assert "duplicate name 'leader'" in dict(_errors(write(text)).problems)["vehicles[leader].name"]
    cycle = MINIMAL + textwrap.dedent("""
        [[vehicles]]
        name = "a"
        model = "otter"
          [vehicles.follow]
          leader = "b"
          distance_m = 5.0
          bearing_deg = 90.0
        [[vehicles]]
        name = "b"
        model = "otter"
          [vehicles.follow]
          leader = "a"
          distance_m = 5.0
          bearing_deg = 90.0
    """)
    ((path, msg),) = _errors(write(cycle)).problems
    assert path == "vehicles[a].follow.leader"
    assert "follow cycle a → b → a" in msg


def test_exactly_one_of_behaviour_or_follow(write: Write) -> None:
    both = _replace(
        "  [vehicles.follow]",
        '  [vehicles.behaviour]\n  kind = "circle"\n'
        "  centre_ned_m = [0.0, 0.0, 0.0]\n  radius_m = 5.0\n  speed_mps = 1.0\n"
        "  [vehicles.follow]",
    )
    neither = MINIMAL + '\n[[vehicles]]\nname = "idle"\nmodel = "otter"\n'
    for text, where in ((both, "vehicles[follower]"), (neither, "vehicles[idle]")):
        ((path, msg),) = _errors(write(text)).problems
        assert path == where
        assert msg.startswith("give exactly one of a behaviour table")


def test_steered_vehicles_need_a_model(write: Write) -> None:
    ((path, msg),) = _errors(write(_replace('model = "otter"\nspeed', "speed"))).problems
    assert path == "vehicles[leader].model"
    assert msg.startswith("a route leader needs a vehicle model")


def test_prescribed_trajectories_take_no_model_and_no_dynamics_keys(write: Write) -> None:
    circle = MINIMAL.replace(
        """  kind = "route"
  waypoints_ned_m = [[0.0, 0.0], [1000.0, 0.0]]
  speed_mps = 1.5""",
        """  kind = "circle"
  centre_ned_m = [0.0, 0.0, 0.0]
  radius_m = 100.0
  speed_mps = 1.5""",
    )
    problems = dict(_errors(write(circle)).problems)
    assert set(problems) == {"vehicles[leader].model", "vehicles[leader].speed_mps"}
    assert 'set model = "none"' in problems["vehicles[leader].model"]
    assert "not used by a prescribed circle trajectory" in problems["vehicles[leader].speed_mps"]
    ok = circle.replace('model = "otter"\nspeed_mps = 1.5\n', 'model = "none"\n', 1)
    assert load(write(ok)).vehicle("leader").prescribed


# -- schedules ------------------------------------------------------------------------------


def _with_schedule(*entries: str) -> str:
    blocks = "".join(f"    [[vehicles.follow.schedule]]\n    {e}\n" for e in entries)
    return MINIMAL + blocks


def test_a_schedule_entry_needs_one_trigger_and_one_change(write: Write) -> None:
    problems = dict(
        _errors(
            write(
                _with_schedule(
                    "time_s = 5.0\n    leader_leg = 0\n    distance_m = 5.0", "time_s = 6.0"
                )
            )
        ).problems
    )
    assert problems["vehicles[follower].follow.schedule[0]"] == (
        "give exactly one trigger: time_s or leader_leg"
    )
    assert problems["vehicles[follower].follow.schedule[1]"].startswith("changes nothing")


def test_schedule_times_must_not_go_back(write: Write) -> None:
    err = _errors(
        write(
            _with_schedule(
                "time_s = 5.0\n    distance_m = 5.0", "time_s = 4.0\n    distance_m = 6.0"
            )
        )
    )
    assert [p for p, _ in err.problems] == ["vehicles[follower].follow.schedule[1].time_s"]


def test_leader_leg_must_exist_on_the_leaders_route(write: Write) -> None:
    err = _errors(write(_with_schedule("leader_leg = 1\n    distance_m = 5.0")))
    ((path, msg),) = err.problems
    assert path == "vehicles[follower].follow.schedule[0].leader_leg"
    assert msg.startswith("must be < 1 (legs 0-0 of 'leader'), got 1")


# -- files -------------------------------------------------------------------------------------


def test_a_missing_track_file_names_the_key_and_the_resolved_path(
    write: Write, tmp_path: Path
) -> None:
    text = MINIMAL.replace(
        """model = "otter"
speed_mps = 1.5
  [vehicles.behaviour]
  kind = "route"
  waypoints_ned_m = [[0.0, 0.0], [1000.0, 0.0]]
  speed_mps = 1.5""",
        """  [vehicles.behaviour]
  kind = "track"
  csv = "tracks/missing.csv\"""",
    )
    ((path, msg),) = _errors(write(text)).problems
    assert path == "vehicles[leader].behaviour.csv"
    assert msg == f"no such file: {tmp_path.resolve() / 'tracks' / 'missing.csv'}"


def test_a_malformed_track_file_is_reported_with_its_line(write: Write, tmp_path: Path) -> None:
    (tmp_path / "bad.csv").write_text("t,x,y\n0,0,0\n1,abc,0\n", encoding="utf-8")
    text = MINIMAL.replace(
        """model = "otter"
speed_mps = 1.5
  [vehicles.behaviour]
  kind = "route"
  waypoints_ned_m = [[0.0, 0.0], [1000.0, 0.0]]
  speed_mps = 1.5""",
        """  [vehicles.behaviour]
  kind = "track"
  csv = "bad.csv\"""",
    )
    ((path, msg),) = _errors(write(text)).problems
    assert path == "vehicles[leader].behaviour"
    assert "bad.csv line 3" in msg and "'abc' is not a number" in msg


# -- tows ------------------------------------------------------------------------------------


def test_tows_need_two_surface_vehicles_and_a_stable_line(write: Write) -> None:
    tow = MINIMAL + '\n[[tows]]\na = "leader"\nb = "follower"\n'
    assert len(load(write(tow)).tows) == 1
    stiff = tow + "stiffness_n = 1.0e7\n"
    ((path, msg),) = _errors(write(stiff)).problems
    assert path == "tows[0]"
    assert "unstable at step_s = 0.05 s" in msg
    auv = _replace('model = "otter"\nposition', 'model = "remus100"\nposition', tow)
    ((path, msg),) = _errors(write(auv)).problems
    assert path == "tows[0].b"
    assert "not a surface vehicle" in msg


# -- variants ----------------------------------------------------------------------------------


def test_variant_names_must_be_unique_and_not_base(write: Write) -> None:
    text = MINIMAL + '\n[[variants]]\nname = "base"\n'
    ((path, msg),) = _errors(write(text)).problems
    assert path == "variants[base].name"
    assert "reserved" in msg
    text = MINIMAL + '\n[[variants]]\nname = "a"\n[[variants]]\nname = "a"\n'
    ((path, msg),) = _errors(write(text)).problems
    assert path == "variants[a].name"
    assert "duplicate variant name" in msg
