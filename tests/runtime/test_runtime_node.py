"""The follower node against the simulated vehicle, in lockstep in one process."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from runtime_rig import make_config, make_rig

from flexfollow.runtime import analysis, mav, record
from flexfollow.runtime.mav import MAV


def _slot_error(rig) -> float:  # type: ignore[no-untyped-def]
    leader = rig.publisher.motion.state(rig.sim.t)
    own = rig.sim.state.position
    err = analysis.slot_error(
        own[None, :2], leader.position[None, :2], leader.velocity[None, :2], 30.0, 270.0
    )
    return float(err[0])


def test_node_never_arms_or_changes_mode_unless_allowed() -> None:
    rig = make_rig(make_config())
    try:
        rig.run(20.0)
        assert rig.node.counters.setpoints > 150  # it streams all the same
        assert rig.sim.counters.commands.get(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0
        assert rig.sim.counters.commands.get(MAV.MAV_CMD_DO_SET_MODE, 0) == 0
        assert rig.sim.mode is mav.Mode.MANUAL and not rig.sim.armed
        assert rig.sim.counters.setpoints_ignored == rig.sim.counters.setpoints
    finally:
        rig.close()


def test_node_takes_guided_arms_and_reaches_the_slot() -> None:
    conf = make_config("allow_arm = true\nallow_mode_change = true")
    rig = make_rig(conf)
    try:
        rig.run(5.0)
        assert rig.sim.mode is mav.Mode.GUIDED and rig.sim.armed
        start_error = _slot_error(rig)
        rig.run(115.0)
        assert start_error > 20.0
        assert _slot_error(rig) < 3.0
        assert rig.node.counters.status == {"tracking": rig.node.counters.setpoints}
        cmd = rig.node.last_command
        assert cmd is not None and cmd.speed <= 3.0 + 1e-9
    finally:
        rig.close()


def test_follow_target_source_works_too() -> None:
    from flexfollow.runtime.publish import LeaderMessage

    conf = make_config(
        "allow_arm = true\nallow_mode_change = true", leader='source = "follow_target"'
    )
    rig = make_rig(conf, message=LeaderMessage.FOLLOW_TARGET)
    try:
        rig.run(100.0)
        assert rig.node.counters.leader_reports > 900
        assert _slot_error(rig) < 3.0
    finally:
        rig.close()


def test_lost_leader_stops_then_hands_back_to_hold() -> None:
    conf = make_config(
        "allow_arm = true\nallow_mode_change = true",
        extra='[failsafe]\ntimeout_s = 3.0\naction = "stop"\nhandback_after_s = 5.0',
    )
    rig = make_rig(conf)
    try:
        rig.run(37.0, leader_until=30.0)  # the leader falls silent at t = 30 s
        assert rig.node.counters.status.get("lost", 0) > 0  # lost since t ≈ 33 s
        assert not rig.node.counters.handed_back  # lost for ~4 s < 5 s
        cmd = rig.node.last_command
        assert cmd is not None and cmd.status.value == "lost"
        assert np.allclose(cmd.velocity, 0.0)
        rig.run(3.0, leader_until=30.0)
        assert rig.node.counters.handed_back
        assert rig.sim.mode is mav.Mode.HOLD
        sent = rig.node.counters.setpoints
        rig.run(3.0, leader_until=30.0)
        assert rig.node.counters.setpoints == sent  # no more set-points after the hand-back
    finally:
        rig.close()


def test_shutdown_sends_a_stop_setpoint() -> None:
    conf = make_config("allow_arm = true\nallow_mode_change = true")
    rig = make_rig(conf)
    try:
        rig.run(20.0)
        assert math.hypot(*rig.sim._setpoint[:2]) > 0.5  # type: ignore[index]
        rig.node.shutdown()
        rig.sim.poll()
        assert rig.sim._setpoint == (0.0, 0.0, 0.0)
    finally:
        rig.sim.close()
        for c in rig.conns:
            c.close()


def test_geofence_brings_the_vehicle_back_inside() -> None:
    from flexfollow import geodesy
    from flexfollow.runtime.sim_vehicle import DEFAULT_HOME

    lat, lon, _ = geodesy.ned_to_geodetic(np.array([-40.0, -30.0, 0.0]), DEFAULT_HOME)
    conf = make_config(
        "allow_arm = true\nallow_mode_change = true",
        extra=f"[geofence]\ncenter_lat_deg = {float(lat)!r}\ncenter_lon_deg = {float(lon)!r}\n"
        "radius_m = 20.0",
    )
    rig = make_rig(conf)
    try:
        rig.run(120.0)
        p = rig.sim.state.position
        assert math.hypot(p[0] + 40.0, p[1] + 30.0) < 24.0  # held at the fence (radius 20 m)
        assert rig.node.counters.geofence_clips > 100
    finally:
        rig.close()


def test_recording_holds_what_was_received_and_sent(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "node.mcap"
    conf = make_config(
        "allow_arm = true\nallow_mode_change = true", extra=f'[node]\nrecord = "{path}"'
    )
    rig = make_rig(conf)
    try:
        rig.run(10.0)
    finally:
        rig.close()
    items = record.read(path)
    topics = {topic for topic, _ in items}
    assert topics == set(record.TOPICS) - {"/leader/text"}  # (NMEA / AIS sources only)
    out_types = {m["type"] for t, m in items if t == "/mavlink/out"}
    assert {"SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT", "COMMAND_LONG"} <= out_types
    in_types = {(m["link"], m["type"]) for t, m in items if t == "/mavlink/in"}
    assert ("leader", "GLOBAL_POSITION_INT") in in_types
    assert ("vehicle", "GLOBAL_POSITION_INT") in in_types
    commands = [m for t, m in items if t == "/follow/command"]
    assert len(commands) == rig.node.counters.setpoints
    assert all(m["type_mask"] == mav.MASK_VELOCITY for m in commands)
    events = [m["event"] for t, m in items if t == "/follow/event"]
    assert events[-1] == "shutdown"


def test_a_backlog_keeps_the_senders_spacing() -> None:
    """Reports that queued while the node was not scheduled are not taken as fresh."""
    rig = make_rig(make_config("allow_arm = true\nallow_mode_change = true"))
    try:
        rig.run(30.0)
        for _ in range(20):  # 2 s in which the node does not run; the leader keeps sending
            rig.sim.poll()
            rig.sim.step()
            rig.sim.step()
            rig.publisher.publish(rig.sim.t)  # type: ignore[union-attr]
        rig.node.step()
        stamps = [m.stamp for m in rig.node.last_reports]
        assert len(stamps) == 20
        assert max(stamps) - min(stamps) == pytest.approx(1.9, abs=0.05)
        now = rig.node.clock.now()
        assert now - max(stamps) < 0.2
    finally:
        rig.close()


def test_acceleration_feedforward_goes_in_the_same_setpoint_where_accepted() -> None:
    """Copter / PX4 take Command.acceleration in the set-point (mask 3079); Rover never gets it."""
    from flexfollow.state import Command

    def with_acceleration(update):  # type: ignore[no-untyped-def]
        def wrapped(t, own, leader):  # type: ignore[no-untyped-def]
            cmd = update(t, own, leader)
            return Command.from_velocity(
                t, cmd.velocity, status=cmd.status, acceleration=np.array([0.1, 0.2, 0.0])
            )

        return wrapped

    copter = make_config('frame = "copter"\nallow_arm = true\nallow_mode_change = true')
    assert copter.vehicle.sends_acceleration
    rig = make_rig(copter, model="multirotor")
    rig.node.follower.update = with_acceleration(rig.node.follower.update)  # type: ignore[method-assign]
    masks: list[int] = []
    rig.sim.handle = _spy(rig.sim.handle, masks)  # type: ignore[method-assign]
    try:
        rig.run(5.0)
        assert masks and set(masks) == {mav.MASK_VELOCITY_ACCEL}
        assert rig.sim.counters.setpoints_refused == 0
    finally:
        rig.close()
    boat = make_config("allow_arm = true\nallow_mode_change = true")
    assert not boat.vehicle.sends_acceleration
    rig = make_rig(boat)
    rig.node.follower.update = with_acceleration(rig.node.follower.update)  # type: ignore[method-assign]
    masks = []
    rig.sim.handle = _spy(rig.sim.handle, masks)  # type: ignore[method-assign]
    try:
        rig.run(5.0)
        assert masks and set(masks) == {mav.MASK_VELOCITY}
        assert rig.sim.counters.setpoints_refused == 0
    finally:
        rig.close()


def _spy(handle, masks: list[int]):  # type: ignore[no-untyped-def]
    def wrapped(msg):  # type: ignore[no-untyped-def]
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            masks.append(int(msg.type_mask))
        handle(msg)

    return wrapped
