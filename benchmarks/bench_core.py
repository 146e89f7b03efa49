"""Core speed: guidance() per call, Follower.update() per call, batched throughput.

Run: .venv/bin/python benchmarks/bench_core.py
Prints medians over repeated timing runs (this machine is noisy).
Targets (2-core machine): ≤ 20 µs single call, ≥ 2 000 000 updates/s batched (N = 10 000).
"""

from __future__ import annotations

import statistics
import timeit

import numpy as np

from flexfollow import Follower, Formation, Gains, LeaderMeasurement, Limits, VehicleState, guidance


def median_seconds(fn: object, number: int, repeat: int = 9) -> float:
    times = timeit.repeat(fn, number=number, repeat=repeat)  # type: ignore[arg-type]
    return statistics.median(times) / number


def main() -> None:
    formation, gains, limits = Formation(30.0, 270.0), Gains.paper(), Limits(3.0)
    rf, rl, vl = np.array([-80.0, -40.0, 0.0]), np.array([0.0, 0.0, 0.0]), np.array([1.3, 0.75, 0])

    single = median_seconds(lambda: guidance(rf, rl, vl, formation, gains, limits), 20000)
    print(f"guidance() single call:        {single * 1e6:8.2f} µs   (target ≤ 20)")

    own = VehicleState(rf, np.zeros(3))
    state = {"t": 0.0}
    for profile in ("paper", "slot"):
        one = Follower(formation, gains, limits, planar=True, profile=profile)

        def step_one(f: Follower = one) -> None:
            state["t"] += 0.05
            t = state["t"]
            f.update(t, own, LeaderMeasurement(t, rl + vl * t, vl))

        per_update = median_seconds(step_one, 20000)
        print(f"Follower.update() with report, profile {profile:5s}: {per_update * 1e6:6.2f} µs")

    follower = Follower(formation, gains, limits, planar=True)  # the default (slot) profile

    counter = {"k": 0}

    def step_mixed() -> None:
        counter["k"] += 1
        state["t"] += 0.05
        t = state["t"]
        report = LeaderMeasurement(t, rl + vl * t, vl) if counter["k"] % 5 == 0 else None
        follower.update(t, own, report)

    mixed = median_seconds(step_mixed, 20000)
    print(f"Follower.update() 20 Hz, 4 Hz reports: {mixed * 1e6:5.2f} µs per call")

    rng = np.random.default_rng(1)
    n = 10_000
    rfs = rng.uniform(-500.0, 500.0, size=(n, 3))
    rls = rng.uniform(-500.0, 500.0, size=(n, 3))
    vls = rng.normal(0.0, 2.0, size=(n, 3))
    per_batch = median_seconds(lambda: guidance(rfs, rls, vls, formation, gains, limits), 50)
    print(
        f"guidance() batched, N = {n}:  {n / per_batch:12,.0f} follower-updates/s"
        "   (target ≥ 2,000,000; one leader per row)"
    )
    shared = median_seconds(lambda: guidance(rfs, rl, vl, formation, gains, limits), 50)
    print(f"guidance() batched, shared leader: {n / shared:8,.0f} follower-updates/s")


if __name__ == "__main__":
    main()
