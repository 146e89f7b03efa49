"""The physical limit of a benchmark column: an offline optimal follower.

The oracle knows the leader's whole future and the follower's motion
envelope, and solves one optimal control problem per column: minimise the
benchmark's own score — the mean of e(t)² = |E_true(t) − r_f(t)|² over the
column's evaluation window (:mod:`flexfollow.bench.runner`; E_true is the
slot of the *true* leader, :func:`flexfollow.metrics.error_norm`) — subject
to the follower's speed, acceleration and turn-rate envelope, the set-point
delay and a keep-out circle of the column's collision radius around the
leader. Its RMS is a lower bound on every controller's RMS in that column
(docs/benchmark-oracle.md says why, and where that argument is approximate).

What the oracle commands: a follower that talks to its autopilot through
velocity set-points can only move the way autopilot + vehicle let it. The
oracle therefore plans the *motion* the closed loop can fly — a point mass
whose water-relative velocity w = v − c (c: the water current; 0 for the
multirotor, whose velocity loop holds velocity over ground) stays inside the
envelope identified from the vehicle's own closed-loop step responses
(:func:`identify`):

    ṗ = v,  v̇ = a  (a piecewise constant over steps of h),
    |w| ≤ w_max,  |w| ≥ w_min (AUVs),
    −a_dec ≤ a·ŵ ≤ a_acc,  |a × ŵ| ≤ min(a_lat, ω_max |w|),   (heading vehicles)
    |a| ≤ a_max,                                                (multirotor)
    |p − r_l| ≥ R_keep-out,   a = 0 for t < the set-point delay.

Every limit is the largest value the simulated closed loop showed in its step
responses, times a margin (:data:`MARGIN`), so the set of motions is a
relaxation of what any set-point sequence through the real autopilot and
vehicle can produce: the reduced model is deliberately more agile than the
vehicle, never less. With the leader's future known, the set-point delay
only fixes the first δ seconds (any later command can be issued δ early).

Discretisation: nodes every h = 0.5 s, exact double-integrator steps, the
envelope and keep-out imposed at the nodes (|w|² is convex in t within a
step, so the speed bound holds between nodes too), the objective evaluated
exactly on the simulator's 0.05 s samples of the window, plus a tiny
penalty on ∫|a|² (:data:`SMOOTHING`) that removes chattering arcs. Solved
with CasADi (exact derivatives) and IPOPT, starting from a feasible chase of
the slot (:func:`chase`), or from the reference run's track if that fails.

Regenerate the stored values for the current suite version::

    python -m flexfollow.bench.oracle            # all columns → oracle_v<SUITE_VERSION>.json
    python -m flexfollow.bench.oracle --docs docs/benchmark-oracle.md   # its tables
    python -m flexfollow.bench.oracle --vehicle otter --situation sharp_turn
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow.bench.situations import (
    PROFILES,
    SUITE_VERSION,
    Situation,
    VehicleKind,
    build_case,
)
from flexfollow.controller import Controller
from flexfollow.follower import Follower
from flexfollow.parameters import Formation, Gains, Limits
from flexfollow.sim.leaders import Scripted, ScriptEntry
from flexfollow.sim.world import Body, SimResult, World
from flexfollow.vehicles.base import Vehicle

FloatArray = np.ndarray

MARGIN = 1.15
"""Factor on every identified acceleration and turn-rate limit (and 1 + (MARGIN − 1)/5
on the top speed): the envelope errs on the agile side, so the oracle stays a lower bound."""

STEP = 0.5
"""Node spacing h [s] of the discretisation."""

SMOOTHING = 1e-5
"""Weight [s⁴] of the mean |a|² added to the objective (conditioning only; see :func:`solve`)."""

HOLONOMIC = frozenset({VehicleKind.MULTIROTOR})
"""Vehicles whose velocity can turn without a heading change (no turn-rate limit)."""

OUT = Path(__file__).with_name(f"oracle_v{SUITE_VERSION}.json")
"""Where the stored values of the current suite version live."""

MODEL = (
    "reduced: point mass inside the envelope identified from the closed-loop "
    "step responses of the simulator's vehicle + autopilot"
)


@dataclass(frozen=True)
class Envelope:
    """What the closed loop (autopilot + vehicle) can do, water-relative (SI).

    Attributes:
        v_max: top speed [m/s]; v_min: slowest speed it holds [m/s] (0: can stop).
        a_acc, a_dec: along-track acceleration / deceleration limits [m/s²].
        a_lat: lateral acceleration limit [m/s²].
        turn_rate: course-rate limit ω_max [rad/s] (``math.inf`` for holonomic).
        a_max: limit on |a| [m/s²] (``math.inf`` where the along/lateral limits apply).
    """

    v_max: float
    v_min: float
    a_acc: float
    a_dec: float
    a_lat: float
    turn_rate: float
    a_max: float

    def __post_init__(self) -> None:
        for name in ("v_max", "a_acc", "a_dec", "a_lat", "turn_rate", "a_max"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"Envelope.{name} must be > 0, got {value!r}")
        if not 0.0 <= self.v_min < self.v_max:
            raise ValueError(
                f"Envelope.v_min must be in [0, v_max={self.v_max!r}), got {self.v_min!r}"
            )


@dataclass(frozen=True)
class Problem:
    """One oracle problem on the simulator's sample grid (horizontal, NED).

    Attributes:
        time: (T,) sample times [s], from 0, evenly spaced.
        slot: (T, 2) E_true: where the follower should be [m].
        leader: (T, 2) the true leader position [m] (for the keep-out).
        window: (t0, t1) evaluation window [s].
        start_position, start_velocity: (2,) follower start [m], [m/s].
        envelope: the follower's :class:`Envelope`.
        drift: (2,) water current [m/s] (the envelope holds for v − drift).
        delay: set-point delay [s]: the start velocity is held until then.
        keep_out: radius [m] around the leader the follower must stay out of.
    """

    time: FloatArray
    slot: FloatArray
    leader: FloatArray
    window: tuple[float, float]
    start_position: FloatArray
    start_velocity: FloatArray
    envelope: Envelope
    drift: FloatArray
    delay: float = 0.0
    keep_out: float = 0.0
    guess_position: FloatArray | None = None
    """(T, 2) optional initial guess of the follower track [m]."""

    def __post_init__(self) -> None:
        t = np.asarray(self.time, dtype=np.float64)
        n = t.shape[0]
        if t.ndim != 1 or n < 3 or not np.all(np.diff(t) > 0.0):
            raise ValueError("Problem.time must be a strictly increasing (T,) array, T ≥ 3")
        for name in ("slot", "leader"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (n, 2) or not np.all(np.isfinite(a)):
                raise ValueError(f"Problem.{name} must be a finite ({n}, 2) array, got {a.shape}")
        t0, t1 = self.window
        if not (t[0] <= t0 < t1 <= t[-1] + 1e-9):
            raise ValueError(f"Problem.window must lie in [{t[0]}, {t[-1]}], got {self.window!r}")
        if self.delay < 0.0 or self.keep_out < 0.0:
            raise ValueError(
                f"Problem.delay and keep_out must be ≥ 0, got {self.delay!r}, {self.keep_out!r}"
            )


@dataclass(frozen=True)
class Solution:
    """The oracle's answer.

    Attributes:
        rms, p95: RMS and 95th percentile of e over the window [m].
        min_separation: smallest horizontal distance to the leader, whole run [m].
        status: IPOPT's return status; success: whether IPOPT converged.
        iterations: IPOPT iterations; wall_time: solve time [s].
        position, velocity: (T, 2) the oracle's track on the sample grid.
    """

    rms: float
    p95: float
    min_separation: float
    status: str
    success: bool
    iterations: int
    wall_time: float
    position: FloatArray
    velocity: FloatArray


def solve(problem: Problem, step: float = STEP, smoothing: float | None = None) -> Solution:
    """Solve ``problem`` with IPOPT (module docstring: model and discretisation).

    Raises:
        ImportError: CasADi is not installed (``pip install flexfollow[oracle]``).
    """
    try:
        import casadi as ca
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "the oracle needs CasADi: pip install 'flexfollow[oracle]', or in a clone of "
            "the repository pip install -c constraints.txt '.[oracle]'"
        ) from exc

    start = time.perf_counter()
    t = np.asarray(problem.time, dtype=np.float64)
    env = problem.envelope
    h = float(step)
    k_nodes = math.ceil((t[-1] - t[0]) / h - 1e-9)
    nodes = t[0] + h * np.arange(k_nodes + 1)
    # decision vector: P (K+1, 2), V (K+1, 2), A (K, 2)
    npv = 2 * (k_nodes + 1)
    x = ca.SX.sym("x", 2 * npv + 2 * k_nodes)
    px, py = x[0:npv:2], x[1:npv:2]
    vx, vy = x[npv : 2 * npv : 2], x[npv + 1 : 2 * npv : 2]
    ax, ay = x[2 * npv :: 2], x[2 * npv + 1 :: 2]

    g: list[Any] = []
    lbg: list[float] = []
    ubg: list[float] = []

    def add(expr: Any, lo: float, hi: float) -> None:
        g.append(expr)
        size = int(expr.shape[0])
        lbg.extend([lo] * size)
        ubg.extend([hi] * size)

    k = slice(0, k_nodes)
    k1 = slice(1, k_nodes + 1)
    add(px[k1] - px[k] - h * vx[k] - 0.5 * h * h * ax, 0.0, 0.0)
    add(py[k1] - py[k] - h * vy[k] - 0.5 * h * h * ay, 0.0, 0.0)
    add(vx[k1] - vx[k] - h * ax, 0.0, 0.0)
    add(vy[k1] - vy[k] - h * ay, 0.0, 0.0)

    cx, cy = float(problem.drift[0]), float(problem.drift[1])
    wx, wy = vx - cx, vy - cy
    add(wx * wx + wy * wy, -math.inf if env.v_min <= 0.0 else env.v_min**2, env.v_max**2)
    wxk, wyk = wx[k], wy[k]
    w2 = wxk * wxk + wyk * wyk
    wn = ca.sqrt(w2 + 1e-4)
    along = ax * wxk + ay * wyk  # a·w = a_along |w|
    cross = wxk * ay - wyk * ax  # w × a = a_lat |w|
    if math.isfinite(env.a_max):
        add(ax * ax + ay * ay, -math.inf, env.a_max**2)
    if math.isfinite(env.a_acc) or math.isfinite(env.a_dec):
        add(along - env.a_acc * wn, -math.inf, 0.0)
        add(along + env.a_dec * wn, 0.0, math.inf)
    if math.isfinite(env.a_lat):
        add(cross * cross - (env.a_lat**2) * w2, -math.inf, 0.0)
    if math.isfinite(env.turn_rate):
        add(cross * cross - (env.turn_rate**2) * w2 * w2, -math.inf, 0.0)
    if problem.keep_out > 0.0:
        lead = _interp(t, problem.leader, nodes)
        dx, dy = px - lead[:, 0], py - lead[:, 1]
        add(dx * dx + dy * dy, problem.keep_out**2, math.inf)

    # bounds: start state fixed, accelerations zero while the delay holds them
    lbx = np.full(x.shape[0], -math.inf)
    ubx = np.full(x.shape[0], math.inf)
    p0 = np.asarray(problem.start_position, dtype=np.float64)
    v0 = np.asarray(problem.start_velocity, dtype=np.float64)
    lbx[0:2] = ubx[0:2] = p0
    lbx[npv : npv + 2] = ubx[npv : npv + 2] = v0
    held = int(np.count_nonzero(nodes[:-1] < problem.delay - 1e-9))
    lbx[2 * npv : 2 * npv + 2 * held] = 0.0
    ubx[2 * npv : 2 * npv + 2 * held] = 0.0

    # objective: mean squared error on the window's samples, exact within steps
    t0, t1 = problem.window
    w = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    ts = t[w]
    idx = np.minimum(((ts - t[0]) / h + 1e-9).astype(int), k_nodes - 1)
    s = ts - nodes[idx]
    slot = np.asarray(problem.slot, dtype=np.float64)[w]
    sel = _selector(idx, k_nodes + 1)
    sel_a = _selector(idx, k_nodes)
    sd, sdd = ca.DM(s), ca.DM(0.5 * s * s)
    fx = ca.mtimes(sel, px) + sd * ca.mtimes(sel, vx) + sdd * ca.mtimes(sel_a, ax)
    fy = ca.mtimes(sel, py) + sd * ca.mtimes(sel, vy) + sdd * ca.mtimes(sel_a, ay)
    ex, ey = fx - ca.DM(slot[:, 0]), fy - ca.DM(slot[:, 1])
    objective = (ca.sumsqr(ex) + ca.sumsqr(ey)) / float(ts.size)
    # a tiny penalty on ∫|a|² removes the chattering (Fuller) arcs of a
    # bounded-acceleration tracking problem; it can raise the mean squared
    # error by at most SMOOTHING · mean |a|² (module docstring)
    eps = SMOOTHING if smoothing is None else smoothing
    objective += eps * (ca.sumsqr(ax) + ca.sumsqr(ay)) * h / float(t[-1] - t[0])

    x0 = _guess(problem, t, nodes, h)
    nlp = {"x": x, "f": objective, "g": ca.vertcat(*g)}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.max_iter": 3000,
        "ipopt.tol": 1e-8,
        "ipopt.acceptable_tol": 1e-6,
        "ipopt.mu_strategy": "adaptive",
        "ipopt.sb": "yes",
    }
    solver = ca.nlpsol("oracle", "ipopt", nlp, opts)
    res = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.array(lbg), ubg=np.array(ubg))
    stats = solver.stats()
    xs = np.asarray(res["x"], dtype=np.float64).ravel()
    pos, vel = _reconstruct(xs, t, nodes, h, k_nodes)
    err = np.linalg.norm(pos[w] - slot, axis=1)
    sep = np.linalg.norm(pos - np.asarray(problem.leader, dtype=np.float64), axis=1)
    return Solution(
        rms=float(np.sqrt(np.mean(err**2))),
        p95=float(np.percentile(err, 95.0)),
        min_separation=float(np.min(sep)),
        status=str(stats.get("return_status", "")),
        success=bool(stats.get("success", False)),
        iterations=int(stats.get("iter_count", -1)),
        wall_time=time.perf_counter() - start,
        position=pos,
        velocity=vel,
    )


def _bound_inputs(
    where: str,
    time: FloatArray,
    slot: FloatArray,
    start_position: FloatArray,
    start_velocity: FloatArray,
    *,
    positive: dict[str, float],
    non_negative: dict[str, float],
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The checks :func:`reentry_time` and :func:`min_time_to_slot` share; (time,
    start position, start velocity) as float arrays. Errors name the argument."""
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0.0):
        raise ValueError(f"{where}: time must be a strictly increasing (T,) array")
    e = np.asarray(slot, dtype=np.float64)
    if e.shape != (t.size, 2) or not np.all(np.isfinite(e)):
        raise ValueError(f"{where}: slot must be a finite ({t.size}, 2) array")
    for name, value in positive.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{where}: {name} must be > 0, got {value!r}")
    for name, value in non_negative.items():
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{where}: {name} must be ≥ 0, got {value!r}")
    vectors = []
    for name, vec in (("start_position", start_position), ("start_velocity", start_velocity)):
        v = np.asarray(vec, dtype=np.float64)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{where}: {name} must be a finite (2,) vector, got {v!r}")
        vectors.append(v)
    return t, vectors[0], vectors[1]


