"""`flexfollow tune SCENARIO`: the user's face of the benchmark's tuner."""

from __future__ import annotations

import math
import shlex
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flexfollow.bench import tune
from flexfollow.cli import app, shipped_scenarios

runner = CliRunner()

SMALL = """
[scenario]
name = "tune_small"
duration_s = 60.0
step_s = 0.1
seed = 5

[[vehicles]]
name = "lead"
model = "simple_marine"
speed_mps = 2.0
  [vehicles.behaviour]
  kind = "route"
  waypoints_ned_m = [[0.0, 0.0], [2000.0, 0.0]]
  speed_mps = 2.0
  lookahead_m = 25.0
  acceptance_radius_m = 10.0

[[vehicles]]
name = "boat"
model = "simple_marine"
position_ned_m = [-20.0, -30.0, 0.0]
speed_mps = 2.0
  [vehicles.follow]
  leader = "lead"
  distance_m = 30.0
  bearing_deg = 270.0
  gains = { k0_m = 50.0, kl_m = 20.0, kp = 1.0, ks_m = 20.0 }
    [vehicles.follow.link]
    rate_hz = 5.0
    gnss_sigma_horizontal_m = 0.5
    gnss_sigma_vertical_m = 0.5
"""


def test_tune_needs_exactly_one_follower() -> None:
    res = runner.invoke(app, ["tune", str(shipped_scenarios()["chain.toml"])])
    assert res.exit_code == 2
    assert "exactly one follower" in res.output


def test_tune_prints_a_snippet_that_loads_and_scores_held_out(tmp_path: Path) -> None:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    report = tune.tune_scenario(str(path), seeds=1, budget_per_parameter=1, processes=1)
    assert report.controller == "flexfollow" and report.follower == "boat"
    assert report.training_seeds == (6,)  # the file's seed 5 is held out for before/after
    # what the file runs: its gains, and the slot profile's feed-forward for this vehicle
    # (the schema's nominal "leader" was taken before, so "before" was not the file)
    assert report.initial["k0"] == 50.0 and report.initial["feedforward"] == "slot"
    assert report.result.score <= report.result.default_score
    assert report.before["error"] is None and report.after["error"] is None
    snippet = tomllib.loads(report.snippet())
    assert snippet["controller"] == "flexfollow"
    assert set(snippet["gains"]) == {"k0_m", "kl_m", "kp", "ks_m"}
    assert snippet["feedforward"] in ("leader", "equilibrium", "slot")
    # Pasted as the command says: in the follower's table, in place of the same keys.
    lines = SMALL.splitlines()
    at = lines.index("  [vehicles.follow]")
    kept = [ln for ln in lines if ln.strip().split(" = ")[0] not in snippet or lines.index(ln) < at]
    pasted = kept[: at + 1] + ["  " + ln for ln in report.snippet().splitlines()] + kept[at + 1 :]
    (tmp_path / "pasted.toml").write_text("\n".join(pasted) + "\n")
    from flexfollow.scenario import load

    mine = load(tmp_path / "pasted.toml").vehicles[1].follow
    assert mine is not None and mine.leader == "lead" and mine.link is not None
    assert mine.gains.k0_m == float(f"{report.tuned['k0']:.6g}")
    # The --set form of the result applies to the file as is.

    sc = load(path, report.overrides())
    follow = sc.vehicles[1].follow
    assert follow is not None and follow.gains.k0_m == float(f"{report.tuned['k0']:.6g}")


