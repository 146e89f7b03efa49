"""Scenario loading: worlds that run, seeds, overrides, variants and relative paths."""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pytest

from flexfollow import Follower
from flexfollow.controller import LeaderInput
from flexfollow.parameters import Formation, Gains, Limits, Profile
from flexfollow.registry import CONTROLLERS, Entry, ParamValue
from flexfollow.scenario import (
    ScenarioError,
    build_world,
    load,
    loads,
    run,
)
from flexfollow.sim.leaders import RecordedTrack
from flexfollow.sim.world import SimulationError
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import Vehicle
from flexfollow.vehicles.usv import otter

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

NOISY = """
[scenario]
name = "noisy"
duration_s = 10.0
seed = 7

[environment]
current_ned_mps = [0.0, 0.2, 0.0]
current_walk_std_mps = 0.05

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
command_delay_s = 0.5
position_ned_m = [-40.0, 20.0, 0.0]
navigation_noise = { sigma_horizontal_m = 0.5, sigma_vertical_m = 1.0, time_constant_s = 5.0 }
  [vehicles.follow]
  leader = "leader"
  distance_m = 30.0
  bearing_deg = 270.0
    [vehicles.follow.link]
    rate_hz = 2.0
    latency_s = 0.2
    jitter_s = 0.1
    loss = 0.3
    gnss_sigma_horizontal_m = 0.5
"""


@pytest.fixture
def write(tmp_path: Path) -> Write:
    def _write(text: str, name: str = "scenario.toml") -> Path:
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text), encoding="utf-8")
        return path

    return _write


def _problems(excinfo: pytest.ExceptionInfo[ScenarioError]) -> dict[str, str]:
    return dict(excinfo.value.problems)


# -- round trip ------------------------------------------------------------------------


def test_a_minimal_file_builds_a_world_that_runs(write: Write) -> None:
    sc = load(write(MINIMAL))
    result = build_world(sc).run(sc.scenario.duration_s)
    assert result.names == ("leader", "follower")
    assert result.time.shape == (201,)
    assert result.dt == 0.05
    lead, fol = result["leader"], result["follower"]
    assert np.all(np.isfinite(lead.position)) and np.all(np.isfinite(fol.position))
    assert lead.position[-1, 0] > 10.0  # 1.5 m/s north for 10 s
    np.testing.assert_array_equal(fol.position[0], [-40.0, 20.0, 0.0])
    assert fol.leader == "leader"
    assert np.all(fol.reference[:-1] == [30.0, 270.0, 0.0])  # the formation of the file


def test_build_world_returns_a_fresh_world_each_call(write: Write) -> None:
    sc = load(write(NOISY))
    first, second = build_world(sc), build_world(sc)
    assert first is not second
    a = first.run(5.0)
    with pytest.raises(SimulationError):
        first.run(5.0)  # a World runs once
    b = second.run(5.0)
    np.testing.assert_array_equal(a["follower"].position, b["follower"].position)


def test_the_follower_gets_the_file_s_parameters(write: Write) -> None:
    text = MINIMAL.replace(
        "bearing_deg = 270.0",
        "bearing_deg = 270.0\n  elevation_deg = 10.0\n  gains = { k0_m = 5.0, kp = 0.5 }\n"
        '  u_max_mps = 2.0\n  failsafe = "hold"\n  timeout_s = 4.0\n'
        '  repulsion = { strength = 200.0, kind = "bounded", radius_m = 40.0 }',
    )
    world = build_world(load(write(text)))
    follower = world.bodies[1].controller
    assert isinstance(follower, Follower)
    assert (follower.formation.distance, follower.formation.bearing_deg) == (30.0, 270.0)
    assert follower.formation.elevation_deg == 10.0
    # the gains it names; the rest from the vehicle at its u_max (the slot profile's default)
    rest = Gains.for_vehicle(otter().response, u_max=2.0)
    assert (follower.gains.k0, follower.gains.kl, follower.gains.kp) == (5.0, rest.kl, 0.5)
    assert follower.gains.ks == rest.ks and follower.profile is Profile.SLOT
    assert follower.limits.u_max == 2.0
    assert follower.limits.u_min == 0.0
    assert follower.planar  # the Otter's default
    assert follower.failsafe == "hold" and follower.timeout == 4.0
    assert follower.repulsion is not None and follower.repulsion.radius == 40.0
    assert world.bodies[1].vehicle is not None and world.bodies[1].vehicle.command_delay == 0.0


