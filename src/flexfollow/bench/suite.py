"""The formation benchmark: tune every controller the same way, run the suite, report.

Procedure (the same for every controller, so none gets more care):

1. **Tuning**, per controller *and vehicle type*, on the tuning subset
   (:data:`~flexfollow.bench.situations.TUNING_SITUATIONS`): the controller's
   defaults plus ``budget − 1`` candidates drawn from its parameter ranges by
   a seeded random search (log-uniform for ranges spanning a decade or more).
   The objective is the mean over those runs of RMS formation error / D, plus
   5 per collision and 10 per failed or unscored run. The best candidate is
   the controller's *tuned* configuration for that vehicle.
2. **Evaluation**: defaults and tuned configurations on every situation and
   vehicle; the tuning situations are reported too but marked, and the
   held-out ones carry the comparison.
3. **Report**: ``benchmark.json`` (every outcome) and ``docs/benchmark.md``
   (tables: controller × situation per vehicle, best per column in bold).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from flexfollow.bench.controllers import REGISTRY
from flexfollow.bench.runner import Outcome, Spec, run_many
from flexfollow.bench.situations import (
    PROFILES,
    SITUATIONS_QUICK,
    SUITE_VERSION,
    TUNING_SITUATIONS,
    Situation,
    VehicleKind,
)


def objective(outcomes: Iterable[Outcome]) -> float:
    """Mean of RMS error / D (+5 per collision, +10 per failed run)."""
    scores = []
    for o in outcomes:
        d = PROFILES[VehicleKind(o.vehicle)].distance
        if o.error is not None or o.rms_error is None or not math.isfinite(o.rms_error):
            scores.append(10.0)
            continue
        scores.append(o.rms_error / d + (5.0 if o.collided else 0.0))
    return float(np.mean(scores)) if scores else math.inf


def candidates(name: str, budget: int, seed: int) -> list[dict[str, float]]:
    """The defaults, then ``budget − 1`` seeded random draws from the ranges."""
    entry = REGISTRY[name]
    rng = np.random.default_rng(np.random.SeedSequence([seed, *map(ord, name)]))
    defaults = cast(dict[str, float], entry.defaults)  # categorical values are not tuned here
    out = [dict(defaults)]
    for _ in range(max(0, budget - 1)):
        c = dict(defaults)
        for key, (lo, hi) in entry.space.items():
            if lo > 0.0 and hi / lo >= 10.0:
                v = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
            else:
                v = float(rng.uniform(lo, hi))
            c[key] = float(round(v)) if key in entry.integer else v
        out.append(c)
    return out


@dataclass(frozen=True)
class Tuned:
    controller: str
    vehicle: VehicleKind
    params: dict[str, float]
    score: float
    default_score: float
    trials: list[tuple[dict[str, float], float]]


def tune_all(
    names: Sequence[str],
    *,
    budget: int,
    seed: int = 0,
    quick: bool = False,
    vehicles: Sequence[VehicleKind] = tuple(VehicleKind),
    processes: int | None = None,
) -> dict[tuple[str, VehicleKind], Tuned]:
    """Tune every (controller, vehicle) pair in one parallel batch, same budget each."""
    specs: list[Spec] = []
    index: list[tuple[str, VehicleKind, int]] = []
    cands = {n: candidates(n, budget, seed) for n in names}
    for n in names:
        for kind in vehicles:
            if kind not in REGISTRY[n].vehicles:
                continue
            for ci, c in enumerate(cands[n]):
                for sit in TUNING_SITUATIONS:
                    specs.append(Spec(n, tuple(sorted(c.items())), sit, kind, seed, quick, n))
                    index.append((n, kind, ci))
    outcomes = run_many(specs, processes)
    grouped: dict[tuple[str, VehicleKind, int], list[Outcome]] = {}
    for o, key in zip(outcomes, index, strict=True):
        grouped.setdefault(key, []).append(o)
    out: dict[tuple[str, VehicleKind], Tuned] = {}
    for n in names:
        for kind in vehicles:
            if kind not in REGISTRY[n].vehicles:
                continue
            scored = [(c, objective(grouped[(n, kind, ci)])) for ci, c in enumerate(cands[n])]
            best = min(scored, key=lambda cs: cs[1])
            out[(n, kind)] = Tuned(n, kind, best[0], best[1], scored[0][1], scored)
    return out


def run_suite(
    *,
    quick: bool = False,
    budget: int | None = None,
    seed: int = 0,
    processes: int | None = None,
    controllers: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Tune, evaluate and return the machine-readable benchmark."""
    names = list(controllers) if controllers else list(REGISTRY)
    vehicles = (VehicleKind.OTTER, VehicleKind.MULTIROTOR) if quick else tuple(VehicleKind)
    situations = SITUATIONS_QUICK if quick else tuple(Situation)
    budget = (4 if quick else 12) if budget is None else budget
    start = time.perf_counter()
    tuned = tune_all(names, budget=budget, seed=seed, quick=quick, vehicles=vehicles,
                     processes=processes)  # fmt: skip
    tune_wall = time.perf_counter() - start
    specs = []
    for n in names:
        for sit in situations:
            for kind in vehicles:
                if kind not in REGISTRY[n].vehicles:
                    continue
                for label, params in (
                    (n, cast(dict[str, float], REGISTRY[n].defaults)),
                    (f"{n}@tuned", tuned[(n, kind)].params),
                ):
                    specs.append(Spec(n, tuple(sorted(params.items())), sit, kind, seed, quick,
                                      label))  # fmt: skip
    outcomes = run_many(specs, processes)
    return {
        "suite_version": SUITE_VERSION,
        "quick": quick,
        "seed": seed,
        "budget_per_controller": budget,
        "tuning_situations": [str(s) for s in TUNING_SITUATIONS],
        "situations": [str(s) for s in situations],
        "vehicles": [str(v) for v in vehicles],
        "controllers": {
            n: {
                "describes": REGISTRY[n].describes,
                "defaults": REGISTRY[n].defaults,
                "tuned": {
                    str(k): {
                        "params": t.params,
                        "objective_default": t.default_score,
                        "objective_tuned": t.score,
                    }
                    for (nn, k), t in tuned.items()
                    if nn == n
                },
            }
            for n in names
        },
        "outcomes": [o.to_dict() for o in outcomes],
        "wall_time_s": {
            "tuning": round(tune_wall, 1),
            "evaluation": round(time.perf_counter() - start - tune_wall, 1),
        },
        "runs": len(specs) + sum(len(t.trials) * len(TUNING_SITUATIONS) for t in tuned.values()),
    }


