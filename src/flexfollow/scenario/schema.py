"""The scenario file's schema: frozen pydantic models, ``extra="forbid"`` everywhere.

A scenario file is TOML (docs/scenarios.md is the reference). Units are in
the key names (``_m``, ``_s``, ``_mps``, ``_hz``), angles are degrees, the
world frame is NED. Every number is strict and has a physical range
(:mod:`flexfollow.scenario.fields`), with the reason in its error.

Validation happens in four layers, all reported together by
:func:`flexfollow.scenario.load`:

1. the field types and bounds (pydantic);
2. per-table rules (a model validator per table: exactly one trigger per
   schedule entry, speeds per leg, what a prescribed trajectory may set,
   a controller's parameters against :data:`flexfollow.registry.CONTROLLERS`);
3. cross-references across the file (:meth:`Scenario._cross_check`: unique
   names, known ``leader`` / ``avoid`` / tow ends, follow cycles, leg
   numbers within the leader's route);
4. a dry build of the world (:mod:`flexfollow.scenario.building`), which
   also checks integration stability and the memory a run needs.

The names a file may use come from :mod:`flexfollow.registry` (``model``,
``follow.controller``, ``behaviour.kind``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal, Self

from pydantic import Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from flexfollow import defaults
from flexfollow.estimation import EstimatorConfig
from flexfollow.registry import CONTROLLERS, LEADERS, VEHICLES, ParamValue
from flexfollow.scenario.behaviours import (
    Behaviour,
    LawnmowerBehaviour,
    RouteBehaviour,
    leader_events,
)
from flexfollow.scenario.fields import (
    PROBLEMS_ERROR,
    RESERVED_VARIANT,
    Angle,
    Bool,
    Duration,
    Elevation,
    Fraction,
    Length,
    Loc,
    Name,
    NonNegative,
    Positive,
    PositiveDuration,
    PositiveSpeed,
    Problem,
    Rate,
    Speed,
    Std,
    Table,
    Text,
    Vec3,
    Velocity3,
    limit,
    raise_problems,
    resolve_path,
)
from flexfollow.scenario.fields import Float as Float
from flexfollow.sim.tow import SweepCable

_Table = Table
"""The base of every table (kept under its old name for tables added here)."""

__all__ = [
    "PROBLEMS_ERROR",
    "RESERVED_VARIANT",
    "FollowConfig",
    "Scenario",
    "ScenarioSection",
    "VehicleConfig",
]

STEP_MIN_S = 1.0e-4
"""The smallest ``step_s`` [s]: 0.1 ms, far below any vehicle's time scale."""
STEP_MAX_S = 10.0
"""The largest ``step_s`` [s]: coarser than any autopilot runs."""

_STEP = limit(
    STEP_MAX_S,
    "coarser than any autopilot's loop",
    low=STEP_MIN_S,
    low_reason="0.1 ms, far finer than any vehicle model needs",
)


# --------------------------------------------------------------------------
# [scenario], [environment]
# --------------------------------------------------------------------------


class ScenarioSection(Table):
    """``[scenario]``: what the run is and how long it lasts."""

    name: Annotated[str, Field(strict=True, min_length=1)]
    description: Text = ""
    duration_s: PositiveDuration
    step_s: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0), _STEP] = defaults.STEP
    seed: Annotated[int, Field(strict=True, ge=0, le=2**63 - 1)] = 0
    start_utc: Text | None = None  # ISO 8601 instant of t = 0 (logs); see docs/outputs.md

    @field_validator("start_utc")
    @classmethod
    def _iso_instant(cls, value: str | None) -> str | None:
        if value is not None:
            try:
                defaults.utc_ns(value)
            except ValueError:
                raise ValueError(
                    f"start_utc must be an ISO 8601 instant like 2024-05-01T12:00:00Z, "
                    f"got {value!r}"
                ) from None
        return value

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.start_utc is not None:
            t0 = defaults.utc_ns(self.start_utc) / 1e9
            if not (t0 >= 0.0 and t0 + self.duration_s <= defaults.LOG_END_S):
                raise_problems(
                    [
                        (
                            ("start_utc",),
                            f"the run must lie between {defaults.LOG_EPOCH_UTC} and "
                            f"{defaults.LOG_END_UTC} (the logs' ROS 2 stamps count int32 "
                            f"seconds since 1970), got {self.start_utc!r} with duration_s = "
                            f"{self.duration_s:g}",
                        )
                    ]
                )
        if self.step_s > self.duration_s:
            raise_problems(
                [
                    (
                        ("step_s",),
                        f"must be ≤ duration_s = {self.duration_s:g} (a run needs at least "
                        f"one step), got {self.step_s:g}",
                    )
                ]
            )
        return self


