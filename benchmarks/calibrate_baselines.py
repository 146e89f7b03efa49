"""Calibrate the ArduPilot and PX4 baselines against the real follow modes in SITL.

Runs one leader and one offset through each pair and prints how far the
re-implementation is from the real mode:

* ArduPilot Rover 4.6.2 FOLLOW (mode 6), boat frame, software in the loop,
  against ``ardupilot_classic`` (:class:`flexfollow.baselines.ArduPilotFollow`)
  on the simulator's ``simple_marine`` and ``otter``. The leader is this
  program, sending GLOBAL_POSITION_INT as MAVLink system 2 (FOLL_SYSID 2).
* PX4 v1.16.2 Follow-Target (AUTO / FOLLOW_TARGET) on its SIH quadrotor
  against ``px4`` (:class:`flexfollow.baselines.PX4FollowTarget`) on the
  simulator's ``multirotor``. The leader sends FOLLOW_TARGET messages.

The leader runs a fixed path (straight north, a constant-rate 90° right turn,
then east), timed by the autopilot's own clock (``time_boot_ms``), so a
``--speedup`` above 1 (ArduPilot only) changes the wall time, not the
physics. Metrics per run (error e = follower − target point, resolved in the
leader's course frame): time until |e| ≤ X for good before the turn; mean
along / across error over the last 20 s before the turn; peak |e| after the
turn starts; time from the turn's start until |e| ≤ X for good; mean along /
across over the last 15 s.

Needs the SITL builds (``--ardupilot DIR``, ``--px4 DIR``: the folders with
``sitl.sh``) and pymavlink (``pip install 'flexfollow[calibrate]'``). Not run
in CI. Example::

    MAVLINK20=1 .venv/bin/python benchmarks/calibrate_baselines.py \\
        --ardupilot ../shared/ardupilot --px4 ../shared/px4 --speedup 4 \\
        --out out/calibration.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from flexfollow.baselines import (
    ArduPilotFollow,
    ArduPilotParams,
    PX4FollowTarget,
    PX4FollowTargetParams,
)
from flexfollow.geodesy import geodetic_to_ned, ned_to_geodetic
from flexfollow.parameters import Formation, Limits
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, World
from flexfollow.state import VehicleState
from flexfollow.vehicles.multirotor import IRIS, multirotor
from flexfollow.vehicles.simple_marine import simple_marine
from flexfollow.vehicles.usv import otter

FloatArray = np.ndarray


# --------------------------------------------------------------------------
# The leader's path and the scores
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class LeaderPath:
    """North at ``speed`` for ``straight`` s, a right turn at ``turn_rate_deg`` to
    east, then east; stationary before τ = 0. NED about ``start`` [m]."""

    start: tuple[float, float, float]
    speed: float
    straight: float
    turn_rate_deg: float
    after: float

    @property
    def turn_time(self) -> float:
        return 90.0 / self.turn_rate_deg

    @property
    def duration(self) -> float:
        return self.straight + self.turn_time + self.after

    def at(self, tau: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position (T, 3), velocity (T, 3), course (T,) [rad] at times τ [s]."""
        tau = np.atleast_1d(np.asarray(tau, dtype=np.float64))
        w = math.radians(self.turn_rate_deg)
        r = self.speed / w
        u = self.speed
        t1, t2 = self.straight, self.straight + self.turn_time
        pos = np.zeros((tau.size, 3))
        vel = np.zeros((tau.size, 3))
        chi = np.zeros(tau.size)
        a = tau < t1
        pos[a, 0] = u * np.maximum(tau[a], 0.0)
        vel[a, 0] = np.where(tau[a] >= 0.0, u, 0.0)
        b = (tau >= t1) & (tau < t2)
        th = w * (tau[b] - t1)
        pos[b, 0] = u * t1 + r * np.sin(th)
        pos[b, 1] = r * (1.0 - np.cos(th))
        vel[b, 0], vel[b, 1], chi[b] = u * np.cos(th), u * np.sin(th), th
        c = tau >= t2
        pos[c, 0] = u * t1 + r
        pos[c, 1] = r + u * (tau[c] - t2)
        vel[c, 1], chi[c] = u, math.pi / 2.0
        pos += np.asarray(self.start)
        return pos, vel, chi


