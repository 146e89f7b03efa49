"""Can a run be integrated, and does it fit in memory? Checked before it starts.

**Integration stability.** The simulator advances every vehicle model with
one classical RK4 step of ``step_s`` per control step. RK4 is stable for a
linear mode ẋ = λx only while the amplification
R(z) = 1 + z + z²/2 + z³/6 + z⁴/24, z = λ·step, stays within the unit
circle (|z| ≲ 2.8 on the negative real axis). The modes of a model are the
eigenvalues of the Jacobian ∂f/∂x of its dynamics, taken numerically
(central differences) at the state the run starts from and at the model's
top speed, with the actuator input its own autopilot asks for there held
fixed. :func:`max_stable_step` is the largest step for which every mode with
a negative real part is inside the region, with a safety factor of
:data:`STEP_MARGIN`; a larger ``step_s`` is refused (``step_s = 5`` on an
Otter gave a distance RMS of 8.8e31 m before this check). The check is
generic: it needs nothing of a model but its ``derivative``,
``initial_state`` and autopilot.

**Memory** (:mod:`flexfollow.sim.recording`, which ``World.run`` checks too).
A run's time series take :func:`run_bytes`, refused beyond
:data:`MEMORY_LIMIT_BYTES`. The samples are
those a run keeps (:func:`output_every`: ``flexfollow run`` keeps 10 Hz by
default, at most :data:`MAX_SAMPLES` per vehicle), not its steps: a long run
that decimates its outputs fits whatever its number of steps.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from flexfollow.registry import VEHICLES
from flexfollow.sim.recording import (
    MEMORY_LIMIT_BYTES,
    kept_samples,
    memory_problem,
    run_bytes,
)
from flexfollow.state import Command
from flexfollow.vehicles.base import CALM, Vehicle

__all__ = [
    "DEFAULT_OUTPUT_RATE_HZ",
    "MAX_SAMPLES",
    "MEMORY_LIMIT_BYTES",
    "STEP_MARGIN",
    "jacobian_eigenvalues",
    "kept_samples",
    "max_stable_step",
    "memory_problem",
    "output_every",
    "rk4_limit",
    "run_bytes",
]

STEP_MARGIN = 0.8
"""The largest step allowed is this fraction of the RK4 stability limit."""

DEFAULT_OUTPUT_RATE_HZ = 10.0
"""Samples per second kept for the outputs (CSV, metrics, figures) by default."""

MAX_SAMPLES = 200_000
"""Most samples kept per vehicle by default (≈ 5.5 h at 10 Hz): longer runs
get a lower output rate, so memory and file sizes stay bounded."""


def _rk4_stable(z: complex) -> bool:
    return abs(1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))) <= 1.0 + 1e-12


def rk4_limit(eigenvalues: np.ndarray) -> float:
    """The largest step [s] for which RK4 keeps every decaying mode stable (inf if none)."""
    modes = [complex(lam) for lam in eigenvalues if lam.real < 0.0 and abs(lam) > 1e-9]
    if not modes:
        return math.inf

    def stable(h: float) -> bool:
        return all(_rk4_stable(lam * h) for lam in modes)

    lo, hi = 0.0, 2.0 / max(abs(lam) for lam in modes)
    while stable(hi):
        lo, hi = hi, 2.0 * hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def jacobian_eigenvalues(vehicle: Vehicle, speed: float, heading: float = 0.0) -> np.ndarray:
    """Eigenvalues of ∂f/∂x of ``vehicle``'s model at forward ``speed`` [m/s].

    The input is what the model's autopilot commands to hold that speed and
    course from the trimmed initial state; it is held fixed while x varies.
    """
    model = vehicle.model
    x0 = np.asarray(model.initial_state(np.zeros(3), heading, speed), dtype=np.float64)
    state = model.observe(x0, CALM)
    v = speed * np.array([math.cos(heading), math.sin(heading), 0.0])
    setpoint = Command.from_velocity(0.0, v)
    u = np.asarray(vehicle.make_autopilot().command(0.0, 0.05, state, setpoint), dtype=np.float64)
    n = x0.size
    jac = np.empty((n, n))
    for i in range(n):
        h = 1e-6 * max(1.0, abs(float(x0[i])))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += h
        xm[i] -= h
        fp = np.asarray(model.derivative(0.0, xp, u, CALM), dtype=np.float64)
        fm = np.asarray(model.derivative(0.0, xm, u, CALM), dtype=np.float64)
        jac[:, i] = (fp - fm) / (2.0 * h)
    if not np.all(np.isfinite(jac)):
        return np.zeros(0, dtype=complex)
    return np.linalg.eigvals(jac)


@lru_cache(maxsize=64)
def _limit(model_name: str, command_delay: float, speed: float) -> float:
    vehicle = VEHICLES[model_name].factory(command_delay)
    speeds = {round(speed, 9), round(vehicle.max_speed, 9), 0.0}
    return min(rk4_limit(jacobian_eigenvalues(vehicle, s)) for s in sorted(speeds))


def max_stable_step(model_name: str, command_delay: float, speed: float) -> float:
    """The largest ``step_s`` [s] allowed for the registered model ``model_name``
    starting at ``speed`` [m/s]: :data:`STEP_MARGIN` × the RK4 limit of its
    fastest mode at that speed, at rest and at its top speed (cached)."""
    return STEP_MARGIN * _limit(model_name, float(command_delay), float(speed))


def output_every(step_s: float, duration_s: float, rate_hz: float | None) -> int:
    """Steps per kept sample: ``rate_hz`` (default :data:`DEFAULT_OUTPUT_RATE_HZ`,
    never faster than the step), and at most :data:`MAX_SAMPLES` samples
    per vehicle when no rate is given."""
    n_steps = max(1, round(duration_s / step_s))
    rate = DEFAULT_OUTPUT_RATE_HZ if rate_hz is None else rate_hz
    every = max(1, round(1.0 / (rate * step_s)))
    if rate_hz is None:
        every = max(every, math.ceil(n_steps / MAX_SAMPLES))
    return every
