"""`flexfollow follow` against ArduPilot's own FOLLOW mode on a SITL boat (docs/runtime.md).

The run (both controllers, each on a fresh ArduRover SITL boat): the leader
goes 2 m/s north for LEG s, then turns abruptly east for LEG s; it is
published as GLOBAL_POSITION_INT of system 2 at 10 Hz, clocked by the SITL.
The follower's slot is 30 m to port; it starts 50 m behind the slot
(leader start = follower home + (50, 30) m NED), speed cap 3 m/s (WP_SPEED
for FOLLOW, limits.max_speed_mps for the node). FOLLOW uses FOLL_OFS_TYPE 1
(offsets in the leader's heading frame), FOLL_OFS_Y = −30. The node is told the
boat's course response as identified on this SITL (benchmarks/boat_identify.py:
dead time 0.35 s, time constant 0.50 s) in ``time_constant_s`` and
``command_delay_s``, from which its gains and its lead in turns follow.

    .venv/bin/python benchmarks/runtime_vs_follow.py [--leg 200] [--speedup 5] [--only node|follow]

Prints time to 6 m, steady offset per leg (mean of the last 60 s), time back
within 6 m after the turn and the minimum separation, and writes them as JSON.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from flexfollow.runtime import analysis, mav
from flexfollow.runtime.mav import MAV
from flexfollow.runtime.publish import Legs, parse_legs
from flexfollow.runtime.sitl import SitlBoat, node_process, run_leader, sitl_dir

D, BEARING, TOL = 30.0, 270.0, 6.0
LEADER_START = (50.0, 30.0, 0.0)
NODE_CONFIG = """
[vehicle]
url = "{url}"
frame = "rover"
time_constant_s = 0.5
command_delay_s = 0.35
max_speed_mps = 3.0
allow_arm = true
allow_mode_change = true
[leader]
url = "udpin:127.0.0.1:{lport}"
sysid = 2
[formation]
distance_m = 30.0
bearing_deg = 270.0
[limits]
max_speed_mps = 3.0
[node]
sysid = 1
compid = 191
speedup = {speedup}
record = "{record}"
"""
COMMON = {"ARMING_CHECK": 0, "WP_SPEED": 3.0}
FOLLOW = {"FOLL_ENABLE": 1, "FOLL_SYSID": 2, "FOLL_OFS_TYPE": 1, "FOLL_OFS_X": 0.0,
          "FOLL_OFS_Y": -30.0, "FOLL_OFS_Z": 0.0, "FOLL_DIST_MAX": 300.0}  # fmt: skip


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_once(kind: str, leg: float, speedup: float, work: Path) -> dict:
    legs = Legs(parse_legs(f"2@0:{leg},2@90:{leg}"))
    duration = 2 * leg
    links = []
    with SitlBoat(work / f"sitl-{kind}", speedup=speedup) as boat, contextlib.ExitStack() as stack:
        boat.connect()
        boat.set_params(COMMON | (FOLLOW if kind == "follow" else {}))
        boat.wait_ready()
        if kind == "follow":
            boat.command(MAV.MAV_CMD_DO_SET_MODE, 1, 6)
            boat.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        else:
            lport = _free_udp_port()
            cfg = work / "node.toml"
            cfg.write_text(NODE_CONFIG.format(url=boat.serial1, lport=lport, speedup=speedup,
                                              record=work / "node.mcap"))  # fmt: skip
            stack.enter_context(node_process(cfg, work / "node.log"))  # SIGTERM on leaving
            links.append(mav.connect(f"udpout:127.0.0.1:{lport}", source_system=2,
                                     source_component=1))  # fmt: skip
            boat.wait_mode(15)  # the node has taken GUIDED and armed: the run starts
        try:
            _, track = run_leader(boat, legs, LEADER_START, duration, extra_links=links,
                                  inject=kind == "follow")  # fmt: skip
        finally:
            for link in links:
                link.close()
    import numpy as np

    states = [legs.state(float(t)) for t in track.t]
    lead = np.array([s.position[:2] for s in states]) + np.array(LEADER_START[:2])
    lead_v = np.array([s.velocity[:2] for s in states])
    fig = analysis.figures(track.t, track.position, lead, lead_v, D, BEARING, [leg, 2 * leg],
                           tolerance=TOL, steady_window=min(60.0, leg / 2))  # fmt: skip
    return fig.to_dict()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--leg", type=float, default=200.0)
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--only", choices=("node", "follow"))
    ap.add_argument("--out", type=Path, default=Path("out/runtime_vs_follow.json"))
    args = ap.parse_args()
    if sitl_dir() is None:
        print("ArduPilot SITL (bin/ardurover) not found: set FLEXFOLLOW_SITL", file=sys.stderr)
        sys.exit(2)
    results = {}
    kinds = [args.only] if args.only else ["node", "follow"]
    for kind in kinds:
        work = (args.out.parent / f"runtime_vs_follow-{kind}").resolve()
        work.mkdir(parents=True, exist_ok=True)
        start = time.monotonic()
        results[kind] = run_once(kind, args.leg, args.speedup, work)
        results[kind]["wall_s"] = round(time.monotonic() - start, 1)
        print(kind, json.dumps(results[kind]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"leg_s": args.leg, "speedup": args.speedup,
                                    "results": results}, indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
