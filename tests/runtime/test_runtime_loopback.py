"""End to end across processes on loopback: publish-leader + sim-vehicle + follow.

The three commands run as separate processes in real time, as on a boat: at
2× the steady offset grew by 6-15 % and at 5× it nearly doubled (every
millisecond the scheduler takes is 2 or 5 ms of the vehicle's time); with the
leader as FOLLOW_TARGET the steady offset they reach must be within 2× of the
same scenario run in-process by the simulator (flexfollow.sim.world), as
GLOBAL_POSITION_INT, whose velocity comes in cm/s, within 2.5×. The two
messages' runs go side by side, each on its own ports (their processes sleep
most of the time: 0.052 / 0.069-0.072 m so, as when they ran one after the
other, also with a busy core beside them), so they take 160 s of wall time, not
310. The same
three parts stepped in lockstep on one clock (the last test) show what the
node's own processing adds.
"""

from __future__ import annotations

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

from flexfollow.runtime import analysis, config
from flexfollow.runtime.node import build_follower
from flexfollow.runtime.publish import circle_from_start
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, World
from flexfollow.vehicles.usv import otter

SPEEDUP = 1.0
RADIUS, SPEED = 150.0, 1.5  # the leader turns clockwise all the time (a steady offset exists)
DURATION = 150.0
START = (-40.0, -30.0)  # follower start, NED [m] about the leader's start
STEADY = 40.0  # [s] at the end over which the steady offset is averaged

CONFIG = """
[vehicle]
url = "udpout:127.0.0.1:{vport}"
model = "otter"
allow_arm = true
allow_mode_change = true
[leader]
url = "udpin:127.0.0.1:{lport}"
sysid = 2
source = "{source}"
[formation]
distance_m = 30.0
bearing_deg = 270.0
[limits]
max_speed_mps = 3.0
[node]
speedup = {speedup}
record = "node.mcap"
duration_s = {duration}
"""


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cli(*args: str) -> list[str]:
    # the console script's entry point, as a user starts it
    return [sys.executable, "-c", "from flexfollow._command import main; main()", *args]


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + 10.0
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _in_process_steady(
    conf: config.FollowConfig, dt: float = 0.05, link: LeaderLink | None = None
) -> float:
    legs = circle_from_start(RADIUS, SPEED)
    world = World(
        [
            Body("leader", trajectory=legs),
            Body(
                "follower",
                vehicle=otter(),
                controller=build_follower(conf),
                position=np.array([START[0], START[1], 0.0]),
                leader="leader",
                link=link,
            ),
        ],
        dt=dt,
    )
    r = world.run(DURATION)
    fig = analysis.figures(
        r.time, r["follower"].position, r["leader"].position, r["leader"].velocity,
        30.0, 270.0, [DURATION], steady_window=STEADY,
    )  # fmt: skip
    return fig.steady[0]


MESSAGES = ("follow_target", "global_position_int")


def _start_loopback(folder: Path, message: str) -> list[subprocess.Popen[bytes]]:
    """sim-vehicle and publish-leader now, the node 3 s later, each logging into ``folder``."""
    vport, lport = _free_udp_port(), _free_udp_port()
    (folder / "follow.toml").write_text(CONFIG.format(vport=vport, lport=lport, speedup=SPEEDUP,
                                        duration=DURATION, source=message))  # fmt: skip
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: list[subprocess.Popen[bytes]] = []
    for name, args in (
        ("sim", ("sim-vehicle", "--model", "otter", "--url", f"udpin:127.0.0.1:{vport}",
                 "--start", f"{START[0]},{START[1]}", "--speedup", str(SPEEDUP),
                 "--duration", str(DURATION + 30))),
        ("pub", ("publish-leader", "--to", f"udpout:127.0.0.1:{lport}",
                 "--circle", f"{RADIUS},{SPEED}", "--message", message,
                 "--speedup", str(SPEEDUP), "--duration", str(DURATION + 30))),
    ):  # fmt: skip
        with (folder / f"{name}.log").open("wb") as log:
            procs.append(subprocess.Popen(_cli(*args), stdout=log, stderr=subprocess.STDOUT,
                                          env=env))  # fmt: skip
    return procs


