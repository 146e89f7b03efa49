"""ArduPilot Follow mode as a baseline: the classic law and the newer shaped estimator.

Describes ArduPilot AP_Follow (libraries/AP_Follow, Copter / Rover
mode_follow) as docs/baselines.md summarises it: the classic law
(Copter up to 4.5, still Rover's in 4.6; here as of Copter 4.5 / Rover 4.5) and
the newer 4.6+ estimator that shapes the target under accel / jerk limits
and feeds the offset point's motion forward. Re-implemented from that
description, in this project's own code; no upstream code is used.

Common to both modes (:class:`ArduPilotFollow`):

* Offset: FOLL_OFS_TYPE 1, rotated by the lead's heading. FOLL_OFS_X/Y/Z
  are derived from the :class:`~flexfollow.Formation`:
  X = D cosΦ cosΨ (forward), Y = D cosΦ sinΨ (right), Z = −D sinΦ (down).
  The heading is the reported one when a report carries it, else the
  course of the lead's velocity (above 0.3 m/s), else the last one.
* Lead state: the newest report, projected ``p* = p_m + v_m τ``. The
  ``+ ½ a_m τ²`` term is omitted: LeaderMeasurement carries no
  acceleration (nor does MAVLink GLOBAL_POSITION_INT). Out-of-order,
  duplicate and NaN reports are ignored and counted (docs/baselines.md does
  not say what upstream does with an older packet; ignoring it is the kind reading).
* Jitter correction (simple version, on by default): the stamp is mapped to
  ``stamp + offset``, offset = the smallest (receipt time − stamp) seen,
  re-taken at the end of every window of 100 reports (so it can also grow),
  and the result is never older than 500 ms before receipt. Receipt time = the control
  time of the update that delivers the report. As upstream, this treats the
  smallest link delay as clock offset, so that part of the latency is *not*
  compensated, and a report later than 500 ms is projected as if 500 ms
  late. ``jitter_correction=False`` projects from the stamps themselves.
* Invalid after FOLL_TIMEOUT (3 s) without data: status ``lost``, ν = 0.
  Lead farther than FOLL_DIST_MAX (100 m; 0 disables) from the follower:
  ν = 0 (upstream does not follow a lead that far; docs/baselines.md names
  only the parameter, the stop is our reading); the status still says what is known.
  A lead faster than the follower is therefore dropped for good once 100 m
  ahead.
* Output: one velocity set-point, |ν| capped at ``Limits.u_max`` (a
  vehicle may cap horizontal and vertical speed separately; one cap here). YAW_BEHAVE is not
  modelled: the interface commands velocity only.

Classic (``mode="classic"``): ``ν = v_lead + FOLL_POS_P · (p_target − p)``,
p_target = p* + R(ψ_m) ofs (heading not extrapolated); Rover's stop rule:
lead slower than 0.03 m/s and target within ``turn_radius`` (horizontal) →
ν = 0 (set ``turn_radius=0`` for Copter, which has no such rule).

Shaped (``mode="shaped"``): a kinematic estimate (p̂, v̂, â) of the lead is
advanced every update and steered towards the projection (p*, v_m) by a
square-root controller under |â| ≤ FOLL_ACCEL_NE and |dâ/dt| ≤ FOLL_JERK_NE
(horizontal; the vertical axis is not shaped: docs/baselines.md gives no
vertical limits). Gains: k_v = JERK/ACCEL for velocity, k_p = k_v/4 for position
(critically damped; the upstream gain choice is not in docs/baselines.md). The
estimate is reset to the projection when they differ by more than
ACCEL·(T/2)², T = FOLL_TIMEOUT (our reading of docs/baselines.md's A(T/2)²). The
heading is shaped the same way towards ψ* = ψ_m + r_m τ under FOLL_ACCEL_H /
FOLL_JERK_H, r_m the heading rate from the last two reports (LeaderMeasurement
carries no yaw rate). Offset point: r = R(ψ̂) ofs, ω = dψ̂/dt,
``v_ofs = v̂ + ω × r``; ``ν = v_ofs + sqrt_controller(p̂ + r − p, FOLL_POS_P,
FOLL_ACCEL_NE)``, which equals v_ofs + FOLL_POS_P·(error) within
ACCEL/P² (250 m by default). a_ofs = â + α × r + ω × (ω × r) is not used: the
interface has no acceleration feed-forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from flexfollow import _checks
from flexfollow.angles import wrap_pi
from flexfollow.baselines.common import (
    DEFAULT_STALE_AFTER,
    DEFAULT_TIMEOUT,
    ZERO,
    BaselineController,
    Projected,
    TimeCorrection,
    Vec3,
    all_finite,
    checked_params,
)
from flexfollow.parameters import Formation, Limits

ROVER_STOP_SPEED = 0.03
"""[m/s] lead speed below which Rover's stop rule applies."""


