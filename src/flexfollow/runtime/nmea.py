"""Leader inputs that are not MAVLink: NMEA 0183 (a GNSS on the leader) and AIS (a ship).

NMEA 0183 (IEC 61162-1) sentences, checksum required (``*hh``, XOR of the
characters between ``$`` and ``*``):

* ``GGA`` — fix: latitude ``ddmm.mmmm,N|S``, longitude ``dddmm.mmmm,E|W``,
  quality (0 = no fix: ignored), altitude above mean sea level [m];
* ``RMC`` — status ``A`` (valid) or ``V`` (ignored), position, speed over
  ground [knots], course over ground [° true];
* ``VTG`` — course over ground [° true], speed over ground [knots] (or km/h).

Any talker (``GP``, ``GN``, ``GL`` …). A position (GGA or RMC) becomes one
report, with the velocity of the newest RMC/VTG if it is younger than
``VELOCITY_MAX_AGE`` seconds: v = SOG (cos COG, sin COG, 0).

AIS (ITU-R M.1371) ``!AIVDM`` / ``!AIVDO`` sentences decoded by pyais:
position reports of types 1, 2, 3 (class A) and 18, 19 (class B) from the
configured MMSI; speed over ground 1/10 knot (102.3 = unavailable), course
1/10° (360 = unavailable), true heading (511 = unavailable).

Every report is stamped on arrival (minus ``leader.latency_s``); a sentence
with a bad checksum or a field that does not parse is counted and dropped.
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass
from typing import Any

KNOT = 1852.0 / 3600.0
"""[m/s] per knot."""
VELOCITY_MAX_AGE = 2.0
"""[s] how long an RMC/VTG velocity is paired with later positions."""


@dataclass(frozen=True)
class Fix:
    """A decoded leader report (geodetic position, optional NED velocity and heading)."""

    lat_deg: float
    lon_deg: float
    alt_m: float | None
    velocity: tuple[float, float, float] | None
    heading: float | None


def checksum(body: str) -> str:
    c = 0
    for ch in body:
        c ^= ord(ch)
    return f"{c:02X}"


def sentence(body: str) -> str:
    """``$body*hh`` with its checksum."""
    return f"${body}*{checksum(body)}"


def _split(line: str) -> list[str] | None:
    line = line.strip()
    if not line.startswith("$") or "*" not in line:
        return None
    body, _, cs = line[1:].partition("*")
    if checksum(body) != cs.strip().upper()[:2]:
        return None
    return body.split(",")


def _coord(value: str, hemi: str, degree_digits: int) -> float:
    deg = float(value[:degree_digits])
    minutes = float(value[degree_digits:])
    if not (0.0 <= minutes < 60.0):
        raise ValueError(f"minutes out of range: {value!r}")
    out = deg + minutes / 60.0
    if hemi in ("S", "W"):
        return -out
    if hemi not in ("N", "E"):
        raise ValueError(f"hemisphere must be N/S/E/W, got {hemi!r}")
    return out


def _velocity(sog_knots: float, cog_deg: float) -> tuple[float, float, float]:
    u = sog_knots * KNOT
    c = math.radians(cog_deg)
    return (u * math.cos(c), u * math.sin(c), 0.0)


class NmeaDecoder:
    """Stateful NMEA 0183 decoder: :meth:`feed` a line and get a :class:`Fix` or None."""

    def __init__(self) -> None:
        self.rejected = 0
        self._velocity: tuple[float, float, float] | None = None
        self._velocity_t = -math.inf

    def feed(self, line: str, now: float) -> Fix | None:
        fields = _split(line)
        if fields is None:
            if line.strip():
                self.rejected += 1
            return None
        kind = fields[0][2:] if len(fields[0]) == 5 else ""
        try:
            if kind == "GGA":
                if len(fields) < 10 or fields[6] in ("", "0"):
                    return None
                lat = _coord(fields[2], fields[3], 2)
                lon = _coord(fields[4], fields[5], 3)
                alt = float(fields[9]) if fields[9] else None
                return self._fix(lat, lon, alt, now)
            if kind == "RMC":
                if len(fields) < 9 or fields[2] != "A":
                    return None
                lat = _coord(fields[3], fields[4], 2)
                lon = _coord(fields[5], fields[6], 3)
                if fields[7] and fields[8]:
                    self._velocity = _velocity(float(fields[7]), float(fields[8]))
                    self._velocity_t = now
                return self._fix(lat, lon, None, now)
            if kind == "VTG":
                if len(fields) < 8 or not fields[1]:
                    return None
                if fields[5]:
                    sog = float(fields[5])
                elif fields[7]:
                    sog = float(fields[7]) / 1.852
                else:
                    return None
                self._velocity = _velocity(sog, float(fields[1]))
                self._velocity_t = now
                return None
        except ValueError:
            self.rejected += 1
            return None
        return None

    def _fix(self, lat: float, lon: float, alt: float | None, now: float) -> Fix:
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise ValueError("position out of range")
        v = self._velocity if now - self._velocity_t <= VELOCITY_MAX_AGE else None
        heading = None if v is None else math.atan2(v[1], v[0]) % (2 * math.pi)
        return Fix(lat, lon, alt, v, heading)


def encode_nmea(
    lat: float, lon: float, alt: float, velocity: tuple[float, float, float], utc_s: float
) -> list[str]:
    """GGA, RMC and VTG sentences for one leader state (talker GP)."""
    hh, rem = divmod(utc_s % 86400.0, 3600.0)
    mm, ss = divmod(rem, 60.0)
    t = f"{int(hh):02d}{int(mm):02d}{ss:06.3f}"

    def dm(value: float, digits: int) -> tuple[str, bool]:
        a = abs(value)
        d = int(a)
        m = (a - d) * 60.0
        return f"{d:0{digits}d}{m:09.6f}", value >= 0

    la, north = dm(lat, 2)
    lo, east = dm(lon, 3)
    ns, ew = ("N" if north else "S"), ("E" if east else "W")
    sog = math.hypot(velocity[0], velocity[1]) / KNOT
    cog = math.degrees(math.atan2(velocity[1], velocity[0])) % 360.0
    return [
        sentence(f"GPGGA,{t},{la},{ns},{lo},{ew},1,12,0.8,{alt:.2f},M,0.0,M,,"),
        sentence(f"GPRMC,{t},A,{la},{ns},{lo},{ew},{sog:.3f},{cog:.2f},010126,,,A"),
        sentence(f"GPVTG,{cog:.2f},T,,M,{sog:.3f},N,{sog * 1.852:.3f},K,A"),
    ]


class AisDecoder:
    """AIS position reports of one MMSI (pyais); :meth:`feed` a line, get a Fix or None."""

    def __init__(self, mmsi: int) -> None:
        self.mmsi = mmsi
        self.rejected = 0
        self.other_vessels = 0

    def feed(self, line: str, now: float) -> Fix | None:
        del now
        from pyais import decode
        from pyais.exceptions import InvalidNMEAMessageException

        line = line.strip()
        if not line.startswith(("!AIVDM", "!AIVDO")):
            if line:
                self.rejected += 1
            return None
        try:
            msg = decode(line)
        except (InvalidNMEAMessageException, ValueError, IndexError):
            self.rejected += 1
            return None
        d: dict[str, Any] = msg.asdict()
        if d.get("msg_type") not in (1, 2, 3, 18, 19):
            return None
        if d.get("mmsi") != self.mmsi:
            self.other_vessels += 1
            return None
        lat, lon = float(d["lat"]), float(d["lon"])
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):  # 91 / 181 = unavailable
            return None
        speed, course = d.get("speed"), d.get("course")
        v = None
        if speed is not None and course is not None and speed < 102.2 and course < 360.0:
            v = _velocity(float(speed), float(course))
        heading = d.get("heading")
        h = math.radians(float(heading)) if heading is not None and heading < 360 else None
        return Fix(lat, lon, None, v, h)


def encode_ais(
    mmsi: int, lat: float, lon: float, velocity: tuple[float, float, float], heading: float | None
) -> list[str]:
    """A class A position report (type 1) as ``!AIVDM`` sentences."""
    from pyais import encode_dict

    sog = math.hypot(velocity[0], velocity[1]) / KNOT
    cog = math.degrees(math.atan2(velocity[1], velocity[0])) % 360.0
    hdg = 511 if heading is None else round(math.degrees(heading)) % 360
    data: dict[str, Any] = {"type": 1, "mmsi": mmsi, "lat": lat, "lon": lon, "speed": round(sog, 1),
            "course": round(cog, 1), "heading": hdg}  # fmt: skip
    out: list[str] = encode_dict(data, talker_id="AI", sentence_type="VDM")
    return out


class UdpLines:
    """Text lines from UDP datagrams on ``host:port`` (non-blocking)."""

    def __init__(self, address: str) -> None:
        host, _, port = address.rpartition(":")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host or "127.0.0.1", int(port)))
        self.sock.setblocking(False)

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def lines(self, limit: int = 1000) -> list[str]:
        out: list[str] = []
        for _ in range(limit):
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            out.extend(data.decode("ascii", "replace").splitlines())
        return out

    def close(self) -> None:
        self.sock.close()
