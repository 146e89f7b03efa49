"""Helpers shared by the baseline controllers (flexfollow.baselines).

Everything here works on Python floats and tuples (a baseline's update costs
a few µs, like the paper's follower), NED frame, SI units.

* :class:`LeaderTrack`: keeps the newest valid leader report, counts what it
  did with every report, and projects it to the control time
  (``p* = p + v τ``).
* :func:`formation_body_offset`, :func:`formation_offset`: the slot offset 𝐃
  from a :class:`~flexfollow.Formation` and the leader's horizontal
  direction, the same convention as :func:`flexfollow.geometry.formation_vector`
  in the ``course`` frame (0 ahead, 90 starboard, 180 astern, 270 port;
  elevation positive up, so 𝐃_z = −D sinΦ).
* :func:`clip_speed`: scale ν so that |ν| ≤ u_max.
* :class:`BaselineController`: the update skeleton every baseline here shares
  (argument checks, report handling, tracking / predicting / lost status,
  ν = 0 while lost, the final finite-and-limited check). Subclasses supply
  :meth:`BaselineController._velocity`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple, TypeVar

import numpy as np

from flexfollow import _checks, defaults
from flexfollow.angles import wrap_pi
from flexfollow.controller import LeaderInput
from flexfollow.estimation import MeasurementVerdict
from flexfollow.geometry import EPS
from flexfollow.guidance import DEFAULT_STOPPED_SPEED
from flexfollow.parameters import Formation, Limits
from flexfollow.state import Command, FollowerStatus, LeaderMeasurement, VehicleState

Vec3 = tuple[float, float, float]
ZERO: Vec3 = (0.0, 0.0, 0.0)
TWO_PI = 2.0 * math.pi

DEFAULT_TIMEOUT = defaults.TIMEOUT
"""[s] without leader data after which a baseline calls the leader lost
(:data:`flexfollow.defaults.TIMEOUT`)."""
DEFAULT_STALE_AFTER = defaults.STALE_AFTER
"""[s] after which the status reads ``predicting`` (:data:`flexfollow.defaults.STALE_AFTER`)."""

TimeCorrection = Callable[[float, float], float]
"""``(stamp, receipt_time) -> time of validity`` used for projection (jitter correction)."""


# -- formation geometry --------------------------------------------------------------


def formation_body_offset(formation: Formation) -> Vec3:
    """𝐃 in the leader's course frame: (forward, starboard, down) [m].

    ``(D cosΦ cosΨ, D cosΦ sinΨ, −D sinΦ)``. These are also ArduPilot's
    FOLL_OFS_X / FOLL_OFS_Y / FOLL_OFS_Z for FOLL_OFS_TYPE 1.
    """
    d, psi, phi = formation.distance, formation.bearing, formation.elevation
    cp = math.cos(phi)
    return (d * cp * math.cos(psi), d * cp * math.sin(psi), -d * math.sin(phi))


def rotate_body(body: Vec3, direction: float) -> Vec3:
    """A (forward, starboard, down) vector rotated into NED for leader direction ψ [rad]."""
    f, s, d = body
    c, sn = math.cos(direction), math.sin(direction)
    return (f * c - s * sn, f * sn + s * c, d)


def formation_offset(formation: Formation, course: float) -> Vec3:
    """𝐃 in NED for a leader whose horizontal course is ``course`` [rad, clockwise from north].

    Equal to ``flexfollow.geometry.formation_vector`` with the ``course``
    leader frame of a leader moving along ``course`` (a climbing leader does
    not tilt the slot; there is no velocity-frame variant here).
    """
    return rotate_body(formation_body_offset(formation), course)


def clip_speed(nu: Sequence[float], u_max: float) -> Vec3:
    """ν scaled down so that |ν| ≤ u_max (direction kept); math.hypot, so no overflow."""
    x, y, z = nu
    norm = math.hypot(x, y, z)
    if norm > u_max:
        k = u_max / norm
        return (x * k, y * k, z * k)
    return (x, y, z)


def all_finite(*values: float) -> bool:
    return all(map(math.isfinite, values))


# -- leader reports ------------------------------------------------------------------


class Projected(NamedTuple):
    """The newest valid report projected to a control time.

    Attributes:
        position: p* = p_m + v_m τ [m] (NED).
        velocity: v_m [m/s]: reported, or estimated from positions.
        direction: ψ_m [rad], the leader's direction at the report (not
            extrapolated): see :class:`LeaderTrack`.
        direction_rate: ψ̇ [rad/s] from the last two reports (0 when unknown).
        age: τ = t − (time of validity) [s].
    """

    position: Vec3
    velocity: Vec3
    direction: float
    direction_rate: float
    age: float


class LeaderTrack:
    """The newest valid leader report, what the baselines' upstreams keep.

    Rules, applied to each report in arrival order:

    * a report with a non-finite number (or a non-positive std) is refused
      (``non_finite``);
    * one stamped more than ``timeout`` ahead of the control time is corrupt
      (``outlier``: it would otherwise make every genuine report look old);
    * one older than the newest kept report is ignored (``out_of_order``),
      one with the same stamp too (``duplicate``);
    * otherwise it replaces the kept report (``accepted``, or ``initialised``
      for the first one and after a gap longer than ``timeout``).

    No gating: a report far from the last one is believed, as the upstream
    follow modes do.

    Velocity: the reported one; for a position-only report, the finite
    difference to the previous kept report, smoothed by a first-order filter
    with time constant ``velocity_time_constant`` (0: raw difference); zero
    at the first position-only report.

    Direction ψ_m (the axis the formation offset turns with): with
    ``prefer_heading`` the reported heading whenever there is one (ArduPilot
    rotates its offset by the lead's heading); otherwise the course of the
    velocity when its horizontal speed is at least ``stopped_speed``, else
    the reported heading, else the last direction, else north (the paper
    follower's rules). Its rate is the wrapped difference of the last two
    reports' directions over their stamp difference, 0 when either was held.

    Args:
        timeout: [s], > 0.
        prefer_heading: see above.
        stopped_speed: [m/s], > 0.
        velocity_time_constant: [s], ≥ 0.
        where: name used in error messages.
    """

    def __init__(
        self,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        prefer_heading: bool = False,
        stopped_speed: float = DEFAULT_STOPPED_SPEED,
        velocity_time_constant: float = 1.0,
        where: str = "LeaderTrack",
    ) -> None:
        self.where = where
        self.timeout = _checks.at_least(f"{where}.timeout", timeout, 0.0, strict=True)
        self.prefer_heading = bool(prefer_heading)
        self.stopped_speed = _checks.at_least(
            f"{where}.stopped_speed", stopped_speed, 0.0, strict=True
        )
        self.velocity_time_constant = _checks.at_least(
            f"{where}.velocity_time_constant", velocity_time_constant, 0.0
        )
        self._counts: Counter[MeasurementVerdict] = Counter()
        self.reset()

    def reset(self) -> None:
        """Forget the leader (counters are kept)."""
        self._stamp: float | None = None
        self._valid_at = 0.0
        self._p: Vec3 = ZERO
        self._v: Vec3 = ZERO
        self._dir = 0.0
        self._dir_fresh = False
        self._rate = 0.0

    @property
    def counts(self) -> Mapping[MeasurementVerdict, int]:
        """How many reports got each verdict since construction."""
        return {v: self._counts.get(v, 0) for v in MeasurementVerdict}

    @property
    def stamp(self) -> float | None:
        """Stamp of the kept report, or None."""
        return self._stamp

    def age(self, t: float) -> float | None:
        """t − time of validity of the kept report [s], or None before the first."""
        return None if self._stamp is None else t - self._valid_at

    def receive(self, t: float, leader: LeaderInput, correct: TimeCorrection | None = None) -> None:
        """Take every report that arrived by control time ``t`` (None, one, or a batch).

        ``correct(stamp, t)`` turns an accepted report's stamp into the time of
        validity used by :meth:`project` and :meth:`age` (ArduPilot's jitter
        correction); ordering always uses the stamps themselves.
        """
        if leader is None:
            return
        if isinstance(leader, LeaderMeasurement):
            self._counts[self.add(leader, t, correct)] += 1
            return
        for i, m in enumerate(leader):
            if not isinstance(m, LeaderMeasurement):
                raise TypeError(
                    f"{self.where}.update: leader[{i}] must be a LeaderMeasurement, got {m!r}"
                )
            self._counts[self.add(m, t, correct)] += 1

    def add(
        self, m: LeaderMeasurement, t: float, correct: TimeCorrection | None = None
    ) -> MeasurementVerdict:
        """Apply the rules to one report received at control time ``t`` (not counted)."""
        values = _report_values(m)
        if values is None:
            return MeasurementVerdict.NON_FINITE
        stamp, p, v_rep, heading = values
        if stamp > t + self.timeout:
            return MeasurementVerdict.OUTLIER
        prev = self._stamp
        if prev is not None:
            if stamp < prev:
                return MeasurementVerdict.OUT_OF_ORDER
            if stamp == prev:
                return MeasurementVerdict.DUPLICATE
        restart = prev is None or stamp - prev > self.timeout
        dt = 0.0 if prev is None else stamp - prev
        if v_rep is not None:
            v = v_rep
        elif restart:
            v = ZERO
        else:
            a = dt / (self.velocity_time_constant + dt)
            (px, py, pz), (qx, qy, qz), (ux, uy, uz) = p, self._p, self._v
            v = (
                ux + a * ((px - qx) / dt - ux),
                uy + a * ((py - qy) / dt - uy),
                uz + a * ((pz - qz) / dt - uz),
            )
            if not all_finite(*v):
                return MeasurementVerdict.NON_FINITE
        # direction
        direction: float | None = None
        if self.prefer_heading and heading is not None:
            direction = heading
        elif math.hypot(v[0], v[1]) >= self.stopped_speed:
            direction = math.atan2(v[1], v[0])
        elif heading is not None:
            direction = heading
        if direction is not None and self._dir_fresh and not restart:
            rate = wrap_pi(direction - self._dir) / dt
            self._rate = rate if math.isfinite(rate) else 0.0
        else:
            self._rate = 0.0
        if direction is not None:
            self._dir = direction
            self._dir_fresh = True
        else:
            self._dir_fresh = False
        valid_at = stamp if correct is None else correct(stamp, t)
        self._stamp, self._valid_at, self._p, self._v = stamp, valid_at, p, v
        return MeasurementVerdict.INITIALISED if restart else MeasurementVerdict.ACCEPTED

    def project(self, t: float) -> Projected | None:
        """The kept report projected to ``t`` (p* = p + v τ), or None.

        None also when the projection overflows (the report is then
        forgotten). No acceleration term: LeaderMeasurement carries none.
        """
        if self._stamp is None:
            return None
        tau = t - self._valid_at
        (px, py, pz), (vx, vy, vz) = self._p, self._v
        pos = (px + vx * tau, py + vy * tau, pz + vz * tau)
        if not all_finite(*pos, tau):
            self.reset()
            return None
        return Projected(pos, self._v, self._dir, self._rate, tau)


def _report_values(m: LeaderMeasurement) -> tuple[float, Vec3, Vec3 | None, float | None] | None:
    """(stamp, position, velocity, heading) as floats, or None if anything is unusable."""
    stamp = m.stamp
    px, py, pz = m.position.tolist()
    if not all_finite(stamp, px, py, pz):
        return None
    vel: Vec3 | None = None
    if m.velocity is not None:
        vx, vy, vz = m.velocity.tolist()
        if not all_finite(vx, vy, vz):
            return None
        vel = (vx, vy, vz)
    for std in (m.position_std, m.velocity_std):
        if std is not None and not (math.isfinite(std) and std > 0.0):
            return None
    heading = m.heading
    if heading is not None:
        heading = float(heading)
        if not math.isfinite(heading):
            return None
    return stamp, (px, py, pz), vel, heading


# -- the shared update skeleton -----------------------------------------------------


class BaselineController:
    """Base of the baselines: configuration, report handling, status, failsafe, limits.

    Mirrors :class:`flexfollow.Follower`'s conventions: ``t`` must be finite and
    non-decreasing; status ``tracking`` while the kept report is younger than
    ``stale_after``, ``predicting`` until ``timeout``, then ``lost`` with ν = 0
    (the ArduPilot / PX4 behaviour); every command is finite (a non-finite
    one is replaced by ν = 0 and counted in ``non_finite_commands``) and
    |ν| ≤ ``limits.u_max`` (scaled down, direction kept). ``planar``
    vehicles ignore every z (ν_z = 0). ``limits.u_min`` is not used: none of
    the re-implemented modes has a minimum follow speed.

    Subclasses implement :meth:`_velocity` (and may override :meth:`_on_lost`,
    :meth:`_time_correction`, :meth:`_formation_changed`).
    """

    where = "BaselineController"

    def __init__(
        self,
        formation: Formation,
        limits: Limits,
        *,
        planar: bool,
        timeout: float,
        stale_after: float,
        prefer_heading: bool,
    ) -> None:
        if not isinstance(limits, Limits):
            raise TypeError(f"{self.where}: limits must be a Limits, got {type(limits).__name__}")
        self.limits = limits
        self.planar = bool(planar)
        self.timeout = _checks.at_least(f"{self.where}.timeout", timeout, 0.0, strict=True)
        self.stale_after = _checks.between(
            f"{self.where}.stale_after", stale_after, 0.0, self.timeout
        )
        self.track = LeaderTrack(
            timeout=self.timeout, prefer_heading=prefer_heading, where=self.where
        )
        self.non_finite_commands = 0
        """How often the final check replaced a non-finite command (should stay 0)."""
        self.target: Vec3 | None = None
        """The point the last command steered for (the slot), NED [m]; None while lost."""
        self.set_formation(formation)
        self.reset()

    # -- configuration ---------------------------------------------------------------
    def set_formation(self, formation: Formation) -> None:
        """Change D, Ψ, Φ (takes effect at the next update)."""
        if not isinstance(formation, Formation):
            raise TypeError(f"formation must be a Formation, got {type(formation).__name__}")
        self.formation = formation
        body = formation_body_offset(formation)
        self._body: Vec3 = (body[0], body[1], 0.0) if self.planar else body
        self._formation_changed()

    def reset(self) -> None:
        """Forget the leader and all memory (counters are kept)."""
        self.track.reset()
        self._last_t: float | None = None
        self._last_course = 0.0
        self.target = None
        self._on_lost()

    @property
    def counts(self) -> Mapping[MeasurementVerdict, int]:
        """What was done with the leader reports (see :class:`LeaderTrack`)."""
        return self.track.counts

    def offset(self, direction: float) -> Vec3:
        """𝐃 in NED for leader direction ψ (z = 0 when planar)."""
        return rotate_body(self._body, direction)

    # -- the controller --------------------------------------------------------------
    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
        """One control step at time ``t`` [s] with the reports that arrived since the last."""
        t = _checks.finite(f"{self.where}.update: t", t)
        if not isinstance(own, VehicleState):
            raise TypeError(f"{self.where}.update: own must be a VehicleState, got {own!r}")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(
                f"{self.where}.update: t must not decrease, got t={t!r} after t={self._last_t!r}"
            )
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        self.track.receive(t, leader, self._time_correction())
        proj = self.track.project(t)
        if proj is None or proj.age > self.timeout:
            self.target = None
            self._on_lost()
            return self._emit(t, ZERO, FollowerStatus.LOST)
        status = (
            FollowerStatus.PREDICTING if proj.age > self.stale_after else FollowerStatus.TRACKING
        )
        x, y, z = own.position.tolist()
        if self.planar:
            (lx, ly, _), (vx, vy, _) = proj.position, proj.velocity
            proj = proj._replace(position=(lx, ly, 0.0), velocity=(vx, vy, 0.0))
            z = 0.0
        nu = self._velocity(t, dt, (x, y, z), proj)
        return self._emit(t, nu, status)

    # -- hooks -----------------------------------------------------------------------
    def _velocity(self, t: float, dt: float, own: Vec3, leader: Projected) -> Vec3:
        """ν for own position ``own`` and the projected leader (not yet limited)."""
        raise NotImplementedError

    def _on_lost(self) -> None:
        """Called while the leader is lost (and on reset): drop internal state."""

    def _time_correction(self) -> TimeCorrection | None:
        return None

    def _formation_changed(self) -> None:
        """Called after set_formation."""

    def _emit(self, t: float, nu: Vec3, status: FollowerStatus) -> Command:
        if self.planar:
            nu = (nu[0], nu[1], 0.0)
        if not all_finite(*nu):  # cannot happen for finite inputs; never pass it on
            self.non_finite_commands += 1
            nu = ZERO
        nu = clip_speed(nu, self.limits.u_max)
        cmd = Command.from_velocity(
            t, np.array(nu), status=status, guidance=None, fallback_course=self._last_course
        )
        if cmd.course >= TWO_PI:  # from_velocity: atan2 of −1e-17 wraps to exactly 2π
            cmd = dataclasses.replace(cmd, course=0.0)
        self._last_course = cmd.course
        return cmd


def unit_or_zero(x: float, y: float, z: float) -> tuple[Vec3, float]:
    """(unit vector, norm); the zero vector when the norm is below 1e-9."""
    n = math.hypot(x, y, z)
    if n < EPS:
        return ZERO, n
    return (x / n, y / n, z / n), n


P = TypeVar("P")


def checked_params(where: str, params: P | None, kind: type[P]) -> P:
    """``params``, or the defaults of ``kind`` when None; anything else is refused."""
    value = kind() if params is None else params
    if not isinstance(value, kind):
        raise TypeError(f"{where}: params must be {kind.__name__}, got {params!r}")
    return value
