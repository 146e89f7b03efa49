"""The scenario file's schema: frozen pydantic models, ``extra="forbid"`` everywhere.

A scenario file is TOML (docs/scenarios.md is the reference). Units are in
the key names (``_m``, ``_s``, ``_mps``, ``_hz``), angles are degrees, the
world frame is NED. Every number is strict: ``1`` is accepted where a float
is expected, but ``"1"`` and ``true`` are not, and NaN / infinity are refused.

Validation happens in three layers, all reported together by
:mod:`flexfollow.scenario.loading`:

1. the field types and bounds below (pydantic);
2. per-table rules (a model validator per table: exactly one trigger per
   schedule entry, speeds per leg, what a prescribed trajectory may set);
3. cross-references across the file (:meth:`Scenario._cross_check`: unique
   names, known ``leader`` / ``avoid`` / tow ends, follow cycles, leg
   numbers within the leader's route).

Errors of layers 2 and 3 are raised as one pydantic error of type
``flexfollow_problems`` whose context carries ``problems``: a tuple of
(location relative to the table, message), so the loader can name each key.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Self

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from flexfollow.sim.tow import SweepCable

Loc = tuple[str | int, ...]
Problem = tuple[Loc, str]

PROBLEMS_ERROR = "flexfollow_problems"
"""Pydantic error type that carries several located problems in its context."""

RESERVED_VARIANT = "base"
"""The name of the scenario without any variant applied."""


def raise_problems(problems: list[Problem]) -> None:
    """Raise the located problems as one pydantic error (no-op when empty)."""
    if not problems:
        return
    summary = "; ".join(
        f"{'.'.join(str(p) for p in loc) or '(top level)'}: {msg}" for loc, msg in problems
    )
    raise PydanticCustomError(
        PROBLEMS_ERROR, "{summary}", {"summary": summary, "problems": tuple(problems)}
    )


# --------------------------------------------------------------------------
# Field types
# --------------------------------------------------------------------------

Float = Annotated[float, Field(strict=True, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0)]
Fraction = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1.0)]
Elevation = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-90.0, le=90.0)]
Bool = Annotated[bool, Field(strict=True)]
Text = Annotated[str, Field(strict=True)]
Vec3 = Annotated[tuple[Float, ...], Field(min_length=3, max_length=3)]
Vec2or3 = Annotated[tuple[Float, ...], Field(min_length=2, max_length=3)]


def _check_name(value: str) -> str:
    if "." in value or "=" in value:
        raise ValueError(f"a name must not contain '.' or '=' (key paths use them), got {value!r}")
    if value.strip() != value or not value:
        raise ValueError(f"a name must be non-empty without leading/trailing spaces, got {value!r}")
    if value.isdigit():
        raise ValueError(
            f"a name must not be all digits (key paths read those as indices), got {value!r}"
        )
    return value


Name = Annotated[str, Field(strict=True, min_length=1), AfterValidator(_check_name)]
"""A vehicle or variant name: addressable in key paths (no '.', no '=', not all digits)."""


def _one_or_many(value: Any) -> Any:
    """A single speed for every leg is written as a number; store it as a 1-tuple."""
    if isinstance(value, (list, tuple)):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (value,)
    raise ValueError(f"must be a number or an array of numbers (one per leg), got {value!r}")


class _Table(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


# --------------------------------------------------------------------------
# [scenario], [environment]
# --------------------------------------------------------------------------


class ScenarioSection(_Table):
    """``[scenario]``: what the run is and how long it lasts."""

    name: Annotated[str, Field(strict=True, min_length=1)]
    description: Text = ""
    duration_s: Positive
    step_s: Positive = 0.05
    seed: Annotated[int, Field(strict=True, ge=0)] = 0
    start_utc: Text | None = None  # ISO 8601 instant of t = 0 (logs); see docs/outputs.md

    @field_validator("start_utc")
    @classmethod
    def _iso_instant(cls, value: str | None) -> str | None:
        if value is not None:
            from datetime import datetime

            try:
                datetime.fromisoformat(value)
            except ValueError:
                raise ValueError(
                    f"start_utc must be an ISO 8601 instant like 2024-05-01T12:00:00Z, "
                    f"got {value!r}"
                ) from None
        return value


class MetricsConfig(_Table):
    """``[metrics]``: how a run is judged (docs/metrics.md).

    ``window_s`` = [start, end] [s] is the evaluation window of every
    follower's metrics (default: from t = 0 until the leader stops for good);
    ``tolerance_m`` replaces the default formation tolerance max(1 m, 0.05 D).
    """

    window_s: Annotated[tuple[NonNegative, NonNegative], Field()] | None = None
    tolerance_m: Positive | None = None

    @field_validator("window_s")
    @classmethod
    def _ordered(cls, value: tuple[float, float] | None) -> tuple[float, float] | None:
        if value is not None and not value[0] < value[1]:
            raise ValueError(f"window_s must be [start, end] with start < end, got {list(value)}")
        return value


class EnvironmentConfig(_Table):
    """``[environment]``: mean current and wind plus first-order Gauss-Markov parts."""

    current_ned_mps: Vec3 = (0.0, 0.0, 0.0)
    current_walk_std_mps: NonNegative = 0.0
    current_time_constant_s: Positive = 600.0
    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0)
    wind_gust_std_mps: NonNegative = 0.0
    wind_time_constant_s: Positive = 5.0


class NavigationNoiseConfig(_Table):
    """GNSS error on a vehicle's own measured position (``GnssNoise``)."""

    sigma_horizontal_m: NonNegative = 0.0
    sigma_vertical_m: NonNegative = 0.0
    time_constant_s: NonNegative = 0.0


