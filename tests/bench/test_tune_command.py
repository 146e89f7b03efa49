"""`flexfollow tune SCENARIO`: the user's face of the benchmark's tuner."""

from __future__ import annotations

import shlex
import tomllib
from pathlib import Path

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
    assert report.initial["k0"] == 50.0 and report.initial["feedforward"] == "leader"
    assert report.result.score <= report.result.default_score
    assert report.before["error"] is None and report.after["error"] is None
    snippet = tomllib.loads(report.snippet())
    assert snippet["controller"] == "flexfollow"
    assert set(snippet["gains"]) == {"k0_m", "kl_m", "kp", "ks_m"}
    assert snippet["feedforward"] in ("leader", "equilibrium")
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
