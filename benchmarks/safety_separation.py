"""Minimum separation with and without the safety layer (docs/safety.md, "measured").

Every controller of the benchmark registry with its defaults, each run twice
in the v1 benchmark situations — bare, and wearing the safety layer (the
baselines through :class:`~flexfollow.safety.SafeController`, the velocity
filter only; flexfollow through ``Follower(safety=...)``, filter and
go-around) — on the four vehicle models. flexfollow runs with
``Gains.for_vehicle`` (the short, vehicle-scaled gains that cut through the
leader on a reckless reference change). The safety parameters are
:meth:`SafetyConfig.for_formation` from the formation, the limits and the
vehicle's response. Prints one row per (situation, vehicle, controller):
minimum separation over the whole run bare / safe, the collision radius,
R_s, the steps the filter changed ν / the go-around was active / the
constraints were infeasible, and the RMS formation error in the evaluation
window bare / safe (the price of safety). Ends with the overall minimum per
controller.

Run:  nice -n 10 .venv/bin/python benchmarks/safety_separation.py [--quick] [--processes 2]
      (full length ≈ 1 min on 2 free cores; --quick halves the runs after assembly)
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from flexfollow import Follower, Formation, Gains, Limits
from flexfollow.bench.controllers import REGISTRY, make_factory
from flexfollow.bench.runner import true_formation_error
from flexfollow.bench.situations import ControllerFactory, Situation, VehicleKind, build_case
from flexfollow.controller import Controller
from flexfollow.safety import SafeController, SafetyConfig
from flexfollow.vehicles.auv import AUVModel
from flexfollow.vehicles.base import Vehicle

SITUATIONS = (Situation.RECKLESS_BEARING, Situation.SHARP_TURN, Situation.GNSS_NOISE)
AUV_TURN_RATE_DEG = 5.0
"""[deg/s] the AUV's heading-rate limit (see turn_limits_of)."""
AUV_TURN_DELAY = 10.0
"""[s] the AUV's turn delay (see turn_limits_of)."""
GNSS_SIGMA = 1.5
"""[m] 1-σ horizontal GNSS error per axis of both vehicles in the gnss_noise situation."""


def safety_for(
    formation: Formation, limits: Limits, vehicle: Vehicle, noise: float = 0.0
) -> SafetyConfig:
    """The safety layer's defaults for this formation, vehicle and GNSS error (1-σ, m)."""
    rate, radius, delay = turn_limits_of(vehicle)
    return SafetyConfig.for_formation(
        formation,
        limits,
        vehicle.response,
        turn_rate=rate,
        turn_radius=radius,
        turn_delay=delay,
        position_noise=noise,
    )


def turn_limits_of(vehicle: Vehicle) -> tuple[float | None, float | None, float]:
    """(turn rate [rad/s], turning radius [m], turn delay [s]) of a slow turner.

    The REMUS-like AUV: its heading reference model is rate-limited at 5°/s and
    third order with ω_d = 0.1 rad/s (10 % of a heading step after 1.1/ω_d ≈ 11 s:
    10 s of turn delay), and its rudder (±15°, Nomoto K ∝ speed) turns it at
    most speed/ρ with ρ = u_ref/(K δ_max) = 2.5/(0.25 · 0.262) ≈ 38 m at every
    speed. The surface vessels and the multirotor turn within seconds: (None,
    None, 0).
    """
    model = vehicle.model
    if isinstance(model, AUVModel):
        p = model.params
        radius = p.u_ref / (p.nomoto_k * p.rudder_max)
        return math.radians(AUV_TURN_RATE_DEG), radius, AUV_TURN_DELAY
    return None, None, 0.0


def factory(name: str, safe: bool, noise: float = 0.0) -> ControllerFactory:
    """The registry controller ``name`` (flexfollow: vehicle gains), bare or wearing the layer."""
    if name == "flexfollow":

        def build_ff(f: Formation, lim: Limits, vehicle: Vehicle) -> Controller:
            # bare is safety=False: None would be the slot profile's own layer
            cfg = safety_for(f, lim, vehicle, noise) if safe else False
            gains = Gains.for_vehicle(vehicle.response)
            return Follower(
                f, gains, lim, planar=vehicle.planar, safety=cfg, response=vehicle.response
            )

        return build_ff
    base = make_factory(name, {})

    def build(f: Formation, lim: Limits, vehicle: Vehicle) -> Controller:
        ctrl = base(f, lim, vehicle)
        if not safe:
            return ctrl
        cfg = safety_for(f, lim, vehicle, noise)
        return SafeController(ctrl, cfg, lim, planar=vehicle.planar)

    return build


@dataclass(frozen=True)
class Row:
    situation: str
    vehicle: str
    controller: str
    safe: bool
    min_separation: float
    collision_radius: float
    radius: float
    filtered: int
    go_around: int
    infeasible: int
    rms_error: float


