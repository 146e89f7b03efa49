"""Statistics of the benchmark: confidence intervals over seeds and the verdict rule.

Every cell of the benchmark is a set of runs over the same evaluation seeds
(:data:`~flexfollow.bench.situations.EVALUATION_SEEDS`), and two
configurations in the same column see the same noise, link and disturbance
realisations seed for seed. So:

* a cell reports the mean and its two-sided 95 % **Student-t interval**
  x̄ ± t₀.₉₇₅,ₙ₋₁ · s/√n (s: sample standard deviation). With n = 5 a
  bootstrap (percentile or BCa) has only 126 distinct resamples and is known
  to under-cover at such small n; the t interval is exact for normal errors
  and robust to moderate skew, so it is the honest choice at this n;
* a comparison uses the **paired differences** dₛ = aₛ − bₛ over the seeds
  both have (:func:`paired`), whose t interval removes the variation the two
  share (the seed's own difficulty);
* the **verdict** (:func:`verdict`) of a against b: a collision in any seed
  loses against a configuration without any, and wins against one with
  more; otherwise a wins when the interval of d̄ lies entirely below zero
  and |d̄| ≥ :data:`TIE_FLOOR`, loses when it lies entirely above zero with
  |d̄| ≥ :data:`TIE_FLOOR`, and ties otherwise (the interval straddles 0:
  the seeds cannot tell the two apart).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

T_975 = (
    12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
    2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
    2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
)  # fmt: skip
"""t₀.₉₇₅ for 1-30 degrees of freedom (standard tables, 4 decimals)."""

TIE_FLOOR = 0.01
"""A mean paired difference below this [m] is a tie even when significant:
a centimetre is below what any of the vehicles can hold or measure."""


def t_quantile(df: int) -> float:
    """t₀.₉₇₅ with ``df`` degrees of freedom (:data:`T_975`; beyond 30 the
    Cornish-Fisher expansion z + (z³+z)/(4 df) + (5z⁵+16z³+3z)/(96 df²), z = 1.95996)."""
    if df < 1:
        raise ValueError(f"t_quantile: df must be ≥ 1, got {df!r}")
    if df <= len(T_975):
        return T_975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


@dataclass(frozen=True)
class Interval:
    """Mean of n values with its 95 % t interval (lo, hi); for n = 1 the
    interval is unknown (lo = hi = None)."""

    mean: float
    lo: float | None
    hi: float | None
    n: int

    @property
    def half_width(self) -> float | None:
        return None if self.hi is None else self.hi - self.mean


def mean_ci(values: Sequence[float] | np.ndarray) -> Interval:
    """Mean and 95 % Student-t interval of ``values`` (module docstring).

    Raises:
        ValueError: when ``values`` is empty or holds a non-finite number.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        raise ValueError("mean_ci: values must not be empty")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"mean_ci: values must be finite, got {x.tolist()!r}")
    m = float(np.mean(x))
    if x.size == 1:
        return Interval(m, None, None, 1)
    half = t_quantile(x.size - 1) * float(np.std(x, ddof=1)) / math.sqrt(x.size)
    return Interval(m, m - half, m + half, int(x.size))


def paired(a: Sequence[float], b: Sequence[float]) -> Interval:
    """Mean paired difference a − b with its 95 % t interval (same seeds, same order)."""
    if len(a) != len(b):
        raise ValueError(f"paired: a and b need the same seeds, got {len(a)} and {len(b)} values")
    return mean_ci(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


class Verdict(StrEnum):
    WIN = "win"
    TIE = "tie"
    LOSS = "loss"


def verdict(
    a: Sequence[float],
    b: Sequence[float],
    *,
    a_collisions: int = 0,
    b_collisions: int = 0,
    floor: float = TIE_FLOOR,
) -> Verdict:
    """Win / tie / loss of ``a`` against ``b`` (lower is better; module docstring).

    ``a`` and ``b`` are the per-seed values over the common seeds, in the same
    order; ``*_collisions`` count the seeds in which each collided.
    """
    if a_collisions != b_collisions and (a_collisions == 0 or b_collisions == 0):
        return Verdict.WIN if a_collisions < b_collisions else Verdict.LOSS
    d = paired(a, b)
    if d.lo is None or d.hi is None or abs(d.mean) < floor:
        return Verdict.TIE
    if d.hi < 0.0:
        return Verdict.WIN
    if d.lo > 0.0:
        return Verdict.LOSS
    return Verdict.TIE
