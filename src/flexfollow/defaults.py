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


LOG_EPOCH_UTC = "1970-01-01T00:00:00Z"
LOG_END_UTC = "2038-01-19T03:14:07Z"
"""The instants the logs can stamp, from LOG_EPOCH_UTC to this: ROS 2's
``builtin_interfaces/Time`` counts int32 seconds since 1970 (MCAP's own log
times are unsigned nanoseconds since then). A run's t = 0 (``[scenario]
start_utc`` or a recorded track's first fix) plus its duration must lie in
between."""
LOG_END_S = 2**31 - 1
"""LOG_END_UTC as seconds since the Unix epoch."""


def utc_ns(text: str) -> int:
    """An ISO 8601 instant as whole nanoseconds since the Unix epoch (UTC when it
    names no offset; microsecond resolution, as ``datetime``); ValueError if it
    is not one. The one parser of the scenario's ``start_utc``, a recorded
    track's ``utc`` column and the logs' t = 0."""
    from datetime import UTC, datetime, timedelta

    when = datetime.fromisoformat(text)
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return (when - datetime(1970, 1, 1, tzinfo=UTC)) // timedelta(microseconds=1) * 1000
