"""The ``flexfollow`` command line: run, validate and demo scenario files.

``flexfollow run SCENARIO --out DIR`` writes into DIR (one sub-folder per
variant when the file has several):

* ``timeseries.csv`` — one row per sample and vehicle, with guidance internals;
* ``tow.csv`` — tension and stretch per tow, when the scenario has one;
* ``metrics.json`` — every metric of every follower (docs/metrics.md);
* ``*.png`` — the figures (docs/outputs.md lists each one);
* ``run.mcap`` — ``nav_msgs/msg/Odometry`` and ``geometry_msgs/msg/TwistStamped``
  per vehicle, for Foxglove and ``ros2 bag``.

Samples are kept at the output rate (``--output-rate``, default
:data:`DEFAULT_OUTPUT_RATE_HZ`, lowered for very long runs so that at most
:data:`MAX_SAMPLES` are kept per vehicle); the simulation always steps at
``step_s``. docs/outputs.md describes every file.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from functools import partial
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from flexfollow import __version__, compiled, defaults, metrics
from flexfollow.jobs import Helper, Job, run_jobs, split
from flexfollow.scenario import Scenario, ScenarioError, build_world, load
from flexfollow.scenario.stability import (
    DEFAULT_OUTPUT_RATE_HZ,
    MAX_SAMPLES,
    MEMORY_LIMIT_BYTES,
    kept_samples,
    memory_problem,
    output_every,
    run_bytes,
)
from flexfollow.sim.leaders import RecordedTrack
from flexfollow.sim.world import SimResult, SimulationError, World

if TYPE_CHECKING:
    from matplotlib.figure import Figure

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


DEFAULT_START_UTC = "2024-01-01T00:00:00Z"
"""The instant of t = 0 in the logs when neither ``[scenario] start_utc`` nor
a recorded track (``utc`` column) gives one."""

PROGRESS_EVERY_S = 10.0
"""Seconds between plain progress lines when stderr is not a terminal."""


def shipped_scenarios() -> dict[str, Path]:
    """The scenario files shipped with flexfollow, by file name."""
    folder = resources.files("flexfollow") / "scenarios"
    return {
        p.name: Path(str(p)) for p in sorted(folder.iterdir(), key=lambda q: q.name)
        if p.name.endswith(".toml")
    }  # fmt: skip


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "run"


def _slugs(names: Sequence[str]) -> dict[str, str]:
    """Each name → a distinct file-name part (:func:`_slug`): the first of the
    names that reduce to the same one ("Sec ond", "sec-ond"; any two without a
    Latin letter or digit) keeps it, the others get -2, -3, … in their order,
    skipping every part another name has of itself (a follower named "usv-2"
    keeps "usv-2"), so that no output overwrites another's."""
    plain = [_slug(name) for name in names]
    taken = set(plain)
    out: dict[str, str] = {}
    used: set[str] = set()
    for name, base in zip(names, plain, strict=True):
        slug, k = base, 1
        while slug in used:
            k += 1
            while f"{base}-{k}" in taken:
                k += 1
            slug = f"{base}-{k}"
        used.add(slug)
        taken.add(slug)
        out[name] = slug
    return out


def print_error(exc: Exception | str, to: Console | None = None) -> None:
    """Print an error to stderr (or ``to``) as written: no markup (a key path's
    ``[follower]`` is text, not a style), no wrapping inside a key path."""
    out = err_console if to is None else to
    out.print("[bold red]error:[/]", end=" ")
    out.print(str(exc), markup=False, highlight=False, soft_wrap=True)


MANIFEST = ".flexfollow-run"
"""The file in an output folder that lists what the run wrote there (one name a
line): the next run into the folder replaces exactly those (docs/outputs.md)."""


def _listed(folder: Path) -> list[str]:
    """The names a previous run's :data:`MANIFEST` in ``folder`` lists ([] without one)."""
    try:
        text = (folder / MANIFEST).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return []
    names = [n for n in text.splitlines() if n and not n.startswith("#")]
    return [n for n in names if "/" not in n and n not in (".", "..", MANIFEST)]


def _manifest(names: list[str]) -> str:
    return "# written by flexfollow run: the next run into this folder replaces these\n" + "".join(
        f"{n}\n" for n in names
    )


