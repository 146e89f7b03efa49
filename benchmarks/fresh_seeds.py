"""The stored benchmark's verdicts again, on seeds nobody has looked at.

``flexfollow bench`` tunes every controller on its training runs (seeds
1001-1004) and evaluates on seeds 0-4. The baselines never see those five
seeds before the evaluation, but flexfollow's law was developed against them:
the slot profile's rules G23-G27 were each kept or dropped by their effect on
``benchmarks/law_columns.py``, which runs seeds 0-4 (docs/guidance-law.md §8).
A law fitted to its test seeds would look better there than anywhere else.

This script answers that. It takes every configuration of
``docs/benchmark.json`` as stored (defaults, tuned parameters, wrappers; no
re-tuning), runs it in every column on fresh seeds (default 100-104, used by
no test, doc or development run before this script), and scores them with the
benchmark's own code (:func:`flexfollow.bench.suite.cells` and
:func:`~flexfollow.bench.suite.verdicts`: paired 95 % intervals, any collision
loses). It prints, for each of flexfollow's configurations, the tally against
the best baseline per column and the columns within 5 % of it, next to the
stored run's; the columns whose verdict changed; and the law's count by the
rule of ``benchmarks/law_columns.py`` (the default law against the best
non-colliding baseline, on the 36 columns of suite v1), each seed set against
the baselines on the same seeds.

After the first run, seeds 100 and 103 were looked at to explain the Otter's
stop_restart column (README, "Which profile"); no rule of the law was changed
on them. A rule changed from now on must be confirmed on seeds nothing has used,
200-204 say (``--seeds``), not on these.

Run (about 20 minutes on 2 idle cores: 4180 runs)::

    nice -n 10 .venv/bin/python benchmarks/fresh_seeds.py \
        --json docs/benchmark-fresh-seeds.json --markdown docs/benchmark-fresh-seeds.md
    # the report again from the stored outcomes, no runs:
    .venv/bin/python benchmarks/fresh_seeds.py --reuse docs/benchmark-fresh-seeds.json \
        --markdown docs/benchmark-fresh-seeds.md

Both files describe the configurations of one ``docs/benchmark.json``: a test
checks that they match it, so a new ``flexfollow bench --out docs`` needs a new
fresh-seed run too.

``--only LABEL,LABEL`` restricts the runs to those configurations and the
baselines (for a quicker look at one row).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path
from typing import Any

from flexfollow.bench import runner, suite
from flexfollow.bench.situations import EVALUATION_SEEDS, TRAINING, Situation

ROOT = Path(__file__).resolve().parents[1]
FRESH_SEEDS = (100, 101, 102, 103, 104)
"""Seeds disjoint from the evaluation's (0-4), the training's (1001-1004) and
every seed a development run of the law used."""
V1_SITUATIONS = tuple(
    s.value for s in Situation if s not in (Situation.MOOS_TURN, Situation.SURVEY)
)
"""The nine situations of suite v1, on which the law's issue set its target."""


def configurations(bench: dict[str, Any], only: set[str] | None) -> list[runner.Spec]:
    """One spec per stored (label, vehicle, situation), seed 0, as stored."""
    seen: dict[tuple[str, str, str], runner.Spec] = {}
    for o in bench["outcomes"]:
        if only is not None and suite.is_subject(o["controller"]) and o["label"] not in only:
            continue
        key = (o["label"], o["vehicle"], o["situation"])
        if key in seen:
            continue
        seen[key] = runner.Outcome(**o).spec(0, quick=bool(bench["quick"]))
    return list(seen.values())


def rescored(bench: dict[str, Any], outcomes: list[dict[str, Any]]) -> dict[str, Any]:
    """A copy of ``bench`` with these outcomes, its cells and verdicts recomputed."""
    out = {k: v for k, v in bench.items() if k not in ("outcomes", "cells", "verdicts")}
    out["outcomes"] = outcomes
    out["evaluation_seeds"] = sorted({o["seed"] for o in outcomes})
    out["cells"] = suite.cells(out)
    out["verdicts"] = suite.verdicts(out)
    return out


def law_count(bench: dict[str, Any]) -> tuple[int, int]:
    """(columns, of) by the rule of ``benchmarks/law_columns.py`` for the default
    law on the suite-v1 columns of ``bench``: its mean RMS at most 5 % (or 5 mm)
    above the best mean of a baseline configuration none of whose runs collided,
    on the same seeds, and none of its own runs collided. (``law_columns.py
    --seeds`` compares with the stored run's baselines on seeds 0-4 instead.)"""
    v1 = [o for o in bench["outcomes"] if o["situation"] in V1_SITUATIONS]
    best = suite.best_baselines(v1)
    runs: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for o in v1:
        if o["label"] == "flexfollow":
            runs[(o["vehicle"], o["situation"])].append(o)
    won = 0
    for col, rows in runs.items():
        if any(o["collided"] or o["rms_error"] is None for o in rows):
            continue
        b = best.get(col)
        mean = statistics.fmean(o["rms_error"] for o in rows)
        won += b is None or suite.within_reach(mean, b.rms)
    return won, len(runs)


