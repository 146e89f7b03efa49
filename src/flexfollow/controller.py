"""The one interface every controller implements, the paper's and the baselines'.

A controller turns (time, own state, leader measurements) into a velocity
set-point for the vehicle's autopilot. It knows nothing of the autopilot's
internals (the paper's premise, Sec. II). Leader behaviours (waypoint
routes, surveys) implement the same protocol and simply ignore ``leader``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, TypeAlias, runtime_checkable

from flexfollow.state import Command, LeaderMeasurement, VehicleState

LeaderInput: TypeAlias = LeaderMeasurement | Sequence[LeaderMeasurement] | None
"""What a controller receives about its leader at one update: nothing new
(None), one measurement, or every measurement that arrived since the last
update (in arrival order, which need not be stamp order)."""


@runtime_checkable
class Controller(Protocol):
    """``update(t, own, leader) -> Command``: the whole controller contract.

    Contract (tests/test_controller_contract.py checks it for every
    controller the package ships): the command is finite, its horizontal
    speed and |ν| never exceed the controller's own limit, and a call with no
    new leader data still returns a command.
    """

    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command: ...