class MetricsConfig(Table):
    """``[metrics]``: how a run is judged (docs/metrics.md).

    ``window_s`` = [start, end] [s] is the evaluation window of every
    follower's metrics (default: from t = 0 until the leader stops for good);
    ``tolerance_m`` replaces the default formation tolerance max(1 m, 0.05 D).
    """

    window_s: tuple[Duration, Duration] | None = None
    tolerance_m: Positive | None = None

    @field_validator("window_s")
    @classmethod
    def _ordered(cls, value: tuple[float, float] | None) -> tuple[float, float] | None:
        if value is not None and not value[0] < value[1]:
            raise ValueError(f"window_s must be [start, end] with start < end, got {list(value)}")
        return value


class EnvironmentConfig(Table):
    """``[environment]``: mean current and wind plus first-order Gauss-Markov parts."""

    current_ned_mps: Velocity3 = (0.0, 0.0, 0.0)
    current_walk_std_mps: Std = 0.0
    current_time_constant_s: PositiveDuration = 600.0
    wind_ned_mps: Velocity3 = (0.0, 0.0, 0.0)
    wind_gust_std_mps: Std = 0.0
    wind_time_constant_s: PositiveDuration = 5.0


class NavigationNoiseConfig(Table):
    """GNSS error on a vehicle's own measured position (``GnssNoise``)."""

    sigma_horizontal_m: Std = 0.0
    sigma_vertical_m: Std = 0.0
    time_constant_s: Duration = 0.0


# --------------------------------------------------------------------------
# Followers
# --------------------------------------------------------------------------

_TINY = limit(
    1.0e5, "100 km: beyond any formation", low=1.0e-3, low_reason="below 1 mm it divides by ~0"
)


class GainsConfig(Table):
    """The law's gains; a key left out comes from the profile: the paper's
    gains (``profile = "paper"``) or the vehicle's (``Gains.for_vehicle``)."""

    k0_m: Length | None = None
    kl_m: Length | None = None
    kp: Fraction | None = None
    ks_m: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0), _TINY] | None = None


_EST = EstimatorConfig()
"""The estimator's defaults, written once there."""


class EstimatorTable(Table):
    """``[vehicles.follow.estimator]``: the leader filter's tuning
    (:class:`flexfollow.estimation.EstimatorConfig`); defaults from there."""

    process_noise_m2ps3: NonNegative = _EST.process_noise
    position_std_m: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0), _TINY] = (
        _EST.position_std
    )
    velocity_std_mps: Annotated[
        float, Field(strict=True, allow_inf_nan=False, gt=0.0), limit(1.0e3, "faster than any")
    ] = _EST.velocity_std
    gate_sigma: Annotated[
        float, Field(strict=True, allow_inf_nan=False, gt=0.0), limit(1.0e3, "wider than any gate")
    ] = _EST.gate_sigma
    max_acceleration_mps2: Annotated[
        float, Field(strict=True, allow_inf_nan=False, ge=0.0), limit(1.0e3, "about 100 g")
    ] = _EST.max_acceleration
    adapt_noise: Bool = _EST.adapt_noise
    noise_memory: Annotated[
        float,
        Field(strict=True, allow_inf_nan=False),
        limit(1.0e6, "longer than any run's reports", low=2.0, low_reason="a difference needs 2"),
    ] = _EST.noise_memory


class RepulsionConfig(Table):
    """Collision-avoidance field (paper eq. 14); ``strength`` is C [m³/s]."""

    strength: NonNegative
    kind: Literal["paper", "bounded"] = "paper"
    radius_m: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0.0), _TINY] | None = None

    @model_validator(mode="after")
    def _check(self) -> Self:
        if self.kind == "bounded" and self.radius_m is None:
            raise_problems([(("radius_m",), 'required when kind = "bounded"')])
        return self