@contextmanager
def _signals_as_exit() -> Iterator[None]:
    """SIGTERM and SIGHUP (``kill``, ``timeout``, a closed terminal) end the
    command as Ctrl-C does, through the cleanup of the block, with exit status
    128 + the signal. A signal the command was started to ignore (``nohup``
    ignores SIGHUP) stays ignored, and one with a handler Python did not set is
    left alone. A process forked inside the block inherits the handler and
    ends at once (``os._exit``), never running this process's cleanup. Only in
    the main thread, where Python lets a handler be set."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    owner = os.getpid()

    def stop(signum: int, frame: object) -> None:
        if os.getpid() != owner:
            os._exit(128 + signum)
        raise SystemExit(128 + signum)

    wanted = [signal.SIGTERM] + ([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])
    old = {}
    for s in wanted:
        before = signal.getsignal(s)
        if before is signal.SIG_DFL or callable(before):  # not SIG_IGN, not a C handler
            old[s] = before
            signal.signal(s, stop)
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextmanager
def _atomic_folder(out: Path) -> Iterator[Path]:
    """A temporary folder whose contents go into ``out`` only when the block
    succeeds: a failed or interrupted run (an exception, Ctrl-C, SIGTERM or
    SIGHUP) leaves no half-written output.

    What a previous run wrote into ``out`` (its :data:`MANIFEST`) is replaced, so
    nothing of it is left stale; a file of the same name as a new output is
    overwritten; everything else there is kept (another command's folder, such as
    the benchmark's ``out/bench``, or the user's files). When ``out`` exists the
    temporary folders are made inside it (one filesystem, whatever is mounted
    where).

    Raises:
        FileExistsError: ``out`` exists and is not a folder (before the block
            runs), or a new output's name is a folder there that no run wrote
            (after it: the outputs are then left in the temporary folder, named).
        OSError: moving the outputs failed (the message says where they are).
    """
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out}: exists and is not a folder")
    real = out.resolve()
    existed = real.is_dir()
    try:
        if existed:
            tmp = Path(tempfile.mkdtemp(prefix=".flexfollow-partial-", dir=real))
        else:
            real.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(
                tempfile.mkdtemp(prefix=f".{real.name}.", suffix=".partial", dir=real.parent)
            )
    except OSError as exc:  # name the folder asked for, not the temporary one
        where = real if existed else real.parent
        raise OSError(f"--out {out}: cannot write in {where} ({exc.strerror or exc})") from None
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # as mkdir would make it, not mkdtemp's 0700
    try:
        with _signals_as_exit():  # a `kill` cleans up as Ctrl-C does
            yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    new = sorted(p.name for p in tmp.iterdir())
    if not existed:
        (tmp / MANIFEST).write_text(_manifest(new), encoding="utf-8")
        tmp.rename(real)
        return
    old = set(_listed(real))
    for name in new:
        there = real / name
        if there.is_dir() and not there.is_symlink() and name not in old:
            raise FileExistsError(
                f"--out {out}: {name}/ is there and was not written by a run; "
                f"the outputs are in {tmp}"
            )
    trash = Path(tempfile.mkdtemp(prefix=".flexfollow-old-", dir=real))
    try:
        for name in sorted(old | set(new)):
            there = real / name
            if there.exists() or there.is_symlink():
                os.replace(there, trash / name)
        for name in new:
            os.replace(tmp / name, real / name)
    except OSError as exc:
        raise OSError(
            f"--out {out}: moving the outputs failed ({exc}); the new ones are in {tmp}, "
            f"the previous ones in {trash}"
        ) from None
    (real / MANIFEST).write_text(_manifest(new), encoding="utf-8")
    tmp.rmdir()
    shutil.rmtree(trash, ignore_errors=True)


def _load_or_exit(path: Path, overrides: list[str], seed: int | None) -> Scenario:
    try:
        return load(path, overrides, seed=seed)
    except ScenarioError as exc:
        print_error(exc)
        raise typer.Exit(code=2) from None


def start_ns(scenario: Scenario, world: World) -> int:
    """The UTC instant of t = 0 [ns since the Unix epoch]: ``[scenario]
    start_utc``, else the first recorded track's first fix (``utc`` column),
    else :data:`DEFAULT_START_UTC`."""
    text = scenario.scenario.start_utc
    if text is None:
        for body in world.bodies:
            track = body.trajectory
            if isinstance(track, RecordedTrack) and track.start_utc is not None:
                end_s = track.start_utc / 1e9 + scenario.scenario.duration_s
                if end_s > defaults.LOG_END_S:  # the schema checks start_utc + duration_s
                    variant = scenario.variant_name
                    raise ScenarioError(
                        str(scenario.source or "<string>"),
                        context=None if variant == "base" else f"variant {variant!r}",
                        problems=[
                            (
                                "scenario.duration_s",
                                f"the run from vehicle {body.name!r}'s first track fix would "
                                f"end after {defaults.LOG_END_UTC} (the logs' ROS 2 stamps "
                                f"count int32 seconds since 1970), got "
                                f"{scenario.scenario.duration_s:g}",
                            )
                        ],
                    )
                return track.start_utc
        text = DEFAULT_START_UTC
    return defaults.utc_ns(text)


def _run_with_progress(
    scenario: Scenario, label: str, rate_hz: float | None
) -> tuple[SimResult, float, int]:
    """Run one world; (result, wall time, start instant [ns]).

    On a terminal a progress bar appears once the run has taken over a
    second; otherwise (output piped or logged) plain lines go to stderr
    every :data:`PROGRESS_EVERY_S` seconds.
    """
    world = build_world(scenario)
    t0_ns = start_ns(scenario, world)
    every = output_every(scenario.scenario.step_s, scenario.scenario.duration_s, rate_hz)
    start = time.perf_counter()
    progress: Progress | None = None
    task = None
    last_line = start
    last_fraction = 0.0
    duration = scenario.scenario.duration_s
    terminal = err_console.is_terminal

    def tick(fraction: float) -> None:
        nonlocal progress, task, last_line, last_fraction
        now = time.perf_counter()
        if not terminal:
            due = now - last_line >= PROGRESS_EVERY_S or (fraction >= 1.0 and now - start > 1.0)
            if due and fraction > last_fraction:
                last_line, last_fraction = now, fraction
                left = (now - start) * (1.0 - fraction) / fraction if fraction > 0 else math.nan
                print(
                    f"{label}: {100 * fraction:3.0f}% ({fraction * duration:.0f}/{duration:.0f} s"
                    f" simulated in {now - start:.0f} s, ~{left:.0f} s left)",
                    file=sys.stderr,
                    flush=True,
                )
            return
        if progress is None and now - start > 1.0:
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
        result = world.run(duration, progress=tick, output_every=every)
    finally:
        if progress is not None:
            progress.stop()
    return result, time.perf_counter() - start, t0_ns


def evaluation_window(
    scenario: Scenario, window: tuple[float, float] | None
) -> tuple[float, float] | None:
    """The metrics window: the command line's, else ``[metrics] window_s``, else None
    (each follower's default, docs/metrics.md)."""
    if window is None and scenario.metrics is not None and scenario.metrics.window_s is not None:
        window = (float(scenario.metrics.window_s[0]), float(scenario.metrics.window_s[1]))
    if window is not None and window[1] > scenario.scenario.duration_s:
        raise ValueError(
            f"metrics window [{window[0]:g}, {window[1]:g}] s ends after the run "
            f"(scenario.duration_s = {scenario.scenario.duration_s:g})"
        )
    return window


def _follower_metrics(
    scenario: Scenario, result: SimResult, window: tuple[float, float] | None
) -> dict[str, Any]:
    out: dict[str, Any] = {}
    eps = scenario.metrics.tolerance_m if scenario.metrics is not None else None
    ends = []
    for name, leader, u_max in scenario.followers():
        m = metrics.summarize(result, name, leader=leader, u_max=u_max, eps=eps, window=window)
        out[name] = m.to_dict()
        ends.append(m.window)
    # Separation over the span the followers were judged on.
    span = window or (ends and (min(w[0] for w in ends), max(w[1] for w in ends))) or None
    out["separation"] = metrics.separation(result, window=span).to_dict()
    return out


FIGURE_COST_S = {"summary": 0.27, "error": 0.15, "formation": 0.21, "tracks": 0.2, "tow": 0.2}
"""Drawing time of each figure [s], measured on a 10-minute Otter pair on the 2-core
reference machine (:mod:`flexfollow.jobs` splits the work by these estimates)."""
LOG_COST_S = {"timeseries.csv": 8e-6, "tow.csv": 8e-6, "run.mcap": 4e-6}
"""Writing time per recorded sample and vehicle of each log [s] (measured as above)."""


def _figure_jobs(
    scenario: Scenario, result: SimResult, out: Path, measured: dict[str, Any]
) -> list[Job]:
    """Every PNG of one run as a job (docs/outputs.md lists them)."""
    jobs: list[Job] = []
    events = scenario.leader_events(result)
    name_ = scenario.scenario.name
    eps = scenario.metrics.tolerance_m if scenario.metrics is not None else None

    def job(path: Path, draw: Callable[[], Figure]) -> None:
        cost = FIGURE_COST_S[path.stem.split("_")[0]]
        jobs.append(Job(path.name, cost, partial(_draw, draw, path)))

    slugs = _slugs([name for name, _, _ in scenario.followers()])
    for name, leader, _ in scenario.followers():
        slug = slugs[name]
        win = measured.get(name, {}).get("window")
        job(out / f"summary_{slug}.png", partial(
            _plot, "plot_summary", result, name, leader, events=events.get(leader, ()),
            title=f"{name_}: {name} following {leader}",
        ))  # fmt: skip
        job(out / f"error_{slug}.png", partial(
            _plot, "plot_error", result, name, leader=leader, eps=eps,
            title=f"{name_}: {name} formation error",
        ))  # fmt: skip
        job(out / f"formation_{slug}.png", partial(
            _plot, "plot_formation_view", result, name, leader, eps=eps,
            window=tuple(win) if win else None, title=f"{name_}: {name} in {leader}'s frame",
        ))  # fmt: skip
    if len(result.names) > 2:
        job(out / "tracks.png", partial(_plot, "plot_tracks", result, title=f"{name_}: tracks"))
    if result.tows:
        job(out / "tow.png", partial(
            _plot, "plot_tow", result, title=f"{name_}: tow tension and stretch"
        ))  # fmt: skip
    return jobs


def _lazy(module: str, name: str, *args: Any, **kwargs: Any) -> Any:
    """``flexfollow.<module>.<name>(*args, **kwargs)``, importing the module only when
    the job runs: the plotting library (half a second) and the MCAP writer are not
    loaded for ``--help`` or ``validate``, and are loaded in the output helper while
    the simulation runs."""
    return getattr(importlib.import_module(f"flexfollow.{module}"), name)(*args, **kwargs)


def _plot(name: str, *args: Any, **kwargs: Any) -> Figure:
    """A figure of :mod:`flexfollow.plots` (:func:`_lazy`)."""
    figure: Figure = _lazy("plots", name, *args, **kwargs)
    return figure


def _draw(draw: Callable[[], Figure], path: Path) -> Path:
    from flexfollow import plots

    return plots.save(draw(), path)


def _log_jobs(result: SimResult, folder: Path, mcap: bool, t0_ns: int) -> list[Job]:
    """The CSV time series (and the tow's) and the MCAP log of one run as jobs."""
    samples = result.time.size * len(result.names)
    cost = {name: per * samples for name, per in LOG_COST_S.items()}
    jobs = [
        Job("timeseries.csv", cost["timeseries.csv"],
            partial(_lazy, "logs", "write_csv", result, folder / "timeseries.csv")),
    ]  # fmt: skip
    if result.tows:
        write = partial(_lazy, "logs", "write_tow_csv", result, folder / "tow.csv")
        jobs.append(Job("tow.csv", cost["tow.csv"], write))
    if mcap:
        every = max(1, round(1.0 / (MCAP_RATE_HZ * result.sample_dt)))
        jobs.append(Job("run.mcap", cost["run.mcap"], partial(
            _lazy, "logs", "write_mcap", result, folder / "run.mcap", every_n=every, start_ns=t0_ns
        )))  # fmt: skip
    return jobs


METRIC_COLUMNS = ("parts", "assembly [s]", "in formation [%]", "RMS [m]", "p95 [m]",
                  "vertical RMS [m]", "dist RMS [m]", "bearing RMS [°]", "min dist [m]",
                  "ratio")  # fmt: skip
"""The run's summary per follower, as the table prints it (docs/metrics.md)."""

WIDE_TABLE_COLUMNS = 110
"""Console width [characters] from which the summary has a row per follower;
narrower, a row per metric (nothing is cut to "…")."""


def _metric_cells(m: dict[str, Any]) -> list[str]:
    """The cells of :data:`METRIC_COLUMNS` for one follower's metrics."""

    def fmt(value: Any, digits: int = 2) -> str:
        return "—" if value is None else f"{value:.{digits}f}"

    def get(*path: str) -> Any:
        node: Any = m
        for key in path:
            if not isinstance(node, dict) or node.get(key) is None:
                return None
            node = node[key]
        return node

    vertical = fmt(get("vertical_error", "rms"))
    return [
        "xyz" if m.get("vertical_counts") else "xy",
        fmt(get("assembly_time"), 1),
        fmt(get("time_in_formation"), 1),
        fmt(get("formation_error", "rms")),
        fmt(get("formation_error", "p95")),
        vertical if m.get("vertical_counts") else f"({vertical})",
        fmt(get("distance_error", "rms")),
        fmt(get("bearing_error", "rms"), 1),
        fmt(get("leader_distance", "distance")),
        fmt(get("assembly_ratio")),
    ]


def _metrics_table(title: str, rows: dict[str, Any], width: int = WIDE_TABLE_COLUMNS) -> Table:
    """The summary table: a row per follower on a console ``width`` wide enough
    (:data:`WIDE_TABLE_COLUMNS`), else a row per metric and a column per follower.
    Header words fold rather than being cut to "…", so two followers' names stay apart."""
    table = Table(title=title, title_justify="left")
    followers = {n: m for n, m in rows.items() if isinstance(m, dict) and "follower" in m}
    cells = {n: _metric_cells(m) for n, m in followers.items()}
    # escaped: "[s]" and "[m]" are markup to rich (strike-through), and vanished
    # a number is never folded: its column is at least as wide as its longest value
    if width >= WIDE_TABLE_COLUMNS:
        table.add_column("follower", justify="left", overflow="fold")
        for i, col in enumerate(METRIC_COLUMNS):
            widest = max((len(row[i]) for row in cells.values()), default=1)
            table.add_column(escape(col), justify="right", overflow="fold", min_width=widest)
        for name, row in cells.items():
            table.add_row(escape(name), *row)
        return table
    table.add_column("", justify="left", overflow="fold")
    for name, row in cells.items():
        widest = max(map(len, row), default=1)
        table.add_column(escape(name), justify="right", overflow="fold", min_width=widest)
    for i, col in enumerate(METRIC_COLUMNS):
        table.add_row(escape(col), *(row[i] for row in cells.values()))
    return table


def run_scenario(
    scenario: Scenario,
    out: Path,
    *,
    mcap: bool = True,
    output_rate_hz: float | None = None,
    window: tuple[float, float] | None = None,
    shown_as: Path | None = None,
) -> dict[str, Any]:
    """Run every variant of ``scenario`` into ``out``; returns the metrics written.

    ``output_rate_hz``: samples kept per second (default: :func:`output_every`);
    ``window``: the metrics' evaluation window [s] (default: ``[metrics]
    window_s``, else each follower's default); ``shown_as``: the folder the
    messages name instead of ``out`` (where ``out`` is a temporary folder that
    becomes it, :func:`_atomic_folder`).
    """
    out.mkdir(parents=True, exist_ok=True)
    # forked before the simulation: it imports the plotting library meanwhile
    helper = Helper.start(["flexfollow.plots", "flexfollow.logs"])
    try:
        return _run_variants(scenario, out, helper, mcap, output_rate_hz, window, shown_as)
    finally:
        if helper is not None:
            helper.close()


def _output_jobs(
    scenario: Scenario,
    result: SimResult,
    folder: Path,
    measured: dict[str, Any],
    mcap: bool,
    t0_ns: int,
) -> list[Job]:
    """Every output of one run: its logs, then its figures (a job factory of
    :class:`~flexfollow.jobs.Helper`, which builds the same list in the helper)."""
    return _log_jobs(result, folder, mcap, t0_ns) + _figure_jobs(scenario, result, folder, measured)


PLOTS_IMPORT_S = 0.5
"""Importing the plotting library [s] on the reference machine: what drawing a
first figure costs this process beyond the drawing (the helper has it already)."""


def _helper_share(work: list[Job]) -> list[str]:
    """The labels the warm helper takes (it splits them with a fork of itself,
    :class:`~flexfollow.jobs.Helper`): every figure, or an even split of every
    job when this process, paying :data:`PLOTS_IMPORT_S` for its first figure,
    still finishes sooner that way (a run whose logs outweigh its figures).
    Each way is timed by :func:`shared_wall` on two cores."""
    figures = [j for j in work if j.label.endswith(".png")]
    rest = [j for j in work if not j.label.endswith(".png")]
    mine, theirs = split(work)
    cold = PLOTS_IMPORT_S if "flexfollow.plots" not in sys.modules else 0.0
    here = sum(j.cost for j in mine) + (cold if any(j.label.endswith(".png") for j in mine) else 0)
    all_there = shared_wall([sum(j.cost for j in rest), *_halves(figures)])
    even = shared_wall([here, *_halves(theirs)])
    if all_there <= even:
        return [j.label for j in figures]
    return [j.label for j in theirs]


def _halves(jobs: list[Job]) -> list[float]:
    """The helper's two shares of ``jobs`` (it and its fork, :func:`split`)."""
    return [sum(j.cost for j in share) for share in split(jobs) if share]


def shared_wall(loads: list[float], cores: int = 2) -> float:
    """Wall time [s] of processes with CPU ``loads`` [s] started together on
    ``cores`` cores shared fairly (each runs at min(1, cores / n) of a core while n
    run): e.g. loads a ≤ b ≤ c on two cores end after c + a / 2."""
    left = sorted(x for x in loads if x > 0.0)
    t = 0.0
    while left:
        speed = min(1.0, cores / len(left))
        t += left[0] / speed
        done = left[0]
        left = [x - done for x in left[1:] if x - done > 0.0]
    return t


def _run_variants(
    scenario: Scenario,
    out: Path,
    helper: Helper | None,
    mcap: bool,
    output_rate_hz: float | None,
    window: tuple[float, float] | None,
    shown_as: Path | None = None,
) -> dict[str, Any]:
    names = scenario.variant_names()
    shown = out if shown_as is None else shown_as
    all_metrics: dict[str, Any] = {}
    results: dict[str, SimResult] = {}
    folders = _slugs(names)
    for variant in names:
        sc = scenario.variant(variant)
        folder = out if len(names) == 1 else out / folders[variant]
        folder.mkdir(parents=True, exist_ok=True)
        win = evaluation_window(sc, window)
        result, wall, t0_ns = _run_with_progress(
            sc, f"{sc.scenario.name} [{variant}]", output_rate_hz
        )
        results[variant] = result
        where = shown / folder.relative_to(out)  # the folder the user will find
        if not err_console.is_terminal and wall > 1.0:
            print(f"{sc.scenario.name} [{variant}]: writing outputs to {where}", file=sys.stderr)
        m = _follower_metrics(sc, result, win)
        args = (sc, result, folder, m, mcap, t0_ns)
        work = _output_jobs(*args)
        figs = [j for j in work if j.label.endswith(".png")]
        # figures and logs are independent: split between this process and a helper
        if helper is not None:
            helper.run(_output_jobs, args, work, _helper_share(work))
        else:
            run_jobs(work)
        m["output_interval_s"] = result.sample_dt
        m["wall_time_s"] = round(wall, 3)
        m["real_time_factor"] = round(sc.scenario.duration_s / wall, 1) if wall > 0 else None
        all_metrics[variant] = m
        console.print(_metrics_table(f"{sc.scenario.name} — {variant}", m, console.width))
        logs = "time series and log" if mcap else "time series"
        # into a temporary folder (shown_as): the caller names the folder once they are there
        if shown_as is None:
            made = f"in [bold]{escape(str(where))}[/]"
        else:
            sub = folder.relative_to(out)
            made = "made" if sub == Path() else f"made, for {escape(str(sub))}/"
        console.print(
            f"  {len(figs)} figures, {logs} {made} "
            f"({sc.scenario.duration_s:.0f} s simulated in {wall:.1f} s)"
        )
    if len(names) > 1:
        from flexfollow import plots

        slugs = _slugs([name for name, _, _ in scenario.followers()])
        for name, leader, _ in scenario.followers():
            title = f"{scenario.scenario.name}: {name} following {leader}"
            fig = plots.plot_variants(results, name, leader, title=f"{title}, every variant")
            plots.save(fig, out / f"variants_{slugs[name]}.png")
            fig = plots.plot_side_by_side(results, name, leader, title=f"{title}, one per variant")
            plots.save(fig, out / f"side_by_side_{slugs[name]}.png")
    document = {
        "scenario": scenario.scenario.name,
        "seed": scenario.scenario.seed,
        "flexfollow": __version__,
        # the same numbers either way; the recorded wall times are not comparable
        "compiled_kernels": compiled.ENABLED,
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
    output_rate: Annotated[
        float | None,
        typer.Option(
            "--output-rate",
            min=1e-6,
            help=f"Samples kept per second [Hz] (default {DEFAULT_OUTPUT_RATE_HZ:g}, "
            f"at most {MAX_SAMPLES} per vehicle).",
        ),
    ] = None,
    window: Annotated[
        str | None,
        typer.Option(
            "--window",
            help="Metrics evaluation window START:END [s] (default: [metrics] window_s, "
            "else until the leader stops).",
        ),
    ] = None,
) -> None:
    """Run a scenario: time series, metrics, figures and an MCAP log into OUT."""
    path = _resolve(scenario)
    sc = _load_or_exit(path, set_ or [], seed)
    win = _window_option(window)
    try:
        for variant in sc.variant_names():
            evaluation_window(sc.variant(variant), win)
        _check_memory(sc, output_rate)
        _check_rate(sc, output_rate)
    except ValueError as exc:
        print_error(ValueError(f"{path}: {exc}"))
        raise typer.Exit(code=2) from None
    try:
        with _atomic_folder(out) as folder:
            run_scenario(
                sc, folder, mcap=not no_mcap, output_rate_hz=output_rate, window=win, shown_as=out
            )
    except (ScenarioError, SimulationError, OSError) as exc:
        print_error(exc)
        raise typer.Exit(code=2) from None
    several = len(sc.variant_names()) > 1
    console.print(
        f"outputs in [bold]{escape(str(out))}[/]" + (" (a folder per variant)" if several else "")
    )


MIN_KEPT_SAMPLES = 20
"""The fewest samples per run ``--output-rate`` may keep: the metrics, figures and
logs come from the kept samples (docs/outputs.md), and an assembly time, an RMS
or a time in formation from a handful of them says nothing."""


def _check_rate(scenario: Scenario, rate_hz: float | None) -> None:
    """Refuse an ``--output-rate`` that keeps fewer than :data:`MIN_KEPT_SAMPLES`
    samples of a variant's run (a rate of 0.0001 Hz kept 2 of 600 s).

    Raises:
        ValueError: with the count and the lowest rate that would do.
    """
    if rate_hz is None:
        return
    for name in scenario.variant_names():
        sc = scenario.variant(name).scenario
        n_steps = max(1, round(sc.duration_s / sc.step_s))
        need = min(MIN_KEPT_SAMPLES, kept_samples(n_steps, 1))  # a short run: every step
        kept = kept_samples(n_steps, output_every(sc.step_s, sc.duration_s, rate_hz))
        if kept < need:
            # the sparsest sampling that keeps enough, as a rate that selects it exactly
            lo, hi = 1, n_steps  # kept_samples falls with every: bisect for the last e that keeps
            while lo < hi:
                mid = (lo + hi + 1) // 2
                lo, hi = (mid, hi) if kept_samples(n_steps, mid) >= need else (lo, mid - 1)
            every = lo
            rate = f"{1.0 / (every * sc.step_s):.6g}"
            raise ValueError(
                f"--output-rate {rate_hz:g}: keeps {kept} samples of the {sc.duration_s:g} s run"
                + (f" of variant {name!r}" if len(scenario.variant_names()) > 1 else "")
                + f"; the metrics and figures come from the kept samples: give at least "
                f"{rate} Hz ({need} samples)"
            )


def _check_memory(scenario: Scenario, rate_hz: float | None) -> None:
    """Refuse a run whose kept samples would not fit in memory, before any variant
    runs: each variant at ``rate_hz`` (``validate`` checked the default rate), and
    all of them together, since the command keeps every variant's result for the
    overlay figures.

    Raises:
        ValueError: with the figure and what would help.
    """
    names = scenario.variant_names()
    option = "" if rate_hz is None else f"--output-rate {rate_hz:g}: "
    advice = ("lower --output-rate" if rate_hz is not None else "pass a lower --output-rate") + (
        " or shorten duration_s"
    )
    total = 0
    for name in names:
        sc = scenario.variant(name)
        world = build_world(sc)
        n_steps = round(sc.scenario.duration_s / sc.scenario.step_s)
        every = output_every(sc.scenario.step_s, sc.scenario.duration_s, rate_hz)
        vehicles = [b.vehicle for b in world.bodies]
        need = run_bytes(kept_samples(n_steps, every), vehicles, len(world.tows))
        if need > MEMORY_LIMIT_BYTES:  # the message with its figure
            raise ValueError(
                option + str(memory_problem(n_steps, every, vehicles, len(world.tows), advice))
            )
        total += need
    if len(names) > 1 and total > MEMORY_LIMIT_BYTES:
        raise ValueError(
            f"{option}the {len(names)} variants would record ≈ {total / 1024**3:.3g} GiB "
            f"together (each is kept for the overlay figures), above the "
            f"{MEMORY_LIMIT_BYTES / 1024**3:g} GiB limit; {advice}, or put the variants in "
            "files of their own"
        )


def _window_option(text: str | None) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        a = b = math.nan
    if not (math.isfinite(a) and math.isfinite(b) and 0.0 <= a < b):
        print_error(f"--window must be START:END in seconds with 0 ≤ START < END, got {text!r}")
        raise typer.Exit(code=2)
    return a, b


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
            one = sc.variant(variant)
            start_ns(one, build_world(one))  # the logs' time range, as `run` needs it
    except ScenarioError as exc:
        print_error(exc)
        raise typer.Exit(code=2) from None
    try:
        for variant in sc.variant_names():
            evaluation_window(sc.variant(variant), None)
    except ValueError as exc:  # [metrics] window_s past the run: run would refuse it
        print_error(ValueError(f"{path}: {exc}"))
        raise typer.Exit(code=2) from None
    n = len(sc.variant_names())
    console.print(
        f"[green]ok[/] {escape(str(path))}: {escape(sc.scenario.name)}, "
        f"{n} run{'s' if n > 1 else ''}"
    )


@app.command()
def demo(
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path("out"),
) -> None:
    """Run the paper's Fig. 5 scenario (stepwise reference changes) into OUT."""
    path = shipped_scenarios()[DEMO_SCENARIO]
    sc = _load_or_exit(path, [], None)
    try:
        with _atomic_folder(out) as folder:  # as `run`: a failure leaves no half-written folder
            run_scenario(sc, folder, shown_as=out)
    except (ScenarioError, SimulationError, OSError) as exc:
        print_error(exc)
        raise typer.Exit(code=2) from None
    console.print(
        f"\nFigures: [bold]{escape(str(out))}/summary_follower.png[/] and the other PNGs in "
        f"{escape(str(out))}/"
    )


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
        print_error(f"{len(failed)} runs failed; the first: {failed[0]['error']}")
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
            console.print(f"[bold]{escape(name)}[/]  {escape(sc.scenario.description)}")
        except ScenarioError as exc:  # a shipped file must load; say so loudly
            print_error(f"{name}: {exc}")


@app.callback(invoke_without_command=True)
def _main(
    version: Annotated[bool, typer.Option("--version", help="Print the version.")] = False,
) -> None:
    if version:
        from flexfollow import compiled

        state = (
            "on"
            if compiled.ENABLED
            else ("off (FLEXFOLLOW_NATIVE)" if compiled.native else compiled.STATUS)
        )
        console.print(f"flexfollow {__version__} (compiled kernels: {escape(state)})")
        raise typer.Exit()


def _resolve(scenario: Path) -> Path:
    if scenario.exists():
        return scenario
    shipped = shipped_scenarios()
    name = scenario.name if scenario.name.endswith(".toml") else scenario.name + ".toml"
    if name in shipped:
        return shipped[name]
    print_error(f"no scenario file {str(scenario)!r}; shipped ones: " + ", ".join(shipped))
    raise typer.Exit(code=2)


def _register_runtime() -> None:
    """The runtime's commands (follow, sim-vehicle, publish-leader): flexfollow.runtime.cli."""
    from flexfollow.runtime.cli import register

    register(app)


_register_runtime()


def main() -> None:
    app()
