"""One registry per extension point: vehicles, controllers, leader behaviours.

Scenario files (``model``, ``follow.controller``, ``behaviour.kind``), the
benchmark and the docs (:func:`controller_table`) all read these three
dictionaries, so a name valid in one is valid in all:

* :data:`VEHICLES` — vehicle models by name (:class:`VehicleEntry`).
* :data:`CONTROLLERS` — follower controllers by name (:class:`Entry`): the
  project's law in both profiles and every baseline, each with its typed
  parameters (:class:`Param`: default written once, validation, tuning range
  or categorical choices), the vehicles it suits and what it describes.
* :data:`LEADERS` — leader behaviours by ``kind`` (:class:`LeaderEntry`).

**Adding a controller** is its module (a class satisfying
:class:`~flexfollow.controller.Controller`) plus one :class:`Entry` below and
its test; the contract test (tests/test_controller_contract.py) runs every
registered controller by itself. **Adding a parameter** to an entry is one
``name: Param(...)`` line in its ``params``. **Adding a vehicle** is its
module plus one :class:`VehicleEntry`.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, TypeAlias

from flexfollow import defaults as _defaults
from flexfollow.baselines import (
    ArduPilotFollow,
    ArduPilotParams,
    ConstantBearing,
    ConstantBearingParams,
    MoosTrail,
    MoosTrailParams,
    PurePursuit,
    PurePursuitParams,
    PX4FollowTarget,
    PX4FollowTargetParams,
)
from flexfollow.baselines.ardupilot import SHAPING_MIN
from flexfollow.controller import Controller
from flexfollow.estimation import EstimatorConfig
from flexfollow.follower import Follower, profile_defaults
from flexfollow.parameters import (
    Feedforward,
    Formation,
    FrameKind,
    Gains,
    IntegralAction,
    Limits,
    LookAhead,
    Profile,
    Repulsion,
)
from flexfollow.scenario import behaviours
from flexfollow.scenario.typetree import did_you_mean
from flexfollow.state import Failsafe
from flexfollow.vehicles.auv import remus100
from flexfollow.vehicles.base import Vehicle
from flexfollow.vehicles.multirotor import multirotor
from flexfollow.vehicles.simple_marine import simple_marine
from flexfollow.vehicles.usv import cybership2, otter, telemetron

__all__ = [
    "ALL_VEHICLES",
    "CONTROLLERS",
    "LEADERS",
    "MARINE",
    "VEHICLES",
    "Builder",
    "Entry",
    "LeaderEntry",
    "Param",
    "ParamValue",
    "VehicleEntry",
    "controller_table",
    "entry",
    "follower",
    "leader_table",
    "make_factory",
    "update_docs",
    "vehicle_table",
]

ParamValue: TypeAlias = float | int | str | bool
"""A controller parameter's value: a number, a whole number, a choice or a flag."""

Builder: TypeAlias = Callable[[Formation, Limits, Vehicle, Mapping[str, ParamValue]], Controller]
"""``build(formation, limits, vehicle, params) -> Controller`` (a fresh controller)."""


# ==========================================================================
# Vehicles
# ==========================================================================


@dataclass(frozen=True)
class VehicleEntry:
    """A vehicle model.

    Attributes:
        factory: ``factory(command_delay_s) -> Vehicle``, a fresh vehicle.
        describes: what it models (docs).
        marine: a surface or underwater vessel (the MOOS behaviour suits those).
    """

    factory: Callable[[float], Vehicle]
    describes: str
    marine: bool = True


VEHICLES: dict[str, VehicleEntry] = {
    "otter": VehicleEntry(otter, "Maritime Robotics Otter USV, 2 m, twin propellers"),
    "cybership2": VehicleEntry(cybership2, "CyberShip II 1:70 model ship, 1.255 m"),
    "telemetron": VehicleEntry(telemetron, "~8.5 m class USV, a stand-in for ~10 m waterjet boats"),
    "remus100": VehicleEntry(remus100, "REMUS-100-like AUV with speed/heading/depth autopilots"),
    "multirotor": VehicleEntry(
        multirotor, "Iris-like multirotor with the PX4 velocity loop", marine=False
    ),
    "simple_marine": VehicleEntry(simple_marine, "uSimMarine-like surface vehicle (planar)"),
}
"""Vehicle models by the name a scenario file gives in ``model``."""

ALL_VEHICLES = frozenset(VEHICLES)
"""Every vehicle name (the benchmark's ``VehicleKind`` values are among them)."""
MARINE = frozenset(name for name, v in VEHICLES.items() if v.marine)
"""The marine vehicles."""


