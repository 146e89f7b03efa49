"""The heading reference model the marine autopilots share.

A third-order low-pass from the commanded heading ψ_t to a smooth desired
heading ψ_d with its rate r_d and acceleration a_d (Fossen 2021, *Handbook of
Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Ch. 12, reference
models: a first-order filter in cascade with a mass-damper-spring)::

    ψ_d / ψ_t = ω³ / ((s + ω)(s² + 2ζωs + ω²))
    ⃛ψ_d = ω³ (ψ_t − ψ_d) − (2ζ + 1) ω² r_d − (2ζ + 1) ω a_d

with the error ψ_t − ψ_d wrapped to (−π, π] so the model turns the short way,
a_d limited to ±a_max and r_d to ±r_max (saturating elements inside the
model, as Fossen's ``refModel3``-style filters do; r_max may change from step
to step, e.g. with speed). ζ = 1 gives (s + ω)³. Integrated by explicit
Euler in sub-steps of at most 0.1/ω, so the filter stays accurate for any
control period. It is the autopilot's internal state, not part of the
vehicle model: it advances once per control step.
"""

from __future__ import annotations

import math

from flexfollow import _checks
from flexfollow.angles import TWO_PI, wrap_pi

MAX_SUBSTEP = 0.1
"""Largest ω h per Euler sub-step [-]."""


class HeadingReference:
    """ψ_d, r_d, a_d of the third-order heading reference model (module docs).

    Args:
        omega: ω [rad/s] > 0, the natural frequency.
        zeta: ζ [-] > 0, the damping of the second-order part.
        accel_max: a_max [rad/s²] > 0 (inf: none).
        where: the owner's name for error messages.
    """

    __slots__ = ("_k1", "_k2", "_k3", "accel", "accel_max", "omega", "psi", "rate", "zeta")

    def __init__(
        self, omega: float, zeta: float = 1.0, accel_max: float = math.inf, *, where: str = ""
    ) -> None:
        prefix = f"{where}." if where else "HeadingReference."
        self.omega = _checks.at_least(f"{prefix}omega", omega, 0.0, strict=True)
        self.zeta = _checks.at_least(f"{prefix}zeta", zeta, 0.0, strict=True)
        if not (isinstance(accel_max, (int, float)) and accel_max > 0.0):
            raise ValueError(f"{prefix}accel_max must be > 0 [rad/s²], got {accel_max!r}")
        self.accel_max = float(accel_max)
        w = self.omega
        self._k1 = (2.0 * self.zeta + 1.0) * w
        self._k2 = self._k1 * w
        self._k3 = w * w * w
        self.psi = 0.0
        """ψ_d [rad] in [0, 2π)."""
        self.rate = 0.0
        """r_d [rad/s]."""
        self.accel = 0.0
        """a_d [rad/s²]."""

    def reset(self, heading: float, rate: float = 0.0) -> None:
        """Start at ``heading`` [rad] turning at ``rate`` [rad/s], no acceleration."""
        self.psi = heading % TWO_PI
        self.rate = rate
        self.accel = 0.0

    def step(self, target: float, h: float, rate_max: float) -> None:
        """Advance by ``h`` [s] ≥ 0 towards ``target`` [rad], |r_d| ≤ ``rate_max``."""
        if not h > 0.0:
            return
        k1, k2, k3 = self._k1, self._k2, self._k3
        amax = self.accel_max
        n_sub = 1 if h * self.omega <= MAX_SUBSTEP else math.ceil(h * self.omega / MAX_SUBSTEP)
        hs = h / n_sub
        psi, r, a = self.psi, self.rate, self.accel
        for _ in range(n_sub):
            jerk = k3 * wrap_pi(target - psi) - k2 * r - k1 * a
            psi += hs * r
            r += hs * a
            a += hs * jerk
            a = -amax if a < -amax else (amax if a > amax else a)
            if r > rate_max:
                r = rate_max
                a = min(a, 0.0)
            elif r < -rate_max:
                r = -rate_max
                a = max(a, 0.0)
        self.psi, self.rate, self.accel = psi % TWO_PI, r, a
