"""Formation-quality metrics over a simulation result (docs/metrics.md).

Every public function takes a :class:`~flexfollow.sim.world.SimResult` and a
follower's name and states its formula in its docstring; the docstrings are
the specification and ``docs/metrics.md`` collects them with equations.
Units are SI throughout, except angles, which are in degrees like
:class:`~flexfollow.Formation`.

Conventions shared by every metric:

* **Samples without a value are skipped.** The last sample of a run has no
  command and no guidance output (NaN); neither has a step where the
  follower had no leader report. Such samples never count, in either
  direction, towards any statistic.
* **Reference in force.** ``VehicleTrack.reference`` holds (D, Ψ, Φ) for each
  step the controller ran; the value in force at a sample is the last one
  recorded at or before it (so the final sample keeps the last reference).
* **Selection.** Statistics take ``window=(t0, t1)`` (inclusive, seconds) and
  ``phase`` (a :class:`~flexfollow.guidance.Phase`, or None for every phase);
  a sample counts when it satisfies both.
* **Missing results are None**, never NaN: a statistic over no samples, an
  assembly that never happens, a bound the follower cannot reach.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum, StrEnum
from itertools import combinations, pairwise
from typing import Any

import numpy as np

from flexfollow import _checks, angles, defaults
from flexfollow.guidance import Phase
from flexfollow.sim.world import SimResult, VehicleTrack, relative_bearing

__all__ = [
    "COURSE_HOLD_SPEED",
    "DEFAULT_BAND_FRACTION",
    "DEFAULT_BEARING_BAND",
    "DEFAULT_COURSE_SPEED",
    "DEFAULT_DISTANCE_BAND",
    "ClosestApproach",
    "ControlEffort",
    "FollowerMetrics",
    "LegMetrics",
    "Quantity",
    "ReferenceChange",
    "Separation",
    "SpeedSteadiness",
    "Stats",
    "Window",
    "bearing_error",
    "bearing_error_series",
    "closest_approach",
    "control_effort",
    "counts_vertical",
    "course_alignment",
    "course_difference_series",
    "default_window",
    "distance_error",
    "distance_error_series",
    "error_norm",
    "error_vector",
    "first_assembly_time",
    "formation_error",
    "ground_speed",
    "held_course",
    "intercept_time",
    "legs",
    "physical_bound",
    "reference_changes",
    "reference_in_force",
    "separation",
    "settled_time",
    "speed_steadiness",
    "summarize",
    "tolerance_series",
    "wrap_deg",
]

FloatArray = _checks.FloatArray
Window = tuple[float, float]
"""A closed time interval (t0, t1) [s], t0 ≤ t1."""

DEFAULT_BAND_FRACTION = 0.05
"""Settling band as a fraction of the reference step (5 %)."""
DEFAULT_DISTANCE_BAND = 1.0
"""Smallest settling band for a distance step [m]."""
DEFAULT_BEARING_BAND = 2.0
"""Smallest settling band for a bearing step [deg]."""
DEFAULT_COURSE_SPEED = 0.1
"""Speed over ground [m/s] below which a course is undefined (course alignment)."""
COURSE_HOLD_SPEED = 0.3
"""Leader speed [m/s] below which its formation frame keeps the last course
(the formation error and bearing), and below which a leader counts as stopped
for the default evaluation window."""

_SIG_DIGITS = 6


class Quantity(StrEnum):
    """Which formation reference a :class:`ReferenceChange` concerns."""

    DISTANCE = "distance"
    """D [m], measured as the follower-leader distance."""
    BEARING = "bearing"
    """Ψ [deg], measured as the follower's bearing from the leader's course."""


# --------------------------------------------------------------------------- results


def _jsonable(value: Any) -> Any:
    """JSON-safe form: None for missing or non-finite, floats to 6 significant digits."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, Enum):
        return value.value if isinstance(value, StrEnum) else value.name.lower()
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        return float(f"{x:.{_SIG_DIGITS}g}") if math.isfinite(x) else None
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    raise TypeError(f"cannot serialise {type(value).__name__}")