def test_the_estimator_table_reaches_the_follower_s_filter(write: Write) -> None:
    text = MINIMAL.replace(
        "bearing_deg = 270.0",
        "bearing_deg = 270.0\n  [vehicles.follow.estimator]\n  process_noise_m2ps3 = 0.1\n"
        "  velocity_std_mps = 0.2\n  adapt_noise = true\n  noise_memory = 50.0",
    )
    follower = build_world(load(write(text))).bodies[1].controller
    assert isinstance(follower, Follower)
    cfg = follower.estimator.config
    assert (cfg.process_noise, cfg.velocity_std) == (0.1, 0.2)
    assert cfg.adapt_noise is True and cfg.noise_memory == 50.0
    # without the table: the EstimatorConfig defaults, adapt_noise off
    plain = build_world(load(write(MINIMAL))).bodies[1].controller
    assert isinstance(plain, Follower)
    assert plain.estimator.config.adapt_noise is False
    assert plain.estimator.config.noise_memory == 20.0


def test_u_max_defaults_to_the_vehicle_s_max_speed(write: Write) -> None:
    sc = load(write(MINIMAL))
    follower = build_world(sc).bodies[1].controller
    assert isinstance(follower, Follower)
    assert follower.limits.u_max == 3.0  # otter().max_speed
    assert sc.followers() == [("follower", "leader", 3.0)]


# -- every behaviour kind ---------------------------------------------------------------------

BEHAVIOURS = {
    "route_3d": (
        "remus100",
        'kind = "route"\n'
        "waypoints_ned_m = [[0.0, 0.0, 5.0], [200.0, 0.0, 10.0], [200.0, 200.0, 10.0]]\n"
        "speed_mps = [1.5, 1.0, 1.2]\nloop = true",
    ),
    "lawnmower": (
        "otter",
        'kind = "lawnmower"\norigin_ned_m = [0.0, 0.0]\nheading_deg = 90.0\nleg_length_m = 100.0\n'
        'spacing_m = 20.0\nlegs = 3\nspeed_mps = 1.5\nside = "port"',
    ),
    "scripted": (
        "multirotor",
        'kind = "scripted"\n[[vehicles.behaviour.orders]]\nt_s = 0.0\ncourse_deg = 0.0\n'
        "speed_mps = 3.0\ndepth_m = -20.0\n[[vehicles.behaviour.orders]]\nt_s = 2.0\n"
        "course_deg = 90.0\nspeed_mps = 5.0",
    ),
    "constant_velocity": (None, 'kind = "constant_velocity"\nvelocity_ned_mps = [1.0, 1.0, 0.0]'),
    "circle": (
        "none",
        'kind = "circle"\ncentre_ned_m = [0.0, 100.0, 0.0]\nradius_m = 100.0\nspeed_mps = 2.0\n'
        "clockwise = false\nstart_angle_deg = 270.0",
    ),
    "track": (None, 'kind = "track"\ncsv = "track.csv"'),
}


def _leader_file(model: str | None, behaviour: str) -> str:
    model_line = "" if model is None else f'model = "{model}"\n'
    prescribed = model in (None, "none")
    position = "" if prescribed else "speed_mps = 1.0\n"
    if "constant_velocity" in behaviour:
        position = "position_ned_m = [10.0, -5.0, 0.0]\n"
    return f"""
[scenario]
name = "kinds"
duration_s = 5.0

[[vehicles]]
name = "leader"
{model_line}{position}[vehicles.behaviour]
{behaviour}

[[vehicles]]
name = "follower"
model = "otter"
position_ned_m = [-30.0, 0.0, 0.0]
[vehicles.follow]
leader = "leader"
distance_m = 20.0
bearing_deg = 180.0
"""


