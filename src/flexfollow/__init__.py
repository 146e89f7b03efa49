"""flexfollow: leader-follower formation guidance for mobile robots.

The core (this package's top level, :mod:`~flexfollow.geometry`,
:mod:`~flexfollow.guidance`, :mod:`~flexfollow.estimation`,
:mod:`~flexfollow.avoidance`, :mod:`~flexfollow.follower`) needs only numpy,
so it runs on a robot's onboard computer; :mod:`flexfollow.sim` and
:mod:`flexfollow.vehicles` are the simulator.
"""

from flexfollow.controller import Controller, LeaderInput
from flexfollow.estimation import (
    EstimatorConfig,
    LeaderEstimate,
    LeaderEstimator,
    MeasurementVerdict,
)
from flexfollow.follower import Follower
from flexfollow.guidance import DirectionSource, Guidance, Phase, guidance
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
    RepulsionKind,
    VehicleResponse,
)
from flexfollow.safety import SafeController, SafetyConfig
from flexfollow.state import (
    Command,
    Failsafe,
    FollowerStatus,
    LeaderMeasurement,
    SafetyAction,
    VehicleState,
)

__version__ = "0.1.0"

__all__ = [
    "Command",
    "Controller",
    "DirectionSource",
    "EstimatorConfig",
    "Failsafe",
    "Feedforward",
    "Follower",
    "FollowerStatus",
    "Formation",
    "FrameKind",
    "Gains",
    "Guidance",
    "IntegralAction",
    "LeaderEstimate",
    "LeaderEstimator",
    "LeaderInput",
    "LeaderMeasurement",
    "Limits",
    "LookAhead",
    "MeasurementVerdict",
    "Phase",
    "Profile",
    "Repulsion",
    "RepulsionKind",
    "SafeController",
    "SafetyAction",
    "SafetyConfig",
    "VehicleResponse",
    "VehicleState",
    "__version__",
    "guidance",
]
