"""The formation benchmark (suite version 2): tune every controller the same way,
evaluate on held-out situations and seeds, report with confidence intervals.

Procedure (the same for every controller, so none gets more care):

1. **Tuning**, per controller *and vehicle type*, by CMA-ES
   (:mod:`flexfollow.bench.tune`) over every exposed parameter and option of
   the controller's registry entry that the registry tunes (the others say why
   they are fixed, ``Param.fixed``; the report lists them), with a budget of 8 evaluations per
   parameter, on the training set :data:`~flexfollow.bench.situations.TRAINING`
   (four situations, each with its own seed). The objective
   (:func:`objective`, :func:`flexfollow.bench.tune.objective`) is the
   number of those runs that collided or failed, then (breaking ties) the
   mean of ln(1 + RMS formation error / (10⁻³ D)).
2. **Evaluation**: the defaults and the tuned configuration (and, per
   baseline, each wrapper of :data:`~flexfollow.bench.runner.WRAPPERS`) on
   every situation and vehicle over the evaluation seeds
   (:data:`~flexfollow.bench.situations.EVALUATION_SEEDS`, disjoint from the
   training seeds). Columns of the training situations are marked †.
3. **Report**: every run's scores, every cell's mean and 95 % t interval
   (:mod:`flexfollow.bench.stats`), the verdicts, ``benchmark.json``,
   ``benchmark.md`` and ``benchmark.png``.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow.bench import stats, tune
from flexfollow.bench.controllers import REGISTRY
from flexfollow.bench.oracle import ratio as oracle_ratio
from flexfollow.bench.runner import METRICS, WRAPPERS, Outcome, Progress, Spec, Workers
from flexfollow.bench.situations import (
    DT,
    EVALUATION_SEEDS,
    NOMINAL_LINK,
    PROFILES,
    SITUATIONS_QUICK,
    SUITE_VERSION,
    TRAINING,
    TRAINING_QUICK,
    Situation,
    VehicleKind,
)
from flexfollow.parameters import Limits

PhaseProgress = Callable[[str, int, int], None]
"""``progress(phase, done, total)`` with phase ``"tuning"`` or ``"evaluation"``."""


def is_subject(name: str) -> bool:
    """Whether a registry entry is the project's own law (a ``flexfollow*`` entry)
    rather than a baseline: the verdicts compare subjects against baselines."""
    return name.startswith("flexfollow")


WITHIN_FRACTION = 0.05
"""A subject's mean RMS error is *within reach* of the best baseline's when it is
at most this fraction above it (:func:`within_reach`) ..."""
WITHIN_METRES = 0.005
"""... or at most this many metres above it [m]: on a centimetre-level column
(a straight leg, 0.1-0.3 m) 5 % is a few millimetres, below what five seeds
resolve."""


def within_reach(value: float, best: float) -> bool:
    """Whether a mean RMS error ``value`` [m] is best or within reach of ``best`` [m]:
    ``value ≤ (1 + WITHIN_FRACTION)·best + WITHIN_METRES``; never for a
    non-finite ``value``. The one rule behind every "within 5 %" count (the
    report's, ``benchmarks/law_columns.py``'s and ``benchmarks/fresh_seeds.py``'s)."""
    return math.isfinite(value) and value <= (1.0 + WITHIN_FRACTION) * best + WITHIN_METRES


@dataclass(frozen=True)
class BestBaseline:
    """The best baseline configuration of one column: its mean RMS error [m] and label."""

    rms: float
    label: str


def best_baselines(
    outcomes: Iterable[Mapping[str, Any]],
    keep_out: Mapping[str, float] | None = None,
) -> dict[tuple[str, str], BestBaseline]:
    """(vehicle, situation) → the baseline configuration (label) with the lowest
    mean RMS error over its runs in that column, among those none of whose runs
    collided or failed, and with ``keep_out`` [m] per vehicle also none of whose
    runs came closer to the leader than that. ``outcomes`` are stored
    :class:`~flexfollow.bench.runner.Outcome` dicts; subjects' rows are skipped."""
    runs: dict[tuple[str, str, str], list[float]] = {}
    bad: set[tuple[str, str, str]] = set()
    for o in outcomes:
        if is_subject(o["controller"]):
            continue
        key = (o["vehicle"], o["situation"], o["label"])
        runs.setdefault(key, [])
        failed = o["rms_error"] is None or o["collided"]
        sep = o["min_separation"]
        too_close = keep_out is not None and (sep is None or sep < keep_out[o["vehicle"]])
        if failed or too_close:
            bad.add(key)
        else:
            runs[key].append(float(o["rms_error"]))
    best: dict[tuple[str, str], BestBaseline] = {}
    for (v, s, label), xs in runs.items():
        if (v, s, label) in bad:
            continue
        m = statistics.fmean(xs)
        if (v, s) not in best or m < best[(v, s)].rms:
            best[(v, s)] = BestBaseline(m, label)
    return best


def score(o: Outcome) -> float:
    """A run's plain score (:func:`flexfollow.bench.tune.run_score`, the report's
    figure): RMS error / D of its vehicle type, +5 if it collided; 10 if it failed."""
    d = PROFILES[VehicleKind(o.vehicle)].distance
    return tune.run_score(o.rms_error, d, collided=o.collided, failed=o.error is not None)


def objective(outcomes: Iterable[Outcome]) -> float:
    """The tuning objective of these runs (:func:`flexfollow.bench.tune.objective`):
    the number that collided or failed, then the mean of ln(1 + RMS error / (10⁻³ D))."""
    values = []
    for o in outcomes:
        d = PROFILES[VehicleKind(o.vehicle)].distance
        values.append(tune.run_value(o.rms_error, d, collided=o.collided,
                                     failed=o.error is not None))  # fmt: skip
    return tune.objective(values)


def _params(p: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted(p.items()))


def defaults_for(name: str, kind: VehicleKind) -> dict[str, Any]:
    """Controller ``name``'s defaults on the follower of ``kind``, the vehicle-derived
    ones (flexfollow's gains from :meth:`flexfollow.Gains.for_vehicle`) included."""
    p = PROFILES[kind]
    return REGISTRY[name].defaults_for(p.factory(command_delay=p.delay), Limits(p.u_max, p.u_min))


def tune_all(
    names: Sequence[str],
    *,
    pool: Workers,
    training: Sequence[tuple[Situation, int]],
    vehicles: Sequence[VehicleKind],
    quick: bool = False,
    budget_per_parameter: int = tune.BUDGET_PER_PARAMETER,
    seed: int = 0,
    progress: Progress | None = None,
) -> dict[tuple[str, VehicleKind], tune.Result]:
    """Tune every (controller, vehicle) pair by CMA-ES in lock-step batches."""
    problems = [
        tune.Problem(
            (n, kind),
            tune.space_of(REGISTRY[n]),
            defaults_for(n, kind),
            budget_per_parameter * tune.space_of(REGISTRY[n]).dimension,
        )
        for n in names
        for kind in vehicles
        if kind in REGISTRY[n].vehicles
    ]
    total = sum(tune.planned_evaluations(p) for p in problems) * len(training)
    done = 0

    def evaluate(requests: list[tune.Request]) -> list[float]:
        nonlocal done
        specs = []
        for key, params in requests:
            assert isinstance(key, tuple)
            name, kind = str(key[0]), VehicleKind(key[1])
            specs += [Spec(name, _params(params), sit, kind, s, quick, name) for sit, s in training]
        base = done
        out = pool.map(specs, None if progress is None else lambda i, _n: progress(base + i, total))
        done += len(specs)
        k = len(training)
        return [objective(out[i * k : (i + 1) * k]) for i in range(len(requests))]

    results = tune.minimize(problems, evaluate, seed=seed)
    return {key: r for key, r in results.items()}  # type: ignore[misc]


WRAPPED_CONFIGS: tuple[str, ...] = ("default",)
"""Which configurations of a baseline also run inside each wrapper of
:data:`~flexfollow.bench.runner.WRAPPERS`: the defaults (what a user of the
mode gets); adding ``"tuned"`` doubles the wrappers' cost (per wrapper
≈ 1100 runs, ≈ 4 min on 2 cores for the defaults alone)."""


def labels_for(name: str) -> list[tuple[str, str, str]]:
    """(label, wrapper, configuration) rows of a controller: defaults and tuned,
    and for a baseline the :data:`WRAPPED_CONFIGS` inside each wrapper."""
    out = [(name, "", "default"), (f"{name}@tuned", "", "tuned")]
    if is_subject(name):
        return out
    for w in WRAPPERS:
        for config in WRAPPED_CONFIGS:
            out.append((f"{name}+{w}" + ("@tuned" if config == "tuned" else ""), w, config))
    return out


def run_suite(
    *,
    quick: bool = False,
    budget_per_parameter: int | None = None,
    seed: int = 0,
    processes: int | None = None,
    controllers: Sequence[str] | None = None,
    progress: PhaseProgress | None = None,
) -> dict[str, Any]:
    """Tune, evaluate and return the machine-readable benchmark."""
    names = list(controllers) if controllers else list(REGISTRY)
    vehicles = (VehicleKind.OTTER, VehicleKind.MULTIROTOR) if quick else tuple(VehicleKind)
    situations = SITUATIONS_QUICK if quick else tuple(Situation)
    training = TRAINING_QUICK if quick else TRAINING
    factor = (
        (2 if quick else tune.BUDGET_PER_PARAMETER)
        if budget_per_parameter is None
        else (budget_per_parameter)
    )
    seeds = EVALUATION_SEEDS
    start, cpu0 = time.perf_counter(), time.process_time()

    def phase(name: str) -> Progress | None:
        return None if progress is None else (lambda i, n: progress(name, i, n))

    with Workers(processes) as pool:
        tuned = tune_all(
            names,
            pool=pool,
            training=training,
            vehicles=vehicles,
            quick=quick,
            budget_per_parameter=factor,
            seed=seed,
            progress=phase("tuning"),
        )
        tune_wall = time.perf_counter() - start
        specs = []
        for n in names:
            for kind in vehicles:
                if kind not in REGISTRY[n].vehicles:
                    continue
                for label, wrapper, config in labels_for(n):
                    params = (
                        defaults_for(n, kind) if config == "default" else tuned[(n, kind)].params
                    )
                    for sit in situations:
                        for s in seeds:
                            specs.append(
                                Spec(n, _params(dict(params)), sit, kind, s, quick, label, wrapper)
                            )
        outcomes = pool.map(specs, phase("evaluation"))
    wall = time.perf_counter() - start
    tuning_runs = sum(len(r.trials) for r in tuned.values()) * len(training)
    bench: dict[str, Any] = {
        "suite_version": SUITE_VERSION,
        "quick": quick,
        "seed": seed,
        "dt": DT,
        "evaluation_seeds": list(seeds),
        "training": [[str(s), k] for s, k in training],
        "tuning_situations": list(dict.fromkeys(str(s) for s, _ in training)),
        "budget_per_parameter": factor,
        "objective": tune.OBJECTIVE_TEXT,
        "nominal_link": NOMINAL_LINK,
        "situations": [str(s) for s in situations],
        "vehicles": [str(v) for v in vehicles],
        "wrappers": list(WRAPPERS),
        "controllers": {
            n: {
                "describes": REGISTRY[n].describes,
                "baseline": not is_subject(n),
                "defaults": REGISTRY[n].defaults,
                "space": {k: list(v) for k, v in REGISTRY[n].space.items()},
                "choices": {k: list(v) for k, v in tune.space_of(REGISTRY[n]).choices.items()},
                "tuned": {
                    str(k): {
                        "params": r.params,
                        "objective_default": r.default_score,
                        "objective_tuned": r.score,
                        "evaluations": len(r.trials),
                    }
                    for (nn, k), r in tuned.items()
                    if nn == n
                },
            }
            for n in names
        },
        "outcomes": [o.to_dict() for o in outcomes],
        "wall_time_s": {
            "tuning": round(tune_wall, 1),
            "evaluation": round(wall - tune_wall, 1),
            "total": round(wall, 1),
        },
        "runs": {
            "tuning": tuning_runs,
            "evaluation": len({s.key() for s in specs}),
            "total": tuning_runs + len({s.key() for s in specs}),
        },
        "cpu_time_s": {
            "workers": round(sum(o.cpu_time for o in outcomes), 1),
            "main": round(time.process_time() - cpu0, 1),
        },
    }
    bench["cells"] = cells(bench)
    bench["verdicts"] = verdicts(bench)
    return bench


# --------------------------------------------------------------------------- cells


def oracle(version: str = SUITE_VERSION) -> dict[str, dict[str, float]] | None:
    """The stored physical limit per column, ``oracle_v<version>.json`` next to this
    module ("vehicle/situation" → {"rms": m, ...}), or None when there is none."""
    f = resources.files("flexfollow.bench") / f"oracle_v{version}.json"
    if not f.is_file():
        return None
    data: dict[str, Any] = json.loads(f.read_text())
    columns: dict[str, dict[str, float]] = data.get("columns", data)  # as the oracle stores it
    return columns


def _interval(values: list[float]) -> dict[str, Any] | None:
    if not values:
        return None
    iv = stats.mean_ci(values)
    return {"mean": iv.mean, "lo": iv.lo, "hi": iv.hi, "n": iv.n}


def cells(bench: dict[str, Any]) -> list[dict[str, Any]]:
    """One record per (label, vehicle, situation): per metric the mean and 95 % t
    interval over the seeds where it is defined, collisions, failures and the
    ratio of the mean RMS error to the oracle's (None without an oracle)."""
    lim = oracle(bench["suite_version"])
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for o in bench["outcomes"]:
        groups.setdefault((o["label"], o["vehicle"], o["situation"]), []).append(o)
    out = []
    for (label, vehicle, sit), rows in groups.items():
        rows = sorted(rows, key=lambda o: o["seed"])
        ok = [o for o in rows if o["error"] is None]
        rec: dict[str, Any] = {
            "label": label,
            "controller": rows[0]["controller"],
            "wrapper": rows[0]["wrapper"],
            "vehicle": vehicle,
            "situation": sit,
            "seeds": [o["seed"] for o in rows],
            "collisions": sum(bool(o["collided"]) for o in rows),
            "failures": len(rows) - len(ok),
            "assembled": sum(o["assembly_time"] is not None for o in ok),
        }
        for m in METRICS:
            rec[m] = _interval([float(o[m]) for o in ok if o[m] is not None])
        rms = rec["rms_error"]
        ref = None if lim is None else lim.get(f"{vehicle}/{sit}", {}).get("rms")
        rec["oracle_rms"] = ref
        # a ratio to a limit of ~0 means nothing: below the oracle's floor, read the
        # difference (oracle.ratio)
        rec["oracle_ratio"] = oracle_ratio(rms["mean"], ref) if (rms and ref is not None) else None
        out.append(rec)
    return out


def _cell_value(c: dict[str, Any]) -> float:
    """Rank of a cell: mean RMS error; a failure or a collision never ranks best."""
    if c["failures"] or c["rms_error"] is None:
        return math.inf
    return float(c["rms_error"]["mean"]) + (1e6 if c["collisions"] else 0.0)


def _per_seed(bench: dict[str, Any], label: str, vehicle: str, sit: str) -> dict[int, Any]:
    return {
        o["seed"]: o
        for o in bench["outcomes"]
        if o["label"] == label and o["vehicle"] == vehicle and o["situation"] == sit
    }


def compare(bench: dict[str, Any], a: str, b: str, vehicle: str, sit: str) -> dict[str, Any]:
    """Verdict of label ``a`` against ``b`` in one column, over their common seeds
    (:func:`flexfollow.bench.stats.verdict`); a failed run counts as a collision."""
    ra, rb = _per_seed(bench, a, vehicle, sit), _per_seed(bench, b, vehicle, sit)
    common = sorted(set(ra) & set(rb))
    bad_a = sum(bool(ra[s]["collided"]) or ra[s]["rms_error"] is None for s in common)
    bad_b = sum(bool(rb[s]["collided"]) or rb[s]["rms_error"] is None for s in common)
    both = [s for s in common if ra[s]["rms_error"] is not None and rb[s]["rms_error"] is not None]
    va = [float(ra[s]["rms_error"]) for s in both]
    vb = [float(rb[s]["rms_error"]) for s in both]
    if not both:
        v = (
            stats.Verdict.TIE
            if bad_a == bad_b
            else (stats.Verdict.WIN if bad_a < bad_b else stats.Verdict.LOSS)
        )
        return {"verdict": str(v), "difference": None}
    v = stats.verdict(va, vb, a_collisions=bad_a, b_collisions=bad_b)
    d = stats.paired(va, vb)
    return {"verdict": str(v), "difference": {"mean": d.mean, "lo": d.lo, "hi": d.hi, "n": d.n}}


def verdicts(bench: dict[str, Any]) -> dict[str, Any]:
    """Per subject label (flexfollow's rows): against the single best baseline
    configuration per column, and against each baseline (its best configuration
    per column); plus how many columns are best or within reach of the best
    baseline (:func:`within_reach`)."""
    by_col: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for c in bench["cells"]:
        by_col.setdefault((c["vehicle"], c["situation"]), []).append(c)
    subjects = [
        lb for lb in dict.fromkeys(c["label"] for c in bench["cells"]) if is_subject(bench_name(lb))
    ]
    out: dict[str, Any] = {}
    for label in subjects:
        rows = []
        per: dict[str, dict[str, int]] = {}
        within = 0
        for vehicle in bench["vehicles"]:
            for sit in bench["situations"]:
                here = by_col.get((vehicle, sit), [])
                mine = next((c for c in here if c["label"] == label), None)
                base = [c for c in here if not is_subject(c["controller"])]
                if mine is None or not base:
                    continue
                best = min(base, key=_cell_value)
                res = compare(bench, label, best["label"], vehicle, sit)
                if within_reach(_cell_value(mine), _cell_value(best)) and not mine["collisions"]:
                    within += 1
                rows.append({"vehicle": vehicle, "situation": sit, "best": best["label"], **res})
                for ctrl in dict.fromkeys(_head(c["label"]) for c in base):
                    mine_b = min((c for c in base if _head(c["label"]) == ctrl), key=_cell_value)
                    r = compare(bench, label, mine_b["label"], vehicle, sit)["verdict"]
                    t = per.setdefault(ctrl, {"win": 0, "tie": 0, "loss": 0})
                    t[r] += 1
        tally = {"win": 0, "tie": 0, "loss": 0}
        for r in rows:
            tally[r["verdict"]] += 1
        out[label] = {
            "best_baseline": {"tally": tally, "columns": rows},
            "per_baseline": per,
            "within_5_percent": within,
        }
    return out


def tuning_tallies(bench: dict[str, Any]) -> dict[str, dict[str, dict[str, int]]]:
    """Per controller with a tuned row: its ``@tuned`` configuration against its
    defaults (:func:`compare`, paired over the seeds) in the training situations'
    columns (``"training"``: held-out seeds only) and in the held-out situations'
    (``"held_out"``). A tuner that generalises wins or ties in the held-out columns."""
    labels = {c["label"] for c in bench["cells"]}
    out: dict[str, dict[str, dict[str, int]]] = {}
    for name in dict.fromkeys(c["controller"] for c in bench["cells"]):
        if f"{name}@tuned" not in labels or name not in labels:
            continue
        t = {k: {"win": 0, "tie": 0, "loss": 0} for k in ("training", "held_out")}
        for vehicle in bench["vehicles"]:
            for sit in bench["situations"]:
                if not _per_seed(bench, name, vehicle, sit):
                    continue
                v = compare(bench, f"{name}@tuned", name, vehicle, sit)["verdict"]
                t["training" if sit in bench["tuning_situations"] else "held_out"][v] += 1
        out[name] = t
    return out


def _tuning_lines(bench: dict[str, Any]) -> list[str]:
    lines = [
        "## Does the tuning generalise?",
        "",
        "Each controller's tuned configuration against its own defaults, paired over the",
        "evaluation seeds (the verdict rule above): in the columns of the training",
        "situations (†, on seeds the tuner never saw) and in the held-out situations.",
        "",
        "| controller | training situations: wins / ties / losses "
        "| held out: wins / ties / losses |",
        "|---|---|---|",
    ]
    for name, t in tuning_tallies(bench).items():
        a, b = (
            " / ".join(str(t[k][v]) for v in ("win", "tie", "loss"))
            for k in ("training", "held_out")
        )
        lines.append(f"| {name} | {a} | {b} |")
    return [*lines, ""]


def _head(label: str) -> str:
    """A row label without its configuration tag: ``px4+safe@tuned`` → ``px4+safe``."""
    return label.split("@", 1)[0]


def bench_name(label: str) -> str:
    return label.split("@", 1)[0].split("+", 1)[0]


# --------------------------------------------------------------------------- report

_METRIC_TITLES = {
    "rms_error": ("RMS formation error", "m", 2),
    "p95_error": ("95th percentile of the formation error", "m", 2),
    "assembly_time": ("Time to assemble", "s", 0),
    "min_separation": ("Minimum separation to the leader", "m", 1),
    "effort": ("Control effort, mean |Δν|/Δt", "m/s²", 3),
}


def _fmt_ci(iv: dict[str, Any] | None, digits: int) -> str:
    if iv is None:
        return "—"
    text = f"{iv['mean']:.{digits}f}"
    if iv.get("hi") is not None:
        text += f" ± {iv['hi'] - iv['mean']:.{digits}f}"
    return text


def _fmt_ratio(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def summary(bench: dict[str, Any]) -> list[str]:
    """The tallies of every subject label, one paragraph."""
    parts = []
    n_cols = len(bench["vehicles"]) * len(bench["situations"])
    for label, v in bench["verdicts"].items():
        t = v["best_baseline"]["tally"]
        ratios = [
            c["oracle_ratio"]
            for c in bench["cells"]
            if c["label"] == label and c["oracle_ratio"] is not None
        ]
        limit = f"; median ratio to the oracle {float(np.median(ratios)):.2f}" if ratios else ""
        collisions = sum(c["collisions"] for c in bench["cells"] if c["label"] == label)
        parts.append(
            f"**{label}** against the best baseline per column: {_tally(t)}; best or "
            f"within 5 % (or 5 mm) of the best in {v['within_5_percent']} of {n_cols}; "
            f"{_count(collisions, 'collision', 'collisions')} in "
            f"{sum(len(c['seeds']) for c in bench['cells'] if c['label'] == label)} runs{limit}."
        )
    if oracle(bench["suite_version"]) is None:
        parts.append("No oracle is stored for this suite version yet: the ratio columns show —.")
    return [" ".join(parts), ""]


def _fixed() -> list[str]:
    """The parameters no controller's tuning searches, grouped by the registry's reason."""
    reasons: dict[str, dict[str, list[str]]] = {}
    for name, entry in REGISTRY.items():
        for key, p in entry.params.items():
            if not p.is_tuned:
                reasons.setdefault(p.fixed, {}).setdefault(key, []).append(name)
    lines = ["Not tuned (at their defaults):"]
    for why, keys in reasons.items():
        shown = [
            f"`{key}` of every controller"
            if len(names) == len(REGISTRY)
            else ", ".join(f"`{n}.{key}`" for n in names)
            for key, names in keys.items()
        ]
        lines.append(f"- {'; '.join(shown)}: {why}.")
    return lines


def _method(bench: dict[str, Any]) -> list[str]:
    training = ", ".join(f"{s} (seed {k})" for s, k in bench["training"])
    seeds = ", ".join(str(s) for s in bench["evaluation_seeds"])
    nl = bench["nominal_link"]
    return [
        "## Method",
        "",
        "**Situations.** Each vehicle type follows at its own cruise speed U and",
        "distance D (the tables' headers); the follower starts 2·D behind its slot and",
        "the evaluation window opens at t = 100 s (version 1: 150 s, every event 50 s",
        "later; the assembly-time table shows who is assembled by then; `--quick`",
        "halves every run after 100 s). Version 2 adds `moos_turn` (the",
        "MOOS-IvP BHV_Trail example: the leader runs north for 200 s, turns 90° to",
        "starboard and runs east; the follower at Ψ = 270°; at U = 2 m/s these are the",
        "example's literal 400 m legs, and the legs scale with U for the other vehicles)",
        "and `survey` (a three-leg lawnmower, legs of 130 s at U, 3·D apart, turning to",
        "starboard). The leader's motion does not depend on the follower, so it is",
        "simulated once per case and replayed exactly (bit-identical follower runs).",
        f"Simulation and guidance run at {1.0 / bench['dt']:g} Hz.",
        "",
        "**Seeds.** Every situation is random in three independent ways, each from its",
        "own seed stream: the follower's start (within 0.2·D of the nominal start,",
        "heading within ±20°); the leader link where the situation has none of its own",
        f"({nl['rate_hz']:g} Hz, {nl['latency']:g} s latency, {nl['loss']:.0%} loss, "
        f"{nl['sigma']:g} m white position noise per axis, {nl['velocity_std']:g} m/s",
        "velocity noise); and a zero-mean Gauss-Markov current (marine, σ = 0.05 m/s,",
        "T = 300 s) or gust field (multirotor, σ = 0.5 m/s, T = 10 s) on top of the",
        f"situation's own mean flow. Every cell is evaluated on seeds {seeds}.",
        "",
        "**Tuning** (`flexfollow.bench.tune`). CMA-ES (the `cma` package) over every",
        "parameter and option of each controller's registry entry that has a tuning",
        'range or is a tuned option ("tuned over" in docs/scenarios.md; the rest, listed',
        "below with the registry's reason, stay at their defaults), in the unit cube",
        "(log scale for ranges spanning a decade or more; a categorical option splits",
        "its coordinate into equal bins, one per choice, so the budget is not split",
        "between categories); σ₀ = 0.25, starting from the defaults, with",
        f"{bench['budget_per_parameter']} evaluations per parameter (rounded up to whole",
        "CMA-ES generations). CMA-ES needs no gradient, tolerates the non-smooth",
        "objective of a closed-loop simulation and is invariant to the scaling of the",
        "ranges; Optuna's TPE would spend its first ten trials on random sampling, most",
        "of an 8·n budget for a one- or two-parameter baseline. Objective:",
        f"{bench.get('objective', 'the mean RMS/D over the training runs, +5 per collision')}.",
        "No tracking gain buys a collision; the log (of the geometric mean) makes the",
        "same relative improvement count the same in every training run, as the",
        "verdicts, which compare within a column, count it. Training set:",
        f"{training}; every other situation, and every evaluation seed, is held out.",
        "Until 2026-12-18 the objective was the plain mean of RMS / D (+5 per collision)",
        "over sharp_turn, steps and degraded_link: the largest-error run decided, and",
        "tuned flexfollow came out 3-4 times worse than its defaults in the steady-state",
        "columns (straight, sustained turn, cross current) and, by the verdict rule below,",
        "won 5 of the 44 columns against its defaults and lost 21, while every baseline's",
        "tuning won more columns than it lost. cross_current joined the training set then,",
        "chosen because of that",
        'result, and so left the held-out columns; the table "Does the tuning',
        "generalise?\" below shows every controller's tuned configuration against its",
        "defaults under this rule. The earlier run's tables are in git history.",
        "The tuned configuration is the best evaluated, the defaults included. The",
        "same tuner is `flexfollow tune SCENARIO`.",
        "",
        *_fixed(),
        "",
        "**Statistics** (`flexfollow.bench.stats`). Cells show the mean ± the half-width",
        "of the 95 % Student-t interval over the seeds (with 5 seeds a bootstrap has 126",
        "distinct resamples and under-covers; the t interval is exact for normal errors).",
        "A verdict compares two configurations in a column by the paired differences of",
        "their RMS errors over the common seeds (both see the same noise seed for seed):",
        "a configuration that collided in any seed loses against one that never did;",
        "otherwise it wins when the t interval of the mean difference lies below zero,",
        f"loses when it lies above, with |mean| ≥ {stats.TIE_FLOOR:g} m, and ties otherwise.",
        "Best baseline = the baseline configuration (defaults or tuned) with the lowest",
        "mean RMS error and no collision (the lowest mean if every one collided); per",
        "baseline = that baseline's better configuration in the column (a wrapped",
        "baseline, `name+wrapper`, counts as a baseline of its own).",
        "",
        "**Scores** (`flexfollow.bench.runner`), from the true leader state: RMS, 95th",
        "percentile and max of the formation error over the window; time to assemble",
        "(the first time from which the error stays within max(1 m, 0.05·D) for 20 s,",
        "before the situation's first event; (k/5) = assembled in k seeds); minimum separation",
        "to the leader over the whole run (✗ = below the collision radius, with the",
        "number of seeds); control effort, the mean |Δν|/Δt of the set-point over the",
        "window. Ratio to the oracle: the mean RMS error over the oracle's RMS error for",
        "the column (the physical limit, `oracle_v<version>.json`).",
        "",
        "**Speed.** The leader's motion is simulated once per (situation, vehicle, seed)",
        "and replayed; runs go to a persistent pool of one worker process per core in",
        "small chunks, and identical runs (a tuned configuration equal to the defaults)",
        "run once. Simulation and guidance run at 10 Hz (version 1: 20 Hz); on the",
        "sharp-turn and steps cases the RMS errors at 10 Hz and 20 Hz agree within 1 %",
        "for every vehicle and controller tried, one chaotic AUV case aside, at half",
        "the cost. Progress goes to stderr: a bar on a terminal, plain lines otherwise.",
        "",
        "**Wrappers.** Rows `<baseline>+<wrapper>` (e.g. a safety filter) appear for each",
        "entry of `flexfollow.bench.runner.WRAPPERS`, with the baseline's defaults",
        "(`suite.WRAPPED_CONFIGS`); the tuning does not see the wrapper."
        + ("" if bench["wrappers"] else " None is registered in this run."),
        "",
    ]


def markdown(bench: dict[str, Any]) -> str:
    """docs/benchmark.md from the machine-readable benchmark."""
    runs = bench["runs"]
    wt = bench["wall_time_s"]
    n_seeds = len(bench["evaluation_seeds"])
    lines = [
        "# Formation benchmark",
        "",
        "flexfollow's law against the follow modes people use today, on the same",
        "vehicles and situations. Regenerate with `flexfollow bench --out docs` (full)",
        "or `flexfollow bench --quick` (the CI subset). Machine-readable: `benchmark.json`.",
        "",
        f"Suite version {bench['suite_version']}, {'quick' if bench['quick'] else 'full'} run: "
        f"{runs['total']} simulations ({runs['tuning']} tuning, {runs['evaluation']} evaluation) "
        f"in {wt['total']:.0f} s wall ({wt['tuning']:.0f} s tuning), "
        f"{bench['cpu_time_s']['workers']:.0f} s of CPU time in the evaluation simulations "
        "(the tuning's are not counted).",
        "",
        "![Held-out summary](benchmark.png)",
        "",
        "## Summary",
        "",
        *summary(bench),
        *_method(bench),
    ]
    cells_by = {(c["label"], c["vehicle"], c["situation"]): c for c in bench["cells"]}
    sits = bench["situations"]
    mark = {s: s + (" †" if s in bench["tuning_situations"] else "") for s in sits}
    lim = oracle(bench["suite_version"])
    for vehicle in bench["vehicles"]:
        labels = list(dict.fromkeys(c["label"] for c in bench["cells"] if c["vehicle"] == vehicle))
        prof = PROFILES[VehicleKind(vehicle)]
        lines += [
            f"## {vehicle}",
            "",
            f"D = {prof.distance:g} m at Ψ = {prof.bearing:g}°, leader at {prof.cruise:g} m/s, "
            f"u_max = {prof.u_max:g} m/s, set-point delay {prof.delay:g} s, "
            f"collision radius {prof.collision_radius:g} m. † = a tuning situation.",
            "",
        ]
        for metric, (title, unit, digits) in _METRIC_TITLES.items():
            ci = metric == "rms_error"
            lines += [
                f"{title} [{unit}], mean"
                + (
                    f" ± 95 % half-width over {n_seeds} seeds; **bold** = "
                    "best mean without collision; ✗k = collided in k seeds:"
                    if ci
                    else f" over {n_seeds} seeds:"
                ),
                "",
                "| controller | " + " | ".join(mark[s] for s in sits) + " |",
                "|---" * (len(sits) + 1) + "|",
            ]
            best = {}
            for s in sits:
                col = [cells_by[(lb, vehicle, s)] for lb in labels if (lb, vehicle, s) in cells_by]
                best[s] = min((_cell_value(c) for c in col), default=math.inf)
            for label in labels:
                row = []
                for s in sits:
                    c = cells_by.get((label, vehicle, s))
                    if c is None:
                        row.append("—")
                        continue
                    text = (
                        _fmt_ci(c[metric], digits)
                        if ci
                        else ("—" if c[metric] is None else f"{c[metric]['mean']:.{digits}f}")
                    )
                    if metric == "assembly_time" and c["assembled"] < len(c["seeds"]):
                        text += f" ({c['assembled']}/{len(c['seeds'])})"
                    if ci and c["collisions"]:
                        text += f" ✗{c['collisions']}"
                    if ci and c["failures"]:
                        text += f" (failed {c['failures']})"
                    if (
                        ci
                        and math.isfinite(best[s])
                        and best[s] < 1e6
                        and (_cell_value(c) == best[s])
                    ):
                        text = f"**{text}**"
                    row.append(text)
                lines.append(f"| {label} | " + " | ".join(row) + " |")
            if ci:
                refs = [
                    "—"
                    if lim is None or f"{vehicle}/{s}" not in lim
                    else f"{lim[f'{vehicle}/{s}']['rms']:.2f}"
                    for s in sits
                ]
                lines.append("| *oracle (physical limit)* | " + " | ".join(refs) + " |")
            lines.append("")
    lines += _verdict_lines(bench)
    lines += _tuning_lines(bench)
    lines += _reading()
    lines += _controllers(bench)
    return "\n".join(lines)


def _count(n: int, one: str, many: str) -> str:
    """``n`` and the noun in its number: "1 win", "2 wins"."""
    return f"{n} {one if n == 1 else many}"


def _tally(t: dict[str, int]) -> str:
    """A win / tie / loss tally in words."""
    plural = (("win", "wins"), ("tie", "ties"), ("loss", "losses"))
    return ", ".join(_count(t[one], one, many) for one, many in plural)


def _verdict_lines(bench: dict[str, Any]) -> list[str]:
    cells_by = {(c["label"], c["vehicle"], c["situation"]): c for c in bench["cells"]}
    lines = ["## Where flexfollow wins, ties and loses", ""]
    for label, v in bench["verdicts"].items():
        t = v["best_baseline"]["tally"]
        lines += [
            f"**{label}** against the best baseline per column: {_tally(t)} "
            f"(RMS error [m], mean ± 95 % half-width; Δ = paired "
            "mean difference and its 95 % interval; ÷ oracle = ratio to the physical limit).",
            "",
            "| vehicle | situation | flexfollow | ÷ oracle | best baseline | ÷ oracle | Δ [m] "
            "| verdict |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in v["best_baseline"]["columns"]:
            mine = cells_by[(label, r["vehicle"], r["situation"])]
            best = cells_by[(r["best"], r["vehicle"], r["situation"])]
            d = r["difference"]
            dtext = (
                "—"
                if d is None or d["lo"] is None
                else (f"{d['mean']:+.2f} [{d['lo']:+.2f}, {d['hi']:+.2f}]")
            )
            sit = r["situation"] + (" †" if r["situation"] in bench["tuning_situations"] else "")

            def cell(c: dict[str, Any]) -> str:
                text = _fmt_ci(c["rms_error"], 2)
                return text + (f" ✗{c['collisions']}" if c["collisions"] else "")

            lines.append(
                f"| {r['vehicle']} | {sit} | {cell(mine)} | {_fmt_ratio(mine['oracle_ratio'])} "
                f"| {r['best']}: {cell(best)} | {_fmt_ratio(best['oracle_ratio'])} | {dtext} "
                f"| {r['verdict']} |"
            )
        lines += [
            "",
            f"**{label}** against each baseline (its better configuration per column):",
            "",
            "| baseline | wins | ties | losses |",
            "|---|---|---|---|",
        ]
        for ctrl, tt in v["per_baseline"].items():
            lines.append(f"| {ctrl} | {tt['win']} | {tt['tie']} | {tt['loss']} |")
        lines.append("")
    return lines


def _reading() -> list[str]:
    return [
        "## Reading the tables",
        "",
        "- The slot asked for is relative to the leader's *course over ground* (the",
        "  design convention of `Formation`). ArduPilot rotates its offset by the lead's",
        "  *heading* (FOLL_OFS_TYPE 1) and MOOS Trail by the contact heading. Where the",
        "  leader crabs (`cross_current`: about 17° for the marine leaders), their own",
        "  slot lies D·2·sin(β/2) ≈ 0.3·D from the one asked for: that column measures",
        "  this design choice as much as tracking, and it is what a user of those modes",
        "  gets in a cross current.",
        "- A leader slower than 0.3 m/s has no course: the slot stays in the course",
        "  of its last faster sample, which continues the same frame without a jump.",
        "  The law (G23), ArduPilot and MOOS Trail hold a stopped leader's *heading*;",
        "  where a current turns its course as it slows (`stop_restart`), they are",
        "  scored off by 2·D·sin(Δ/2) for the stop, as in `cross_current`",
        "  (`benchmarks/stopped_frame.py --configs` scores every configuration both",
        "  ways).",
        "- The AUV cannot hover: in `stop_restart` its leader slows to the minimum",
        "  speed (0.5 m/s) instead of stopping.",
        "- MOOS Trail stops correcting inside its `radius` (shadow region): by design it",
        "  holds the slot only to within that radius.",
        "- PX4 Follow-Target runs on the multirotor only, MOOS Trail on the marine",
        "  vehicles only; the others run everywhere.",
        "- A tie means the seeds cannot tell the two apart at 95 %, not that they are",
        "  equal; the intervals are over 5 seeds and widen where the runs scatter.",
        "- An `@tuned` row is one draw of the tuner, not a fixed property of the",
        "  controller: CMA-ES is seeded, but its path follows the objective to the last",
        "  bit, and closed-loop runs amplify last-bit differences of the arithmetic, so",
        "  a code change that moves the default runs by 1e-15 can move a tuned",
        "  configuration and its row (README, Performance, gives a measured case). The",
        "  default rows do not depend on the tuner.",
        "- The evaluation seeds are held out from every controller's tuning, but not",
        "  from the development of flexfollow's law: each rule of the slot profile was",
        "  kept or dropped by its effect on these seeds (`benchmarks/law_columns.py`,",
        "  docs/guidance-law.md §8). [benchmark-fresh-seeds.md](benchmark-fresh-seeds.md)",
        "  (`benchmarks/fresh_seeds.py`) runs every configuration above again, as",
        "  stored, on seeds nothing had used: read its figures as the unbiased ones.",
        "",
    ]


def _controllers(bench: dict[str, Any]) -> list[str]:
    lines = ["## Controllers", ""]
    for n, c in bench["controllers"].items():
        defaults = ", ".join(f"{k} = {_v(v)}" for k, v in c["defaults"].items())
        lines.append(f"- **{n}**: {c['describes']}. Defaults: {defaults}.")
        for vehicle, t in c["tuned"].items():
            tuned = ", ".join(f"{k} = {_v(v)}" for k, v in t["params"].items())
            lines.append(
                f"  - {vehicle}: {tuned} (objective {t['objective_default']:.3f} → "
                f"{t['objective_tuned']:.3f}, {t['evaluations']} evaluations)"
            )
    lines.append("")
    return lines


def _v(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def write(bench: dict[str, Any], out_dir: Path) -> list[Path]:
    """``benchmark.json``, ``benchmark.md`` and ``benchmark.png`` into ``out_dir``."""
    from flexfollow.plots import save

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "benchmark.json").write_text(json.dumps(bench, indent=1) + "\n")
    (out_dir / "benchmark.md").write_text(markdown(bench))
    save(figure(bench), out_dir / "benchmark.png")
    return [out_dir / n for n in ("benchmark.json", "benchmark.md", "benchmark.png")]


def figure(bench: dict[str, Any]) -> Any:
    """Bars: mean RMS error / D over the held-out situations, per controller and vehicle
    (collisions and failures scored as in the tuning, :func:`score`)."""
    from matplotlib.figure import Figure

    held_out = [s for s in bench["situations"] if s not in bench["tuning_situations"]]
    labels = list(dict.fromkeys(o["label"] for o in bench["outcomes"]))
    vehicles = bench["vehicles"]
    fig = Figure(figsize=(max(8.0, 1.2 * len(labels)), 4.5), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(vehicles))
    for j, vehicle in enumerate(vehicles):
        values = []
        for label in labels:
            rows = [
                Outcome(**o)
                for o in bench["outcomes"]
                if o["label"] == label
                and o["vehicle"] == vehicle
                and (o["situation"] in held_out or not held_out)
            ]
            values.append(float(np.mean([score(o) for o in rows])) if rows else np.nan)
        x = np.arange(len(labels)) + (j - (len(vehicles) - 1) / 2) * width
        ax.bar(x, values, width, label=vehicle)
    ax.set_xticks(np.arange(len(labels)), labels, rotation=30, ha="right")
    ax.set_ylabel("mean RMS error / D (+5 per collision)")
    ax.set_yscale("log")
    ax.set_title("Held-out situations, evaluation seeds" if held_out else "All situations")
    ax.legend()
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def plan(
    *, quick: bool = False, budget_per_parameter: int | None = None
) -> list[tuple[str, VehicleKind, Situation, int, int]]:
    """What :func:`run_suite` simulates: (controller, vehicle, situation, seed
    count, runs) rows, tuning and evaluation together (before identical runs
    are merged, so an upper bound by the evaluations of unchanged defaults)."""
    from collections import Counter

    vehicles = (VehicleKind.OTTER, VehicleKind.MULTIROTOR) if quick else tuple(VehicleKind)
    situations = SITUATIONS_QUICK if quick else tuple(Situation)
    training = TRAINING_QUICK if quick else TRAINING
    factor = (2 if quick else tune.BUDGET_PER_PARAMETER) if budget_per_parameter is None else (
        budget_per_parameter)  # fmt: skip
    count: Counter[tuple[str, VehicleKind, Situation]] = Counter()
    for n in REGISTRY:
        space = tune.space_of(REGISTRY[n])
        evals = tune.planned_evaluations(tune.Problem(n, space, {}, factor * space.dimension))
        for kind in vehicles:
            if kind not in REGISTRY[n].vehicles:
                continue
            for sit, _ in training:
                count[(n, kind, sit)] += evals
            for sit in situations:
                count[(n, kind, sit)] += len(labels_for(n)) * len(EVALUATION_SEEDS)
    return [(n, k, s, len(EVALUATION_SEEDS), c) for (n, k, s), c in count.items()]
