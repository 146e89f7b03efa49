"""PX4 SIH velocity-set-point system identification (one flight per profile).

    .venv/bin/python benchmarks/px4_identify.py PROFILE [--out DIR]

Profiles (all after takeoff to 10 m and OFFBOARD with zero velocity):
  open        vn=5 constant for 90 s
  steps_e     vn=5, settle 20 s, then ve 0,+.5,0,-.5 (15 s each) x2, 10 s tail
  steps_n     vn=5, settle 20 s, then vn 5,5.5,5,4.5 (15 s each) x2, 10 s tail
  hover_e     vn=0, settle 10 s, then ve steps as above
  steps_e_yaw0   as steps_e with yaw=0 (north) in the set-point
  steps_e_yaw90  as steps_e with yaw=+90 deg (east) in the set-point
  steps_e_yr0    as steps_e with yaw_rate=0 in the set-point (yaw ignored)
Reuses the project's Px4 / Link classes (benchmarks/runtime_vs_px4_follow.py).
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

_spec = importlib.util.spec_from_file_location(
    "bench", Path(__file__).resolve().parent / "runtime_vs_px4_follow.py"
)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)
from flexfollow.runtime import mav  # noqa: E402
from flexfollow.runtime.mav import MAV  # noqa: E402

PARAMS = [
    "MPC_XY_VEL_P_ACC",
    "MPC_XY_VEL_I_ACC",
    "MPC_XY_VEL_D_ACC",
    "MPC_ACC_HOR",
    "MPC_ACC_HOR_MAX",
    "MPC_JERK_MAX",
    "MPC_TILTMAX_AIR",
    "SIH_KDV",
    "MPC_XY_VEL_MAX",
    "MPC_VEL_MANUAL",
    "MPC_XY_P",
    "MPC_Z_VEL_P_ACC",
    "MPC_THR_HOVER",
    "MPC_THR_MAX",
    "MPC_THR_XY_MARG",
    "SIH_MASS",
    "SIH_KDW",
    "MC_ROLL_P",
    "MC_PITCH_P",
    "MC_ROLLRATE_P",
    "MC_PITCHRATE_P",
    "MPC_MAN_TILT_MAX",
    "IMU_GYRO_CUTOFF",
    "MPC_XY_CRUISE",
    "MPC_YAW_MODE",
    "COM_OF_LOSS_T",
]


class RecLink(bench.Link):
    def __init__(self, px4):
        super().__init__(px4)
        self.lpos: list[tuple] = []  # (t_boot, x, y, z, vx, vy, vz, wall)
        self.att: list[tuple] = []  # (t_boot, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed)
        self.ptgt: list[
            tuple
        ] = []  # POSITION_TARGET_LOCAL_NED echo (t, mask, vx, vy, vz, afx, afy, afz, yaw, yawrate)
        self.params: dict[str, float] = {}
        self.gt: list[
            tuple
        ] = []  # HIL_STATE_QUATERNION ground truth (t_usec s, lat, lon, alt, vn, ve, vd, q0..q3)
        self.texts: list[str] = []
        self._ref: tuple[float, float] | None = None  # (boot s, wall)

    def now(self) -> float:
        """PX4 time [s]: newest time_boot_ms + wall time since it arrived (max 0.5 s)."""
        b, w = self._ref
        return b + min(time.monotonic() - w, 0.5)

    def on_message(self, kind: str, m) -> None:
        """The messages the identification records besides the link's own."""
        if kind == "LOCAL_POSITION_NED":
            tb = m.time_boot_ms * 1e-3
            self.lpos.append((tb, m.x, m.y, m.z, m.vx, m.vy, m.vz, time.monotonic()))
            if self._ref is None or tb > self._ref[0]:
                self._ref = (tb, time.monotonic())
        elif kind == "ATTITUDE":
            self.att.append((m.time_boot_ms * 1e-3, *_fields(m, ATTITUDE_FIELDS)))
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.ptgt.append((m.time_boot_ms * 1e-3, *_fields(m, TARGET_FIELDS)))
        elif kind == "HIL_STATE_QUATERNION":
            self.gt.append(
                (
                    self.now() if self._ref else math.nan,
                    m.lat * 1e-7,
                    m.lon * 1e-7,
                    m.alt * 1e-3,
                    m.vx * 1e-2,
                    m.vy * 1e-2,
                    m.vz * 1e-2,
                    *m.attitude_quaternion,
                )
            )
        elif kind == "PARAM_VALUE":
            self.params[m.param_id.rstrip("\x00")] = float(m.param_value)
        elif kind == "STATUSTEXT":
            self.texts.append(m.text)


