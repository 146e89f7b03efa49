"""Simulation: integration, world, leaders, disturbances and links."""
