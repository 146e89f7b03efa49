"""The command line: run, validate, list, demo outputs and errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from flexfollow.cli import app, shipped_scenarios
from flexfollow.jobs import can_fork

runner = CliRunner()


def test_every_shipped_scenario_validates() -> None:
    shipped = shipped_scenarios()
    assert len(shipped) >= 8
    for name in shipped:
        res = runner.invoke(app, ["validate", name])
        assert res.exit_code == 0, res.output
        assert "ok" in res.output


def test_run_writes_every_output(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        ["run", "fig6_side_by_side", "--out", str(out), "--set", "scenario.duration_s=60",
         "--seed", "3"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    for name in ("timeseries.csv", "metrics.json", "run.mcap", "summary_follower.png"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["seed"] == 3
    follower = doc["variants"]["base"]["follower"]
    assert follower["duration"] == 60.0
    assert "follower" in res.output  # the metrics table
    # the messages name the folder the user asked for, not the temporary one it was
    assert ".partial" not in res.output and "time series and log" in res.output
    assert "[s]" in res.output and "[m]" in res.output  # the table's units, not markup


def test_variants_get_their_own_folders_and_an_overlay(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from flexfollow import plots

    titles: dict[str, str] = {}
    save = plots.save

    def recording(fig: Any, path: Any, **kw: Any) -> Any:
        texts = [fig.get_suptitle(), *(ax.get_title() for ax in fig.axes)]
        titles[Path(path).name] = " ".join(t for t in texts if t)
        return save(fig, path, **kw)

    monkeypatch.setattr(plots, "save", recording)
    res = runner.invoke(
        app,
        ["run", "fig7_uav_avoidance", "--out", str(tmp_path), "--set", "scenario.duration_s=20",
         "--no-mcap"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    for v in ("no-avoidance", "paper-repulsion", "bounded-repulsion"):
        assert (tmp_path / v / "timeseries.csv").exists()
        assert not (tmp_path / v / "run.mcap").exists()
    assert (tmp_path / "variants_follower.png").exists()
    assert ".partial" not in res.output and "no-avoidance" in res.output
    assert "and log" not in res.output  # --no-mcap: no log to announce
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert set(doc["variants"]) == {"no avoidance", "paper repulsion", "bounded repulsion"}
    # the overlays name the scenario and the vehicles, like every other figure
    for name in ("variants_follower.png", "side_by_side_follower.png"):
        assert "fig7_uav_avoidance: follower following leader" in titles[name], titles[name]


def test_tow_scenario_writes_tow_outputs(tmp_path: Path) -> None:
    res = runner.invoke(
        app, ["run", "towing_pair", "--out", str(tmp_path), "--set", "scenario.duration_s=30"]
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "tow.csv").exists() and (tmp_path / "tow.png").exists()


def test_bad_file_exits_2_naming_the_key(tmp_path: Path) -> None:
    text = (shipped_scenarios()["fig6_side_by_side.toml"]).read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("kp = 1.0", "kp = 1.5"))
    res = runner.invoke(app, ["validate", str(bad)])
    assert res.exit_code == 2
    assert "gains.kp" in res.output and "1.5" in res.output


def test_bad_override_and_unknown_scenario_exit_2() -> None:
    res = runner.invoke(app, ["validate", "fig6_side_by_side", "--set", "scenario.durashun_s=5"])
    assert res.exit_code == 2 and "durashun_s" in res.output
    res = runner.invoke(app, ["run", "no_such_scenario"])
    assert res.exit_code == 2 and "shipped ones" in res.output


def test_list_and_version() -> None:
    res = runner.invoke(app, ["list"])
    assert res.exit_code == 0 and "fig5_reference_changes.toml" in res.output
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and "flexfollow" in res.output


def test_version_says_whether_the_compiled_kernels_are_on(monkeypatch: pytest.MonkeyPatch) -> None:
    from flexfollow import compiled

    monkeypatch.setattr(compiled, "ENABLED", True)
    assert "compiled kernels: on" in runner.invoke(app, ["--version"]).output
    monkeypatch.setattr(compiled, "ENABLED", False)
    assert "off" in runner.invoke(app, ["--version"]).output
    monkeypatch.setattr(compiled, "native", None)
    monkeypatch.setattr(compiled, "STATUS", "not built (no C compiler)")
    assert "not built (no C compiler)" in runner.invoke(app, ["--version"]).output


@pytest.mark.parametrize("on", [True, False])
def test_metrics_json_records_whether_the_kernels_ran(
    on: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from flexfollow import compiled

    monkeypatch.setattr(compiled, "ENABLED", on)
    res = runner.invoke(
        app, ["run", "fig6_side_by_side", "--out", str(tmp_path), "--no-mcap",
              "--set", "scenario.duration_s=20"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "metrics.json").read_text())["compiled_kernels"] is on


def test_run_options_window_output_rate_start_and_piped_progress(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mcap.reader import make_reader

    from flexfollow import cli

    monkeypatch.setattr(cli, "PROGRESS_EVERY_S", 0.0)
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        ["run", "fig6_side_by_side", "--out", str(out), "--set", "scenario.duration_s=40",
         "--set", 'scenario.start_utc="2024-05-01T12:00:00Z"', "--output-rate", "4",
         "--window", "5:30"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "% (" in res.stderr and "s simulated" in res.stderr  # plain lines, not a bar
    doc = json.loads((out / "metrics.json").read_text())["variants"]["base"]
    assert doc["follower"]["window"] == [5.0, 30.0]
    assert doc["output_interval_s"] == 0.25
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 161  # header + 2 vehicles × (40 s · 4 Hz + 1)
    with (out / "run.mcap").open("rb") as f:
        first = next(make_reader(f).iter_messages())[2]
    assert first.log_time == 1_714_564_800 * 10**9
    assert (out / "formation_follower.png").stat().st_size > 0


def test_bad_window_exits_2_naming_the_option(tmp_path: Path) -> None:
    res = runner.invoke(
        app, ["run", "fig6_side_by_side", "--out", str(tmp_path), "--window", "9:3"]
    )
    assert res.exit_code == 2 and "--window" in res.output
    res = runner.invoke(
        app,
        ["run", "fig6_side_by_side", "--out", str(tmp_path), "--window", "0:99",
         "--set", "scenario.duration_s=50"],
    )  # fmt: skip
    assert res.exit_code == 2 and "ends after the run" in res.output
    assert not (tmp_path / "metrics.json").exists()


def test_output_every_bounds_the_samples_of_long_runs() -> None:
    from flexfollow.cli import DEFAULT_OUTPUT_RATE_HZ, MAX_SAMPLES, output_every

    assert DEFAULT_OUTPUT_RATE_HZ == 10.0
    assert output_every(0.05, 600.0, None) == 2  # 10 Hz
    assert output_every(0.05, 600.0, 20.0) == 1 and output_every(0.05, 600.0, 1e3) == 1
    twelve_hours = 12.8 * 3600.0
    every = output_every(0.05, twelve_hours, None)
    assert round(twelve_hours / 0.05) / every <= MAX_SAMPLES
    assert output_every(0.05, twelve_hours, 10.0) == 2  # an explicit rate is kept


def test_validate_refuses_a_metrics_window_past_the_run(tmp_path: Path) -> None:
    text = shipped_scenarios()["fig6_side_by_side.toml"].read_text()
    bad = tmp_path / "late.toml"
    bad.write_text(text + "\n[metrics]\nwindow_s = [0.0, 2000.0]\n")
    res = runner.invoke(app, ["validate", str(bad)])
    assert res.exit_code == 2 and "ends after the run" in res.output
    good = tmp_path / "ok.toml"
    good.write_text(text + "\n[metrics]\nwindow_s = [60.0, 1500.0]\n")
    assert runner.invoke(app, ["validate", str(good)]).exit_code == 0


@pytest.mark.skipif(not can_fork(), reason="the split needs fork and two cores")
def test_outputs_split_between_two_processes_are_the_files_of_a_serial_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The chain: several followers, so figures and logs really are split (between
    # this process and the helper forked before the simulation, which gets the
    # result pickled); every file (CSV, MCAP, PNG) must be byte for byte what one
    # process writes alone.
    from flexfollow import cli, jobs
    from flexfollow.scenario import load

    sc = load(shipped_scenarios()["chain.toml"], ["scenario.duration_s=30"])
    cli.run_scenario(sc, tmp_path / "parallel")
    monkeypatch.setattr(cli.Helper, "start", classmethod(lambda cls, warm=(): None))
    monkeypatch.setattr(cli, "run_jobs", lambda work: jobs.run_jobs(work, parallel=False))
    cli.run_scenario(sc, tmp_path / "serial")
    written = sorted(p.name for p in (tmp_path / "serial").iterdir())
    assert sorted(p.name for p in (tmp_path / "parallel").iterdir()) == written
    assert sum(n.endswith(".png") for n in written) >= 4
    for name in written:
        if name != "metrics.json":  # holds the wall time
            same = (tmp_path / "parallel" / name).read_bytes() == (
                tmp_path / "serial" / name
            ).read_bytes()
            assert same, name


def test_shared_wall_is_fair_sharing_of_two_cores() -> None:
    from flexfollow.cli import shared_wall

    # a <= b <= c on two cores: all three at 2/3 speed until a ends (1.5 a), then c - a alone
    assert shared_wall([0.4, 0.37, 0.54]) == pytest.approx(0.54 + 0.37 / 2)
    assert shared_wall([1.0, 1.0]) == pytest.approx(1.0)
    assert shared_wall([1.0, 1.0, 1.0, 1.0]) == pytest.approx(2.0)
    assert shared_wall([3.0, 0.0]) == pytest.approx(3.0)
    assert shared_wall([]) == 0.0
    assert shared_wall([1.0, 1.0, 1.0], cores=1) == pytest.approx(3.0)


def test_the_helper_takes_the_figures_unless_the_logs_outweigh_them() -> None:
    from flexfollow.cli import _helper_share
    from flexfollow.jobs import Job

    def jobs(log_s: float) -> list[Job]:
        figs = [Job(f"{k}.png", c, lambda: None) for k, c in (("a", 0.3), ("b", 0.2), ("c", 0.2))]
        logs = [Job("timeseries.csv", log_s, lambda: None), Job("run.mcap", log_s, lambda: None)]
        return [*logs, *figs]

    assert sorted(_helper_share(jobs(0.2))) == ["a.png", "b.png", "c.png"]
    # two logs that outlast every figure: one of them goes to the helper (an even split)
    heavy = _helper_share(jobs(2.0))
    assert sum(label.endswith((".csv", ".mcap")) for label in heavy) == 1


_TRACK_PAIR = """[scenario]
name = "utc"
duration_s = 10.0

