"""Simulator speed: real-time factor of a 10-minute Otter pair, cost per vehicle-step vs N,
the whole ``flexfollow run`` with its outputs, and a long recorded track's time and memory.

Run: .venv/bin/python benchmarks/bench_sim.py [--repeat 3] [--long-hours 12.8]
Prints medians over ``--repeat`` runs. Targets: the 10-minute leader + follower
Otter scenario at dt = 0.05 s runs ≥ 200x faster than real time on one core;
the cost per vehicle-step stays flat for N = 2, 10, 100 vehicles; the whole
``flexfollow run`` of the Otter pair (CSV, metrics, figures and MCAP
included) ≥ 300x real time, with the log a small share (it uses both cores:
the leader stepped ahead in a helper process, the outputs split between two). ``--long-hours H``
(0 to skip) also runs ``flexfollow run`` on a generated H-hour WGS-84 ship
track in a subprocess and prints its wall time, peak memory (max RSS) and
output sizes.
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


def timed(n_vehicles: int, duration: float, parallel: bool = False) -> float:
    """Wall time of one run; ``parallel``: the leader stepped ahead in a helper process."""
    w = world(n_vehicles)
    start = time.perf_counter()
    w.run(duration, parallel=parallel)
    return time.perf_counter() - start


OTTER_PAIR_TOML = """
[scenario]
name = "bench_otter_pair"
duration_s = 600.0
step_s = 0.05

[[vehicles]]
name = "leader"
model = "otter"
speed_mps = 1.5
  [vehicles.behaviour]
  kind = "route"
  waypoints_ned_m = [[0.0, 0.0], [3000.0, 0.0]]
  speed_mps = 1.5
  lookahead_m = 25.0
  acceptance_radius_m = 10.0

[[vehicles]]
name = "follower"
model = "otter"
command_delay_s = 0.5
position_ned_m = [-63.0, -20.0, 0.0]
  [vehicles.follow]
  leader = "leader"
  distance_m = 32.0
  bearing_deg = 90.0
  gains = { k0_m = 50.0, kl_m = 20.0, kp = 1.0, ks_m = 20.0 }
  u_max_mps = 3.0
  planar = true
    [vehicles.follow.link]
    rate_hz = 5.0
    latency_s = 0.1
