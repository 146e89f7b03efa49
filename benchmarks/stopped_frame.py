"""Which frame a stopped leader's slot is scored in, against the one the law holds.

In ``stop_restart`` the leader stops for 100 s (150-250 s) and drifts with the
current. The benchmark's scorer (:func:`flexfollow.metrics.error_vector`) holds
the slot in the leader's course over ground of the last sample above 0.3 m/s;
the law (G23, docs/guidance-law.md §8.11) holds it by the leader's reported
heading, as ArduPilot's FOLLOW rotates its offset by the lead's heading. Where
the current turns the course while the leader slows, the two frames differ by
Δ, and a follower that keeps still beside the stopped leader is scored 2 D
sin(Δ/2) off its slot for the whole stop. For each seed this prints the held
course, the leader's heading, Δ, that offset and the law's mean scored error
during the stop (the slot profile, the benchmark's own case).

Run::

    .venv/bin/python benchmarks/stopped_frame.py --vehicle otter --seeds 0,1,2,3,4,100,103
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from flexfollow import Follower
from flexfollow.angles import wrap_pi
from flexfollow.bench import runner
from flexfollow.bench.situations import PROFILES, Situation, VehicleKind, build_case
from flexfollow.metrics import held_course

STOP = (160.0, 250.0)
"""[s] the part of the stop scored here: from 10 s after the leader's order to
stop (its speed is below 0.3 m/s by then) to its order to go again."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="otter", choices=[v.value for v in VehicleKind])
    ap.add_argument("--seeds", default="0,1,2,3,4")
    args = ap.parse_args(argv)
    kind = VehicleKind(args.vehicle)
    dist = PROFILES[kind].distance
    print(
        f"{'seed':>5s} {'held course':>12s} {'heading':>8s} {'delta':>7s} "
        f"{'2D sin(delta/2)':>16s} {'law error in the stop':>22s}"
    )
    for seed in (int(s) for s in args.seeds.split(",")):
        case = build_case(Situation.STOP_RESTART, kind, Follower.for_vehicle, seed)
        res = case.world.run(case.duration)
        lead = res["leader"]
        t = res.time
        w = (t >= STOP[0]) & (t <= STOP[1])
        course = float(held_course(lead.velocity)[w][-1])
        heading = float(np.unwrap(lead.heading[w])[-1])
        delta = abs(wrap_pi(course - heading))
        err = runner.true_formation_error(res, kind is not VehicleKind.MULTIROTOR)[w]
        print(
            f"{seed:5d} {math.degrees(course) % 360:11.1f}° {math.degrees(heading) % 360:7.1f}° "
            f"{math.degrees(delta):6.1f}° {2 * dist * math.sin(delta / 2):15.1f} m "
            f"{float(np.nanmean(err)):20.1f} m"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
