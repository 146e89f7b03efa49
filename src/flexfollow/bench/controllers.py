"""The controllers the benchmark compares, with their defaults and tuning ranges.

Each entry builds a controller from the formation and limits the situation
asks for, the follower's vehicle, plus a flat dict of parameters, so the tuner can search
every controller the same way (same budget, same objective).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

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
from flexfollow.bench.situations import ControllerFactory, VehicleKind
from flexfollow.controller import Controller
from flexfollow.follower import Follower
from flexfollow.parameters import Formation, Gains, Limits
from flexfollow.vehicles.base import Vehicle

Value = float | int | str | bool
Builder = Callable[[Formation, Limits, Vehicle, Mapping[str, Value]], Controller]

ALL_VEHICLES = frozenset(VehicleKind)


@dataclass(frozen=True)
class Entry:
    """A controller in the benchmark.

    Attributes:
        build: makes the controller.
        defaults: its parameters out of the box (upstream defaults for baselines,
            the project's defaults for flexfollow).
        space: tuning range per parameter, (low, high); a search samples
            log-uniformly when low > 0 and high/low ≥ 10, else uniformly.
        vehicles: the vehicle types it suits.
        describes: the upstream behaviour and version it re-implements.
        integer: the parameters of ``space`` that take whole numbers.
        choices: the options of each categorical parameter (its default is
            in ``defaults``); tuned like ``space``.
    """

    build: Builder
    defaults: dict[str, Value]
    space: dict[str, tuple[float, float]]
    vehicles: frozenset[VehicleKind] = ALL_VEHICLES
    describes: str = ""
    integer: frozenset[str] = field(default_factory=frozenset)
    choices: dict[str, tuple[Value, ...]] = field(default_factory=dict)


def _flexfollow(f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, Value]) -> Controller:
    gains = Gains(float(p["k0"]), float(p["kl"]), float(p["kp"]), float(p["ks"]))
    return Follower(f, gains, lim, planar=vehicle.planar, feedforward=str(p["feedforward"]))


def _pure_pursuit(
    f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, Value]
) -> Controller:
    params = PurePursuitParams(
        speed_fraction=float(p["speed_fraction"]), approach_time=float(p["approach_time"])
    )
    return PurePursuit(f, lim, params, planar=vehicle.planar)


def _constant_bearing(
    f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, Value]
) -> Controller:
    params = ConstantBearingParams(
        delta_m=float(p["delta_m"]),
        u_a_max=float(p["u_a_fraction"]) * lim.u_max,
        rotation_feedforward=bool(p["rotation_feedforward"]),
    )
    return ConstantBearing(f, lim, params, planar=vehicle.planar)


def _ardupilot(mode: str) -> Builder:
    def build(f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, Value]) -> Controller:
        params = ArduPilotParams(mode=mode, pos_p=float(p["pos_p"]))
        if mode == "shaped":
            params = replace(params, accel_ne=float(p["accel_ne"]), jerk_ne=float(p["jerk_ne"]))
        return ArduPilotFollow(f, lim, params, planar=vehicle.planar)

    return build


def _px4(f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, Value]) -> Controller:
    params = PX4FollowTargetParams(
        responsiveness=float(p["responsiveness"]), position_gain=float(p["position_gain"])
    )
    return PX4FollowTarget(f, lim, params, planar=vehicle.planar)


def _moos(f: Formation, lim: Limits, vehicle: Vehicle, p: Mapping[str, Value]) -> Controller:
    params = MoosTrailParams(radius=float(p["radius"]), nm_radius=float(p["nm_radius"]))
    return MoosTrail(f, lim, params, planar=vehicle.planar)


MARINE = frozenset({VehicleKind.OTTER, VehicleKind.AUV, VehicleKind.SIMPLE_MARINE})

REGISTRY: dict[str, Entry] = {
    "flexfollow": Entry(
        _flexfollow,
        {"k0": 50.0, "kl": 20.0, "kp": 1.0, "ks": 20.0, "feedforward": "leader"},
        {"k0": (1.0, 100.0), "kl": (0.0, 100.0), "kp": (0.2, 1.0), "ks": (2.0, 60.0)},
        describes="the paper's law (docs/guidance-law.md), project defaults = the paper's gains",
        choices={"feedforward": ("leader", "equilibrium")},
    ),
    "pure_pursuit": Entry(
        _pure_pursuit,
        {"speed_fraction": 1.0, "approach_time": 2.0},
        {"speed_fraction": (0.3, 1.0), "approach_time": (0.5, 20.0)},
        describes="pure pursuit of the formation slot, slowing within u·T of it",
    ),
    "constant_bearing": Entry(
        _constant_bearing,
        {"delta_m": 10.0, "u_a_fraction": 1.0, "rotation_feedforward": False},
        {"delta_m": (1.0, 60.0), "u_a_fraction": (0.2, 1.0)},
        describes="constant-bearing guidance (Breivik & Fossen 2008), U_a,max = u_a_fraction·u_max",
        choices={"rotation_feedforward": (False, True)},
    ),
    "ardupilot_classic": Entry(
        _ardupilot("classic"),
        {"pos_p": 0.1},
        {"pos_p": (0.02, 1.0)},
        describes="ArduPilot AP_Follow classic (Copter/Rover 4.5): v_lead + FOLL_POS_P·error",
    ),
    "ardupilot_shaped": Entry(
        _ardupilot("shaped"),
        {"pos_p": 0.1, "accel_ne": 2.5, "jerk_ne": 5.0},
        {"pos_p": (0.02, 1.0), "accel_ne": (0.5, 5.0), "jerk_ne": (1.0, 20.0)},
        describes="ArduPilot AP_Follow 4.6+: accel/jerk-shaped target, offset feed-forward",
    ),
    "px4": Entry(
        _px4,
        {"responsiveness": 0.1, "position_gain": 0.95},
        {"responsiveness": (0.05, 0.95), "position_gain": (0.2, 2.0)},
        vehicles=frozenset({VehicleKind.MULTIROTOR}),
        describes="PX4 Follow-Target (v1.14): α-β-γ filter, jerk-limited orbit angle (multirotors)",
    ),
    "moos_trail": Entry(
        _moos,
        {"radius": 5.0, "nm_radius": 20.0},
        {"radius": (1.0, 20.0), "nm_radius": (5.0, 60.0)},
        vehicles=MARINE,
        describes="MOOS-IvP BHV_Trail (release 24.8): closing / proportional / shadow (marine)",
    ),
}


def make_factory(name: str, params: Mapping[str, Value]) -> ControllerFactory:
    """A factory for the situation builder: the registry entry with ``params``
    over its defaults."""
    try:
        entry = REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown benchmark controller {name!r}; known: {', '.join(REGISTRY)}"
        ) from None
    unknown = set(params) - set(entry.defaults)
    if unknown:
        raise ValueError(f"controller {name!r} has no parameters {sorted(unknown)}")
    merged = {**entry.defaults, **params}

    def factory(f: Formation, lim: Limits, vehicle: Vehicle) -> Controller:
        return entry.build(f, lim, vehicle, merged)

    return factory
