"""`validate` means `run` will not crash: ranges, stability, memory, positions, encodings."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexfollow import cli
from flexfollow.registry import VEHICLES
from flexfollow.scenario import ScenarioError, load, loads
from flexfollow.scenario.errors import toml_positions
from flexfollow.scenario.stability import (
    MEMORY_LIMIT_BYTES,
    STEP_MARGIN,
    jacobian_eigenvalues,
    kept_samples,
    max_stable_step,
    memory_problem,
    output_every,
    rk4_limit,
    run_bytes,
)
from flexfollow.sim.world import SimulationError

FIG5 = cli.shipped_scenarios()["fig5_reference_changes.toml"]
TOWING = cli.shipped_scenarios()["towing_pair.toml"]

SURVEY = """
[scenario]
name = "survey"
duration_s = 20.0

[[vehicles]]
name = "auv"
model = "remus100"
speed_mps = 1.5
  [vehicles.behaviour]
  kind = "lawnmower"
  origin_ned_m = [0.0, 0.0, 5.0]
  leg_length_m = 100.0
  spacing_m = 20.0
  legs = 2
  speed_mps = 1.5

[[vehicles]]
name = "usv"
model = "otter"
position_ned_m = [-20.0, 0.0, 0.0]
  [vehicles.follow]
  leader = "auv"
  distance_m = 20.0
  bearing_deg = 180.0