@dataclass(frozen=True)
class Reentry:
    """The answer of :func:`reentry_time` [s after ``time[0]``].

    Attributes:
        escape: the first time no follower can still be within the radius
            (None: one can stay within it throughout).
        reentry: the earliest time from which a follower could stay within it
            to the end of the series: the end of the last stretch in which none
            can be within it (None: that stretch lasts to the end).
    """

    escape: float | None
    reentry: float | None


def reentry_time(
    time: FloatArray,
    slot: FloatArray,
    start_position: FloatArray,
    start_velocity: FloatArray,
    *,
    v_max: float,
    radius: float,
    delay: float = 0.0,
    start_radius: float = 0.0,
) -> Reentry:
    """When a follower can be back within ``radius`` of a slot for good, after the slot
    has escaped it.

    Exact for a follower whose speed over ground is at most ``v_max`` (any
    vehicle, whatever its acceleration or turn rate): at time T after
    ``time[0]`` it can only be in the disc of radius
    ``start_radius + v_max · max(T − delay, 0)`` around
    ``start_position + start_velocity · min(T, delay)`` (it holds its velocity
    over the set-point ``delay``; ``start_radius`` covers an uncertain start).
    Where g(T) = |E(T) − centre| − radius − disc radius > 0, no follower is
    within the radius, so one that has to stay within it from some time on
    cannot do so before the end of the last such stretch. With E linear
    between the samples, g is convex on each interval between them and the
    end of the delay (evaluated as a point too), so it cannot rise above zero
    inside an interval whose ends are ≤ 0: the first and last positive points
    locate the escape and the re-entry, and bisection refines them. Keep-out
    zones are ignored (they only make it later): a lower bound. A bound on the
    *first* return would need the minimum of g inside each interval; this is not it.

    Raises:
        ValueError: an argument out of range (named).
    """
    t, p0, v0 = _bound_inputs(
        "reentry_time", time, slot, start_position, start_velocity,
        positive={"v_max": v_max, "radius": radius},
        non_negative={"delay": delay, "start_radius": start_radius},
    )  # fmt: skip
    e = np.asarray(slot, dtype=np.float64)
    tau = t - t[0]

    def gap(x: float) -> float:
        where = np.array([np.interp(x, tau, e[:, 0]), np.interp(x, tau, e[:, 1])])
        centre = p0 + v0 * min(x, delay)
        reach = start_radius + v_max * max(x - delay, 0.0)
        return float(np.hypot(*(where - centre))) - radius - reach

    def crossing(lo: float, hi: float) -> float:
        """The instant in [lo, hi] where gap changes sign (gap(lo), gap(hi) differ in sign)."""
        up = gap(lo) <= 0.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if (gap(mid) <= 0.0) == up:
                lo = mid
            else:
                hi = mid
        return hi

    # the samples and the end of the delay: g is convex between consecutive points
    points = np.union1d(tau, [delay]) if 0.0 < delay < tau[-1] else tau
    values = [gap(float(x)) for x in points]
    positive = [j for j, g in enumerate(values) if g > 0.0]
    if not positive:
        return Reentry(None, None)
    out, last = positive[0], positive[-1]
    escape = 0.0 if out == 0 else crossing(float(points[out - 1]), float(points[out]))
    if last == points.size - 1:
        return Reentry(escape, None)
    return Reentry(escape, crossing(float(points[last]), float(points[last + 1])))


