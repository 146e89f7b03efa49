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
CMA-ES generations (λ = 4 + ⌊3 ln n⌋ candidates each) until 8·n evaluations
are reached, the last generation completed (so at most λ − 1 more). The
result is the best configuration evaluated, the defaults included: tuning
never reports a configuration worse on its own objective than the defaults.
"""

from __future__ import annotations

import hashlib
import math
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
                raise ValueError(f"Space.ranges[{name!r}] must be finite low < high, got {(lo, hi)}")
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
            out[name] = int(round(w)) if name in self.integer else w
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
    left: dict[Hashable, int] = {}
    for p in problems:
        if p.space.dimension == 0:
            continue
        x0 = p.space.encode(p.defaults)
        opts = {"bounds": [0.0, 1.0], "seed": _cma_seed(seed, p.key), "verbose": -9}
        strategies[p.key] = cma.CMAEvolutionStrategy(x0.tolist(), SIGMA0, opts)
        left[p.key] = max(0, p.evaluations - 1)
    by_key = {p.key: p for p in problems}
    while any(n > 0 for n in left.values()):
        asked: list[tuple[Hashable, list[np.ndarray]]] = []
        requests: list[Request] = []
        for key, es in strategies.items():
            if left[key] <= 0:
                continue
            xs = es.ask()
            asked.append((key, xs))
            space = by_key[key].space
            requests += [(key, {**full[key], **space.decode(x)}) for x in xs]
            left[key] -= len(xs)
        scores = run(requests)
        i = 0
        for key, xs in asked:
            worst = max((s for _, s in trials[key] if math.isfinite(s)), default=0.0)
            fx = [s if math.isfinite(s) else worst + 1.0 for s in scores[i : i + len(xs)]]
            strategies[key].tell(xs, fx)
            i += len(xs)
    out: dict[Hashable, Result] = {}
    for p in problems:
        t = trials[p.key]
        best = min(range(len(t)), key=lambda j: (t[j][1] if math.isfinite(t[j][1]) else math.inf, j))
        out[p.key] = Result(dict(t[best][0]), t[best][1], t[0][1], list(t))
    return out


def space_of(entry: Any) -> Space:
    """The tuning space of a registry entry (``space``, ``integer``, ``choices``)."""
    return Space(
        dict(entry.space),
        frozenset(getattr(entry, "integer", frozenset())),
        {k: tuple(v) for k, v in dict(getattr(entry, "choices", {})).items()},
    )