# --------------------------------------------------------------------------
# Leader behaviours
# --------------------------------------------------------------------------


class RouteBehaviour(_Table):
    """``kind = "route"``: LOS guidance along straight legs (``WaypointRoute``)."""

    kind: Literal["route"]
    waypoints_ned_m: Annotated[tuple[Vec2or3, ...], Field(min_length=2)]
    speed_mps: Annotated[tuple[Positive, ...], BeforeValidator(_one_or_many), Field(min_length=1)]
    lookahead_m: Positive = 20.0
    acceptance_radius_m: Positive = 10.0
    loop: Bool = False
    vertical_gain_per_s: Positive = 0.2
    max_vertical_rate_mps: Positive = 0.5

    @property
    def n_legs(self) -> int:
        n = len(self.waypoints_ned_m)
        return n if self.loop else n - 1

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        widths = {len(w) for w in self.waypoints_ned_m}
        if len(widths) > 1:
            problems.append(
                (
                    ("waypoints_ned_m",),
                    "every waypoint must have the same length: all [n, e] or all [n, e, d]",
                )
            )
        n_speeds = len(self.speed_mps)
        if n_speeds not in (1, self.n_legs):
            problems.append(
                (
                    ("speed_mps",),
                    f"must be one number or one per leg ({self.n_legs} legs"
                    f"{', the closing leg of the loop included' if self.loop else ''}), "
                    f"got {n_speeds} values",
                )
            )
        wps = self.waypoints_ned_m
        for i in range(self.n_legs):
            a, b = wps[i], wps[(i + 1) % len(wps)]
            if math.hypot(b[0] - a[0], b[1] - a[1]) < 1e-6:
                problems.append(
                    (
                        ("waypoints_ned_m", (i + 1) % len(wps)),
                        f"must differ horizontally from waypoint {i}",
                    )
                )
        raise_problems(problems)
        return self


class LawnmowerBehaviour(_Table):
    """``kind = "lawnmower"``: a boustrophedon survey (``Lawnmower``)."""

    kind: Literal["lawnmower"]
    origin_ned_m: Vec2or3
    heading_deg: Float = 0.0
    leg_length_m: Positive
    spacing_m: Positive
    legs: Annotated[int, Field(strict=True, ge=1)]
    speed_mps: Positive
    transfer_speed_mps: Positive | None = None
    lookahead_m: Positive = 20.0
    acceptance_radius_m: Positive = 10.0
    side: Literal["starboard", "port"] = "starboard"
    vertical_gain_per_s: Positive = 0.2
    max_vertical_rate_mps: Positive = 0.5

    @property
    def n_legs(self) -> int:
        """Route legs: the survey legs and the transfers between them."""
        return 2 * self.legs - 1


class ScriptOrder(_Table):
    """One entry of a scripted leader: from ``t_s`` on, hold this course and speed."""

    t_s: Float
    course_deg: Float
    speed_mps: NonNegative
    depth_m: Float | None = None