class PathTrajectory:
    """:class:`LeaderPath` as a simulator trajectory (the leader starts at t = go)."""

    def __init__(self, path: LeaderPath, go: float = 0.0) -> None:
        self.path, self.go = path, go

    def sample(self, times: Any) -> tuple[FloatArray, FloatArray]:
        p, v, _ = self.path.at(np.asarray(times, dtype=np.float64) - self.go)
        return p, v

    def state(self, t: float) -> VehicleState:
        p, v, chi = self.path.at(np.array([t - self.go]))
        tau = t - self.go
        turning = self.path.straight <= tau < self.path.straight + self.path.turn_time
        return VehicleState(
            position=p[0],
            velocity=v[0],
            heading=float(chi[0]),
            yaw_rate=math.radians(self.path.turn_rate_deg) if turning else 0.0,
        )


@dataclass(frozen=True)
class Scores:
    """How one follower did (SI; None where the event never happened)."""

    time_to_within: float | None
    along_before_turn: float
    across_before_turn: float
    peak_after_turn: float
    settle_after_turn: float | None
    along_end: float
    across_end: float


def score(
    tau: FloatArray,
    follower: FloatArray,
    path: LeaderPath,
    offset: tuple[float, float],
    within: float,
) -> Scores:
    """Scores of a follower track (N, E at leader-time τ) against the offset point."""
    lp, _, chi = path.at(tau)
    c, s = np.cos(chi), np.sin(chi)
    x, y = offset
    target = lp[:, :2] + np.stack([x * c - y * s, x * s + y * c], axis=1)
    e = follower[:, :2] - target
    along = e[:, 0] * c + e[:, 1] * s
    across = -e[:, 0] * s + e[:, 1] * c
    dist = np.hypot(along, across)
    t1 = path.straight
    t_end = path.duration

    def settle(since: float, until: float) -> float | None:
        m = (tau >= since) & (tau <= until)
        bad = np.flatnonzero(m & (dist > within))
        if bad.size == 0:
            return 0.0
        last = bad[-1]
        if last + 1 >= tau.size or tau[last + 1] > until:
            return None
        return float(tau[last + 1] - since)

    before = (tau >= t1 - 20.0) & (tau < t1)
    end = tau >= t_end - 15.0
    after = tau >= t1
    return Scores(
        time_to_within=settle(0.0, t1),
        along_before_turn=float(np.mean(along[before])),
        across_before_turn=float(np.mean(across[before])),
        peak_after_turn=float(np.max(dist[after])),
        settle_after_turn=settle(t1, t_end),
        along_end=float(np.mean(along[end])),
        across_end=float(np.mean(across[end])),
    )


# --------------------------------------------------------------------------
# The re-implementations in the simulator
# --------------------------------------------------------------------------


def simulate(
    controller: Any,
    vehicle: Any,
    path: LeaderPath,
    start: FloatArray,
    heading: float,
    rate: float = 10.0,
) -> tuple[FloatArray, FloatArray]:
    """Run ``controller`` on ``vehicle`` behind ``path`` (go at t = 0); (τ, N-E track)."""
    leader = Body("leader", trajectory=PathTrajectory(path))
    follower = Body(
        "follower",
        vehicle,
        controller,
        position=start,
        heading=heading,
        speed=0.0,
        leader="leader",
        link=LeaderLink(rate, seed=0),
    )
    res = World([leader, follower], dt=0.05).run(path.duration)
    return res.time, res["follower"].position[:, :2]


# --------------------------------------------------------------------------
# MAVLink plumbing
# --------------------------------------------------------------------------


def _mavutil() -> Any:
    try:
        from pymavlink import mavutil
    except ImportError:
        sys.exit("pymavlink is missing: pip install 'flexfollow[calibrate]'")
    return mavutil


