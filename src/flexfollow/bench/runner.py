"""Run benchmark cases (in parallel) and score them the same way for every controller.

Scores use the *true* leader state and the reference in force, never a
controller's own estimate, so a controller cannot look good by mis-estimating:

* formation error e(t) = |E_true(t) − r_f(t)| with E_true = r_l + 𝐃(D, Ψ, Φ, course
  of the true leader velocity) (docs/guidance-law.md step 2, course frame;
  horizontal for surface vehicles), RMS and max over the evaluation window;
* minimum separation to the leader over the whole run, and a collision when
  it falls below the profile's radius;
* assembly time: first time after which e ≤ max(1 m, 0.05 D) holds until
  the first event of the situation (or the end);
* control effort: mean |dν/dt| of the commanded velocity [m/s²].
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from flexfollow.bench.controllers import REGISTRY, make_factory
from flexfollow.bench.situations import Situation, VehicleKind, build_case
from flexfollow.metrics import error_norm
from flexfollow.sim.world import SimResult

FloatArray = np.ndarray


@dataclass(frozen=True)
class Spec:
    """One run to do: picklable, so it can go to a worker process."""

    controller: str
    params: tuple[tuple[str, float], ...]
    situation: Situation
    vehicle: VehicleKind
    seed: int = 0
    quick: bool = False
    label: str = ""


@dataclass(frozen=True)
class Outcome:
    """The scores of one run (SI; None where not defined)."""

    controller: str
    label: str
    situation: str
    vehicle: str
    seed: int
    params: dict[str, float] = field(default_factory=dict)
    rms_error: float | None = None
    max_error: float | None = None
    assembly_time: float | None = None
    min_separation: float | None = None
    collided: bool = False
    effort: float | None = None
    error: str | None = None
    wall_time: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def true_formation_error(result: SimResult, planar: bool) -> FloatArray:
    """e(t) = |E_true − r_f| (:func:`flexfollow.metrics.error_norm`)."""
    return error_norm(result, "follower", leader="leader", horizontal=planar)


def run_spec(spec: Spec) -> Outcome:
    """Build the case, run it, score it. Exceptions become an ``error`` outcome."""
    start = time.perf_counter()
    base = Outcome(
        controller=spec.controller,
        label=spec.label or spec.controller,
        situation=str(spec.situation),
        vehicle=str(spec.vehicle),
        seed=spec.seed,
        params=dict(spec.params),
    )
    try:
        factory = make_factory(spec.controller, dict(spec.params))
        case = build_case(spec.situation, spec.vehicle, factory, spec.seed, quick=spec.quick)
        planar = case.world.bodies[1].vehicle.planar if case.world.bodies[1].vehicle else True
        result = case.world.run(case.duration)
    except Exception as exc:  # a controller that crashes still gets a row
        wall = time.perf_counter() - start
        return replace(base, error=f"{type(exc).__name__}: {exc}", wall_time=wall)
    t = result.time
    err = true_formation_error(result, planar)
    w = (t >= case.window[0]) & (t <= case.window[1]) & np.isfinite(err)
    rms = float(np.sqrt(np.mean(err[w] ** 2))) if w.any() else None
    mx = float(np.max(err[w])) if w.any() else None
    lead, fol = result["leader"], result["follower"]
    rel = fol.position - lead.position
    if planar:
        rel = rel[:, :2]
    sep = float(np.min(np.linalg.norm(rel, axis=1)))
    eps = max(1.0, 0.05 * case.distance)
    end = case.event
    upto = (t <= (end if end is not None else t[-1])) & np.isfinite(err)
    outside = np.flatnonzero(upto & (err > eps))
    assembly: float | None
    if outside.size == 0:
        assembly = 0.0
    elif outside[-1] < np.flatnonzero(upto)[-1]:
        assembly = float(t[outside[-1] + 1])
    else:
        assembly = None
    cmd = fol.command[:-1]
    dnu = np.linalg.norm(np.diff(cmd, axis=0), axis=1) / result.dt
    effort = float(np.nanmean(dnu)) if np.isfinite(dnu).any() else None
    return replace(
        base,
        rms_error=rms,
        max_error=mx,
        assembly_time=assembly,
        min_separation=sep,
        collided=sep < case.collision_radius,
        effort=effort,
        wall_time=time.perf_counter() - start,
    )


def workers() -> int:
    """Worker processes: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_many(specs: Sequence[Spec], processes: int | None = None) -> list[Outcome]:
    """Run ``specs`` on ``processes`` worker processes (1: in this process), in order."""
    n = workers() if processes is None else max(1, processes)
    if n == 1 or len(specs) <= 1:
        return [run_spec(s) for s in specs]
    ctx = multiprocessing.get_context("fork" if hasattr(os, "fork") else "spawn")
    with ctx.Pool(n) as pool:
        return pool.map(run_spec, specs, chunksize=1)


def grid(
    controllers: Mapping[str, Mapping[str, float]],
    situations: Iterable[Situation],
    vehicles: Iterable[VehicleKind],
    *,
    seed: int = 0,
    quick: bool = False,
) -> list[Spec]:
    """Every (controller label, situation, vehicle) the controller suits.

    ``controllers`` maps a label to its parameters; the label's controller
    name is the part before any ``@`` (``"flexfollow@tuned"``).
    """
    out = []
    vehicles = tuple(vehicles)
    for label, params in controllers.items():
        name = label.split("@", 1)[0]
        entry = REGISTRY[name]
        for sit in situations:
            for kind in vehicles:
                if kind not in entry.vehicles:
                    continue
                out.append(Spec(name, tuple(sorted(params.items())), sit, kind, seed, quick, label))
    return out