class LinkConfig(Table):
    """The leader-state link (``LeaderLink``); absent = a perfect report every step."""

    rate_hz: Rate
    latency_s: Duration = 0.0
    jitter_s: Duration = 0.0
    jitter_kind: Literal["uniform", "half-normal"] = "uniform"
    loss: Fraction = 0.0
    duplicate: Fraction = 0.0
    include_velocity: Bool = True
    include_heading: Bool = True
    velocity_noise_std_mps: Std = 0.0
    gnss_sigma_horizontal_m: Std = 0.0
    gnss_sigma_vertical_m: Std = 0.0
    gnss_time_constant_s: Duration = 0.0


class ScheduleEntry(Table):
    """A formation reference change: one trigger, at least one new value."""

    time_s: Duration | None = None
    leader_leg: Annotated[int, Field(strict=True, ge=0, le=2 * 10_000)] | None = None
    distance_m: Length | None = None
    bearing_deg: Angle | None = None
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


FLEXFOLLOW_ONLY = (
    "profile",
    "gains",
    "frame",
    "feedforward",
    "feedforward_time_constant_s",
    "failsafe",
    "tolerance_m",
    "repulsion",
    "avoid",
    "estimator",
)
"""Keys of the follow table that only the project's law reads."""

_AS_PARAMS = {
    "frame": "frame",
    "feedforward": "feedforward",
    "feedforward_time_constant_s": "feedforward_time_constant",
    "failsafe": "failsafe",
    "timeout_s": "timeout",
    "stale_after_s": "stale_after",
}
"""Follow-table keys that are flat controller parameters (key → parameter)."""
_GAIN_PARAMS = {"k0_m": "k0", "kl_m": "kl", "kp": "kp", "ks_m": "ks"}

PROFILE_ENTRIES = {"paper": "flexfollow_paper", "slot": "flexfollow"}
"""``profile`` of a flexfollow follower → its :data:`~flexfollow.registry.CONTROLLERS` entry."""