# ==========================================================================
# Controller parameters
# ==========================================================================


@dataclass(frozen=True)
class Param:
    """One typed controller parameter.

    Attributes:
        default: its value out of the box; None when it is derived from the
            vehicle (:meth:`Entry.defaults_for`), e.g. flexfollow's gains.
        tune: tuning range (low, high) of a number; None: not tuned.
        choices: the values a categorical parameter (a str or a bool) may
            take; tuned over when ``tuned``.
        tuned: whether the tuner searches ``choices`` (numbers: ``tune`` set).
        integer: a whole number.
        low, high: the valid range of a number (inclusive; ``low_open``
            makes low exclusive); None: unbounded on that side.
        unit: SI unit, for the docs.
        doc: one line for the docs.
        fixed: why the tuner leaves it at its default (every parameter it
            does not tune says why; the benchmark's docs list them).
    """

    default: ParamValue | None
    tune: tuple[float, float] | None = None
    choices: tuple[ParamValue, ...] = ()
    tuned: bool = True
    integer: bool = False
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    unit: str = ""
    doc: str = ""
    fixed: str = ""

    @property
    def is_tuned(self) -> bool:
        """Whether the benchmark's tuner searches this parameter."""
        if self.choices:
            return self.tuned
        return self.tune is not None

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not valid for this parameter (None when it is)."""
        if self.choices:
            if isinstance(value, bool) != isinstance(self.choices[0], bool) or value not in (
                self.choices
            ):
                allowed = ", ".join(_show(c) for c in self.choices)
                return f"must be one of {allowed}, got {_show(value)}"
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            kind = "a whole number" if self.integer else "a number"
            return f"must be {kind}, got {_show(value)}"
        if self.integer and not isinstance(value, int):
            return f"must be a whole number, got {_show(value)}"
        if not math.isfinite(value):
            return f"must be finite, got {_show(value)}"
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return f"must be {'>' if self.low_open else '≥'} {self.low:g}, got {_show(value)}"
        if self.high is not None and value > self.high:
            return f"must be ≤ {self.high:g}, got {_show(value)}"
        return None


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value)


def _of(cls: type, name: str, **kw: Any) -> Param:
    """A :class:`Param` whose default is the dataclass field's (written once, there)."""
    (f,) = [f for f in dataclasses.fields(cls) if f.name == name]
    default = f.default
    if isinstance(default, (bool, int, float, str)):
        return Param(default, **kw)
    raise TypeError(f"{cls.__name__}.{name} has no plain default")  # pragma: no cover


_FLAG = (False, True)
_JITTER = "ArduPilot's timing-jitter filter, upstream constants: link handling, not a gain"
_MOOS_DECAY = "the helm's contact extrapolation over a silent link: link handling, not a gain"
_SAME_LOSS = "the leader-loss timing is the same for every controller (flexfollow.defaults)"
_TIMEOUT = Param(
    _defaults.TIMEOUT,
    low=0.0,
    low_open=True,
    high=1.0e6,
    unit="s",
    doc="no data → lost",
    fixed=_SAME_LOSS,
)
_STALE = Param(
    _defaults.STALE_AFTER,
    low=0.0,
    high=1.0e6,
    unit="s",
    doc="no data → status predicting",
    fixed=_SAME_LOSS,
)


# ==========================================================================
# Controller entries
# ==========================================================================