class _ToDict:
    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict: None for missing values, floats to 6 significant digits."""
        out: dict[str, Any] = _jsonable(self)
        return out


@dataclass(frozen=True)
class Stats(_ToDict):
    """Statistics of one scalar series over the selected samples.

    Attributes:
        rms: √(mean x²), or None without samples.
        max_abs: max |x|, or None.
        mean: mean x (signed: a standing bias shows here), or None.
        samples: how many samples counted.
        p95: the 95th percentile of |x| (linear interpolation between order
            statistics, numpy's default), or None.
    """

    rms: float | None
    max_abs: float | None
    mean: float | None
    samples: int
    p95: float | None = None


@dataclass(frozen=True)
class SpeedSteadiness(_ToDict):
    """Follower speed over ground over the selected samples.

    Attributes:
        mean: mean speed [m/s], or None.
        std: population standard deviation of the speed [m/s], or None.
        max_rate: max |Δs/Δt| over consecutive selected samples [m/s²], or None.
        samples: how many samples counted.
    """

    mean: float | None
    std: float | None
    max_rate: float | None
    samples: int


@dataclass(frozen=True)
class ControlEffort(_ToDict):
    """What the controller asked for.

    Attributes:
        mean_acceleration: mean |Δν/Δt| over consecutive commands [m/s²], or None.
        mean_speed: mean |ν| [m/s], or None.
        samples: how many commands counted.
    """

    mean_acceleration: float | None
    mean_speed: float | None
    samples: int


@dataclass(frozen=True)
class ClosestApproach(_ToDict):
    """The smallest distance between two bodies.

    Attributes:
        distance: the minimum distance [m].
        time: when it happened [s].
        a, b: the two bodies' names.
    """

    distance: float
    time: float
    a: str
    b: str


@dataclass(frozen=True)
class Separation(_ToDict):
    """Closest approach between any two bodies of a run, in 3-D and horizontally."""

    closest: ClosestApproach
    horizontal: ClosestApproach


@dataclass(frozen=True)
class ReferenceChange(_ToDict):
    """The response to one change of D or Ψ (see :func:`reference_changes`).

    Attributes:
        quantity: :class:`Quantity` that changed.
        time: the first sample with the new reference [s].
        end: the last sample before the next change, or of the run [s].
        before, after: the old and new reference (m or deg; for a horizontal
            distance, D cos Φ).
        step: after − before (bearing: wrapped to (−180, 180]).
        band: the settling band (m or deg).
        overshoot: largest excursion beyond ``after`` in the step's direction,
            as % of |step|; 0 if none.
        crossings: how many times the quantity passed from one side of the band
            to the other (1: a single overshoot; more: oscillation).
        settling_time: time from ``time`` until the quantity stays within the
            band up to ``end`` [s], or None if it did not settle.
        settled: whether it settled before ``end``.
    """

    quantity: Quantity
    time: float
    end: float
    before: float
    after: float
    step: float
    band: float
    overshoot: float
    crossings: int
    settling_time: float | None
    settled: bool


@dataclass(frozen=True)
class LegMetrics(_ToDict):
    """One leg of a run: the samples between two changes of the formation
    reference or of the leader's route leg (see :func:`legs`).

    Attributes:
        start, end: first and last sample of the leg (within the window) [s].
        reference: (D [m], Ψ [deg], Φ [deg]) in force, or None before any.
        leader_leg: the leader's route leg (0-based), or None.
        assembly_time: from ``start`` until the error first is within ε_f [s],
            or None if it never is on this leg.
        time_in_formation: % of the leg's samples within ε_f, or None.
        error: the counted error after the leg's assembly (RMS, p95, …) [m].
    """

    start: float
    end: float
    reference: tuple[float, float, float] | None
    leader_leg: int | None
    assembly_time: float | None
    time_in_formation: float | None
    error: Stats


@dataclass(frozen=True)
class FollowerMetrics(_ToDict):
    """Everything :func:`summarize` measures for one follower.

    "After assembly" means the samples of the evaluation window from the
    first assembly to the window's end. Errors are from the true leader
    state (:func:`error_vector`), never the controller's estimate.

    Attributes:
        follower, leader: names.
        duration: t_end − t_0 of the run [s].
        window: the evaluation window (t0, t1) [s] (given, or
            :func:`default_window`).
        vertical_counts: whether the vertical part counts as formation error
            (:func:`counts_vertical`; False for a planar follower).
        tolerance: ε_f [m] if given, None for the default max(1 m, 0.05 D).
        assembly_time: :func:`first_assembly_time` from the window's start [s], or None.
        settled_time: :func:`settled_time` over the window [s], or None.
        time_in_formation: % of the window's samples with the error within ε_f.
        formation_error: the counted error after assembly [m] (rms, p95, max).
        horizontal_error: |e_xy| after assembly [m].
        vertical_error: e_z (NED down, signed) after assembly [m]; reported
            even when it does not count.
        distance_error: distance error after assembly [m] (horizontal, against
            D cos Φ, when the vertical does not count).
        bearing_error: bearing error after assembly [deg] (no samples for a
            slot overhead: :func:`bearing_error_series`).
        course_alignment: follower minus leader course after assembly [deg].
        speed: follower speed after assembly.
        effort: control effort over the window.
        leader_distance: closest approach to the leader in the window
            (horizontal when the vertical does not count).
        legs: per leg between reference changes / leader route legs.
        reference_changes: one entry per D or Ψ change.
        u_max: the follower's speed limit [m/s] if given.
        physical_bound: :func:`physical_bound` [s], or None.
        assembly_ratio: assembly_time / physical_bound where that means
            something (see :func:`summarize`), else None.
    """

    follower: str
    leader: str
    duration: float
    window: tuple[float, float]
    vertical_counts: bool
    tolerance: float | None
    assembly_time: float | None
    settled_time: float | None
    time_in_formation: float | None
    formation_error: Stats
    horizontal_error: Stats
    vertical_error: Stats
    distance_error: Stats
    bearing_error: Stats
    course_alignment: Stats
    speed: SpeedSteadiness
    effort: ControlEffort
    leader_distance: ClosestApproach | None
    legs: tuple[LegMetrics, ...]
    reference_changes: tuple[ReferenceChange, ...]
    u_max: float | None
    physical_bound: float | None
    assembly_ratio: float | None


# --------------------------------------------------------------------------- helpers


def wrap_deg(angle: Any) -> Any:
    """Wrap degrees to (−180, 180] (:func:`flexfollow.angles.wrap_deg`, scalar or array)."""
    return angles.wrap_deg(angle)


def _leader_name(result: SimResult, follower: str, leader: str | None) -> str:
    if leader is not None:
        result[leader]  # KeyError naming the bodies if unknown
        return leader
    name = result[follower].leader
    if name is None:
        raise ValueError(f"body {follower!r} has no leader; pass leader=")
    return name


def _window(window: Window | None) -> Window | None:
    if window is None:
        return None
    try:
        t0, t1 = window
    except (TypeError, ValueError):
        raise ValueError(f"window must be (t0, t1), got {window!r}") from None
    t0 = _checks.finite("window t0", t0)
    t1 = _checks.finite("window t1", t1)
    if t1 < t0:
        raise ValueError(f"window must have t0 ≤ t1, got {window!r}")
    return t0, t1


def _phase(phase: Phase | None) -> Phase | None:
    if phase is not None and not isinstance(phase, Phase):
        raise TypeError(f"phase must be a Phase or None, got {phase!r}")
    return phase


def _selection(
    result: SimResult, track: VehicleTrack, window: Window | None, phase: Phase | None
) -> np.ndarray:
    """Boolean mask of samples inside ``window`` and (if given) in ``phase``."""
    t = result.time
    mask = np.ones(t.shape, dtype=bool)
    w = _window(window)
    if w is not None:
        slack = 1e-9 * max(1.0, abs(w[0]), abs(w[1]))
        mask &= (t >= w[0] - slack) & (t <= w[1] + slack)
    p = _phase(phase)
    if p is not None:
        mask &= track.phase == int(p)
    return mask


def _stats(values: FloatArray, mask: np.ndarray) -> Stats:
    v = values[mask & np.isfinite(values)]
    if v.size == 0:
        return Stats(None, None, None, 0)
    a = np.abs(v)
    return Stats(
        rms=float(np.sqrt(np.mean(v * v))),
        max_abs=float(np.max(a)),
        mean=float(np.mean(v)),
        samples=int(v.size),
        p95=float(np.percentile(a, 95.0)),
    )


def reference_in_force(result: SimResult, follower: str) -> FloatArray:
    """(T, 3) reference (D [m], Ψ [deg], Φ [deg]) in force at each sample.

    The last recorded ``reference`` row at or before each sample (forward
    fill); NaN before the first recorded one.
    """
    ref = result[follower].reference
    n = ref.shape[0]
    ok = np.all(np.isfinite(ref), axis=1)
    last = np.maximum.accumulate(np.where(ok, np.arange(n), -1))
    out: FloatArray = np.where((last >= 0)[:, None], ref[np.maximum(last, 0)], np.nan)
    return out


def _interpolate_exit(t0: float, t1: float, m0: float, m1: float) -> float:
    """Time where a margin going from m0 > 0 to m1 ≤ 0 crosses 0 (linear)."""
    return t0 + (t1 - t0) * m0 / (m0 - m1)


# --------------------------------------------------------------------------- series


def held_course(velocity: FloatArray) -> FloatArray:
    """Course over ground atan2(v_E, v_N) [rad], the last one held while the
    horizontal speed is below :data:`COURSE_HOLD_SPEED` (the first sample's
    course until the body first moves)."""
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    course = np.arctan2(velocity[:, 1], velocity[:, 0])
    idx = np.where(speed >= COURSE_HOLD_SPEED, np.arange(course.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out: FloatArray = course[idx]
    return out


def error_vector(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    course: FloatArray | None = None,
) -> FloatArray:
    """(T, 3) formation error E_true − r_f [m] (NED) from the *true* leader state.

    E_true = r_l + 𝐃(D, Ψ, Φ) with the reference in force at each sample and
    the formation frame of the true leader's course over ground (course
    frame, docs/guidance-law.md step 2; the last course is held while the
    leader is slower than 0.3 m/s). NaN where no reference is recorded. This
    never uses the controller's own estimate (its ``error`` l is a
    diagnostic), so a controller cannot look good by mis-estimating its leader.
    ``course`` [rad] per sample replaces that frame (a what-if of the scoring
    convention, ``benchmarks/stopped_frame.py``).
    """
    lead_name = _leader_name(result, follower, leader)
    lead, fol = result[lead_name], result[follower]
    ref = fol.reference
    if course is None:
        course = held_course(lead.velocity)
    psi, phi, d = np.radians(ref[:, 1]), np.radians(ref[:, 2]), ref[:, 0]
    c, s = np.cos(course), np.sin(course)
    a = d * np.cos(phi) * np.cos(psi)  # along x̂ = (c, s, 0)
    b = d * np.cos(phi) * np.sin(psi)  # along ŷ = (−s, c, 0)
    eq = lead.position + np.stack([a * c - b * s, a * s + b * c, -d * np.sin(phi)], axis=1)
    out: FloatArray = eq - fol.position
    return out


def counts_vertical(result: SimResult, follower: str) -> bool:
    """Whether the vertical part of the error counts as formation error.

    The formation asked for decides: a planar follower (the track's
    ``planar``: a surface vehicle told to hold a horizontal formation) is
    judged on the horizontal part only — its leader's depth is not its
    error; any other follower on all three components.
    """
    return not result[follower].planar


def error_norm(
    result: SimResult, follower: str, *, leader: str | None = None, horizontal: bool | None = None
) -> FloatArray:
    """|E_true − r_f| [m] (:func:`error_vector`): the formation error that counts.

    Horizontal for planar followers (:func:`counts_vertical`) unless
    ``horizontal`` says otherwise. NaN where no reference is recorded.
    """
    err = error_vector(result, follower, leader=leader)
    flat = (not counts_vertical(result, follower)) if horizontal is None else horizontal
    out: FloatArray = np.linalg.norm(err[:, :2] if flat else err, axis=1)
    return out


def tolerance_series(result: SimResult, follower: str, eps: float | None = None) -> FloatArray:
    """ε_f [m] at each sample: ``eps`` if given, else max(1 m, 0.05 D) with D in force.

    Samples before any reference get the 1 m floor.
    """
    n = result.time.shape[0]
    if eps is not None:
        return np.full(n, _checks.at_least("eps", eps, 0.0))
    d = reference_in_force(result, follower)[:, 0]
    out: FloatArray = np.fmax(defaults.TOLERANCE_FLOOR, defaults.TOLERANCE_FRACTION * d)
    return out


def distance_error_series(
    result: SimResult, follower: str, *, leader: str | None = None, horizontal: bool = False
) -> FloatArray:
    """Distance error [m]: e_D = |r_f − r_l| − D.

    With ``horizontal``, both sides are horizontal: e_D = |r_f − r_l|_xy − D cos Φ
    (for a surface follower or a planar check of a 3-D formation). NaN before
    the first reference.
    """
    lead = _leader_name(result, follower, leader)
    d = result[follower].position - result[lead].position
    ref = reference_in_force(result, follower)
    target = ref[:, 0]
    if horizontal:
        d = d[:, :2]
        target = target * np.cos(np.radians(ref[:, 2]))
    out: FloatArray = np.linalg.norm(d, axis=1) - target
    return out


def bearing_error_series(
    result: SimResult, follower: str, *, leader: str | None = None
) -> FloatArray:
    """Bearing error [deg]: e_Ψ = wrap(ψ − Ψ) ∈ (−180, 180].

    ψ is the follower's horizontal bearing from the leader, clockwise from
    the leader's course over ground (held while the leader is slower than
    0.3 m/s, as in :func:`error_vector`). NaN where the bearing means
    nothing: where the slot's horizontal distance D cos Φ is below the
    tolerance ε_f (a slot overhead or underneath the leader), and before the
    first reference.
    """
    lead = _leader_name(result, follower, leader)
    d = result[follower].position - result[lead].position
    course = held_course(result[lead].velocity)
    psi = np.degrees(np.mod(np.arctan2(d[:, 1], d[:, 0]) - course, 2.0 * math.pi))
    ref = reference_in_force(result, follower)
    out: FloatArray = wrap_deg(psi - ref[:, 1])
    flat_d = ref[:, 0] * np.cos(np.radians(ref[:, 2]))
    overhead = ~(flat_d >= tolerance_series(result, follower))
    out[overhead] = np.nan
    return out


def course_difference_series(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    min_speed: float = DEFAULT_COURSE_SPEED,
) -> FloatArray:
    """Course difference [deg]: wrap(χ_f − χ_l), χ = atan2(v_E, v_N) the course over ground.

    NaN where either horizontal speed is below ``min_speed`` [m/s] (course undefined).
    """
    lead = _leader_name(result, follower, leader)
    v_lo = _checks.at_least("min_speed", min_speed, 0.0)
    vf, vl = result[follower].velocity, result[lead].velocity
    chi_f = np.degrees(np.arctan2(vf[:, 1], vf[:, 0]))
    chi_l = np.degrees(np.arctan2(vl[:, 1], vl[:, 0]))
    slow = (np.hypot(vf[:, 0], vf[:, 1]) < v_lo) | (np.hypot(vl[:, 0], vl[:, 1]) < v_lo)
    out: FloatArray = np.where(slow, np.nan, wrap_deg(chi_f - chi_l))
    return out


def ground_speed(result: SimResult, name: str, *, horizontal: bool = False) -> FloatArray:
    """Speed over ground [m/s]: |v| (``horizontal``: |v_xy|)."""
    v = result[name].velocity
    out: FloatArray = np.linalg.norm(v[:, :2] if horizontal else v, axis=1)
    return out


# --------------------------------------------------------------------------- metrics


def first_assembly_time(
    result: SimResult, follower: str, *, eps: float | None = None, window: Window | None = None
) -> float | None:
    """Time [s] from the window's start until |e| ≤ ε_f first holds (the assembly).

    e is :func:`error_norm` (the error that counts), ε_f the tolerance of
    :func:`tolerance_series`. With m_k = e_k − ε_f(t_k) over the samples that
    have an error (within ``window`` if given) and j the first sample with
    m_j ≤ 0: T = the zero crossing of m interpolated between j − 1 and j,
    minus the window's start (the run's first sample without a window).
    0 if the first sample is inside; None if no sample is.
    """
    t = result.time
    err = error_norm(result, follower)
    tol = tolerance_series(result, follower, eps)
    idx = np.flatnonzero(
        _selection(result, result[follower], window, None) & np.isfinite(err) & np.isfinite(tol)
    )
    if idx.size == 0:
        return None
    w = _window(window)
    start = float(t[0]) if w is None else w[0]
    margin = err[idx] - tol[idx]
    inside = np.flatnonzero(margin <= 0.0)
    if inside.size == 0:
        return None
    j = int(inside[0])
    if j == 0:
        return max(0.0, float(t[idx[0]]) - start)
    tc = _interpolate_exit(
        float(t[idx[j - 1]]), float(t[idx[j]]), float(margin[j - 1]), float(margin[j])
    )
    return max(0.0, tc - start)


def settled_time(
    result: SimResult, follower: str, *, eps: float | None = None, window: Window | None = None
) -> float | None:
    """Time [s] after which |e| ≤ ε_f holds for the rest of the run (or window).

    With m_k = e_k − ε_f(t_k) over the samples that have an error (within
    ``window`` if given), and j the last sample with m_j > 0:

    T_s = t_j + (t_{j+1} − t_j) · m_j / (m_j − m_{j+1}) − t_start

    (the zero crossing of m, interpolated linearly between samples), where
    t_start is the window's start (the run's first sample without a window).
    0 if no sample is outside; None if the last sample is outside, or there is
    no sample. ε_f defaults to max(1 m, 0.05 D) with D in force at each sample
    (:func:`~flexfollow.guidance.formation_tolerance`). On a run with later
    disturbances (turns, reference changes) this lands after the last of them:
    it is the time the formation *settled for good*, not when it assembled
    (:func:`first_assembly_time`).
    """
    t = result.time
    err = error_norm(result, follower)
    tol = tolerance_series(result, follower, eps)
    mask = _selection(result, result[follower], window, None) & np.isfinite(err)
    idx = np.flatnonzero(mask & np.isfinite(tol))
    if idx.size == 0:
        return None
    w = _window(window)
    start = float(t[0]) if w is None else w[0]
    margin = err[idx] - tol[idx]
    outside = np.flatnonzero(margin > 0.0)
    if outside.size == 0:
        return 0.0
    j = int(outside[-1])
    if j == idx.size - 1:
        return None
    tc = _interpolate_exit(
        float(t[idx[j]]), float(t[idx[j + 1]]), float(margin[j]), float(margin[j + 1])
    )
    return max(0.0, tc - start)


def default_window(result: SimResult, follower: str, *, leader: str | None = None) -> Window:
    """The evaluation window when none is given: from the run's start until
    the leader stops for good.

    t_end = the last sample at which the leader's horizontal speed is at
    least :data:`COURSE_HOLD_SPEED` (0.3 m/s), or the run's end if it never
    moves or is still moving. A leader parked at the end of its route or of
    a recorded track has no course and no formation to keep; the samples
    after it stopped would otherwise dominate the statistics (and the
    minimum distance, as the follower closes in on a parked leader).
    """
    lead = _leader_name(result, follower, leader)
    v = result[lead].velocity
    t = result.time
    moving = np.flatnonzero(np.hypot(v[:, 0], v[:, 1]) >= COURSE_HOLD_SPEED)
    end = float(t[-1]) if moving.size == 0 else float(t[int(moving[-1])])
    return float(t[0]), end


def _boundaries(result: SimResult, follower: str, leader: str) -> list[int]:
    """Sample indices where a leg starts: a change of the reference in force
    (D, Ψ or Φ) or of the leader's route leg (the leader's ``leg``)."""
    ref = reference_in_force(result, follower)
    ok = np.all(np.isfinite(ref), axis=1)
    dref = np.zeros(ref.shape[0], dtype=bool)
    both = ok[1:] & ok[:-1]
    diff = np.abs(ref[1:] - ref[:-1])
    diff[:, 1] = np.abs(wrap_deg(ref[1:, 1] - ref[:-1, 1]))
    dref[1:] = both & np.any(diff > 1e-9, axis=1)
    leg = result[leader].leg.astype(np.int64)
    have = leg >= 0
    filled = np.where(have, np.arange(leg.size), -1)
    np.maximum.accumulate(filled, out=filled)
    held = np.where(filled >= 0, leg[np.maximum(filled, 0)], -1)
    dleg = np.zeros(leg.size, dtype=bool)
    dleg[1:] = (held[1:] != held[:-1]) & (held[:-1] >= 0) & have[1:]
    return np.flatnonzero(dref | dleg).tolist()


def formation_error(
    result: SimResult,
    follower: str,
    *,
    window: Window | None = None,
    phase: Phase | None = None,
) -> Stats:
    """Statistics of the true formation error e = |E_true − r_f| [m]
    (:func:`error_norm`) over samples in ``window`` (and ``phase``, the
    controller's own phase, if given).

    RMS = √(Σe_k²/N), max = max e_k, mean = Σe_k/N over the N selected samples.
    """
    return _stats(error_norm(result, follower), _selection(result, result[follower], window, phase))


def distance_error(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    horizontal: bool = False,
    window: Window | None = None,
    phase: Phase | None = None,
) -> Stats:
    """Statistics of e_D = |r_f − r_l| − D [m] (:func:`distance_error_series`).

    RMS = √(Σe²/N), max = max |e|, mean = Σe/N over the selected samples
    (default: every sample with a reference).
    """
    e = distance_error_series(result, follower, leader=leader, horizontal=horizontal)
    return _stats(e, _selection(result, result[follower], window, phase))


def bearing_error(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    window: Window | None = None,
    phase: Phase | None = None,
) -> Stats:
    """Statistics of e_Ψ = wrap(ψ − Ψ) [deg] (:func:`bearing_error_series`).

    RMS = √(Σe²/N), max = max |e|, mean = Σe/N over the selected samples.
    """
    e = bearing_error_series(result, follower, leader=leader)
    return _stats(e, _selection(result, result[follower], window, phase))


def course_alignment(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    window: Window | None = None,
    phase: Phase | None = Phase.FORMATION,
    min_speed: float = DEFAULT_COURSE_SPEED,
) -> Stats:
    """Statistics of Δχ = wrap(χ_f − χ_l) [deg] (default: in formation).

    χ = atan2(v_E, v_N) is the course over ground; samples where either body
    moves slower than ``min_speed`` are skipped (:func:`course_difference_series`).
    """
    e = course_difference_series(result, follower, leader=leader, min_speed=min_speed)
    return _stats(e, _selection(result, result[follower], window, phase))


def speed_steadiness(
    result: SimResult,
    follower: str,
    *,
    window: Window | None = None,
    phase: Phase | None = Phase.FORMATION,
    horizontal: bool = False,
) -> SpeedSteadiness:
    """Steadiness of the follower's speed over ground s = |v| (default: in formation).

    mean = Σs_k/N, std = √(Σ(s_k − mean)²/N) over the selected samples, and
    max_rate = max |s_{k+1} − s_k| / (t_{k+1} − t_k) over pairs of consecutive
    samples that are both selected [m/s²].
    """
    s = ground_speed(result, follower, horizontal=horizontal)
    mask = _selection(result, result[follower], window, phase) & np.isfinite(s)
    v = s[mask]
    if v.size == 0:
        return SpeedSteadiness(None, None, None, 0)
    pair = mask[:-1] & mask[1:]
    rates = np.abs(np.diff(s))[pair] / np.diff(result.time)[pair]
    return SpeedSteadiness(
        mean=float(np.mean(v)),
        std=float(np.std(v)),
        max_rate=float(np.max(rates)) if rates.size else None,
        samples=int(v.size),
    )


def control_effort(
    result: SimResult,
    follower: str,
    *,
    window: Window | None = None,
    phase: Phase | None = None,
) -> ControlEffort:
    """Effort in the commanded velocity ν (default: over the whole run).

    mean_acceleration = mean |ν_{k+1} − ν_k| / (t_{k+1} − t_k) over pairs of
    consecutive selected samples that both have a command [m/s²];
    mean_speed = mean |ν_k| over the selected samples with a command [m/s].
    """
    nu = result[follower].command
    mask = _selection(result, result[follower], window, phase) & np.all(np.isfinite(nu), axis=1)
    if not mask.any():
        return ControlEffort(None, None, 0)
    pair = mask[:-1] & mask[1:]
    acc = np.linalg.norm(np.diff(nu, axis=0), axis=1)[pair] / np.diff(result.time)[pair]
    return ControlEffort(
        mean_acceleration=float(np.mean(acc)) if acc.size else None,
        mean_speed=float(np.mean(np.linalg.norm(nu[mask], axis=1))),
        samples=int(mask.sum()),
    )


def _closest(time: FloatArray, rel: FloatArray) -> tuple[float, float] | None:
    """Minimum of |rel(t)| with rel linear between samples: (distance, time)."""
    d = np.linalg.norm(rel, axis=1)
    finite = np.isfinite(d)
    if not finite.any():
        return None
    k = int(np.argmin(np.where(finite, d, np.inf)))
    best = (float(d[k]), float(time[k]))
    for i in (k - 1, k):
        if i < 0 or i + 1 >= d.size or not (finite[i] and finite[i + 1]):
            continue
        p, q = rel[i], rel[i + 1] - rel[i]
        qq = float(q @ q)
        if qq == 0.0:
            continue
        s = min(1.0, max(0.0, -float(p @ q) / qq))
        dist = float(np.linalg.norm(p + s * q))
        if dist < best[0]:
            best = (dist, float(time[i] + s * (time[i + 1] - time[i])))
    return best


def closest_approach(
    result: SimResult,
    a: str,
    b: str,
    *,
    horizontal: bool = False,
    window: Window | None = None,
) -> ClosestApproach:
    """Minimum distance between bodies ``a`` and ``b`` and when it happened.

    d_min = min_t |r_a(t) − r_b(t)| (``horizontal``: of the xy part), with the
    relative position taken as linear between samples: around the sample
    minimum k the exact minimum over [t_{k−1}, t_{k+1}] is
    |p + s* q|, p = r_i, q = r_{i+1} − r_i, s* = clip(−p·q/|q|², 0, 1).
    Exact for bodies in straight-line motion. ``window`` restricts the search
    to its samples.
    """
    rel = result[a].position - result[b].position
    if horizontal:
        rel = rel[:, :2]
    if window is not None:
        rel = np.where(_selection(result, result[a], window, None)[:, None], rel, np.nan)
    found = _closest(result.time, rel)
    if found is None:
        raise ValueError(f"bodies {a!r} and {b!r} have no finite positions in the window")
    return ClosestApproach(found[0], found[1], a, b)


def separation(
    result: SimResult, *, names: Sequence[str] | None = None, window: Window | None = None
) -> Separation:
    """Closest approach over every pair of bodies (all of them, or ``names``).

    min over pairs (i, j), i < j, of :func:`closest_approach`, in 3-D and
    horizontally (each with its own time and pair), within ``window`` if given.
    """
    chosen = tuple(result.names if names is None else names)
    for n in chosen:
        result[n]  # KeyError naming the bodies if unknown
    if len(set(chosen)) < 2:
        raise ValueError(f"separation needs at least two bodies, got {list(chosen)!r}")
    pairs = list(combinations(dict.fromkeys(chosen), 2))
    full = min(
        (closest_approach(result, a, b, window=window) for a, b in pairs),
        key=lambda c: c.distance,
    )
    flat = min(
        (closest_approach(result, a, b, horizontal=True, window=window) for a, b in pairs),
        key=lambda c: c.distance,
    )
    return Separation(full, flat)


def intercept_time(offset: Any, velocity: Any, speed: float) -> float | None:
    """Smallest t ≥ 0 with |p + v t| = u t: reach a point moving at v, from offset p, at speed u.

    Squaring gives (|v|² − u²) t² + 2 (p·v) t + |p|² = 0. 0 if p = 0; for
    u = |v| the linear root −|p|²/(2 p·v) when p·v < 0; otherwise the smallest
    non-negative real root, or None (u ≤ |v| and the point is not coming
    towards the start fast enough).
    """
    p = np.asarray(offset, dtype=np.float64)
    v = np.asarray(velocity, dtype=np.float64)
    if p.shape != v.shape or p.ndim != 1 or not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
        raise ValueError(f"offset and velocity must be finite vectors of one shape: {p}, {v}")
    u = _checks.at_least("speed", speed, 0.0, strict=True)
    c = float(p @ p)
    if c == 0.0:
        return 0.0
    a = float(v @ v) - u * u
    b = 2.0 * float(p @ v)
    if abs(a) <= 1e-12 * max(1.0, u * u):
        return -c / b if b < 0.0 else None
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return None
    q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    roots = [r for r in (q / a, c / q if q != 0.0 else math.inf) if math.isfinite(r) and r >= 0.0]
    return min(roots) if roots else None


def physical_bound(
    result: SimResult,
    follower: str,
    u_max: float,
    *,
    leader: str | None = None,
    horizontal: bool = False,
) -> float | None:
    """Shortest time [s] for the follower to reach E in a straight line at u_max.

    E(t) = E_0 + v_E t with v_E the leader's velocity at t_0 and E_0 the first
    recorded equilibrium E(t_k) moved back to t_0 (E_0 = E(t_k) − v_E (t_k − t_0));
    p = E_0 − r_f(t_0). Returns :func:`intercept_time` (p, v_E, u_max): the
    smallest t with |p + v_E t| = u_max t, or None if the follower cannot
    catch up. ``horizontal`` drops z first (surface followers of a diving leader).
    """
    u = _checks.at_least("u_max", u_max, 0.0, strict=True)
    lead = _leader_name(result, follower, leader)
    f = result[follower]
    eq = f.equilibrium
    have = np.flatnonzero(np.all(np.isfinite(eq), axis=1))
    if have.size == 0:
        return None
    k = int(have[0])
    t = result.time
    v_e = result[lead].velocity[0]
    p = eq[k] - v_e * (t[k] - t[0]) - f.position[0]
    if horizontal:
        p, v_e = p[:2], v_e[:2]
    return intercept_time(p, v_e, u)


def _measured(
    result: SimResult, follower: str, leader: str, quantity: Quantity, horizontal: bool
) -> FloatArray:
    if quantity is Quantity.BEARING:
        return relative_bearing(result, follower, leader)
    d = result[follower].position - result[leader].position
    out: FloatArray = np.linalg.norm(d[:, :2] if horizontal else d, axis=1)
    return out


def _step_response(
    time: FloatArray,
    values: FloatArray,
    quantity: Quantity,
    before: float,
    after: float,
    band: float,
) -> tuple[float, int, float | None]:
    """(overshoot %, crossings, settling time from time[0]) of one segment."""
    if quantity is Quantity.BEARING:
        step = float(wrap_deg(after - before))
        err = wrap_deg(values - after)
    else:
        step = after - before
        err = values - after
    ok = np.isfinite(err)
    t, e = time[ok], err[ok]
    if e.size == 0:
        return 0.0, 0, None
    beyond = max(0.0, float(np.max(math.copysign(1.0, step) * e)))
    overshoot = 100.0 * beyond / abs(step)
    side = np.where(e > band, 1, np.where(e < -band, -1, 0))
    side = side[side != 0]
    crossings = int(np.count_nonzero(side[1:] != side[:-1]))
    margin = np.abs(e) - band
    out = np.flatnonzero(margin > 0.0)
    if out.size == 0:
        settle: float | None = 0.0
    elif out[-1] == e.size - 1:
        settle = None
    else:
        j = int(out[-1])
        tc = _interpolate_exit(float(t[j]), float(t[j + 1]), float(margin[j]), float(margin[j + 1]))
        settle = tc - float(time[0])
    return overshoot, crossings, settle


def reference_changes(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    horizontal: bool = False,
    band_fraction: float = DEFAULT_BAND_FRACTION,
    distance_band: float = DEFAULT_DISTANCE_BAND,
    bearing_band: float = DEFAULT_BEARING_BAND,
    boundaries: Sequence[float] = (),
) -> tuple[ReferenceChange, ...]:
    """The response to each change of the D or Ψ reference.

    A change happens at sample k where the recorded reference differs from the
    previous recorded one (Ψ compared modulo 360°); its segment runs to the
    sample before the next change of any of D, Ψ, Φ, or to the run's end, or
    to the sample before the first of ``boundaries`` [s] after the change
    (e.g. the leader's turns, so a turn's transient is not taken for the
    response to the change). For
    each of D and Ψ that changed, with x the measured quantity (distance
    |r_f − r_l| — horizontal against D cos Φ with ``horizontal`` — or bearing ψ
    of :func:`~flexfollow.sim.world.relative_bearing`), x⁺ the new reference,
    Δ = x⁺ − x⁻ the step (bearing wrapped to (−180, 180]) and e = x − x⁺
    (bearing wrapped):

    * band b = max(band_fraction·|Δ|, distance_band or bearing_band);
    * overshoot = 100 · max(0, max_k sgn(Δ)·e_k) / |Δ| [%];
    * crossings: the number of sign changes in the sequence of sides
      (+1 for e > b, −1 for e < −b; samples inside the band dropped);
    * settling time: with j the last sample with |e_j| > b, the interpolated
      time where |e| − b crosses 0 between j and j+1, minus the change time;
      0 if |e| ≤ b throughout; None (not settled) if the segment ends outside.
    """
    lead = _leader_name(result, follower, leader)
    frac = _checks.at_least("band_fraction", band_fraction, 0.0)
    bands = {
        Quantity.DISTANCE: _checks.at_least("distance_band", distance_band, 0.0),
        Quantity.BEARING: _checks.at_least("bearing_band", bearing_band, 0.0),
    }
    ref = result[follower].reference
    t = result.time
    rows = np.flatnonzero(np.all(np.isfinite(ref), axis=1)).tolist()
    starts: list[tuple[int, int]] = []  # (sample of the change, row before it)
    for i0, i1 in pairwise(rows):
        dd = abs(ref[i1, 0] - ref[i0, 0])
        dpsi = abs(float(wrap_deg(ref[i1, 1] - ref[i0, 1])))
        dphi = abs(ref[i1, 2] - ref[i0, 2])
        if max(dd, dpsi, dphi) > 1e-9:
            starts.append((int(i1), int(i0)))
    out: list[ReferenceChange] = []
    series = {q: _measured(result, follower, lead, q, horizontal) for q in Quantity}
    for n, (k, prev) in enumerate(starts):
        end = starts[n + 1][0] - 1 if n + 1 < len(starts) else t.size - 1
        later = [b for b in boundaries if b > t[k]]
        if later:
            end = min(end, max(k, int(np.searchsorted(t, min(later))) - 1))
        seg = slice(k, end + 1)
        old, new = ref[prev], ref[k]
        for q in Quantity:
            if q is Quantity.DISTANCE:
                before, after = float(old[0]), float(new[0])
                if horizontal:
                    before *= math.cos(math.radians(old[2]))
                    after *= math.cos(math.radians(new[2]))
                step = after - before
            else:
                before, after = float(old[1]), float(new[1])
                step = float(wrap_deg(after - before))
            if abs(step) <= 1e-9:
                continue
            band = max(frac * abs(step), bands[q])
            over, crossings, settle = _step_response(t[seg], series[q][seg], q, before, after, band)
            out.append(
                ReferenceChange(
                    quantity=q,
                    time=float(t[k]),
                    end=float(t[end]),
                    before=before,
                    after=after,
                    step=step,
                    band=band,
                    overshoot=over,
                    crossings=crossings,
                    settling_time=settle,
                    settled=settle is not None,
                )
            )
    return tuple(out)


def legs(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    eps: float | None = None,
    window: Window | None = None,
) -> tuple[LegMetrics, ...]:
    """Per-leg metrics: the window cut at every change of the formation
    reference in force and of the leader's route leg.

    For each leg [t_a, t_b]: the first assembly from t_a
    (:func:`first_assembly_time` over the leg), the share of its samples
    within ε_f [%], and the counted error's statistics from that assembly to
    t_b (:class:`Stats`, with p95).
    """
    lead = _leader_name(result, follower, leader)
    t = result.time
    w = _window(window) or (float(t[0]), float(t[-1]))
    inside = _selection(result, result[follower], w, None)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return ()
    cuts = [k for k in _boundaries(result, follower, lead) if idx[0] < k <= idx[-1]]
    edges = [int(idx[0]), *cuts, int(idx[-1]) + 1]
    err = error_norm(result, follower)
    tol = tolerance_series(result, follower, eps)
    ref = reference_in_force(result, follower)
    lead_leg = result[lead].leg
    out = []
    for k0, k1 in pairwise(edges):
        if k1 <= k0:
            continue
        span = (float(t[k0]), float(t[k1 - 1]))
        asm = first_assembly_time(result, follower, eps=eps, window=span)
        e, m = err[k0:k1], tol[k0:k1]
        known = np.isfinite(e) & np.isfinite(m)
        share = 100.0 * float(np.mean(e[known] <= m[known])) if known.any() else None
        mask = np.zeros(t.size, dtype=bool)
        if asm is not None:
            mask[k0:k1] = t[k0:k1] >= span[0] + asm - 1e-9
        r = ref[k0]
        leg_no = int(lead_leg[k0]) if lead_leg[k0] >= 0 else None
        out.append(
            LegMetrics(
                start=span[0],
                end=span[1],
                reference=None
                if not np.all(np.isfinite(r))
                else (float(r[0]), float(r[1]), float(r[2])),
                leader_leg=leg_no,
                assembly_time=asm,
                time_in_formation=share,
                error=_stats(err, mask),
            )
        )
    return tuple(out)


def summarize(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    u_max: float | None = None,
    eps: float | None = None,
    window: Window | None = None,
) -> FollowerMetrics:
    """Every per-follower metric of this module (see :class:`FollowerMetrics`).

    ``window`` is the evaluation window (default :func:`default_window`: the
    run until the leader stops for good). ``u_max`` [m/s] is the follower's
    speed limit (``Limits.u_max``); without it the physical bound and the
    assembly ratio are None. ``eps`` overrides ε_f. Which parts of the error
    count follows :func:`counts_vertical`: a planar follower is measured in
    the horizontal plane (error, distance, bound and closest approach).

    The assembly is the *first* time the counted error is within ε_f, from
    the window's start; the error statistics (RMS, p95, max) are over the
    rest of the window (over the whole window when it never assembles).
    The assembly ratio = assembly_time / physical_bound is given only where
    its denominator means something: the window starts at the run's start,
    the follower starts outside ε_f, and the bound is at least one sample
    interval (a follower that starts in its slot has a
    bound of ~0 s and nothing to assemble).
    """
    lead = _leader_name(result, follower, leader)
    tol = None if eps is None else _checks.at_least("eps", eps, 0.0)
    t = result.time
    w = _window(window) if window is not None else default_window(result, follower, leader=lead)
    assert w is not None
    vertical = counts_vertical(result, follower)
    flat = not vertical
    changes = reference_changes(result, follower, leader=lead, horizontal=flat)
    t_asm = first_assembly_time(result, follower, eps=tol, window=w)
    err = error_norm(result, follower, leader=lead)
    tol_series = tolerance_series(result, follower, tol)
    in_win = _selection(result, result[follower], w, None)
    known = in_win & np.isfinite(err) & np.isfinite(tol_series)
    share = 100.0 * float(np.mean(err[known] <= tol_series[known])) if known.any() else None
    # After assembly; without one, the whole window (how far off it stayed).
    formed: Window = w if t_asm is None else (w[0] + t_asm, w[1])
    after = _selection(result, result[follower], formed, None)
    vec = error_vector(result, follower, leader=lead)
    bound = None
    if u_max is not None:
        bound = physical_bound(result, follower, u_max, leader=lead, horizontal=flat)
    ratio = None
    first = np.flatnonzero(np.isfinite(err) & np.isfinite(tol_series))
    starts_outside = first.size > 0 and err[first[0]] > tol_series[first[0]]
    if (
        t_asm is not None
        and bound is not None
        and bound >= result.sample_dt
        and starts_outside
        and abs(w[0] - float(t[0])) <= 1e-9 * max(1.0, abs(w[0]))
    ):
        ratio = t_asm / bound
    try:
        closest: ClosestApproach | None = closest_approach(
            result, follower, lead, horizontal=flat, window=w
        )
    except ValueError:
        closest = None
    return FollowerMetrics(
        follower=follower,
        leader=lead,
        duration=float(t[-1] - t[0]),
        window=w,
        vertical_counts=vertical,
        tolerance=tol,
        assembly_time=t_asm,
        settled_time=settled_time(result, follower, eps=tol, window=w),
        time_in_formation=share,
        formation_error=_stats(err, after),
        horizontal_error=_stats(np.linalg.norm(vec[:, :2], axis=1), after),
        vertical_error=_stats(vec[:, 2], after),
        distance_error=distance_error(
            result, follower, leader=lead, horizontal=flat, window=formed, phase=None
        ),
        bearing_error=bearing_error(result, follower, leader=lead, window=formed, phase=None),
        course_alignment=course_alignment(result, follower, leader=lead, window=formed, phase=None),
        speed=speed_steadiness(result, follower, window=formed, phase=None, horizontal=flat),
        effort=control_effort(result, follower, window=w),
        leader_distance=closest,
        legs=legs(result, follower, leader=lead, eps=tol, window=w),
        reference_changes=changes,
        u_max=None if u_max is None else float(u_max),
        physical_bound=bound,
        assembly_ratio=ratio,
    )
