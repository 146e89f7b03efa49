"""A leader and a follower of every simulated vehicle type.

Each pair: the leader runs a two-leg LOS route (with a depth change for the
AUV and an altitude change for the multirotor); the follower holds 20-30 m
astern-to-port with the paper's law, over a 2 Hz link. Prints the formation
error at the end and how fast the run was.

Run: .venv/bin/python examples/01_vehicle_pairs.py
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from flexfollow import Follower, Formation, Gains, Limits
from flexfollow.sim.leaders import WaypointRoute
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, World
from flexfollow.vehicles.auv import remus100
from flexfollow.vehicles.base import Vehicle
from flexfollow.vehicles.multirotor import multirotor
from flexfollow.vehicles.simple_marine import simple_marine
from flexfollow.vehicles.usv import cybership2, otter, telemetron

# name, factory, leader speed [m/s], leg length [m], D [m], gains, 3-D depth change [m]
PAIRS: list[tuple[str, Callable[..., Vehicle], float, float, float, Gains, float]] = [
    ("Otter USV", otter, 1.5, 600.0, 30.0, Gains.paper(), 0.0),
    ("CyberShip II (model scale)", cybership2, 0.5, 120.0, 4.0, Gains(8.0, 4.0, 1.0, 4.0), 0.0),
    ("Telemetron-like 8.5 m USV", telemetron, 5.0, 2000.0, 60.0, Gains(80.0, 40.0, 1.0, 40.0), 0.0),
    ("REMUS 100 AUV", remus100, 1.5, 600.0, 20.0, Gains(30.0, 15.0, 1.0, 15.0), 10.0),
    ("Multirotor (PX4-like)", multirotor, 5.0, 1500.0, 20.0, Gains(20.0, 10.0, 1.0, 10.0), -20.0),
    ("uSimMarine-like boat", simple_marine, 2.0, 800.0, 30.0, Gains.paper(), 0.0),
]


def run_pair(factory: Callable[..., Vehicle], speed: float, leg: float, dist: float,
             gains: Gains, dz: float) -> tuple[float, float, float]:  # fmt: skip
    leader_vehicle, follower_vehicle = factory(), factory(command_delay=0.3)
    z0 = 20.0 if factory is remus100 else (-30.0 if factory is multirotor else 0.0)
    if leader_vehicle.planar:
        wps = np.array([[0.0, 0.0], [leg, 0.0], [leg, leg]])
    else:
        wps = np.array([[0.0, 0.0, z0], [leg, 0.0, z0 + dz], [leg, leg, z0 + dz]])
    route = WaypointRoute(wps, speeds=speed, lookahead=max(10.0, dist), acceptance_radius=dist / 2)
    u_max = min(follower_vehicle.max_speed, 2.0 * speed)
    follower = Follower(Formation(dist, 225.0), gains, Limits(u_max, follower_vehicle.min_speed),
                        planar=follower_vehicle.planar)  # fmt: skip
    world = World([
        Body("leader", leader_vehicle, route, position=[0.0, 0.0, z0], speed=speed),
        Body("follower", follower_vehicle, follower, position=[-2 * dist, dist, z0],
             leader="leader", link=LeaderLink(2.0, latency=0.1, seed=3)),
    ])  # fmt: skip
    duration = 2.0 * leg / speed
    start = time.perf_counter()
    result = world.run(duration)
    elapsed = time.perf_counter() - start
    err = np.linalg.norm(result["follower"].error, axis=1)
    end_leg1 = round(0.9 * leg / speed / result.dt)  # just before the first turn
    return (
        float(err[end_leg1]),
        float(err[round(1.85 * leg / speed / result.dt)]),
        duration / elapsed,
    )


def main() -> None:
    print(f"{'vehicle':28} {'|l| end leg 1':>14} {'|l| at the end':>15} {'x real time':>12}")
    for name, factory, speed, leg, dist, gains, dz in PAIRS:
        e1, e2, rate = run_pair(factory, speed, leg, dist, gains, dz)
        print(f"{name:28} {e1:12.2f} m {e2:13.2f} m {rate:12.0f}")
        assert np.isfinite(e1) and np.isfinite(e2)


if __name__ == "__main__":
    main()
