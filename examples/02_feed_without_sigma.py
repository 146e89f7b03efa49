"""A leader feed that says nothing of its accuracy: the estimator's defaults, and learnt.

Many leader feeds carry no σ. The leader filter then assumes 1.5 m and
0.3 m/s of noise, and smooths an exact feed as if it were that noisy. (For a
feed whose errors are correlated over seconds, an EKF's output or raw GNSS,
leave ``adapt_noise`` off: it would learn them too small; docs/guidance-law.md
§5.) Here an Otter follows an
Otter 30 m to port over a 1 Hz link with 0.5 s of latency and 20 % loss,
whose reports are exact but carry no σ, through a 45° turn, twice: with the
defaults, and with ``[vehicles.follow.estimator] adapt_noise = true``, which
learns the feed's noise from its own reports (docs/guidance-law.md §5).
Prints the formation error over 60-400 s and the σ the filter learnt.

Run: .venv/bin/python examples/02_feed_without_sigma.py
"""

from __future__ import annotations

from flexfollow import Follower
from flexfollow.metrics import formation_error
from flexfollow.scenario import build_world, loads

SCENARIO = """
[scenario]
name = "feed_without_sigma"
duration_s = 400.0
step_s = 0.1
seed = 3

[[vehicles]]
name = "leader"
model = "otter"
speed_mps = 1.5
  [vehicles.behaviour]
  kind = "route"
  waypoints_ned_m = [[0.0, 0.0], [300.0, 0.0], [1000.0, 700.0]]
  speed_mps = 1.5
  lookahead_m = 25.0

[[vehicles]]
name = "follower"
model = "otter"
command_delay_s = 0.5
position_ned_m = [-10.0, -35.0, 0.0]
  [vehicles.follow]
  leader = "leader"
  distance_m = 30.0
  bearing_deg = 270.0
    [vehicles.follow.link]
    rate_hz = 1.0
    latency_s = 0.5
    loss = 0.2
    [vehicles.follow.estimator]
    adapt_noise = ADAPT
"""


def main() -> None:
    print(
        f"{'estimator':24s} {'RMS [m]':>8s} {'p95 [m]':>8s} {'σ_p used [m]':>13s} "
        f"{'σ_v used [m/s]':>15s}"
    )
    for adapt in ("false", "true"):
        world = build_world(loads(SCENARIO.replace("ADAPT", adapt)))
        result = world.run(400.0)
        stats = formation_error(result, "follower", window=(60.0, 400.0))
        follower = world.bodies[1].controller
        assert isinstance(follower, Follower)
        sp, sv = follower.estimator.assumed_noise
        label = "learnt (adapt_noise)" if adapt == "true" else "defaults"
        assert stats.rms is not None and stats.p95 is not None
        print(f"{label:24s} {stats.rms:8.2f} {stats.p95:8.2f} {sp:13.3f} {sv:15.4f}")


if __name__ == "__main__":
    main()