class ArduPilotMode(StrEnum):
    """Which AP_Follow behaviour :class:`ArduPilotFollow` re-implements."""

    CLASSIC = "classic"
    """v = v_lead + FOLL_POS_P·(p_target − p) (Copter ≤ 4.6, Rover)."""
    SHAPED = "shaped"
    """The 4.6+ estimator: accel/jerk-shaped target, offset-point feed-forward."""


SHAPING_MIN = 1e-6
"""The smallest acceleration or jerk limit of the shaped mode (in the field's unit,
m/s² … deg/s³): below it the shaper's ratios (jerk / accel, a limit in rad/s²)
leave the range of floats (5e-324 deg/s² is 0 rad/s²). ArduPilot's own minima
are far above it."""


@dataclass(frozen=True)
class ArduPilotParams:
    """AP_Follow's parameters (defaults: the upstream defaults, docs/baselines.md).

    Attributes:
        mode: ``"classic"`` or ``"shaped"``.
        pos_p: FOLL_POS_P [1/s], ≥ 0 (0.1).
        dist_max: FOLL_DIST_MAX [m], ≥ 0 (100; 0 disables the check).
        timeout: FOLL_TIMEOUT [s], > 0 (3).
        accel_ne: FOLL_ACCEL_NE [m/s²], ≥ SHAPING_MIN (2.5), shaped mode.
        jerk_ne: FOLL_JERK_NE [m/s³], ≥ SHAPING_MIN (5), shaped mode.
        accel_h_deg: FOLL_ACCEL_H [deg/s²], ≥ SHAPING_MIN (90), shaped mode.
        jerk_h_deg: FOLL_JERK_H [deg/s³], ≥ SHAPING_MIN (360), shaped mode.
        turn_radius: [m], ≥ 0: Rover's stop-rule radius (the vehicle's turn
            radius, a vehicle property rather than a FOLL_ parameter; 1 m
            here; 0 disables the rule, as on Copter). Classic mode.
        offset_feedforward: feed the offset point's rotation forward,
            ``v_ofs = v̂ + ω × r`` (True, as upstream 4.6+); False feeds the
            shaped lead velocity v̂ alone. Shaped mode.
        jitter_correction: map stamps through the jitter correction (True).
        jitter_max_lag: [s], ≥ 0: its lag cap (0.5 s upstream).
        jitter_window: its window [samples], ≥ 1 (100 upstream).
        stale_after: [s] before the status reads ``predicting`` (not
            upstream: status only).
    """

    mode: ArduPilotMode | str = ArduPilotMode.CLASSIC
    pos_p: float = 0.1
    dist_max: float = 100.0
    timeout: float = DEFAULT_TIMEOUT
    accel_ne: float = 2.5
    jerk_ne: float = 5.0
    accel_h_deg: float = 90.0
    jerk_h_deg: float = 360.0
    turn_radius: float = 1.0
    offset_feedforward: bool = True
    jitter_correction: bool = True
    jitter_max_lag: float = 0.5
    jitter_window: int = 100
    stale_after: float = DEFAULT_STALE_AFTER

    def __post_init__(self) -> None:
        w = "ArduPilotParams"
        c = _checks
        object.__setattr__(self, "mode", c.choice(f"{w}.mode", self.mode, ArduPilotMode))
        for name in ("pos_p", "dist_max", "turn_radius", "jitter_max_lag"):
            object.__setattr__(self, name, c.at_least(f"{w}.{name}", getattr(self, name), 0.0))
        object.__setattr__(
            self, "timeout", c.at_least(f"{w}.timeout", self.timeout, 0.0, strict=True)
        )
        for name in ("accel_ne", "jerk_ne", "accel_h_deg", "jerk_h_deg"):
            value = c.at_least(f"{w}.{name}", getattr(self, name), SHAPING_MIN)
            object.__setattr__(self, name, value)
        for flag in ("jitter_correction", "offset_feedforward"):
            if not isinstance(getattr(self, flag), bool):
                raise TypeError(f"{w}.{flag} must be a bool, got {getattr(self, flag)!r}")
        win = c.at_least(f"{w}.jitter_window", self.jitter_window, 1.0)
        if win != int(win):
            raise ValueError(
                f"{w}.jitter_window must be a whole number, got {self.jitter_window!r}"
            )
        object.__setattr__(self, "jitter_window", int(win))
        object.__setattr__(
            self, "stale_after", c.between(f"{w}.stale_after", self.stale_after, 0.0, self.timeout)
        )


