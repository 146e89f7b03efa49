"""Formation figures of a recorded run: time to the slot, steady offsets, recovery, separation.

The same measurement serves the loopback tests, the ArduPilot SITL tests and
``benchmarks/runtime_vs_follow.py``. Inputs are horizontal NED tracks: the
follower's positions and the leader's positions and velocities at the same
times. The slot is the leader's position plus D along the leader's course
turned by Ψ (clockwise): 𝐬 = 𝐩_l + D (cos(χ_l + Ψ), sin(χ_l + Ψ)), or, with
``fixed_bearing``, Ψ from north.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow import geodesy


@dataclass(frozen=True)
class FormationFigures:
    """What docs/runtime.md reports for one run (NaN where not reached).

    Attributes:
        time_to_tolerance: [s] from the start to the first time the error is ≤ tol.
        steady: mean error [m] over the last ``steady_window`` s of each leg.
        recovery: [s] from each turn to the first time the error is back ≤ tol
            (0 when it never left).
        min_separation: the smallest follower-leader distance [m].
    """

    time_to_tolerance: float
    steady: tuple[float, ...]
    recovery: tuple[float, ...]
    min_separation: float

    def to_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else round(x, 3)

        return {
            "time_to_tolerance_s": num(self.time_to_tolerance),
            "steady_offset_m": [num(x) for x in self.steady],
            "recovery_s": [num(x) for x in self.recovery],
            "min_separation_m": num(self.min_separation),
        }


def slot_error(
    own: np.ndarray,
    leader: np.ndarray,
    leader_velocity: np.ndarray,
    distance: float,
    bearing_deg: float,
    *,
    fixed_bearing: bool = False,
    elevation_deg: float | None = None,
) -> np.ndarray:
    """(T,) distance [m] of the follower from the slot: horizontal, or in 3-D when
    ``elevation_deg`` is given (then ``own`` and ``leader`` are (T, 3) NED)."""
    chi = np.arctan2(leader_velocity[:, 1], leader_velocity[:, 0])
    if fixed_bearing:
        chi = np.zeros_like(chi)
    ang = chi + math.radians(bearing_deg)
    phi = 0.0 if elevation_deg is None else math.radians(elevation_deg)
    horizontal = distance * math.cos(phi)
    slot_n = leader[:, 0] + horizontal * np.cos(ang)
    slot_e = leader[:, 1] + horizontal * np.sin(ang)
    if elevation_deg is None:
        out: np.ndarray = np.hypot(own[:, 0] - slot_n, own[:, 1] - slot_e)
        return out
    slot_d = leader[:, 2] - distance * math.sin(phi)
    out = np.sqrt((own[:, 0] - slot_n) ** 2 + (own[:, 1] - slot_e) ** 2 + (own[:, 2] - slot_d) ** 2)
    return out


def figures(
    t: np.ndarray,
    own: np.ndarray,
    leader: np.ndarray,
    leader_velocity: np.ndarray,
    distance: float,
    bearing_deg: float,
    leg_ends: Sequence[float],
    *,
    tolerance: float = 6.0,
    steady_window: float = 60.0,
    elevation_deg: float | None = None,
) -> FormationFigures:
    """The figures of one run; ``leg_ends`` are the times [s] each leg ends (turns between)."""
    t = np.asarray(t, dtype=np.float64)
    err = slot_error(
        own, leader, leader_velocity, distance, bearing_deg, elevation_deg=elevation_deg
    )
    if elevation_deg is None:
        sep = np.hypot(own[:, 0] - leader[:, 0], own[:, 1] - leader[:, 1])
    else:
        sep = np.linalg.norm(own[:, :3] - leader[:, :3], axis=1)
    inside = np.flatnonzero(err <= tolerance)
    t_tol = float(t[inside[0]] - t[0]) if inside.size else math.nan
    steady = []
    start = float(t[0])
    for end in leg_ends:
        sel = (t > end - steady_window) & (t <= end) & (t >= start)
        steady.append(float(np.mean(err[sel])) if np.any(sel) else math.nan)
        start = end
    recovery = []
    for turn in leg_ends[:-1]:
        after = t >= turn
        left = np.flatnonzero(after & (err > tolerance))
        if left.size == 0:
            recovery.append(0.0)
            continue
        back = np.flatnonzero(after & (t > t[left[0]]) & (err <= tolerance))
        recovery.append(float(t[back[0]] - turn) if back.size else math.nan)
    return FormationFigures(t_tol, tuple(steady), tuple(recovery), float(np.min(sep)))


def tracks_from_recording(
    path: str | Path, vehicle_sysid: int = 1, leader_sysid: int = 2, *, three_d: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, own NED, leader NED at t, leader velocity at t) from a node's MCAP recording
    (horizontal, or all three axes with ``three_d``).

    Uses the GLOBAL_POSITION_INT messages the node received (own and leader;
    the leader's may be FOLLOW_TARGET instead), in node time, about the first
    own fix; the leader is interpolated to the own messages' times.
    """
    from flexfollow.runtime.record import read

    own_t, own_ll, lead_t, lead_ll, lead_v = [], [], [], [], []
    for topic, msg in read(path):
        if topic != "/mavlink/in" or msg["type"] not in ("GLOBAL_POSITION_INT", "FOLLOW_TARGET"):
            continue
        f = msg["fields"]
        if msg["type"] == "FOLLOW_TARGET":  # alt [m] and vel [m/s] as floats
            if msg["src_system"] == leader_sysid:
                lead_t.append(msg["t"])
                lead_ll.append((f["lat"] * 1e-7, f["lon"] * 1e-7, float(f["alt"])))
                lead_v.append(tuple(float(x) for x in f["vel"]))
            continue
        ll = (f["lat"] * 1e-7, f["lon"] * 1e-7, f["alt"] * 1e-3)
        if msg["link"] == "vehicle" and msg["src_system"] == vehicle_sysid:
            own_t.append(msg["t"])
            own_ll.append(ll)
        elif msg["src_system"] == leader_sysid:
            lead_t.append(msg["t"])
            lead_ll.append(ll)
            lead_v.append((f["vx"] * 0.01, f["vy"] * 0.01, f["vz"] * 0.01))
    if len(own_t) < 2 or len(lead_t) < 2:
        raise ValueError(
            f"{path}: too few GLOBAL_POSITION_INT (own) or GLOBAL_POSITION_INT / "
            "FOLLOW_TARGET (leader) messages to measure"
        )
    ref = own_ll[0]
    o = np.asarray(own_ll)
    lo = np.asarray(lead_ll)
    own_ned = geodesy.geodetic_to_ned(o[:, 0], o[:, 1], o[:, 2], ref)
    lead_ned = geodesy.geodetic_to_ned(lo[:, 0], lo[:, 1], lo[:, 2], ref)
    ot, lt = np.asarray(own_t), np.asarray(lead_t)
    order = np.argsort(lt, kind="stable")
    lt, lead_ned, lv = lt[order], lead_ned[order], np.asarray(lead_v)[order]
    keep = (ot >= lt[0]) & (ot <= lt[-1])
    ot, own_ned = ot[keep], own_ned[keep]
    n = 3 if three_d else 2
    lead_at = np.stack([np.interp(ot, lt, lead_ned[:, i]) for i in range(n)], axis=1)
    v_at = np.stack([np.interp(ot, lt, lv[:, i]) for i in range(n)], axis=1)
    return ot, own_ned[:, :n], lead_at, v_at
