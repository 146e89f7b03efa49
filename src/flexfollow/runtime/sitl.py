"""A harness for runs against ArduPilot SITL (software-in-the-loop Rover, boat frame).

One :class:`SitlBoat` is one ArduRover SITL instance started by the
``sitl.sh`` launcher of an ArduPilot SITL folder (``FLEXFOLLOW_SITL`` names
that folder; else ``$FLEXFOLLOW_SHARED/ardupilot``, else ``../shared/ardupilot``
beside the repository). Its serial0 (TCP 5760 + 10·N) is the harness's own
link: parameters, the monitor stream and, for ArduPilot's FOLLOW mode, the
leader's GLOBAL_POSITION_INT injected as system 2. serial1 (5762 + 10·N) is
free for ``flexfollow follow``.

:func:`run_leader` drives one run: it publishes a :class:`~flexfollow.runtime.publish.Legs`
leader clocked by the SITL's own ``time_boot_ms`` (so a SITL that runs slower
than its nominal speed-up still sees the leader at the right speed), and
records the follower's track from the monitor stream.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow import geodesy
from flexfollow.runtime import mav
from flexfollow.runtime.mav import MAV
from flexfollow.runtime.publish import Legs

HOME = (-35.363261, 149.165230, 584.0, 0.0)
"""Home of the follower SITL (lat°, lon°, alt m, heading °): ArduPilot's default site."""
SEA_HOME = (HOME[0], HOME[1], 0.0, HOME[3])
"""The same site at mean sea level, for a Sub and the boats that work with it: ArduSub
SITL's simulated depth sensor reads the water pressure at the depth below altitude 0
(AMSL), so at the default site's 584 m it reads about -57 000 hPa, the depth loop
saturates and the Sub stays at the surface (docs/runtime.md, "boat above a Sub")."""


def sitl_dir() -> Path | None:
    """The ArduPilot SITL folder, or None when its rover binary is absent."""
    env = os.environ.get("FLEXFOLLOW_SITL")
    if env:
        candidates = [Path(env)]
    else:
        shared = os.environ.get("FLEXFOLLOW_SHARED")
        root = Path(__file__).resolve().parents[3]
        candidates = [Path(shared) / "ardupilot"] if shared else []
        candidates.append(root.parent / "shared" / "ardupilot")
    for c in candidates:
        if (c / "bin" / "ardurover").is_file() and (c / "sitl.sh").is_file():
            return c
    return None


def free_instance(start: int = 0, stop: int = 30) -> int:
    """A SITL instance number whose TCP ports (5760/5762/5763 + 10·N) are free now."""
    import socket

    for n in range(start, stop):
        ok = True
        for port in (5760 + 10 * n, 5762 + 10 * n, 5763 + 10 * n):
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
                try:
                    sock.bind(("0.0.0.0", port))
                except OSError:
                    ok = False
                    break
        if ok:
            return n
    raise RuntimeError(f"no free SITL instance in {start}..{stop - 1}")


@dataclass
class Track:
    """The follower's monitored track, in SITL time since the run started."""

    t: np.ndarray
    position: np.ndarray
    """(T, 3) NED about the follower's home [m]."""


