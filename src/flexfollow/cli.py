"""The ``flexfollow`` command line: run, validate and demo scenario files.

``flexfollow run SCENARIO --out DIR`` writes into DIR (one sub-folder per
variant when the file has several):

* ``timeseries.csv`` — one row per step and vehicle, with guidance internals;
* ``tow.csv`` — tension and stretch per tow, when the scenario has one;
* ``metrics.json`` — every metric of every follower (docs/metrics.md);
* ``*.png`` — the figures (docs/paper-reproduction.md shows them);
* ``run.mcap`` — ``nav_msgs/msg/Odometry`` and ``geometry_msgs/msg/TwistStamped``
  per vehicle, for Foxglove and ``ros2 bag``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from flexfollow import __version__, logs, metrics, plots
from flexfollow.scenario import Scenario, ScenarioError, build_world, load
from flexfollow.sim.world import SimResult, SimulationError

app = typer.Typer(
    name="flexfollow",
    help="Leader-follower formation guidance: run scenarios, get figures, metrics and logs.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(width=None if Console().is_terminal else 120)
err_console = Console(stderr=True)

DEMO_SCENARIO = "fig5_reference_changes.toml"
"""The scenario ``flexfollow demo`` runs (the paper's Fig. 5)."""

MCAP_RATE_HZ = 10.0
"""Rate of the MCAP log (the simulator steps faster; 10 Hz plays smoothly)."""


def shipped_scenarios() -> dict[str, Path]:
    """The scenario files shipped with flexfollow, by file name."""
    folder = resources.files("flexfollow") / "scenarios"
    return {
        p.name: Path(str(p)) for p in sorted(folder.iterdir(), key=lambda q: q.name)
        if p.name.endswith(".toml")
    }  # fmt: skip


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "run"


def _error(exc: Exception) -> None:
    """Print an error to stderr as written: no markup, no wrapping inside a key path."""
    err_console.print("[bold red]error:[/]", end=" ")
    err_console.print(str(exc), markup=False, highlight=False, soft_wrap=True)


@contextmanager
def _atomic_folder(out: Path) -> Iterator[Path]:
    """A temporary folder next to ``out`` that becomes ``out`` only when the
    block succeeds: a failed run leaves no half-written output."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # as mkdir would make it, not mkdtemp's 0700
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = tmp.with_suffix(".old")
        out.rename(old)
        tmp.rename(out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(out)


def _load_or_exit(path: Path, overrides: list[str], seed: int | None) -> Scenario:
    try:
        return load(path, overrides, seed=seed)
    except ScenarioError as exc:
        _error(exc)
        raise typer.Exit(code=2) from None


def _run_with_progress(scenario: Scenario, label: str) -> tuple[SimResult, float]:
    """Run one world; a progress bar appears once the run has taken over a second."""
    world = build_world(scenario)
    start = time.perf_counter()
    progress: Progress | None = None
    task = None

    def tick(fraction: float) -> None:
        nonlocal progress, task
        if progress is None and time.perf_counter() - start > 1.0:
            progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeRemainingColumn(),
                console=err_console,
                transient=True,
            )
            progress.start()
            task = progress.add_task(label, total=1.0)
        if progress is not None and task is not None:
            progress.update(task, completed=fraction)

    try:
        result = world.run(scenario.scenario.duration_s, progress=tick)
    finally:
        if progress is not None:
            progress.stop()
    return result, time.perf_counter() - start


def _follower_metrics(scenario: Scenario, result: SimResult) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, leader, u_max in scenario.followers():
        m = metrics.summarize(result, name, leader=leader, u_max=u_max)
        out[name] = m.to_dict()
    out["separation"] = metrics.separation(result).to_dict()
    return out


def _figures(scenario: Scenario, result: SimResult, out: Path) -> list[Path]:
    written = []
    events = scenario.leader_events(result)
    for name, leader, _ in scenario.followers():
        written.append(
            plots.save(
                plots.plot_summary(
                    result, name, leader, events=events.get(leader, ()),
                    title=f"{scenario.scenario.name}: {name} following {leader}",
                ),
                out / f"summary_{_slug(name)}.png",
            )
        )  # fmt: skip
        written.append(plots.save(plots.plot_error(result, name), out / f"error_{_slug(name)}.png"))
    if len(result.names) > 2:
        written.append(plots.save(plots.plot_tracks(result), out / "tracks.png"))
    if result.tows:
        written.append(plots.save(plots.plot_tow(result), out / "tow.png"))
    return written


def _metrics_table(title: str, rows: dict[str, Any]) -> Table:
    table = Table(title=title, title_justify="left")
    for col in ("follower", "assembly [s]", "ratio", "|l| RMS [m]", "|l| max [m]",
                "dist RMS [m]", "bearing RMS [°]", "min dist [m]"):  # fmt: skip
        table.add_column(col, justify="right" if col != "follower" else "left")

    def fmt(value: Any, digits: int = 2) -> str:
        return "—" if value is None else f"{value:.{digits}f}"

    def get(m: dict[str, Any], *path: str) -> Any:
        for key in path:
            if not isinstance(m, dict) or m.get(key) is None:
                return None
            m = m[key]
        return m

    for name, m in rows.items():
        if not isinstance(m, dict) or "follower" not in m:
            continue
        table.add_row(
            name,
            fmt(get(m, "assembly_time"), 1),
            fmt(get(m, "assembly_ratio")),
            fmt(get(m, "formation_error", "rms")),
            fmt(get(m, "formation_error", "max_abs")),
            fmt(get(m, "distance_error", "rms")),
            fmt(get(m, "bearing_error", "rms"), 1),
            fmt(get(m, "leader_distance", "distance")),
        )
    return table


def run_scenario(scenario: Scenario, out: Path, *, mcap: bool = True) -> dict[str, Any]:
    """Run every variant of ``scenario`` into ``out``; returns the metrics written."""
    out.mkdir(parents=True, exist_ok=True)
    names = scenario.variant_names()
    all_metrics: dict[str, Any] = {}
    results: dict[str, SimResult] = {}
    for variant in names:
        sc = scenario.variant(variant)
        folder = out if len(names) == 1 else out / _slug(variant)
        folder.mkdir(parents=True, exist_ok=True)
        result, wall = _run_with_progress(sc, f"{sc.scenario.name} [{variant}]")
        results[variant] = result
        logs.write_csv(result, folder / "timeseries.csv")
        if result.tows:
            logs.write_tow_csv(result, folder / "tow.csv")
        if mcap:
            every = max(1, round(1.0 / (MCAP_RATE_HZ * result.dt)))
            logs.write_mcap(result, folder / "run.mcap", every_n=every)
        figs = _figures(sc, result, folder)
        m = _follower_metrics(sc, result)
        m["wall_time_s"] = round(wall, 3)
        m["real_time_factor"] = round(sc.scenario.duration_s / wall, 1) if wall > 0 else None
        all_metrics[variant] = m
        console.print(_metrics_table(f"{sc.scenario.name} — {variant}", m))
        console.print(
            f"  {len(figs)} figures, time series and log in [bold]{folder}[/] "
            f"({sc.scenario.duration_s:.0f} s simulated in {wall:.1f} s)"
        )
    if len(names) > 1:
        for name, leader, _ in scenario.followers():
            fig = plots.plot_variants(results, name, leader, title=scenario.scenario.name)
            plots.save(fig, out / f"variants_{_slug(name)}.png")
            fig = plots.plot_side_by_side(results, name, leader, title=scenario.scenario.name)
            plots.save(fig, out / f"side_by_side_{_slug(name)}.png")
    document = {
        "scenario": scenario.scenario.name,
        "seed": scenario.scenario.seed,
        "flexfollow": __version__,
        "variants": all_metrics,
    }
    (out / "metrics.json").write_text(json.dumps(document, indent=2, allow_nan=False) + "\n")
    return document


SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a value: key.path=value (TOML syntax). Repeatable."),
]


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML), or a shipped name.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("out"),
    seed: Annotated[int | None, typer.Option(help="Seed (overrides the file's).")] = None,
    set_: SetOption = None,
    no_mcap: Annotated[bool, typer.Option("--no-mcap", help="Skip the MCAP log.")] = False,
) -> None:
    """Run a scenario: time series, metrics, figures and an MCAP log into OUT."""
    path = _resolve(scenario)
    sc = _load_or_exit(path, set_ or [], seed)
    try:
        with _atomic_folder(out) as folder:
            run_scenario(sc, folder, mcap=not no_mcap)
    except (ScenarioError, SimulationError) as exc:
        _error(exc)
        raise typer.Exit(code=2) from None


@app.command()
def validate(
    scenario: Annotated[Path, typer.Argument(help="Scenario file (TOML), or a shipped name.")],
    set_: SetOption = None,
) -> None:
    """Check a scenario file (and its variants) without running it."""
    path = _resolve(scenario)
    sc = _load_or_exit(path, set_ or [], None)
    try:
        for variant in sc.variant_names():
            build_world(sc.variant(variant))
    except ScenarioError as exc:
        _error(exc)
        raise typer.Exit(code=2) from None
    n = len(sc.variant_names())
    console.print(f"[green]ok[/] {path}: {sc.scenario.name}, {n} run{'s' if n > 1 else ''}")


@app.command()
def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("out"),
) -> None:
    """Run the paper's Fig. 5 scenario (stepwise reference changes) into OUT."""
    path = shipped_scenarios()[DEMO_SCENARIO]
    sc = _load_or_exit(path, [], None)
    run_scenario(sc, out)
    console.print(f"\nFigures: [bold]{out}/summary_follower.png[/] and the other PNGs in {out}/")


@app.command()
def bench(
    quick: Annotated[bool, typer.Option("--quick", help="The CI subset (< 2 min).")] = False,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Folder (docs to regenerate docs/benchmark.md).")
    ] = Path("out/bench"),
    budget: Annotated[
        int | None, typer.Option(help="Tuning evaluations per parameter (default 8; quick 2).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the tuning.")] = 0,
    processes: Annotated[
        int | None, typer.Option(help="Worker processes (default: cores).")
    ] = None,
) -> None:
    """Run the formation benchmark: every controller, tuned the same way, on every situation."""
    from flexfollow.bench import suite
    from flexfollow.bench.runner import ProgressPrinter

    start = time.perf_counter()
    progress = ProgressPrinter()
    try:
        result = suite.run_suite(quick=quick, budget_per_parameter=budget, seed=seed,
                                 processes=processes, progress=progress)  # fmt: skip
    finally:
        progress.close()
    written = suite.write(result, out)
    failed = [o for o in result["outcomes"] if o["error"] is not None]
    console.print(
        f"{result['runs']['total']} simulations in {time.perf_counter() - start:.0f} s; wrote "
        + ", ".join(str(p) for p in written)
    )
    if failed:
        err_console.print(f"[bold red]{len(failed)} runs failed[/]: " + failed[0]["error"])
        raise typer.Exit(code=1)


