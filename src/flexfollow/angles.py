"""The one angle-wrapping primitive: every angle difference lands in (−π, π].

Radians and degrees, scalars and arrays, share one half-open interval so a
difference of exactly half a turn always reads +π (+180°), never −π, in
every module. ``wrap_2pi`` gives headings and courses in [0, 2π).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """``angle`` [rad] wrapped to (−π, π]; an angle already inside is returned exactly."""
    if -math.pi < angle <= math.pi:
        return angle
    return math.pi - (math.pi - angle) % TWO_PI


def wrap_2pi(angle: float) -> float:
    """``angle`` [rad] wrapped to [0, 2π)."""
    out = angle % TWO_PI
    return 0.0 if out == TWO_PI else out  # (-1e-17) % 2π rounds to 2π


def wrap_deg(angle: Any) -> Any:
    """``angle`` [deg] wrapped to (−180, 180], scalar or array (a float array back)."""
    return 180.0 - np.mod(180.0 - np.asarray(angle, dtype=np.float64), 360.0)
