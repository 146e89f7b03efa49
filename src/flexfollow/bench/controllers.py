"""The controllers the benchmark compares: :data:`flexfollow.registry.CONTROLLERS`.

A thin re-export, so the benchmark, scenario files and docs share one list:
each :class:`Entry` builds a controller from the formation and limits the
situation asks for, the follower's vehicle and a flat dict of parameters,
so the tuner can search every controller the same way (same budget, same
objective). See :class:`flexfollow.registry.Entry` for the fields, including
``choices`` (categorical parameters: feed-forwards, frames).
"""

from __future__ import annotations

from flexfollow.registry import (
    ALL_VEHICLES,
    CONTROLLERS,
    MARINE,
    Builder,
    Entry,
    Param,
    ParamValue,
    make_factory,
)

REGISTRY = CONTROLLERS
"""Every controller by name (the same dict as :data:`flexfollow.registry.CONTROLLERS`)."""

__all__ = [
    "ALL_VEHICLES",
    "MARINE",
    "REGISTRY",
    "Builder",
    "Entry",
    "Param",
    "ParamValue",
    "make_factory",
]
