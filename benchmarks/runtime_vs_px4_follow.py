"""`flexfollow follow` (OFFBOARD) against PX4's own Follow-Target mode on PX4 SITL (SIH).

The run (each controller on a fresh PX4 v1.16 SITL with its SIH quadrotor,
real time): the copter takes off to 8 m (AUTO.TAKEOFF) and hovers; the
target starts 20 m north of home on the ground and goes 5 m/s north for LEG s,
then, after an abrupt turn, east for LEG s. The slot is 8 m behind and 8 m
above the target (PX4's FLW_TGT_DST = 8, FLW_TGT_HT = 8 defaults; for the
node D = 8√2 m, Ψ = 180°, Φ = 45°), so the copter starts 12 m from it.
Follow-Target gets FOLLOW_TARGET (#144) with position and velocity at 10 Hz;
the node gets GLOBAL_POSITION_INT of a leader system at 10 Hz.

    .venv/bin/python benchmarks/runtime_vs_px4_follow.py [--leg 60] [--only node|follow]

Prints the time to 3 m of the slot, the steady offset per leg (mean of the
last 20 s), the time back within 3 m after the turn and the minimum distance.

Both runs on one clock, PX4's: the target moves on PX4's ``time_boot_ms``
(read from its GCS stream on UDP 14550, extrapolated by the wall clock between
messages), not the wall clock, so its reported velocity is the derivative of
its position in the autopilot's physics (the SIH ran 2.3 % slower than the wall
clock on this machine: a wall-clocked target moving 5 m/s covered 5.12 m per
PX4 second). And both are measured alike: the copter's GLOBAL_POSITION_INT
fixes at their own ``time_boot_ms`` against the target's exact state at that
time (the node's from its MCAP recording, Follow-Target's from the benchmark's
link), so neither is charged for the time a message waited in a socket.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow import geodesy
from flexfollow.runtime import analysis, mav
from flexfollow.runtime.mav import MAV
from flexfollow.runtime.publish import Legs, parse_legs

D = 8.0 * math.sqrt(2.0)
TARGET_START = (20.0, 0.0, 0.0)
CONFIG = """
[vehicle]
url = "udpin:127.0.0.1:{vport}"
autopilot = "px4"
frame = "copter"
sysid = {sysid}
time_constant_s = {tc}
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
max_speed_mps = 10.0
max_vertical_speed_mps = 3.0
[node]
sysid = 199
record = "{record}"
"""


def px4_dir() -> Path:
    for c in (os.environ.get("FLEXFOLLOW_PX4"),
              os.environ.get("FLEXFOLLOW_SHARED") and f"{os.environ['FLEXFOLLOW_SHARED']}/px4",
              str(Path(__file__).resolve().parents[1].parent / "shared" / "px4")):  # fmt: skip
        if c and (Path(c) / "bin" / "px4").is_file():
            return Path(c)
    sys.exit("PX4 SITL (px4/bin/px4) not found: set FLEXFOLLOW_PX4")


def free_instance() -> int:
    for n in range(10):
        try:
            for port in (14540 + n, 18570 + n, 14580 + n):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind(("127.0.0.1", port))
            return n
        except OSError:
            continue
    sys.exit("no free PX4 instance")


class Px4Clock:
    """PX4's time [s] (``time_boot_ms`` of system ``sysid`` on its GCS stream),
    extrapolated by the wall clock between messages; never decreasing."""

    def __init__(self, sysid: int, port: int = 14550) -> None:
        self.sysid = sysid
        self.conn: Any = mav.connect(f"udpin:127.0.0.1:{port}", source_system=254,
                                     source_component=190, autoreconnect=False)  # fmt: skip
        self._last: tuple[float, float] | None = None  # (boot, wall): one reference, swapped whole
        self._lock = threading.Lock()
        self._returned = -math.inf
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(type=["GLOBAL_POSITION_INT", "ATTITUDE"], blocking=True,
                                     timeout=0.2)  # fmt: skip
            if m is not None and m.get_srcSystem() == self.sysid:
                boot = m.time_boot_ms * 1e-3
                last = self._last
                if last is None or boot > last[0]:
                    self._last = (boot, time.monotonic())

    def now(self) -> float:
        deadline = time.monotonic() + 10.0
        while (last := self._last) is None:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no GCS stream of PX4 system {self.sysid} on UDP 14550")
            time.sleep(0.01)
        boot, wall = last
        with self._lock:
            self._returned = max(self._returned, boot + min(time.monotonic() - wall, 0.5))
            return self._returned

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


class Px4:
    def __init__(self, work: Path) -> None:
        self.n = free_instance()
        self.sysid = self.n + 1
        work.mkdir(parents=True, exist_ok=True)
        self.log_path = work / "px4.log"
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            ["bash", str(px4_dir() / "sitl.sh"), str(work / "px4"), "-i", str(self.n)],
            stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        deadline = time.monotonic() + 60.0
        while b"Ready for takeoff" not in self.log_path.read_bytes():
            if time.monotonic() > deadline:
                raise TimeoutError("PX4 not ready")
            time.sleep(0.2)
        self.port = 14540 + self.n

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._log.close()


class Link:
    """The benchmark's own link on PX4's API port: commands, monitor, FOLLOW_TARGET."""

    def __init__(self, px4: Px4) -> None:
        self.px4 = px4
        self.conn: Any = mav.connect(f"udpin:127.0.0.1:{px4.port}", source_system=255,
                                     source_component=190, autoreconnect=False)  # fmt: skip
        self.home: tuple[float, float, float] | None = None
        self.t: list[float] = []  # PX4's time_boot_ms of each fix [s]
        self.p: list[tuple[float, float, float]] = []
        self.mode = -1
        self.armed = False
        self.acks: dict[int, int] = {}

    def pump(self) -> None:
        for _ in range(500):
            m = self.conn.recv_msg()
            if m is None:
                return
            if m.get_srcSystem() != self.px4.sysid:
                continue
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.mode = int(m.custom_mode)
                self.armed = bool(m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "COMMAND_ACK":
                self.acks[int(m.command)] = int(m.result)
            elif kind == "GLOBAL_POSITION_INT" and m.lat != 0:
                if self.home is None:
                    self.home = (m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
                ned = geodesy.geodetic_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, self.home)
                self.t.append(m.time_boot_ms * 1e-3)
                self.p.append((float(ned[0]), float(ned[1]), float(ned[2])))
            self.on_message(kind, m)

    def on_message(self, kind: str, m: Any) -> None:
        """Each of PX4's messages after the link's own bookkeeping (a subclass that
        records more, benchmarks/px4_identify.py, overrides it)."""

    def command(self, cmd: int, *params: float, timeout: float = 15.0) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        deadline = time.monotonic() + timeout
        self.acks.pop(cmd, None)
        while self.acks.get(cmd) != MAV.MAV_RESULT_ACCEPTED:
            if time.monotonic() > deadline:
                raise TimeoutError(f"PX4 did not accept command {cmd}: {self.acks.get(cmd)}")
            self.conn.mav.command_long_send(self.px4.sysid, 1, cmd, 0, *p)
            end = time.monotonic() + 0.5
            while time.monotonic() < end and cmd not in self.acks:
                self.pump()
                time.sleep(0.02)

    def wait(self, predicate: Any, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise TimeoutError(what)
            self.pump()
            time.sleep(0.05)

    def takeoff(self, height: float) -> None:
        self.wait(lambda: self.home is not None and self.mode >= 0, 30.0, "no position")
        assert self.home is not None
        self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        self.command(MAV.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan,
                     self.home[2] + height)  # fmt: skip
        self.wait(lambda: bool(self.p) and -self.p[-1][2] > height - 0.5, 40.0, "no takeoff")
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            self.pump()
            time.sleep(0.05)


def _target(legs: Legs, t: float, home: tuple[float, float, float]) -> tuple[Any, ...]:
    s = legs.state(t)
    lat, lon, alt = geodesy.ned_to_geodetic(s.position + np.array(TARGET_START), home)
    v = (float(s.velocity[0]), float(s.velocity[1]), float(s.velocity[2]))
    return float(lat), float(lon), float(alt), v, s.heading


def run_follow(leg: float, work: Path) -> dict[str, Any]:
    px4 = Px4(work)
    clock = None
    try:
        clock = Px4Clock(px4.sysid)
        link = Link(px4)
        link.takeoff(8.0)
        assert link.home is not None
        legs = Legs(parse_legs(f"5@0:{leg},5@90:{leg}"))
        follow = mav.mode_number(mav.Autopilot.PX4, mav.Frame.COPTER, mav.Mode.FOLLOW)
        start = clock.now()
        switched = False
        while (t := clock.now() - start) < 2 * leg:
            lat, lon, alt, v, h = _target(legs, t if switched else 0.0, link.home)
            mav.send_follow_target(link.conn, round(t * 1000), lat, lon, alt,
                                   v if switched else (0.0, 0.0, 0.0), h)  # fmt: skip
            if not switched and t > 1.0:
                mav.send_set_mode(link.conn, px4.sysid, 1, mav.Autopilot.PX4, follow)
                link.wait(lambda: link.mode == follow, 10.0, "no Follow-Target mode")
                start, switched = clock.now(), True
                continue
            link.pump()
            time.sleep(0.1)
        tt = np.asarray(link.t) - start
        own = np.asarray(link.p)
    finally:
        if clock is not None:
            clock.close()
        px4.close()
    return _measured(tt, own, legs, leg) | {"home": link.home, "start_px4_s": start}


NODE_TIME_CONSTANT = 0.15
"""The node's ``vehicle.time_constant_s`` for PX4 SIH [s], which sets its gains
(loop time constant K = 2 τ + 4 τ_d = 0.7 s with τ_d = 0.1 s). Not the copter's
lag: identified on this SITL (docs/runtime.md, "PX4 SIH's response"), a velocity
step is 0.65 done in 0.35-0.45 s after 0.1-0.2 s, then creeps to 1 over ~7 s
(PX4's PI velocity loop against SIH's drag), which the margin rule would turn
into K ≈ 1.4 s. A stiffer position loop is what rejects the EKF's velocity
error (0.25 m/s, 16-20 s period, along the body's right axis) that PX4
regulates the copter on: measured, τ = 0.6 / 0.4 / 0.3 / 0.2 / 0.15 s gave
steady offsets of 0.55-0.69 / 0.40-0.54 / 0.32-0.43 / 0.25-0.32 / 0.21-0.26 m."""


def run_node(leg: float, work: Path, time_constant: float = NODE_TIME_CONSTANT) -> dict[str, Any]:
    px4 = Px4(work)
    clock = None
    node = None
    try:
        clock = Px4Clock(px4.sysid)
        link = Link(px4)
        link.takeoff(8.0)
        home = link.home
        assert home is not None
        link.conn.close()  # the node takes over PX4's API port
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            lport = int(s.getsockname()[1])
        cfg = work / "node.toml"
        cfg.write_text(CONFIG.format(vport=px4.port, sysid=px4.sysid, lport=lport, d=D,
                                     record=work / "node.mcap", tc=time_constant))  # fmt: skip
        node_log = work / "node.log"
        node = subprocess.Popen(
            [sys.executable, "-c", "from flexfollow.cli import main; main()", "follow", str(cfg)],
            stdout=node_log.open("wb"), stderr=subprocess.STDOUT,
        )  # fmt: skip
        leader = mav.connect(f"udpout:127.0.0.1:{lport}", source_system=200, source_component=1)
        legs = Legs(parse_legs(f"5@0:{leg},5@90:{leg}"))
        deadline = time.monotonic() + 60.0
        while '"mode": "offboard", "custom_mode": 393216, "armed": true' not in (
            node_log.read_text() if node_log.exists() else ""
        ):
            if time.monotonic() > deadline:
                raise TimeoutError("the node did not take OFFBOARD")
            lat, lon, alt, v, h = _target(legs, 0.0, home)
            mav.send_global_position_int(leader, 0, lat, lon, alt, 0.0, (0.0, 0.0, 0.0), h)
            time.sleep(0.1)
        start = clock.now()
        while (t := clock.now() - start) < 2 * leg:
            lat, lon, alt, v, h = _target(legs, t, home)
            mav.send_global_position_int(leader, round(t * 1000) + 1, lat, lon, alt, 0.0, v, h)
            time.sleep(0.1)
        leader.close()
    finally:
        if node is not None:
            node.send_signal(signal.SIGTERM)
            try:
                node.wait(timeout=10)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait()
        if clock is not None:
            clock.close()
        px4.close()
    tt, own = _own_fixes(work / "node.mcap", px4.sysid, home)
    # the reference point and the target's start on PX4's clock, so a run can be
    # split into what the node saw (its recording) and where the copter was
    return _measured(tt - start, own, legs, leg) | {"home": home, "start_px4_s": start}


def _own_fixes(path: Path, sysid: int, home: Any) -> tuple[Any, Any]:
    """(PX4 time [s], NED about ``home``) of the copter's GLOBAL_POSITION_INT in a recording."""
    from flexfollow.runtime.record import read

    t, ll = [], []
    for topic, msg in read(path):
        if (topic == "/mavlink/in" and msg["type"] == "GLOBAL_POSITION_INT"
                and msg["link"] == "vehicle" and msg["src_system"] == sysid):  # fmt: skip
            f = msg["fields"]
            t.append(f["time_boot_ms"] * 1e-3)
            ll.append((f["lat"] * 1e-7, f["lon"] * 1e-7, f["alt"] * 1e-3))
    a = np.asarray(ll)
    ned = geodesy.geodetic_to_ned(a[:, 0], a[:, 1], a[:, 2], home)
    order = np.argsort(t, kind="stable")
    return np.asarray(t)[order], np.asarray(ned)[order]


def _measured(tt: Any, own: Any, legs: Legs, leg: float) -> dict[str, Any]:
    """Figures of the fixes from the target's start on: the target's exact state at each."""
    keep = tt >= 0.0
    tt, own = tt[keep], own[keep]
    states = [legs.state(float(x)) for x in tt]
    lead = np.array([s.position for s in states]) + np.array(TARGET_START)
    lead_v = np.array([s.velocity for s in states])
    return _figures(tt, own, lead, lead_v, leg)


def _figures(t: Any, own: Any, lead: Any, lead_v: Any, leg: float) -> dict[str, Any]:
    fig = analysis.figures(t, own, lead, lead_v, D, 180.0, [leg, 2 * leg], tolerance=3.0,
                           steady_window=20.0, elevation_deg=45.0)  # fmt: skip
    return fig.to_dict()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--leg", type=float, default=60.0)
    ap.add_argument("--only", choices=("node", "follow"))
    ap.add_argument("--time-constant", type=float, default=NODE_TIME_CONSTANT,
                    help="the node's vehicle.time_constant_s [s]: its gains follow it")  # fmt: skip
    ap.add_argument("--out", type=Path, default=Path("out/runtime_vs_px4_follow.json"))
    args = ap.parse_args()
    results = {}
    for kind in [args.only] if args.only else ["node", "follow"]:
        work = (args.out.parent / f"runtime_vs_px4_follow-{kind}").resolve()
        if kind == "node":
            results[kind] = run_node(args.leg, work, args.time_constant)
        else:
            results[kind] = run_follow(args.leg, work)
        print(kind, json.dumps(results[kind]), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"leg_s": args.leg, "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
