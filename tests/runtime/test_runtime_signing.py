"""MAVLink 2 signing of the leader link: only correctly signed, fresh messages are used.

A generated set of leader messages: correctly signed ones, unsigned ones,
ones signed with a wrong key, and replays of captured signed packets. Every
bad one must be rejected and counted (100 %), every good one used.
"""

from __future__ import annotations

import pytest

pytest.importorskip("pymavlink")

from runtime_rig import make_config

from flexfollow.runtime import config as cfg
from flexfollow.runtime import mav
from flexfollow.runtime.node import FollowNode
from flexfollow.runtime.sim_vehicle import DEFAULT_HOME, SimVehicle, SimVehicleConfig

KEY = bytes(range(32))
WRONG = bytes(range(1, 33))
N = 40


def _gpi(conn, k: int):  # type: ignore[no-untyped-def]
    lat = DEFAULT_HOME[0] + 1e-5 * k
    return conn.mav.global_position_int_encode(
        k * 100, round(lat * 1e7), round(DEFAULT_HOME[1] * 1e7), 584000, 0, 150, 0, 0, 0
    )


def test_unsigned_badly_signed_and_replayed_leader_messages_are_rejected(tmp_path) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "leader.key").write_text(KEY.hex() + "\n")
    sim = SimVehicle(SimVehicleConfig(url="udpin:127.0.0.1:0"))
    vport = mav.local_port(sim.conn)
    leader_in = mav.connect("udpin:127.0.0.1:0", source_system=1, source_component=191)
    lport = mav.local_port(leader_in)
    conf = make_config(
        leader='url = "udpin:127.0.0.1:9"\nsigning_key_file = "leader.key"', base_dir=tmp_path
    )
    vehicle = mav.connect(f"udpout:127.0.0.1:{vport}", source_system=1, source_component=191)
    node = FollowNode(conf, vehicle_conn=vehicle, leader_conn=leader_in)
    # FollowNode set up signing on the link it was given.
    assert leader_in.mav.signing.secret_key == KEY

    def sender(key: bytes | None):  # type: ignore[no-untyped-def]
        c = mav.connect(f"udpout:127.0.0.1:{lport}", source_system=2, source_component=1)
        if key is not None:
            c.setup_signing(key, sign_outgoing=True)
        return c

    good, unsigned, wrong = sender(KEY), sender(None), sender(WRONG)
    captured: list[bytes] = []
    try:
        for _ in range(5):  # the own vehicle's first fix: the node's reference
            sim.poll()
            sim.step()
            sim.step()
            node.step()
        assert node.reference is not None
        sent_good = sent_bad = 0
        for k in range(N):
            buf = _gpi(good, k).pack(good.mav)
            good.write(buf)
            captured.append(bytes(buf))
            sent_good += 1
            unsigned.mav.send(_gpi(unsigned, k))
            wrong.mav.send(_gpi(wrong, k))
            sent_bad += 2
            if k >= 1:  # replay an older signed packet, verbatim
                good.write(captured[k - 1])
                sent_bad += 1
            sim.poll()
            sim.step()
            node.step()
        for _ in range(3):
            node.step()
        assert node.counters.leader_reports == sent_good
        assert node.counters.leader_rejected == sent_bad
        assert leader_in.mav.signing.goodsig_count == sent_good
    finally:
        node.shutdown()
        sim.close()
        for c in (good, unsigned, wrong):
            c.close()


def test_a_bad_key_file_is_a_configuration_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "short.key").write_text("abcd")
    text = """
[vehicle]
url = "udpout:127.0.0.1:9"
model = "otter"
[leader]
url = "udpin:127.0.0.1:9"
signing_key_file = "short.key"
[formation]
distance_m = 30.0
bearing_deg = 270.0
[limits]
max_speed_mps = 3.0
"""
    with pytest.raises(cfg.ConfigError) as info:
        cfg.loads(text, name="n.toml", base_dir=tmp_path)
    assert "leader.signing_key_file" in dict(info.value.problems)
    with pytest.raises(cfg.ConfigError, match="separate leader link"):
        cfg.loads(text.replace('url = "udpin:127.0.0.1:9"\n', ""), name="n.toml", base_dir=tmp_path)