[[vehicles]]
name = "ship"
  [vehicles.behaviour]
  kind = "track"
  csv = "ship.csv"

[[vehicles]]
name = "usv"
model = "otter"
position_ned_m = [0.0, -30.0, 0.0]
  [vehicles.follow]
  leader = "ship"
  distance_m = 30.0
  bearing_deg = 270.0
"""

"""A recorded-track leader (ship.csv beside the file) and an Otter following it."""


def test_the_logs_start_at_the_file_s_instant_else_the_track_s_else_the_default(
    tmp_path: Path,
) -> None:
    from datetime import UTC, datetime

    from flexfollow.cli import DEFAULT_START_UTC, start_ns
    from flexfollow.scenario import load
    from flexfollow.scenario.building import build_world

    def ns(text: str) -> int:
        return int(datetime.fromisoformat(text).astimezone(UTC).timestamp()) * 1_000_000_000

    (tmp_path / "ship.csv").write_text(
        "utc,x,y\n2025-06-01T08:30:00Z,0,0\n2025-06-01T08:30:10Z,15,0\n2025-06-01T08:30:20Z,30,0\n"
    )
    track = _TRACK_PAIR
    (tmp_path / "track.toml").write_text(track)
    sc = load(tmp_path / "track.toml")
    assert start_ns(sc, build_world(sc)) == ns("2025-06-01T08:30:00+00:00")
    given = track.replace(
        "duration_s = 10.0", 'duration_s = 10.0\nstart_utc = "2030-02-03T04:05:06Z"'
    )
    (tmp_path / "given.toml").write_text(given)
    sc = load(tmp_path / "given.toml")
    assert start_ns(sc, build_world(sc)) == ns("2030-02-03T04:05:06+00:00")
    sc = load(shipped_scenarios()["fig5_reference_changes.toml"])
    assert start_ns(sc, build_world(sc)) == ns(DEFAULT_START_UTC.replace("Z", "+00:00"))


@pytest.mark.parametrize(
    ("first_fix", "start_utc", "duration", "says"),
    [
        # the file's start_utc: before 1970, past ROS 2's int32 seconds, or a run ending past them
        ("2025-06-01T08:30:00Z", "0001-01-01T00:00:00Z", 10.0, "scenario.start_utc"),
        ("2025-06-01T08:30:00Z", "2600-01-01T00:00:00Z", 10.0, "scenario.start_utc"),
        ("2025-06-01T08:30:00Z", "2038-01-19T03:14:00Z", 10.0, "scenario.start_utc"),
        # a recorded track's fixes out of range, or its run ending past the range
        ("1969-12-31T23:59:00Z", None, 10.0, "line 2, column 'utc'"),
        ("2038-01-19T03:14:00Z", None, 10.0, "scenario.duration_s"),
    ],
)
def test_a_run_the_logs_cannot_stamp_is_refused_by_validate_and_run_alike(
    tmp_path: Path, first_fix: str, start_utc: str | None, duration: float, says: str
) -> None:
    from datetime import datetime, timedelta

    t0 = datetime.fromisoformat(first_fix)
    fixes = [(t0 + timedelta(seconds=2 * k)).isoformat().replace("+00:00", "Z") for k in range(3)]
    (tmp_path / "ship.csv").write_text(
        "utc,x,y\n" + "".join(f"{f},{3 * k},0\n" for k, f in enumerate(fixes))
    )
    text = _TRACK_PAIR.replace("duration_s = 10.0", f"duration_s = {duration}")
    if start_utc is not None:
        text = text.replace("[scenario]", f'[scenario]\nstart_utc = "{start_utc}"')
    path = tmp_path / "pair.toml"
    path.write_text(text)
    for args in (["validate", str(path)], ["run", str(path), "--out", str(tmp_path / "out")]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, res.output
        assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
        assert says in res.output and "2038-01-19T03:14:07Z" in res.output, res.output
    assert not (tmp_path / "out").exists()
    # the edge of the range is accepted
    ok = text.replace(f"duration_s = {duration}", "duration_s = 5.0")
    if start_utc is not None or first_fix.startswith("1969"):
        return
    path.write_text(ok)
    res = runner.invoke(app, ["validate", str(path)])
    assert res.exit_code == 0, res.output


def test_variants_that_fit_one_by_one_but_not_together_are_refused_before_any_runs(
    tmp_path: Path,
) -> None:
    """The command keeps every variant's result for the overlay figures: three
    variants of about 0.8 GiB each would hold 2.4 GiB."""
    out = tmp_path / "out"
    args = ["run", "fig7_uav_avoidance", "--out", str(out), "--output-rate", "20"]
    res = runner.invoke(app, [*args, "--set", "scenario.duration_s=68000"])
    assert res.exit_code == 2, res.output
    assert "--output-rate 20: the 3 variants would record ≈ 2.4 GiB together" in res.output
    assert not out.exists()


def test_names_that_reduce_to_the_same_file_name_get_distinct_ones() -> None:
    from flexfollow.cli import _slugs

    got = _slugs(["Sec ond", "sec-ond", "第二", "二号", "run", "usv-2", "USV 2"])
    assert got == {
        "Sec ond": "sec-ond",
        "sec-ond": "sec-ond-2",
        "第二": "run",
        "二号": "run-2",
        "run": "run-3",
        "usv-2": "usv-2",
        "USV 2": "usv-2-2",
    }
    assert len(set(got.values())) == len(got)
    # a name that is itself a suffixed form keeps it, whatever the order
    assert _slugs(["USV", "usv", "usv-2"]) == {"USV": "usv", "usv": "usv-3", "usv-2": "usv-2"}
    assert _slugs(["usv-2", "USV", "usv"]) == {"usv-2": "usv-2", "USV": "usv", "usv": "usv-3"}


def test_two_followers_with_colliding_names_each_get_their_figures(tmp_path: Path) -> None:
    text = shipped_scenarios()["chain.toml"].read_text(encoding="utf-8")
    assert text.count('name = "') >= 3
    names = [line.split('"')[1] for line in text.splitlines() if line.startswith('name = "')]
    followers = names[2:4]  # the chain's first two followers
    text = text.replace(f'"{followers[0]}"', '"Sec ond"').replace(f'"{followers[1]}"', '"sec-ond"')
    path = tmp_path / "chain.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    res = runner.invoke(
        app, ["run", str(path), "--out", str(out), "--set", "scenario.duration_s=20", "--no-mcap"]
    )
    assert res.exit_code == 0, res.output
    for stem in ("summary", "error", "formation"):
        assert (out / f"{stem}_sec-ond.png").is_file()
        assert (out / f"{stem}_sec-ond-2.png").is_file()


def test_the_command_without_the_full_install_says_so_in_one_line() -> None:
    """A robot's install (``pip install --no-deps flexfollow numpy``) keeps the
    console script: it must not answer with a traceback."""
    import subprocess
    import sys

    code = "import sys; sys.modules['typer'] = None; from flexfollow._command import main; main()"
    res = subprocess.run(
        [sys.executable, "-c", code, "--help"], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 2, res.stderr
    assert "needs the full install (typer is missing)" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    # any other missing module is a bug, not an install choice: it is not hidden
    code = code.replace("'typer'", "'flexfollow.metrics'")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and "Traceback" in res.stderr


def _entry(*args: str, code: str = "", **run: Any) -> subprocess.CompletedProcess[str]:
    """The console script's entry point in a new interpreter (``code`` runs first)."""
    prog = (
        f"{code}; from flexfollow._command import main; main()"
        if code
        else ("from flexfollow._command import main; main()")
    )
    opts: dict[str, Any] = {"capture_output": True, "text": True, "timeout": 120, **run}
    return subprocess.run([sys.executable, "-c", prog, *args], **opts)


