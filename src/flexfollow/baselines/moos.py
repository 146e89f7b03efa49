"""Baseline 5: MOOS-IvP BHV_Trail, re-implemented behind flexfollow's controller interface.

Describes the trail behaviour of **MOOS-IvP release 24.8**
(``ivp/src/lib_behaviors-marine/BHV_Trail.cpp``), re-implemented from the
description in docs/baselines.md (no upstream code). Compass
angles there (clockwise from north, x east, y north) are NED headings
here (x north, y east). One :meth:`MoosTrail.update` call

1. keeps the newest valid contact report (MOOS keeps one record per
   contact; :class:`~flexfollow.baselines.common.LeaderTrack` rules: NaN,
   out-of-order, duplicate and far-future reports are ignored and counted);
   the contact heading is the reported heading, else the course of the
   reported (or position-differenced) velocity; its speed is the horizontal
   speed of that velocity;
2. **extrapolates** the contact along its heading (:func:`extrapolate_contact`):
   full speed for 15 s after the report, then a speed decaying linearly to
   0 at 30 s, after which the contact stays where it got;
3. places the **trail point** (:func:`trail_point`): θ = cnh + trail_angle,
   ``north = cny + R cosθ``, ``east = cnx + R sinθ`` (MOOS's
   ``x = cnx + R sinθ, y = cny + R cosθ`` in NED);
4. picks heading χ and speed u by the region of the range d from ownship
   to the trail point (:class:`TrailRegion`):

   * d > nm_radius, **closing**: BHV_Trail hands the IvP solver a
     cut-range/CPA objective over (heading, speed) that rewards closing on
     the *moving* trail point within a 60 s horizon. Reduced here to the
     decision that objective's maximum makes (:func:`closing_heading`):
     the time-optimal intercept course of the moving point at full speed
     u_max when the point can be reached within the horizon (range 0 is the
     best any (χ, u) can do, and full speed gets there soonest); otherwise
     full speed toward where the point will be at the end of the horizon
     (the heading that minimises the range left at 60 s). The two agree on
     the boundary, so the choice is continuous.
   * radius < d ≤ nm_radius, **near**: head for the point nm_radius ahead
     of the trail point along the contact heading, at
     ``u = v_c (1 − 0.5 · ahead_by / nm_radius)`` clamped to [0, u_max],
     ahead_by = ownship's along-heading offset past the trail point.
   * d ≤ radius, **shadow**: the contact's heading and speed (u clamped
     to [0, u_max]).

5. outputs ``ν = u [cos χ, sin χ, ν_z]``: the heading demand is read as a
   course (a velocity interface has no heading). Planar vehicles: ν_z = 0.
   3-D vehicles (BHV_Trail is a 2-D behaviour): ν_z = k_z (z_slot − z),
   z_slot = z_contact − D sinΦ, z_contact projected with the contact's
   vertical velocity, k_z = ``depth_gain`` (0.5 1/s, not upstream). |ν| is
   then scaled to ≤ u_max, so a depth correction at full speed shortens
   the horizontal part.

Formation → BHV_Trail (:meth:`MoosTrailParams.with_formation`):
trail_range = D cosΦ (= D for the planar formations a marine behaviour
uses; with Φ ≠ 0 the depth offset above makes the slot the paper's
equilibrium E), trail_angle = Ψ (relative to the contact heading, the
default ``trail_angle_type``). u_min is not used.

Lost leader (decision): the benchmark's rule holds, no report for
``timeout`` (3 s) → status ``lost``, ν = 0, and the next report resumes.
MOOS itself keeps trailing the extrapolated contact; a ``timeout`` above
30 s reproduces that: after the decay the contact is frozen, so the
follower closes to within nm_radius of the frozen trail point and stops
there (near and shadow speeds scale with the contact speed, now 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from flexfollow import _checks
from flexfollow.baselines.common import (
    DEFAULT_STALE_AFTER,
    DEFAULT_TIMEOUT,
    BaselineController,
    LeaderTrack,
    Projected,
    TimeCorrection,
    Vec3,
    checked_params,
)
from flexfollow.estimation import MeasurementVerdict
from flexfollow.parameters import Formation, Limits
from flexfollow.state import LeaderMeasurement

UPSTREAM = "MOOS-IvP release 24.8, ivp/src/lib_behaviors-marine/BHV_Trail.cpp"
"""The upstream version this module describes."""

MAX_REPORT_POSITION = 1e9
"""[m]: reports with a larger coordinate are refused (``non_finite``)."""
MAX_REPORT_VELOCITY = 1e6
"""[m/s]: reports with a larger velocity component are refused (``non_finite``)."""


class TrailRegion(StrEnum):
    """Which of BHV_Trail's three regimes chose the last command."""

    CLOSING = "closing"
    """d > nm_radius: intercept the moving trail point at full speed."""
    NEAR = "near"
    """radius < d ≤ nm_radius: head nm_radius ahead of the trail point, speed by ahead_by."""
    SHADOW = "shadow"
    """d ≤ radius: the contact's heading and speed."""