"""


def _problems(path: Path | None, overrides: list[str], text: str = "") -> dict[str, str]:
    with pytest.raises(ScenarioError) as info:
        if path is None:
            loads(text, overrides=overrides)
        else:
            load(path, overrides)
    return dict(info.value.problems)


# -- physical ranges -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("override", "path", "reason"),
    [
        ("vehicles.auv.behaviour.legs=99999999999999999999", "behaviour.legs", "≤ 10000"),
        ("vehicles.auv.behaviour.acceptance_radius_m=1e308", "acceptance_radius_m", "100 km"),
        ("vehicles.usv.follow.distance_m=1e308", "follow.distance_m", "100 km"),
        ("vehicles.usv.speed_mps=1e5", "speed_mps", "faster than any vehicle"),
        ("vehicles.usv.heading_deg=1e20", "heading_deg", "one turn"),
        ("vehicles.usv.position_ned_m=[1e300, 0.0, 0.0]", "position_ned_m[0]", "flat local frame"),
        ("scenario.step_s=5e-324", "scenario.step_s", "0.1 ms"),
        ("scenario.duration_s=1e300", "scenario.duration_s", "116 days"),
    ],
)
def test_out_of_range_numbers_are_refused_with_the_reason(
    override: str, path: str, reason: str
) -> None:
    problems = _problems(None, [override], SURVEY)
    (key,) = [k for k in problems if k.endswith(path)]
    assert reason in problems[key]


@pytest.mark.parametrize(
    ("override", "reason"),
    [
        ("tows.0.length_m=1e300", "10 km of cable"),
        ("tows.0.length_m=5e-324", "shorter than 10 cm"),
        ("tows.0.diameter_m=1e-300", "thinner than 0.1 mm"),
    ],
)
def test_tow_extremes_are_refused(override: str, reason: str) -> None:
    problems = _problems(TOWING, [override])
    assert reason in next(m for k, m in problems.items() if k.startswith("tows[0]"))


def test_a_step_longer_than_the_run_is_refused() -> None:
    problems = _problems(None, ["scenario.duration_s=0.01", "scenario.step_s=0.05"], SURVEY)
    assert "≤ duration_s = 0.01" in problems["scenario.step_s"]


# -- integration stability and memory ------------------------------------------------------------


def test_rk4_limit_matches_the_real_axis_boundary() -> None:
    # RK4's stability interval on the negative real axis ends at z ≈ −2.7853
    assert rk4_limit(np.array([-10.0 + 0j])) == pytest.approx(0.27853, abs=1e-4)
    assert rk4_limit(np.array([-1.0 + 0j, -10.0 + 0j])) == pytest.approx(0.27853, abs=1e-4)
    # a pure oscillation ẋ = ±iω x: the boundary on the imaginary axis, 2√2
    assert rk4_limit(np.array([2j, -2j, -1e-12 + 2j])) == pytest.approx(math.sqrt(2.0), rel=1e-3)
    assert rk4_limit(np.array([0j, 1.0 + 0j])) == math.inf  # nothing that decays


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_every_vehicle_has_a_finite_step_limit_above_the_default(name: str) -> None:
    limit = max_stable_step(name, 0.0, 1.0)
    assert 0.05 < limit < math.inf
    eig = jacobian_eigenvalues(VEHICLES[name].factory(0.0), 1.0)
    fastest = max(abs(e) for e in eig if e.real < 0.0)
    # the limit at 1 m/s bounds the one over every speed checked; RK4's is < 2.83/|λ|
    assert limit <= STEP_MARGIN * rk4_limit(eig) * (1.0 + 1e-9)
    assert limit < STEP_MARGIN * 2.83 / fastest


def test_an_unstable_step_is_refused_naming_the_vehicle() -> None:
    problems = _problems(FIG5, ["scenario.step_s=5.0"])
    message = problems["scenario.step_s"]
    assert "too coarse for 'leader' (otter)" in message or "'follower' (otter)" in message
    assert "stable RK4 step" in message


def test_a_run_that_would_not_fit_in_memory_is_refused_with_the_figure(tmp_path: Path) -> None:
    # 1e8 steps: at the default output rate (at most MAX_SAMPLES kept) it fits ...
    long = ["scenario.duration_s=1e6", "scenario.step_s=0.01"]
    assert load(FIG5, long).scenario.duration_s == 1e6  # no problem: it loads
    assert output_every(0.01, 1e6, None) == 500 and kept_samples(100_000_000, 500) == 200_001
    # ... kept at every step it would not, and an explicit --output-rate is checked too
    message = memory_problem(100_000_000, 1, [None, None], 0, "do less")
    assert message is not None and "100,000,001 samples × 2 vehicles" in message
    assert message.endswith("GiB, above the 2 GiB limit; do less")
    assert run_bytes(100_000_001, [None, None], 0) > MEMORY_LIMIT_BYTES
    assert memory_problem(100_000_000, 500, [None, None], 0, "do less") is None
    out = tmp_path / "out"
    args = ["run", str(FIG5), "--out", str(out), "--output-rate", "100"]
    result = CliRunner().invoke(cli.app, [*args, *(x for o in long for x in ("--set", o))])
    assert result.exit_code == 2, result.output
    assert "--output-rate" in result.output and "GiB" in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


# -- positions and encodings -----------------------------------------------------------------------


def test_value_errors_carry_the_line_and_column(tmp_path: Path) -> None:
    text = SURVEY.replace("distance_m = 20.0", "distance_m = -2.0")
    path = tmp_path / "survey.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load(path)
    line = text.splitlines().index("  distance_m = -2.0") + 1
    assert info.value.position("vehicles[usv].follow.distance_m") == (line, 3)
    assert f"vehicles[usv].follow.distance_m (line {line}, column 3): must be ≥ 0" in str(
        info.value
    )


def test_positions_of_tables_arrays_and_inline_keys() -> None:
    text = '[a]\nx = 1\n[[v]]\nname = "p"\n[[v]]\nname = "q"\n  [v.f]\n  g = { k = 1, m = 2 }\n'
    pos = toml_positions(text)
    assert pos[("a", "x")] == (2, 1)
    assert pos[("v", 1, "name")] == (6, 1)
    assert pos[("v", 1, "f")] == (7, 3)
    assert pos[("v", 1, "f", "g", "m")] == (8, 16)


def test_a_value_given_by_set_has_no_file_position() -> None:
    with pytest.raises(ScenarioError) as info:
        load(FIG5, ["vehicles.follower.follow.distance_m=-1"])
    assert info.value.positions == {}
    assert str(info.value).endswith(
        "vehicles[follower].follow.distance_m (from --set vehicles.follower.follow.distance_m): "
        "must be ≥ 0 (a distance is not negative), got -1"
    )


def test_a_table_made_by_set_has_no_file_position() -> None:
    """``--set ….gains.kp`` on a baseline whose file has no gains table: the error
    named the follow table's header line, as if the file held ``gains``."""
    text = (
        '[scenario]\nname = "t"\nduration_s = 10.0\n'
        '[[vehicles]]\nname = "leader"\n  [vehicles.behaviour]\n'
        '  kind = "constant_velocity"\n  velocity_ned_mps = [1.0, 0.0, 0.0]\n'
        '[[vehicles]]\nname = "follower"\nmodel = "otter"\nposition_ned_m = [-20.0, 0.0, 0.0]\n'
        '  [vehicles.follow]\n  leader = "leader"\n  controller = "moos_trail"\n'
        "  distance_m = 20.0\n  bearing_deg = 180.0\n"
    )
    loads(text)  # valid as it is
    with pytest.raises(ScenarioError) as info:
        loads(text, overrides=["vehicles.follower.follow.gains.kp=0.5"])
    assert info.value.positions == {}
    assert "follow.gains (from --set vehicles.follower.follow.gains.kp): only the flexfollow" in (
        str(info.value)
    )