def _exits_with(status: str) -> str:
    return f"import sys, flexfollow.cli as c; c.main = lambda: sys.exit({status})"


@pytest.mark.parametrize(
    ("status", "code"), [("True", 1), ("False", 0), ("None", 0), ("3", 3), ("2**40", 0)]
)
def test_the_entry_point_exits_with_the_status_python_would(status: str, code: int) -> None:
    """bool, None and out-of-range codes mean what they mean to Python itself."""
    res = _entry(code=_exits_with(status))
    assert res.returncode == code and res.stderr == "", res.stderr


def test_the_entry_point_with_stdout_or_stderr_closed_or_full(tmp_path: Path) -> None:
    """A descriptor closed at start (``>&-``) is not an error; a flush that fails
    is Python's: status 120 and its message, the atexit functions once."""
    import os

    fig5 = str(shipped_scenarios()["fig5_reference_changes.toml"])
    for fd in (1, 2):
        res = _entry("validate", fig5, preexec_fn=lambda fd=fd: os.close(fd))
        assert res.returncode == 0, res.stderr
    marker = tmp_path / "atexit.txt"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    code = (
        f"import atexit, pathlib; p = pathlib.Path({str(marker)!r}); "
        "atexit.register(lambda: p.write_text(p.read_text() + 'x' if p.exists() else 'x')); "
        "import flexfollow.cli as c; c.main = lambda: print('y' * 100)"
    )
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here (Linux has it): the failing flush is tested there")
    with open("/dev/full", "w") as full:
        res = _entry(code=code, stdout=full, stderr=subprocess.PIPE, env=env, capture_output=False)
    assert res.returncode == 120 and "No space left on device" in res.stderr
    assert "Traceback" not in res.stderr
    assert marker.read_text() == "x"