@dataclass(frozen=True)
class MinTime:
    """The answer of :func:`min_time_to_slot`.

    Attributes:
        time: earliest time after ``time[0]`` at which the follower can be within
            the radius of the slot [s] (``delay`` included).
        min_separation: smallest distance to the leader on that track, at the nodes [m].
        status: IPOPT's return status; success: whether IPOPT converged.
        position: (N + 1, 2) the track at the nodes, from the end of the delay [m].
    """

    time: float
    min_separation: float
    status: str
    success: bool
    position: FloatArray


def min_time_to_slot(
    time: FloatArray,
    slot: FloatArray,
    leader: FloatArray,
    start_position: FloatArray,
    start_velocity: FloatArray,
    *,
    v_max: float,
    radius: float,
    delay: float = 0.0,
    keep_out: float = 0.0,
    nodes: int = 400,
    guess: float = 30.0,
    side: float = 1.0,
    not_before: float = 0.0,
) -> MinTime:
    """The earliest time a follower can come within ``radius`` of a moving slot.

    The follower knows the slot's and the leader's whole future from ``time[0]``
    on. It holds ``start_velocity`` for ``delay`` seconds (the set-point delay:
    nothing commanded from ``time[0]`` on acts sooner), then moves with any
    piecewise-constant velocity of magnitude ≤ ``v_max`` — no acceleration or
    turn-rate limit, so every vehicle whose speed over ground stays ≤ ``v_max``
    is slower — while staying ≥ ``keep_out`` from the leader at the nodes. A
    free-final-time problem (``nodes`` equal steps of T/N), solved with IPOPT:
    the minimum of T is a lower bound on the time of any causal follower that
    is where ``start_position`` says at ``time[0]``, up to the node spacing of
    the keep-out (the chord between two nodes may dip by ≤ (v_max T/N)²/(8 R)).

    Args:
        time: (T,) sample times [s], increasing; slot, leader: (T, 2) NED [m],
            linearly interpolated between samples.
        start_position, start_velocity: (2,) the follower at ``time[0]`` [m], [m/s].
        v_max: speed bound [m/s]; radius: the distance that counts as arrived [m].
        delay: the held start velocity's duration [s]; keep_out: radius round the leader [m].
        guess: the initial guess of T [s]: a straight line to where the slot is
            then, pushed out of the keep-out on the ``side`` (+1: to the right of
            the line, −1: to the left) where it would cross it. The keep-out
            makes the problem non-convex: solve from both sides and take the
            smaller time (IPOPT finds a local optimum).
        not_before: the earliest arrival time that counts [s after ``time[0]``]:
            for "back within", the :func:`reentry_time` escape (a follower that
            starts in the slot is "within" at once).

    Raises:
        ImportError: CasADi is not installed (``pip install flexfollow[oracle]``).
        ValueError: an argument out of range (named).
    """
    try:
        import casadi as ca
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "the oracle needs CasADi: pip install 'flexfollow[oracle]', or in a clone of "
            "the repository pip install -c constraints.txt '.[oracle]'"
        ) from exc

    t, start, v_start = _bound_inputs(
        "min_time_to_slot", time, slot, start_position, start_velocity,
        positive={"v_max": v_max, "radius": radius},
        non_negative={"delay": delay, "keep_out": keep_out},
    )  # fmt: skip
    if nodes < 10:
        raise ValueError(f"min_time_to_slot: nodes must be ≥ 10, got {nodes!r}")
    if not (math.isfinite(not_before) and 0.0 <= not_before < float(t[-1] - t[0])):
        raise ValueError(
            f"min_time_to_slot: not_before must be in [0, {float(t[-1] - t[0]):g}) s, "
            f"got {not_before!r}"
        )
    horizon = float(t[-1] - t[0]) - delay
    if not 0.0 < guess <= horizon:
        raise ValueError(f"min_time_to_slot: guess must be in (0, {horizon:g}] s, got {guess!r}")
    grid = (t - t[0]).tolist()

    def table(name: str, y: FloatArray) -> Any:
        f = ca.interpolant(name, "linear", [grid], np.asarray(y, dtype=np.float64).tolist())
        # clamped to the grid: an iterate beyond it must not evaluate to NaN
        return lambda at: f(ca.fmin(ca.fmax(at, 0.0), grid[-1]))

    sn, se = table("sn", slot[:, 0]), table("se", slot[:, 1])
    ln, le = table("ln", leader[:, 0]), table("le", leader[:, 1])
    p0 = start + delay * v_start
    if keep_out > 0.0:
        lx, ly = float(ln(delay)), float(le(delay))
        if math.hypot(p0[0] - lx, p0[1] - ly) < keep_out:
            raise ValueError("min_time_to_slot: the follower is inside keep_out after the delay")
    opti = ca.Opti()
    log_t = opti.variable()  # T = guess·exp(s) > 0 whatever IPOPT tries
    big_t = guess * ca.exp(log_t)
    pos = opti.variable(2, nodes + 1)
    vel = opti.variable(2, nodes)
    h = big_t / nodes
    opti.subject_to(pos[:, 0] == p0)
    for k in range(nodes):
        opti.subject_to(pos[:, k + 1] == pos[:, k] + h * vel[:, k])
        opti.subject_to(ca.sumsqr(vel[:, k]) <= v_max * v_max)
        if keep_out > 0.0:
            tk = delay + (k + 1) * h
            dx, dy = pos[0, k + 1] - ln(tk), pos[1, k + 1] - le(tk)
            opti.subject_to(dx * dx + dy * dy >= keep_out * keep_out)
    tf = delay + big_t
    ex, ey = pos[0, nodes] - sn(tf), pos[1, nodes] - se(tf)
    opti.subject_to(ex * ex + ey * ey <= radius * radius)
    opti.subject_to(log_t <= math.log(horizon / guess))
    if not_before > delay:
        opti.subject_to(log_t >= math.log((not_before - delay) / guess))
    opti.minimize(big_t)
    line = _line_round(t, slot, leader, p0, delay, guess, keep_out, nodes, side)
    opti.set_initial(log_t, 0.0)
    opti.set_initial(pos, line.T)
    opti.set_initial(vel, np.diff(line, axis=0).T / (guess / nodes))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes",
                                                  "max_iter": 1000, "tol": 1e-9})  # fmt: skip
    sol: Any
    try:
        sol = opti.solve()
        success = True
    except RuntimeError:  # IPOPT did not converge: report its last iterate, flagged
        sol = opti.debug
        success = False
    track = np.asarray(sol.value(pos), dtype=np.float64).T
    big = float(sol.value(big_t))
    tk = t[0] + delay + np.arange(nodes + 1) * big / nodes
    lead = _interp(t, np.asarray(leader, dtype=np.float64), tk)
    return MinTime(
        time=delay + big,
        min_separation=float(np.min(np.linalg.norm(track - lead, axis=1))),
        status=str(opti.stats().get("return_status", "")),
        success=success,
        position=track,
    )