@dataclass(frozen=True)
class Entry:
    """A controller: how to build it, its parameters and its tuning space.

    The first six fields are those the benchmark has always read; ``choices``
    and ``params`` extend them.

    Attributes:
        build: ``build(formation, limits, vehicle, params)`` makes the
            controller; ``params`` holds every name of ``defaults`` (merged
            by :func:`make_factory`) and may omit the vehicle-derived ones.
        defaults: its parameters out of the box (upstream defaults for
            baselines, the project's for flexfollow). Values are float, int,
            str or bool. A parameter whose default comes from the vehicle
            (flexfollow's gains) is absent here; :meth:`defaults_for` fills it.
        space: tuning range per number, (low, high); a search samples
            log-uniformly when low > 0 and high/low ≥ 10, else uniformly.
        vehicles: the vehicle names (:data:`VEHICLES`) it suits.
        describes: the upstream behaviour and version it re-implements.
        integer: the names in ``space`` that are whole numbers.
        choices: categorical parameters the tuner searches, name → the
            values it may take (a feed-forward on or off, a frame, a law).
            Parameters in ``defaults`` but in neither ``space`` nor
            ``choices`` may be set (scenario files, ``make_factory``) but
            are not tuned (timeouts, failsafes).
        params: every parameter typed (:class:`Param`): what the other
            fields are derived from (:func:`entry`), and what validates.
    """

    build: Builder
    defaults: dict[str, ParamValue]
    space: dict[str, tuple[float, float]]
    vehicles: frozenset[str] = ALL_VEHICLES
    describes: str = ""
    integer: frozenset[str] = field(default_factory=frozenset)
    choices: dict[str, tuple[ParamValue, ...]] = field(default_factory=dict)
    params: dict[str, Param] = field(default_factory=dict)
    vehicle_defaults: Callable[[Vehicle, Limits | None], dict[str, ParamValue]] | None = None

    def problems(self, params: Mapping[str, Any]) -> list[tuple[str, str]]:
        """(parameter, why) for every unknown or invalid entry of ``params``."""
        out: list[tuple[str, str]] = []
        for name, value in params.items():
            spec = self.params.get(name)
            if spec is None:
                known = ", ".join(self.params) or "none"
                hint = did_you_mean(name, self.params)
                out.append((name, f"is not a parameter of this controller{hint} (it has: {known})"))
                continue
            why = spec.problem(value)
            if why is not None:
                out.append((name, why))
        return out

    def checked(self, params: Mapping[str, Any], name: str = "") -> dict[str, ParamValue]:
        """``params`` over the defaults, validated (ValueError naming the parameter and value)."""
        bad = self.problems(params)
        if bad:
            label = f"controller {name!r}: " if name else ""
            raise ValueError(label + "; ".join(f"parameter {k!r} {why}" for k, why in bad))
        return {**self.defaults, **params}

    def defaults_for(self, vehicle: Vehicle, limits: Limits | None = None) -> dict[str, ParamValue]:
        """Every default, the vehicle-derived ones (flexfollow's gains, for the
        follower's ``limits`` when given) included."""
        extra = {} if self.vehicle_defaults is None else self.vehicle_defaults(vehicle, limits)
        return {**self.defaults, **extra}

    def make(
        self, formation: Formation, limits: Limits, vehicle: Vehicle, params: Mapping[str, Any]
    ) -> Controller:
        """The controller with ``params`` over its defaults (validated)."""
        return self.build(formation, limits, vehicle, self.checked(params))


def entry(
    build: Builder,
    params: dict[str, Param],
    *,
    vehicles: frozenset[str] = ALL_VEHICLES,
    describes: str,
    vehicle_defaults: Callable[[Vehicle, Limits | None], dict[str, ParamValue]] | None = None,
) -> Entry:
    """An :class:`Entry` whose defaults, space, integers and choices come from ``params``."""
    return Entry(
        build,
        defaults={k: p.default for k, p in params.items() if p.default is not None},
        space={k: p.tune for k, p in params.items() if p.tune is not None},
        vehicles=vehicles,
        describes=describes,
        integer=frozenset(k for k, p in params.items() if p.integer and p.tune is not None),
        choices={k: p.choices for k, p in params.items() if p.choices and p.tuned},
        params=params,
        vehicle_defaults=vehicle_defaults,
    )


# -- flexfollow --------------------------------------------------------------------

_GAINS = ("k0", "kl", "kp", "ks")


def profile_gains(profile: Profile, vehicle: Vehicle, limits: Limits | None = None) -> Gains:
    """The gains a profile uses when none are named: the paper's
    (:meth:`Gains.paper`) or the vehicle's (:meth:`Gains.for_vehicle`, with the
    follower's speed limit when known)."""
    if profile is Profile.PAPER:
        return Gains.paper()
    return Gains.for_vehicle(vehicle.response, u_max=None if limits is None else limits.u_max)