def test_the_entry_point_leaves_with_the_command_s_status_and_everything_written(
    tmp_path: Path,
) -> None:
    """The console script skips the interpreter's teardown (``_command.leave``): the
    status, the printed lines, the files and the atexit functions must all survive."""
    marker = tmp_path / "atexit.txt"
    at_exit = (
        f"import atexit, pathlib; atexit.register(pathlib.Path({str(marker)!r}).write_text, 'ran')"
    )
    fig5 = str(shipped_scenarios()["fig5_reference_changes.toml"])
    res = _entry("validate", fig5, code=at_exit)
    assert res.returncode == 0, res.stderr
    assert "ok" in res.stdout.lower()
    assert marker.read_text() == "ran"
    res = _entry("validate", str(tmp_path / "missing.toml"))
    assert res.returncode == 2 and "no scenario file" in res.stderr
    # a run's outputs are complete when the process has gone
    out = tmp_path / "out"
    res = _entry("run", fig5, "--out", str(out), "--set", "scenario.duration_s=30")
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics and (out / "timeseries.csv").read_text().endswith("\n")
    # SystemExit with a message: printed, status 1, as Python itself does
    res = _entry(code="import sys, flexfollow.cli as c; c.main = lambda: sys.exit('bye')")
    assert res.returncode == 1 and res.stderr.strip() == "bye"