@pytest.mark.parametrize("kind", sorted(BEHAVIOURS))
def test_every_behaviour_kind_builds_and_runs(write: Write, tmp_path: Path, kind: str) -> None:
    (tmp_path / "track.csv").write_text("t,x,y\n0,0,0\n10,10,0\n20,10,10\n", encoding="utf-8")
    model, behaviour = BEHAVIOURS[kind]
    sc = load(write(_leader_file(model, behaviour)))
    result = run(sc)
    lead = result["leader"]
    assert np.all(np.isfinite(lead.position))
    assert np.all(np.isfinite(result["follower"].position))
    t = result.time
    if kind == "constant_velocity":
        np.testing.assert_allclose(lead.position[-1], [15.0, 0.0, 0.0])
    elif kind == "circle":
        radius = np.hypot(lead.position[:, 0], lead.position[:, 1] - 100.0)
        np.testing.assert_allclose(radius, 100.0)
        np.testing.assert_allclose(lead.position[0], [0.0, 0.0, 0.0], atol=1e-9)
    elif kind == "track":
        replay = RecordedTrack.from_csv(tmp_path / "track.csv")  # the file's own interpolant
        np.testing.assert_allclose(lead.position[t == 5.0][0], replay.state(5.0).position)
    else:
        assert lead.state.shape[0] == t.size  # a vehicle model, not a trajectory
        assert np.hypot(*lead.velocity[-1, :2]) > 0.3
    if kind == "scripted":
        assert lead.velocity[-1, 1] > 1.0  # turned east after t = 2 s


def test_route_leg_switches_are_leader_events(write: Write) -> None:
    text = MINIMAL.replace(
        "waypoints_ned_m = [[0.0, 0.0], [1000.0, 0.0]]",
        "waypoints_ned_m = [[0.0, 0.0], [20.0, 0.0], [20.0, 400.0]]",
    ).replace("duration_s = 10.0", "duration_s = 30.0")
    sc = load(write(text))
    result = run(sc)
    (switch,) = sc.leader_events(result)["leader"]
    k = int(np.argmin(np.abs(result.time - switch)))
    p = result["leader"].position
    assert math.hypot(p[k, 0] - 20.0, p[k, 1]) <= 10.0 + 1e-9  # the acceptance radius
    assert math.hypot(p[k - 1, 0] - 20.0, p[k - 1, 1]) > 10.0 and p[k - 1, 0] < 20.0


# -- seeds -------------------------------------------------------------------------------------


def test_same_file_and_seed_are_bit_identical_another_seed_differs(write: Write) -> None:
    path = write(NOISY)
    a, b = run(load(path)), run(load(path))
    c = run(load(path, seed=8))
    for name in a.names:
        np.testing.assert_array_equal(a[name].position, b[name].position)
        np.testing.assert_array_equal(a[name].command, b[name].command)
    assert a.link_counters == b.link_counters
    assert not np.array_equal(a["follower"].command, c["follower"].command)
    assert load(path, seed=8).scenario.seed == 8


def test_without_noise_the_seed_does_not_matter(write: Write) -> None:
    path = write(MINIMAL)
    a, b = run(load(path, seed=1)), run(load(path, seed=2))
    np.testing.assert_array_equal(a["follower"].position, b["follower"].position)


def test_a_vehicle_s_noise_does_not_depend_on_the_other_vehicles(write: Write) -> None:
    bystander = """
[[vehicles]]
name = "bystander"
navigation_noise = { sigma_horizontal_m = 1.0 }
model = "otter"
position_ned_m = [500.0, 500.0, 0.0]
  [vehicles.behaviour]
  kind = "scripted"
  [[vehicles.behaviour.orders]]
  t_s = 0.0
  course_deg = 90.0
  speed_mps = 1.0
"""
    # The bystander goes first in the file: streams are keyed by name, not by order.
    alone = run(load(write(NOISY, "a.toml")))
    crowd_text = NOISY.replace("[[vehicles]]", bystander + "\n[[vehicles]]", 1)
    crowd = run(load(write(crowd_text, "b.toml")))
    assert crowd.names[0] == "bystander"
    np.testing.assert_array_equal(alone["follower"].position, crowd["follower"].position)
    assert alone.link_counters == crowd.link_counters


# -- overrides -------------------------------------------------------------------------------


def test_overrides_change_the_addressed_values(write: Write) -> None:
    sc = load(
        write(MINIMAL),
        [
            "vehicles.follower.follow.gains.k0_m=1.0",
            "vehicles.1.heading_deg = 45",
            "vehicles.leader.behaviour.speed_mps=[1.0]",
            "scenario.name=renamed run",  # not TOML: taken as a string
            'scenario.description="quoted"',
            "vehicles.follower.follow.gains={kl_m = 0.0}",  # a table merges key by key
            "vehicles.follower.follow.link.rate_hz=4",  # creates the optional table
            "vehicles.follower.position_ned_m=[-50.0, 0.0, 0.0]",
        ],
    )
    f = sc.vehicle("follower")
    assert f.follow is not None
    assert (f.follow.gains.k0_m, f.follow.gains.kl_m, f.follow.gains.kp) == (1.0, 0.0, None)
    assert f.heading_deg == 45.0
    assert f.position_ned_m == (-50.0, 0.0, 0.0)
    assert f.follow.link is not None and f.follow.link.rate_hz == 4.0
    assert sc.scenario.name == "renamed run"
    assert sc.scenario.description == "quoted"
    leader = sc.vehicle("leader").behaviour
    assert leader is not None and leader.kind == "route" and leader.speed_mps == (1.0,)


