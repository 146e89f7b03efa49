"""An Otter USV takes station 30 m to port of another, built in code.

``python -m flexfollow.demo`` runs it. (``flexfollow demo``, the command
line's demo, runs the paper's Fig. 5 scenario file instead; this module
shows the same kind of world assembled by hand, without a scenario file.)

The leader (an Otter on a LOS waypoint route at 1.5 m/s) knows nothing of
the follower. The follower (an Otter with a 0.5 s command delay) runs the
paper's law with its Fig. 5 gains, receiving the leader's GNSS position and
velocity over a 2 Hz link with 0.2 s latency and 10 % loss. The demo prints
how the formation error, distance and bearing settle.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from flexfollow import Follower, Formation, Gains, Limits
from flexfollow.guidance import Phase
from flexfollow.sim.disturbances import GnssNoise
from flexfollow.sim.leaders import WaypointRoute
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, World, distance, relative_bearing
from flexfollow.vehicles.usv import otter


def build(seed: int) -> World:
    route = WaypointRoute(
        np.array([[0.0, 0.0], [600.0, 350.0], [600.0, 1200.0]]),
        speeds=1.5,
        lookahead=25.0,
        acceptance_radius=15.0,
    )
    follower = Follower(Formation(30.0, 270.0), Gains.paper(), Limits(u_max=3.0), planar=True)
    link = LeaderLink(
        rate_hz=2.0,
        latency=0.2,
        loss=0.1,
        position_noise=GnssNoise(0.3, 0.6, seed=seed + 1, time_constant=30.0),
        seed=seed,
    )
    return World(
        [
            Body("leader", otter(), route, position=np.zeros(3), heading=0.52, speed=1.5),
            Body(
                "follower",
                otter(command_delay=0.5),
                follower,
                position=np.array([-150.0, 60.0, 0.0]),
                heading=0.0,
                leader="leader",
                link=link,
                navigation_noise=GnssNoise(0.3, 0.6, seed=seed + 2, time_constant=30.0),
            ),
        ],
        dt=0.05,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m flexfollow.demo", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--seed", type=int, default=1, help="seed of every random process")
    parser.add_argument("--duration", type=float, default=900.0, help="simulated time [s]")
    args = parser.parse_args(argv)

    start = time.perf_counter()
    result = build(args.seed).run(args.duration)
    elapsed = time.perf_counter() - start
    f = result["follower"]
    dist = distance(result, "follower", "leader")
    bearing = relative_bearing(result, "follower", "leader")
    err = np.linalg.norm(f.error, axis=1)
    phase_names = {int(p): p.name.lower() for p in Phase}
    print("Otter follower holding D = 30 m, Ψ = 270° (port) behind an Otter leader")
    print(
        f"{'t [s]':>7} {'|l| [m]':>9} {'dist [m]':>9} {'bearing [°]':>12} {'speed [m/s]':>12} phase"
    )
    step = round(60.0 / result.sample_dt)
    for k in range(0, len(result.time) - 1, step):
        speed = float(np.hypot(*f.velocity[k, :2]))
        print(
            f"{result.time[k]:7.0f} {err[k]:9.2f} {dist[k]:9.2f} {bearing[k]:12.1f} "
            f"{speed:12.2f} {phase_names.get(int(f.phase[k]), '-')}"
        )
    sent, dropped, delivered = result.link_counters["follower"]
    print(f"link: {sent} reports sent, {dropped} lost, {delivered} delivered")
    rate = args.duration / elapsed
    print(f"simulated {args.duration:.0f} s in {elapsed:.2f} s ({rate:.0f}x real time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