class ScriptedBehaviour(_Table):
    """``kind = "scripted"``: course / speed / depth orders at given times (``Scripted``)."""

    kind: Literal["scripted"]
    orders: Annotated[tuple[ScriptOrder, ...], Field(min_length=1)]
    depth_gain_per_s: Positive = 0.1
    max_vertical_rate_mps: Positive = 0.3

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        for i in range(1, len(self.orders)):
            if self.orders[i].t_s <= self.orders[i - 1].t_s:
                problems.append(
                    (
                        ("orders", i, "t_s"),
                        f"must be after the previous order's t_s = {self.orders[i - 1].t_s:g}, "
                        f"got {self.orders[i].t_s:g}",
                    )
                )
        raise_problems(problems)
        return self


class ConstantVelocityBehaviour(_Table):
    """``kind = "constant_velocity"``: prescribed straight line from ``position_ned_m``."""

    kind: Literal["constant_velocity"]
    velocity_ned_mps: Vec3


class CircleBehaviour(_Table):
    """``kind = "circle"``: prescribed uniform motion on a horizontal circle."""

    kind: Literal["circle"]
    centre_ned_m: Vec3
    radius_m: Positive
    speed_mps: NonNegative
    clockwise: Bool = True
    start_angle_deg: Float = 0.0


