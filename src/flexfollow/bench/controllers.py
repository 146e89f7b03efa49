"""The controllers the benchmark compares, with their defaults and tuning ranges.

Each entry builds a controller from the formation, limits and planarity the
situation asks for plus a flat dict of parameters, so the tuner can search
every controller the same way (same budget, same objective).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from flexfollow.bench.situations import ControllerFactory, VehicleKind
from flexfollow.controller import Controller
from flexfollow.follower import Follower
from flexfollow.parameters import Formation, Gains, Limits

Builder = Callable[[Formation, Limits, bool, Mapping[str, float]], Controller]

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
    """

    build: Builder
    defaults: dict[str, float]
    space: dict[str, tuple[float, float]]
    vehicles: frozenset[VehicleKind] = ALL_VEHICLES
    describes: str = ""
    integer: frozenset[str] = field(default_factory=frozenset)


def _flexfollow(f: Formation, lim: Limits, planar: bool, p: Mapping[str, float]) -> Controller:
    return Follower(f, Gains(p["k0"], p["kl"], p["kp"], p["ks"]), lim, planar=planar)


REGISTRY: dict[str, Entry] = {
    "flexfollow": Entry(
        _flexfollow,
        {"k0": 50.0, "kl": 20.0, "kp": 1.0, "ks": 20.0},
        {"k0": (1.0, 100.0), "kl": (0.0, 100.0), "kp": (0.2, 1.0), "ks": (2.0, 60.0)},
        describes="the paper's law (docs/guidance-law.md), project defaults = the paper's gains",
    ),
}


def make_factory(name: str, params: Mapping[str, float]) -> ControllerFactory:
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

    def factory(f: Formation, lim: Limits, planar: bool) -> Controller:
        return entry.build(f, lim, planar, merged)

    return factory
