"""flexfollow: leader-follower formation guidance for mobile robots."""

from flexfollow.parameters import (
    Feedforward,
    Formation,
    FrameKind,
    Gains,
    Limits,
    Repulsion,
    RepulsionKind,
)
from flexfollow.state import Command, Failsafe, FollowerStatus, LeaderMeasurement, VehicleState

__version__ = "0.1.0"

__all__ = [
    "Command",
    "Failsafe",
    "Feedforward",
    "FollowerStatus",
    "Formation",
    "FrameKind",
    "Gains",
    "LeaderMeasurement",
    "Limits",
    "Repulsion",
    "RepulsionKind",
    "VehicleState",
    "__version__",
]