@pytest.mark.parametrize("alive", ["threading", "multiprocessing"])
def test_the_entry_point_exits_normally_while_a_thread_or_child_lives(
    alive: str, tmp_path: Path
) -> None:
    """A thread or child still running is waited for, as a normal exit does: what
    it writes after the command has ended is there once the process has gone."""
    marker = tmp_path / "late.txt"
    late = f"lambda: (time.sleep(0.5), pathlib.Path({str(marker)!r}).write_text('late'))"
    start = (
        f"threading.Thread(target={late}).start()"
        if alive == "threading"
        # the child lets go of the pipes, so only the exit can wait for it
        else "multiprocessing.get_context('fork').Process(target=lambda: (os.close(1), "
        f"os.close(2), ({late})())).start()"
    )
    code = (
        f"import {alive}, os, pathlib, time; {start}; "
        "import flexfollow.cli as c; c.main = lambda: print('done')"
    )
    res = _entry(code=code)
    assert res.returncode == 0 and res.stdout.strip() == "done", res.stderr
    assert marker.read_text() == "late"


def test_the_last_second_the_logs_can_stamp_is_accepted_and_the_next_is_not(
    tmp_path: Path,
) -> None:
    from flexfollow.scenario import ScenarioError, load

    base = shipped_scenarios()["moos_trail_turn.toml"]
    ok = ['scenario.start_utc="2038-01-19T03:13:27Z"', "scenario.duration_s=40"]  # ends 03:14:07
    load(base, ok)
    for late in ("scenario.duration_s=40.001", 'scenario.start_utc="2038-01-19T03:13:27.001Z"'):
        with pytest.raises(ScenarioError, match="2038-01-19T03:14:07Z"):
            load(base, [*ok, late])
    load(base, ['scenario.start_utc="1970-01-01T00:00:00Z"', "scenario.duration_s=40"])
    with pytest.raises(ScenarioError, match="start_utc"):
        load(base, ['scenario.start_utc="1969-12-31T23:59:59.999Z"', "scenario.duration_s=40"])
    # an offset is honoured: 05:00+02:00 is 03:00 UTC, inside; 05:14+00:00 is not
    load(base, ['scenario.start_utc="2038-01-19T05:00:00+02:00"', "scenario.duration_s=40"])


