"""Every computational figure in one run: core costs, then simulator speed.

Run: .venv/bin/python benchmarks/bench_all.py [--repeat 3]
(guidance µs per call and batched throughput, Follower.update, simulation
speed versus real time, cost per vehicle-step for N = 2, 10, 100, 1000, and
the speed-up of a sweep on all cores.)
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_core
import bench_sim

if __name__ == "__main__":
    print("== core (bench_core.py)")
    bench_core.main()
    print("== simulator (bench_sim.py)")
    bench_sim.main()
