"""Tuning by CMA-ES, the same for every controller: the bench's and ``flexfollow tune``'s.

**Optimiser.** CMA-ES (Hansen & Ostermeier 2001; the ``cma`` package) in the
unit cube: each parameter of a controller's registry entry is one coordinate
in [0, 1], mapped to its range linearly, or logarithmically when the range
spans a decade or more (low > 0, high/low ≥ 10); an integer parameter is
rounded; a categorical one (``Entry.choices``: feed-forward kinds, on/off
switches) splits [0, 1] into equal bins, one per option. CMA-ES is
invariant to rescaling and rotation of the search space, needs no gradient,
copes with the noisy, non-smooth objective a closed-loop simulation is, and
is efficient at the small budgets affordable here; Optuna's TPE spends its
first ten trials on random sampling, which at 8·n trials for n = 1-2 is most
of the budget. The cube is the same for every controller, as is σ₀ = 0.25.

**Budget.** :data:`BUDGET_PER_PARAMETER` (8) evaluations of the objective
per tuned parameter, n = number of parameters: the defaults first, then
CMA-ES generations (λ = 4 + ⌊3 ln n⌋ candidates each; for n = 1 the
search runs in two coordinates, the second ignored, as ``cma`` needs two) until 8·n evaluations
are reached, the last generation completed (so at most λ − 1 more). The
result is the best configuration evaluated, the defaults included: tuning
never reports a configuration worse on its own objective than the defaults.

**Objective** (:func:`objective`). Lexicographic: first the number of
training runs that collided (the follower entered the keep-out) or failed;
then, among configurations with as many, the mean over the runs of
ln(1 + RMS error / (s₀ D)) (:func:`run_value`, s₀ = :data:`OBJECTIVE_FLOOR`; a
failed run at RMS / D = 10), squashed by m ↦ m / (1 + m) into [0, 1) so that it
only breaks ties. No tracking gain elsewhere buys a collision. The mean of logs
is the log of the geometric mean of the errors: it rates the same relative
improvement alike in every run, as the report's verdicts, which compare within
a column, rate it. A plain mean of RMS / D lets the largest-error run decide,
so a 0.3 m steady state next to a 10 m transient counts for nothing and the
tuner trades it away (suite v2's first run: tuned flexfollow 3-4 times worse
than its defaults in the straight, sustained-turn and cross-current columns;
against its defaults it won 5 of 44 columns and lost 21). s₀ (3 cm at
D = 30 m) keeps a run at the noise floor from dominating instead. CMA-ES uses
only the ranking of the objective's values.
"""

from __future__ import annotations

import hashlib
import math
import shlex
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Value = float | int | str | bool
Params = dict[str, Value]

BUDGET_PER_PARAMETER = 8
"""Objective evaluations per tuned parameter (module docstring)."""

SIGMA0 = 0.25
"""CMA-ES initial step size in the unit cube."""

COLLISION_PENALTY = 5.0
"""Added to a run's RMS error / D in its plain score (:func:`run_score`, the
report's figure) when the follower entered the keep-out."""

FAILURE_PENALTY = 10.0
"""The plain score of a run that failed or could not be scored."""

OBJECTIVE_FLOOR = 1e-3
"""s₀ of :func:`run_value`: RMS error / D below which a run counts as perfect."""


def run_score(rms_error: float | None, distance: float, *, collided: bool, failed: bool) -> float:
    """One run's plain score: RMS error / D [-], +:data:`COLLISION_PENALTY` if it
    collided; :data:`FAILURE_PENALTY` if it failed or its RMS is missing or not
    finite."""
    if failed or rms_error is None or not math.isfinite(rms_error):
        return FAILURE_PENALTY
    return rms_error / distance + (COLLISION_PENALTY if collided else 0.0)


RunValue = tuple[float, bool]
"""A run's part of the tuning objective: (ln(1 + RMS / (s₀ D)), collided or failed)."""