def _connect(url: str, sysid: int, timeout: float = 60.0) -> Any:
    mavutil = _mavutil()
    deadline = time.monotonic() + timeout
    while True:
        try:
            return mavutil.mavlink_connection(url, source_system=sysid, source_component=1)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def _set_param(m: Any, name: str, value: float, tries: int = 5) -> None:
    mavutil = _mavutil()
    for _ in range(tries):
        m.mav.param_set_send(
            m.target_system,
            m.target_component,
            name.encode(),
            float(value),
            mavutil.mavlink.MAV_PARAM_TYPE_REAL32,
        )
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
        while msg is not None and msg.param_id != name:
            msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
        if msg is not None and abs(msg.param_value - value) < 1e-3 * max(1.0, abs(value)):
            return
    raise RuntimeError(f"could not set {name} = {value}")


def _params(m: Any, prefix: str, timeout: float = 20.0) -> dict[str, float]:
    """Every parameter whose name starts with ``prefix`` (PARAM_REQUEST_LIST)."""
    m.mav.param_request_list_send(m.target_system, m.target_component)
    out: dict[str, float] = {}
    deadline = time.monotonic() + timeout
    total = None
    seen = 0
    while time.monotonic() < deadline and (total is None or seen < total):
        msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if msg is None:
            continue
        total, seen = msg.param_count, seen + 1
        if msg.param_id.startswith(prefix):
            out[msg.param_id] = float(msg.param_value)
    return out


@dataclass
class Clock:
    """The autopilot's clock [s] from the last time_boot_ms seen."""

    t: float = 0.0

    def see(self, msg: Any) -> None:
        if msg.get_srcSystem() != 1:
            return  # the leader's own messages, routed back
        ms = getattr(msg, "time_boot_ms", None)
        if ms is not None:
            self.t = max(self.t, ms * 1e-3)


