"""The node's configuration file: valid files load, every problem names the file and key."""

from __future__ import annotations

import pytest

pytest.importorskip("pymavlink")

from flexfollow.runtime import config as cfg

GOOD = """
[vehicle]
url = "tcp:127.0.0.1:5762"
model = "otter"
[formation]
distance_m = 30.0
bearing_deg = 270.0
[limits]
max_speed_mps = 3.0
"""


def test_a_minimal_file_loads_with_safe_defaults(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "f.toml"
    path.write_text(GOOD + '[node]\nrecord = "out/run.mcap"\n')
    c = cfg.load(path)
    assert not c.vehicle.allow_arm and not c.vehicle.allow_mode_change
    assert c.leader.source is cfg.LeaderSource.GLOBAL_POSITION_INT and c.leader.sysid == 2
    assert c.record_path() == tmp_path.resolve() / "out" / "run.mcap"
    assert not c.vehicle.sends_acceleration  # ArduPilot Rover refuses it
    g = c.gains_or_default()
    assert g.k0 > 0 and g.ks > 0


def _problems(text: str) -> dict[str, str]:
    with pytest.raises(cfg.ConfigError) as info:
        cfg.loads(text, name="node.toml")
    assert str(info.value).startswith("node.toml")
    return dict(info.value.problems)


def test_every_problem_is_reported_with_its_key() -> None:
    bad = GOOD.replace('url = "tcp:127.0.0.1:5762"', 'url = 5\nframe = "boat"')
    bad = bad.replace("distance_m = 30.0", "distance_m = -1.0")
    bad = bad.replace("max_speed_mps = 3.0", 'max_speed_mps = "3"\nspeed = 1')
    problems = _problems(bad)
    assert set(problems) == {
        "vehicle.url",
        "vehicle.frame",
        "formation.distance_m",
        "limits.max_speed_mps",
        "limits.speed",
    }
    assert problems["limits.speed"] == "unknown key"
    assert "'boat'" in problems["vehicle.frame"]


@pytest.mark.parametrize(
    ("extra", "key", "words"),
    [
        ('[vehicle]\nacceleration_feedforward = "on"', "vehicle", "refuses"),
        ('[formation]\nyaw = "face_leader"', "", "yaw"),
        ("[failsafe]\nhandback_after_s = 5.0", "", "allow_mode_change"),
        ("[failsafe]\ntimeout_s = 1.0\nstale_after_s = 2.0", "failsafe", "stale_after_s"),
        ("[node]\nrate_hz = 1.0", "node.rate_hz", "greater than or equal to 2"),
        ("[leader]\nsysid = 1\n[node]\nsysid = 1", "", "must differ"),
        ('[publish]\nzenoh_fleet = "f"\nzenoh_vehicle = "v"', "publish", "endpoints"),
        (
            '[publish]\nzenoh_fleet = "f"\nzenoh_vehicle = "a/b"\nzenoh_listen = ["tcp/:1"]',
            "publish",
            "vehicle",
        ),
        (
            '[publish]\nzenoh_fleet = "f"\nzenoh_vehicle = "v"\nzenoh_listen = ["tcp/127.0.0.1:1"]'
            "\nrate_hz = 0.0",
            "publish.rate_hz",
            "greater than 0",
        ),
        (
            '[leader]\nsource = "zenoh"\nzenoh_fleet = "f"\nzenoh_vehicle = "v"\n'
            'zenoh_connect = ["tcp/127.0.0.1:1"]\n[publish]\nzenoh_fleet = "f"\n'
            'zenoh_vehicle = "v"\nzenoh_listen = ["tcp/127.0.0.1:2"]',
            "",
            "follow itself",
        ),
    ],
)
def test_rules_across_keys(extra: str, key: str, words: str) -> None:
    text = GOOD
    table = extra.split("\n", 1)[0]
    if table in text:
        text = text.replace(table, extra)
    else:
        text += extra + "\n"
    problems = _problems(text)
    assert key in problems, problems
    assert words in problems[key]


def test_toml_syntax_error_names_the_file() -> None:
    problems = _problems("[vehicle\n")
    assert "TOML syntax error" in problems[""]


def test_unreadable_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(cfg.ConfigError, match="cannot read"):
        cfg.load(tmp_path / "missing.toml")


def test_a_byte_order_mark_and_a_byte_that_is_not_utf8(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """As scenario files: a Notepad file's byte-order mark is no syntax error at
    line 1, column 1, and a Latin-1 byte is named (it raised UnicodeDecodeError)."""
    path = tmp_path / "node.toml"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    assert cfg.load(path) == cfg.loads(GOOD, name=str(path), base_dir=tmp_path.resolve())
    path.write_bytes(GOOD.encode() + b"# caf\xe9\n")
    with pytest.raises(cfg.ConfigError, match="not UTF-8"):
        cfg.load(path)


def test_a_named_model_gives_its_whole_response_to_the_gains_and_the_follower() -> None:
    # The Otter turns its course slowly (τ_χ = 6.8 s): gains built from the speed time
    # constant alone were 5x too stiff (k0 = 2.1 m) and swung 0.7-12 m round a circle.
    from dataclasses import replace

    from flexfollow import Gains
    from flexfollow.runtime.node import build_follower
    from flexfollow.vehicles.usv import otter

    c = cfg.loads(GOOD, name="node.toml")
    expected = replace(otter().response, max_speed=3.0)
    assert c.response() == expected
    assert c.gains_or_default() == Gains.for_vehicle(expected, None)
    assert c.gains_or_default().k0 == pytest.approx(10.2)
    assert build_follower(c).response == expected
    # the file's numbers override the model's; no model: only what the file gives
    tuned = cfg.loads(GOOD.replace('model = "otter"', 'model = "otter"\ntime_constant_s = 2.0'),
                      name="node.toml")  # fmt: skip
    assert tuned.response() == replace(expected, time_constant=2.0)
    bare = cfg.loads(GOOD.replace('model = "otter"', "time_constant_s = 1.25"), name="node.toml")
    assert bare.response().course_time_constant is None
    assert bare.response().time_constant == 1.25 and bare.response().max_speed == 3.0