def summary(bench: dict[str, Any]) -> list[str]:
    """How often each controller is best in a column, and flexfollow's tally."""
    wins: dict[str, int] = {}
    columns = 0
    for vehicle in bench["vehicles"]:
        for sit in bench["situations"]:
            here = [
                o for o in bench["outcomes"] if o["vehicle"] == vehicle and o["situation"] == sit
            ]
            if not here:
                continue
            columns += 1
            best = min(here, key=lambda o: _cell(o)[0])
            wins[best["controller"]] = wins.get(best["controller"], 0) + 1
    ranked = ", ".join(f"{n} {k}" for n, k in sorted(wins.items(), key=lambda kv: -kv[1]))
    lines = [f"**Summary.** Best RMS error per column (vehicle × situation, {columns} columns, "
             f"any configuration): {ranked}."]  # fmt: skip
    for label, line in _tallies(bench).items():
        lines.append(f"{label} against the best baseline there: {line}.")
    return [" ".join(lines), ""]


def _tallies(bench: dict[str, Any]) -> dict[str, str]:
    out = {}
    for line in verdict(bench):
        if line.startswith("**flexfollow"):
            label, rest = line.split("**: ", 1)
            out[label.strip("*")] = rest.rstrip(".")
    return out


TIE_BAND = 0.10
"""Within ±10 % of the best baseline's RMS error counts as a tie ..."""
TIE_FLOOR = 0.1
"""... or within 0.1 m of it (sub-decimetre differences are noise, not skill)."""