def test_tune_command_shows_before_and_after(tmp_path: Path) -> None:
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    res = runner.invoke(app, ["tune", str(path), "--seeds", "1", "--budget", "1",
                              "--processes", "1"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "before" in res.output and "after" in res.output
    assert "[vehicles.follow]" in res.output and "gains = {" in res.output
    # nothing the user pastes is broken over lines: an inline table is one TOML line
    gains = next(ln for ln in res.output.splitlines() if ln.startswith("gains = {"))
    assert gains.endswith("}"), res.output
    assert len(tomllib.loads(gains)["gains"]) == 4
    # the --set line, on one line and quoted for a shell, applies to the file as is
    run_with = next(ln for ln in res.output.splitlines() if ln.startswith("or run with:"))
    words = shlex.split(run_with.removeprefix("or run with:"))
    assert words[::2] == ["--set"] * (len(words) // 2) and len(words) % 2 == 0, run_with
    from flexfollow.scenario import load

    load(path, words[1::2])
    text = " ".join(res.output.split())  # the console wraps at its width
    assert "runs collided or failed 0 → 0" in text and "geometric mean of RMS + " in text


PAPER = SMALL.replace(
    '  leader = "lead"\n',
    '  leader = "lead"\n  profile = "paper"\n  timeout_s = 2.0\n  failsafe = "hold"\n'
    "  params = { stale_after = 0.5 }\n",
)


def test_tune_a_paper_profile_file_with_its_own_keys(tmp_path: Path) -> None:
    """Regression (a new user's first try): the tuner took ``controller`` alone, so a
    ``profile = "paper"`` file was tuned in the slot profile's space (every run
    refused: "is not a parameter of this controller"), and parameters the file
    gives as ``timeout_s`` or ``gains`` were set again as ``params.<name>``
    ("given twice"); the command still exited 0 and suggested the defaults."""
    path = tmp_path / "paper.toml"
    path.write_text(PAPER)
    report = tune.tune_scenario(str(path), seeds=1, budget_per_parameter=1, processes=1)
    assert report.controller == "flexfollow_paper"
    assert report.before["error"] is None and report.after["error"] is None
    # the runs ran: no failed run in the file's own configuration's objective (each adds 1)
    assert math.isfinite(report.result.default_score) and report.result.default_score < 1.0
    # the file's own settings stand; only the tuning space is written
    assert report.initial["timeout"] == 2.0 and report.initial["failsafe"] == "hold"
    assert report.initial["stale_after"] == 0.5
    assert not any(k in report.keys for k in ("timeout", "failsafe", "stale_after"))
    assert report.keys["k0"] == "gains.k0_m"
    from flexfollow.scenario import load

    follow = load(path, report.overrides()).vehicles[1].follow  # no "given twice"
    assert follow is not None and follow.timeout_s == 2.0 and follow.failsafe == "hold"
    snippet = tomllib.loads(report.snippet())
    assert snippet["controller"] == "flexfollow"  # the profile line of the file stays
    assert not {"timeout_s", "failsafe", "stale_after_s", "params"} & set(snippet)
    assert set(snippet["gains"]) == {"k0_m", "kl_m", "kp", "ks_m"}


SLOT = SMALL.replace(
    '  leader = "lead"\n',
    '  leader = "lead"\n  u_max_mps = 1.0\n  timeout_s = 2.0\n'
    '  params = { stale_after = 0.123456789, lookahead = "slot" }\n',
).replace("  gains = { k0_m = 50.0, kl_m = 20.0, kp = 1.0, ks_m = 20.0 }\n", "")


def test_tune_starts_from_the_run_the_file_builds_and_keeps_its_other_params(
    tmp_path: Path,
) -> None:
    """The start is what the file runs: its gains left out come from the vehicle
    for the follower's own u_max (1 m/s here, not the model's top speed), and
    the snippet's params table repeats the file's other entries exactly."""
    from flexfollow.scenario import build_world, load

    path = tmp_path / "slot.toml"
    path.write_text(SLOT)
    built = build_world(load(path)).bodies[1].controller
    report = tune.tune_scenario(str(path), seeds=1, budget_per_parameter=1, processes=1)
    assert report.controller == "flexfollow"
    for name in ("k0", "kl", "kp", "ks"):
        assert report.initial[name] == getattr(built.gains, name)
    assert report.initial["lookahead"] == "slot" and report.keys["lookahead"] == "params.lookahead"
    snippet = tomllib.loads(report.snippet())
    assert snippet["params"]["stale_after"] == 0.123456789  # not rounded to 0.123457
    assert "lookahead" in snippet["params"] and "timeout_s" not in snippet
    load(path, report.overrides())  # no key given twice


def test_tune_refuses_a_file_whose_follower_does_not_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A follower that fails as the file gives it is reported, with a non-zero exit,
    before any budget is spent (every run failing used to end in exit 0)."""
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    calls: list[tune.ScenarioTask] = []

    def failing(task: tune.ScenarioTask) -> dict[str, object]:
        calls.append(task)
        return {"error": "SimulationError: diverged", "rms_error": None, "collided": False}

    monkeypatch.setattr(tune, "run_scenario_task", failing)
    res = runner.invoke(app, ["tune", str(path), "--seeds", "1", "--budget", "1",
                              "--processes", "1"])  # fmt: skip
    assert res.exit_code == 2
    assert "does not run as the file gives it" in res.output and "diverged" in res.output
    assert len(calls) == 1 and calls[0].overrides == ()