ATTITUDE_FIELDS = ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")
TARGET_FIELDS = ("type_mask", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")


def _fields(m, names: tuple[str, ...]) -> tuple:
    return tuple(getattr(m, n) for n in names)


def read_params(link: RecLink) -> None:
    for name in PARAMS:
        for _ in range(3):
            link.conn.mav.param_request_read_send(link.px4.sysid, 1, name.encode(), -1)
            end = time.monotonic() + 1.0
            while time.monotonic() < end and name not in link.params:
                link.pump()
                time.sleep(0.02)
            if name in link.params:
                break


def profile(name: str):
    """-> (duration after OFFBOARD [s], f(t) -> (vn, ve, vd, yaw|None, yawrate|None), steps)"""
    name = name.split("+")[0]  # NAME+tag: same profile, another file
    cyc = [0.0, 0.5, 0.0, -0.5]
    yaw = {"steps_e_yaw0": 0.0, "steps_e_yaw90": math.pi / 2}.get(name)
    yr = 0.0 if name == "steps_e_yr0" else None
    ramp = 0.0 if name == "hover_e" else 5.0
    settle = 10.0 if name == "hover_e" else 20.0
    if name == "open":
        return 90.0, lambda t: (5.0, 0.0, 0.0, None, None), None

    def step(t: float) -> float:
        s = t - settle
        if s < 0 or s >= 120.0:
            return 0.0
        return cyc[int(s // 15.0) % 4]

    if name == "steps_n":
        return settle + 130.0, lambda t: (5.0 + step(t), 0.0, 0.0, None, None), settle
    return settle + 130.0, lambda t: (ramp, step(t), 0.0, yaw, yr), settle


def send_sp(link: RecLink, vn: float, ve: float, vd: float, yaw, yr) -> int:
    mask = mav.MASK_VELOCITY
    if yaw is not None:
        mask &= ~1024
    if yr is not None:
        mask &= ~2048
    link.conn.mav.set_position_target_local_ned_send(
        int(link.now() * 1000) & 0xFFFFFFFF,
        link.px4.sysid,
        1,
        MAV.MAV_FRAME_LOCAL_NED,
        mask,
        0.0,
        0.0,
        0.0,
        vn,
        ve,
        vd,
        0.0,
        0.0,
        0.0,
        0.0 if yaw is None else yaw,
        0.0 if yr is None else yr,
    )
    return mask


def main() -> None:
    name = sys.argv[1]
    out = Path(sys.argv[2]) if len(sys.argv) > 2 else Path("out/px4_identify")
    out.mkdir(parents=True, exist_ok=True)
    dur, f, steps_at = profile(name)
    work = out / f"run-{name}"
    px4 = bench.Px4(work)
    sp_log: list[tuple] = []
    try:
        link = RecLink(px4)
        link.wait(lambda: link.mode >= 0, 30.0, "no heartbeat")
        for mid, hz in ((32, 50.0), (30, 50.0), (85, 20.0), (115, 50.0)):
            mav.request_message_interval(link.conn, px4.sysid, 1, mid, hz)
        link.wait(lambda: link._ref is not None, 10.0, "no LOCAL_POSITION_NED")
        read_params(link)
        print("params", json.dumps(link.params), flush=True)
        link.takeoff(10.0)
        for mid, hz in ((32, 50.0), (30, 50.0), (85, 20.0), (115, 50.0)):
            mav.request_message_interval(link.conn, px4.sysid, 1, mid, hz)
        offb = mav.mode_number(mav.Autopilot.PX4, mav.Frame.COPTER, mav.Mode.OFFBOARD)
        # stream zero velocity 1.5 s, then switch while streaming
        t0 = time.monotonic()
        sent_mode = False
        nxt = time.monotonic()
        while link.mode != offb:
            if time.monotonic() - t0 > 20.0:
                raise TimeoutError("no OFFBOARD")
            link.pump()
            if time.monotonic() >= nxt:
                _, _, _, yaw0, yr0 = f(0.0)
                send_sp(link, 0.0, 0.0, 0.0, yaw0, yr0)
                nxt += 0.05
            if time.monotonic() - t0 > 1.5 and not sent_mode:
                mav.send_set_mode(link.conn, px4.sysid, 1, mav.Autopilot.PX4, offb)
                sent_mode = True
            if sent_mode and time.monotonic() - t0 > 4.0 and link.mode != offb:
                mav.send_set_mode(link.conn, px4.sysid, 1, mav.Autopilot.PX4, offb)
                t0 += 2.0
            time.sleep(0.005)
        start = link.now()
        print("offboard at", start, flush=True)
        nxt = time.monotonic()
        while (t := link.now() - start) < dur:
            link.pump()
            if time.monotonic() >= nxt:
                vn, ve, vd, yaw, yr = f(t)
                mask = send_sp(link, vn, ve, vd, yaw, yr)
                sp_log.append(
                    (
                        link.now(),
                        vn,
                        ve,
                        vd,
                        math.nan if yaw is None else yaw,
                        math.nan if yr is None else yr,
                        mask,
                        time.monotonic(),
                    )
                )
                nxt += 0.05
                if nxt < time.monotonic():
                    nxt = time.monotonic() + 0.05
            if link.mode != offb:
                print("left OFFBOARD", link.mode, t, flush=True)
                break
            time.sleep(0.005)
        # hold position via AUTO.LOITER, keep streaming until it is active
        hold = mav.mode_number(mav.Autopilot.PX4, mav.Frame.COPTER, mav.Mode.HOLD)
        end = time.monotonic() + 5.0
        while time.monotonic() < end and link.mode != hold:
            send_sp(link, 0.0, 0.0, 0.0, None, None)
            mav.send_set_mode(link.conn, px4.sysid, 1, mav.Autopilot.PX4, hold)
            for _ in range(10):
                link.pump()
                time.sleep(0.01)
    finally:
        px4.close()
    np.savez(
        out / f"{name}.npz",
        lpos=np.array(link.lpos),
        att=np.array(link.att),
        ptgt=np.array(link.ptgt),
        gt=np.array(link.gt),
        sp=np.array(sp_log),
        start=start,
        steps_at=np.nan if steps_at is None else steps_at,
    )
    (out / f"{name}.json").write_text(
        json.dumps(
            {"params": link.params, "texts": link.texts, "start": start, "dur": dur}, indent=1
        )
    )
    print(
        "saved",
        out / f"{name}.npz",
        len(link.lpos),
        len(link.att),
        len(link.ptgt),
        len(link.gt),
        len(sp_log),
        flush=True,
    )


if __name__ == "__main__":
    main()
