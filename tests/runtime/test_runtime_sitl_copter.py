"""End to end against ArduCopter SITL: a copter holding distance, bearing and elevation.

The test's own link takes the copter off to 10 m in GUIDED; then `flexfollow
follow` (not allowed to arm or change mode) holds a slot 8 m behind and 8 m
above a leader flying 5 m/s north, then east (abrupt turn), 10 m above home,
published as GLOBAL_POSITION_INT of system 2. The copter takes the
acceleration feed-forward in the same set-point. SITL at 5× real time.
Skipped, saying so, where the ArduCopter SITL binary is absent.
"""

from __future__ import annotations

import math
import socket
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from flexfollow.runtime import analysis, mav
from flexfollow.runtime.mav import MAV
from flexfollow.runtime.publish import Legs, parse_legs
from flexfollow.runtime.sitl import SitlBoat, node_process, run_leader, sitl_dir

_DIR = sitl_dir()
pytestmark = pytest.mark.skipif(
    _DIR is None or not (_DIR / "bin" / "arducopter").is_file(),
    reason="ArduCopter SITL binary (ardupilot/bin/arducopter) absent: set FLEXFOLLOW_SITL",
)

LEG = 60.0
D = 8.0 * math.sqrt(2.0)
LEADER_START = (25.0, 0.0, -10.0)  # 25 m north of the copter's home, 10 m up
CONFIG = """
[vehicle]
url = "{url}"
frame = "copter"
time_constant_s = 0.9
command_delay_s = 0.1
max_speed_mps = 10.0
[leader]
url = "udpin:127.0.0.1:{lport}"
[formation]
distance_m = {d}
bearing_deg = 180.0
elevation_deg = 45.0
[limits]
max_speed_mps = 8.0
max_vertical_speed_mps = 2.5
[node]
compid = 191
speedup = 5.0
"""


def test_node_flies_an_ardupilot_copter_in_formation(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        lport = int(s.getsockname()[1])
    legs = Legs(parse_legs(f"5@0:{LEG},5@90:{LEG}"))
    link = mav.connect(f"udpout:127.0.0.1:{lport}", source_system=2, source_component=1)
    with SitlBoat(tmp_path / "sitl", speedup=5.0, frame="copter") as copter:
        try:
            copter.connect()
            copter.set_params({"ARMING_CHECK": 0})
            copter.wait_ready()
            copter.command(MAV.MAV_CMD_DO_SET_MODE, 1, 4)  # GUIDED
            copter.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            copter.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0)
            copter.wait_altitude(9.0)
            cfg = tmp_path / "follow.toml"
            cfg.write_text(CONFIG.format(url=copter.serial1, lport=lport, d=D))
            with node_process(cfg, tmp_path / "node.log") as node:
                copter.wait_node(tmp_path / "node.log")
                _, track = run_leader(copter, legs, LEADER_START, 2 * LEG, extra_links=[link])
        finally:
            link.close()
    assert node.returncode == 0
    node_log = (tmp_path / "node.log").read_text()
    assert '"request_mode"' not in node_log and '"request_arm"' not in node_log
    states = [legs.state(float(t)) for t in track.t]
    lead = np.array([s.position for s in states]) + np.array(LEADER_START)
    lead_v = np.array([s.velocity for s in states])
    fig = analysis.figures(track.t, track.position, lead, lead_v, D, 180.0, [LEG, 2 * LEG],
                           tolerance=3.0, steady_window=20.0, elevation_deg=45.0)  # fmt: skip
    print(fig.to_dict())
    assert fig.time_to_tolerance < LEG
    assert fig.steady[0] < 1.0 and fig.steady[1] < 1.0
    assert fig.recovery[0] < LEG - 20.0
    assert fig.min_separation > 0.8 * D