def run_value(
    rms_error: float | None, distance: float, *, collided: bool, failed: bool
) -> RunValue:
    """One run's term of the tuning objective (module docstring):
    (ln(1 + RMS error / (:data:`OBJECTIVE_FLOOR` D)), whether it collided or
    failed); a failed run, or a missing or non-finite RMS, at RMS / D =
    :data:`FAILURE_PENALTY`."""
    if failed or rms_error is None or not math.isfinite(rms_error):
        return math.log1p(FAILURE_PENALTY / OBJECTIVE_FLOOR), True
    return math.log1p(rms_error / distance / OBJECTIVE_FLOOR), bool(collided)


def explain(value: float, distance: float) -> tuple[int, float]:
    """An :func:`objective` value in a user's terms: (runs that collided or
    failed, the geometric mean over the runs of RMS + s₀ D [m]), s₀ =
    :data:`OBJECTIVE_FLOOR`, D = ``distance`` [m]."""
    if not math.isfinite(value):
        return 0, math.inf
    bad = math.floor(value)
    q = value - bad  # m / (1 + m)
    m = q / (1.0 - q) if q < 1.0 else math.inf
    return bad, OBJECTIVE_FLOOR * distance * math.exp(m)


def objective(values: Sequence[RunValue]) -> float:
    """The tuning objective of runs valued by :func:`run_value`: the number that
    collided or failed, plus m / (1 + m) of the mean m of their log terms (which
    only breaks ties: module docstring); +inf for no runs."""
    if not values:
        return math.inf
    m = math.fsum(v for v, _ in values) / len(values)
    return sum(bad for _, bad in values) + m / (1.0 + m)


OBJECTIVE_TEXT = (
    "the number of training runs that collided or failed, then (breaking ties) the mean "
    f"over the runs of ln(1 + RMS/({OBJECTIVE_FLOOR:g} D)), a failed run at RMS/D = "
    f"{FAILURE_PENALTY:g}, squashed by m/(1 + m)"
)
"""The objective in words, as the reports state it."""