def _wait(m: Any, clock: Clock, pred: Callable[[Any], bool], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = m.recv_match(blocking=True, timeout=0.5)
        if msg is None:
            continue
        clock.see(msg)
        if pred(msg):
            return msg
    raise TimeoutError(f"timed out waiting for {what}")


# --------------------------------------------------------------------------
# ArduPilot Rover FOLLOW
# --------------------------------------------------------------------------

AP_OFFSET = (-10.0, 5.0)  # FOLL_OFS_X (forward), FOLL_OFS_Y (right) [m]
AP_PATH = LeaderPath((25.0, 0.0, 0.0), 2.0, 100.0, 6.0, 70.0)


def run_ardupilot(root: Path, speedup: float, frame: str = "--boat") -> dict[str, Any]:
    """FOLLOW on the real Rover (boat frame): the follower track in leader time."""
    mavutil = _mavutil()
    run_dir = Path(tempfile.mkdtemp(prefix="ff_ap_"))
    proc = subprocess.Popen(
        ["bash", str(root / "sitl.sh"), str(run_dir), "-I", "0", frame, "--speedup", str(speedup)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        m = _connect("tcp:127.0.0.1:5760", 255)
        m.wait_heartbeat(timeout=60)
        lead = _connect("tcp:127.0.0.1:5762", 2)
        clock = Clock()
        for name, value in (("ARMING_CHECK", 0), ("FOLL_ENABLE", 1)):
            _set_param(m, name, value)
        for name, value in (
            ("FOLL_SYSID", 2),
            ("FOLL_OFS_TYPE", 1),
            ("FOLL_OFS_X", AP_OFFSET[0]),
            ("FOLL_OFS_Y", AP_OFFSET[1]),
            ("FOLL_OFS_Z", 0.0),
        ):
            _set_param(m, name, value)
        foll = _params(m, "FOLL_")
        m.mav.request_data_stream_send(
            m.target_system, m.target_component, mavutil.mavlink.MAV_DATA_STREAM_ALL, 10, 1
        )

        def ekf_ready(msg: Any) -> bool:
            return bool(
                msg.get_type() == "EKF_STATUS_REPORT" and (msg.flags & 16) and (msg.flags & 8)
            )

        _wait(m, clock, ekf_ready, 180.0 / max(1.0, speedup) + 60.0, "the EKF")
        fix = _wait(m, clock, lambda g: g.get_type() == "GLOBAL_POSITION_INT", 10.0, "a fix")
        origin = (fix.lat * 1e-7, fix.lon * 1e-7, fix.alt * 1e-3)
        heading0 = math.radians(fix.hdg * 0.01) if fix.hdg != 65535 else 0.0
        go = clock.t + 5.0  # leader sits still until then
        end = go + AP_PATH.duration
        next_send = clock.t
        next_beat = clock.t
        track: list[tuple[float, float, float]] = []
        engaged = armed = False
        while clock.t < end:
            msg = m.recv_match(blocking=True, timeout=0.5)
            if msg is None:
                continue
            clock.see(msg)
            while lead.recv_match(blocking=False) is not None:
                pass  # drain serial1 so it never stalls
            if clock.t >= next_send:
                next_send = clock.t + 0.1
                p, v, chi = AP_PATH.at(np.array([clock.t - go]))
                lat, lon, _ = ned_to_geodetic(p[0], origin)
                lead.mav.global_position_int_send(
                    int(clock.t * 1e3),
                    round(float(lat) * 1e7),
                    round(float(lon) * 1e7),
                    int(origin[2] * 1e3),
                    0,
                    int(v[0, 0] * 100),
                    int(v[0, 1] * 100),
                    0,
                    round(math.degrees(float(chi[0])) * 100) % 36000,
                )
            if clock.t >= next_beat:
                next_beat = clock.t + 1.0
                for link, kind in (
                    (m, mavutil.mavlink.MAV_TYPE_GCS),
                    (lead, mavutil.mavlink.MAV_TYPE_SURFACE_BOAT),
                ):
                    link.mav.heartbeat_send(kind, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if not armed and clock.t > go - 4.0:
                m.mav.command_long_send(
                    m.target_system,
                    m.target_component,
                    mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                    0,
                    1,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
                armed = True
            if armed and not engaged and clock.t >= go:
                m.set_mode(6)  # FOLLOW
                engaged = True
            own = msg.get_srcSystem() == m.target_system  # the autopilot routes the leader's too
            if msg.get_type() == "GLOBAL_POSITION_INT" and own and clock.t >= go:
                ned = geodetic_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, origin[2], origin)
                track.append((clock.t - go, float(ned[0]), float(ned[1])))
            beat = msg.get_type() == "HEARTBEAT" and own and clock.t >= go
            if beat and msg.custom_mode != 6:
                raise RuntimeError(f"Rover left FOLLOW (mode {msg.custom_mode})")
        arr = np.array(track)
        return {"tau": arr[:, 0], "ne": arr[:, 1:], "heading0": heading0, "params": foll}
    finally:
        os.killpg(proc.pid, 15)
        proc.wait(timeout=20)
        shutil.rmtree(run_dir, ignore_errors=True)


def ardupilot_pair(root: Path | None, speedup: float, within: float) -> dict[str, Any]:
    x, y = AP_OFFSET
    formation = Formation(math.hypot(x, y), math.degrees(math.atan2(y, x)) % 360.0)
    out: dict[str, Any] = {"offset_xy": AP_OFFSET, "path": asdict(AP_PATH), "within": within}
    heading0 = math.radians(353.0)  # sitl.sh's home heading
    if root is not None:
        real = run_ardupilot(root, speedup)
        heading0 = real["heading0"]
        out["sitl"] = asdict(score(real["tau"], real["ne"], AP_PATH, AP_OFFSET, within))
        out["sitl_params"] = real["params"]
        out["sitl_track"] = _decimate(real["tau"], real["ne"])
    for name, make in (("simple_marine", simple_marine), ("otter", otter)):
        vehicle = make(command_delay=0.1)
        lim = Limits(min(5.0, vehicle.max_speed))  # WP_SPEED 5 caps Rover's FOLLOW
        ctrl = ArduPilotFollow(formation, lim, ArduPilotParams(), planar=True)
        t, ne = simulate(ctrl, vehicle, AP_PATH, np.zeros(3), heading0)
        out[name] = asdict(score(t, ne, AP_PATH, AP_OFFSET, within))
    return out


# --------------------------------------------------------------------------
# PX4 Follow-Target
# --------------------------------------------------------------------------

PX4_PATH = LeaderPath((20.0, 0.0, 0.0), 5.0, 60.0, 6.0, 60.0)
PX4_DST, PX4_HT = 8.0, 8.0  # FLW_TGT_DST, FLW_TGT_HT defaults; FLW_TGT_FA 180 (behind)


def run_px4(root: Path) -> dict[str, Any]:
    """Follow-Target on PX4's SIH quadrotor: the follower track in leader time."""
    mavutil = _mavutil()
    run_dir = Path(tempfile.mkdtemp(prefix="ff_px4_"))
    proc = subprocess.Popen(
        ["bash", str(root / "sitl.sh"), str(run_dir), "-i", "0"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        m = _connect("udpin:127.0.0.1:14540", 255)
        m.wait_heartbeat(timeout=60)
        clock = Clock()
        fix = _wait(
            m, clock, lambda g: g.get_type() == "GLOBAL_POSITION_INT" and g.lat != 0, 60.0, "a fix"
        )
        time.sleep(5.0)
        fix = _wait(m, clock, lambda g: g.get_type() == "GLOBAL_POSITION_INT", 10.0, "a fix")
        origin = (fix.lat * 1e-7, fix.lon * 1e-7, fix.alt * 1e-3)
        mav = mavutil.mavlink
        m.mav.command_long_send(
            m.target_system,
            m.target_component,
            mav.MAV_CMD_COMPONENT_ARM_DISARM,
            0,
            1,
            0,
            0,
            0,
            0,
            0,
            0,
        )
        m.mav.command_long_send(
            m.target_system,
            m.target_component,
            mav.MAV_CMD_NAV_TAKEOFF,
            0,
            0,
            0,
            0,
            math.nan,
            math.nan,
            math.nan,
            origin[2] + PX4_HT,
        )
        _wait(
            m,
            clock,
            lambda g: g.get_type() == "GLOBAL_POSITION_INT" and g.relative_alt > 0.9 * PX4_HT * 1e3,
            60.0,
            "the take-off",
        )
        foll = _params(m, "FLW_TGT") | _params(m, "SIH_")
        t_up = clock.t
        go = t_up + 8.0
        end = go + PX4_PATH.duration
        next_send = clock.t
        next_beat = clock.t
        track: list[tuple[float, float, float]] = []
        engaged = False
        while clock.t < end:
            msg = m.recv_match(blocking=True, timeout=0.5)
            if msg is None:
                continue
            clock.see(msg)
            if clock.t >= next_send:
                next_send = clock.t + 0.1
                p, v, _ = PX4_PATH.at(np.array([clock.t - go]))
                lat, lon, _ = ned_to_geodetic(p[0], origin)
                m.mav.follow_target_send(
                    int(clock.t * 1e3),
                    3,
                    round(float(lat) * 1e7),
                    round(float(lon) * 1e7),
                    float(origin[2]),
                    [float(v[0, 0]), float(v[0, 1]), 0.0],
                    [0.0, 0.0, 0.0],
                    [1.0, 0.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0],
                    0,
                )
            if clock.t >= next_beat:
                next_beat = clock.t + 1.0
                m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if not engaged and clock.t > t_up + 3.0:
                # AUTO (4) / FOLLOW_TARGET (8)
                m.mav.command_long_send(
                    m.target_system,
                    m.target_component,
                    mav.MAV_CMD_DO_SET_MODE,
                    0,
                    mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    4,
                    8,
                    0,
                    0,
                    0,
                    0,
                )
                engaged = True
            own = msg.get_srcSystem() == m.target_system  # the autopilot routes the leader's too
            if msg.get_type() == "GLOBAL_POSITION_INT" and own and clock.t >= go:
                ned = geodetic_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, origin[2], origin)
                track.append((clock.t - go, float(ned[0]), float(ned[1])))
            if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1 and clock.t >= go:
                sub = (msg.custom_mode >> 24) & 0xFF
                main = (msg.custom_mode >> 16) & 0xFF
                if (main, sub) != (4, 8):
                    raise RuntimeError(f"PX4 left Follow-Target (main {main}, sub {sub})")
        arr = np.array(track)
        return {"tau": arr[:, 0], "ne": arr[:, 1:], "params": foll}
    finally:
        os.killpg(proc.pid, 15)
        proc.wait(timeout=20)
        shutil.rmtree(run_dir, ignore_errors=True)


def px4_pair(root: Path | None, within: float) -> dict[str, Any]:
    offset = (-PX4_DST, 0.0)
    out: dict[str, Any] = {
        "offset_xy": offset,
        "height": PX4_HT,
        "path": asdict(PX4_PATH),
        "within": within,
    }
    if root is not None:
        real = run_px4(root)
        out["sitl"] = asdict(score(real["tau"], real["ne"], PX4_PATH, offset, within))
        out["sitl_params"] = real["params"]
        out["sitl_track"] = _decimate(real["tau"], real["ne"])
    d = math.hypot(PX4_DST, PX4_HT)
    formation = Formation(d, 180.0, math.degrees(math.atan2(PX4_HT, PX4_DST)))
    # the Iris-like multirotor, and one with SIH's drag: SIH_KDV = 1 N/(m/s) on
    # SIH_MASS = 1 kg is 5 m/s² at 5 m/s; c_D = 0.3 kg/m on 1.5 kg gives the
    # same there, with the tilt limit (45°) rather than 5 m/s² as the envelope
    sih = replace(IRIS, drag_coefficient=0.3, acc_hor_max=9.81)
    for name, params in (("multirotor", IRIS), ("multirotor_sih_drag", sih)):
        vehicle = multirotor(command_delay=0.05, params=params)
        ctrl = PX4FollowTarget(formation, Limits(12.0), PX4FollowTargetParams(), planar=False)
        t, ne = simulate(ctrl, vehicle, PX4_PATH, np.array([0.0, 0.0, -PX4_HT]), 0.0)
        out[name] = asdict(score(t, ne, PX4_PATH, offset, within))
    return out


def _decimate(tau: FloatArray, ne: FloatArray, every: float = 1.0) -> list[list[float]]:
    """(τ, n, e) rows about once per ``every`` seconds, rounded (for the JSON)."""
    keep = np.flatnonzero(np.diff(np.floor(tau / every), prepend=-1.0) > 0)
    return [
        [round(float(tau[i]), 2), round(float(ne[i, 0]), 2), round(float(ne[i, 1]), 2)]
        for i in keep
    ]


def _table(name: str, res: dict[str, Any]) -> str:
    keys = [
        k
        for k in ("sitl", "simple_marine", "otter", "multirotor", "multirotor_sih_drag")
        if k in res
    ]
    fields = list(res[keys[0]])
    lines = [
        f"## {name}",
        "",
        "| metric | " + " | ".join(keys) + " |",
        "|---|" + "---|" * len(keys),
    ]
    for f in fields:
        cells = []
        for k in keys:
            v = res[k][f]
            cells.append("never" if v is None else f"{v:.2f}")
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ardupilot", type=Path, help="ArduPilot SITL folder (with sitl.sh)")
    ap.add_argument("--px4", type=Path, help="PX4 SITL folder (with sitl.sh)")
    ap.add_argument("--speedup", type=float, default=1.0, help="ArduPilot SITL speed-up")
    ap.add_argument("--within", type=float, default=2.0, help="X [m] of 'time to within X'")
    ap.add_argument("--only", choices=["ardupilot", "px4"], help="run one pair only")
    ap.add_argument("--out", type=Path, help="write the numbers as JSON here")
    args = ap.parse_args()
    results: dict[str, Any] = {}
    if args.only in (None, "ardupilot"):
        results["ardupilot_follow"] = ardupilot_pair(args.ardupilot, args.speedup, args.within)
        print(
            _table(
                "ArduPilot Rover 4.6.2 FOLLOW vs ardupilot_classic", results["ardupilot_follow"]
            ),
            flush=True,
        )
    if args.only in (None, "px4"):
        results["px4_follow_target"] = px4_pair(args.px4, args.within)
        print(_table("PX4 v1.16.2 Follow-Target vs px4", results["px4_follow_target"]), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