class FollowConfig(Table):
    """``[vehicles.follow]``: the vehicle follows ``leader`` with ``controller``.

    ``controller`` names an entry of :data:`flexfollow.registry.CONTROLLERS`;
    its parameters go in ``params`` (validated against the entry, every
    error naming the parameter). The keys of :data:`FLEXFOLLOW_ONLY` belong
    to the project's law; ``timeout_s`` and ``stale_after_s`` apply to every
    controller.
    """

    leader: Name
    controller: Annotated[str, Field(strict=True, min_length=1)] = "flexfollow"
    profile: Literal["paper", "slot"] | None = None
    params: dict[Annotated[str, Field(strict=True, min_length=1)], Any] = Field(
        default_factory=dict
    )
    distance_m: Length
    bearing_deg: Angle
    elevation_deg: Elevation = 0.0
    gains: GainsConfig = Field(default_factory=GainsConfig)
    u_max_mps: PositiveSpeed | None = None
    u_min_mps: Speed | None = None
    planar: Bool | None = None
    frame: Literal["course", "velocity"] = "course"
    feedforward: Literal["leader", "equilibrium", "slot"] = "leader"
    feedforward_time_constant_s: Duration = 1.0
    failsafe: Literal["stop", "hold", "continue"] = "stop"
    timeout_s: PositiveDuration = defaults.TIMEOUT
    stale_after_s: Duration = defaults.STALE_AFTER
    tolerance_m: Length | None = None
    repulsion: RepulsionConfig | None = None
    avoid: tuple[Name, ...] = ()
    link: LinkConfig | None = None
    estimator: EstimatorTable = Field(default_factory=EstimatorTable)
    schedule: tuple[ScheduleEntry, ...] = ()

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, value: str) -> str:
        if value not in CONTROLLERS:
            raise ValueError(f"unknown controller {value!r}; known: {_choices(CONTROLLERS)}")
        return value

    @property
    def is_flexfollow(self) -> bool:
        """The project's law (either profile)."""
        return self.controller in PROFILE_ENTRIES.values()

    @property
    def entry_name(self) -> str:
        """The :data:`~flexfollow.registry.CONTROLLERS` entry this table runs
        (``flexfollow`` with ``profile = "paper"`` is ``flexfollow_paper``)."""
        if self.controller == "flexfollow" and self.profile is not None:
            return PROFILE_ENTRIES[self.profile]
        return self.controller

    def flat_params(self) -> dict[str, ParamValue]:
        """The controller's parameters: ``params`` plus the follow-table keys
        that are parameters (``timeout_s`` → ``timeout``, the gains, …), as set."""
        given = self.model_fields_set
        out: dict[str, ParamValue] = {}
        for key, name in _AS_PARAMS.items():
            if key in given:
                out[name] = getattr(self, key)
        for key, name in _GAIN_PARAMS.items():
            value = getattr(self.gains, key)
            if value is not None:
                out[name] = value
        out.update(self.params)
        return out

    def param_key(self, name: str) -> str:
        """Where this table sets the controller parameter ``name``: ``params.<name>``
        when it is given there, else the follow-table key that is the parameter
        (``timeout_s``, ``gains.k0_m``, …) when this controller reads that key,
        else ``params.<name>``: the key that sets it without its being "given
        twice" (what ``flexfollow tune`` writes)."""
        if name in self.params:
            return f"params.{name}"
        for key, param in _AS_PARAMS.items():
            if param == name and (self.is_flexfollow or key not in FLEXFOLLOW_ONLY):
                return key
        for key, param in _GAIN_PARAMS.items():
            if param == name and self.is_flexfollow:
                return f"gains.{key}"
        return f"params.{name}"

    @model_validator(mode="after")
    def _check(self) -> Self:
        problems: list[Problem] = []
        given = self.model_fields_set
        if self.controller not in CONTROLLERS:
            raise_problems(problems)  # reported by the field validator already
            return self
        if not self.is_flexfollow:
            for key in FLEXFOLLOW_ONLY:
                if key in given:
                    problems.append(
                        (
                            (key,),
                            f"only the flexfollow controllers read it, not {self.controller!r}; "
                            "give this controller's parameters in params "
                            f"({', '.join(CONTROLLERS[self.controller].params)})",
                        )
                    )
        elif self.controller == "flexfollow_paper" and self.profile == "slot":
            problems.append(
                (
                    ("profile",),
                    'flexfollow_paper is the paper profile; use controller = "flexfollow"',
                )
            )
        spec = CONTROLLERS[self.entry_name]
        for name, why in spec.problems(self.params):
            slot_option = name not in spec.params and name in CONTROLLERS["flexfollow"].params
            if slot_option and self.entry_name == "flexfollow_paper":
                why += '; it is an option of the slot profile (profile = "slot")'
            problems.append((("params", name), why))
        doubled = {**_AS_PARAMS, **{f"gains.{k}": v for k, v in _GAIN_PARAMS.items()}}
        for key, name in doubled.items():
            table, _, leaf = key.rpartition(".")
            set_here = (
                getattr(self.gains, leaf) is not None if table else key in given
            ) and name in spec.params
            if set_here and name in self.params:
                problems.append(
                    (("params", name), f"given twice: also as {key}; keep one of the two")
                )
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


NO_MODEL = "none"
"""``model`` of a prescribed trajectory (the default when ``model`` is left out)."""

_PRESCRIBED_FORBIDDEN = ("command_delay_s", "heading_deg", "speed_mps", "navigation_noise")


class VehicleConfig(Table):
    """``[[vehicles]]``: one body, a leader (``behaviour``) or a follower (``follow``)."""

    name: Name
    model: Annotated[str, Field(strict=True, min_length=1)] | None = None
    command_delay_s: Annotated[
        float, Field(strict=True, allow_inf_nan=False, ge=0.0), limit(60.0, "a minute")
    ] = 0.0
    position_ned_m: Vec3 = (0.0, 0.0, 0.0)
    heading_deg: Angle = 0.0
    speed_mps: Speed = 0.0
    navigation_noise: NavigationNoiseConfig | None = None
    behaviour: Behaviour | None = None
    follow: FollowConfig | None = None

    @field_validator("model")
    @classmethod
    def _known_model(cls, value: str | None) -> str | None:
        if value is not None and value != NO_MODEL and value not in VEHICLES:
            raise ValueError(
                f"unknown model {value!r}; known: {_choices(VEHICLES)} "
                f'(or "{NO_MODEL}" for a prescribed trajectory)'
            )
        return value

    @property
    def prescribed(self) -> bool:
        """True for a prescribed trajectory (no model, no controller)."""
        return self.behaviour is not None and LEADERS[self.behaviour.kind].prescribed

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
                (("model",), f"a {what} needs a vehicle model; one of {_choices(VEHICLES)}")
            )
        raise_problems(problems)
        return self


