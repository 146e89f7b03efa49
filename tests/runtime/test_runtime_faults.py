"""Link faults between the leader and the node: the documented reaction, then recovery.

The faults act on the encoded bytes of the leader's messages (flexfollow.runtime.faults)
in a lockstep run of the node against the simulated vehicle.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from runtime_rig import make_config, make_rig

from flexfollow.runtime import analysis
from flexfollow.runtime.faults import FaultyLink, LinkFaults


def _faulty(rig, faults: LinkFaults) -> FaultyLink:  # type: ignore[no-untyped-def]
    assert rig.publisher is not None
    link = FaultyLink(rig.publisher.conns[0], faults, source_system=2)
    rig.publisher.conns = [link]
    return link


def _slot_error(rig) -> float:  # type: ignore[no-untyped-def]
    leader = rig.publisher.motion.state(rig.sim.t)
    own = rig.sim.state.position
    return float(
        analysis.slot_error(
            own[None, :2], leader.position[None, :2], leader.velocity[None, :2], 30.0, 270.0
        )[0]
    )


ALLOW = "allow_arm = true\nallow_mode_change = true"


def test_loss_and_reordering_are_ridden_through() -> None:
    rig = make_rig(make_config(ALLOW))
    link = _faulty(rig, LinkFaults(loss=0.3, reorder=0.2, reorder_delay_s=0.35, seed=3))
    try:
        rig.run(1.0)
        lost_at_start = rig.node.counters.status.get("lost", 0)  # before the first report
        rig.run(119.0)
        assert link.counters.dropped > 250 and link.counters.reordered > 100
        assert _slot_error(rig) < 3.0
        assert rig.node.counters.status.get("lost", 0) == lost_at_start
        assert rig.node.follower.non_finite_commands == 0
    finally:
        rig.close()


def _steady_with_latency(latency_s: float, compensate: bool) -> float:
    leader = f"latency_s = {latency_s}" if compensate else ""
    rig = make_rig(make_config(ALLOW, leader=leader))
    _faulty(rig, LinkFaults(latency_s=latency_s))
    errors = []
    try:
        rig.run(100.0)
        for _ in range(20):
            rig.run(1.0)
            errors.append(_slot_error(rig))
    finally:
        rig.close()
    return float(np.mean(errors))


def test_a_declared_latency_is_compensated() -> None:
    raw = _steady_with_latency(0.8, compensate=False)
    compensated = _steady_with_latency(0.8, compensate=True)
    assert raw > 0.5  # the leader seen 0.8 s late: ≈ 1.2 m behind at 1.5 m/s
    assert compensated < raw / 3.0


def test_a_10_s_outage_stops_the_follower_and_it_recovers() -> None:
    rig = make_rig(make_config(ALLOW))
    _faulty(rig, LinkFaults(outages=((80.0, 10.0),)))
    try:
        rig.run(80.0)
        assert _slot_error(rig) < 3.0
        rig.run(2.0)
        assert rig.node.last_command is not None
        assert rig.node.last_command.status.value == "predicting"
        rig.run(6.0)  # 8 s into the outage: lost (timeout 3 s), failsafe "stop"
        cmd = rig.node.last_command
        assert cmd.status.value == "lost" and np.allclose(cmd.velocity, 0.0)
        rig.run(3.0)  # the link is back
        assert rig.node.last_command.status.value == "tracking"
        rig.run(60.0)
        assert _slot_error(rig) < 3.0
    finally:
        rig.close()


def test_an_own_fix_that_stops_coming_stops_the_vehicle_then_recovers() -> None:
    """The vehicle's position stream falls silent (a one-way telemetry link): after
    OWN_STALE_S the node sends the stop set-point instead of running the law on a
    position that no longer moves; when fixes return it follows again."""
    from flexfollow.runtime.node import OWN_STALE_S

    wall = [0.0]
    rig = make_rig(make_config(ALLOW), wall=lambda: wall[0])
    node, sim = rig.node, rig.sim
    try:
        for _ in range(300):  # 30 s in lockstep, the wall clock with it
            rig.run(0.1)
            wall[0] += 0.1
        assert node.last_command is not None and node.last_command.speed > 0.5
        assert node.counters.own_stale_steps == 0
        # no more own fixes (the simulated vehicle is not stepped); the node goes on
        while wall[0] < 30.0 + OWN_STALE_S + 0.5:
            wall[0] += 0.1
            node.step()
        sim.poll()  # what the node sent
        assert node.counters.own_stale_steps >= 4
        assert sim._setpoint == (0.0, 0.0, 0.0)  # the stop set-point
        # fixes again: the law runs and commands motion
        for _ in range(30):
            rig.run(0.1)
            wall[0] += 0.1
        stale = node.counters.own_stale_steps
        assert node.last_command is not None and node.last_command.speed > 0.5
        rig.run(1.0)
        assert node.counters.own_stale_steps == stale
    finally:
        rig.close()