def _tally(t: dict[str, int]) -> str:
    return f"{t['win']} / {t['tie']} / {t['loss']}"


def report(
    stored: dict[str, Any],
    fresh: dict[str, Any],
    wall: float,
    runs: int,
    pooled: dict[str, Any] | None = None,
) -> list[str]:
    seeds = ", ".join(str(s) for s in fresh["evaluation_seeds"])
    lines = [
        "# The benchmark on fresh seeds",
        "",
        "Generated by `benchmarks/fresh_seeds.py` (its docstring says why): every "
        "configuration of `docs/benchmark.json` as stored (defaults, tuned parameters, "
        "wrappers; nothing re-tuned) run again in every column on seeds "
        f"{seeds}, which no test, document or development run of the law had used when "
        "this report was made, "
        "and scored by the benchmark's own code (paired 95 % intervals; any collision "
        f"loses). {runs} runs in {wall:.0f} s on this 2-core machine. The stored run's "
        f"figures are on its evaluation seeds {', '.join(map(str, EVALUATION_SEEDS))}; "
        f"the tuning used the training runs {', '.join(f'{s}:{k}' for s, k in TRAINING)} "
        "in both.",
        "",
        "The fresh seeds are the unbiased figures. The pooled column scores both seed "
        "sets together (10 seeds per cell, paired per seed): tighter intervals, but half "
        "of its seeds are the ones the law was developed on.",
        "",
        "| configuration | against the best baseline: win / tie / loss, seeds 0-4 "
        "| **fresh seeds** | pooled | within 5 % (or 5 mm) of the best, seeds 0-4 "
        "| **fresh seeds** "
        "| collisions, seeds 0-4 | **fresh seeds** |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def coll(bench: dict[str, Any], label: str) -> int:
        return sum(c["collisions"] for c in bench["cells"] if c["label"] == label)

    for label, v in fresh["verdicts"].items():
        old = stored["verdicts"].get(label)
        both = None if pooled is None else pooled["verdicts"].get(label)
        n = len(v["best_baseline"]["columns"])
        lines.append(
            f"| {label} | {_tally(old['best_baseline']['tally']) if old else '-'} "
            f"| **{_tally(v['best_baseline']['tally'])}** "
            f"| {_tally(both['best_baseline']['tally']) if both else '-'} "
            f"| {old['within_5_percent'] if old else '-'} of {n} "
            f"| **{v['within_5_percent']} of {n}** | {coll(stored, label)} "
            f"| **{coll(fresh, label)}** |"
        )
    default = "flexfollow"
    if default in fresh["verdicts"]:
        lines += [
            "",
            f"`{default}` against each baseline on its own (its best configuration per "
            "column, with and without the safety filter counted apart), win / tie / loss:",
            "",
            "| baseline | seeds 0-4 | **fresh seeds** |",
            "|---|---|---|",
        ]
        old_per = stored["verdicts"].get(default, {}).get("per_baseline", {})
        for base, t in fresh["verdicts"][default]["per_baseline"].items():
            before = _tally(old_per[base]) if base in old_per else "-"
            lines.append(f"| {base} | {before} | **{_tally(t)}** |")
    won_old, of_old = law_count(stored)
    won_new, of_new = law_count(fresh)
    pooled_count = ""
    if pooled is not None:
        won_both, of_both = law_count(pooled)
        pooled_count = f"; {won_both} of {of_both} pooled"
    lines += [
        "",
        f"The law's count by the rule of `benchmarks/law_columns.py` (the default law "
        f"within 5 % or 5 mm of the best non-colliding baseline on the same seeds, on the "
        f"{of_new} columns of suite v1; the law's issue asks for 30): {won_old} of {of_old} "
        "on seeds 0-4, "
        f"**{won_new} of {of_new}** on the fresh seeds{pooled_count}.",
        "",
        "Columns whose verdict against the best baseline changed:",
        "",
        "| configuration | vehicle | situation | seeds 0-4 | fresh seeds "
        "| RMS [m], seeds 0-4: it / best | fresh seeds: it / best | best baseline (fresh) |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def means(bench: dict[str, Any], label: str, best: str, v: str, sit: str) -> str:
        got = {
            c["label"]: c["rms_error"]["mean"]
            for c in bench["cells"]
            if c["vehicle"] == v and c["situation"] == sit and c["rms_error"]
        }
        return f"{got.get(label, math.nan):.2f} / {got.get(best, math.nan):.2f}"

    changed = 0
    for label, v in fresh["verdicts"].items():
        old_rows = {
            (r["vehicle"], r["situation"]): r
            for r in stored["verdicts"].get(label, {}).get("best_baseline", {}).get("columns", [])
        }
        for r in v["best_baseline"]["columns"]:
            o = old_rows.get((r["vehicle"], r["situation"]))
            if o is not None and o["verdict"] != r["verdict"]:
                changed += 1
                v_, s_ = r["vehicle"], r["situation"]
                lines.append(
                    f"| {label} | {v_} | {s_} | {o['verdict']} | {r['verdict']} "
                    f"| {means(stored, label, o['best'], v_, s_)} "
                    f"| {means(fresh, label, r['best'], v_, s_)} | {r['best']} |"
                )
    if not changed:
        lines.append("| (none) | | | | | | | |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", type=Path, default=ROOT / "docs" / "benchmark.json")
    ap.add_argument("--seeds", default=",".join(map(str, FRESH_SEEDS)))
    ap.add_argument("--only", default=None, help="flexfollow labels to run (default: all)")
    ap.add_argument("--processes", type=int, default=None)
    ap.add_argument("--markdown", type=Path, default=None, help="write the report here")
    ap.add_argument("--json", type=Path, default=None, help="write the fresh outcomes here")
    ap.add_argument(
        "--reuse", type=Path, default=None, help="score the outcomes a --json run wrote instead"
    )
    args = ap.parse_args(argv)
    stored = json.loads(args.bench.read_text())
    reused = None if args.reuse is None else json.loads(args.reuse.read_text())
    seeds = [int(x) for x in args.seeds.split(",")] if reused is None else reused["seeds"]
    clash = set(seeds) & (set(stored["evaluation_seeds"]) | {k for _, k in stored["training"]})
    if clash:
        raise SystemExit(f"seeds {sorted(clash)} are the stored run's evaluation or training seeds")
    if reused is not None:
        if not same_suite(reused, stored):
            raise SystemExit(f"{args.reuse} was run against another benchmark than {args.bench}")
        rows, wall = reused["outcomes"], float(reused["wall_time_s"])
    else:
        only = None if args.only is None else set(args.only.split(","))
        base = configurations(stored, only)
        specs = [replace(s, seed=seed) for s in base for seed in seeds]
        progress = runner.ProgressPrinter(sys.stderr, every=60.0)
        start = time.perf_counter()
        with runner.Workers(args.processes) as pool:
            outcomes = pool.map(specs, lambda i, n: progress("fresh seeds", i, n))
        progress.close()
        wall = time.perf_counter() - start
        rows = [o.to_dict() for o in outcomes]
    saved = {
        **{k: stored[k] for k in SUITE_KEYS},
        "seeds": seeds,
        "wall_time_s": round(wall, 1),
        "outcomes": rows,
    }
    text = render(stored, saved)
    print(text)
    if args.markdown is not None:
        args.markdown.write_text(text)
    if args.json is not None:
        args.json.write_text(json.dumps(saved, separators=(",", ":")) + "\n")
    return 0


def render(stored: dict[str, Any], saved: dict[str, Any]) -> str:
    """The report (Markdown) of the fresh outcomes ``saved`` (as ``--json`` writes
    them) against the stored benchmark."""
    rows = saved["outcomes"]
    fresh = rescored(stored, rows)
    labels = {o["label"] for o in rows}
    pooled = rescored(stored, [o for o in stored["outcomes"] if o["label"] in labels] + rows)
    return "\n".join(report(stored, fresh, float(saved["wall_time_s"]), len(rows), pooled)) + "\n"


SUITE_KEYS = ("suite_version", "quick", "dt", "nominal_link")
"""What the fresh outcomes record of the benchmark they were run against."""


def same_suite(saved: dict[str, Any], stored: dict[str, Any]) -> bool:
    """The fresh outcomes ran the stored benchmark's suite and configurations."""
    return all(saved.get(k) == stored[k] for k in SUITE_KEYS) and signature(
        saved["outcomes"]
    ) == signature(stored["outcomes"])


def signature(outcomes: list[dict[str, Any]]) -> set[tuple[Any, ...]]:
    """What was run: (label, controller, wrapper, vehicle, situation, parameters)."""
    return {
        (
            o["label"],
            o["controller"],
            o["wrapper"] or "",
            o["vehicle"],
            o["situation"],
            json.dumps(o["params"], sort_keys=True),
        )
        for o in outcomes
    }


if __name__ == "__main__":
    sys.exit(main())