def run_one(args: tuple[Situation, VehicleKind, str, bool, bool, bool]) -> Row:
    """One case: build, run, score (min separation over the whole run, like the benchmark)."""
    sit, kind, name, safe, quick, aware = args
    noise = GNSS_SIGMA if aware and sit is Situation.GNSS_NOISE else 0.0
    case = build_case(sit, kind, factory(name, safe, noise), 0, quick=quick)
    body = case.world.bodies[1]
    assert body.vehicle is not None
    planar = body.vehicle.planar
    result = case.world.run(case.duration)
    rel = result["follower"].position - result["leader"].position
    if planar:
        rel = rel[:, :2]
    sep = float(np.min(np.linalg.norm(rel, axis=1)))
    t = result.time
    err = true_formation_error(result, planar)
    w = (t >= case.window[0]) & (t <= case.window[1]) & np.isfinite(err)
    rms = float(np.sqrt(np.mean(err[w] ** 2))) if w.any() else math.nan
    ctrl = body.controller
    layer = (
        getattr(ctrl, "safety", None)
        if isinstance(ctrl, Follower)
        else getattr(ctrl, "layer", None)
    )
    radius = layer.config.radius if layer is not None else math.nan
    return Row(
        str(sit),
        str(kind),
        name,
        safe,
        sep,
        case.collision_radius,
        radius,
        0 if layer is None else layer.filtered,
        0 if layer is None else layer.go_around,
        0 if layer is None else layer.infeasible,
        rms,
    )


def mark(r: Row) -> str:
    """'*' after a collision."""
    return "*" if r.min_separation < r.collision_radius else " "


def cases(
    quick: bool, situations: Iterable[Situation], vehicles: Iterable[VehicleKind], aware: bool
) -> list[tuple[Situation, VehicleKind, str, bool, bool, bool]]:
    out = []
    for sit in situations:
        for kind in vehicles:
            for name, entry in REGISTRY.items():
                if kind not in entry.vehicles:
                    continue
                for safe in (False, True):
                    out.append((sit, kind, name, safe, quick, aware))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shortened runs (the benchmark's --quick)")
    ap.add_argument("--processes", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--situations", default=",".join(SITUATIONS))
    ap.add_argument("--vehicles", default=",".join(VehicleKind))
    ap.add_argument(
        "--noise-aware",
        action="store_true",
        help="give the layer the GNSS error of gnss_noise (position_noise = 1.5 m)",
    )
    a = ap.parse_args()
    sits = [Situation(s) for s in a.situations.split(",")]
    kinds = [VehicleKind(k) for k in a.vehicles.split(",")]
    todo = cases(a.quick, sits, kinds, a.noise_aware)
    start = time.perf_counter()
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(max(1, a.processes)) as pool:
        rows = pool.map(run_one, todo, chunksize=1)
    by_key = {(r.situation, r.vehicle, r.controller, r.safe): r for r in rows}
    print(
        f"{'situation':17s} {'vehicle':13s} {'controller':17s} {'sep bare':>8s} {'sep safe':>8s} "
        f"{'coll':>4s} {'R_s':>5s} {'filt':>5s} {'go-ar':>5s} {'infs':>4s} "
        f"{'rms bare':>8s} {'rms safe':>8s}"
    )
    worst: dict[tuple[str, bool], float] = {}
    collisions: dict[bool, int] = {False: 0, True: 0}
    for sit, kind, name, safe, _, _ in todo:
        if safe:
            continue
        b = by_key[(str(sit), str(kind), name, False)]
        s = by_key[(str(sit), str(kind), name, True)]
        for r in (b, s):
            key = (r.controller, r.safe)
            worst[key] = min(worst.get(key, math.inf), r.min_separation)
            collisions[r.safe] += r.min_separation < r.collision_radius
        print(
            f"{sit!s:17s} {kind!s:13s} {name:17s} {b.min_separation:7.2f}{mark(b)} "
            f"{s.min_separation:7.2f}{mark(s)} {b.collision_radius:4.1f} {s.radius:5.1f} "
            f"{s.filtered:5d} {s.go_around:5d} {s.infeasible:4d} "
            f"{b.rms_error:8.2f} {s.rms_error:8.2f}"
        )
    print("\n* = collision (separation below the profile's collision radius)")
    print(
        f"collisions: bare {collisions[False]}, safe {collisions[True]} of {len(todo) // 2} cases"
    )
    print("overall minimum separation per controller [m]:  bare / safe")
    for name in REGISTRY:
        if (name, False) in worst:
            print(f"  {name:17s} {worst[(name, False)]:7.2f} / {worst[(name, True)]:7.2f}")
    print(f"({len(todo)} runs, {time.perf_counter() - start:.0f} s wall, {a.processes} processes)")


if __name__ == "__main__":
    main()