def follower(
    formation: Formation,
    limits: Limits,
    vehicle: Vehicle,
    params: Mapping[str, ParamValue],
    *,
    profile: Profile,
    planar: bool | None = None,
    repulsion: Repulsion | None = None,
    estimator: EstimatorConfig | None = None,
    tolerance: float | None = None,
) -> Follower:
    """The project's law (:class:`~flexfollow.Follower`) from flat parameters.

    Gains not named in ``params`` come from the profile
    (:func:`profile_gains`); every other parameter from :data:`CONTROLLERS`'
    defaults. ``integral`` and ``integral_time_factor`` make the
    :class:`~flexfollow.IntegralAction`; the rest are Follower keywords of the
    same name. The vehicle's response goes to the follower (the slot profile's
    lead time and stopped-leader gain; the paper profile ignores it). The
    scenario builder passes the structured parts (repulsion, estimator) that
    have no flat form.
    """
    base = profile_gains(profile, vehicle, limits)
    g = {k: float(params.get(k, getattr(base, k))) for k in _GAINS}
    # every other flat parameter is a Follower keyword of the same name
    options: dict[str, Any] = {k: v for k, v in params.items() if k not in _GAINS}
    factor = options.pop("integral_time_factor", None)
    if options.get("integral") is True and factor is not None:
        options["integral"] = IntegralAction(time_factor=float(factor))
    timeout = float(options.get("timeout", _follower_default("timeout")))
    if estimator is None:
        estimator = EstimatorConfig(restart_gap=timeout)
    return Follower(
        formation,
        Gains(**g),
        limits,
        planar=vehicle.planar if planar is None else planar,
        repulsion=repulsion,
        tolerance=tolerance,
        estimator=estimator,
        profile=profile,
        response=vehicle.response,
        **options,
    )


def _follower_default(name: str) -> Any:
    """The default of :class:`~flexfollow.Follower`'s keyword ``name`` (written once, there)."""
    default = inspect.signature(Follower).parameters[name].default
    return default.value if isinstance(default, Enum) else default


def _option(name: str, **kw: Any) -> Param:
    """A flexfollow parameter: a :class:`~flexfollow.Follower` keyword, its default from there."""
    return Param(_follower_default(name), **kw)


def _flexfollow_params(profile: Profile) -> dict[str, Param]:
    """The parameters of one profile. The slot profile's own elements (each a
    Follower keyword whose default depends on the profile) are tuned there; the
    paper profile tunes only what the paper's law has."""
    slot = profile is Profile.SLOT
    given = profile_defaults(profile)
    out = {
        "k0": Param(None, (1.0, 100.0), low=0.0, high=1.0e5, unit="m", doc="look-ahead far from E"),
        "kl": Param(None, (0.0, 100.0), low=0.0, high=1.0e5, unit="m", doc="look-ahead near E"),
        "kp": Param(None, (0.2, 1.0), low=0.0, high=1.0, doc="closing speed / u_max"),
        "ks": Param(
            None, (2.0, 60.0), low=1.0e-3, high=1.0e5, unit="m", doc="closing-speed saturation"
        ),
        "feedforward": Param(
            given["feedforward"].value,
            choices=tuple(f.value for f in Feedforward)
            if slot
            else (Feedforward.LEADER.value, Feedforward.EQUILIBRIUM.value),
            doc="v_E: the leader's velocity, the filtered d𝐃/dt one (equilibrium) or "
            "v_l + ω×𝐃 (slot)",
        ),
        "feedforward_time_constant": _option(
            "feedforward_time_constant",
            tune=(0.2, 5.0),
            low=0.0,
            high=1.0e3,
            unit="s",
            doc="filter of d𝐃/dt (equilibrium)",
        ),
        "frame": _option(
            "frame",
            choices=tuple(f.value for f in FrameKind),
            tuned=False,
            doc="leader frame from its course or its velocity (what the formation means)",
            fixed="it says what the formation means (the task), not how to hold it",
        ),
        "failsafe": _option(
            "failsafe",
            choices=tuple(f.value for f in Failsafe),
            tuned=False,
            doc="what to do when the leader is lost",
            fixed="a policy the user chooses for a lost leader, not a gain",
        ),
        "timeout": _option("timeout", **_spec(_TIMEOUT)),
        "stale_after": _option("stale_after", **_spec(_STALE)),
    }
    if slot:
        out |= {
            "lookahead": Param(
                given["lookahead"].value,
                choices=tuple(f.value for f in LookAhead),
                doc="F ahead of E along the leader's motion or the slot's own",
            ),
            "integral": Param(given["integral"], choices=_FLAG, doc="cross-track integral action"),
            "integral_time_factor": Param(
                IntegralAction().time_factor,
                (1.0, 8.0),
                low=1.0,
                high=1.0e6,
                doc="integrator time constant / loop time constant",
            ),
            "acceleration_feedforward": Param(
                given["acceleration_feedforward"],
                choices=_FLAG,
                doc="the slot's acceleration in the Command",
            ),
            "intercept": Param(
                given["intercept"], choices=_FLAG, doc="aim at the slot's intercept point"
            ),
            "drop_back": Param(
                given["drop_back"],
                choices=_FLAG,
                doc="slow down rather than turn round when ahead of the slot",
            ),
            "crab": Param(
                given["crab"],
                choices=_FLAG,
                doc="turn the set-point by the measured crab angle (heading-steered autopilots)",
            ),
            "no_astern": Param(
                given["no_astern"],
                choices=_FLAG,
                doc="no course against a stopped leader's (followers that can stop, slow to turn)",
            ),
            "go_around_intercept": Param(
                given["go_around_intercept"],
                choices=_FLAG,
                doc="a go-around's via point on an intercept course (followers quick to turn)",
            ),
        }
    return out
    # A new option of the law is one entry above, named as its Follower keyword.


