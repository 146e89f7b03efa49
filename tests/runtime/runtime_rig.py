"""Lockstep harness: a SimVehicle, a FollowNode and a leader publisher in one process."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("pymavlink")

from flexfollow.runtime import config as cfg
from flexfollow.runtime import mav
from flexfollow.runtime.node import FollowNode
from flexfollow.runtime.publish import LeaderMessage, LeaderPublisher, Legs, Motion, parse_legs
from flexfollow.runtime.sim_vehicle import SimVehicle, SimVehicleConfig

BASE = """
[vehicle]
url = "udpout:127.0.0.1:9"
model = "otter"
{vehicle}
[leader]
sysid = 2
{leader}
[formation]
distance_m = 30.0
bearing_deg = 270.0
{formation}
[limits]
max_speed_mps = 3.0
{extra}
"""


def make_config(
    vehicle: str = "",
    leader: str = "",
    formation: str = "",
    extra: str = "",
    base_dir: Path | None = None,
) -> cfg.FollowConfig:
    text = BASE.format(vehicle=vehicle, leader=leader, formation=formation, extra=extra)
    return cfg.loads(text, base_dir=base_dir)


@dataclass
class Rig:
    sim: SimVehicle
    node: FollowNode
    publisher: LeaderPublisher | None
    conns: list[Any]

    def run(self, seconds: float, *, leader_until: float | None = None) -> None:
        """Advance sim time by ``seconds``: 2 sim steps (0.1 s) per node step, leader at 10 Hz."""
        n = round(seconds / 0.1)
        for _ in range(n):
            self.sim.poll()
            self.sim.step()
            self.sim.step()
            t = self.sim.t
            if self.publisher is not None and (leader_until is None or t < leader_until):
                self.publisher.publish(t)
            self.node.step()

    def close(self) -> None:
        self.node.shutdown()
        self.sim.poll()
        self.sim.close()
        for c in self.conns:
            c.close()


def make_rig(
    conf: cfg.FollowConfig,
    *,
    legs: str | None = "1.5@0:1000",
    motion: Motion | None = None,
    leader_start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    follower_start: tuple[float, float, float] = (-40.0, -30.0, 0.0),
    message: LeaderMessage = LeaderMessage.GLOBAL_POSITION_INT,
    model: str = "otter",
    armed: bool = False,
    mode: mav.Mode = mav.Mode.MANUAL,
    wall: Callable[[], float] | None = None,
) -> Rig:
    """The three parts wired over loopback UDP. The leader: ``motion``, else the
    ``legs`` (None: no leader link). ``wall``: the node's wall clock (default the
    real one, which the node's clock then follows at most 1 s past a message)."""
    sim = SimVehicle(
        SimVehicleConfig(
            model=model, url="udpin:127.0.0.1:0", start=follower_start, armed=armed, mode=mode
        )
    )
    port = mav.local_port(sim.conn)
    vehicle_conn = mav.connect(f"udpout:127.0.0.1:{port}", source_system=1, source_component=191)
    conns = []
    publisher = None
    leader_conn = None
    if motion is not None or legs is not None:
        leader_conn = mav.connect("udpin:127.0.0.1:0", source_system=1, source_component=191)
        lport = mav.local_port(leader_conn)
        out = mav.connect(f"udpout:127.0.0.1:{lport}", source_system=2, source_component=1)
        conns.append(out)
        if motion is None:
            assert legs is not None
            motion = Legs(parse_legs(legs), leader_start)
        publisher = LeaderPublisher(motion, [out], home=sim.config.home, message=message)
    extra = {} if wall is None else {"wall": wall}
    node = FollowNode(conf, vehicle_conn=vehicle_conn, leader_conn=leader_conn, **extra)
    return Rig(sim, node, publisher, conns)