def sqrt_controller(error: float, k: float, limit: float, dt: float = 0.0) -> float:
    """Square-root controller: the correction magnitude for an error magnitude ≥ 0.

    Linear, ``k·e``, up to e = limit/k²; beyond, ``√(2·limit·(e − limit/(2k²)))``
    (the rate that can still be removed under the second-order ``limit``);
    continuous at the junction. ``limit ≤ 0``: linear; ``k = 0``: pure
    square root. ``dt > 0`` also caps it at e/dt (no overshoot in one step).
    """
    if limit <= 0.0:
        out = k * error
    elif k <= 0.0:
        out = math.sqrt(2.0 * limit * error)
    else:
        kk = k * k
        linear = limit / kk if kk > 0.0 else math.inf  # k² underflowed: linear throughout
        out = k * error if error <= linear else math.sqrt(2.0 * limit * (error - 0.5 * linear))
    if dt > 0.0:
        out = min(out, error / dt)
    return out


class _JitterCorrection:
    """Stamp → time of validity: stamp + smallest link offset, lag capped (see module docs)."""

    def __init__(self, max_lag: float, window: int) -> None:
        self.max_lag = max_lag
        self.window = window
        self.reset()

    def reset(self) -> None:
        self.offset: float | None = None
        self._window_min = math.inf
        self._samples = 0

    def __call__(self, stamp: float, local: float) -> float:
        diff = local - stamp
        if self.offset is None or diff < self.offset:
            self.offset = diff  # faster than any message before: adopt at once
        self._window_min = min(self._window_min, diff)
        self._samples += 1
        if self._samples >= self.window:  # a new window: let the offset grow again
            self.offset = self._window_min
            self._window_min = math.inf
            self._samples = 0
        return max(stamp + self.offset, local - self.max_lag)


class _Shaper:
    """A kinematic state (p, v, a) in n dims steered to a moving target under accel/jerk limits."""

    def __init__(self, n: int, accel: float, jerk: float, reset_distance: float, angle: bool):
        self.n = n
        self.accel = accel
        self.jerk = jerk
        self.kv = jerk / accel
        self.kp = self.kv / 4.0
        self.reset_distance = reset_distance
        self.angle = angle
        self.active = False
        self.p = [0.0] * n
        self.v = [0.0] * n
        self.a = [0.0] * n

    def start(self, p: list[float], v: list[float]) -> None:
        self.p = [wrap_pi(x) for x in p] if self.angle else list(p)
        self.v, self.a = list(v), [0.0] * self.n
        self.active = True

    def step(self, dt: float, p_t: list[float], v_t: list[float], max_dt: float) -> None:
        if not self.active or dt > max_dt:
            self.start(p_t, v_t)
            return
        if dt <= 0.0:
            return
        n = self.n
        # advance the estimate to the target's time with its acceleration, then correct that
        p = [self.p[i] + dt * (self.v[i] + 0.5 * dt * self.a[i]) for i in range(n)]
        v = [self.v[i] + dt * self.a[i] for i in range(n)]
        ep = [p_t[i] - p[i] for i in range(n)]
        if self.angle:
            p = [wrap_pi(x) if math.isfinite(x) else x for x in p]
            ep = [wrap_pi(e) if math.isfinite(e) else e for e in ep]
        dist = math.hypot(*ep)
        if not dist <= self.reset_distance:  # also NaN / inf
            self.start(p_t, v_t)
            return
        m = sqrt_controller(dist, self.kp, self.accel, dt)
        s = m / dist if dist > 0.0 else 0.0
        ev = [v_t[i] + s * ep[i] - v[i] for i in range(n)]
        nv = math.hypot(*ev)
        ma = min(sqrt_controller(nv, self.kv, self.jerk, dt), self.accel)
        s = ma / nv if nv > 0.0 else 0.0
        da = [s * ev[i] - self.a[i] for i in range(n)]
        nda = math.hypot(*da)
        if nda > self.jerk * dt:
            k = self.jerk * dt / nda
            da = [d * k for d in da]
        a = [self.a[i] + da[i] for i in range(n)]
        if not all_finite(*p, *v, *a):
            self.start(p_t, v_t)
            return
        self.p, self.v, self.a = p, v, a