def test_an_override_with_a_new_behaviour_kind_replaces_the_table(write: Write) -> None:
    sc = load(
        write(MINIMAL),
        [
            'vehicles.leader.behaviour={kind = "scripted", orders = '
            "[{t_s = 0.0, course_deg = 90.0, speed_mps = 1.0}]}"
        ],
    )
    beh = sc.vehicle("leader").behaviour
    assert beh is not None and beh.kind == "scripted"
    run(sc)


@pytest.mark.parametrize(
    ("override", "path", "message"),
    [
        (
            "vehicles.folower.heading_deg=3",
            "--set vehicles.folower.heading_deg",
            "no entry named 'folower' in vehicles (names: leader, follower); "
            "did you mean 'follower'?",
        ),
        (
            "vehicles.follower.follow.gainz.kp=1",
            "--set vehicles.follower.follow.gainz.kp",
            "unknown key 'gainz' in vehicles[follower].follow; did you mean 'gains'?",
        ),
        (
            "vehicles.5.heading_deg=1",
            "--set vehicles.5.heading_deg",
            "index 5 is out of range: vehicles has 2 entries",
        ),
        (
            "scenario.duration_s.x=1",
            "--set scenario.duration_s.x",
            "scenario.duration_s is a value, not a table: cannot set x in it",
        ),
        ("tows.0.a=leader", "--set tows.0.a", "tows has no entries to select from"),
        ("scenario..name=x", "--set scenario..name", "empty key in the path"),
        ("scenario.duration_s", "--set scenario.duration_s", "expected key.path=value"),
    ],
)
def test_a_bad_override_path_names_the_path(
    write: Write, override: str, path: str, message: str
) -> None:
    with pytest.raises(ScenarioError) as info:
        load(write(MINIMAL), [override])
    problems = _problems(info)
    assert path in problems, problems
    assert problems[path].startswith(message)


def test_every_bad_override_is_reported(write: Write) -> None:
    with pytest.raises(ScenarioError) as info:
        load(write(MINIMAL), ["oops", "vehicles.x.heading_deg=1", "scenario.nme=1"])
    assert len(info.value.problems) == 3


def test_an_override_with_a_bad_value_fails_at_the_key_path(write: Write) -> None:
    with pytest.raises(ScenarioError) as info:
        load(write(MINIMAL), ["vehicles.follower.follow.gains.kp=1.5"])
    assert _problems(info) == {
        "vehicles[follower].follow.gains.kp": (
            "must be ≤ 1 (k_p is the share of u_max the closing speed may take), got 1.5"
        )
    }


# -- variants --------------------------------------------------------------------------------

VARIANTS = (
    MINIMAL
    + """
[[variants]]
name = "pure pursuit"
set = { "vehicles.follower.follow.gains.k0_m" = 1.0, "vehicles.follower.follow.gains.kl_m" = 0.0 }

[[variants]]
name = "short"
description = "a shorter run"
set = { "scenario.duration_s" = 2.0, "vehicles.follower.follow.distance_m" = 10.0 }
"""
)


def test_variants_apply_their_set_to_the_base(write: Write) -> None:
    sc = load(write(VARIANTS))
    assert sc.variant_names() == ["pure pursuit", "short"]
    assert sc.variant("base") is sc
    pp = sc.variant("pure pursuit")
    g = pp.vehicle("follower").follow.gains  # type: ignore[union-attr]
    assert (g.k0_m, g.kl_m) == (1.0, 0.0)
    assert pp.variant_name == "pure pursuit"
    assert pp.scenario.duration_s == 10.0
    short = sc.variant("short")
    assert short.scenario.duration_s == 2.0
    assert short.vehicle("follower").follow.distance_m == 10.0  # type: ignore[union-attr]
    assert short.vehicle("follower").follow.gains.k0_m is None  # type: ignore[union-attr]
    base_g = sc.vehicle("follower").follow.gains  # type: ignore[union-attr]
    assert (base_g.k0_m, base_g.kl_m) == (None, None)  # the base is untouched
    result = run(short)
    assert result.time[-1] == 2.0
    assert sc.variant("short").variant("pure pursuit").scenario.duration_s == 10.0
    back = sc.variant("short").variant("base")
    assert back.variant_name == "base" and back.scenario.duration_s == 10.0