class TrackBehaviour(_Table):
    """``kind = "track"``: replay a CSV track (``RecordedTrack.from_csv``)."""

    kind: Literal["track"]
    csv: Annotated[str, Field(strict=True, min_length=1)]
    reference_lat_lon_alt: Vec2or3 | None = None

    @field_validator("csv")
    @classmethod
    def _exists(cls, value: str, info: ValidationInfo) -> str:
        path = resolve_path(value, info.context)
        if not path.is_file():
            raise ValueError(f"no such file: {path}")
        return value

    @field_validator("reference_lat_lon_alt")
    @classmethod
    def _latitude(cls, value: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if value is not None and abs(value[0]) > 90.0:
            raise ValueError(f"latitude must be in [-90, 90], got {value[0]:g}")
        return value


def resolve_path(value: str, context: Any) -> Path:
    """``value`` relative to the scenario file's directory (``context["base_dir"]``)."""
    path = Path(value).expanduser()
    if path.is_absolute():
        return path
    base = context.get("base_dir") if isinstance(context, dict) else None
    return (Path(base) if base is not None else Path.cwd()) / path


Behaviour = Annotated[
    RouteBehaviour
    | LawnmowerBehaviour
    | ScriptedBehaviour
    | ConstantVelocityBehaviour
    | CircleBehaviour
    | TrackBehaviour,
    Field(discriminator="kind"),
]

STEERED_KINDS = frozenset({"route", "lawnmower", "scripted"})
"""Behaviours that steer a vehicle model through its autopilot."""
PRESCRIBED_KINDS = frozenset({"constant_velocity", "circle", "track"})
"""Prescribed trajectories: exact kinematics, no vehicle model."""
ROUTE_KINDS = frozenset({"route", "lawnmower"})
"""Behaviours with legs (``active_leg``), which ``leader_leg`` schedules need."""


# --------------------------------------------------------------------------
# Followers
# --------------------------------------------------------------------------


class GainsConfig(_Table):
    """The law's gains; each defaults to the paper's Fig. 5 / Fig. 6 value."""

    k0_m: NonNegative = 50.0
    kl_m: NonNegative = 20.0
    kp: Fraction = 1.0
    ks_m: Positive = 20.0


class EstimatorTable(_Table):
    """``[vehicles.follow.estimator]``: the leader filter's tuning
    (:class:`flexfollow.estimation.EstimatorConfig`); defaults as there."""

    process_noise_m2ps3: NonNegative = 0.5
    position_std_m: Positive = 1.5
    velocity_std_mps: Positive = 0.3
    gate_sigma: Positive = 5.0
    max_acceleration_mps2: NonNegative = 5.0


class RepulsionConfig(_Table):
    """Collision-avoidance field (paper eq. 14); ``strength`` is C [m³/s]."""

    strength: NonNegative
    kind: Literal["paper", "bounded"] = "paper"
    radius_m: Positive | None = None

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.kind == "bounded" and self.radius_m is None:
            raise_problems([(("radius_m",), 'required when kind = "bounded"')])
        return self


class LinkConfig(_Table):
    """The leader-state link (``LeaderLink``); absent = a perfect report every step."""

    rate_hz: Positive
    latency_s: NonNegative = 0.0
    jitter_s: NonNegative = 0.0
    jitter_kind: Literal["uniform", "half-normal"] = "uniform"
    loss: Fraction = 0.0
    duplicate: Fraction = 0.0
    include_velocity: Bool = True
    include_heading: Bool = True
    velocity_noise_std_mps: NonNegative = 0.0
    gnss_sigma_horizontal_m: NonNegative = 0.0
    gnss_sigma_vertical_m: NonNegative = 0.0
    gnss_time_constant_s: NonNegative = 0.0


class ScheduleEntry(_Table):
    """A formation reference change: one trigger, at least one new value."""

    time_s: NonNegative | None = None
    leader_leg: Annotated[int, Field(strict=True, ge=0)] | None = None
    distance_m: NonNegative | None = None
    bearing_deg: Float | None = None
    elevation_deg: Elevation | None = None

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        if (self.time_s is None) == (self.leader_leg is None):
            problems.append(((), "give exactly one trigger: time_s or leader_leg"))
        if self.distance_m is None and self.bearing_deg is None and self.elevation_deg is None:
            problems.append(
                ((), "changes nothing: give at least one of distance_m, bearing_deg, elevation_deg")
            )
        raise_problems(problems)
        return self


class FollowConfig(_Table):
    """``[vehicles.follow]``: the vehicle follows ``leader`` with ``controller``."""

    leader: Name
    controller: Annotated[str, Field(strict=True, min_length=1)] = "flexfollow"
    distance_m: NonNegative
    bearing_deg: Float
    elevation_deg: Elevation = 0.0
    gains: GainsConfig = Field(default_factory=GainsConfig)
    u_max_mps: Positive | None = None
    u_min_mps: NonNegative | None = None
    planar: Bool | None = None
    frame: Literal["course", "velocity"] = "course"
    feedforward: Literal["leader", "equilibrium"] = "leader"
    feedforward_time_constant_s: NonNegative = 1.0
    failsafe: Literal["stop", "hold", "continue"] = "stop"
    timeout_s: Positive = 3.0
    stale_after_s: NonNegative = 1.0
    tolerance_m: NonNegative | None = None
    repulsion: RepulsionConfig | None = None
    avoid: tuple[Name, ...] = ()
    link: LinkConfig | None = None
    estimator: EstimatorTable = Field(default_factory=EstimatorTable)
    schedule: tuple[ScheduleEntry, ...] = ()

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, value: str) -> str:
        from flexfollow.scenario.loading import CONTROLLERS

        if value not in CONTROLLERS:
            raise ValueError(f"unknown controller {value!r}; known: {_choices(CONTROLLERS)}")
        return value

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        if self.stale_after_s > self.timeout_s:
            problems.append(
                (
                    ("stale_after_s",),
                    f"must be ≤ timeout_s = {self.timeout_s:g}, got {self.stale_after_s:g}",
                )
            )
        if (
            self.u_min_mps is not None
            and self.u_max_mps is not None
            and self.u_min_mps > self.u_max_mps
        ):
            problems.append(
                (
                    ("u_min_mps",),
                    f"must be ≤ u_max_mps = {self.u_max_mps:g}, got {self.u_min_mps:g}",
                )
            )
        if self.avoid and self.repulsion is None:
            problems.append((("avoid",), "has no effect without repulsion; add a repulsion table"))
        if self.leader in self.avoid:
            problems.append(
                (
                    ("avoid", self.avoid.index(self.leader)),
                    f"the leader {self.leader!r} is always repelled when repulsion is set; "
                    "list only other vehicles",
                )
            )
        for i, name in enumerate(self.avoid):
            if name in self.avoid[:i]:
                problems.append((("avoid", i), f"{name!r} is listed twice"))
        prev_time: float | None = None
        prev_leg: int | None = None
        for i, entry in enumerate(self.schedule):
            if entry.time_s is not None:
                if prev_time is not None and entry.time_s < prev_time:
                    problems.append(
                        (
                            ("schedule", i, "time_s"),
                            f"must not be before the previous change at {prev_time:g} s "
                            "(changes are applied in order)",
                        )
                    )
                prev_time = entry.time_s
            if entry.leader_leg is not None:
                if prev_leg is not None and entry.leader_leg < prev_leg:
                    problems.append(
                        (
                            ("schedule", i, "leader_leg"),
                            f"must not be before the previous change at leg {prev_leg} "
                            "(changes are applied in order)",
                        )
                    )
                prev_leg = entry.leader_leg
        raise_problems(problems)
        return self