def _line_round(
    t: FloatArray,
    slot: FloatArray,
    leader: FloatArray,
    p0: FloatArray,
    delay: float,
    duration: float,
    keep_out: float,
    nodes: int,
    side: float,
) -> FloatArray:
    """(N + 1, 2) a straight line from p0 to the slot ``duration`` after the delay,
    each node inside the keep-out moved out of it to the ``side`` of the line."""
    tk = t[0] + delay + np.linspace(0.0, duration, nodes + 1)
    end = _interp(t, np.asarray(slot, dtype=np.float64), tk[-1:])[0]
    line = np.linspace(p0, end, nodes + 1)
    if keep_out <= 0.0:
        return line
    d = end - p0
    n = np.array([-d[1], d[0]]) * (1.0 if side >= 0.0 else -1.0)  # NED: (−d_e, d_n) is right
    n = n / max(float(np.hypot(*n)), 1e-12)
    lead = _interp(t, np.asarray(leader, dtype=np.float64), tk)
    for k in range(1, nodes + 1):
        rel = line[k] - lead[k]
        if float(np.hypot(*rel)) < 1.05 * keep_out:
            # the point of the circle (radius 1.05 R) on the chosen side
            off = float(rel @ n)
            along = rel - off * n
            a = min(float(np.hypot(*along)), 1.05 * keep_out)
            line[k] = lead[k] + along + n * math.sqrt((1.05 * keep_out) ** 2 - a * a)
    return line