def test_command_line_overrides_win_over_variants(write: Write) -> None:
    sc = load(write(VARIANTS), ["scenario.duration_s=3.0"])
    assert sc.scenario.duration_s == 3.0
    assert sc.variant("short").scenario.duration_s == 3.0
    assert sc.variant("short").vehicle("follower").follow.distance_m == 10.0  # type: ignore[union-attr]


def test_variants_without_a_set_and_files_without_variants(write: Write) -> None:
    assert load(write(MINIMAL)).variant_names() == ["base"]
    sc = load(write(MINIMAL + '\n[[variants]]\nname = "as is"\n'))
    assert sc.variant("as is").scenario == sc.scenario


def test_an_unknown_variant_is_an_error(write: Write) -> None:
    sc = load(write(VARIANTS))
    with pytest.raises(ScenarioError, match="no variant named 'shrt'; did you mean 'short'"):
        sc.variant("shrt")


def test_errors_inside_a_variant_are_reported_at_load_with_its_name(write: Write) -> None:
    text = (
        VARIANTS
        + """
[[variants]]
name = "broken"
set = { "vehicles.follower.follow.gains.kp" = 2.0, "vehicles.nobody.heading_deg" = 1.0 }
"""
    )
    with pytest.raises(ScenarioError) as info:
        load(write(text))
    problems = _problems(info)
    assert problems == {
        "variant 'broken': variants[broken].set.\"vehicles.nobody.heading_deg\"": (
            "no entry named 'nobody' in vehicles (names: leader, follower)"
        ),
    }
    text = text.replace(', "vehicles.nobody.heading_deg" = 1.0', "")
    with pytest.raises(ScenarioError) as info:
        load(write(text))
    assert _problems(info) == {
        "variant 'broken': vehicles[follower].follow.gains.kp": (
            "must be ≤ 1 (k_p is the share of u_max the closing speed may take), got 2"
        )
    }


# -- paths -------------------------------------------------------------------------------------


