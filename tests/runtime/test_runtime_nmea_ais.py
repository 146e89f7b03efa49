"""NMEA 0183 and AIS leader inputs: the decoders, and the node following a leader heard that way."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("pyais")

from runtime_rig import make_config, make_rig

from flexfollow.runtime import analysis, nmea
from flexfollow.runtime.publish import LeaderMessage, LeaderPublisher, Legs, parse_legs


def test_nmea_round_trip_and_rejections() -> None:
    lines = nmea.encode_nmea(-35.3632611, 149.1652301, 12.5, (1.0, 1.0, 0.0), 3723.5)
    dec = nmea.NmeaDecoder()
    gga, rmc, vtg = lines
    first = dec.feed(gga, 0.0)
    assert first is not None and first.velocity is None  # no velocity heard yet
    assert first.lat_deg == pytest.approx(-35.3632611, abs=1e-8)
    assert first.lon_deg == pytest.approx(149.1652301, abs=1e-8)
    assert first.alt_m == pytest.approx(12.5)
    fix = dec.feed(rmc, 0.1)
    assert fix is not None and fix.velocity == pytest.approx((1.0, 1.0, 0.0), abs=1e-3)
    assert dec.feed(vtg, 0.2) is None
    assert dec.feed(gga, 5.0).velocity is None  # the velocity is too old by now
    bad = gga[:-2] + ("00" if gga[-2:] != "00" else "11")
    assert dec.feed(bad, 0.3) is None
    assert dec.feed("$GPGGA,1,2*00", 0.3) is None
    no_fix = nmea.sentence("GPGGA,000000.000,3521.7957,S,14909.9138,E,0,0,,,M,,M,,")
    assert dec.feed(no_fix, 0.4) is None
    void = nmea.sentence("GPRMC,000000.000,V,3521.7957,S,14909.9138,E,1.0,90.0,010126,,,N")
    assert dec.feed(void, 0.5) is None
    assert dec.rejected == 2


def test_ais_round_trip_and_other_vessels() -> None:
    dec = nmea.AisDecoder(mmsi=257123456)
    line = nmea.encode_ais(257123456, -35.36, 149.16, (0.0, 2.0, 0.0), math.radians(90.0))[0]
    fix = dec.feed(line, 0.0)
    assert fix is not None
    assert fix.lat_deg == pytest.approx(-35.36, abs=1e-5)
    assert fix.velocity == pytest.approx((0.0, 2.0, 0.0), abs=0.06)  # 0.1 kn resolution
    assert fix.heading == pytest.approx(math.radians(90.0))
    other = nmea.encode_ais(123456789, -35.36, 149.16, (0.0, 2.0, 0.0), None)[0]
    assert dec.feed(other, 0.0) is None and dec.other_vessels == 1
    assert dec.feed("!AIVDM,garbage", 0.0) is None and dec.rejected == 1


@pytest.mark.parametrize("source", ["nmea", "ais"])
def test_node_follows_a_leader_heard_over_nmea_or_ais(source: str) -> None:
    leader = f'source = "{source}"\nurl = "udp:127.0.0.1:0"'
    if source == "ais":
        leader += "\nmmsi = 257123456"
    conf = make_config("allow_arm = true\nallow_mode_change = true", leader=leader)
    rig = make_rig(conf, legs=None)
    port = rig.node.text_link.port
    target = [f"127.0.0.1:{port}"]
    pub = LeaderPublisher(
        Legs(parse_legs("1.5@0:1000")), [], home=rig.sim.config.home,
        message=LeaderMessage.GLOBAL_POSITION_INT,
        nmea_to=target if source == "nmea" else (), ais_to=target if source == "ais" else (),
        mmsi=257123456,
    )  # fmt: skip
    rig.publisher = pub
    try:
        rig.run(120.0)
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