@pytest.fixture(scope="module")
def loopback(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, int | None]]:
    """Both leader messages' runs, side by side (each in real time, on its own ports):
    the processes sleep most of the time, so the two runs take the wall time of one.
    Message → (its folder: follow.toml, node.mcap, node.log; the node's exit code)."""
    folders = {m: tmp_path_factory.mktemp(m) for m in MESSAGES}
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for m in MESSAGES:
            procs += _start_loopback(folders[m], m)
        time.sleep(3.0)  # the vehicles and the leaders are on the air before the nodes start
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        nodes: dict[str, subprocess.Popen[bytes]] = {}
        for m in MESSAGES:
            with (folders[m] / "node.log").open("wb") as log:
                nodes[m] = subprocess.Popen(
                    _cli("follow", str(folders[m] / "follow.toml")), stdout=log,
                    stderr=subprocess.STDOUT, env=env, cwd=folders[m],
                )  # fmt: skip
            procs.append(nodes[m])
        for node in nodes.values():
            node.wait(timeout=DURATION / SPEEDUP + 60.0)
    finally:
        _stop(procs)
    return {m: (folders[m], nodes[m].returncode) for m in MESSAGES}


@pytest.mark.parametrize("message", MESSAGES)
def test_three_processes_reach_and_hold_the_formation(
    loopback: dict[str, tuple[Path, int | None]], message: str
) -> None:
    tmp_path, returncode = loopback[message]
    conf = config.load(tmp_path / "follow.toml")
    node_log = (tmp_path / "node.log").read_text()
    assert returncode == 0, node_log[-2000:]
    assert '"event": "shutdown"' in node_log
    t, own, lead, lead_v = analysis.tracks_from_recording(tmp_path / "node.mcap")
    assert t[-1] - t[0] > DURATION - 5.0
    end = float(t[-1])
    fig = analysis.figures(t, own, lead, lead_v, 30.0, 270.0, [end], steady_window=STEADY)
    reference = _in_process_steady(conf)
    # the same at the node's rates: 10 Hz control, the leader over a 10 Hz link
    at_rate = _in_process_steady(conf, dt=0.1, link=LeaderLink(10.0, seed=1))
    print(f"{message}: steady offset across processes {fig.steady[0]:.3f} m, in-process "
          f"{reference:.3f} m (at the node's rates {at_rate:.3f} m)")  # fmt: skip
    assert fig.time_to_tolerance < 100.0
    # Measured (real time): 0.050-0.055 m with the leader as FOLLOW_TARGET, 0.069-0.075 m
    # as GLOBAL_POSITION_INT (whose cm/s velocity turns the 30 m slot by up to 3 mrad),
    # against 0.043 m in-process (0.044 at the node's 10 Hz and a 10 Hz link). While the
    # node read its sockets only at its steps, one run in two or three measured
    # 0.12-0.14 m: the streams' fixed waits in the sockets (docs/runtime.md).
    assert reference <= 0.1 and at_rate <= 0.1  # in-process: the slot held on the circle
    # the target, 2x, with the float velocity; 1.6-1.8x measured with cm/s
    bound = 2.0 if message == "follow_target" else 2.5
    assert fig.steady[0] <= bound * reference
    # What the law believed (its l = E − r_f as recorded) is what was measured: the
    # own fix and the leader's reports are placed at their true times. With the own
    # fix used 0-100 ms old it believed 0.054 m where 0.124 m was measured.
    believed = _believed_steady(tmp_path / "node.mcap", end)
    print(f"{message}: believed {believed:.3f} m")
    assert abs(believed - fig.steady[0]) < 0.02  # measured: within 0.5-10 mm


