"""How much a run records, and the limit on it: what :class:`~flexfollow.sim.world.World`
checks before it allocates a run's time series, and what scenario validation
(:mod:`flexfollow.scenario.stability`) checks at the output rate the command keeps.

A run records, per vehicle and kept sample, :data:`RECORDED_FLOATS` float64
series plus the model's state and input vectors and three small integer
series; a tow records :data:`TOW_FLOATS` more floats per sample
(``World``'s recorder, ``_Recorder``). :func:`run_bytes` is that figure; a run
above :data:`MEMORY_LIMIT_BYTES` is refused with it (:func:`memory_problem`).
"""

from __future__ import annotations

from collections.abc import Sequence

from flexfollow.vehicles.base import Vehicle

MEMORY_LIMIT_BYTES = 2 * 1024**3
"""2 GiB: the most a single run may record (docs/scenarios.md, "Ranges")."""

RECORDED_FLOATS = 24
"""float64 values recorded per vehicle and sample besides state and input:
position, velocity, command, error, equilibrium, formation vector and
reference (3 each), heading, yaw rate and look-ahead (1 each)."""
RECORDED_SMALL_BYTES = 4
"""Bytes of integer series per vehicle and sample: status, phase (int8) and leg (int16)."""
TOW_FLOATS = 5
"""float64 values recorded per tow and sample."""


def kept_samples(n_steps: int, every: int) -> int:
    """Samples a run of ``n_steps`` keeps at one every ``every`` steps: steps 0,
    e, 2e, … and the final step (``World.run(output_every=)``)."""
    return n_steps // every + 1 + (1 if n_steps % every else 0)


def run_bytes(n_samples: int, vehicles: Sequence[Vehicle | None], n_tows: int) -> int:
    """Bytes a run keeping ``n_samples`` samples records for these bodies (None: a
    prescribed trajectory, which records no state) and tows."""
    per_sample = 0
    for v in vehicles:
        per_sample += RECORDED_FLOATS * 8 + RECORDED_SMALL_BYTES
        if v is not None:
            per_sample += 8 * (len(v.model.state_names) + len(v.model.input_names))
    per_sample += TOW_FLOATS * 8 * n_tows
    return n_samples * per_sample


def memory_problem(
    n_steps: int, every: int, vehicles: Sequence[Vehicle | None], n_tows: int, advice: str
) -> str | None:
    """Why a run of ``n_steps`` keeping one sample every ``every`` steps would
    record too much (above :data:`MEMORY_LIMIT_BYTES`), ending with ``advice``;
    None when it fits."""
    n = kept_samples(n_steps, every)
    need = run_bytes(n, vehicles, n_tows)
    if need <= MEMORY_LIMIT_BYTES:
        return None
    return (
        f"the run would record {n:,} samples × {len(vehicles)} vehicles ≈ "
        f"{need / 1024**3:.3g} GiB, above the {MEMORY_LIMIT_BYTES / 1024**3:g} GiB limit; "
        f"{advice}"
    )