@dataclass(frozen=True)
class Space:
    """A controller's tuning space: the coordinates of the unit cube.

    Attributes:
        ranges: name → (low, high) of each numeric parameter.
        integer: the numeric parameters that take whole numbers.
        choices: name → the options of each categorical parameter.
    """

    ranges: Mapping[str, tuple[float, float]]
    integer: frozenset[str] = frozenset()
    choices: Mapping[str, tuple[Value, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, (lo, hi) in self.ranges.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(
                    f"Space.ranges[{name!r}] must be finite low < high, got {(lo, hi)}"
                )
        for name, opts in self.choices.items():
            if len(opts) < 1:
                raise ValueError(f"Space.choices[{name!r}] must have at least one option")
            if name in self.ranges:
                raise ValueError(f"Space: {name!r} is both a range and a choice")

    @property
    def names(self) -> tuple[str, ...]:
        return (*self.ranges, *self.choices)

    @property
    def dimension(self) -> int:
        return len(self.ranges) + len(self.choices)

    @staticmethod
    def _log(lo: float, hi: float) -> bool:
        return lo > 0.0 and hi / lo >= 10.0

    def encode(self, params: Mapping[str, Value]) -> np.ndarray:
        """The unit-cube point of ``params`` (values outside a range are clipped)."""
        x = []
        for name, (lo, hi) in self.ranges.items():
            v = float(params[name])
            if self._log(lo, hi):
                u = (math.log(max(v, lo)) - math.log(lo)) / (math.log(hi) - math.log(lo))
            else:
                u = (v - lo) / (hi - lo)
            x.append(min(1.0, max(0.0, u)))
        for name, opts in self.choices.items():
            c = params[name]
            if c not in opts:
                raise ValueError(f"parameter {name!r} = {c!r} is not one of {list(opts)}")
            x.append((opts.index(c) + 0.5) / len(opts))
        return np.array(x, dtype=np.float64)

    def decode(self, x: Sequence[float] | np.ndarray) -> Params:
        """The parameters at unit-cube point ``x`` (clipped into the cube)."""
        u = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        if u.shape != (self.dimension,):
            raise ValueError(f"Space.decode: expected {self.dimension} coordinates, got {u.shape}")
        out: Params = {}
        for i, (name, (lo, hi)) in enumerate(self.ranges.items()):
            if self._log(lo, hi):
                w = math.exp(math.log(lo) + float(u[i]) * (math.log(hi) - math.log(lo)))
            else:
                w = lo + float(u[i]) * (hi - lo)
            out[name] = round(w) if name in self.integer else w
        k = len(self.ranges)
        for j, (name, opts) in enumerate(self.choices.items()):
            out[name] = opts[min(len(opts) - 1, int(float(u[k + j]) * len(opts)))]
        return out


@dataclass(frozen=True)
class Problem:
    """One tuning problem: a space, the defaults to start from, a budget.

    ``budget`` defaults to :data:`BUDGET_PER_PARAMETER` · n.
    """

    key: Hashable
    space: Space
    defaults: Mapping[str, Value]
    budget: int | None = None

    @property
    def evaluations(self) -> int:
        return BUDGET_PER_PARAMETER * self.space.dimension if self.budget is None else self.budget


@dataclass(frozen=True)
class Result:
    """The outcome of one problem: the best configuration evaluated.

    Attributes:
        params: the best parameters (the defaults merged with the tuned ones).
        score: their objective.
        default_score: the defaults' objective.
        trials: every (parameters, objective) evaluated, in order.
    """

    params: Params
    score: float
    default_score: float
    trials: list[tuple[Params, float]]


Request = tuple[Hashable, Params]
"""(problem key, full parameter set) to evaluate."""


def _global_stream() -> Any:
    """numpy's legacy global generator state: cma draws from it (its own API, not ours)."""
    return np.random.get_state()  # noqa: NPY002


def _set_global_stream(state: Any) -> None:
    np.random.set_state(state)  # noqa: NPY002


def _cma_seed(seed: int, key: Hashable) -> int:
    digest = hashlib.sha256(f"{seed}:{key!r}".encode()).digest()
    return 1 + int.from_bytes(digest[:4], "little") % (2**31 - 2)


def minimize(
    problems: Sequence[Problem],
    evaluate: Callable[[list[Request]], list[float]],
    *,
    seed: int = 0,
) -> dict[Hashable, Result]:
    """Tune every problem with CMA-ES in lock-step (module docstring).

    Each round asks every unfinished problem for its next generation and
    evaluates all candidates in one call of ``evaluate`` (a batch for a
    worker pool); the objective is minimised. A non-finite objective counts
    as the worst seen so far plus one.
    """
    import cma  # type: ignore[import-untyped]  # needed only to tune

    keys = [p.key for p in problems]
    if len(set(keys)) != len(keys):
        raise ValueError("minimize: problem keys must be unique")
    trials: dict[Hashable, list[tuple[Params, float]]] = {p.key: [] for p in problems}
    full = {p.key: dict(p.defaults) for p in problems}

    def run(requests: list[Request]) -> list[float]:
        scores = [float(s) for s in evaluate(requests)]
        if len(scores) != len(requests):
            raise ValueError(f"evaluate returned {len(scores)} scores for {len(requests)} requests")
        for (key, params), s in zip(requests, scores, strict=True):
            trials[key].append((params, s))
        return scores

    run([(p.key, dict(p.defaults)) for p in problems])
    strategies: dict[Hashable, Any] = {}
    streams: dict[Hashable, Any] = {}
    left: dict[Hashable, int] = {}
    outside = _global_stream()
    for p in problems:
        if p.space.dimension == 0:
            continue
        x0 = p.space.encode(p.defaults).tolist()
        if len(x0) == 1:  # cma refuses one dimension: a second coordinate, ignored
            x0.append(0.5)
        opts = {
            "bounds": [0.0, 1.0],
            "seed": _cma_seed(seed, p.key),
            "verbose": -9,
            "popsize": population(p.space.dimension),
        }
        strategies[p.key] = cma.CMAEvolutionStrategy(x0, SIGMA0, opts)
        # cma draws from numpy's global generator, which its seed option seeds:
        # keep each problem's stream apart, so one controller's tuning never
        # depends on the others' (their number, order or dimensions)
        streams[p.key] = _global_stream()
        left[p.key] = max(0, p.evaluations - 1)
    by_key = {p.key: p for p in problems}
    while any(n > 0 for n in left.values()):
        asked: list[tuple[Hashable, list[np.ndarray]]] = []
        requests: list[Request] = []
        for key, es in strategies.items():
            if left[key] <= 0:
                continue
            _set_global_stream(streams[key])
            xs = es.ask()
            streams[key] = _global_stream()
            asked.append((key, xs))
            space = by_key[key].space
            n = space.dimension
            requests += [(key, {**full[key], **space.decode(x[:n])}) for x in xs]
            left[key] -= len(xs)
        scores = run(requests)
        i = 0
        for key, xs in asked:
            worst = max((s for _, s in trials[key] if math.isfinite(s)), default=0.0)
            fx = [s if math.isfinite(s) else worst + 1.0 for s in scores[i : i + len(xs)]]
            _set_global_stream(streams[key])
            strategies[key].tell(xs, fx)
            streams[key] = _global_stream()
            i += len(xs)
    _set_global_stream(outside)  # the caller's global stream as it was
    out: dict[Hashable, Result] = {}
    for p in problems:
        t = trials[p.key]
        best = min(
            range(len(t)), key=lambda j: (t[j][1] if math.isfinite(t[j][1]) else math.inf, j)
        )
        out[p.key] = Result(dict(t[best][0]), t[best][1], t[0][1], list(t))
    return out


def space_of(entry: Any) -> Space:
    """The tuning space of a registry entry (``space``, ``integer``, ``choices``)."""
    return Space(
        dict(entry.space),
        frozenset(getattr(entry, "integer", frozenset())),
        {k: tuple(v) for k, v in dict(getattr(entry, "choices", {})).items()},
    )


def population(dimension: int) -> int:
    """CMA-ES's default population λ = 4 + ⌊3 ln n⌋."""
    return 4 + int(3.0 * math.log(dimension)) if dimension > 0 else 0


def planned_evaluations(problem: Problem) -> int:
    """How many objective evaluations :func:`minimize` spends on ``problem``:
    the defaults plus whole generations until the budget is reached."""
    lam = population(problem.space.dimension)
    if lam == 0:
        return 1
    return 1 + lam * math.ceil(max(0, problem.evaluations - 1) / lam)


# --------------------------------------------------------------------------- flexfollow tune

WINDOW_START_FRACTION = 0.2
"""``flexfollow tune`` scores from this fraction of the run on (after assembly)."""

KEEP_OUT_FRACTION = 0.1
"""``flexfollow tune`` counts a collision below this fraction of D."""


def _toml(value: Value, *, exact: bool = False) -> str:
    """``value`` as TOML: a float to 6 significant digits (a tuned value), or to the
    last digit with ``exact`` (a value of the file's, repeated as it is)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(float(value)):
        return "nan"
    return repr(float(value)) if exact else f"{float(value):.6g}"


@dataclass(frozen=True)
class ScenarioTask:
    """One run of a scenario for ``flexfollow tune`` (picklable for the pool)."""

    path: str
    overrides: tuple[str, ...]
    seed: int
    follower: str
    leader: str
    window_start: float
    keep_out: float


def run_scenario_task(task: ScenarioTask) -> dict[str, Any]:
    """Load, run and score one scenario run (runner's scores; ``error`` on failure)."""
    from flexfollow.bench.runner import score
    from flexfollow.scenario import build_world, load

    try:
        sc = load(task.path, list(task.overrides), seed=task.seed)
        world = build_world(sc)
        result = world.run(sc.scenario.duration_s)
        follow = next(v.follow for v in sc.vehicles if v.name == task.follower)
        assert follow is not None
        planar = result[task.follower].planar
        window = (task.window_start, float(result.time[-1]))
        out = score(result, planar, window, follow.distance_m, None, follower=task.follower,
                    leader=task.leader)  # fmt: skip
    except Exception as exc:
        return {"error": f"{type(exc).__name__}: {exc}", "rms_error": None, "collided": False}
    out["collided"] = out["min_separation"] < task.keep_out
    out["error"] = None
    return out


def _value_of(outcome: Mapping[str, Any], distance: float) -> RunValue:
    rms = outcome["rms_error"]
    failed = outcome["error"] is not None
    collided = bool(outcome["collided"])
    value = None if rms is None else float(rms)
    return run_value(value, distance, collided=collided, failed=failed)


@dataclass(frozen=True)
class TuneReport:
    """What ``flexfollow tune`` found.

    Attributes:
        controller, follower: the tuned follower and its controller (the
            registry entry the file's table runs: ``flexfollow`` with
            ``profile = "paper"`` is ``flexfollow_paper``).
        before, after: the scores of the scenario's own seed with the file's
            parameters and with the tuned ones (held out from the tuning).
        initial, tuned: the parameters (every one of the controller's; those
            outside the tuning space as the file gives them, or their defaults).
        result: the optimiser's result (trials, objectives).
        training_seeds: the seeds the tuning ran on.
        distance: the formation distance D the objective divides by [m].
        keys: tuned parameter → the key path of the follow table that sets it
            (:meth:`~flexfollow.scenario.schema.FollowConfig.param_key`).
        kept: the file's other entries of each sub-table a key of ``keys`` is
            in (``params``, ``gains``), which the snippet's inline table repeats.
    """

    controller: str
    follower: str
    before: dict[str, Any]
    after: dict[str, Any]
    initial: Params
    tuned: Params
    result: Result
    training_seeds: tuple[int, ...]
    distance: float
    keys: Mapping[str, str] = field(default_factory=dict)
    kept: Mapping[str, Mapping[str, Value]] = field(default_factory=dict)
    declared: str = ""
    """The table's ``controller`` as written (its ``profile`` stays as it is)."""

    def overrides(self) -> list[str]:
        """The tuned parameters as ``--set`` overrides (the space's; the rest stay
        as the file has them)."""
        return [
            f"vehicles.{self.follower}.follow.{key}={_toml(self.tuned[k])}"
            for k, key in self.keys.items()
        ]

    def snippet(self) -> str:
        """The tuned parameters as lines of the follower's ``[vehicles.follow]``
        table: one ``key = value`` per line (a sub-table such as ``gains`` as one
        inline table that keeps the file's other entries of it), to put in place
        of the same keys there. No table header, so pasting them into the
        existing table neither repeats it nor drops its other keys (leader,
        distance, link)."""
        tables: dict[str, dict[str, str]] = {}
        lines = [f"controller = {_toml(self.declared)}"] if self.declared else []
        for k, key in self.keys.items():
            head, _, rest = key.partition(".")
            if rest:
                if head not in tables:  # the file's other entries, exactly as it has them
                    kept = self.kept.get(head, {})
                    tables[head] = {n: _toml(v, exact=True) for n, v in kept.items()}
                tables[head][rest] = _toml(self.tuned[k])
            else:
                lines.append(f"{key} = {_toml(self.tuned[k])}")
        for head, kv in tables.items():
            inner = ", ".join(f"{k} = {v}" for k, v in kv.items())
            lines.append(f"{head} = {{ {inner} }}")
        return "\n".join(lines) + "\n"


def tune_scenario(
    path: str,
    overrides: Sequence[str] = (),
    *,
    seeds: int = 3,
    budget_per_parameter: int = BUDGET_PER_PARAMETER,
    processes: int | None = None,
    window_start: float | None = None,
    keep_out: float | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> TuneReport:
    """Tune the one follower of a scenario file (``flexfollow tune``).

    The objective is the bench's (:func:`objective`: the number of runs that
    collided or failed, then the mean of ln(1 + RMS / (10⁻³ D))) over ``seeds``
    runs with seeds scenario seed + 1 … + ``seeds``; RMS of the true formation
    error over [``window_start``, end] (default start: 20 % of the run), a
    collision when the follower came within ``keep_out`` of its leader
    (default 0.1·D). The before/after scores are
    of the scenario's own seed, which the tuning never sees.

    Raises:
        ScenarioError: the file does not load.
        ValueError: not exactly one follower, or a controller the benchmark
            registry does not know.
    """
    from flexfollow.bench.controllers import REGISTRY
    from flexfollow.bench.runner import Workers
    from flexfollow.registry import VEHICLES
    from flexfollow.scenario import load
    from flexfollow.scenario.building import follow_limits

    sc = load(path, list(overrides))
    fols = [v for v in sc.vehicles if v.follow is not None]
    if len(fols) != 1:
        raise ValueError(
            f"{path}: flexfollow tune needs exactly one follower, found {len(fols)}"
            + (f" ({', '.join(v.name for v in fols)})" if fols else "")
        )
    vcfg = fols[0]
    follow = vcfg.follow
    assert follow is not None
    name = follow.entry_name
    if name not in REGISTRY:
        raise ValueError(f"{path}: controller {name!r} has no tuning space; known: "
                         f"{', '.join(REGISTRY)}")  # fmt: skip
    entry = REGISTRY[name]
    vehicle = None
    if vcfg.model is not None and vcfg.model in VEHICLES:
        vehicle = VEHICLES[vcfg.model].factory(vcfg.command_delay_s or 0.0)
    # the defaults the run builds: the vehicle's, for the follower's own limits (its gains)
    defaults = (
        entry.defaults
        if vehicle is None
        else entry.defaults_for(vehicle, follow_limits(follow, vehicle))
    )
    given = follow.flat_params()
    initial: Params = {k: given.get(k, default) for k, default in defaults.items()}
    space = space_of(entry)
    keys = {k: follow.param_key(k) for k in space.names}
    kept: dict[str, dict[str, Value]] = {
        "params": dict(follow.params),
        "gains": {k: v for k, v in follow.gains.model_dump().items() if v is not None},
    }
    for key in keys.values():
        head, _, rest = key.partition(".")
        if rest:
            kept[head].pop(rest, None)
    duration = sc.scenario.duration_s
    t0 = WINDOW_START_FRACTION * duration if window_start is None else window_start
    r_keep = KEEP_OUT_FRACTION * follow.distance_m if keep_out is None else keep_out
    base = sc.scenario.seed
    train = tuple(base + 1 + i for i in range(seeds))
    problem = Problem(name, space, initial, budget_per_parameter * space.dimension)
    total = planned_evaluations(problem) * len(train)
    done = 0

    def task(params: Mapping[str, Value] | None, seed: int) -> ScenarioTask:
        """A run with ``params`` set over the file (None: the file as it is)."""
        ovs = [*overrides, *[
            f"vehicles.{vcfg.name}.follow.{key}={_toml(params[k])}" for k, key in keys.items()
        ]] if params is not None else list(overrides)  # fmt: skip
        return ScenarioTask(str(path), tuple(ovs), seed, vcfg.name, follow.leader, t0, r_keep)

    with Workers(processes) as pool:

        def evaluate(requests: list[Request]) -> list[float]:
            nonlocal done
            tasks = [task(p, s) for _, p in requests for s in train]
            start = done
            prog = (
                None if progress is None else (lambda i, _n: progress("tuning", start + i, total))
            )
            outs = pool.imap(run_scenario_task, tasks, prog)
            done += len(tasks)
            k = len(train)
            return [
                objective([_value_of(o, follow.distance_m) for o in outs[i * k : (i + 1) * k]])
                for i in range(len(requests))
            ]

        (before,) = pool.imap(run_scenario_task, [task(None, base)])
        if before["error"] is not None:  # nothing to tune: say why, before the budget is spent
            raise ValueError(
                f"{path}: the follower {vcfg.name!r} does not run as the file gives it "
                f"(scenario seed {base}): {before['error']}"
            )
        result = minimize([problem], evaluate)[name]
        (after,) = pool.imap(run_scenario_task, [task(result.params, base)])
    return TuneReport(name, vcfg.name, before, after, initial, result.params, result, train,
                      follow.distance_m, keys, kept, follow.controller)  # fmt: skip


def command(
    path: Any,
    overrides: Sequence[str],
    *,
    seeds: int,
    budget: int,
    processes: int | None,
    console: Any,
    err_console: Any,
) -> TuneReport:
    """``flexfollow tune``: tune, print the before/after table and the snippet."""
    import typer
    from rich.table import Table

    from flexfollow.bench.runner import ProgressPrinter
    from flexfollow.scenario import ScenarioError

    progress = ProgressPrinter()
    try:
        report = tune_scenario(str(path), overrides, seeds=seeds, budget_per_parameter=budget,
                               processes=processes, progress=progress)  # fmt: skip
    except (ScenarioError, ValueError) as exc:
        from flexfollow.cli import print_error

        print_error(exc, err_console)
        raise typer.Exit(code=2) from None
    finally:
        progress.close()
    table = Table(title=f"{report.follower} ({report.controller}), scenario seed — held out",
                  title_justify="left")  # fmt: skip
    for col in ("", "RMS (m)", "p95 (m)", "max (m)", "min sep. (m)", "effort (m/s²)", "collided"):
        table.add_column(col, justify="left" if not col else "right")

    def fmt(v: Any, digits: int = 2) -> str:
        return "—" if v is None else f"{v:.{digits}f}"

    for label, o in (("before", report.before), ("after", report.after)):
        if o["error"] is not None:
            table.add_row(label, f"failed: {o['error']}", "", "", "", "", "")
            continue
        table.add_row(label, fmt(o["rms_error"]), fmt(o["p95_error"]), fmt(o["max_error"]),
                      fmt(o["min_separation"]), fmt(o["effort"], 3),
                      "yes" if o["collided"] else "no")  # fmt: skip
    console.print(table)
    if report.after["error"] is not None:
        err_console.print("error: the tuned configuration failed on the held-out seed; "
                          "no snippet to suggest", markup=False, highlight=False)  # fmt: skip
        raise typer.Exit(code=1)
    r = report.result
    (bad0, gm0), (bad1, gm1) = (explain(v, report.distance) for v in (r.default_score, r.score))
    floor = OBJECTIVE_FLOOR * report.distance
    console.print(
        f"objective {r.default_score:.4f} → {r.score:.4f} over training seeds "
        f"{', '.join(map(str, report.training_seeds))} ({len(r.trials)} evaluations): "
        f"runs collided or failed {bad0} → {bad1}; geometric mean of RMS + {floor:.2g} m "
        f"{gm0:.3g} → {gm1:.3g} m (lower is better; {OBJECTIVE_TEXT})",
        markup=False, highlight=False,
    )  # fmt: skip
    # soft_wrap: never a line break inside a TOML line or a --set argument
    console.print(
        f'\nIn the [vehicles.follow] table of the vehicle named "{report.follower}", '
        "directly under its header and before its sub-tables, put these lines in place "
        "of the keys of the same name (a sub-table such as [vehicles.follow.params] of "
        "that name is replaced by its line):\n",
        markup=False, highlight=False, soft_wrap=True,
    )  # fmt: skip
    console.print(report.snippet(), markup=False, highlight=False, soft_wrap=True)
    console.print("or run with:", " ".join(f"--set {shlex.quote(o)}" for o in report.overrides()),
                  markup=False, highlight=False, soft_wrap=True)  # fmt: skip
    return report