def verdict(bench: dict[str, Any]) -> list[str]:
    """Win / tie / lose of flexfollow (defaults, and tuned) against the best baseline
    per vehicle and situation: a collision loses; otherwise within ±10 % of the
    best baseline's RMS error is a tie."""
    outcomes = bench["outcomes"]
    lines = [
        "## Where flexfollow wins, ties and loses",
        "",
        "Per vehicle and situation, flexfollow's RMS error against the best of all",
        "baseline configurations (defaults and tuned) there; a collision loses, within",
        f"±{TIE_BAND:.0%} (or {TIE_FLOOR:g} m) of the best baseline is a tie; a baseline",
        "that collided does not count as best. † = a tuning situation.",
        "",
    ]
    for label in ("flexfollow", "flexfollow@tuned"):
        tally = {"win": 0, "tie": 0, "lose": 0}
        rows = []
        for vehicle in bench["vehicles"]:
            for sit in bench["situations"]:
                here = [o for o in outcomes if o["vehicle"] == vehicle and o["situation"] == sit]
                mine = next((o for o in here if o["label"] == label), None)
                others = [o for o in here if o["controller"] != "flexfollow"]
                if mine is None or not others:
                    continue
                best = min(others, key=lambda o: _cell(o)[0])
                v_mine, t_mine = _cell(mine)
                v_best, t_best = _cell(best)
                if mine["collided"] or not math.isfinite(v_mine):
                    result = "lose"
                elif abs(v_mine - v_best) <= max(TIE_BAND * v_best, TIE_FLOOR):
                    result = "tie"
                elif v_mine < v_best:
                    result = "win"
                else:
                    result = "lose"
                tally[result] += 1
                mark = " †" if sit in bench["tuning_situations"] else ""
                rows.append(f"| {vehicle} | {sit}{mark} | {t_mine} | {best['label']}: {t_best} "
                            f"| {result} |")  # fmt: skip
        lines += [
            f"**{label}**: {tally['win']} wins, {tally['tie']} ties, {tally['lose']} losses.",
            "",
            "| vehicle | situation | flexfollow [m] | best baseline [m] | verdict |",
            "|---|---|---|---|---|",
            *rows,
            "",
        ]
    return lines


def _cell(o: dict[str, Any]) -> tuple[float, str]:
    if o["error"] is not None or o["rms_error"] is None:
        return math.inf, "failed"
    text = f"{o['rms_error']:.2f}"
    if o["collided"]:
        text += " ✗"
    return o["rms_error"] + (1e6 if o["collided"] else 0.0), text