def test_non_utf8_toml_gives_the_line(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'[scenario]\nname = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match="line 2, column 12"):
        load(path)


def test_a_toml_file_with_a_byte_order_mark_loads(tmp_path: Path) -> None:
    """Regression (a new user's Notepad file): the UTF-8 byte-order mark gave
    "TOML syntax error: Invalid statement (at line 1, column 1)"."""
    shipped = cli.shipped_scenarios()["moos_trail_turn.toml"].read_bytes()
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + shipped)
    assert load(path).scenario.name == loads(shipped.decode()).scenario.name


def test_a_float_where_a_whole_number_goes_is_shown_as_written() -> None:
    """``legs = 4.0`` said "must be a whole number, got 4"."""
    text = cli.shipped_scenarios()["usv_over_auv.toml"].read_text(encoding="utf-8")
    assert "legs = 4" in text
    with pytest.raises(
        ScenarioError,
        match=r"legs \(line 25, column 3\): must be a whole number, got 4\.0 "
        r"\(a float: write it as an integer, 4\)",
    ):
        loads(text.replace("legs = 4", "legs = 4.0"))


# -- the command line ----------------------------------------------------------------


def test_a_failed_run_leaves_no_output_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def failing(scenario: object, out: Path, **options: object) -> None:
        (out / "timeseries.csv").write_text("half")
        raise SimulationError("a state became non-finite")

    monkeypatch.setattr(cli, "run_scenario", failing)
    out = tmp_path / "out"
    result = CliRunner().invoke(cli.app, ["run", str(FIG5), "--out", str(out)])
    assert result.exit_code == 2
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def _writer(*files: str) -> object:
    """A stand-in for run_scenario that writes ``files`` (a/b: b in a sub-folder a)."""

    def writing(scenario: object, out: Path, **options: object) -> None:
        for name in files:
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            (out / name).write_text("new")

    return writing