@app.command()
def tune(
    scenario: Annotated[Path, typer.Argument(help="Scenario file with one follower.")],
    set_: SetOption = None,
    seeds: Annotated[int, typer.Option(min=1, help="Tuning runs per candidate.")] = 3,
    budget: Annotated[int, typer.Option(min=1, help="Evaluations per parameter.")] = 8,
    processes: Annotated[
        int | None, typer.Option(help="Worker processes (default: cores).")
    ] = None,
) -> None:
    """Tune the follower's controller for this scenario (CMA-ES, the benchmark's tuner)."""
    from flexfollow.bench import tune as tuning

    tuning.command(_resolve(scenario), set_ or [], seeds=seeds, budget=budget,
                   processes=processes, console=console, err_console=err_console)  # fmt: skip


@app.command("list")
def list_scenarios() -> None:
    """List the scenario files shipped with flexfollow."""
    for name, path in shipped_scenarios().items():
        try:
            sc = load(path)
            console.print(f"[bold]{name}[/]  {sc.scenario.description}")
        except ScenarioError as exc:  # a shipped file must load; say so loudly
            err_console.print(f"[red]{name}: {exc}[/]")


@app.callback(invoke_without_command=True)
def _main(
    version: Annotated[bool, typer.Option("--version", help="Print the version.")] = False,
) -> None:
    if version:
        console.print(f"flexfollow {__version__}")
        raise typer.Exit()


def _resolve(scenario: Path) -> Path:
    if scenario.exists():
        return scenario
    shipped = shipped_scenarios()
    name = scenario.name if scenario.name.endswith(".toml") else scenario.name + ".toml"
    if name in shipped:
        return shipped[name]
    err_console.print(
        f"[bold red]error:[/] no scenario file {str(scenario)!r}; shipped ones: "
        + ", ".join(shipped)
    )
    raise typer.Exit(code=2)


def _register_runtime() -> None:
    """The runtime's commands (follow, sim-vehicle, publish-leader): flexfollow.runtime.cli."""
    from flexfollow.runtime.cli import register

    register(app)


_register_runtime()


def main() -> None:
    app()