@dataclass(frozen=True)
class MoosTrailParams:
    """BHV_Trail parameters (upstream names and defaults, MOOS-IvP release 24.8).

    ``trail_range`` and ``trail_angle_deg`` are overwritten from the
    controller's :class:`~flexfollow.Formation` (:meth:`with_formation`);
    :meth:`MoosTrail.from_params` configures from BHV_Trail values instead.

    Attributes:
        trail_range: trail_range [m], ≥ 0: distance of the trail point from
            the contact (50).
        trail_angle_deg: trail_angle [deg]: bearing of the trail point,
            clockwise from the contact's heading, 180 = astern (180); stored
            in [0, 360).
        radius: radius [m], ≥ 0: shadow the contact inside this range of the
            trail point (5).
        nm_radius: nm_radius [m], ≥ radius and > 0: the "nautical mile"
            radius of the near regime (20).
        closing_horizon: [s], > 0: look-ahead of the closing objective (60).
        decay_start, decay_end: [s], 0 ≤ start ≤ end: contact extrapolation
            at full speed until ``decay_start``, speed decaying linearly to 0
            at ``decay_end`` (release 24.8: 15, 30).
        depth_gain: k_z [1/s], ≥ 0: depth P term for 3-D vehicles (0.5; a
            flexfollow addition, BHV_Trail is 2-D).
        timeout: [s], > 0: no report for this long → lost, ν = 0 (3; see the
            module docs for MOOS's own behaviour).
        stale_after: [s] in [0, timeout]: status ``predicting`` after this long.
    """

    trail_range: float = 50.0
    trail_angle_deg: float = 180.0
    radius: float = 5.0
    nm_radius: float = 20.0
    closing_horizon: float = 60.0
    decay_start: float = 15.0
    decay_end: float = 30.0
    depth_gain: float = 0.5
    timeout: float = DEFAULT_TIMEOUT
    stale_after: float = DEFAULT_STALE_AFTER

    def __post_init__(self) -> None:
        w = "MoosTrailParams"
        radius = _checks.at_least(f"{w}.radius", self.radius, 0.0)
        nm = _checks.at_least(f"{w}.nm_radius", self.nm_radius, 0.0, strict=True)
        if nm < radius:
            raise ValueError(
                f"{w}.nm_radius must be ≥ {w}.radius, got nm_radius={self.nm_radius!r} < "
                f"radius={self.radius!r}"
            )
        start = _checks.at_least(f"{w}.decay_start", self.decay_start, 0.0)
        end = _checks.at_least(f"{w}.decay_end", self.decay_end, 0.0)
        if end < start:
            raise ValueError(
                f"{w}.decay_end must be ≥ {w}.decay_start, got decay_end={self.decay_end!r} < "
                f"decay_start={self.decay_start!r}"
            )
        timeout = _checks.at_least(f"{w}.timeout", self.timeout, 0.0, strict=True)
        checked = {
            "trail_range": _checks.at_least(f"{w}.trail_range", self.trail_range, 0.0),
            "trail_angle_deg": _checks.finite(f"{w}.trail_angle_deg", self.trail_angle_deg) % 360.0,
            "radius": radius,
            "nm_radius": nm,
            "closing_horizon": _checks.at_least(
                f"{w}.closing_horizon", self.closing_horizon, 0.0, strict=True
            ),
            "decay_start": start,
            "decay_end": end,
            "depth_gain": _checks.at_least(f"{w}.depth_gain", self.depth_gain, 0.0),
            "timeout": timeout,
            "stale_after": _checks.between(f"{w}.stale_after", self.stale_after, 0.0, timeout),
        }
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    def with_formation(self, formation: Formation) -> MoosTrailParams:
        """These parameters with trail_range = D cosΦ and trail_angle = Ψ from ``formation``."""
        if not isinstance(formation, Formation):
            raise TypeError(f"formation must be a Formation, got {type(formation).__name__}")
        return replace(
            self,
            trail_range=formation.distance * math.cos(formation.elevation),
            trail_angle_deg=formation.bearing_deg,
        )

    def to_formation(self) -> Formation:
        """Formation(trail_range, trail_angle) (Φ = 0: BHV_Trail is planar)."""
        return Formation(self.trail_range, self.trail_angle_deg)