def _selector(idx: np.ndarray, n: int) -> Any:
    import casadi as ca

    rows = np.arange(idx.size)
    sp = ca.Sparsity.triplet(idx.size, n, rows.tolist(), idx.tolist())
    return ca.DM(sp, np.ones(idx.size))


def _interp(t: FloatArray, y: FloatArray, at: FloatArray) -> FloatArray:
    return np.stack([np.interp(at, t, y[:, i]) for i in range(y.shape[1])], axis=1)


def _guess(problem: Problem, t: FloatArray, nodes: FloatArray, h: float) -> FloatArray:
    """Initial guess: the given track, or (None) a feasible track that chases the slot."""
    if problem.guess_position is None:
        p, v, a = chase(problem, nodes)
        return np.concatenate([p.ravel(), v.ravel(), a.ravel()])
    p = _interp(t, np.asarray(problem.guess_position, dtype=np.float64), nodes)
    p[0] = problem.start_position
    v = np.gradient(p, h, axis=0)
    v[0] = problem.start_velocity
    a = np.diff(v, axis=0) / h
    return np.concatenate([p.ravel(), v.ravel(), a.ravel()])


def chase(problem: Problem, nodes: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A track inside the envelope that chases the slot: a PD law on the slot
    (ω = 0.1 rad/s, ζ = 1) with the slot's acceleration fed forward, its
    acceleration clipped to the envelope at each node (along, lateral, turn
    rate, |a|) and the along part trimmed to keep w_min ≤ |w| ≤ w_max."""
    env = problem.envelope
    h = float(nodes[1] - nodes[0])
    t = np.asarray(problem.time, dtype=np.float64)
    slot = _interp(t, np.asarray(problem.slot, dtype=np.float64), nodes)
    sv = np.gradient(slot, h, axis=0)
    sa = np.gradient(sv, h, axis=0)
    c = np.asarray(problem.drift, dtype=np.float64)
    n = nodes.size
    p = np.zeros((n, 2))
    v = np.zeros((n, 2))
    a = np.zeros((n - 1, 2))
    p[0], v[0] = problem.start_position, problem.start_velocity
    wn, zeta = 0.1, 1.0
    for k in range(n - 1):
        if nodes[k] < problem.delay - 1e-9:
            acc = np.zeros(2)
        else:
            acc = sa[k] + wn * wn * (slot[k] - p[k]) + 2.0 * zeta * wn * (sv[k] - v[k])
            acc = _clip_to_envelope(acc, v[k] - c, env, h)
        a[k] = acc
        v[k + 1] = v[k] + h * acc
        p[k + 1] = p[k] + h * v[k] + 0.5 * h * h * acc
    return p, v, a


def _clip_to_envelope(acc: FloatArray, w: FloatArray, env: Envelope, h: float) -> FloatArray:
    if math.isfinite(env.a_max):
        m = float(np.hypot(*acc))
        if m > env.a_max:
            acc = acc * (env.a_max / m)
    speed = float(np.hypot(*w))
    if speed < 1e-6:
        return np.zeros(2) if not math.isfinite(env.a_max) else acc
    x = w / speed
    y = np.array([-x[1], x[0]])
    along, lat = float(acc @ x), float(acc @ y)
    along = min(max(along, -env.a_dec), env.a_acc)
    lat_max = min(env.a_lat, env.turn_rate * speed)
    lat = min(max(lat, -lat_max), lat_max)
    along = min(along, (env.v_max - speed) / h)  # stay within the speed band
    along = max(along, (env.v_min - speed) / h)
    return along * x + lat * y


def _reconstruct(
    xs: FloatArray, t: FloatArray, nodes: FloatArray, h: float, k_nodes: int
) -> tuple[FloatArray, FloatArray]:
    npv = 2 * (k_nodes + 1)
    p = xs[:npv].reshape(-1, 2)
    v = xs[npv : 2 * npv].reshape(-1, 2)
    a = xs[2 * npv :].reshape(-1, 2)
    idx = np.minimum(((t - nodes[0]) / h + 1e-9).astype(int), k_nodes - 1)
    s = (t - nodes[idx])[:, None]
    pos = p[idx] + s * v[idx] + 0.5 * s * s * a[idx]
    vel = v[idx] + s * a[idx]
    return pos, vel


# --------------------------------------------------------------------------
# Identification of the envelope from the simulator's closed loop
# --------------------------------------------------------------------------


def _scripted_run(
    vehicle: Vehicle, entries: list[ScriptEntry], speed: float, depth: float, duration: float
) -> SimResult:
    body = Body(
        "vehicle", vehicle, Scripted(entries), position=np.array([0.0, 0.0, depth]), speed=speed
    )
    return World([body], dt=0.05).run(duration)


def identify(kind: VehicleKind) -> Envelope:
    """The closed-loop envelope of ``kind``'s follower (no set-point delay), from step
    responses in the simulator: speed steps u_min → u_max → u_min → U, and course
    steps of +90°, +180°, −90° at 0.5·U, U and u_max. Limits are the largest values
    seen, times :data:`MARGIN`."""
    p = PROFILES[kind]
    depth = p.depth if not p.factory().planar else None
    lo, hi, u = p.u_min, p.u_max, p.cruise
    # (start speed, orders, duration): speed steps, then course steps at three speeds
    runs = [(lo, [(0.0, 0.0, lo), (20.0, 0.0, hi), (70.0, 0.0, lo), (120.0, 0.0, u)], 150.0)]
    for s in (max(lo, 0.5 * u), u, hi):
        runs.append(
            (s, [(0.0, 0.0, s), (20.0, 90.0, s), (60.0, 270.0, s), (100.0, 180.0, s)], 140.0)
        )
    v_max = a_acc = a_dec = a_lat = w_max = a_tot = 0.0
    v_min = math.inf
    for speed, orders, duration in runs:
        entries = [ScriptEntry(t0, c, s, depth) for t0, c, s in orders]
        res = _scripted_run(p.factory(), entries, speed, p.depth, duration)
        tr = res["vehicle"]
        v = tr.velocity[:, :2]
        a = np.gradient(v, res.dt, axis=0)
        spd = np.linalg.norm(v, axis=1)
        moving = spd > 0.1
        vhat = v[moving] / spd[moving, None]
        along = np.sum(a[moving] * vhat, axis=1)
        lat = np.abs(vhat[:, 0] * a[moving, 1] - vhat[:, 1] * a[moving, 0])
        v_max = max(v_max, float(spd.max()))
        a_acc = max(a_acc, float(along.max()))
        a_dec = max(a_dec, float(-along.min()))
        a_lat = max(a_lat, float(lat.max()))
        a_tot = max(a_tot, float(np.linalg.norm(a, axis=1).max()))
        fast = spd[moving] > 0.3
        if fast.any():
            w_max = max(w_max, float((lat[fast] / spd[moving][fast]).max()))
        if lo > 0.0:
            v_min = min(v_min, float(spd[res.time > 1.0].min()))
    m = MARGIN
    holo = kind in HOLONOMIC
    return Envelope(
        v_max=v_max * (1.0 + (m - 1.0) / 5.0),
        v_min=(v_min / m) if lo > 0.0 and math.isfinite(v_min) else 0.0,
        a_acc=math.inf if holo else a_acc * m,
        a_dec=math.inf if holo else a_dec * m,
        a_lat=math.inf if holo else a_lat * m,
        turn_rate=math.inf if holo else w_max * m,
        a_max=a_tot * m if holo else math.inf,
    )


# --------------------------------------------------------------------------
# A benchmark column as an oracle problem
# --------------------------------------------------------------------------


def _reference_controller(f: Formation, lim: Limits, vehicle: Vehicle) -> Controller:
    """Any controller will do (the leader does not depend on the follower); the
    paper's law gives a feasible initial guess."""
    return Follower(f, Gains(50.0, 20.0, 1.0, 20.0), lim, planar=vehicle.planar)


def slot_track(result: SimResult, follower: str = "follower", leader: str = "leader") -> FloatArray:
    """(T, 3) E_true: the slot of the true leader, exactly as
    :func:`flexfollow.metrics.error_norm` builds it (course frame of the true
    leader's course over ground, last course held below 0.3 m/s)."""
    lead, fol = result[leader], result[follower]
    ref = fol.reference
    v = lead.velocity
    speed = np.hypot(v[:, 0], v[:, 1])
    course = np.arctan2(v[:, 1], v[:, 0])
    idx = np.where(speed >= 0.3, np.arange(course.size), 0)
    np.maximum.accumulate(idx, out=idx)
    course = course[idx]
    psi, phi, d = np.radians(ref[:, 1]), np.radians(ref[:, 2]), ref[:, 0]
    c, s = np.cos(course), np.sin(course)
    a = d * np.cos(phi) * np.cos(psi)
    b = d * np.cos(phi) * np.sin(psi)
    out: FloatArray = lead.position + np.stack([a * c - b * s, a * s + b * c, -d * np.sin(phi)], 1)
    return out


@dataclass(frozen=True)
class Column:
    """A column's oracle problem plus what the reference run scored."""

    problem: Problem
    reference_rms: float
    vertical_range: float


def column_problem(
    situation: Situation,
    kind: VehicleKind,
    *,
    seed: int = 0,
    quick: bool = False,
    envelope: Envelope | None = None,
) -> Column:
    """The oracle problem of one column: leader and slot from a reference run of
    :func:`~flexfollow.bench.situations.build_case` (the leader never depends on
    the follower), the follower's start, window, delay and keep-out from the case."""
    case = build_case(situation, kind, _reference_controller, seed, quick=quick)
    world = case.world
    fol_body = world.bodies[1]
    vehicle = fol_body.vehicle
    if vehicle is None:  # pragma: no cover - the suite's followers are vehicles
        raise ValueError("the follower of a benchmark case must be a vehicle")
    result = world.run(case.duration)
    slot = slot_track(result)
    lead, fol = result["leader"], result["follower"]
    # the runner scores the samples with a finite error only (the last sample
    # has no reference yet): keep the run up to the last scored sample
    scored = np.flatnonzero(np.all(np.isfinite(slot), axis=1))
    if scored.size == 0 or not np.all(np.isfinite(slot[scored[0] : scored[-1] + 1])):
        raise ValueError(f"{kind}/{situation}: the reference run's reference has gaps")
    n = scored[-1] + 1
    t = result.time[:n]
    window = (case.window[0], min(case.window[1], float(t[-1])))
    w = (t >= window[0]) & (t <= window[1])
    slot = np.where(np.isfinite(slot[:n]), slot[:n], lead.position[:n])
    diff = slot - fol.position[:n]
    err = np.linalg.norm(diff[:, :2] if vehicle.planar else diff, axis=1)
    drift = np.zeros(2)
    if world.current is not None and kind not in HOLONOMIC:
        drift = np.asarray(world.current.values(t)[:, :2].mean(axis=0), dtype=np.float64)
    env = identify(kind) if envelope is None else envelope
    problem = Problem(
        time=t,
        slot=slot[:, :2],
        leader=lead.position[:n, :2],
        window=window,
        start_position=fol.position[0, :2],
        start_velocity=fol.velocity[0, :2],
        envelope=env,
        drift=drift,
        delay=vehicle.command_delay,
        keep_out=case.collision_radius,
        guess_position=fol.position[:n, :2],
    )
    vertical = 0.0 if vehicle.planar else float(np.ptp(slot[w, 2]))
    return Column(problem, float(np.sqrt(np.mean(err[w] ** 2))), vertical)


def oracle_column(
    situation: Situation,
    kind: VehicleKind,
    *,
    seed: int = 0,
    quick: bool = False,
    envelope: Envelope | None = None,
    both_starts: bool = False,
) -> dict[str, Any]:
    """Solve one column; the entry stored in ``oracle_v<SUITE_VERSION>.json``."""
    start = time.perf_counter()
    col = column_problem(situation, kind, seed=seed, quick=quick, envelope=envelope)
    # The problem is not convex (turn-rate, minimum-speed and keep-out
    # constraints): start from a feasible chase of the slot (:func:`chase`)
    # and, if IPOPT does not converge from there (or ``both_starts`` and the
    # error is not zero), from the reference run's track; keep the better.
    sol = solve(replace(col.problem, guess_position=None))
    start_from = "chase"
    if not sol.success or (both_starts and sol.rms > 0.01):
        other = solve(col.problem)
        if other.success and (not sol.success or other.rms < sol.rms):
            sol, start_from = other, "reference track"
    env = col.problem.envelope
    return {
        "rms": round(sol.rms, 4),
        "p95": round(sol.p95, 4),
        "min_separation": round(sol.min_separation, 3),
        "model": MODEL,
        "envelope": {k: (round(v, 4) if math.isfinite(v) else None) for k, v in vars(env).items()},
        "solver": f"casadi {_casadi_version()} ipopt: {sol.status}",
        "success": sol.success,
        "iterations": sol.iterations,
        "start": start_from,
        "reference_rms": round(col.reference_rms, 4),
        "slot_vertical_range": round(col.vertical_range, 4),
        "wall_time_s": round(time.perf_counter() - start, 1),
    }


RATIO_FLOOR = 0.05
"""[m] below this oracle RMS a column has no meaningful ratio (the limit is ~0)."""


def stored(path: Path = OUT) -> dict[str, dict[str, Any]]:
    """The stored oracle entries, "vehicle/situation" → entry; {} when none is stored."""
    if not path.exists():
        return {}
    columns: dict[str, dict[str, Any]] = json.loads(path.read_text())["columns"]
    return columns


def ratio(rms: float, oracle_rms: float, floor: float = RATIO_FLOOR) -> float | None:
    """rms / oracle_rms, or None where the oracle is below ``floor`` (read the
    difference rms − oracle_rms there instead)."""
    return rms / oracle_rms if oracle_rms >= floor else None


def envelope_table(columns: dict[str, dict[str, Any]]) -> str:
    """The Markdown table of each vehicle's identified envelope (docs/benchmark-oracle.md)."""
    lines = [
        "| vehicle | w_max [m/s] | w_min [m/s] | a_acc [m/s²] | a_dec [m/s²] | a_lat [m/s²] "
        "| ω_max [°/s] | a_max [m/s²] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    seen: dict[str, dict[str, Any]] = {}
    for key, entry in columns.items():
        seen.setdefault(key.split("/")[0], entry["envelope"])

    def f(value: float | None, digits: int = 2) -> str:
        return "—" if value is None else f"{value:.{digits}f}"

    for vehicle, e in seen.items():
        rate = None if e["turn_rate"] is None else math.degrees(e["turn_rate"])
        lines.append(
            f"| {vehicle} | {f(e['v_max'])} | {f(e['v_min'])} | {f(e['a_acc'])} "
            f"| {f(e['a_dec'])} | {f(e['a_lat'])} | {f(rate, 1)} | {f(e['a_max'])} |"
        )
    return "\n".join(lines) + "\n"


def values_table(columns: dict[str, dict[str, Any]], benchmark: dict[str, Any]) -> str:
    """The Markdown table of every column's oracle beside the best cell of the
    published ``benchmark`` (benchmark.json of the same suite version): its mean
    RMS over the seeds, its label and the ratio (:func:`ratio`)."""
    best: dict[str, tuple[float, str]] = {}
    for cell in benchmark["cells"]:
        rms = cell["rms_error"]["mean"]
        key = f"{cell['vehicle']}/{cell['situation']}"
        if rms is not None and (key not in best or rms < best[key][0]):
            best[key] = (rms, cell["label"])
    version = benchmark["suite_version"]
    lines = [
        f"| column | oracle RMS [m] | p95 [m] | min sep. [m] | best in benchmark v{version} "
        "(mean of its seeds) [m] | ratio | solve [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, e in columns.items():
        if key in best:
            rms, label = best[key]
            r = ratio(rms, e["rms"])
            shown, times = f"{rms:.2f} ({label})", "—" if r is None else f"{r:.1f}×"
        else:
            shown = times = "—"
        lines.append(
            f"| {key} | {e['rms']:.2f} | {e['p95']:.2f} | {e['min_separation']:.1f} | {shown} "
            f"| {times} | {e['wall_time_s']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def update_docs(text: str, columns: dict[str, dict[str, Any]], benchmark: dict[str, Any]) -> str:
    """``text`` (docs/benchmark-oracle.md) with its generated tables regenerated,
    between ``<!-- oracle:NAME -->`` and ``<!-- oracle:NAME end -->``."""
    tables = {
        "envelopes": envelope_table(columns),
        "values": values_table(columns, benchmark),
    }
    for name, table in tables.items():
        begin, end = f"<!-- oracle:{name} -->\n", f"<!-- oracle:{name} end -->"
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + begin + table + end + tail
    return text


def _casadi_version() -> str:
    from importlib.metadata import version

    return version("casadi")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m flexfollow.bench.oracle``: solve the suite's columns and store them."""
    ap = argparse.ArgumentParser(
        prog="python -m flexfollow.bench.oracle",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--vehicle", action="append", choices=[str(v) for v in VehicleKind])
    ap.add_argument("--situation", action="append", choices=[str(s) for s in Situation])
    ap.add_argument("--out", type=Path, default=OUT, help="JSON file (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--both-starts",
        action="store_true",
        help="also start from the reference track where the error is not zero",
    )
    ap.add_argument(
        "--docs",
        type=Path,
        metavar="MD",
        help="only regenerate the tables of MD (docs/benchmark-oracle.md) from the stored "
        "oracle (--out) and docs/benchmark.json, next to MD; solve nothing",
    )
    args = ap.parse_args(argv)
    if args.docs is not None:
        bench = json.loads((args.docs.parent / "benchmark.json").read_text())
        text = update_docs(args.docs.read_text(encoding="utf-8"), stored(args.out), bench)
        args.docs.write_text(text, encoding="utf-8")
        return 0
    kinds = [VehicleKind(v) for v in args.vehicle] if args.vehicle else list(VehicleKind)
    sits = [Situation(s) for s in args.situation] if args.situation else list(Situation)
    out: dict[str, Any] = {}
    if args.out.exists():
        out = json.loads(args.out.read_text())
    columns = out.setdefault("columns", {})
    out["suite_version"] = SUITE_VERSION
    out["seed"] = args.seed
    out["command"] = "python -m flexfollow.bench.oracle" + (
        " --both-starts" if args.both_starts else ""
    )
    out["model"] = MODEL
    out["margin"] = MARGIN
    out["step_s"] = STEP
    envelopes = {k: identify(k) for k in kinds}
    for kind in kinds:
        for sit in sits:
            entry = oracle_column(
                sit, kind, seed=args.seed, envelope=envelopes[kind], both_starts=args.both_starts
            )
            columns[f"{kind}/{sit}"] = entry
            print(
                f"{kind}/{sit}: rms {entry['rms']:.3f} m (reference run "
                f"{entry['reference_rms']:.3f} m), {entry['solver']}, "
                f"{entry['wall_time_s']} s",
                flush=True,
            )
            out["columns"] = dict(sorted(columns.items()))
            args.out.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
