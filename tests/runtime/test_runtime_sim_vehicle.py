"""The simulated vehicle's MAVLink face: the ArduPilot GUIDED behaviour the runtime relies on."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("pymavlink")

from flexfollow.runtime import mav
from flexfollow.runtime.mav import MAV, Autopilot, Frame, Mode
from flexfollow.runtime.sim_vehicle import SimVehicle, SimVehicleConfig


class Face:
    def __init__(self, model: str = "otter") -> None:
        self.sim = SimVehicle(SimVehicleConfig(model=model, url="udpin:127.0.0.1:0"))
        port = mav.local_port(self.sim.conn)
        self.gcs = mav.connect(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        mav.send_heartbeat_gcs(self.gcs)
        self.received: list = []

    def run(self, seconds: float, setpoint: tuple[float, float, float] | None = None, **kw) -> None:  # type: ignore[no-untyped-def]
        for k in range(round(seconds / self.sim.config.dt)):
            if setpoint is not None and k % 2 == 0:
                mav.send_velocity_setpoint(self.gcs, 1, 1, 0, setpoint, **kw)
            self.sim.poll()
            self.sim.step()
            while (m := self.gcs.recv_msg()) is not None:
                self.received.append(m)

    def close(self) -> None:
        self.sim.close()
        self.gcs.close()


@pytest.fixture
def face():  # type: ignore[no-untyped-def]
    f = Face()
    yield f
    f.close()


def _guided_armed(face: Face) -> None:
    mav.send_set_mode(face.gcs, 1, 1, Autopilot.ARDUPILOT, 15)
    mav.send_arm(face.gcs, 1, 1, True)
    face.run(0.5)


def test_streams_and_heartbeat_rates_in_simulated_time(face: Face) -> None:
    face.run(10.0)
    kinds = [m.get_type() for m in face.received]
    assert 99 <= kinds.count("GLOBAL_POSITION_INT") <= 101
    assert 99 <= kinds.count("LOCAL_POSITION_NED") <= 101
    assert 99 <= kinds.count("ATTITUDE") <= 101
    beats = [m for m in face.received if m.get_type() == "HEARTBEAT"]
    assert 9 <= len(beats) <= 11
    assert beats[0].autopilot == MAV.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert beats[0].type == MAV.MAV_TYPE_SURFACE_BOAT
    assert beats[-1].custom_mode == 0  # MANUAL at boot, disarmed
    assert not beats[-1].base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED


def test_mode_change_and_arming_are_acknowledged(face: Face) -> None:
    _guided_armed(face)
    acks = {m.command: m.result for m in face.received if m.get_type() == "COMMAND_ACK"}
    assert acks[MAV.MAV_CMD_DO_SET_MODE] == MAV.MAV_RESULT_ACCEPTED
    assert acks[MAV.MAV_CMD_COMPONENT_ARM_DISARM] == MAV.MAV_RESULT_ACCEPTED
    assert face.sim.mode is Mode.GUIDED and face.sim.armed
    mav.send_set_mode(face.gcs, 1, 1, Autopilot.ARDUPILOT, 99)  # no such Rover mode
    face.run(0.2)
    assert face.received and face.sim.mode is Mode.GUIDED
    last = [m for m in face.received if m.get_type() == "COMMAND_ACK"][-1]
    assert last.result == MAV.MAV_RESULT_DENIED


def test_guided_follows_the_velocity_and_stops_3_s_after_the_last_setpoint(face: Face) -> None:
    _guided_armed(face)
    face.run(30.0, setpoint=(0.0, 2.0, 0.0))
    v = face.sim.state.velocity
    assert math.hypot(v[0], v[1] - 2.0) < 0.1
    face.run(2.5)  # silence shorter than the timeout: it keeps going
    assert face.sim.state.velocity[1] > 1.8
    face.run(30.0)
    assert face.sim.counters.timeouts == 1
    assert math.hypot(*face.sim.state.velocity[:2]) < 0.2


def test_setpoints_outside_guided_are_ignored(face: Face) -> None:
    face.run(10.0, setpoint=(2.0, 0.0, 0.0))
    assert face.sim.counters.setpoints_ignored == face.sim.counters.setpoints > 0
    assert math.hypot(*face.sim.state.velocity[:2]) < 0.05


def test_rover_refuses_setpoints_with_acceleration(face: Face) -> None:
    _guided_armed(face)
    face.run(5.0, setpoint=(2.0, 0.0, 0.0), acceleration=(0.1, 0.0, 0.0))
    assert face.sim.counters.setpoints_refused > 0 and face.sim.counters.setpoints == 0
    assert math.hypot(*face.sim.state.velocity[:2]) < 0.05


def test_mode_tables() -> None:
    assert mav.mode_number(Autopilot.ARDUPILOT, Frame.ROVER, Mode.GUIDED) == 15
    assert mav.mode_number(Autopilot.ARDUPILOT, Frame.ROVER, Mode.FOLLOW) == 6
    assert mav.mode_number(Autopilot.ARDUPILOT, Frame.COPTER, Mode.GUIDED) == 4
    assert mav.mode_number(Autopilot.PX4, Frame.COPTER, Mode.OFFBOARD) == 6 << 16
    with pytest.raises(ValueError, match="no offboard"):
        mav.mode_number(Autopilot.ARDUPILOT, Frame.ROVER, Mode.OFFBOARD)
    assert mav.MASK_VELOCITY == 3527


def test_global_position_round_trip(face: Face) -> None:
    mav.send_global_position_int(
        face.gcs,
        1234,
        -35.1234567,
        149.7654321,
        12.345,
        2.0,
        (1.23, -4.56, 0.07),
        math.radians(271.5),
    )
    mav.send_follow_target(face.gcs, 1234, -35.1234567, 149.7654321, 12.5, (1.0, 2.0, 0.5), 1.0)
    msgs = []
    for _ in range(100):
        m = face.sim.conn.recv_msg()
        if m is not None and m.get_type() in ("GLOBAL_POSITION_INT", "FOLLOW_TARGET"):
            msgs.append(m)
        if len(msgs) == 2:
            break
    gpi = mav.decode_global_position_int(msgs[0])
    assert gpi.lat_deg == pytest.approx(-35.1234567, abs=1e-7)
    assert gpi.alt_m == pytest.approx(12.345)
    assert gpi.velocity == pytest.approx((1.23, -4.56, 0.07))
    assert gpi.heading == pytest.approx(math.radians(271.5))
    ft = mav.decode_follow_target(msgs[1])
    assert ft.velocity == pytest.approx((1.0, 2.0, 0.5))
    assert ft.heading == pytest.approx(1.0, abs=1e-6)
    assert ft.alt_m == pytest.approx(12.5)
