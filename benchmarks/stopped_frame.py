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

With ``--configs`` it instead runs every configuration stored in
``docs/benchmark.json`` in ``stop_restart`` and scores each run both ways: as
the benchmark does, and with the slot held in the leader's *heading* while it is
slower than 0.3 m/s. It prints each vehicle's mean RMS per configuration under
both, and the best baseline under each: what a change of convention would do
to every controller. The scorer keeps the held course (README, "Which
profile": one frame for every column, the course over ground).

Run::

    .venv/bin/python benchmarks/stopped_frame.py --vehicle otter --seeds 0,1,2,3,4,100,103
    .venv/bin/python benchmarks/stopped_frame.py --configs --seeds 0,1,2,3,4   # ~3 min
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow import Follower
from flexfollow.angles import wrap_pi
from flexfollow.bench import runner
from flexfollow.bench.situations import PROFILES, Situation, VehicleKind, build_case
from flexfollow.metrics import COURSE_HOLD_SPEED, error_vector, held_course

ROOT = Path(__file__).resolve().parents[1]

STOP = (160.0, 250.0)
"""[s] the part of the stop scored here: from 10 s after the leader's order to
stop (its speed is below 0.3 m/s by then) to its order to go again."""


def heading_frame_error(res: Any, planar: bool) -> np.ndarray:
    """|E − r_f| with the formation frame of the true leader's course over
    ground while it moves at 0.3 m/s or more, and of its heading below that
    (:func:`flexfollow.metrics.error_vector` with that ``course``)."""
    lead = res["leader"]
    speed = np.hypot(lead.velocity[:, 0], lead.velocity[:, 1])
    moving = np.arctan2(lead.velocity[:, 1], lead.velocity[:, 0])
    err = error_vector(
        res, "follower", course=np.where(speed >= COURSE_HOLD_SPEED, moving, lead.heading)
    )
    out: np.ndarray = np.linalg.norm(err[:, :2] if planar else err, axis=1)
    return out


def _both(spec: runner.Spec) -> tuple[str, str, int, float, float, bool]:
    """(label, vehicle, seed, RMS as scored, RMS in the heading frame, collided)."""
    case = build_case(spec.situation, spec.vehicle, runner._factory(spec), spec.seed)
    res = case.world.run(case.duration)
    planar = spec.vehicle is not VehicleKind.MULTIROTOR
    scored = runner.score(res, planar, case.window, case.distance, case.event)
    t, alt = res.time, heading_frame_error(res, planar)
    w = (t >= case.window[0]) & (t <= case.window[1]) & np.isfinite(alt)
    collided = scored["min_separation"] < case.collision_radius
    return (spec.label, spec.vehicle.value, spec.seed, scored["rms_error"],
            float(np.sqrt(np.mean(alt[w] ** 2))), collided)  # fmt: skip


def configs(seeds: list[int]) -> int:
    """``--configs`` (module docstring)."""
    stored = json.loads((ROOT / "docs" / "benchmark.json").read_text())
    seen: dict[tuple[str, str], runner.Spec] = {}
    for o in stored["outcomes"]:
        if o["situation"] != Situation.STOP_RESTART.value:
            continue
        seen.setdefault((o["label"], o["vehicle"]), runner.Outcome(**o).spec(0))
    specs = [replace(s, seed=k) for s in seen.values() for k in seeds]
    with runner.Workers() as pool:
        rows = pool.imap(_both, specs)
    table: dict[tuple[str, str], list[tuple[float, float, bool]]] = {}
    for label, vehicle, _, now, alt, bad in rows:
        table.setdefault((vehicle, label), []).append((now, alt, bad))
    print(f"stop_restart, seeds {seeds}: mean RMS [m] as scored | heading frame while stopped")
    for vehicle in dict.fromkeys(v for v, _ in table):
        print(f"\n{vehicle}")
        best: dict[str, tuple[float, str]] = {}
        for (v, label), runs in sorted(table.items()):
            if v != vehicle:
                continue
            now = statistics.fmean(r[0] for r in runs)
            alt = statistics.fmean(r[1] for r in runs)
            collided = any(r[2] for r in runs)
            print(f"  {label:32s} {now:7.2f} | {alt:7.2f}{'  collided' if collided else ''}")
            if not label.startswith("flexfollow") and not collided:
                for key, value in (("scored", now), ("heading", alt)):
                    if key not in best or value < best[key][0]:
                        best[key] = (value, label)
        for key, (value, label) in best.items():
            print(f"  best baseline, {key:7s}: {value:.2f} ({label})")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="otter", choices=[v.value for v in VehicleKind])
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--configs", action="store_true", help="every stored configuration, both ways")
    args = ap.parse_args(argv)
    if args.configs:
        return configs([int(s) for s in args.seeds.split(",")])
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
