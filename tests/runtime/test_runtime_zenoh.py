"""The leader's state over Zenoh: the versioned message, and the node following it."""

from __future__ import annotations

import math
import socket
import time
from typing import Any

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("zenoh")

from runtime_rig import make_config, make_rig

from flexfollow import geodesy
from flexfollow.runtime import analysis, zenoh_io
from flexfollow.runtime.publish import LeaderMessage, LeaderPublisher, Legs, parse_legs


def test_state_message_round_trip_and_rejections() -> None:
    payload = zenoh_io.encode_state(1.5, -35.36, 149.16, 584.0, (2.0, 0.5, 0.0), 0.25)
    stamp, fix = zenoh_io.decode_state(payload)
    assert stamp == 1.5 and fix.velocity == (2.0, 0.5, 0.0) and fix.heading == 0.25
    for bad, words in [
        (b"not json", "not JSON"),
        (payload.replace(b'"version": 1', b'"version": 2'), "version"),
        (payload.replace(b'"lat_deg": -35.36', b'"lat_deg": "x"'), "lat_deg"),
        (payload.replace(b"[2.0, 0.5, 0.0]", b"[2.0]"), "velocity_ned_mps"),
    ]:
        with pytest.raises(ValueError, match=words):
            zenoh_io.decode_state(bad)
    assert zenoh_io.state_key("fleet1", "leader") == "flexfollow/fleet1/leader/state"
    with pytest.raises(ValueError, match="vehicle"):
        zenoh_io.state_key("fleet1", "a/b")


def _tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_node_follows_a_leader_over_zenoh() -> None:
    port = _tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    leader = (
        'source = "zenoh"\nzenoh_fleet = "f1"\nzenoh_vehicle = "leader"\n'
        f'zenoh_listen = ["{endpoint}"]'
    )
    rig = make_rig(make_config("allow_arm = true\nallow_mode_change = true", leader=leader),
                   legs=None)  # fmt: skip
    zpub = zenoh_io.ZenohPublisher("flexfollow/f1/leader/state", connect=[endpoint])
    pub = LeaderPublisher(
        Legs(parse_legs("1.5@0:1000")), [], home=rig.sim.config.home,
        message=LeaderMessage.GLOBAL_POSITION_INT, zenoh=zpub,
    )  # fmt: skip
    rig.publisher = pub
    try:
        deadline = time.monotonic() + 20.0
        while not zpub.publisher.matching_status.matching:
            assert time.monotonic() < deadline, "zenoh peers did not connect"
            time.sleep(0.05)
        rig.run(120.0)
        time.sleep(0.2)
        assert rig.node.counters.leader_reports > 1000
        assert rig.node.counters.leader_rejected == 0
        s = pub.motion.state(rig.sim.t)
        own = rig.sim.state.position
        err = analysis.slot_error(
            own[None, :2], s.position[None, :2], s.velocity[None, :2], 30.0, 270.0
        )[0]
        assert err < 3.0
    finally:
        pub.close()
        rig.close()


@pytest.mark.parametrize("rate_hz", [10.0, 2.0])
def test_node_publishes_its_own_state_for_the_next_vehicle(rate_hz: float) -> None:
    """``[publish]``: each new own fix on Zenoh, at most ``rate_hz``, stamped on the
    node's clock at the fix's time (a chain: this vehicle is the next one's leader)."""
    port = _tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    extra = (f'[publish]\nzenoh_fleet = "f1"\nzenoh_vehicle = "usv1"\n'
             f'zenoh_connect = ["{endpoint}"]\nrate_hz = {rate_hz}')  # fmt: skip
    sub = zenoh_io.ZenohLeader("flexfollow/f1/usv1/state", listen=[endpoint])
    try:
        rig = make_rig(make_config("allow_arm = true\nallow_mode_change = true", extra=extra))
    except BaseException:
        sub.close()
        raise
    try:
        deadline = time.monotonic() + 20.0
        while not rig.node.zenoh_out.publisher.matching_status.matching:
            assert time.monotonic() < deadline, "zenoh peers did not connect"
            time.sleep(0.05)
        rig.run(30.0)
        deadline = time.monotonic() + 5.0
        got: list[tuple[float, Any]] = []
        while len(got) < rig.node.counters.own_published and time.monotonic() < deadline:
            got += sub.poll()
            time.sleep(0.05)
        assert sub.rejected == 0
        assert len(got) == rig.node.counters.own_published
        # 10 Hz fixes over 30 s: every one at 10 Hz, every fifth at 2 Hz
        expected = 30.0 * min(rate_hz, 10.0)
        assert expected - 3 <= len(got) <= expected + 1
        stamps = np.array([s for s, _ in got])
        assert np.allclose(np.diff(stamps), 1.0 / rate_hz, atol=1e-3)
        stamp, fix = got[-1]
        # the fix's age at the simulator's last observed state (one step before its
        # clock, SimVehicle.step), on the node's clock
        age = rig.node.clock.at(round((rig.sim.t - rig.sim.config.dt) * 1000.0)) - stamp
        assert 0.0 <= age <= 1.0 / rate_hz + 0.15
        # the fix is the vehicle's: NED about the simulator's home, moved on by its age
        ned = geodesy.geodetic_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m, rig.sim.config.home)
        v = rig.sim.state.velocity
        assert np.linalg.norm(ned[:2] + v[:2] * age - rig.sim.state.position[:2]) < 0.05
        assert fix.velocity is not None
        assert np.linalg.norm(np.array(fix.velocity) - v) < 0.1
    finally:
        sub.close()
        rig.close()


def test_publishing_slots_take_jittered_fixes_at_the_asked_rate() -> None:
    """:func:`publish_due`: 10 Hz fixes jittered by ±20 ms give every fix at 10 Hz,
    one in five at 2 Hz, and a gap restarts the grid at the next fix."""
    from flexfollow.runtime.node import publish_due

    rng = np.random.default_rng(3)
    stamps = 0.1 * np.arange(1000) + rng.uniform(-0.02, 0.02, 1000)
    for rate, want in ((10.0, 1000), (2.0, 200)):
        slot, sent = -math.inf, []
        for s in stamps:
            due, slot = publish_due(float(s), slot, 1.0 / rate)
            if due:
                sent.append(float(s))
        assert abs(len(sent) - want) <= 1
        gaps = np.diff(sent)
        assert gaps.min() > 1.0 / rate - 0.1 and gaps.max() < 1.0 / rate + 0.1
    due, slot = publish_due(500.0, 1.0, 0.5)  # after a long gap: now, and 0.5 s on
    assert due and slot == 500.5
