"""End to end, the paper's pairing on two real autopilots: a boat holds station above a Sub.

An ArduSub SITL (system 2, vectored frame) dives to 5 m in GUIDED and runs a
lawnmower survey driven by the test (1 m/s legs north and south, 25 m apart);
its own GLOBAL_POSITION_INT, as the autopilot reports it, is relayed to
`flexfollow follow`, which drives an ArduRover SITL boat (system 1) in
GUIDED with the default profile at D = 0: the slot is the point on the
surface above the Sub (docs/runtime.md, "boat above a Sub"). The boat starts
39 m from the Sub's home (45 m from the Sub at the first paired report).
Both SITLs run 3× faster than real time; the two tracks are paired by the
wall clock at which the test received each report, and timed on the Sub's
clock. Both homes are at sea level (:data:`SEA_HOME`): the
Sub's simulated depth sensor measures from altitude 0.
Skipped, saying so, where the ArduSub or ArduRover SITL binary is absent.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from flexfollow import geodesy
from flexfollow.runtime import mav
from flexfollow.runtime.mav import MAV
from flexfollow.runtime.sitl import SEA_HOME, SitlBoat, free_instance, node_process, sitl_dir

_DIR = sitl_dir()
pytestmark = pytest.mark.skipif(
    _DIR is None or not (_DIR / "bin" / "ardusub").is_file(),
    reason="ArduSub SITL binary (ardupilot/bin/ardusub) absent: set FLEXFOLLOW_SITL",
)

SPEEDUP = 3.0
DEPTH = 5.0
"""The Sub's survey depth [m]."""
SUB_START = (30.0, 25.0)
"""The Sub's home, NED about the boat's [m]."""
SURVEY = ((1.0, 0.0, 110.0), (0.0, 1.0, 25.0), (-1.0, 0.0, 110.0), (0.0, 1.0, 25.0),
          (1.0, 0.0, 110.0))  # fmt: skip
"""The survey legs the test commands: (v_north, v_east [m/s], duration [s])."""
ASSEMBLE = 80.0
"""[s] from the start of the survey after which the boat is judged."""
CONFIG = """
[vehicle]
url = "{url}"
frame = "rover"
time_constant_s = 1.25
command_delay_s = 0.1
max_speed_mps = 3.0
allow_arm = true
allow_mode_change = true
[leader]
url = "udpin:127.0.0.1:{lport}"
[formation]
distance_m = 0.0
bearing_deg = 0.0
[limits]
max_speed_mps = 3.0
[node]
compid = 191
speedup = {speedup}
record = "node.mcap"
"""


def _sub_home() -> tuple[float, float, float, float]:
    lat, lon, alt = geodesy.ned_to_geodetic(np.array([*SUB_START, 0.0]), SEA_HOME[:3])
    return float(lat), float(lon), float(alt), 0.0


def _survey_velocity(t: float) -> tuple[float, float]:
    for vn, ve, dur in SURVEY:
        if t < dur:
            return vn, ve
        t -= dur
    return 0.0, 0.0


def _recorder(store: list[tuple[float, float, float]]) -> Any:
    """A pump callback keeping (wall time, lat°, lon°) of each GLOBAL_POSITION_INT."""

    def on(msg: Any) -> None:
        if msg.get_type() == "GLOBAL_POSITION_INT" and msg.lat != 0:
            store.append((time.monotonic(), msg.lat * 1e-7, msg.lon * 1e-7))

    return on


