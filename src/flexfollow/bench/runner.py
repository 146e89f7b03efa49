"""Run benchmark cases (in parallel) and score them the same way for every controller.

Scores use the *true* leader state and the reference in force, never a
controller's own estimate, so a controller cannot look good by mis-estimating:

* formation error e(t) = |E_true(t) − r_f(t)| with E_true = r_l + 𝐃(D, Ψ, Φ, course
  of the true leader velocity) (docs/guidance-law.md step 2, course frame;
  horizontal for surface vehicles): RMS, 95th percentile and max over the
  evaluation window;
* minimum separation to the leader over the whole run, and a collision when
  it falls below the profile's radius;
* assembly time: first time from which e ≤ max(1 m, 0.05 D) holds for
  20 s, before the situation's first event (or the end); None when never
  (:func:`assembly_time`);
* control effort: mean |Δν|/Δt of the commanded velocity over the window
  [m/s²] (how hard the set-point is pushed around).

Runs go to a persistent pool of worker processes (:class:`Workers`), in
chunks, with a progress callback after every chunk.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from types import TracebackType
from typing import Any

import numpy as np

from flexfollow import defaults
from flexfollow.bench.controllers import REGISTRY, make_factory
from flexfollow.bench.situations import Situation, VehicleKind, build_case
from flexfollow.controller import Controller
from flexfollow.metrics import error_norm
from flexfollow.parameters import Formation, Limits
from flexfollow.safety import SafeController, SafetyConfig
from flexfollow.sim.world import SimResult
from flexfollow.vehicles.base import Vehicle

FloatArray = np.ndarray
Value = float | int | str | bool

Wrapper = Callable[..., Any]
"""``wrap(controller, formation, limits, vehicle) -> Controller``: a layer
put around a built controller (e.g. a safety filter); see :data:`WRAPPERS`."""


def _safe(controller: Controller, formation: Formation, limits: Limits, vehicle: Vehicle) -> Any:
    """The safety layer flexfollow's default profile wears, around a baseline
    (:class:`flexfollow.safety.SafeController`, the defaults of
    :meth:`~flexfollow.safety.SafetyConfig.for_formation` for this vehicle)."""
    config = SafetyConfig.for_formation(formation, limits, vehicle.response)
    return SafeController(controller, config, limits, planar=vehicle.planar)


WRAPPERS: dict[str, Wrapper] = {"safe": _safe}
"""Controller wrappers by suffix: a spec with ``wrapper="safe"`` runs
``WRAPPERS["safe"](controller, formation, limits, vehicle)`` and its rows are
labelled ``<name>+safe``; the suite adds rows per baseline and wrapper
(:data:`flexfollow.bench.suite.WRAPPED_CONFIGS`). Register a wrapper here, at
import time: a spec carries only the wrapper's name, and each worker process
looks it up in its own copy of this mapping."""


@dataclass(frozen=True)
class Spec:
    """One run to do: picklable, so it can go to a worker process."""

    controller: str
    params: tuple[tuple[str, Value], ...]
    situation: Situation
    vehicle: VehicleKind
    seed: int = 0
    quick: bool = False
    label: str = ""
    wrapper: str = ""

    def key(self) -> tuple[Any, ...]:
        """What determines the run's result (everything but the label)."""
        return (
            self.controller,
            self.params,
            self.situation,
            self.vehicle,
            self.seed,
            self.quick,
            self.wrapper,
        )


@dataclass(frozen=True)
class Outcome:
    """The scores of one run (SI; None where not defined)."""

    controller: str
    label: str
    situation: str
    vehicle: str
    seed: int
    params: dict[str, Value] = field(default_factory=dict)
    wrapper: str = ""
    rms_error: float | None = None
    p95_error: float | None = None
    max_error: float | None = None
    assembly_time: float | None = None
    min_separation: float | None = None
    collided: bool = False
    effort: float | None = None
    error: str | None = None
    wall_time: float = 0.0
    cpu_time: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def spec(self, seed: int | None = None, *, quick: bool = False) -> Spec:
        """The run that gave this outcome (on ``seed`` instead of its own): its
        controller, parameters, wrapper, situation, vehicle and label."""
        return Spec(
            self.controller,
            tuple(sorted(self.params.items())),
            Situation(self.situation),
            VehicleKind(self.vehicle),
            self.seed if seed is None else seed,
            quick,
            self.label,
            self.wrapper or "",
        )


METRICS = ("rms_error", "p95_error", "assembly_time", "min_separation", "effort")
"""The numeric scores of an :class:`Outcome`, in report order (plus ``collided``)."""


def true_formation_error(
    result: SimResult, planar: bool, follower: str = "follower", leader: str = "leader"
) -> FloatArray:
    """e(t) = |E_true − r_f| (:func:`flexfollow.metrics.error_norm`)."""
    return error_norm(result, follower, leader=leader, horizontal=planar)