def test_a_track_csv_is_found_relative_to_the_scenario_file(
    write: Write, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "deep" / "scenarios"
    (folder / "tracks").mkdir(parents=True)
    (folder / "tracks" / "leader.csv").write_text(
        "# a recorded track\nt,x,y,z\n0,0,0,0\n100,150,0,0\n", encoding="utf-8"
    )
    path = write(
        _leader_file(None, 'kind = "track"\ncsv = "tracks/leader.csv"'), "deep/scenarios/s.toml"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    sc = load(Path("..") / path.relative_to(tmp_path))
    assert sc.base_dir == folder.resolve()
    assert sc.resolve("tracks/leader.csv") == folder.resolve() / "tracks" / "leader.csv"
    result = run(sc)
    np.testing.assert_allclose(result["leader"].position[-1], [7.5, 0.0, 0.0])


def test_loads_reads_text_relative_to_base_dir(tmp_path: Path) -> None:
    (tmp_path / "t.csv").write_text("t,x,y\n0,0,0\n10,10,0\n", encoding="utf-8")
    text = textwrap.dedent(_leader_file(None, 'kind = "track"\ncsv = "t.csv"'))
    sc = loads(text, base_dir=tmp_path)
    assert sc.source is None
    run(sc)
    with pytest.raises(ScenarioError, match=re.escape("<string>: vehicles[leader].behaviour.csv")):
        loads(text, base_dir=tmp_path / "missing")


# -- tows, environment, schedules ------------------------------------------------------------------


def test_a_towing_pair_builds_and_runs(write: Write) -> None:
    text = MINIMAL.replace(
        "position_ned_m = [-40.0, 20.0, 0.0]", "position_ned_m = [0.0, -20.0, 0.0]"
    )
    text += (
        '\n[[tows]]\na = "leader"\nb = "follower"\nlength_m = 25.0\nbight_ned = [-1.0, 0.0, 0.0]\n'
    )
    sc = load(write(text))
    world = build_world(sc)
    assert world.tows[0].cable.length == 25.0
    assert world.tows[0].cable.stiffness == 10_000.0  # otter_sweep()'s
    result = world.run(5.0)
    assert result.tows and np.all(np.isfinite(result.tows[0].chord))


def test_environment_builds_current_and_wind(write: Write) -> None:
    text = MINIMAL.replace(
        "[[vehicles]]",
        "[environment]\ncurrent_ned_mps = [0.0, 0.5, 0.0]\nwind_ned_mps = [3.0, 0.0, 0.0]\n"
        "wind_gust_std_mps = 1.0\n\n[[vehicles]]",
        1,
    )
    world = build_world(load(write(text)))
    assert world.current is not None and world.wind is not None
    np.testing.assert_array_equal(world.current.value(0.0), [0.0, 0.5, 0.0])
    assert world.wind.stationary_std == pytest.approx(1.0)
    assert build_world(load(write(MINIMAL))).current is None


def test_a_schedule_changes_the_reference_during_the_run(write: Write) -> None:
    text = MINIMAL + (
        "    [[vehicles.follow.schedule]]\n    time_s = 4.0\n    distance_m = 50.0\n"
        "    [[vehicles.follow.schedule]]\n    time_s = 6.0\n    bearing_deg = 90.0\n"
    )
    result = run(load(write(text)))
    ref = result["follower"].reference
    t = result.time
    np.testing.assert_array_equal(ref[t < 3.99][-1], [30.0, 270.0, 0.0])
    np.testing.assert_array_equal(ref[(t > 4.01) & (t < 5.99)][0], [50.0, 270.0, 0.0])
    np.testing.assert_array_equal(ref[(t > 6.01) & (t < 9.0)][0], [50.0, 90.0, 0.0])


def test_avoid_lists_neighbours_to_repel(write: Write) -> None:
    text = MINIMAL.replace(
        'leader = "leader"',
        'leader = "leader"\n  avoid = ["other"]\n  repulsion = { strength = 200.0 }',
    ) + (
        '\n[[vehicles]]\nname = "other"\n[vehicles.behaviour]\nkind = "constant_velocity"\n'
        "velocity_ned_mps = [0.0, 0.0, 0.0]\n"
    )
    world = build_world(load(write(text)))
    assert world.bodies[1].avoid == ("other",)
    assert world.bodies[2].trajectory is not None


# -- the controller registry ---------------------------------------------------------------------


class _Straight:
    """A stand-in controller: always north at 1 m/s."""

    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
        return Command.from_velocity(t, np.array([1.0, 0.0, 0.0]))


def test_controllers_can_be_registered(write: Write, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[Formation, Limits, Vehicle, dict[str, ParamValue]]] = []

    def build(f: Formation, lim: Limits, v: Vehicle, p: Mapping[str, ParamValue]) -> _Straight:
        seen.append((f, lim, v, dict(p)))
        return _Straight()

    text = MINIMAL.replace("bearing_deg = 270.0", 'bearing_deg = 270.0\n  controller = "straight"')
    with pytest.raises(ScenarioError, match="unknown controller 'straight'"):
        load(write(text))
    monkeypatch.setitem(CONTROLLERS, "straight", Entry(build, {}, {}))
    sc = load(write(text))
    world = build_world(sc)
    assert isinstance(world.bodies[1].controller, _Straight)
    formation, limits, vehicle, _ = seen[-1]
    assert formation.distance == 30.0 and limits.u_max == 3.0 and vehicle.max_speed == 3.0
    world.run(1.0)


def test_a_schedule_with_a_controller_that_cannot_change_formation(
    write: Write, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(CONTROLLERS, "straight", Entry(lambda f, lim, v, p: _Straight(), {}, {}))
    text = MINIMAL.replace("bearing_deg = 270.0", 'bearing_deg = 270.0\n  controller = "straight"')
    text += "    [[vehicles.follow.schedule]]\n    time_s = 4.0\n    distance_m = 50.0\n"
    with pytest.raises(ScenarioError) as info:
        load(write(text))
    assert "set_formation" in _problems(info)["vehicles[follower].follow"]


def test_the_complete_example_in_the_docs_loads_and_runs() -> None:
    doc = Path(__file__).resolve().parents[2] / "docs" / "scenarios.md"
    text = doc.read_text(encoding="utf-8")
    example = text.split("## A complete example", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    sc = loads(example, overrides=["scenario.duration_s=5.0"])
    assert sc.variant_names() == ["perfect link"]
    result = run(sc.variant("perfect link"))
    assert result.time[-1] == 5.0
    assert sc.vehicle("follower").follow.link.loss == 0.1  # type: ignore[union-attr]