# --------------------------------------------------------------------------
# [[vehicles]], [[tows]], [[variants]]
# --------------------------------------------------------------------------

NO_MODEL = "none"
"""``model`` of a prescribed trajectory (the default when ``model`` is left out)."""

_PRESCRIBED_FORBIDDEN = ("command_delay_s", "heading_deg", "speed_mps", "navigation_noise")


class VehicleConfig(_Table):
    """``[[vehicles]]``: one body, a leader (``behaviour``) or a follower (``follow``)."""

    name: Name
    model: Annotated[str, Field(strict=True, min_length=1)] | None = None
    command_delay_s: NonNegative = 0.0
    position_ned_m: Vec3 = (0.0, 0.0, 0.0)
    heading_deg: Float = 0.0
    speed_mps: NonNegative = 0.0
    navigation_noise: NavigationNoiseConfig | None = None
    behaviour: Behaviour | None = None
    follow: FollowConfig | None = None

    @field_validator("model")
    @classmethod
    def _known_model(cls, value: str | None) -> str | None:
        from flexfollow.scenario.loading import MODELS

        if value is not None and value != NO_MODEL and value not in MODELS:
            raise ValueError(
                f"unknown model {value!r}; known: {_choices(MODELS)} "
                f'(or "{NO_MODEL}" for a prescribed trajectory)'
            )
        return value

    @property
    def prescribed(self) -> bool:
        """True for a prescribed trajectory (no model, no controller)."""
        return self.behaviour is not None and self.behaviour.kind in PRESCRIBED_KINDS

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        if (self.behaviour is None) == (self.follow is None):
            problems.append(
                (
                    (),
                    "give exactly one of a behaviour table (a leader) or a follow table "
                    "(a follower)",
                )
            )
        elif self.prescribed:
            assert self.behaviour is not None
            kind = self.behaviour.kind
            if self.model not in (None, NO_MODEL):
                problems.append(
                    (
                        ("model",),
                        f"a {kind} leader is a prescribed trajectory without dynamics: leave "
                        f'model out or set model = "{NO_MODEL}", got {self.model!r}',
                    )
                )
            given = self.model_fields_set
            ignored = list(_PRESCRIBED_FORBIDDEN)
            if kind != "constant_velocity":
                ignored.append("position_ned_m")
            for key in ignored:
                if key in given:
                    problems.append(
                        ((key,), f"not used by a prescribed {kind} trajectory; remove it")
                    )
        elif self.model in (None, NO_MODEL):
            what = "follower" if self.follow is not None else f"{self.behaviour.kind} leader"  # type: ignore[union-attr]
            problems.append(
                (("model",), f"a {what} needs a vehicle model; one of {_known_models()}")
            )
        raise_problems(problems)
        return self


_SWEEP = SweepCable.otter_sweep()


class TowConfig(_Table):
    """``[[tows]]``: a sweep cable between two vehicles; defaults = ``otter_sweep()``."""

    a: Name
    b: Name
    length_m: Positive = _SWEEP.length
    stiffness_n: Positive = _SWEEP.stiffness
    damping_n_s: NonNegative = _SWEEP.damping
    diameter_m: Positive = _SWEEP.diameter
    mass_per_length_kg_per_m: Positive = _SWEEP.mass_per_length
    nodes: Annotated[int, Field(strict=True, ge=1)] = _SWEEP.nodes
    drag_coefficient: NonNegative = _SWEEP.drag_coefficient
    tangential_drag_coefficient: NonNegative = _SWEEP.tangential_drag_coefficient
    added_mass_coefficient: NonNegative = _SWEEP.added_mass_coefficient
    water_density_kg_per_m3: Positive = _SWEEP.water_density
    bight_ned: Vec3 | None = None

    def cable(self) -> SweepCable:
        """The :class:`~flexfollow.sim.tow.SweepCable` this table describes."""
        default = self.model_fields_set <= {"a", "b", "bight_ned"}
        return SweepCable(
            length=self.length_m,
            stiffness=self.stiffness_n,
            damping=self.damping_n_s,
            diameter=self.diameter_m,
            mass_per_length=self.mass_per_length_kg_per_m,
            nodes=self.nodes,
            drag_coefficient=self.drag_coefficient,
            tangential_drag_coefficient=self.tangential_drag_coefficient,
            added_mass_coefficient=self.added_mass_coefficient,
            water_density=self.water_density_kg_per_m3,
            source=_SWEEP.source if default else "scenario file",
        )


