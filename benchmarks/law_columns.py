"""The law against the benchmark's baselines, column by column, over the evaluation seeds.

Builds :class:`flexfollow.Follower` directly (a profile, gains from
``vehicle.response`` via :meth:`Follower.for_vehicle`, no per-column tuning),
runs every situation of the suite on every evaluation seed
(:data:`flexfollow.bench.situations.EVALUATION_SEEDS`) through the benchmark's
own code (:func:`flexfollow.bench.runner.run_spec`), and compares its mean RMS
error per column with the mean of every baseline configuration in
``docs/benchmark.json`` (defaults, tuned, or wearing the safety filter).

Two counts:

* **against the best non-colliding baseline** (the issue's target): the best
  mean RMS of any baseline configuration none of whose runs in that column
  collided (separation below the profile's collision radius);
* **against the best baseline that respects the keep-out**: the same, among
  configurations whose minimum separation in that column stayed at or above
  flexfollow's keep-out radius R_s = 0.4 D (what flexfollow itself is held to).

A column counts when the law's mean RMS is at most 5 % above the best (or
within 5 mm of it: :func:`flexfollow.bench.suite.within_reach`, the report's
rule too) and none of its runs collided. The baselines' means are
over the seeds ``docs/benchmark.json`` holds (0-4), whatever ``--seeds`` says.

What-ifs (docs/guidance-law.md §8.8): ``--link`` replaces fields of the
nominal leader link (:data:`flexfollow.bench.situations.NOMINAL_LINK`, the link
of every situation that has none of its own) for this run, e.g. without the
leader's velocity noise; ``--config LABEL`` runs a configuration stored in
``docs/benchmark.json`` (``constant_bearing@tuned``: its parameters per vehicle
and its wrapper) instead of the law. The baselines' figures the columns are
compared with stay those of the stored run, on the nominal link.

Run::

    nice -n 10 .venv/bin/python benchmarks/law_columns.py            # default profile
    nice -n 10 .venv/bin/python benchmarks/law_columns.py --profile paper --paper-gains
    .venv/bin/python benchmarks/law_columns.py --kw '{"integral": false}' --markdown
    .venv/bin/python benchmarks/law_columns.py --link '{"velocity_std": 0.001}' \
        --vehicles otter --situations straight,cross_current
    .venv/bin/python benchmarks/law_columns.py --config constant_bearing@tuned \
        --link '{"velocity_std": 0.001}' --vehicles otter --situations straight
    .venv/bin/python benchmarks/law_columns.py --estimator '{"adapt_noise": true}' \
        --situations degraded_link --seeds 300,301,302,303,304

About 4 minutes on 2 idle cores (220 runs).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import statistics
import sys
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from flexfollow import EstimatorConfig, Follower, Formation, Gains, Limits
from flexfollow.bench import runner, suite
from flexfollow.bench.runner import Outcome
from flexfollow.bench.situations import (
    EVALUATION_SEEDS,
    NOMINAL_LINK,
    PROFILES,
    Situation,
    VehicleKind,
)
from flexfollow.controller import Controller
from flexfollow.vehicles.base import Vehicle

ROOT = Path(__file__).resolve().parents[1]
NAME = "law"
_OPTIONS: dict[str, Any] = {}


def build(formation: Formation, limits: Limits, vehicle: Vehicle) -> Controller:
    """The controller under test, from the options given on the command line."""
    kw = dict(_OPTIONS)
    if "estimator" in kw:  # --estimator: EstimatorConfig fields
        kw["estimator"] = EstimatorConfig(**kw["estimator"])
    if kw.pop("paper_gains", False):
        kw.setdefault("planar", vehicle.planar)
        return Follower(formation, Gains.paper(), limits, **kw)
    return Follower.for_vehicle(formation, limits, vehicle, **kw)


def _make_factory(name: str, params: Mapping[str, float]) -> runner.ControllerFactory:  # type: ignore[name-defined]
    if name == NAME:
        return build
    return _registry_factory(name, params)


_registry_factory = runner.make_factory
runner.make_factory = _make_factory  # type: ignore[assignment]


def best_baselines(
    path: Path, keep_out: dict[str, float] | None = None
) -> dict[tuple[str, str], suite.BestBaseline]:
    """(vehicle, situation) → the best baseline configuration of the benchmark
    stored at ``path`` (:func:`flexfollow.bench.suite.best_baselines`)."""
    return suite.best_baselines(json.loads(path.read_text())["outcomes"], keep_out)


def link_override(text: str) -> dict[str, float]:
    """``--link``: a JSON object of :data:`NOMINAL_LINK` fields and their new
    values (numbers ≥ 0); a clear error for any other key or value."""
    given = json.loads(text)
    if not isinstance(given, dict):
        raise SystemExit(f"--link must be a JSON object, got {text!r}")
    out: dict[str, float] = {}
    for key, value in given.items():
        if key not in NOMINAL_LINK:
            raise SystemExit(f"--link: unknown field {key!r}; known: {', '.join(NOMINAL_LINK)}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0.0:
            raise SystemExit(f"--link: {key} must be a number >= 0, got {value!r}")
        out[key] = float(value)
    return out


def stored_config(path: Path, label: str) -> dict[str, runner.Spec]:
    """``--config``: vehicle → the run of the configuration ``label`` in the
    stored benchmark (:meth:`~flexfollow.bench.runner.Outcome.spec`; its
    controller, parameters and wrapper are the same in every column of a vehicle)."""
    data = json.loads(path.read_text())
    out: dict[str, runner.Spec] = {}
    for o in data["outcomes"]:
        if o["label"] != label:
            continue
        run = runner.Outcome(**o).spec(0, quick=bool(data["quick"]))
        first = out.setdefault(o["vehicle"], run)
        if (first.controller, first.params, first.wrapper) != (
            run.controller,
            run.params,
            run.wrapper,
        ):
            raise SystemExit(f"--config {label}: its parameters differ between columns")
    if not out:
        labels = sorted({o["label"] for o in data["outcomes"]})
        raise SystemExit(f"--config: no configuration {label!r} in {path}; known: {labels}")
    return out


def _wins(rms: float, collided: bool, best: suite.BestBaseline | None) -> bool:
    if collided or math.isnan(rms):
        return False
    return best is None or suite.within_reach(rms, best.rms)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="slot")
    ap.add_argument("--paper-gains", action="store_true")
    ap.add_argument("--kw", default="{}", help="extra Follower keywords as JSON")
    ap.add_argument("--estimator", default=None, help="EstimatorConfig fields as JSON")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--vehicles", default=",".join(v.value for v in VehicleKind))
    ap.add_argument("--situations", default=",".join(s.value for s in Situation))
    ap.add_argument("--seeds", default=",".join(str(s) for s in EVALUATION_SEEDS))
    ap.add_argument("--markdown", action="store_true", help="print the table as markdown")
    ap.add_argument("--json", type=Path, default=None, help="write the outcomes here")
    ap.add_argument("--link", default="{}", help="NOMINAL_LINK fields to replace, as JSON")
    ap.add_argument("--config", default=None, help="run this stored configuration, not the law")
    args = ap.parse_args(argv)
    bench = ROOT / "docs" / "benchmark.json"
    link = link_override(args.link)
    config = None if args.config is None else stored_config(bench, args.config)
    if config is not None and (
        args.kw != "{}" or args.profile != "slot" or args.paper_gains or args.estimator
    ):
        raise SystemExit("--config runs a stored configuration: --kw, --profile, "
                         "--estimator and --paper-gains do not apply")  # fmt: skip
    if link and args.processes > 1 and multiprocessing.get_start_method() != "fork":
        # the workers must inherit the replaced NOMINAL_LINK (and runner.make_factory)
        raise SystemExit("--link needs worker processes started by fork; use --processes 1")
    saved_link = dict(NOMINAL_LINK)
    NOMINAL_LINK.update(link)  # read by the situations' builders, in forked workers too
    try:
        return _run(args, bench, link, config)
    finally:
        NOMINAL_LINK.clear()
        NOMINAL_LINK.update(saved_link)


def _run(
    args: argparse.Namespace,
    bench: Path,
    link: dict[str, float],
    config: dict[str, runner.Spec] | None,
) -> int:
    _OPTIONS.clear()
    _OPTIONS.update(json.loads(args.kw))
    _OPTIONS["profile"] = args.profile
    if args.estimator is not None:
        _OPTIONS["estimator"] = json.loads(args.estimator)
    if args.paper_gains:
        _OPTIONS["paper_gains"] = True
    kinds = [VehicleKind(v) for v in args.vehicles.split(",")]
    sits = [Situation(s) for s in args.situations.split(",")]
    seeds = [int(x) for x in args.seeds.split(",")]

    def spec(k: VehicleKind, s: Situation, seed: int) -> runner.Spec:
        if config is None:
            return runner.Spec(NAME, (), s, k, seed, False, NAME)
        return replace(config[k.value], situation=s, seed=seed)

    if config is not None:  # a configuration runs on the vehicles its controller supports
        skipped = [k.value for k in kinds if k.value not in config]
        kinds = [k for k in kinds if k.value in config]
        if skipped:
            print(f"--config {args.config}: not run on {', '.join(skipped)}")
    specs = [spec(k, s, seed) for k in kinds for s in sits for seed in seeds]
    outcomes = runner.run_many(specs, processes=args.processes)
    keep_out = {k.value: 0.4 * PROFILES[k].distance for k in VehicleKind}
    best = best_baselines(bench)
    best_safe = best_baselines(bench, keep_out)
    per: dict[tuple[str, str], list[Outcome]] = defaultdict(list)
    for o in outcomes:
        per[(o.vehicle, o.situation)].append(o)
    what = f"configuration {args.config}" if config is not None else f"options: {_OPTIONS}"
    print(f"{what}; seeds {seeds}")
    if link:
        print(f"what-if: leader link {link} (the baselines' figures: the stored run's link)")
    if args.markdown:
        print(
            f"| vehicle | situation | {'flexfollow' if config is None else args.config} RMS [m] "
            "| best baseline [m] | best baseline "
            "| best respecting R_s [m] | min separation [m] | verdict |"
        )
        print("|---|---|---|---|---|---|---|---|")
    else:
        print(
            f"{'vehicle':14s} {'situation':17s} {'law' if config is None else 'config':>7s} "
            f"{'best':>7s} {'best R_s':>8s}"
            "  min_sep  verdict  best baseline"
        )
    tally = tally_safe = collisions = 0
    sep_min = math.inf
    for (v, s), runs in per.items():
        errs = [o.rms_error for o in runs if o.rms_error is not None]
        rms = statistics.fmean(errs) if len(errs) == len(runs) else math.nan
        collided = any(o.collided for o in runs)
        sep = min(o.min_separation for o in runs if o.min_separation is not None)
        sep_min = min(sep_min, sep)
        b, bs = best.get((v, s)), best_safe.get((v, s))
        ok, ok_safe = _wins(rms, collided, b), _wins(rms, collided, bs)
        tally += ok
        tally_safe += ok_safe
        collisions += sum(o.collided for o in runs)
        verdict = "COLLIDE" if collided else "win" if ok else "win (R_s)" if ok_safe else "lose"
        b_rms = math.nan if b is None else b.rms
        bs_rms = math.nan if bs is None else bs.rms
        label = "-" if b is None else b.label
        if args.markdown:
            print(
                f"| {v} | {s} | {rms:.2f} | {b_rms:.2f} | {label} | {bs_rms:.2f} | {sep:.2f} "
                f"| {verdict} |"
            )
        else:
            print(
                f"{v:14s} {s:17s} {rms:7.2f} {b_rms:7.2f} {bs_rms:8.2f}  {sep:7.2f}  "
                f"{verdict:9s} {label}"
            )
        for o in runs:
            if o.error:
                print(f"    error ({v} {s} seed {o.seed}): {o.error}")
    n = len(per)
    print(
        f"tally: {tally} of {n} columns best or within 5 % of the best non-colliding "
        f"baseline; {tally_safe} of {n} against baselines that respect R_s = 0.4 D; "
        f"{collisions} collisions in {len(outcomes)} runs; minimum separation {sep_min:.2f} m"
    )
    if args.json is not None:
        args.json.write_text(json.dumps([o.to_dict() for o in outcomes], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
