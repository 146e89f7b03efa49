"""Formation reference, gains, limits and repulsion: the law's parameters.

Small frozen dataclasses, validated on construction, SI units inside
(angles are given in degrees where the field name says ``_deg``, as in the
paper and in scenario files). Symbols follow docs/guidance-law.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from flexfollow import _checks


class FrameKind(StrEnum):
    """Which leader frame the formation vector 𝐃 is expressed in (step 1)."""

    COURSE = "course"
    """Forward axis = horizontal projection of the leader's direction (default)."""
    VELOCITY = "velocity"
    """Forward axis = the leader's 3-D direction of motion (tilts when it climbs)."""


class RepulsionKind(StrEnum):
    """Form of the artificial potential field added to ν (step 8)."""

    PAPER = "paper"
    """Paper eq. 14: ν_oa = −(C/|d|²) d̂ (never vanishes)."""
    BOUNDED = "bounded"
    """ν_oa = −C (1/|d|² − 1/R²) d̂ inside radius R, zero beyond."""


class Profile(StrEnum):
    """Which version of the law a :class:`~flexfollow.Follower` runs."""

    PAPER = "paper"
    """The paper's law exactly (docs/guidance-law.md steps 1-9), with ``Gains.paper()``."""
    SLOT = "slot"
    """The default: the paper's law plus slot-velocity feed-forward, look-ahead
    along the slot's path, gains from the vehicle, acceleration feed-forward,
    cross-track integral action and the safety layer (docs/guidance-law.md)."""


class Feedforward(StrEnum):
    """Which velocity the speed law feeds forward as v_E (step 6)."""

    LEADER = "leader"
    """v_E = v_l, as in the paper."""
    EQUILIBRIUM = "equilibrium"
    """v_E = v_l + d𝐃/dt, estimated by the stateful follower (filtered difference)."""
    SLOT = "slot"
    """v_E = v_l + ω_l × 𝐃 with the leader's turn rate ω_l from the estimator (G9s)."""


class LookAhead(StrEnum):
    """Along which direction the follow-point F lies ahead of E (step 5)."""

    LEADER = "leader"
    """F = E + Δ t̂, the leader's direction of motion (the paper)."""
    SLOT = "slot"
    """F = E + Δ unit(v_E), the slot's own direction of motion (G7s)."""


MIN_LENGTH_GAIN = 1e-3
"""k_s and Repulsion.radius [m] below this are refused: a millimetre is far
below any formation's scale, and the squares of smaller lengths underflow
(k_s = 1e-200 made e/√(e² + k_s²) a 0/0)."""

MAX_LENGTH = 1e7
"""Lengths [m] above this (10 000 km, a quarter of Earth's circumference) are
refused: no formation is that large, and the law's squares must stay finite."""

MAX_SPEED = 1e4
"""Speeds [m/s] above this are refused: far above any vehicle, and the law's
products must stay finite."""


def _length(where: str, value: float, low: float, *, strict: bool = False) -> float:
    out = _checks.at_least(where, value, low, strict=strict)
    if out > MAX_LENGTH:
        raise ValueError(
            f"{where} must be ≤ {MAX_LENGTH:g} m (no formation is larger; the law's squares "
            f"must stay finite), got {value!r}"
        )
    return out


@dataclass(frozen=True)
class Formation:
    """Where the follower should be, relative to the leader (paper eq. 1).

    Attributes:
        distance: D [m], ≥ 0: distance from the leader to the equilibrium E.
        bearing_deg: Ψ [deg], clockwise seen from above from the leader's
            course: 0 ahead, 90 starboard, 180 astern, 270 port.
        elevation_deg: Φ [deg] in [−90, 90], positive *above* the leader.
    """

    distance: float
    bearing_deg: float
    elevation_deg: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance", _length("Formation.distance", self.distance, 0.0))
        object.__setattr__(
            self, "bearing_deg", _checks.finite("Formation.bearing_deg", self.bearing_deg)
        )
        object.__setattr__(
            self,
            "elevation_deg",
            _checks.between("Formation.elevation_deg", self.elevation_deg, -90.0, 90.0),
        )

    @property
    def bearing(self) -> float:
        """Ψ [rad]."""
        return math.radians(self.bearing_deg)

    @property
    def elevation(self) -> float:
        """Φ [rad]."""
        return math.radians(self.elevation_deg)


