"""Vehicle models (pure ẋ = f(t, x, u, env)), their actuators and autopilots."""

from flexfollow.vehicles.base import Autopilot, Environment, Vehicle, VehicleModel

__all__ = ["Autopilot", "Environment", "Vehicle", "VehicleModel"]
