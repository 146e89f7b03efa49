"""Defaults shared by every controller, written once.

* :data:`TIMEOUT` — 3 s without leader data before a controller reports the
  leader ``lost`` and falls back to its failsafe. ArduPilot's FOLL_TIMEOUT
  and PX4 Follow-Target's estimator timeout are both 3 s (docs/baselines.md),
  and the paper's follower uses the same figure so the benchmark compares
  like with like.
* :data:`STALE_AFTER` — 1 s without data before the status reads
  ``predicting`` (a status convention of this project only).
* :func:`formation_tolerance` — ε_f = max(1 m, 0.05 D), how close to its slot
  a follower counts as in formation (docs/guidance-law.md, step 9), for the law,
  the metrics and the benchmark alike.
* :data:`STEP` — the simulator's step, 0.05 s (20 Hz, the rate the vehicle
  models' autopilots are tuned at), for a World, a single vehicle's run and a
  scenario's ``step_s``.
"""

from __future__ import annotations

TIMEOUT = 3.0
"""[s] without leader data before ``lost``."""

STALE_AFTER = 1.0
"""[s] without leader data before ``predicting``."""

TOLERANCE_FLOOR = 1.0
"""[m] the smallest default formation tolerance ε_f."""

TOLERANCE_FRACTION = 0.05
"""ε_f as a fraction of the formation distance D, above the floor."""


def formation_tolerance(distance: float) -> float:
    """ε_f [m] = max(:data:`TOLERANCE_FLOOR`, :data:`TOLERANCE_FRACTION` · ``distance`` [m])."""
    return max(TOLERANCE_FLOOR, TOLERANCE_FRACTION * distance)


STEP = 0.05
"""[s] the simulator's default step."""