def _believed_steady(path: Path, end: float) -> float:
    """Mean horizontal |l| the node's law saw over the last STEADY s before ``end``."""
    from flexfollow.runtime.record import read

    errors = [
        math.hypot(m["error"][0], m["error"][1])
        for topic, m in read(path)
        if topic == "/follow/command" and m["error"] is not None and m["t"] > end - STEADY
    ]
    assert errors, f"{path}: no /follow/command with an error in the last {STEADY} s"
    return float(np.mean(errors))


class _Wall:
    """The lockstep test's wall clock [s], stepped by the test."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize("phase", [0.0, 0.05])
def test_the_three_parts_in_lockstep_match_the_simulator(tmp_path: Path, phase: float) -> None:
    """FollowNode, SimVehicle and LeaderPublisher (the code of the three commands) in
    one process, exchanging MAVLink datagrams over 127.0.0.1, stepped by the test
    on one clock: nothing is left to the operating system's scheduling, so what
    differs from the simulator is the node's own processing (encoding, geodetic
    conversions, the clock fits and stamps, the phase of the streams against the
    node's steps, ``phase`` [s])."""
    from runtime_rig import make_config, make_rig

    from flexfollow.runtime.publish import LeaderMessage

    conf = make_config("allow_arm = true\nallow_mode_change = true",
                       'source = "follow_target"', extra='[node]\nrecord = "node.mcap"',
                       base_dir=tmp_path)  # fmt: skip
    wall = _Wall()
    rig = make_rig(conf, motion=circle_from_start(RADIUS, SPEED), follower_start=(*START, 0.0),
                   message=LeaderMessage.FOLLOW_TARGET, wall=wall)  # fmt: skip
    assert rig.publisher is not None
    try:
        ms = 0  # the clock in ms: the leader at 10 Hz, the vehicle at 20 Hz, the node at 10 Hz
        node_ms = round(phase * 1000.0)
        while ms <= round((DURATION + 3.0) * 1000.0):
            wall.now = ms * 1e-3
            if ms % 100 == 0:
                rig.publisher.publish(wall.now)
                if ms % 1000 == 0:
                    rig.publisher.heartbeat()
            if ms % 50 == 0:
                rig.sim.poll()
                rig.sim.step()
            if ms >= node_ms:
                rig.node.step()
                node_ms += 100
            ms += 1
    finally:
        rig.close()  # the node's recording, node.mcap beside the file, finished
    t, own, lead, lead_v = analysis.tracks_from_recording(tmp_path / "node.mcap")
    fig = analysis.figures(t, own, lead, lead_v, 30.0, 270.0, [float(t[-1])], steady_window=STEADY)
    reference = _in_process_steady(conf)
    # the law's view in the recording: the slot E 30 m from the leader, moving at v_E
    from flexfollow.runtime.record import read

    steps = [m for topic, m in read(tmp_path / "node.mcap") if topic == "/follow/command"]
    last = steps[-1]
    slot, slot_v = np.array(last["slot"]), np.array(last["slot_velocity"])
    assert np.hypot(*(slot[:2] - lead[-1, :2])) == pytest.approx(30.0, abs=0.3)
    # on the circle the slot moves at ω (R + D) = 1.5 / 150 · 180 m = 1.8 m/s
    assert np.hypot(*slot_v[:2]) == pytest.approx(1.8, abs=0.02)
    print(f"lockstep, phase {phase:.2f} s: steady offset {fig.steady[0]:.4f} m, "
          f"in-process {reference:.4f} m")  # fmt: skip
    # Measured: 0.044-0.045 m (phases 0-80 ms) against 0.043 m: the node's processing
    # is within 5 % of the simulator; across processes the rest grows with the
    # speed-up (docs/runtime.md).
    assert fig.time_to_tolerance < 100.0
    assert fig.steady[0] <= 1.15 * reference