class SitlBoat:
    """One ArduRover SITL boat (see the module docstring). Use as a context manager."""

    def __init__(
        self,
        run_dir: Path,
        *,
        instance: int | None = None,
        speedup: float = 5.0,
        home: Sequence[float] = HOME,
        frame: str = "boat",
        sysid: int = 1,
    ) -> None:
        if frame not in ("boat", "copter", "sub"):
            raise ValueError(f"frame must be 'boat', 'copter' or 'sub', got {frame!r}")
        self.frame = frame
        self.sysid = sysid
        folder = sitl_dir()
        if folder is None:
            raise FileNotFoundError("ArduPilot SITL (bin/ardurover) not found")
        self.instance = free_instance() if instance is None else instance
        self.speedup = speedup
        self.home = tuple(home)
        run_dir.mkdir(parents=True, exist_ok=True)
        self._log = (run_dir / "sitl.log").open("wb")
        self.proc = subprocess.Popen(
            ["bash", str(folder / "sitl.sh"), str(run_dir), "-I", str(self.instance), f"--{frame}",
             "--sysid", str(sysid), "--speedup", str(speedup),
             "--home", ",".join(str(x) for x in home)],
            stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        self.conn: Any = None
        self.leader_mav: Any = None
        self.boot_s = 0.0
        """The SITL's latest time_boot_ms [s]."""
        self.mode = -1
        self.armed = False
        self.track_t: list[float] = []
        self.track_p: list[tuple[float, float, float]] = []

    @property
    def serial1(self) -> str:
        return f"tcp:127.0.0.1:{5762 + 10 * self.instance}"

    def __enter__(self) -> SitlBoat:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, 15)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, 9)
                self.proc.wait()
        self._log.close()

    def connect(self, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        port = 5760 + 10 * self.instance
        while True:
            try:
                self.conn = mavutil_tcp(f"tcp:127.0.0.1:{port}")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)
        if self.conn.wait_heartbeat(timeout=timeout) is None:
            raise TimeoutError("no heartbeat from SITL")
        self.leader_mav = MAV.MAVLink(self.conn, srcSystem=2, srcComponent=1)
        for mid in (MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, MAV.MAVLINK_MSG_ID_HEARTBEAT):
            mav.request_message_interval(self.conn, self.sysid, 1, mid, 10.0 if mid == 33 else 1.0)

    def pump(self, on_message: Callable[[Any], None] | None = None) -> None:
        """Read what has arrived: keep the clock and the follower's track."""
        for _ in range(500):
            msg = self.conn.recv_msg()
            if msg is None:
                return
            if msg.get_srcSystem() != self.sysid:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.mode = int(msg.custom_mode)
                self.armed = bool(msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
            if hasattr(msg, "time_boot_ms"):
                self.boot_s = max(self.boot_s, msg.time_boot_ms * 1e-3)
            if kind == "GLOBAL_POSITION_INT" and msg.lat != 0:
                ned = geodesy.geodetic_to_ned(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                                              self.home[:3])  # fmt: skip
                self.track_t.append(msg.time_boot_ms * 1e-3)
                self.track_p.append((float(ned[0]), float(ned[1]), float(ned[2])))
            if on_message is not None:
                on_message(msg)

    def set_params(self, params: dict[str, float], timeout: float = 30.0) -> None:
        pending = dict(params)
        deadline = time.monotonic() + timeout
        last = 0.0
        while pending:
            if time.monotonic() > deadline:
                raise TimeoutError(f"SITL did not take the parameters {sorted(pending)}")
            if time.monotonic() - last > 1.0:
                last = time.monotonic()
                for name, value in pending.items():
                    self.conn.mav.param_set_send(self.sysid, 1, name.encode(), float(value),
                                                 MAV.MAV_PARAM_TYPE_REAL32)  # fmt: skip

            def took(msg: Any) -> None:
                if msg.get_type() == "PARAM_VALUE":
                    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
                    if name in pending and abs(msg.param_value - pending[name]) < 1e-3:
                        del pending[name]

            self.pump(took)
            time.sleep(0.02)

    def wait_ready(self, timeout: float = 120.0) -> None:
        """Until the EKF uses GPS (a STATUSTEXT says so) and a position is streamed."""
        deadline = time.monotonic() + timeout
        ready = [False]

        def seen(msg: Any) -> None:
            if msg.get_type() == "STATUSTEXT" and "is using GPS" in str(msg.text):
                ready[0] = True

        while not (ready[0] and self.track_t):
            if time.monotonic() > deadline:
                raise TimeoutError("SITL EKF not ready")
            self.pump(seen)
            time.sleep(0.05)
        settle = self.boot_s + 2.0
        while self.boot_s < settle and time.monotonic() < deadline:
            self.pump()
            time.sleep(0.05)

    def wait_mode(self, mode: int, armed: bool = True, timeout: float = 60.0) -> None:
        """Until the heartbeat shows ``mode`` (and armed): someone else switches it."""
        deadline = time.monotonic() + timeout
        while not (self.mode == mode and self.armed == armed):
            if time.monotonic() > deadline:
                raise TimeoutError(f"SITL not in mode {mode} (armed={armed}) in {timeout} s")
            self.pump()
            time.sleep(0.05)

    def wait_altitude(self, height: float, timeout: float = 60.0) -> None:
        """Until the vehicle is ``height`` [m] above home."""
        deadline = time.monotonic() + timeout
        while not (self.track_p and -self.track_p[-1][2] >= height):
            if time.monotonic() > deadline:
                raise TimeoutError(f"SITL did not reach {height} m in {timeout} s")
            self.pump()
            time.sleep(0.05)

    def wait_node(self, log: Path, timeout: float = 60.0) -> None:
        """Until a node writing ``log`` has started commanding (its first status line)."""
        deadline = time.monotonic() + timeout
        while '"event": "status"' not in (log.read_text() if log.exists() else ""):
            if time.monotonic() > deadline:
                raise TimeoutError(f"the node did not start in {timeout} s")
            self.pump()
            time.sleep(0.1)

    def command(self, command: int, *params: float, timeout: float = 10.0) -> None:
        """Send a COMMAND_LONG until it is acknowledged as accepted."""
        p = [*params, *([0.0] * (7 - len(params)))]
        deadline = time.monotonic() + timeout
        acked = [False]

        def ack(msg: Any) -> None:
            if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                acked[0] = msg.result == MAV.MAV_RESULT_ACCEPTED

        while not acked[0]:
            if time.monotonic() > deadline:
                raise TimeoutError(f"SITL did not accept command {command}")
            self.conn.mav.command_long_send(self.sysid, 1, command, 0, *p)
            end = time.monotonic() + 0.5
            while time.monotonic() < end and not acked[0]:
                self.pump(ack)
                time.sleep(0.02)

    def send_leader(self, t_ms: int, lat: float, lon: float, alt: float,
                    v: tuple[float, float, float], heading: float) -> None:  # fmt: skip
        """The leader's GLOBAL_POSITION_INT as system 2 on serial0 (FOLLOW mode reads it)."""
        hdg = round(math.degrees(heading % (2 * math.pi)) * 100) % 36000
        self.leader_mav.global_position_int_send(
            t_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 0,
            round(v[0] * 100), round(v[1] * 100), round(v[2] * 100), hdg,
        )  # fmt: skip

    def track(self, t0: float) -> Track:
        t = np.asarray(self.track_t) - t0
        keep = t >= 0.0
        return Track(t[keep], np.asarray(self.track_p)[keep])


def mavutil_tcp(url: str) -> Any:
    return mav.connect(url, source_system=255, source_component=190, autoreconnect=False)


def run_leader(
    boat: SitlBoat,
    legs: Legs,
    leader_start: Sequence[float],
    duration: float,
    *,
    extra_links: Sequence[Any] = (),
    inject: bool = False,
    rate_hz: float = 10.0,
    wall_timeout: float | None = None,
) -> tuple[float, Track]:
    """Publish ``legs`` (from ``leader_start`` NED about the boat's home) for ``duration``
    seconds of SITL time; returns (the SITL time the run started, the follower's track).

    The leader goes as GLOBAL_POSITION_INT (system 2) to ``extra_links`` (the node's
    leader link) and, with ``inject``, into the SITL itself for its FOLLOW mode.
    """
    offset = np.asarray(leader_start, dtype=np.float64)
    limit = wall_timeout if wall_timeout is not None else 3.0 * duration / boat.speedup + 60.0
    wall_end = time.monotonic() + limit
    boat.pump()
    t0 = boat.boot_s
    next_t = 0.0
    ref = boat.home[:3]
    while True:
        boat.pump()
        t = boat.boot_s - t0
        if t >= duration:
            break
        if time.monotonic() > wall_end:
            raise TimeoutError(f"SITL run did not reach {duration} s in {limit:.0f} s")
        if t >= next_t:
            next_t = t + 1.0 / rate_hz
            s = legs.state(t)
            pos = s.position + offset
            lat, lon, alt = geodesy.ned_to_geodetic(pos, ref)
            v = (float(s.velocity[0]), float(s.velocity[1]), float(s.velocity[2]))
            ms = round(t * 1000)
            if inject:
                boat.send_leader(ms, float(lat), float(lon), float(alt), v, s.heading)
            for link in extra_links:
                mav.send_global_position_int(link, ms, float(lat), float(lon), float(alt), 0.0,
                                             v, s.heading)  # fmt: skip
        time.sleep(0.005)
    return t0, boat.track(t0)


@contextmanager
def node_process(config: Path, log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """``flexfollow follow CONFIG`` in a process of its own (this interpreter), its
    output into ``log``; on leaving, SIGTERM (the node's clean shutdown) and SIGKILL
    if it has not ended 10 s later. The process's ``returncode`` is set afterwards."""
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-c", "from flexfollow.cli import main; main()", "follow",
             str(config)], stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip
        try:
            yield proc
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
