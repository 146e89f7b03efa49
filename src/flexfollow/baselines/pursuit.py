"""Two textbook guidance laws aimed at the formation slot: pure pursuit and constant bearing.

Both are described in docs/baselines.md ("Constant-bearing guidance and
pure pursuit", after Breivik & Fossen 2008): with p̃ = follower − slot,

* constant bearing: ``v_d = v_t − U_a,max · p̃ / √(p̃ᵀp̃ + Δ²)``;
* pure pursuit: the same without the target-velocity term,
  ``v_d = κ · unit(−p̃)``.

The slot is E = p_l + 𝐃(ψ_l), 𝐃 from the :class:`~flexfollow.Formation` in
the leader's course frame (as the paper's follower, see
:func:`flexfollow.baselines.common.formation_offset`). Leader reports:
the newest valid one, projected to the control time with its own velocity
(latency compensation); out-of-order, duplicate, NaN and far-future reports
are ignored and counted (:class:`~flexfollow.baselines.common.LeaderTrack`).
No data for ``timeout`` (3 s) → status ``lost`` and ν = 0; the next report
resumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexfollow import _checks
from flexfollow.baselines.common import (
    DEFAULT_STALE_AFTER,
    DEFAULT_TIMEOUT,
    BaselineController,
    Projected,
    Vec3,
    checked_params,
    unit_or_zero,
)
from flexfollow.parameters import Formation, Limits


def _timing(where: str, timeout: float, stale_after: float) -> tuple[float, float]:
    timeout = _checks.at_least(f"{where}.timeout", timeout, 0.0, strict=True)
    return timeout, _checks.between(f"{where}.stale_after", stale_after, 0.0, timeout)


def _flag(where: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"{where} must be a bool, got {value!r}")
    return value


@dataclass(frozen=True)
class PurePursuitParams:
    """Tuning of :class:`PurePursuit`.

    Attributes:
        speed_fraction: κ / u_max in (0, 1]: the pursuit speed κ as a
            fraction of ``Limits.u_max`` (1: full speed, the textbook law).
        approach_time: T [s], ≥ 0: near the slot the speed is
            min(κ, |p̃|/T), so the follower settles on a stopped slot instead
            of overshooting and circling it. Behind a leader moving at v_l
            it trails the slot by v_l·T (no feed-forward: pure pursuit's
            known lag). 0 gives the raw law (κ everywhere).
        timeout: [s] without leader data before ``lost`` (3 s, as
            ArduPilot / PX4).
        stale_after: [s] before the status reads ``predicting``.
    """

    speed_fraction: float = 1.0
    approach_time: float = 2.0
    timeout: float = DEFAULT_TIMEOUT
    stale_after: float = DEFAULT_STALE_AFTER

    def __post_init__(self) -> None:
        w = "PurePursuitParams"
        k = _checks.at_least(f"{w}.speed_fraction", self.speed_fraction, 0.0, strict=True)
        object.__setattr__(self, "speed_fraction", _checks.between(f"{w}.speed_fraction", k, 0, 1))
        object.__setattr__(
            self, "approach_time", _checks.at_least(f"{w}.approach_time", self.approach_time, 0.0)
        )
        timeout, stale = _timing(w, self.timeout, self.stale_after)
        object.__setattr__(self, "timeout", timeout)
        object.__setattr__(self, "stale_after", stale)


class PurePursuit(BaselineController):
    """Pure pursuit of the formation slot: ``ν = min(κ, |p̃|/T) · unit(E − p_f)``.

    The law as docs/baselines.md states it (constant bearing without the
    target-velocity term), plus the slow-down near the slot
    (:class:`PurePursuitParams`). The leader's velocity enters only through
    the slot's projection and its course, never as feed-forward.

    Args:
        formation: D, Ψ, Φ (course frame). limits: u_max (u_min unused).
        params: :class:`PurePursuitParams`.
        planar: surface vehicle (z ignored, ν_z = 0).
    """

    where = "PurePursuit"

    def __init__(
        self,
        formation: Formation,
        limits: Limits,
        params: PurePursuitParams | None = None,
        *,
        planar: bool = False,
    ) -> None:
        params = checked_params(self.where, params, PurePursuitParams)
        self.params = params
        super().__init__(
            formation,
            limits,
            planar=planar,
            timeout=params.timeout,
            stale_after=params.stale_after,
            prefer_heading=False,
        )

    def _velocity(self, t: float, dt: float, own: Vec3, leader: Projected) -> Vec3:
        (lx, ly, lz), (dx, dy, dz) = leader.position, self.offset(leader.direction)
        slot = (lx + dx, ly + dy, lz + dz)
        self.target = slot
        u, dist = unit_or_zero(slot[0] - own[0], slot[1] - own[1], slot[2] - own[2])
        kappa = self.params.speed_fraction * self.limits.u_max
        big_t = self.params.approach_time
        speed = kappa if big_t == 0.0 else min(kappa, dist / big_t)
        return (speed * u[0], speed * u[1], speed * u[2])


@dataclass(frozen=True)
class ConstantBearingParams:
    """Tuning of :class:`ConstantBearing` (Breivik & Fossen 2008 symbols).

    Attributes:
        delta_m: Δ [m], > 0: the distance over which the approach speed
            fades out near the slot (gain U_a,max/Δ there).
        u_a_max: U_a,max [m/s], > 0: the largest approach speed relative to
            the slot; None: ``Limits.u_max``. The sum v_t + approach is then
            scaled to u_max (Breivik & Fossen assume U_a,max + |v_t| fits
            the vehicle; when it does not, the scaling shortens both terms).
        rotation_feedforward: v_t = v_l + ω × 𝐃 (the slot's own velocity
            when the leader turns, ω = the leader's course rate from its
            last two reports) instead of v_t = v_l (the default: the target
            velocity of the law is the leader's).
        timeout, stale_after: as :class:`PurePursuitParams`.
    """

    delta_m: float = 10.0
    u_a_max: float | None = None
    rotation_feedforward: bool = False
    timeout: float = DEFAULT_TIMEOUT
    stale_after: float = DEFAULT_STALE_AFTER

    def __post_init__(self) -> None:
        w = "ConstantBearingParams"
        object.__setattr__(
            self, "delta_m", _checks.at_least(f"{w}.delta_m", self.delta_m, 0.0, strict=True)
        )
        if self.u_a_max is not None:
            object.__setattr__(
                self, "u_a_max", _checks.at_least(f"{w}.u_a_max", self.u_a_max, 0.0, strict=True)
            )
        _flag(f"{w}.rotation_feedforward", self.rotation_feedforward)
        timeout, stale = _timing(w, self.timeout, self.stale_after)
        object.__setattr__(self, "timeout", timeout)
        object.__setattr__(self, "stale_after", stale)


class ConstantBearing(BaselineController):
    """Constant-bearing guidance to the slot: ``ν = v_t − U_a,max p̃ / √(p̃ᵀp̃ + Δ²)``.

    Breivik & Fossen (2008) as docs/baselines.md states it, with
    p̃ = p_f − E, E the formation slot, v_t the leader's velocity (optionally
    plus ω × 𝐃, see :class:`ConstantBearingParams`). Far from the slot the
    follower closes at U_a,max relative to it along the line of sight; near
    it the law is linear with gain U_a,max/Δ, so it settles on the slot of a
    constant-velocity leader without steady lag.

    Args:
        formation: D, Ψ, Φ (course frame). limits: u_max (u_min unused).
        params: :class:`ConstantBearingParams`.
        planar: surface vehicle (z ignored, ν_z = 0).
    """

    where = "ConstantBearing"

    def __init__(
        self,
        formation: Formation,
        limits: Limits,
        params: ConstantBearingParams | None = None,
        *,
        planar: bool = False,
    ) -> None:
        params = checked_params(self.where, params, ConstantBearingParams)
        self.params = params
        super().__init__(
            formation,
            limits,
            planar=planar,
            timeout=params.timeout,
            stale_after=params.stale_after,
            prefer_heading=False,
        )

    @property
    def approach_speed(self) -> float:
        """U_a,max [m/s] in use."""
        u = self.params.u_a_max
        return self.limits.u_max if u is None else u

    def _velocity(self, t: float, dt: float, own: Vec3, leader: Projected) -> Vec3:
        (lx, ly, lz), (dx, dy, dz) = leader.position, self.offset(leader.direction)
        slot = (lx + dx, ly + dy, lz + dz)
        self.target = slot
        ex, ey, ez = own[0] - slot[0], own[1] - slot[1], own[2] - slot[2]
        k = self.approach_speed / math.hypot(ex, ey, ez, self.params.delta_m)
        vx, vy, vz = leader.velocity
        if self.params.rotation_feedforward:
            w = leader.direction_rate  # ω = ψ̇ about NED down: ω × 𝐃 = ψ̇ (−D_y, D_x, 0)
            vx, vy = vx - w * dy, vy + w * dx
        return (vx - k * ex, vy - k * ey, vz - k * ez)
