"""Simulator speed: real-time factor of a 10-minute Otter pair, cost per vehicle-step vs N.

Run: .venv/bin/python benchmarks/bench_sim.py [--repeat 3]
Prints medians over ``--repeat`` runs. Target: the 10-minute leader + follower
Otter scenario at dt = 0.05 s runs ≥ 200x faster than real time on one core;
the cost per vehicle-step stays flat for N = 2, 10, 100 vehicles.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from flexfollow import Follower, Formation, Gains, Limits
from flexfollow.sim.leaders import WaypointRoute
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, World
from flexfollow.vehicles.usv import otter


def world(n_vehicles: int, seed: int = 0) -> World:
    route = WaypointRoute(
        np.array([[0.0, 0.0], [3000.0, 0.0]]), speeds=1.5, lookahead=25.0, acceptance_radius=10.0
    )
    bodies = [Body("leader", otter(), route, speed=1.5)]
    for i in range(1, n_vehicles):
        bearing = 90.0 + 180.0 * (i - 1) / max(1, n_vehicles - 2)
        follower = Follower(
            Formation(30.0 + 2.0 * i, bearing), Gains.paper(), Limits(3.0), planar=True
        )
        start = np.array([-60.0 - 3.0 * i, 20.0 * ((-1) ** i), 0.0])
        link = LeaderLink(5.0, latency=0.1, seed=seed + i)
        vehicle = otter(command_delay=0.5)
        bodies.append(Body(f"f{i}", vehicle, follower, position=start, leader="leader", link=link))
    return World(bodies, dt=0.05)


def timed(n_vehicles: int, duration: float) -> float:
    w = world(n_vehicles)
    start = time.perf_counter()
    w.run(duration)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    runs = [timed(2, 600.0) for _ in range(args.repeat)]
    wall = statistics.median(runs)
    print(f"10-min Otter leader + follower, dt 0.05 s: {wall:.2f} s wall, "
          f"{600.0 / wall:.0f}x real time (target ≥ 200x)")  # fmt: skip
    print(f"{'N vehicles':>10} {'µs per vehicle-step':>20}")
    for n in (2, 10, 100, 1000):
        duration = 60.0 if n <= 100 else 10.0
        steps = round(duration / 0.05)
        wall_n = statistics.median(timed(n, duration) for _ in range(args.repeat))
        print(f"{n:10d} {wall_n / (steps * n) * 1e6:20.1f}")
    parallel_speedup(args.repeat)


def parallel_speedup(repeat: int) -> None:
    """Independent runs of a sweep on 1 worker vs all cores (the tuning's case)."""
    from flexfollow.bench.runner import Spec, run_many, workers
    from flexfollow.bench.situations import Situation, VehicleKind

    specs = [
        Spec("flexfollow", (("k0", 10.0 + 5.0 * i),), Situation.STRAIGHT, VehicleKind.OTTER)
        for i in range(8)
    ]
    n = workers()
    serial = statistics.median(_wall(lambda: run_many(specs, 1)) for _ in range(repeat))
    par = statistics.median(_wall(lambda: run_many(specs, n)) for _ in range(repeat))
    print(f"sweep of {len(specs)} runs: {serial:.1f} s on 1 worker, {par:.1f} s on {n}: "
          f"speed-up {serial / par:.2f}x")  # fmt: skip


def _wall(fn: object) -> float:
    start = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
