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
    """The paper's law exactly (shared design page steps 1-9), with ``Gains.paper()``."""
    SLOT = "slot"
    """The default: the paper's law plus slot-velocity feed-forward, look-ahead
    along the slot's path, gains from the vehicle, acceleration feed-forward,
    cross-track integral action and the safety layer (docs/guidance-law.md)."""


class Feedforward(StrEnum):
    """Which velocity the speed law feeds forward as v_E (step 6)."""

    LEADER = "leader"
    """v_E = v_l, as in the paper."""
    EQUILIBRIUM = "equilibrium"
    """v_E = v_l + d𝐃/dt, estimated by the stateful follower."""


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
        object.__setattr__(
            self, "distance", _checks.at_least("Formation.distance", self.distance, 0.0)
        )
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
        object.__setattr__(self, "k0", _checks.at_least("Gains.k0", self.k0, 0.0))
        object.__setattr__(self, "kl", _checks.at_least("Gains.kl", self.kl, 0.0))
        object.__setattr__(self, "kp", _checks.between("Gains.kp", self.kp, 0.0, 1.0))
        object.__setattr__(self, "ks", _checks.at_least("Gains.ks", self.ks, 0.0, strict=True))

    @classmethod
    def paper(cls) -> Gains:
        """k_0 = 50 m, k_l = 20 m, k_p = 1, k_s = 20 m: the paper's Fig. 5 and Fig. 6 gains."""
        return cls(k0=50.0, kl=20.0, kp=1.0, ks=20.0)

    @classmethod
    def for_vehicle(cls, response: VehicleResponse, cruise_speed: float | None = None) -> Gains:
        """Gains scaled to the vehicle's response (docs/guidance-law.md, gains from the vehicle).

        With the closed-loop time scale T = 4·(τ + τ_d) (τ the velocity loop's time
        constant, τ_d the set-point delay), cruise speed U and top speed u_max:
        k_0 = k_l = U·T/2, k_p = 1, k_s = u_max·T.
        """
        u = response.max_speed / 2.0 if cruise_speed is None else float(cruise_speed)
        u = _checks.at_least("cruise_speed", u, 0.0, strict=True)
        t_scale = 4.0 * (response.time_constant + response.command_delay)
        half = 0.5 * u * t_scale
        return cls(k0=half, kl=half, kp=1.0, ks=response.max_speed * t_scale)


@dataclass(frozen=True)
class VehicleResponse:
    """How a vehicle answers a velocity set-point, from which gains are derived.

    Attributes:
        time_constant: τ [s], > 0: dominant time constant of the velocity loop
            (first-order fit of the response to a speed or course step).
        command_delay: τ_d [s], ≥ 0: transport delay of the set-point.
        max_speed: u_max [m/s], > 0: the fastest steady speed.
    """

    time_constant: float
    command_delay: float
    max_speed: float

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


@dataclass(frozen=True)
class Limits:
    """Follower speed limits [m/s]: 0 ≤ u_min ≤ u_max, u_max > 0."""

    u_max: float
    u_min: float = 0.0

    def __post_init__(self) -> None:
        u_max = _checks.at_least("Limits.u_max", self.u_max, 0.0, strict=True)
        u_min = _checks.at_least("Limits.u_min", self.u_min, 0.0)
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
            object.__setattr__(
                self,
                "radius",
                _checks.at_least("Repulsion.radius", self.radius, 0.0, strict=True),
            )