def test_a_run_replaces_a_previous_runs_outputs_and_keeps_everything_else(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`run` and `bench` both default to ./out (the benchmark into out/bench): a run
    replaced the whole folder, and deleted a benchmark's results with it."""
    out = tmp_path / "out"
    (out / "bench").mkdir(parents=True)
    (out / "bench" / "benchmark.json").write_text("results")
    (out / "notes.txt").write_text("mine")
    (out / "tower.png").write_text("mine too")
    (out / "metrics.json").write_text("a file of the same name: overwritten")
    # a previous run with a variant: its files are listed in the folder's manifest
    monkeypatch.setattr(cli, "run_scenario", _writer("metrics.json", "timeseries.csv", "v1/a.csv"))
    assert CliRunner().invoke(cli.app, ["run", str(FIG5), "--out", str(out)]).exit_code == 0
    assert (out / "v1" / "a.csv").exists() and (out / cli.MANIFEST).exists()
    for command in (["run", str(FIG5)], ["demo"]):
        monkeypatch.setattr(cli, "run_scenario", _writer("metrics.json", "summary_follower.png"))
        result = CliRunner().invoke(cli.app, [*command, "--out", str(out)])
        assert result.exit_code == 0, result.output
        names = sorted(p.name for p in out.iterdir())
        kept = ["bench", "notes.txt", "tower.png"]  # timeseries.csv and v1/ were the run's
        assert names == sorted([cli.MANIFEST, "metrics.json", "summary_follower.png", *kept])
        assert (out / "bench" / "benchmark.json").read_text() == "results"
        assert (out / "metrics.json").read_text() == "new"
        assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary folder left


def test_output_into_the_current_folder_and_a_folder_name_that_is_the_user_s(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    work = tmp_path / "work"
    (work / "v1").mkdir(parents=True)
    (work / "v1" / "thesis.tex").write_text("mine")
    monkeypatch.chdir(work)
    monkeypatch.setattr(cli, "run_scenario", _writer("metrics.json"))
    result = CliRunner().invoke(cli.app, ["run", str(FIG5), "--out", "."])
    assert result.exit_code == 0, result.output
    assert "outputs in ." in result.output  # named once they are there
    assert sorted(p.name for p in work.iterdir()) == [cli.MANIFEST, "metrics.json", "v1"]
    # a variant folder whose name is the user's own folder: refused, nothing lost
    monkeypatch.setattr(cli, "run_scenario", _writer("metrics.json", "v1/a.csv"))
    result = CliRunner().invoke(cli.app, ["run", str(FIG5), "--out", "."])
    assert result.exit_code == 2
    assert "v1/ is there and was not written by a run; the outputs are in" in result.output
    assert "outputs in" not in result.output  # no success line before the failure (a user's)
    assert (work / "v1" / "thesis.tex").read_text() == "mine"
    kept = [p for p in work.iterdir() if p.name.startswith(".flexfollow-partial-")]
    assert len(kept) == 1 and (kept[0] / "v1" / "a.csv").exists()


def test_an_output_path_that_is_a_file_is_refused_before_the_run(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.write_text("a file of mine")
    result = CliRunner().invoke(cli.app, ["run", str(FIG5), "--out", str(out)])
    assert result.exit_code == 2
    assert f"--out {out}: exists and is not a folder" in result.output
    assert out.read_text() == "a file of mine"


def test_error_messages_are_not_wrapped_inside_a_path() -> None:
    result = CliRunner().invoke(
        cli.app, ["validate", str(FIG5), "--set", "vehicles.follower.follow.distance_m=-1"]
    )
    assert result.exit_code == 2
    assert (
        "vehicles[follower].follow.distance_m (from --set vehicles.follower.follow.distance_m): "
        "must be ≥ 0 (a distance is not negative), got -1" in result.output
    )


@pytest.mark.parametrize("command", ["tune", "run", "validate"])
def test_every_command_prints_the_key_path_as_written(command: str) -> None:
    """Not as rich markup: ``[follower]`` would be read as a style and vanish."""
    result = CliRunner().invoke(
        cli.app, [command, str(FIG5), "--set", "vehicles.follower.follow.distance_m=-30"]
    )
    assert result.exit_code == 2
    assert (
        "vehicles[follower].follow.distance_m (from --set vehicles.follower.follow.distance_m): "
        "must be ≥ 0 (a distance is not negative), got -30" in result.stderr
    )


@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or sys.platform == "win32", reason="POSIX")
def test_a_run_ended_by_sigterm_leaves_no_output_and_no_partial_folder(tmp_path: Path) -> None:
    """`kill` or `timeout` sends SIGTERM: the run ends as on Ctrl-C, through the cleanup."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-c", "from flexfollow.cli import main; main()", "run", str(FIG5)]
    proc = subprocess.Popen(
        [*cmd, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60.0
    while not any(p.name.endswith(".partial") for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, "the run never started"
        time.sleep(0.05)
    time.sleep(0.5)  # into the simulation, its helper processes forked
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert b"Traceback" not in err, err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_an_out_folder_that_cannot_be_made_is_named_as_given(tmp_path: Path) -> None:
    (tmp_path / "a_file").write_text("not a folder")
    out = tmp_path / "a_file" / "out"
    result = CliRunner().invoke(cli.app, ["run", str(FIG5), "--out", str(out)])
    assert result.exit_code == 2
    assert f"--out {out}: cannot write in {tmp_path / 'a_file'}" in result.output, result.output
    assert ".partial" not in result.output


@pytest.mark.skipif(not hasattr(signal, "SIGHUP") or sys.platform == "win32", reason="POSIX")
def test_a_signal_the_command_was_told_to_ignore_stays_ignored(tmp_path: Path) -> None:
    """`nohup flexfollow run …`: SIGHUP is ignored when the command starts, and a
    closed terminal must not end the run (nor delete its outputs)."""
    before = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with cli._atomic_folder(tmp_path / "out") as folder:
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert callable(signal.getsignal(signal.SIGTERM))  # SIGTERM was the default: handled
            os.kill(os.getpid(), signal.SIGHUP)  # ignored: the block goes on
            (folder / "kept.txt").write_text("done")
        assert (tmp_path / "out" / "kept.txt").read_text() == "done"
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, before)


def test_a_bad_value_a_variant_sets_names_the_variant_s_set(tmp_path: Path) -> None:
    fig4 = cli.shipped_scenarios()["fig4_gain_study.toml"].read_text(encoding="utf-8")
    key = '"vehicles.follower.follow.gains.k0_m" = 0.5'
    assert key in fig4
    path = tmp_path / "var.toml"
    path.write_text(fig4.replace(key, key.replace("0.5", "-0.5")), encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load(path)
    (problem,) = info.value.problems
    assert problem[0].startswith("variant 'pure pursuit': vehicles[follower].follow.gains.k0_m")
    assert '(from variants[pure pursuit].set."vehicles.follower.follow.gains.k0_m")' in str(
        info.value
    )
