"""What `flexfollow bench` costs: CPU per simulated second of every (controller,
vehicle), measured, times the suite's plan of runs; the quiet-machine wall time
on W cores is then ≈ CPU / W (the runs are independent).

Run: .venv/bin/python benchmarks/bench_suite.py [--repeat 3]

CPU time (not wall time) is measured, so the estimate holds on a busy machine.
"""

from __future__ import annotations

import argparse
import statistics
import time

from flexfollow.bench import suite
from flexfollow.bench.controllers import REGISTRY, make_factory
from flexfollow.bench.runner import workers
from flexfollow.bench.situations import Situation, VehicleKind, _scene, build_case, leader_track


def rate(name: str, kind: VehicleKind, repeat: int) -> float:
    """Median CPU seconds per simulated second of one follower run (leader replayed)."""
    leader_track(Situation.SHARP_TURN, kind, 0, True)
    samples = []
    for _ in range(repeat):
        case = build_case(Situation.SHARP_TURN, kind, make_factory(name, {}), 0, quick=True)
        t = time.process_time()
        case.world.run(case.duration)
        samples.append((time.process_time() - t) / case.duration)
    return statistics.median(samples)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rates = {
        (n, k): rate(n, k, args.repeat)
        for n, e in REGISTRY.items()
        for k in VehicleKind
        if k in e.vehicles
    }
    print(f"{'controller':>18} " + " ".join(f"{k:>13}" for k in VehicleKind) + "  [ms CPU / s]")
    for n in REGISTRY:
        cells = [f"{1e3 * rates[(n, k)]:13.2f}" if (n, k) in rates else f"{'—':>13}"
                 for k in VehicleKind]  # fmt: skip
        print(f"{n:>18} " + " ".join(cells))
    cores = workers()
    for quick in (True, False):
        rows = suite.plan(quick=quick)
        cpu = runs = 0.0
        for n, k, sit, _, count in rows:
            duration = _scene(sit, k, 0, quick).duration
            cpu += count * duration * rates[(n, k)]
            runs += count
        kind = "quick" if quick else "full"
        print(f"{kind} run: {runs:.0f} simulations (upper bound), ≈ {cpu:.0f} s CPU "
              f"→ ≈ {cpu / cores / 60:.1f} min on {cores} quiet cores")  # fmt: skip


if __name__ == "__main__":
    main()
