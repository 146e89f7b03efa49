"""Scenario files: a TOML description of a run, validated, turned into :class:`World` s.

>>> from flexfollow.scenario import build_world, load
>>> sc = load("fig5.toml", overrides=["scenario.duration_s=60"])  # doctest: +SKIP
>>> for name in sc.variant_names():  # doctest: +SKIP
...     result = build_world(sc.variant(name)).run(sc.scenario.duration_s)

docs/scenarios.md is the format reference.
"""

from flexfollow.scenario.loading import (
    CONTROLLERS,
    MODELS,
    ControllerBuilder,
    ScenarioError,
    VehicleFactory,
    build_flexfollow,
    build_world,
    load,
    loads,
    run,
    seed_stream,
)
from flexfollow.scenario.schema import FollowConfig, Scenario, VehicleConfig

__all__ = [
    "CONTROLLERS",
    "MODELS",
    "ControllerBuilder",
    "FollowConfig",
    "Scenario",
    "ScenarioError",
    "VehicleConfig",
    "VehicleFactory",
    "build_flexfollow",
    "build_world",
    "load",
    "loads",
    "run",
    "seed_stream",
]
