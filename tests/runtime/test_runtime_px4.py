"""End to end against PX4 (v1.16 SITL, SIH quadrotor) in OFFBOARD.

`flexfollow follow` streams set-points for 1 s, switches PX4 to OFFBOARD,
arms, and climbs into a slot 8 m behind and 8 m above a leader that flies
10 m above home at 5 m/s north and, after an abrupt turn, east
(GLOBAL_POSITION_INT of a leader system); the slot starts right above the
copter. PX4's SIH runs in real time only,
so the legs are short. What it checks: the OFFBOARD hand-over, reaching the
slot, coming back to it after the turn, never closer than 0.8·D. (The steady
offsets are printed; the longer legs of benchmarks/runtime_vs_px4_follow.py
compare them with PX4 Follow-Target's, docs/runtime.md.) The node's
time_constant_s of 0.15 s sets its gains for PX4 SIH (the benchmark's
NODE_TIME_CONSTANT, which says why).
Skipped, saying so, where the PX4 SITL binary is absent
(FLEXFOLLOW_PX4, or FLEXFOLLOW_SHARED/px4, or ../shared/px4).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from flexfollow import geodesy
from flexfollow.runtime import analysis, mav
from flexfollow.runtime.publish import Legs, parse_legs


def _px4_dir() -> Path | None:
    env = os.environ.get("FLEXFOLLOW_PX4")
    shared = os.environ.get("FLEXFOLLOW_SHARED")
    root = Path(__file__).resolve().parents[2]
    candidates = [Path(env)] if env else []
    if shared:
        candidates.append(Path(shared) / "px4")
    candidates.append(root.parent / "shared" / "px4")
    for c in candidates:
        if (c / "bin" / "px4").is_file() and (c / "sitl.sh").is_file():
            return c
    return None


PX4 = _px4_dir()
pytestmark = pytest.mark.skipif(
    PX4 is None, reason="PX4 SITL binary (px4/bin/px4) absent: set FLEXFOLLOW_PX4"
)

LEG = 25.0
D = 8.0 * math.sqrt(2.0)
LEADER_START = (8.0, 0.0, -10.0)  # the slot starts right above the copter, 18 m up
CONFIG = """
[vehicle]
url = "udpin:127.0.0.1:{vport}"
autopilot = "px4"
frame = "copter"
sysid = {sysid}
time_constant_s = 0.15
command_delay_s = 0.1
max_speed_mps = 10.0
allow_arm = true
allow_mode_change = true
[leader]
url = "udpin:127.0.0.1:{lport}"
sysid = 200
[formation]
distance_m = {d}
bearing_deg = 180.0
elevation_deg = 45.0
[limits]
max_speed_mps = 8.0
max_vertical_speed_mps = 2.5
[node]
sysid = 199
record = "node.mcap"
"""


def _free_instance() -> int:
    for n in range(0, 10):
        ok = True
        for port in (14540 + n, 18570 + n, 14580 + n):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    ok = False
        if ok:
            return n
    raise RuntimeError("no free PX4 instance")


def _events(log: Path) -> list[dict]:  # type: ignore[type-arg]
    out = []
    for line in log.read_text().splitlines() if log.exists() else []:
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def _wait(predicate, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(what)
        time.sleep(0.1)


def test_node_flies_px4_in_offboard(tmp_path: Path) -> None:
    assert PX4 is not None
    n = _free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        lport = int(s.getsockname()[1])
    px4_log = (tmp_path / "px4.log").open("wb")
    px4 = subprocess.Popen(["bash", str(PX4 / "sitl.sh"), str(tmp_path / "px4"), "-i", str(n)],
                           stdout=px4_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                           start_new_session=True)  # fmt: skip
    node = None
    link = mav.connect(f"udpout:127.0.0.1:{lport}", source_system=200, source_component=1)
    legs = Legs(parse_legs(f"5@0:{LEG},5@90:{LEG}"))
    node_log = tmp_path / "node.log"
    try:
        _wait(lambda: b"Ready for takeoff" in (tmp_path / "px4.log").read_bytes(), 60.0,
              "PX4 not ready")  # fmt: skip
        cfg = tmp_path / "follow.toml"
        cfg.write_text(CONFIG.format(vport=14540 + n, sysid=n + 1, lport=lport, d=D))
        node = subprocess.Popen(
            [sys.executable, "-c", "from flexfollow.cli import main; main()", "follow", str(cfg)],
            stdout=node_log.open("wb"), stderr=subprocess.STDOUT,
        )  # fmt: skip

        def offboard_armed() -> bool:
            modes = [e for e in _events(node_log) if e["event"] == "vehicle_mode"]
            return bool(modes) and modes[-1]["mode"] == "offboard" and modes[-1]["armed"]

        _wait(offboard_armed, 60.0, "the node did not get PX4 into OFFBOARD, armed")
        ref = next(e for e in _events(node_log) if e["event"] == "reference")
        home = (ref["lat"], ref["lon"], ref["alt"])
        start = time.monotonic()
        offset = np.array(LEADER_START)
        while (t := time.monotonic() - start) < 2 * LEG:
            s = legs.state(t)
            lat, lon, alt = geodesy.ned_to_geodetic(s.position + offset, home)
            v = (float(s.velocity[0]), float(s.velocity[1]), float(s.velocity[2]))
            mav.send_global_position_int(
                link, round(t * 1000), float(lat), float(lon), float(alt), 10.0, v, s.heading
            )
            time.sleep(0.1)
    finally:
        if node is not None:
            node.send_signal(signal.SIGTERM)
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait()
        link.close()
        os.killpg(px4.pid, signal.SIGTERM)
        try:
            px4.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(px4.pid, signal.SIGKILL)
            px4.wait()
        px4_log.close()
    assert node.returncode == 0
    t, own, lead, lead_v = analysis.tracks_from_recording(
        tmp_path / "node.mcap", vehicle_sysid=n + 1, leader_sysid=200, three_d=True
    )
    t = t - t[0]
    fig = analysis.figures(t, own, lead, lead_v, D, 180.0, [LEG, float(t[-1])],
                           tolerance=3.0, steady_window=6.0, elevation_deg=45.0)  # fmt: skip
    print(fig.to_dict())
    assert fig.time_to_tolerance < LEG  # climbed into the slot
    assert fig.recovery[0] < LEG - 5.0  # back within 3 m after the turn
    assert fig.min_separation > 0.8 * D