@dataclass(frozen=True)
class Gains:
    """Look-ahead and closing-speed gains (docs/guidance-law.md steps 4 and 6).

    Attributes:
        k0: k_0 [m], ≥ 0: look-ahead far from E (small → pure-pursuit approach).
        kl: k_l [m], ≥ 0: extra look-ahead near E (and the width of the
            transition, Δ = k_0 + k_l exp(−(|l|/k_l)²)).
        kp: k_p [-] in [0, 1]: closing speed as a fraction of u_max.
        ks: k_s [m], > 0: distance over which the closing speed saturates.
    """

    k0: float
    kl: float
    kp: float
    ks: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "k0", _length("Gains.k0", self.k0, 0.0))
        object.__setattr__(self, "kl", _length("Gains.kl", self.kl, 0.0))
        object.__setattr__(self, "kp", _checks.between("Gains.kp", self.kp, 0.0, 1.0))
        ks = _length("Gains.ks", self.ks, 0.0, strict=True)
        if ks < MIN_LENGTH_GAIN:
            raise ValueError(
                f"Gains.ks must be ≥ {MIN_LENGTH_GAIN:g} m (below a millimetre the closing "
                f"speed is a sign function and k_s² underflows), got {self.ks!r}"
            )
        object.__setattr__(self, "ks", ks)

    @classmethod
    def paper(cls) -> Gains:
        """k_0 = 50 m, k_l = 20 m, k_p = 1, k_s = 20 m: the paper's Fig. 5 and Fig. 6 gains."""
        return cls(k0=50.0, kl=20.0, kp=1.0, ks=20.0)

    @classmethod
    def for_vehicle(
        cls,
        response: VehicleResponse,
        cruise_speed: float | None = None,
        *,
        u_max: float | None = None,
    ) -> Gains:
        """Gains from the vehicle's response (docs/guidance-law.md §8.6, G20).

        Near E the law is two first-order loops (A1): along track with time
        constant K_∥ = k_s/(k_p u_max), across track with K_⊥ = Δ_E/U. Each
        closes around the vehicle's own lag τ and set-point delay τ_d, and is
        given the time constant

            K = 2 τ + 4 τ_d    (phase margin ≥ 60°, delay margin ≥ 3 τ_d),

        with τ = τ_u (speed response) along track and τ = τ_χ (course
        response) across track. So k_p = 1, k_s = u_max K_∥ and
        Δ_E = k_0 + k_l = U K_⊥, split k_0 = k_l = Δ_E/2 (the transition of
        (G5) then spans the look-ahead itself).

        Args:
            response: τ_u, τ_χ, τ_d and the vehicle's top speed.
            cruise_speed: U [m/s], the leader's expected speed (default u_max/2).
            u_max: the follower's speed limit (default ``response.max_speed``).
        """
        top = (
            response.max_speed
            if u_max is None
            else _checks.at_least("u_max", u_max, 0.0, strict=True)
        )
        u = top / 2.0 if cruise_speed is None else float(cruise_speed)
        u = _checks.at_least("cruise_speed", u, 0.0, strict=True)
        k_along = loop_time_constant(response.time_constant, response.command_delay)
        k_across = loop_time_constant(response.course_lag, response.command_delay)
        half = 0.5 * u * k_across
        return cls(k0=half, kl=half, kp=1.0, ks=max(top * k_along, MIN_LENGTH_GAIN))


def loop_time_constant(lag: float, delay: float) -> float:
    """K = 2 τ + 4 τ_d [s]: the time constant given to a loop ẋ = −x/K closed
    around a first-order lag τ and a delay τ_d (docs/guidance-law.md §8).

    For L(s) = e^(−s τ_d) / (K s (τ s + 1)) with τ_d = 0 the crossover is
    ω_c ≈ 0.49/τ and the phase margin 64°. A delay costs ω_c τ_d ≤ 1/4 rad
    (14°) more, since τ_d ≤ K/4 and ω_c ≤ 1/K; the margin stays ≥ 50°.
    """
    return 2.0 * lag + 4.0 * delay