_SWEEP = SweepCable.otter_sweep()
_PF = Field(strict=True, allow_inf_nan=False, gt=0.0)
_Cable = Annotated[
    float,
    _PF,
    limit(1.0e4, "10 km of cable", low=0.1, low_reason="shorter than 10 cm is not a tow"),
]
_Diameter = Annotated[
    float, _PF, limit(10.0, "a 10 m cable", low=1.0e-4, low_reason="thinner than 0.1 mm")
]
_MassPerLength = Annotated[
    float,
    _PF,
    limit(1.0e4, "10 t per metre", low=1.0e-6, low_reason="below 1 mg/m it has no mass"),
]
_Coefficient = Annotated[
    float,
    Field(strict=True, allow_inf_nan=False, ge=0.0),
    limit(100.0, "beyond any drag or added-mass coefficient"),
]
_Density = Annotated[
    float, _PF, limit(1.0e5, "denser than any fluid", low=1.0, low_reason="lighter than air")
]


class TowConfig(Table):
    """``[[tows]]``: a sweep cable between two vehicles; defaults = ``otter_sweep()``."""

    a: Name
    b: Name
    length_m: _Cable = _SWEEP.length
    stiffness_n: Positive = _SWEEP.stiffness
    damping_n_s: NonNegative = _SWEEP.damping
    diameter_m: _Diameter = _SWEEP.diameter
    mass_per_length_kg_per_m: _MassPerLength = _SWEEP.mass_per_length
    nodes: Annotated[int, Field(strict=True, ge=1, le=1000)] = _SWEEP.nodes
    drag_coefficient: _Coefficient = _SWEEP.drag_coefficient
    tangential_drag_coefficient: _Coefficient = _SWEEP.tangential_drag_coefficient
    added_mass_coefficient: _Coefficient = _SWEEP.added_mass_coefficient
    water_density_kg_per_m3: _Density = _SWEEP.water_density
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


class VariantConfig(Table):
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


class Scenario(Table):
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
    _variant_maker: Callable[[Scenario, str], Scenario] | None = PrivateAttr(default=None)
    _positions: dict[Any, tuple[int, int]] = PrivateAttr(default_factory=dict)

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
        if self._variant_maker is None:
            raise RuntimeError("variants need a scenario read by flexfollow.scenario.load/loads")
        return self._variant_maker(self, name)

    def followers(self) -> list[tuple[str, str, float]]:
        """(follower, its leader, its u_max [m/s]) for every follower, in file order.

        ``u_max`` is ``follow.u_max_mps`` or, when left out, the model's ``max_speed``.
        """
        out = []
        for v in self.vehicles:
            f = v.follow
            if f is None:
                continue
            if f.u_max_mps is not None:
                u_max = f.u_max_mps
            else:
                assert v.model is not None
                u_max = VEHICLES[v.model].factory(v.command_delay_s).max_speed
            out.append((v.name, f.leader, u_max))
        return out

    def leader_events(self, result: Any) -> dict[str, tuple[float, ...]]:
        """Times [s] of each behaviour leader's events in a run ``result``
        (:func:`flexfollow.scenario.behaviours.leader_events`): leg switches of
        a route or lawnmower, order times of a scripted leader."""
        out: dict[str, tuple[float, ...]] = {}
        for v in self.vehicles:
            beh = v.behaviour
            if beh is None or v.name not in result.names or LEADERS[beh.kind].prescribed:
                continue
            out[v.name] = leader_events(beh, result.time, result[v.name].position)
        return out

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
                if beh is None or not LEADERS[beh.kind].legs:
                    what = "a follower" if beh is None else f"a {beh.kind} leader"
                    for k, _ in legs:
                        problems.append(
                            (
                                (*here, "schedule", k, "leader_leg"),
                                f"needs a leader on a route or lawnmower; {f.leader!r} is {what}",
                            )
                        )
                else:
                    assert isinstance(beh, (RouteBehaviour, LawnmowerBehaviour))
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