def _flexfollow_build(profile: Profile) -> Builder:
    def build(
        f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, ParamValue]
    ) -> Controller:
        return follower(f, lim, vehicle, p, profile=profile)

    return build


def _gains_of(profile: Profile) -> Callable[[Vehicle, Limits | None], dict[str, ParamValue]]:
    def gains(vehicle: Vehicle, limits: Limits | None) -> dict[str, ParamValue]:
        g = profile_gains(profile, vehicle, limits)
        return {k: float(getattr(g, k)) for k in _GAINS}

    return gains


# -- baselines ----------------------------------------------------------------------------


def _common(cls: type) -> dict[str, Param]:
    return {"timeout": _of(cls, "timeout", **_spec(_TIMEOUT)), "stale_after": _STALE}


def _spec(p: Param) -> dict[str, Any]:
    return {
        "low": p.low,
        "low_open": p.low_open,
        "high": p.high,
        "unit": p.unit,
        "doc": p.doc,
        "fixed": p.fixed,
    }


def _pure_pursuit(
    f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, ParamValue]
) -> Controller:
    params = PurePursuitParams(
        speed_fraction=float(p["speed_fraction"]),
        approach_time=float(p["approach_time"]),
        timeout=float(p["timeout"]),
        stale_after=float(p["stale_after"]),
    )
    return PurePursuit(f, lim, params, planar=vehicle.planar)


def _constant_bearing(
    f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, ParamValue]
) -> Controller:
    params = ConstantBearingParams(
        delta_m=float(p["delta_m"]),
        u_a_max=float(p["u_a_fraction"]) * lim.u_max,
        rotation_feedforward=bool(p["rotation_feedforward"]),
        timeout=float(p["timeout"]),
        stale_after=float(p["stale_after"]),
    )
    return ConstantBearing(f, lim, params, planar=vehicle.planar)


_ARDUPILOT_FLOATS = ("pos_p", "dist_max", "accel_ne", "jerk_ne", "accel_h_deg", "jerk_h_deg")
_ARDUPILOT_FLOATS_ALL = (*_ARDUPILOT_FLOATS, "turn_radius", "jitter_max_lag", "timeout")


def _ardupilot(mode: str) -> Builder:
    def build(
        f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, ParamValue]
    ) -> Controller:
        given = {k: p[k] for k in p if k in _ARDUPILOT_FIELDS}
        values: dict[str, Any] = {
            k: float(v) if k in _ARDUPILOT_FLOATS_ALL else v for k, v in given.items()
        }
        params = ArduPilotParams(mode=mode, **values)
        return ArduPilotFollow(f, lim, params, planar=vehicle.planar)

    return build


_ARDUPILOT_FIELDS = frozenset(f.name for f in dataclasses.fields(ArduPilotParams)) - {"mode"}