@dataclass(frozen=True)
class VehicleResponse:
    """How a vehicle answers a velocity set-point, from which gains are derived.

    Attributes:
        time_constant: τ_u [s], > 0: time to 63 % of a speed step (first-order
            fit of the speed response behind the vehicle's autopilot).
        command_delay: τ_d [s], ≥ 0: transport delay of the set-point.
        max_speed: u_max [m/s], > 0: the fastest steady speed.
        course_time_constant: τ_χ [s], > 0: time to 63 % of a course step at
            cruise speed; None = ``time_constant`` (a vehicle whose velocity
            vector answers alike in every direction, a multirotor).
        accepts_acceleration: the autopilot adds ``Command.acceleration`` to
            its velocity loop (PX4 OFFBOARD, ArduPilot GUIDED), so only the
            delay needs a lead.
        turn_rate: [rad/s] > 0, the heading-rate limit of a slow turner that
            cannot stop (the AUV), or None for a vehicle that turns within
            seconds; the safety layer's backup check uses it (docs/safety.md).
        turn_radius: [m] > 0, its smallest turning radius at any speed, or None.
        turn_delay: [s] ≥ 0, how long its heading takes to start moving.
        steers_heading: its autopilot turns the *heading* to the set-point's
            direction (not the course over ground), so a current or a sideslip
            sets it off the demanded course: the follower then compensates the
            measured crab angle (G25, docs/guidance-law.md §8.13). False for an
            autopilot that regulates course over ground or velocity (the
            Otter's, a multirotor's).
    """

    time_constant: float
    command_delay: float
    max_speed: float
    course_time_constant: float | None = None
    accepts_acceleration: bool = False
    turn_rate: float | None = None
    turn_radius: float | None = None
    turn_delay: float = 0.0
    steers_heading: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "time_constant",
            _checks.at_least("VehicleResponse.time_constant", self.time_constant, 0.0, strict=True),
        )
        object.__setattr__(
            self,
            "command_delay",
            _checks.at_least("VehicleResponse.command_delay", self.command_delay, 0.0),
        )
        object.__setattr__(
            self,
            "max_speed",
            _checks.at_least("VehicleResponse.max_speed", self.max_speed, 0.0, strict=True),
        )
        if self.course_time_constant is not None:
            object.__setattr__(
                self,
                "course_time_constant",
                _checks.at_least(
                    "VehicleResponse.course_time_constant",
                    self.course_time_constant,
                    0.0,
                    strict=True,
                ),
            )
        if not isinstance(self.accepts_acceleration, bool):
            raise TypeError(
                "VehicleResponse.accepts_acceleration must be a bool, "
                f"got {self.accepts_acceleration!r}"
            )
        if not isinstance(self.steers_heading, bool):
            raise TypeError(
                f"VehicleResponse.steers_heading must be a bool, got {self.steers_heading!r}"
            )
        for name in ("turn_rate", "turn_radius"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(
                    self,
                    name,
                    _checks.at_least(f"VehicleResponse.{name}", value, 0.0, strict=True),
                )
        object.__setattr__(
            self,
            "turn_delay",
            _checks.at_least("VehicleResponse.turn_delay", self.turn_delay, 0.0),
        )

    @property
    def course_lag(self) -> float:
        """τ_χ [s] (``time_constant`` when no course time constant is given)."""
        c = self.course_time_constant
        return self.time_constant if c is None else c

    @property
    def lead_time(self) -> float:
        """T_lead [s] by which the follower turns its set-point ahead in a turn (G17):
        the delay, plus the course lag unless the autopilot takes the acceleration."""
        return self.command_delay + (0.0 if self.accepts_acceleration else self.course_lag)

    @property
    def speed_lead_time(self) -> float:
        """T_lead,u [s] by which the follower leads a change of the leader's speed (G17):
        the delay, plus the speed lag unless the autopilot takes the acceleration."""
        return self.command_delay + (0.0 if self.accepts_acceleration else self.time_constant)


@dataclass(frozen=True)
class IntegralAction:
    """Integral action on the formation error (G16, integral LOS in the spirit of
    Børhaug, Pavlov & Pettersen 2008): steps 5-6 aim at l + c instead of l.

    Attributes:
        time_factor: n [-] ≥ 1: the integrator's time constant is n times the
            loop's (T_i = n K; the loop ẋ = −(x + c)/K, ċ = x/T_i has damping
            ζ = √n / 2: n = 4, the default, is critical damping; n = 2 gives
            ζ = 0.71 and follows correlated sensor noise more).
        along_track: integrate the along-track error too (not only the
            cross-track one, as integral LOS does).
        gate: integrate only while |l| ≤ gate · Δ_E (floor 2 ε_f) [-], > 0.
        limit: |c_⊥| ≤ limit · Δ_E and |c_∥| ≤ limit · k_s [-], > 0
            (anti-windup bound).
    """

    time_factor: float = 4.0
    along_track: bool = True
    gate: float = 0.5
    limit: float = 0.9

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "time_factor",
            _checks.between("IntegralAction.time_factor", self.time_factor, 1.0, 1e6),
        )
        for name in ("gate", "limit"):
            value = _checks.between(f"IntegralAction.{name}", getattr(self, name), 0.0, 1e3)
            if value <= 0.0:
                raise ValueError(f"IntegralAction.{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, value)
        if not isinstance(self.along_track, bool):
            raise TypeError(f"IntegralAction.along_track must be a bool, got {self.along_track!r}")


@dataclass(frozen=True)
class Limits:
    """Follower speed limits [m/s]: 0 ≤ u_min ≤ u_max, u_max > 0."""

    u_max: float
    u_min: float = 0.0

    def __post_init__(self) -> None:
        u_max = _checks.at_least("Limits.u_max", self.u_max, 0.0, strict=True)
        u_min = _checks.at_least("Limits.u_min", self.u_min, 0.0)
        if u_max > MAX_SPEED:
            raise ValueError(
                f"Limits.u_max must be ≤ {MAX_SPEED:g} m/s (far above any vehicle; the law's "
                f"products must stay finite), got {self.u_max!r}"
            )
        if u_min > u_max:
            raise ValueError(
                f"Limits.u_min must be ≤ Limits.u_max, got u_min={self.u_min!r} > "
                f"u_max={self.u_max!r}"
            )
        object.__setattr__(self, "u_max", u_max)
        object.__setattr__(self, "u_min", u_min)


@dataclass(frozen=True)
class Repulsion:
    """Collision-avoidance potential field added to ν (paper eq. 14).

    Attributes:
        strength: C [m³/s], ≥ 0 (the paper's UAV test used C = 200).
        kind: ``"paper"`` (eq. 14) or ``"bounded"`` (vanishes at ``radius``).
        radius: R [m], > 0. Required for ``"bounded"``. For ``"paper"`` it is
            optional: neighbours farther than R are then ignored.
    """

    strength: float
    kind: RepulsionKind = RepulsionKind.PAPER
    radius: float | None = field(default=None)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "strength", _checks.at_least("Repulsion.strength", self.strength, 0.0)
        )
        kind = _checks.choice("Repulsion.kind", self.kind, RepulsionKind)
        object.__setattr__(self, "kind", kind)
        if self.radius is None:
            if kind is RepulsionKind.BOUNDED:
                raise ValueError("Repulsion.radius is required when Repulsion.kind='bounded'")
        else:
            radius = _length("Repulsion.radius", self.radius, 0.0, strict=True)
            if radius < MIN_LENGTH_GAIN:
                raise ValueError(
                    f"Repulsion.radius must be ≥ {MIN_LENGTH_GAIN:g} m (a keep-out below a "
                    f"millimetre is no keep-out, and 1/R² overflows), got {self.radius!r}"
                )
            object.__setattr__(self, "radius", radius)
