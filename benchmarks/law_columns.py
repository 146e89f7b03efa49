"""The law against the v1 benchmark's best baselines, column by column.

Builds :class:`flexfollow.Follower` directly (a profile, gains from
``vehicle.response`` via :meth:`Follower.for_vehicle`, no per-column tuning),
runs every v1 situation through :func:`flexfollow.bench.situations.build_case`
and scores it with :func:`flexfollow.bench.runner.run_spec`, the code the
benchmark itself uses. The baselines' numbers are read from
``docs/benchmark.json`` (suite v1, seed 0): the best RMS error of any
baseline configuration (defaults or tuned) that did not collide.

Run::

    nice -n 10 .venv/bin/python benchmarks/law_columns.py            # default profile
    nice -n 10 .venv/bin/python benchmarks/law_columns.py --profile paper --paper-gains
    .venv/bin/python benchmarks/law_columns.py --kw '{"integral": false}'

A column counts as won when the law's RMS error is at most 5 % above the best
baseline's (or within 5 mm of it) and it did not collide.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flexfollow import Follower, Formation, Gains, Limits
from flexfollow.bench import runner
from flexfollow.bench.situations import Situation, VehicleKind
from flexfollow.controller import Controller
from flexfollow.vehicles.base import Vehicle

ROOT = Path(__file__).resolve().parents[1]
NAME = "law"
_OPTIONS: dict[str, Any] = {}


def build(formation: Formation, limits: Limits, vehicle: Vehicle) -> Controller:
    """The controller under test, from the options given on the command line."""
    kw = dict(_OPTIONS)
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


def best_baselines(path: Path) -> dict[tuple[str, str], tuple[float, str]]:
    """(vehicle, situation) → (best RMS, label) over the non-flexfollow rows."""
    data = json.loads(path.read_text())
    best: dict[tuple[str, str], tuple[float, str]] = {}
    for o in data["outcomes"]:
        if o["label"].startswith("flexfollow") or o["collided"] or o["rms_error"] is None:
            continue
        key = (o["vehicle"], o["situation"])
        if key not in best or o["rms_error"] < best[key][0]:
            best[key] = (o["rms_error"], o["label"])
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="slot")
    ap.add_argument("--paper-gains", action="store_true")
    ap.add_argument("--kw", default="{}", help="extra Follower keywords as JSON")
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--vehicles", default=",".join(v.value for v in VehicleKind))
    ap.add_argument("--situations", default=",".join(s.value for s in Situation))
    ap.add_argument("--json", type=Path, default=None, help="write the outcomes here")
    args = ap.parse_args(argv)
    _OPTIONS.clear()
    _OPTIONS.update(json.loads(args.kw))
    _OPTIONS["profile"] = args.profile
    if args.paper_gains:
        _OPTIONS["paper_gains"] = True
    kinds = [VehicleKind(v) for v in args.vehicles.split(",")]
    sits = [Situation(s) for s in args.situations.split(",")]
    specs = [runner.Spec(NAME, (), s, k, 0, False, NAME) for k in kinds for s in sits]
    outcomes = runner.run_many(specs, processes=args.processes)
    best = best_baselines(ROOT / "docs" / "benchmark.json")
    wins = collisions = 0
    print(f"options: {_OPTIONS}")
    print(
        f"{'vehicle':14s} {'situation':17s} {'law':>7s} {'best':>7s}"
        "  min_sep  verdict  best baseline"
    )
    for o in outcomes:
        b, label = best[(o.vehicle, o.situation)]
        rms = o.rms_error
        ok = rms is not None and not o.collided and rms <= 1.05 * b + 0.005
        wins += ok
        collisions += o.collided
        verdict = "win" if ok else ("COLLIDE" if o.collided else "lose")
        shown = "  err " if rms is None else f"{rms:7.2f}"
        sep = float("nan") if o.min_separation is None else o.min_separation
        print(
            f"{o.vehicle:14s} {o.situation:17s} {shown} {b:7.2f}  {sep:7.2f}  {verdict:7s}  {label}"
        )
        if o.error:
            print(f"    error: {o.error}")
    print(f"tally: {wins} of {len(outcomes)} columns best or within 5 %, {collisions} collisions")
    if args.json is not None:
        args.json.write_text(json.dumps([o.to_dict() for o in outcomes], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
