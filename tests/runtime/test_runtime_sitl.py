"""End to end against a real autopilot: `flexfollow follow` drives an ArduPilot SITL boat.

The leader (2 m/s north, then an abrupt turn east) is published as
GLOBAL_POSITION_INT of system 2, clocked by the SITL; the node takes GUIDED,
arms, and must bring the boat into the slot 30 m to port and hold it, never
closer than 0.8·D to the leader. The SITL runs 5× faster than real time. The
node is given the boat's course response as identified on this SITL
(benchmarks/boat_identify.py: dead time 0.35 s, time constant 0.50 s), as
benchmarks/runtime_vs_follow.py is.
Skipped, saying so, where the ArduPilot SITL binary is absent
(FLEXFOLLOW_SITL or FLEXFOLLOW_SHARED point at it; default ../shared).
"""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from flexfollow.runtime import analysis, mav
from flexfollow.runtime.publish import Legs, parse_legs
from flexfollow.runtime.sitl import SitlBoat, node_process, run_leader, sitl_dir

pytestmark = pytest.mark.skipif(
    sitl_dir() is None,
    reason="ArduPilot SITL binary (ardupilot/bin/ardurover) absent: set FLEXFOLLOW_SITL",
)

LEG = 90.0
LEADER_START = (40.0, 30.0, 0.0)
CONFIG = """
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
[formation]
distance_m = 30.0
bearing_deg = 270.0
[limits]
max_speed_mps = 3.0
[node]
compid = 191
speedup = 5.0
record = "node.mcap"
"""


def test_node_drives_an_ardupilot_boat_into_formation(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        lport = int(s.getsockname()[1])
    legs = Legs(parse_legs(f"2@0:{LEG},2@90:{LEG}"))
    link = mav.connect(f"udpout:127.0.0.1:{lport}", source_system=2, source_component=1)
    with SitlBoat(tmp_path / "sitl", speedup=5.0) as boat:
        try:
            boat.connect()
            boat.set_params({"ARMING_CHECK": 0, "WP_SPEED": 3.0})
            boat.wait_ready()
            cfg = tmp_path / "follow.toml"
            cfg.write_text(CONFIG.format(url=boat.serial1, lport=lport))
            with node_process(cfg, tmp_path / "node.log") as node:
                boat.wait_mode(15)  # the node took GUIDED and armed (it is allowed to)
                _, track = run_leader(boat, legs, LEADER_START, 2 * LEG, extra_links=[link])
        finally:
            link.close()
    assert node.returncode == 0
    assert '"event": "shutdown"' in (tmp_path / "node.log").read_text()
    states = [legs.state(float(t)) for t in track.t]
    lead = np.array([s.position[:2] for s in states]) + np.array(LEADER_START[:2])
    lead_v = np.array([s.velocity[:2] for s in states])
    fig = analysis.figures(track.t, track.position, lead, lead_v, 30.0, 270.0, [LEG, 2 * LEG],
                           tolerance=6.0, steady_window=20.0)  # fmt: skip
    print(fig.to_dict())
    assert fig.time_to_tolerance < LEG
    assert fig.steady[0] < 1.0 and fig.steady[1] < 1.0
    assert fig.recovery[0] < LEG - 20.0
    assert fig.min_separation > 0.8 * 30.0
