"""The ArduRover SITL boat's course response to velocity set-points in GUIDED.

One fresh ArduPilot 4.6.2 SITL boat at 2x real time (as in runtime_vs_follow.py):
2 m/s, course steps of +20, -20, +20, -20, +40, -40 deg every 25 s of SITL time,
set-points at 10 Hz; the course is read from GLOBAL_POSITION_INT (vx, vy in cm/s,
at 10 Hz). Fits a first-order lag with a dead time to the commanded course
(least squares over every step, grid 0.05 s) and prints, per step, when 63 % and
90 % of it were done.

    .venv/bin/python benchmarks/boat_identify.py

Measured (2026-12-17, one run): dead time 0.35 s, time constant 0.50 s (RMS
residual 0.9 deg); 63 % after 0.8-1.0 s, 90 % after 1.3-1.8 s, overshoot at most
4 %. runtime_vs_follow.py gives the node these values (``time_constant_s``,
``command_delay_s``).
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow.runtime import mav
from flexfollow.runtime.mav import MAV
from flexfollow.runtime.sitl import SitlBoat

SPEED, SPEEDUP = 2.0, 2.0
PLAN = [(0.0, 0.0), (30.0, 20.0), (55.0, 0.0), (80.0, -20.0), (105.0, 0.0), (130.0, 40.0),
        (155.0, 0.0)]  # fmt: skip
"""(SITL time [s], commanded course [deg]) from then on."""
END = 180.0


def course_at(t: float) -> float:
    """The commanded course [deg] at SITL time ``t`` [s] after the start."""
    c = 0.0
    for start, deg in PLAN:
        if t >= start:
            c = deg
    return c


def fly(work: Path) -> tuple[np.ndarray, np.ndarray]:
    """(SITL time [s], course over ground [deg]) of the run, under way only."""
    rec_t: list[float] = []
    rec_c: list[float] = []
    with SitlBoat(work, speedup=SPEEDUP) as boat:
        boat.connect()
        boat.set_params({"ARMING_CHECK": 0, "WP_SPEED": 3.0})
        boat.wait_ready()
        boat.command(MAV.MAV_CMD_DO_SET_MODE, 1, 15)  # GUIDED
        boat.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        boat.pump()
        t0 = boat.boot_s

        def on(msg: Any) -> None:
            # the course over ground, above 0.5 m/s where it is defined
            under_way = msg.get_type() == "GLOBAL_POSITION_INT" and msg.lat != 0
            if under_way and math.hypot(msg.vx, msg.vy) > 50:
                rec_t.append(msg.time_boot_ms * 1e-3 - t0)
                rec_c.append(math.degrees(math.atan2(msg.vy, msg.vx)))

        next_t = 0.0
        while True:
            boat.pump(on)
            t = boat.boot_s - t0
            if t >= END:
                break
            if t >= next_t:
                next_t = t + 0.1
                c = math.radians(course_at(t))
                velocity = (SPEED * math.cos(c), SPEED * math.sin(c), 0.0)
                mav.send_velocity_setpoint(boat.conn, 1, 1, round(boat.boot_s * 1000), velocity)
            time.sleep(0.005)
    return np.array(rec_t), np.array(rec_c)


def fit(t: np.ndarray, c: np.ndarray) -> tuple[float, float, float]:
    """(RMS residual [deg], dead time [s], time constant [s]) over every step."""
    best = (math.inf, 0.0, 0.0)
    steps = list(zip(PLAN[1:], [*PLAN[2:], (END, 0.0)], strict=True))
    for dead in np.arange(0.0, 1.51, 0.05):
        for tau in np.arange(0.2, 6.01, 0.05):
            err, n = 0.0, 0
            for (start, deg), (stop, _) in steps:
                before = course_at(start - 0.01)
                sel = (t >= start) & (t < stop)
                tt = t[sel] - start
                done = np.where(tt > dead, 1.0 - np.exp(-(tt - dead) / tau), 0.0)
                err += float(np.sum((c[sel] - (before + (deg - before) * done)) ** 2))
                n += int(sel.sum())
            rms = math.sqrt(err / max(n, 1))
            if rms < best[0]:
                best = (rms, float(dead), float(tau))
    return best


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t, c = fly(Path(tmp))
    rms, dead, tau = fit(t, c)
    print(f"fit: RMS {rms:.2f} deg, dead time {dead:.2f} s, time constant {tau:.2f} s")
    for start, deg in PLAN[1:]:
        before = course_at(start - 0.01)
        sel = (t >= start) & (t < start + 25.0)
        tt, frac = t[sel] - start, (c[sel] - before) / (deg - before)

        def first(x: float, tt: np.ndarray = tt, frac: np.ndarray = frac) -> float:
            i = int(np.argmax(frac >= x))
            return float(tt[i]) if frac[i] >= x else math.nan

        print(f"step {before:+.0f} -> {deg:+.0f} deg: 63 % at {first(0.632):.2f} s, "
              f"90 % at {first(0.9):.2f} s, overshoot {100 * (frac.max() - 1):.0f} %")  # fmt: skip


if __name__ == "__main__":
    main()