def _ardupilot_params(shaped: bool) -> dict[str, Param]:
    a = ArduPilotParams
    out = {
        "pos_p": _of(
            a, "pos_p", tune=(0.02, 1.0), low=0.0, high=1.0e3, unit="1/s", doc="FOLL_POS_P"
        ),
        "dist_max": _of(
            a,
            "dist_max",
            low=0.0,
            high=1.0e6,
            unit="m",
            doc="FOLL_DIST_MAX (0: off)",
            fixed="a range cut-off that stops following, not a gain",
        ),
        "jitter_correction": _of(a, "jitter_correction", choices=_FLAG, doc="map report stamps"),
        "jitter_max_lag": _of(
            a, "jitter_max_lag", low=0.0, high=1.0e3, unit="s", doc="lag cap", fixed=_JITTER
        ),
        "jitter_window": _of(
            a, "jitter_window", integer=True, low=1, high=1.0e6, doc="samples", fixed=_JITTER
        ),
        **_common(a),
    }
    if shaped:
        out |= {
            "accel_ne": _of(
                a,
                "accel_ne",
                tune=(0.5, 5.0),
                low=SHAPING_MIN,
                high=1e3,
                unit="m/s²",
                doc="FOLL_ACCEL_NE",
            ),
            "jerk_ne": _of(
                a,
                "jerk_ne",
                tune=(1.0, 20.0),
                low=SHAPING_MIN,
                high=1e4,
                unit="m/s³",
                doc="FOLL_JERK_NE",
            ),
            "accel_h_deg": _of(
                a,
                "accel_h_deg",
                tune=(20.0, 360.0),
                low=SHAPING_MIN,
                high=1e5,
                unit="deg/s²",
                doc="FOLL_ACCEL_H",
            ),
            "jerk_h_deg": _of(
                a,
                "jerk_h_deg",
                tune=(60.0, 1440.0),
                low=SHAPING_MIN,
                high=1e6,
                unit="deg/s³",
                doc="FOLL_JERK_H",
            ),
            "offset_feedforward": _of(
                a, "offset_feedforward", choices=_FLAG, doc="feed ω × r of the offset forward"
            ),
        }
    else:
        out["turn_radius"] = _of(
            a,
            "turn_radius",
            low=0.0,
            high=1.0e3,
            unit="m",
            doc="Rover's stop-rule radius",
            fixed="the Rover's own vehicle setting (its stop rule), not a follow gain",
        )
    return out


def _px4(f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, ParamValue]) -> Controller:
    params = PX4FollowTargetParams(
        responsiveness=float(p["responsiveness"]),
        position_gain=float(p["position_gain"]),
        vertical_gain=float(p["vertical_gain"]),
        max_velocity=float(p["max_velocity"]),
        timeout=float(p["timeout"]),
        stale_after=float(p["stale_after"]),
    )
    return PX4FollowTarget(f, lim, params, planar=vehicle.planar)


def _moos(f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, ParamValue]) -> Controller:
    params = MoosTrailParams(
        radius=float(p["radius"]),
        nm_radius=float(p["nm_radius"]),
        closing_horizon=float(p["closing_horizon"]),
        decay_start=float(p["decay_start"]),
        decay_end=float(p["decay_end"]),
        depth_gain=float(p["depth_gain"]),
        timeout=float(p["timeout"]),
        stale_after=float(p["stale_after"]),
    )
    return MoosTrail(f, lim, params, planar=vehicle.planar)


_PP, _CB, _PX, _MO = (
    PurePursuitParams,
    ConstantBearingParams,
    PX4FollowTargetParams,
    MoosTrailParams,
)

