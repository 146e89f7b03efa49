"""The stateless law in a few lines: one call, one velocity set-point.

Run: .venv/bin/python examples/00_guidance_call.py
"""

import numpy as np

from flexfollow import Formation, Gains, Limits, guidance

g = guidance(
    follower_position=np.array([-120.0, 40.0, 0.0]),  # NED [m]
    leader_position=np.array([0.0, 0.0, 0.0]),
    leader_velocity=np.array([1.3, 0.75, 0.0]),  # 1.5 m/s on course 30°
    formation=Formation(distance=30.0, bearing_deg=270.0),  # 30 m to port
    gains=Gains.paper(),  # k0 = 50 m, kl = 20 m, kp = 1, ks = 20 m
    limits=Limits(u_max=3.0),
    planar=True,
)
speed = np.linalg.norm(g.velocity)
print(f"ν = {np.round(g.velocity, 3)} m/s (|ν| = {speed:.2f}), phase {g.phase.name}")
assert speed <= 3.0 + 1e-12  # |ν| ≤ u_max (to rounding)