class ArduPilotFollow(BaselineController):
    """ArduPilot Follow mode (AP_Follow as of Copter 4.5 / Rover 4.5 for ``classic``,
    and the Copter 4.6+ estimator for ``shaped``), as docs/baselines.md describes them.

    See the module documentation for both laws and every simplification.

    Args:
        formation: D, Ψ, Φ → FOLL_OFS_X/Y/Z with FOLL_OFS_TYPE 1.
        limits: u_max, the speed cap (u_min unused).
        params: :class:`ArduPilotParams` (``mode`` picks the law).
        planar: surface vehicle / rover (z ignored, ν_z = 0).

    Attributes (beyond the controller's): ``target`` the offset point of the
    last command; ``out_of_range`` whether FOLL_DIST_MAX stopped it.
    """

    where = "ArduPilotFollow"

    def __init__(
        self,
        formation: Formation,
        limits: Limits,
        params: ArduPilotParams | None = None,
        *,
        planar: bool = False,
    ) -> None:
        params = checked_params(self.where, params, ArduPilotParams)
        self.params = params
        self.mode = ArduPilotMode(params.mode)
        self.out_of_range = False
        self._jitter = _JitterCorrection(params.jitter_max_lag, params.jitter_window)
        reset_ne = params.accel_ne * (0.5 * params.timeout) ** 2
        self._ne = _Shaper(2, params.accel_ne, params.jerk_ne, reset_ne, angle=False)
        self._h = _Shaper(
            1,
            math.radians(params.accel_h_deg),
            math.radians(params.jerk_h_deg),
            math.inf,
            angle=True,
        )
        super().__init__(
            formation,
            limits,
            planar=planar,
            timeout=params.timeout,
            stale_after=params.stale_after,
            prefer_heading=True,
        )

    def reset(self) -> None:
        super().reset()
        self._jitter.reset()

    @property
    def estimate(
        self,
    ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None:
        """Shaped mode: the lead estimate's horizontal (p̂, v̂, â) (N, E), or None."""
        ne = self._ne
        if not ne.active:
            return None
        return (ne.p[0], ne.p[1]), (ne.v[0], ne.v[1]), (ne.a[0], ne.a[1])

    def _time_correction(self) -> TimeCorrection | None:
        return self._jitter if self.params.jitter_correction else None

    def _on_lost(self) -> None:
        self._ne.active = False
        self._h.active = False
        self.out_of_range = False

    def _velocity(self, t: float, dt: float, own: Vec3, leader: Projected) -> Vec3:
        p = self.params
        (lx, ly, lz), (vx, vy, vz) = leader.position, leader.velocity
        if self.mode is ArduPilotMode.CLASSIC:
            dx, dy, dz = self.offset(leader.direction)
            tx, ty, tz = lx + dx, ly + dy, lz + dz
            nu: Vec3 = (
                vx + p.pos_p * (tx - own[0]),
                vy + p.pos_p * (ty - own[1]),
                vz + p.pos_p * (tz - own[2]),
            )
            if (
                math.hypot(vx, vy) < ROVER_STOP_SPEED
                and math.hypot(tx - own[0], ty - own[1]) < p.turn_radius
            ):
                nu = ZERO
        else:
            psi_star = leader.direction + leader.direction_rate * leader.age
            if not math.isfinite(psi_star):
                psi_star = leader.direction
            self._h.step(dt, [psi_star], [leader.direction_rate], self.timeout)
            self._ne.step(dt, [lx, ly], [vx, vy], self.timeout)
            psi, omega = self._h.p[0], self._h.v[0]
            dx, dy, dz = self.offset(psi)
            (ex, ey), (evx, evy) = self._ne.p, self._ne.v
            tx, ty, tz = ex + dx, ey + dy, lz + dz
            if not p.offset_feedforward:
                omega = 0.0
            ox, oy, oz = evx - omega * dy, evy + omega * dx, vz  # v̂ + ω × r, ω about NED down
            errx, erry, errz = tx - own[0], ty - own[1], tz - own[2]
            dist = math.hypot(errx, erry, errz)
            s = sqrt_controller(dist, p.pos_p, p.accel_ne) / dist if dist > 0.0 else 0.0
            nu = (ox + s * errx, oy + s * erry, oz + s * errz)
        self.target = (tx, ty, tz)
        self.out_of_range = (
            p.dist_max > 0.0 and math.hypot(lx - own[0], ly - own[1], lz - own[2]) > p.dist_max
        )
        return ZERO if self.out_of_range else nu