def markdown(bench: dict[str, Any]) -> str:
    """docs/benchmark.md from the machine-readable benchmark."""
    lines = [
        "# Formation benchmark",
        "",
        "flexfollow's law against the follow modes people use today, on the same",
        "vehicles and situations. Regenerate with `flexfollow bench` (full) or",
        "`flexfollow bench --quick` (the CI subset). Machine-readable: `benchmark.json`.",
        "",
        f"Suite version {bench['suite_version']}, seed {bench['seed']}, "
        f"{'quick' if bench['quick'] else 'full'} run, {bench['runs']} simulations "
        f"(tuning {bench['wall_time_s']['tuning']} s, evaluation "
        f"{bench['wall_time_s']['evaluation']} s wall).",
        "",
        "Cells: RMS formation error [m] over the evaluation window, measured from",
        "the *true* leader state (`flexfollow.bench.runner`); ✗ = came closer to the",
        "leader than the collision radius; **bold** = best in the column (a collision",
        "never wins). `name@tuned` = after the common tuning procedure: for each "
        f"controller and vehicle, {bench['budget_per_controller']} candidate parameter sets "
        "(the defaults and seeded random draws from the ranges below), each run on "
        f"{', '.join(bench['tuning_situations'])} (columns marked †, so read the others "
        "for held-out performance).",
        "",
        "![Held-out summary](benchmark.png)",
        "",
        *summary(bench),
    ]
    outcomes = bench["outcomes"]
    for vehicle in bench["vehicles"]:
        rows = [o for o in outcomes if o["vehicle"] == vehicle]
        labels = list(dict.fromkeys(o["label"] for o in rows))
        sits = bench["situations"]
        prof = PROFILES[VehicleKind(vehicle)]
        lines += [
            f"## {vehicle}",
            "",
            f"D = {prof.distance:g} m at Ψ = {prof.bearing:g}°, leader at {prof.cruise:g} m/s, "
            f"u_max = {prof.u_max:g} m/s, set-point delay {prof.delay:g} s, "
            f"collision radius {prof.collision_radius:g} m.",
            "",
        ]
        header = (
            "| controller | "
            + " | ".join(s + (" †" if s in bench["tuning_situations"] else "") for s in sits)
            + " |"
        )
        lines += [header, "|---" * (len(sits) + 1) + "|"]
        best: dict[str, float] = {}
        for s in sits:
            vals = [_cell(o)[0] for o in rows if o["situation"] == s]
            best[s] = min(vals) if vals else math.inf
        for label in labels:
            cells = []
            for s in sits:
                o = next((o for o in rows if o["label"] == label and o["situation"] == s), None)
                if o is None:
                    cells.append("—")
                    continue
                v, text = _cell(o)
                cells.append(
                    f"**{text}**" if v == best[s] and math.isfinite(v) and v < 1e6 else text
                )
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += verdict(bench)
    lines += [
        "## Reading the tables",
        "",
        "- The slot asked for is relative to the leader's *course over ground* (the",
        "  design convention of `Formation`). ArduPilot rotates its offset by the lead's",
        "  *heading* (FOLL_OFS_TYPE 1) and MOOS Trail by the contact heading. Where the",
        "  leader crabs (`cross_current`: about 17° for the marine leaders), their own",
        "  slot lies D·2·sin(β/2) ≈ 0.3·D from the one asked for: that column measures",
        "  this design choice as much as tracking, and it is what a user of those modes",
        "  gets in a cross current.",
        "- The AUV cannot hover: in `stop_restart` its leader slows to the minimum",
        "  speed (0.5 m/s) instead of stopping.",
        "- MOOS Trail stops correcting inside its `radius` (shadow region): by design it",
        "  holds the slot only to within that radius.",
        "- PX4 Follow-Target runs on the multirotor only, MOOS Trail on the marine",
        "  vehicles only; the others run everywhere.",
        "",
        "## Controllers",
        "",
    ]
    for n, c in bench["controllers"].items():
        defaults = ", ".join(f"{k} = {v:.3g}" for k, v in c["defaults"].items())
        lines.append(f"- **{n}**: {c['describes']}. Defaults: {defaults}.")
        for vehicle, t in c["tuned"].items():
            tuned = ", ".join(f"{k} = {v:.3g}" for k, v in t["params"].items())
            lines.append(f"  - {vehicle}: {tuned} (objective {t['objective_default']:.3f} → "
                         f"{t['objective_tuned']:.3f})")  # fmt: skip
    lines.append("")
    return "\n".join(lines)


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
    (collisions and failures count as in the tuning objective)."""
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
                if o["label"] == label and o["vehicle"] == vehicle
                and (o["situation"] in held_out or not held_out)
            ]  # fmt: skip
            values.append(objective(rows) if rows else np.nan)
        x = np.arange(len(labels)) + (j - (len(vehicles) - 1) / 2) * width
        ax.bar(x, values, width, label=vehicle)
    ax.set_xticks(np.arange(len(labels)), labels, rotation=30, ha="right")
    ax.set_ylabel("mean RMS error / D (+5 per collision)")
    ax.set_yscale("log")
    ax.set_title("Held-out situations" if held_out else "All situations")
    ax.legend()
    ax.grid(True, axis="y", alpha=0.3)
    return fig