"""
"""The Otter pair of :func:`world` as a scenario file, for the whole command."""


def command_run(repeat: int) -> float:
    """Wall time [s] of the command a user types, ``flexfollow run otter_pair.toml``:
    a fresh interpreter running the console script's entry point
    (``flexfollow._command.main``), its imports, loading and checking the file,
    the simulation, every output and the exit (median of ``repeat``).

    Twice, alternating: with the package's bytecode cached, as Python runs an
    installed package (``pip install`` compiles it; an editable install is
    cached on its first import), and as this environment runs it when it sets
    ``PYTHONDONTWRITEBYTECODE`` (every command compiles the package's ~70
    modules again). The cache goes to a temporary folder
    (``PYTHONPYCACHEPREFIX``), not into the source tree."""
    import os
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    walls: dict[str, list[float]] = {"cached": [], "compiled": []}
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "otter_pair.toml"
        scenario.write_text(OTTER_PAIR_TOML)
        cached = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        cached["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")
        compiled = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
        compiled.pop("PYTHONPYCACHEPREFIX", None)

        def once(env: dict[str, str], k: int) -> float:
            cmd = [sys.executable, "-c", "from flexfollow._command import main; main()", "run",
                   str(scenario), "--out", str(Path(tmp) / f"out{k}")]  # fmt: skip
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True, env=env)
            return time.perf_counter() - t0

        once(cached, -1)  # fills the cache
        for k in range(repeat):
            walls["cached"].append(once(cached, 2 * k))
            walls["compiled"].append(once(compiled, 2 * k + 1))
    whole = statistics.median(walls["cached"])
    again = statistics.median(walls["compiled"])
    print(f"the command `flexfollow run` on the Otter pair 600 s (a new process: imports, "
          f"file, simulation, outputs; target ≥ 300x): bytecode cached {whole:.2f} s wall, "
          f"{600.0 / whole:.0f}x real time; compiling the package at every command "
          f"(PYTHONDONTWRITEBYTECODE=1, as earlier releases measured it) {again:.2f} s, "
          f"{600.0 / again:.0f}x")  # fmt: skip
    return whole


def cli_run(repeat: int) -> None:
    """The whole ``flexfollow run`` of the Otter pair, outputs included, and each part's share:
    as a command (:func:`command_run`), and inside one interpreter (imports done)."""
    command_run(repeat)
    import tempfile
    from pathlib import Path

    from flexfollow import cli
    from flexfollow.scenario import loads

    parts: dict[str, list[float]] = {}
    wholes: list[float] = []
    names = {
        "simulation": (cli, "_run_with_progress"),
        "metrics": (cli, "_follower_metrics"),
        # the figures, the CSV and the MCAP log, split between two processes
        "outputs": (cli.Helper, "run"),
    }
    originals = {k: getattr(m, f) for k, (m, f) in names.items()}

    def timed_part(key: str) -> object:
        fn = originals[key]

        def wrapper(*a: object, **k: object) -> object:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                parts.setdefault(key, []).append(time.perf_counter() - t0)

        return wrapper

    for key, (mod, fn) in names.items():
        setattr(mod, fn, timed_part(key))
    try:
        for _ in range(repeat):
            sc = loads(OTTER_PAIR_TOML)
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                cli.run_scenario(sc, Path(tmp))
                wholes.append(time.perf_counter() - t0)
    finally:
        for key, (mod, fn) in names.items():
            setattr(mod, fn, originals[key])
    whole = statistics.median(wholes)
    print(f"cli.run_scenario in this interpreter (imports already done), Otter pair 600 s "
          f"(10 Hz outputs): {whole:.2f} s wall, {600.0 / whole:.0f}x real time")  # fmt: skip
    for key in names:
        if key not in parts:  # one process (no fork): the outputs ran by run_jobs
            continue
        m = statistics.median(parts[key])
        print(f"  {key:>10}: {m:6.2f} s  ({100 * m / whole:4.1f} %)")


def long_track(hours: float) -> None:
    """``flexfollow run`` on a generated ``hours``-long WGS-84 ship track (no alt column)."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from flexfollow.geodesy import local_level_to_geodetic

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        n = int(hours * 3600.0 / 60.0) + 1  # a fix a minute, 5 m/s, gently curving
        t = np.arange(n) * 60.0
        course = 0.3 * np.sin(t / 5000.0)
        step = 300.0 * np.column_stack([np.cos(course), np.sin(course), np.zeros(n)])
        step[0] = 0.0
        lat, lon, _ = local_level_to_geodetic(np.cumsum(step, axis=0), (58.0, 5.0, 0.0))
        rows = [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), lat.tolist(), lon.tolist(),
                                                        strict=True)]  # fmt: skip
        (folder / "ship.csv").write_text("t,lat,lon\n" + "\n".join(rows) + "\n")
        toml = f"""
[scenario]
name = "long_track"
duration_s = {float(t[-1])!r}
step_s = 0.05

[[vehicles]]
name = "ship"
  [vehicles.behaviour]
  kind = "track"
  csv = "ship.csv"

[[vehicles]]
name = "usv"
model = "otter"
command_delay_s = 0.5
position_ned_m = [0.0, -60.0, 0.0]
speed_mps = 2.0
  [vehicles.follow]
  leader = "ship"
  distance_m = 60.0
  bearing_deg = 270.0
  u_max_mps = 6.0
  planar = true
"""
        (folder / "long.toml").write_text(toml)
        code = (
            "import resource, sys, time\n"
            "from pathlib import Path\n"
            "from flexfollow import cli\n"
            "from flexfollow.scenario import load\n"
            "t0 = time.perf_counter()\n"
            "cli.run_scenario(load(Path(sys.argv[1])), Path(sys.argv[2]))\n"
            "wall = time.perf_counter() - t0\n"
            "use = resource.getrusage(resource.RUSAGE_SELF)\n"
            "print(f'{wall:.1f} {use.ru_utime + use.ru_stime:.1f} {use.ru_maxrss / 1024:.0f}')\n"
        )
        out = folder / "out"
        res = subprocess.run(
            [sys.executable, "-c", code, str(folder / "long.toml"), str(out)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        wall, cpu, peak = (float(x) for x in res.stdout.split()[-3:])
        sizes = {p.name: p.stat().st_size / 1e6 for p in out.iterdir() if p.is_file()}
    print(f"{hours:g} h recorded track ({n} fixes, {hours * 18:.0f} km): flexfollow run "
          f"{wall:.0f} s wall, {cpu:.0f} s CPU ({hours * 3600 / cpu:.0f}x real time per CPU "
          f"second), peak memory "
          f"{peak:.0f} MB; CSV {sizes.get('timeseries.csv', 0):.0f} MB, "
          f"MCAP {sizes.get('run.mcap', 0):.0f} MB")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--long-hours", type=float, default=12.8)
    parser.add_argument("--only", choices=("sim", "cli", "long"), default=None)
    args = parser.parse_args()
    if args.only == "cli":
        cli_run(args.repeat)
        return
    if args.only == "long":
        long_track(args.long_hours)
        return
    runs = [timed(2, 600.0) for _ in range(args.repeat)]
    wall = statistics.median(runs)
    print(f"10-min Otter leader + follower, dt 0.05 s, one process: {wall:.2f} s wall, "
          f"{600.0 / wall:.0f}x real time (target ≥ 200x)")  # fmt: skip
    par = statistics.median(timed(2, 600.0, parallel=True) for _ in range(args.repeat))
    print(f"  the same with the leader stepped ahead in a helper process: {par:.2f} s wall, "
          f"{600.0 / par:.0f}x real time")  # fmt: skip
    print(f"{'N vehicles':>10} {'µs per vehicle-step':>20}")
    for n in (2, 10, 100, 1000):
        duration = 60.0 if n <= 100 else 10.0
        steps = round(duration / 0.05)
        wall_n = statistics.median(timed(n, duration) for _ in range(args.repeat))
        print(f"{n:10d} {wall_n / (steps * n) * 1e6:20.1f}")
    if args.only == "sim":
        return
    parallel_speedup(args.repeat)
    cli_run(args.repeat)
    if args.long_hours > 0:
        long_track(args.long_hours)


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