@pytest.mark.parametrize("width", [80, 120, 200])
def test_the_metrics_table_never_cuts_a_follower_s_name(width: int) -> None:
    """Regression (a new user): in an 80-column terminal, and piped, two followers
    named follower_port and follower_starboard both read "follower…"."""
    from rich.console import Console

    from flexfollow import cli

    rows = {
        "follower_port": {"follower": "follower_port", "formation_error": {"rms": 1.234}},
        "follower_starboard": {"follower": "follower_starboard", "assembly_time": 113.9},
        "note": "not a follower",
    }
    console = Console(width=width, record=True)
    console.print(cli._metrics_table("t", rows, width))
    text = console.export_text()
    assert "…" not in text
    if width < cli.WIDE_TABLE_COLUMNS:  # a row per metric: every name whole, every value there
        assert "follower_port" in text and "follower_starboard" in text
        assert all(col in text for col in cli.METRIC_COLUMNS)
    assert "1.23" in text and "113.9" in text
    assert all(len(line) <= width for line in text.splitlines())


def test_an_output_rate_that_keeps_a_handful_of_samples_is_refused(tmp_path: Path) -> None:
    """Regression (a new user): --output-rate 0.0001 kept 2 samples, and the metrics
    came out of one (window [0, 0])."""
    out = tmp_path / "out"
    args = ["run", "fig5_reference_changes", "--out", str(out), "--output-rate", "0.0001"]
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert "--output-rate 0.0001: keeps 2 samples of the" in res.output
    assert "give at least" in res.output and not out.exists()


@pytest.mark.parametrize(("duration", "step"), [(3.5, 0.1), (5.1, 0.1), (1.0, 0.1), (600.0, 0.05)])
def test_the_lowest_output_rate_suggested_is_accepted(duration: float, step: float) -> None:
    """The rate the refusal suggests keeps enough samples (20/D rounded to three
    digits did not, e.g. 5.71 Hz for 3.5 s kept 19), and a run shorter than 20
    steps is checked against the samples it has."""
    import re

    from flexfollow import cli
    from flexfollow.scenario import loads

    path = shipped_scenarios()["fig5_reference_changes.toml"]
    sets = [f"scenario.duration_s={duration}", f"scenario.step_s={step}"]
    sc = loads(path.read_text(encoding="utf-8"), overrides=sets)
    with pytest.raises(ValueError, match="give at least") as info:
        cli._check_rate(sc, 1e-6)
    rate = float(re.search(r"give at least ([0-9.e+-]+) Hz", str(info.value)).group(1))
    cli._check_rate(sc, rate)  # accepted
    cli._check_rate(sc, None)  # the default always is
