"""Scenario files: a TOML description of a run, validated, turned into :class:`World` s.

>>> from flexfollow.scenario import build_world, load
>>> sc = load("fig5.toml", overrides=["scenario.duration_s=60"])  # doctest: +SKIP
>>> for name in sc.variant_names():  # doctest: +SKIP
...     result = build_world(sc.variant(name)).run(sc.scenario.duration_s)

docs/scenarios.md is the format reference. The package is split by job:

* :mod:`~flexfollow.scenario.fields` — field types with physical ranges;
* :mod:`~flexfollow.scenario.behaviours` — leader behaviour tables;
* :mod:`~flexfollow.scenario.schema` — the rest of the schema;
* :mod:`~flexfollow.scenario.overrides` — ``key.path=value`` assignments;
* :mod:`~flexfollow.scenario.errors` — key paths, TOML positions, messages;
* :mod:`~flexfollow.scenario.reading` — :func:`load` / :func:`loads`, variants;
* :mod:`~flexfollow.scenario.building` — :func:`build_world`, seeds;
* :mod:`~flexfollow.scenario.stability` — step and memory checks.

The names below are imported on first use, so :mod:`flexfollow.registry`
can import the behaviour tables without loading the whole package.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flexfollow.scenario.building import build_world, run, seed_stream
    from flexfollow.scenario.errors import ScenarioError
    from flexfollow.scenario.reading import load, loads
    from flexfollow.scenario.schema import FollowConfig, Scenario, VehicleConfig

_WHERE = {
    "build_world": "building",
    "run": "building",
    "seed_stream": "building",
    "ScenarioError": "errors",
    "load": "reading",
    "loads": "reading",
    "FollowConfig": "schema",
    "Scenario": "schema",
    "VehicleConfig": "schema",
}

__all__ = [
    "FollowConfig",
    "Scenario",
    "ScenarioError",
    "VehicleConfig",
    "build_world",
    "load",
    "loads",
    "run",
    "seed_stream",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'flexfollow.scenario' has no attribute {name!r}")
    return getattr(importlib.import_module(f"flexfollow.scenario.{module}"), name)