def trail_point(
    contact_position: Vec3, contact_heading: float, trail_range: float, trail_angle_deg: float
) -> Vec3:
    """The trail point in NED: θ = heading + trail_angle, p + R[cosθ, sinθ, 0].

    MOOS writes it in compass form, x_east = cnx + R sinθ, y_north = cny + R cosθ.
    """
    theta = contact_heading + math.radians(trail_angle_deg)
    x, y, z = contact_position
    return (x + trail_range * math.cos(theta), y + trail_range * math.sin(theta), z)


def extrapolate_contact(
    age: float, speed: float, decay_start: float, decay_end: float
) -> tuple[float, float]:
    """(distance travelled [m], current speed [m/s]) ``age`` seconds after a report.

    Full ``speed`` until ``decay_start``, then a speed falling linearly to 0
    at ``decay_end``; nothing after. Negative ages (a report stamped slightly
    ahead of the clock) extrapolate backwards at full speed.
    """
    if age <= decay_start:
        return speed * age, speed
    span = decay_end - decay_start
    if age >= decay_end or span <= 0.0:
        return speed * (decay_start + 0.5 * span), 0.0
    f = (age - decay_start) / span
    return speed * (decay_start + (age - decay_start) * (1.0 - 0.5 * f)), speed * (1.0 - f)


def closing_heading(
    rx: float, ry: float, vx: float, vy: float, speed: float, horizon: float
) -> tuple[float, float | None]:
    """BHV_Trail's closing decision, reduced: (heading [rad], intercept time [s] or None).

    ``(rx, ry)``: trail point − ownship [m]; ``(vx, vy)``: the trail point's
    velocity [m/s]; ``speed``: ownship's speed [m/s]. The intercept time is
    the smallest τ > 0 with |r + vτ| = speed·τ; if it exists and is within
    ``horizon``, the heading is that of (r + vτ)/τ, otherwise that of
    r + v·horizon (None is returned for the time). Computed with r scaled
    to unit length, so far-away points do not overflow.
    """
    dist = math.hypot(rx, ry)
    if not dist > 0.0:
        return math.atan2(vy, vx), 0.0
    ux, uy = rx / dist, ry / dist
    a = vx * vx + vy * vy - speed * speed
    b = 2.0 * (ux * vx + uy * vy)
    s: float | None = None  # s = τ / dist solves a s² + b s + 1 = 0
    if abs(a) <= 1e-12 * (vx * vx + vy * vy + speed * speed):
        if b < 0.0:
            s = -1.0 / b
    else:
        disc = b * b - 4.0 * a
        if disc >= 0.0:
            q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
            positive = [x for x in (q / a, 1.0 / q) if x > 0.0]  # q ≠ 0 since a ≠ 0
            if positive:
                s = min(positive)
    if s is not None and s * dist <= horizon:
        return math.atan2(uy + vy * s, ux + vx * s), s * dist
    return math.atan2(uy + vy * horizon / dist, ux + vx * horizon / dist), None


class _ContactTrack(LeaderTrack):
    """LeaderTrack that also keeps the newest report's own horizontal position."""

    def reset(self) -> None:
        super().reset()
        self.report_position: tuple[float, float] = (0.0, 0.0)

    def add(
        self, m: LeaderMeasurement, t: float, correct: TimeCorrection | None = None
    ) -> MeasurementVerdict:
        x, y, z = m.position.tolist()
        big = MAX_REPORT_POSITION
        if abs(x) > big or abs(y) > big or abs(z) > big:
            return MeasurementVerdict.NON_FINITE
        if m.velocity is not None:
            u, v, w = m.velocity.tolist()
            big = MAX_REPORT_VELOCITY
            if abs(u) > big or abs(v) > big or abs(w) > big:
                return MeasurementVerdict.NON_FINITE
        verdict = super().add(m, t, correct)
        if verdict is MeasurementVerdict.INITIALISED or verdict is MeasurementVerdict.ACCEPTED:
            self.report_position = (x, y)
        return verdict