CONTROLLERS: dict[str, Entry] = {
    "flexfollow": entry(
        _flexfollow_build(Profile.SLOT),
        _flexfollow_params(Profile.SLOT),
        describes="the project's law, slot profile (docs/guidance-law.md); gains from the "
        "vehicle (Gains.for_vehicle) unless named",
        vehicle_defaults=_gains_of(Profile.SLOT),
    ),
    "flexfollow_paper": entry(
        _flexfollow_build(Profile.PAPER),
        _flexfollow_params(Profile.PAPER),
        describes="the paper's law exactly (docs/guidance-law.md), the paper's gains "
        "(Gains.paper) unless named",
        vehicle_defaults=_gains_of(Profile.PAPER),
    ),
    "pure_pursuit": entry(
        _pure_pursuit,
        {
            "speed_fraction": _of(
                _PP,
                "speed_fraction",
                tune=(0.3, 1.0),
                low=0.0,
                low_open=True,
                high=1.0,
                doc="κ / u_max",
            ),
            "approach_time": _of(
                _PP,
                "approach_time",
                tune=(0.5, 20.0),
                low=0.0,
                high=1e4,
                unit="s",
                doc="slow down within u·T of the slot",
            ),
            **_common(_PP),
        },
        describes="pure pursuit of the formation slot, slowing within u·T of it "
        "(docs/baselines.md)",
    ),
    "constant_bearing": entry(
        _constant_bearing,
        {
            "delta_m": _of(
                _CB,
                "delta_m",
                tune=(1.0, 60.0),
                low=0.0,
                low_open=True,
                high=1e5,
                unit="m",
                doc="Δ: distance over which the approach fades",
            ),
            "u_a_fraction": Param(
                1.0, (0.2, 1.0), low=0.0, low_open=True, high=1.0, doc="U_a,max / u_max"
            ),
            "rotation_feedforward": _of(
                _CB, "rotation_feedforward", choices=_FLAG, doc="v_t = v_l + ω × 𝐃"
            ),
            **_common(_CB),
        },
        describes="constant-bearing guidance (Breivik & Fossen 2008), "
        "U_a,max = u_a_fraction·u_max (docs/baselines.md)",
    ),
    "ardupilot_classic": entry(
        _ardupilot("classic"),
        _ardupilot_params(shaped=False),
        describes="ArduPilot AP_Follow classic (Copter/Rover 4.5): v_lead + FOLL_POS_P·error "
        "(docs/baselines.md)",
    ),
    "ardupilot_shaped": entry(
        _ardupilot("shaped"),
        _ardupilot_params(shaped=True),
        describes="ArduPilot AP_Follow 4.6+: accel/jerk-shaped target, offset feed-forward "
        "(docs/baselines.md)",
    ),
    "px4": entry(
        _px4,
        {
            "responsiveness": _of(
                _PX,
                "responsiveness",
                tune=(0.05, 0.95),
                low=0.0,
                high=0.999,
                doc="FLW_TGT_RS (lower: more responsive)",
            ),
            "position_gain": _of(
                _PX,
                "position_gain",
                tune=(0.2, 2.0),
                low=0.0,
                high=1e3,
                unit="1/s",
                doc="MPC_XY_P",
            ),
            "vertical_gain": _of(
                _PX,
                "vertical_gain",
                tune=(0.2, 3.0),
                low=0.0,
                high=1e3,
                unit="1/s",
                doc="MPC_Z_P",
            ),
            "max_velocity": _of(
                _PX,
                "max_velocity",
                tune=(1.0, 20.0),
                low=0.0,
                low_open=True,
                high=1e3,
                unit="m/s",
                doc="FLW_TGT_MAX_VEL (orbit angle)",
            ),
            **_common(_PX),
        },
        vehicles=frozenset({"multirotor"}),
        describes="PX4 Follow-Target (v1.14): α-β-γ filter, jerk-limited orbit angle "
        "(multirotors; docs/baselines.md)",
    ),
    "moos_trail": entry(
        _moos,
        {
            "radius": _of(
                _MO, "radius", tune=(1.0, 20.0), low=0.0, high=1e5, unit="m", doc="shadow radius"
            ),
            "nm_radius": _of(
                _MO,
                "nm_radius",
                tune=(5.0, 60.0),
                low=0.0,
                low_open=True,
                high=1e5,
                unit="m",
                doc="near-regime radius (≥ radius)",
            ),
            "closing_horizon": _of(
                _MO,
                "closing_horizon",
                tune=(10.0, 120.0),
                low=0.0,
                low_open=True,
                high=1e5,
                unit="s",
                doc="look-ahead of the closing objective",
            ),
            "decay_start": _of(
                _MO,
                "decay_start",
                low=0.0,
                high=1e6,
                unit="s",
                doc="contact extrapolation",
                fixed=_MOOS_DECAY,
            ),
            "decay_end": _of(
                _MO,
                "decay_end",
                low=0.0,
                high=1e6,
                unit="s",
                doc="… decays to 0 by then",
                fixed=_MOOS_DECAY,
            ),
            "depth_gain": _of(
                _MO,
                "depth_gain",
                tune=(0.1, 2.0),
                low=0.0,
                high=1e3,
                unit="1/s",
                doc="depth P term (3-D vehicles)",
            ),
            **_common(_MO),
        },
        vehicles=MARINE,
        describes="MOOS-IvP BHV_Trail (release 24.8): closing / proportional / shadow "
        "(marine; docs/baselines.md)",
    ),
}
"""Follower controllers by the name a scenario file gives in ``follow.controller``."""


def make_factory(
    name: str, params: Mapping[str, ParamValue]
) -> Callable[[Formation, Limits, Vehicle], Controller]:
    """A ``(formation, limits, vehicle) -> Controller`` factory: the entry
    ``name`` with ``params`` over its defaults (validated now)."""
    try:
        e = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}") from None
    given = {  # the tuner draws whole numbers as floats
        k: int(v) if k in e.integer and isinstance(v, float) and v.is_integer() else v
        for k, v in params.items()
    }
    merged = e.checked(given, name)

    def factory(f: Formation, lim: Limits, vehicle: Vehicle) -> Controller:
        return e.build(f, lim, vehicle, merged)

    return factory


# ==========================================================================
# Leader behaviours
# ==========================================================================