def test_node_keeps_an_ardupilot_boat_above_an_ardusub_on_survey(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        lport = int(s.getsockname()[1])
    link = mav.connect(f"udpout:127.0.0.1:{lport}", source_system=2, source_component=1)
    sub_fixes: list[tuple[float, float, float]] = []
    sub_clock: list[tuple[float, float, float]] = []  # (wall, Sub time [s], depth [m])
    boat_fixes: list[tuple[float, float, float]] = []
    cfg = tmp_path / "follow.toml"
    n = free_instance()  # two instances: the second's ports must differ from the first's
    with (
        contextlib.closing(link),
        SitlBoat(tmp_path / "sub", instance=n, frame="sub", sysid=2, speedup=SPEEDUP,
                 home=_sub_home()) as sub,
        SitlBoat(tmp_path / "boat", instance=free_instance(n + 1), speedup=SPEEDUP,
                 home=SEA_HOME) as boat,
    ):  # fmt: skip
        sub.connect()
        boat.connect()
        sub.set_params({"ARMING_CHECK": 0, "FS_GCS_ENABLE": 0})
        boat.set_params({"ARMING_CHECK": 0, "WP_SPEED": 3.0})
        sub.wait_ready()
        boat.wait_ready()
        sub.command(MAV.MAV_CMD_DO_SET_MODE, 1, 4)  # GUIDED
        sub.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)

        def relay(msg: Any) -> None:  # the Sub's own report, to the node's leader link
            if msg.get_type() == "GLOBAL_POSITION_INT":
                link.mav.global_position_int_send(
                    msg.time_boot_ms, msg.lat, msg.lon, msg.alt, msg.relative_alt,
                    msg.vx, msg.vy, msg.vz, msg.hdg,
                )  # fmt: skip
                sub_fixes.append((time.monotonic(), msg.lat * 1e-7, msg.lon * 1e-7))
                depth = -msg.alt * 1e-3  # below mean sea level, the surface here
                sub_clock.append((time.monotonic(), msg.time_boot_ms * 1e-3, depth))

        cfg.write_text(CONFIG.format(url=boat.serial1, lport=lport, speedup=SPEEDUP))
        with node_process(cfg, tmp_path / "node.log") as node:
            total = sum(d for _, _, d in SURVEY)
            sub.pump(relay)
            t0 = sub.boot_s
            next_t = 0.0
            wall_end = time.monotonic() + 3.0 * total / SPEEDUP + 120.0
            while True:
                sub.pump(relay)
                boat.pump(_recorder(boat_fixes))
                t = sub.boot_s - t0
                if t >= total:
                    break
                assert time.monotonic() < wall_end, "the SITL run took too long"
                if t >= next_t:  # the survey set-points, 10 Hz of Sub time
                    next_t = t + 0.1
                    depth = sub.track_p[-1][2] if sub.track_p else 0.0  # NED: z is depth
                    vd = min(max(0.5 * (DEPTH - depth), -0.5), 0.5)
                    vn, ve = _survey_velocity(t)
                    mav.send_velocity_setpoint(sub.conn, 2, 1, round(t * 1000), (vn, ve, vd))
                time.sleep(0.003)
    assert node.returncode == 0
    node_log = (tmp_path / "node.log").read_text()
    assert '"event": "shutdown"' in node_log
    # both tracks NED about the boat's home, paired at the boat's report times
    ws = np.array([f[0] for f in sub_fixes])
    sub_ned = np.array([geodesy.geodetic_to_ned(f[1], f[2], 0.0, SEA_HOME[:3])[:2]
                        for f in sub_fixes])  # fmt: skip
    wb = np.array([f[0] for f in boat_fixes])
    boat_ned = np.array([geodesy.geodetic_to_ned(f[1], f[2], 0.0, SEA_HOME[:3])[:2]
                         for f in boat_fixes])  # fmt: skip
    keep = (wb >= ws[0]) & (wb <= ws[-1])
    wb, boat_ned = wb[keep], boat_ned[keep]
    above = np.column_stack([np.interp(wb, ws, sub_ned[:, k]) for k in range(2)])
    rel = boat_ned - above
    gap = np.hypot(*rel.T)
    # along / across the Sub's track (its direction from the fixes 2 s apart)
    ahead = np.column_stack([np.interp(wb + 2.0 / SPEEDUP, ws, sub_ned[:, k]) for k in range(2)])
    heading = ahead - above
    heading /= np.maximum(np.hypot(*heading.T), 1e-9)[:, None]
    along = np.einsum("ij,ij->i", rel, heading)
    across = heading[:, 0] * rel[:, 1] - heading[:, 1] * rel[:, 0]
    survey_s = sum(d for _, _, d in SURVEY)
    clock = np.array(sub_clock)
    t = np.interp(wb, clock[:, 0], clock[:, 1]) - t0  # Sub seconds since the survey began
    on_survey = (clock[:, 1] - t0 >= ASSEMBLE) & (clock[:, 1] - t0 <= survey_s)
    depth = clock[on_survey, 2]
    sub_t = clock[:, 1] - t0
    legs_ned = sub_ned[(sub_t >= ASSEMBLE) & (sub_t <= survey_s)]
    surveyed = float(np.sum(np.hypot(*np.diff(legs_ned, axis=0).T)))
    speed = surveyed / (survey_s - ASSEMBLE)
    within = np.flatnonzero(gap <= 3.0)
    first = float(t[within[0]]) if within.size else math.inf
    judged = t >= ASSEMBLE
    rms = float(np.sqrt(np.mean(gap[judged] ** 2)))
    p95 = float(np.percentile(gap[judged], 95.0))
    # the Sub's depth at the boat's report times: the 3-D separation (the boat at z = 0)
    sep = np.hypot(gap, np.interp(wb, clock[:, 0], clock[:, 2]))
    print({"start_gap_m": round(float(gap[0]), 1), "first_within_3m_s": round(first, 1),
           "rms_m": round(rms, 2), "p95_m": round(p95, 2),
           "max_m": round(float(gap[judged].max()), 2),
           "mean_along_m": round(float(along[judged].mean()), 2),
           "mean_across_m": round(float(across[judged].mean()), 2),
           "std_along_m": round(float(along[judged].std()), 2),
           "std_across_m": round(float(across[judged].std()), 2),
           "sub_depth_m": [round(float(depth.min()), 2), round(float(depth.max()), 2)],
           "sub_speed_mps": round(speed, 2),
           "min_gap_m": round(float(gap[judged].min()), 2),
           "min_separation_3d_m": round(float(sep[judged].min()), 2)})  # fmt: skip
    # Measured (sea-level homes, 3x real time, two runs): the Sub at 4.98-5.01 m, the
    # boat within 3 m 26.5-26.6 s after the start, then RMS 0.26 m, p95 0.54-0.56 m,
    # max 0.81-0.83 m from the point above the Sub (docs/runtime.md). At the default
    # site's 584 m the Sub does not dive (SEA_HOME): the first assertion guards that.
    assert depth.min() > 4.0 and depth.max() < 6.0  # the Sub surveyed at 5 m
    assert speed > 0.5  # the Sub ran its survey (1 m/s demanded)
    assert gap[0] > 20.0  # the boat did have to come to the Sub
    assert first < ASSEMBLE
    assert rms < 0.8 and p95 < 1.5