def _factory(spec: Spec) -> Any:
    factory = make_factory(spec.controller, dict(spec.params))
    if not spec.wrapper:
        return factory
    try:
        wrap = WRAPPERS[spec.wrapper]
    except KeyError:
        raise ValueError(
            f"unknown wrapper {spec.wrapper!r}; known: {', '.join(WRAPPERS) or 'none'}"
        ) from None

    def wrapped(f: Any, lim: Any, vehicle: Any) -> Any:
        return wrap(factory(f, lim, vehicle), f, lim, vehicle)

    return wrapped


def run_spec(spec: Spec) -> Outcome:
    """Build the case, run it, score it. Exceptions become an ``error`` outcome."""
    start, cpu = time.perf_counter(), time.process_time()
    base = Outcome(
        controller=spec.controller,
        label=spec.label or spec.controller,
        situation=str(spec.situation),
        vehicle=str(spec.vehicle),
        seed=spec.seed,
        params=dict(spec.params),
        wrapper=spec.wrapper,
    )
    try:
        case = build_case(spec.situation, spec.vehicle, _factory(spec), spec.seed, quick=spec.quick)
        planar = case.world.bodies[1].vehicle.planar if case.world.bodies[1].vehicle else True
        result = case.world.run(case.duration)
    except Exception as exc:  # a controller that crashes still gets a row
        return replace(
            base,
            error=f"{type(exc).__name__}: {exc}",
            wall_time=time.perf_counter() - start,
            cpu_time=time.process_time() - cpu,
        )
    scores = score(result, planar, case.window, case.distance, case.event)
    return replace(
        base,
        **scores,
        collided=scores["min_separation"] < case.collision_radius,
        wall_time=time.perf_counter() - start,
        cpu_time=time.process_time() - cpu,
    )


def score(
    result: SimResult,
    planar: bool,
    window: tuple[float, float],
    distance: float,
    event: float | None,
    *,
    follower: str = "follower",
    leader: str = "leader",
) -> dict[str, Any]:
    """The scores of one run (module docstring); ``min_separation`` is always a number."""
    t = result.time
    err = true_formation_error(result, planar, follower, leader)
    w = (t >= window[0]) & (t <= window[1]) & np.isfinite(err)
    lead, fol = result[leader], result[follower]
    rel = fol.position - lead.position
    if planar:
        rel = rel[:, :2]
    sep = float(np.min(np.linalg.norm(rel, axis=1)))
    assembly = assembly_time(t, err, defaults.formation_tolerance(distance), event)
    dnu = np.linalg.norm(np.diff(fol.command, axis=0), axis=1) / result.dt
    dw = w[:-1] & np.isfinite(dnu)
    return {
        "rms_error": float(np.sqrt(np.mean(err[w] ** 2))) if w.any() else None,
        "p95_error": float(np.percentile(err[w], 95.0)) if w.any() else None,
        "max_error": float(np.max(err[w])) if w.any() else None,
        "assembly_time": assembly,
        "min_separation": sep,
        "effort": float(np.mean(dnu[dw])) if dw.any() else None,
    }


ASSEMBLY_HOLD = 20.0
"""The follower counts as assembled once it holds the band this long [s]."""


def assembly_time(
    t: FloatArray, err: FloatArray, band: float, event: float | None, hold: float = ASSEMBLY_HOLD
) -> float | None:
    """The first time t_a with e ≤ ``band`` throughout [t_a, t_a + hold], where
    t_a + hold is no later than ``event`` (or the end); None when there is none.

    Holding for a while, rather than until the event, keeps a leader that
    starts its turn a few seconds early (a route's look-ahead) from erasing
    an assembly that happened.
    """
    end = event if event is not None else float(t[-1])
    inside = np.isfinite(err) & (err <= band)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    h = max(1, round(hold / dt)) + 1
    if inside.size < h:
        return None
    cs = np.concatenate([[0], np.cumsum(inside)])
    full = (cs[h:] - cs[:-h]) == h  # all of samples k .. k+h-1 inside
    ok = np.flatnonzero(full & (t[: full.size] + hold <= end + 1e-9))
    return float(t[ok[0]]) if ok.size else None


