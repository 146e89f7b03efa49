"""Defaults shared by every controller, written once.

* :data:`TIMEOUT` — 3 s without leader data before a controller reports the
  leader ``lost`` and falls back to its failsafe. ArduPilot's FOLL_TIMEOUT
  and PX4 Follow-Target's estimator timeout are both 3 s (docs/baselines.md),
  and the paper's follower uses the same figure so the benchmark compares
  like with like.
* :data:`STALE_AFTER` — 1 s without data before the status reads
  ``predicting`` (a status convention of this project only).
"""

from __future__ import annotations

TIMEOUT = 3.0
"""[s] without leader data before ``lost``."""

STALE_AFTER = 1.0
"""[s] without leader data before ``predicting``."""