class MoosTrail(BaselineController):
    """MOOS-IvP BHV_Trail (release 24.8) as a flexfollow controller.

    See the module docs for the behaviour, the closing-regime reduction and
    the lost-leader decision. Interface as every baseline:
    ``update(t, own, leader) -> Command``, ``formation``, ``limits``,
    ``planar``, :meth:`set_formation`, ``counts``, ``non_finite_commands``,
    ``target`` (the trail point, at the slot depth). Internals: ``region``,
    ``contact_position`` (extrapolated), ``contact_heading``,
    ``contact_speed`` (extrapolated), ``intercept_time``.

    Args:
        formation: D, Ψ, Φ; trail_range = D cosΦ, trail_angle = Ψ, depth
            offset D sinΦ above the contact (3-D vehicles).
        limits: u_max: closing speed and the cap of every speed (u_min unused).
        params: :class:`MoosTrailParams` (its trail_range / trail_angle are
            replaced from ``formation``).
        planar: surface vehicle: z ignored, ν_z = 0.
    """

    where = "MoosTrail"

    def __init__(
        self,
        formation: Formation,
        limits: Limits,
        params: MoosTrailParams | None = None,
        *,
        planar: bool = False,
    ) -> None:
        params = checked_params(self.where, params, MoosTrailParams)
        self.params = params
        self._depth_offset = 0.0
        self.region: TrailRegion | None = None
        self.contact_position: Vec3 | None = None
        self.contact_heading = 0.0
        self.contact_speed = 0.0
        self.intercept_time: float | None = None
        super().__init__(
            formation,
            limits,
            planar=planar,
            timeout=params.timeout,
            stale_after=params.stale_after,
            prefer_heading=True,
        )
        self._contact = _ContactTrack(timeout=self.timeout, prefer_heading=True, where=self.where)
        self.track = self._contact

    @classmethod
    def from_params(
        cls, params: MoosTrailParams, limits: Limits, *, planar: bool = False
    ) -> MoosTrail:
        """Configure from BHV_Trail values: the formation is ``params.to_formation()``."""
        if not isinstance(params, MoosTrailParams):
            raise TypeError(f"MoosTrail: params must be MoosTrailParams, got {params!r}")
        return cls(params.to_formation(), limits, params, planar=planar)

    # -- hooks -------------------------------------------------------------------------
    def _formation_changed(self) -> None:
        self.params = self.params.with_formation(self.formation)
        self._depth_offset = -self.formation.distance * math.sin(self.formation.elevation)

    def _on_lost(self) -> None:
        self.region = None
        self.contact_position = None
        self.intercept_time = None

    def _velocity(self, t: float, dt: float, own: Vec3, leader: Projected) -> Vec3:
        prm = self.params
        vx, vy, _ = leader.velocity
        heading = leader.direction
        dist, v_c = extrapolate_contact(
            leader.age, math.hypot(vx, vy), prm.decay_start, prm.decay_end
        )
        ch, sh = math.cos(heading), math.sin(heading)
        px, py = self._contact.report_position
        cz = leader.position[2]  # 0 when planar
        contact = (px + dist * ch, py + dist * sh, cz)
        self.contact_position, self.contact_heading, self.contact_speed = contact, heading, v_c
        tx, ty, _ = trail_point(contact, heading, prm.trail_range, prm.trail_angle_deg)
        tz = 0.0 if self.planar else cz + self._depth_offset
        self.target = (tx, ty, tz)
        x, y, z = own
        rx, ry = tx - x, ty - y
        d = math.hypot(rx, ry)
        u_max = self.limits.u_max
        self.intercept_time = None
        if d > prm.nm_radius:
            self.region = TrailRegion.CLOSING
            chi, self.intercept_time = closing_heading(
                rx, ry, v_c * ch, v_c * sh, u_max, prm.closing_horizon
            )
            speed = u_max
        elif d > prm.radius:
            self.region = TrailRegion.NEAR
            nm = prm.nm_radius
            chi = math.atan2(ry + nm * sh, rx + nm * ch)
            ahead_by = -(rx * ch + ry * sh)
            speed = min(max(v_c * (1.0 - 0.5 * ahead_by / nm), 0.0), u_max)
        else:
            self.region = TrailRegion.SHADOW
            chi = heading
            speed = min(max(v_c, 0.0), u_max)
        vz = 0.0 if self.planar else prm.depth_gain * (tz - z)
        return (speed * math.cos(chi), speed * math.sin(chi), vz)
