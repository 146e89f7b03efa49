"""Baseline controllers: the follow modes people use today, behind the Controller interface.

Each re-implements, in this project's own code, a behaviour described in
docs/baselines.md, configured from the same
:class:`~flexfollow.Formation` and :class:`~flexfollow.Limits` as the paper's
:class:`~flexfollow.Follower`, so a benchmark can run them side by side:

* :class:`PurePursuit`: pure pursuit of the formation slot.
* :class:`ConstantBearing`: constant-bearing guidance (Breivik & Fossen 2008).
* :class:`ArduPilotFollow`: ArduPilot AP_Follow, ``classic`` (Copter 4.5 /
  Rover 4.5) and ``shaped`` (the Copter 4.6+ estimator).
* :class:`PX4FollowTarget`: PX4 Follow-Target (v1.14 AutoFollowTarget).
* :class:`MoosTrail`: MOOS-IvP BHV_Trail (release 24.8).

Shared helpers live in :mod:`flexfollow.baselines.common`.
"""

from flexfollow.baselines.ardupilot import ArduPilotFollow, ArduPilotMode, ArduPilotParams
from flexfollow.baselines.common import (
    BaselineController,
    LeaderTrack,
    Projected,
    clip_speed,
    formation_body_offset,
    formation_offset,
)
from flexfollow.baselines.moos import MoosTrail, MoosTrailParams
from flexfollow.baselines.pursuit import (
    ConstantBearing,
    ConstantBearingParams,
    PurePursuit,
    PurePursuitParams,
)
from flexfollow.baselines.px4 import PX4FollowTarget, PX4FollowTargetParams

__all__ = [
    "ArduPilotFollow",
    "ArduPilotMode",
    "ArduPilotParams",
    "BaselineController",
    "ConstantBearing",
    "ConstantBearingParams",
    "LeaderTrack",
    "MoosTrail",
    "MoosTrailParams",
    "PX4FollowTarget",
    "PX4FollowTargetParams",
    "Projected",
    "PurePursuit",
    "PurePursuitParams",
    "clip_speed",
    "formation_body_offset",
    "formation_offset",
]