def workers() -> int:
    """Worker processes: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


Progress = Callable[[int, int], None]
"""``progress(done, total)``: called as runs complete."""


class Workers:
    """A persistent pool of worker processes for many batches of runs.

    Use as a context manager; ``processes=1`` runs in this process. Each
    worker keeps its own cache of leader tracks
    (:func:`~flexfollow.bench.situations.leader_track`) across batches, which
    is why the pool persists.
    """

    def __init__(self, processes: int | None = None) -> None:
        self.processes = workers() if processes is None else max(1, processes)
        self._pool: Any = None

    def __enter__(self) -> Workers:
        if self.processes > 1:
            ctx = multiprocessing.get_context("fork" if hasattr(os, "fork") else "spawn")
            self._pool = ctx.Pool(self.processes)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._pool is not None:
            if exc_type is not None:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None

    def imap(
        self, fn: Callable[[Any], Any], items: Sequence[Any], progress: Progress | None = None
    ) -> list[Any]:
        """``[fn(x) for x in items]`` on the pool (``fn`` and items picklable), in order."""
        out = []
        if self._pool is None or len(items) <= 1:
            it: Iterable[Any] = map(fn, items)
        else:
            chunk = max(1, min(4, len(items) // (8 * self.processes)))
            it = self._pool.imap(fn, items, chunksize=chunk)
        for i, r in enumerate(it):
            out.append(r)
            if progress is not None:
                progress(i + 1, len(items))
        return out

    def map(self, specs: Sequence[Spec], progress: Progress | None = None) -> list[Outcome]:
        """Run ``specs`` and return their outcomes in order (identical specs run once)."""
        unique: dict[tuple[Any, ...], Spec] = {}
        for s in specs:
            unique.setdefault(s.key(), s)
        todo = list(unique.values())
        done = {s.key(): o for s, o in zip(todo, self.imap(run_spec, todo, progress), strict=True)}
        return [replace(done[s.key()], label=s.label or s.controller) for s in specs]


def run_many(
    specs: Sequence[Spec], processes: int | None = None, progress: Progress | None = None
) -> list[Outcome]:
    """Run ``specs`` on ``processes`` worker processes (1: in this process), in order."""
    with Workers(processes if len(specs) > 1 else 1) as pool:
        return pool.map(specs, progress)


def grid(
    controllers: Mapping[str, Mapping[str, Value]],
    situations: Iterable[Situation],
    vehicles: Iterable[VehicleKind],
    *,
    seeds: Iterable[int] = (0,),
    quick: bool = False,
) -> list[Spec]:
    """Every (controller label, situation, vehicle, seed) the controller suits.

    ``controllers`` maps a label to its parameters. A label is
    ``name[+wrapper][@config]`` (``"flexfollow@tuned"``, ``"px4+safe@tuned"``):
    the controller's registry name, then an optional wrapper from
    :data:`WRAPPERS`, then an optional configuration tag.
    """
    out = []
    vehicles = tuple(vehicles)
    situations = tuple(situations)
    seeds = tuple(seeds)
    for label, params in controllers.items():
        name, wrapper = parse_label(label)
        entry = REGISTRY[name]
        for sit in situations:
            for kind in vehicles:
                if kind not in entry.vehicles:
                    continue
                for seed in seeds:
                    out.append(
                        Spec(
                            name,
                            tuple(sorted(params.items())),
                            sit,
                            kind,
                            seed,
                            quick,
                            label,
                            wrapper,
                        )
                    )
    return out


def parse_label(label: str) -> tuple[str, str]:
    """(registry name, wrapper) of a row label ``name[+wrapper][@config]``."""
    head = label.split("@", 1)[0]
    name, _, wrapper = head.partition("+")
    return name, wrapper


class ProgressPrinter:
    """Shows ``(phase, done, total)`` progress: a bar on a terminal, and plain
    lines on ``stream`` (default stderr) when it is not one (CI logs, pipes),
    at most every ``every`` seconds and at each phase's end."""

    def __init__(self, stream: Any = None, *, every: float = 10.0) -> None:
        import sys

        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.every = every
        self._start = time.perf_counter()
        self._last: dict[str, float] = {}
        self._bar: Any = None
        self._tasks: dict[str, Any] = {}

    def __call__(self, phase: str, done: int, total: int) -> None:
        if self.tty:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            if self._bar is None:
                self._bar = Progress(
                    TextColumn("{task.description:<11}"),
                    BarColumn(),
                    MofNCompleteColumn(),
                    TimeElapsedColumn(),
                    TimeRemainingColumn(),
                    console=Console(file=self.stream),
                )
                self._bar.start()
            if phase not in self._tasks:
                self._tasks[phase] = self._bar.add_task(phase, total=total)
            self._bar.update(self._tasks[phase], completed=done, total=total)
            return
        now = time.perf_counter()
        if done < total and now - self._last.get(phase, -math.inf) < self.every:
            return
        self._last[phase] = now
        pct = 100.0 * done / total if total else 100.0
        print(
            f"{phase}: {done}/{total} runs ({pct:.0f} %), {now - self._start:.0f} s",
            file=self.stream,
            flush=True,
        )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
