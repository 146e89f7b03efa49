"""The one interface every controller implements, the paper's and the baselines'.

A controller turns (time, own state, leader measurements) into a velocity
set-point for the vehicle's autopilot. It knows nothing of the autopilot's
internals (the paper's premise, Sec. II). Leader behaviours (waypoint
routes, surveys) implement the same protocol and simply ignore ``leader``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, TypeAlias, runtime_checkable

from numpy.typing import ArrayLike

from flexfollow.parameters import Formation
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


@runtime_checkable
class NeighbourAware(Protocol):
    """A controller that also takes the positions of other vehicles to keep clear of.

    The optional capability the simulator looks for (``accepts_neighbours``)
    before it passes ``neighbours``: (M, 3) NED positions [m] of the bodies a
    follower must avoid (other followers of its formation, for instance).
    :class:`~flexfollow.Follower` and :class:`~flexfollow.safety.SafeController`
    have it.
    """

    accepts_neighbours: bool

    def update(
        self,
        t: float,
        own: VehicleState,
        leader: LeaderInput,
        *,
        neighbours: ArrayLike | Sequence[ArrayLike] = (),
    ) -> Command: ...


@runtime_checkable
class FormationKeeper(Protocol):
    """A controller that holds a formation reference: the optional capability
    the simulator looks for (once per body, at the start of a run) to record the
    reference beside the track (the metrics need it). :class:`~flexfollow.Follower`,
    every baseline and :class:`~flexfollow.safety.SafeController` have it.
    """

    @property
    def formation(self) -> Formation | None:
        """The formation reference now (None: a wrapper around a controller without one)."""
        ...


@runtime_checkable
class Reformable(Protocol):
    """A controller whose formation reference can change during a run: the
    capability a body's schedule needs (``Body(schedule=...)`` refuses a
    controller without it)."""

    def set_formation(self, formation: Formation) -> None:
        """Take a new formation reference (a schedule's change)."""
        ...


@runtime_checkable
class OnRoute(Protocol):
    """A controller that steers along a route of legs (a leader's waypoint route
    or survey): the optional capability the simulator looks for to record the
    leg and to time a schedule's ``leader_leg`` changes."""

    @property
    def active_leg(self) -> int | None:
        """Index of the leg being followed now (None: not on a route)."""
        ...


@runtime_checkable
class Planar(Protocol):
    """A controller that says whether it holds its formation in the horizontal
    plane only (a surface vehicle's): the optional capability the simulator reads
    into each track's ``planar`` (the metrics judge such a follower on its
    horizontal error); without it the vehicle's own flag is taken."""

    planar: bool