@dataclass(frozen=True)
class LeaderEntry:
    """A leader behaviour.

    Attributes:
        table: its scenario table (a pydantic model with ``kind``).
        prescribed: exact kinematics without a vehicle model (True) or an
            autopilot program steering a model (False).
        legs: it has route legs (``active_leg``), which ``leader_leg``
            schedules need.
        describes: one line for the docs.
    """

    table: type[Any]
    prescribed: bool
    legs: bool
    describes: str


def _leaders() -> dict[str, LeaderEntry]:
    b = behaviours
    return {
        "route": LeaderEntry(b.RouteBehaviour, False, True, "LOS guidance along straight legs"),
        "lawnmower": LeaderEntry(b.LawnmowerBehaviour, False, True, "a boustrophedon survey"),
        "scripted": LeaderEntry(b.ScriptedBehaviour, False, False, "course/speed/depth orders"),
        "constant_velocity": LeaderEntry(
            b.ConstantVelocityBehaviour, True, False, "a straight line at constant velocity"
        ),
        "circle": LeaderEntry(b.CircleBehaviour, True, False, "uniform motion on a circle"),
        "track": LeaderEntry(b.TrackBehaviour, True, False, "a recorded track (CSV) replayed"),
    }


LEADERS: dict[str, LeaderEntry] = _leaders()
"""Leader behaviours by the ``kind`` a scenario file gives in ``behaviour``."""


# ==========================================================================
# Docs
# ==========================================================================


def controller_table() -> str:
    """The Markdown table of every controller's parameters (docs/scenarios.md)."""
    lines = [
        "| controller | parameter | default | valid | tuned over | unit | meaning |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, e in CONTROLLERS.items():
        for pname, p in e.params.items():
            if p.default is None:
                default = "from the vehicle" if name == "flexfollow" else "the paper's"
            else:
                default = _show(p.default)
            if p.choices:
                valid = " / ".join(_show(c) for c in p.choices)
                tuned = "all" if p.tuned else "—"
            else:
                lo = "−∞" if p.low is None else f"{p.low:g}"
                hi = "∞" if p.high is None else f"{p.high:g}"
                valid = f"{'(' if p.low_open else '['}{lo}, {hi}]"
                tuned = "—" if p.tune is None else f"[{p.tune[0]:g}, {p.tune[1]:g}]"
                if p.integer:
                    valid += " whole"
            lines.append(
                f"| `{name}` | `{pname}` | {default} | {valid} | {tuned} | {p.unit} | {p.doc} |"
            )
    return "\n".join(lines) + "\n"


def vehicle_table() -> str:
    """The Markdown table of the vehicle models (docs/scenarios.md)."""
    lines = [
        "| `model` | vehicle | max / min speed [m/s] | τ [s] | planar |",
        "|---|---|---|---|---|",
    ]
    for name, v in VEHICLES.items():
        veh = v.factory(0.0)
        lines.append(
            f"| `{name}` | {v.describes} | {veh.max_speed:g} / {veh.min_speed:g} | "
            f"{veh.time_constant:g} | {'yes' if veh.planar else 'no'} |"
        )
    lines.append("| `none` | a prescribed trajectory (no dynamics) | — | — | — |")
    return "\n".join(lines) + "\n"


def leader_table() -> str:
    """The Markdown table of the leader behaviours (docs/scenarios.md)."""
    lines = ["| `kind` | what | dynamics | legs |", "|---|---|---|---|"]
    for kind, e in LEADERS.items():
        dyn = "prescribed (no model)" if e.prescribed else "steers the model"
        lines.append(f"| `{kind}` | {e.describes} | {dyn} | {'yes' if e.legs else 'no'} |")
    return "\n".join(lines) + "\n"


TABLES: dict[str, Callable[[], str]] = {
    "controllers": controller_table,
    "vehicles": vehicle_table,
    "leaders": leader_table,
}
"""The generated blocks of docs/scenarios.md, between ``<!-- registry:NAME -->``
and ``<!-- registry:end -->``."""


def marker(name: str) -> tuple[str, str]:
    """The begin and end markers of the generated block ``name``."""
    return f"<!-- registry:{name} -->\n", f"<!-- registry:{name} end -->"


def update_docs(text: str) -> str:
    """``text`` (docs/scenarios.md) with every generated block regenerated."""
    for name, make in TABLES.items():
        begin, end = marker(name)
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + begin + make() + end + tail
    return text


if __name__ == "__main__":  # python -m flexfollow.registry docs/scenarios.md
    import sys
    from pathlib import Path

    doc = Path(sys.argv[1])
    doc.write_text(update_docs(doc.read_text(encoding="utf-8")), encoding="utf-8")