class VariantConfig(_Table):
    """``[[variants]]``: a named set of key-path assignments applied to the base."""

    name: Name
    description: Text = ""
    set_: dict[Annotated[str, Field(strict=True, min_length=1)], Any] = Field(
        default_factory=dict, alias="set"
    )

    @field_validator("name")
    @classmethod
    def _not_reserved(cls, value: str) -> str:
        if value == RESERVED_VARIANT:
            raise ValueError(f"{RESERVED_VARIANT!r} is reserved for the scenario without variants")
        return value


class Scenario(_Table):
    """A validated scenario file, with the directory its relative paths start from.

    Build runs with :func:`flexfollow.scenario.build_world`; obtain one with
    :func:`flexfollow.scenario.load`.
    """

    scenario: ScenarioSection
    environment: EnvironmentConfig | None = None
    vehicles: Annotated[tuple[VehicleConfig, ...], Field(min_length=1)]
    tows: tuple[TowConfig, ...] = ()
    variants: tuple[VariantConfig, ...] = ()
    metrics: MetricsConfig | None = None

    _base_dir: Path = PrivateAttr(default_factory=Path.cwd)
    _source: Path | None = PrivateAttr(default=None)
    _source_name: str | None = PrivateAttr(default=None)
    _variant: str = PrivateAttr(default=RESERVED_VARIANT)
    _raw: dict[str, Any] | None = PrivateAttr(default=None)
    _overrides: tuple[Any, ...] = PrivateAttr(default=())

    @model_validator(mode="after")
    def _attach(self, info: ValidationInfo) -> Self:
        raise_problems(self._cross_check())
        ctx = info.context
        if isinstance(ctx, dict) and ctx.get("base_dir") is not None:
            self._base_dir = Path(ctx["base_dir"])
        return self

    # -- accessors -------------------------------------------------------------

    @property
    def base_dir(self) -> Path:
        """Directory relative paths in the file (a track's ``csv``) start from."""
        return self._base_dir

    @property
    def source(self) -> Path | None:
        """The file this scenario was read from (None when built from a string)."""
        return self._source

    @property
    def variant_name(self) -> str:
        """Which variant this is (``"base"`` for the file as written)."""
        return self._variant

    def resolve(self, path: str) -> Path:
        """A path from the file, relative to :attr:`base_dir`."""
        return resolve_path(path, {"base_dir": self._base_dir})

    def vehicle(self, name: str) -> VehicleConfig:
        """The vehicle table named ``name``."""
        for v in self.vehicles:
            if v.name == name:
                return v
        raise KeyError(f"no vehicle named {name!r}; vehicles: {', '.join(self.vehicle_names())}")

    def vehicle_names(self) -> list[str]:
        return [v.name for v in self.vehicles]

    def variant_names(self) -> list[str]:
        """Names of the runs this file describes: ``["base"]`` without variants."""
        return [v.name for v in self.variants] or [RESERVED_VARIANT]

    def variant(self, name: str) -> Scenario:
        """The base with variant ``name``'s ``set`` applied (then the load's
        overrides again, so the command line wins), revalidated."""
        from flexfollow.scenario.loading import make_variant

        return make_variant(self, name)

    def followers(self) -> list[tuple[str, str, float]]:
        """(follower, leader, u_max [m/s]) per follower
        (:func:`~flexfollow.scenario.loading.followers`)."""
        from flexfollow.scenario.loading import followers

        return followers(self)

    def leader_events(self, result: Any) -> dict[str, tuple[float, ...]]:
        """Leg switches / order times per leader in ``result``
        (:func:`~flexfollow.scenario.loading.leader_events`)."""
        from flexfollow.scenario.loading import leader_events

        return leader_events(self, result)

    # -- cross-references ---------------------------------------------------------

    def _cross_check(self) -> list[Problem]:
        problems: list[Problem] = []
        by_name: dict[str, int] = {}
        for i, v in enumerate(self.vehicles):
            if v.name in by_name:
                problems.append(
                    (
                        ("vehicles", i, "name"),
                        f"duplicate name {v.name!r} (also vehicle {by_name[v.name]})",
                    )
                )
            else:
                by_name[v.name] = i
        known = ", ".join(by_name)

        for i, v in enumerate(self.vehicles):
            f = v.follow
            if f is None:
                continue
            here: Loc = ("vehicles", i, "follow")
            if f.leader == v.name:
                problems.append(((*here, "leader"), "a vehicle cannot follow itself"))
            elif f.leader not in by_name:
                problems.append(
                    ((*here, "leader"), f"no vehicle named {f.leader!r}; vehicles: {known}")
                )
            for j, other in enumerate(f.avoid):
                if other == v.name:
                    problems.append(((*here, "avoid", j), "a vehicle cannot avoid itself"))
                elif other not in by_name:
                    problems.append(
                        ((*here, "avoid", j), f"no vehicle named {other!r}; vehicles: {known}")
                    )
            legs = [(k, e.leader_leg) for k, e in enumerate(f.schedule) if e.leader_leg is not None]
            if legs and f.leader in by_name:
                lead = self.vehicles[by_name[f.leader]]
                beh = lead.behaviour
                if beh is None or not isinstance(beh, (RouteBehaviour, LawnmowerBehaviour)):
                    what = "a follower" if beh is None else f"a {beh.kind} leader"
                    for k, _ in legs:
                        problems.append(
                            (
                                (*here, "schedule", k, "leader_leg"),
                                f"needs a leader on a route or lawnmower; {f.leader!r} is {what}",
                            )
                        )
                else:
                    for k, leg in legs:
                        assert leg is not None
                        if leg >= beh.n_legs:
                            problems.append(
                                (
                                    (*here, "schedule", k, "leader_leg"),
                                    f"must be < {beh.n_legs} (legs 0-{beh.n_legs - 1} of "
                                    f"{f.leader!r}), got {leg}: the change would never happen",
                                )
                            )

        # Follow chains must end at a vehicle with a behaviour.
        reported: set[str] = set()
        for v in self.vehicles:
            chain = [v.name]
            cur = v
            while cur.follow is not None and cur.follow.leader in by_name:
                nxt = cur.follow.leader
                if nxt in chain:
                    cycle = chain[chain.index(nxt) :]
                    if not reported & set(cycle):
                        reported.update(cycle)
                        i = by_name[cycle[0]]
                        problems.append(
                            (
                                ("vehicles", i, "follow", "leader"),
                                f"follow cycle {' → '.join([*cycle, nxt])}: a chain of "
                                "followers must end at a vehicle with a behaviour",
                            )
                        )
                    break
                chain.append(nxt)
                cur = self.vehicles[by_name[nxt]]

        for i, tow in enumerate(self.tows):
            if tow.a == tow.b:
                problems.append((("tows", i, "b"), f"a tow cannot join {tow.a!r} to itself"))
            for end in ("a", "b"):
                name = getattr(tow, end)
                if name not in by_name:
                    problems.append(
                        (("tows", i, end), f"no vehicle named {name!r}; vehicles: {known}")
                    )
                elif self.vehicles[by_name[name]].prescribed:
                    problems.append(
                        (
                            ("tows", i, end),
                            f"{name!r} is a prescribed trajectory; a tow needs vehicle models "
                            "at both ends",
                        )
                    )

        seen: set[str] = set()
        for i, var in enumerate(self.variants):
            if var.name in seen:
                problems.append((("variants", i, "name"), f"duplicate variant name {var.name!r}"))
            seen.add(var.name)
        return problems


def _choices(registry: dict[str, Any]) -> str:
    return ", ".join(repr(k) for k in sorted(registry))


def _known_models() -> str:
    from flexfollow.scenario.loading import MODELS

    return _choices(MODELS)
