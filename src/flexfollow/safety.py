"""The safety layer: a keep-out radius every controller can wear (docs/safety.md).

Three pieces, usable on their own:

* :class:`SafetyFilter` — a control-barrier-function (CBF) projection of the
  velocity set-point ν. For every obstacle o (the leader, each neighbour) the
  barrier h_o = |p̃_o| − R_eff,o ≥ 0 on the relative position p̃_o = r_f − r_o
  *predicted over the set-point delay and the velocity response* must decay no
  faster than ḣ ≥ −α h (Ames et al. 2017, "Control barrier function based
  quadratic programs"). For a kinematic follower ṙ_f = ν this is the linear
  constraint n̂_o·ν ≥ n̂_o·v_o − α h_o (n̂_o = p̃_o/|p̃_o|), so the safe set-point
  is the Euclidean projection of ν onto the intersection of these half-spaces
  and the speed ball |ν| ≤ u_max: a closed form for one obstacle
  (:func:`project_one`), an exact enumeration of the KKT active sets for several
  (:func:`project`). Vehicles that cannot stop (u_min > 0) execute any small ν
  as u_min along its course; for them the admissible set is the ball minus the
  disk |ν_xy| < u_min (not convex, it does not contain 0), and the projection
  is completed on the circle |ν_xy| = u_min (:func:`project_min_speed`). For
  slow turners (a turn-rate, turning-circle or turn-delay limit) a backup
  check keeps only set-points from which a turn away is still possible.
* :class:`GoAround` — a reference shaper for flexfollow: when the straight
  path from the follower to its slot would pass within the go-around radius
  R_go of the leader (or, optionally, cross the leader's bow), the reference
  becomes an aim along the tangent from the follower to the circle R_go, on
  the side it covers sooner, until the straight path is clear again, so the
  filter never has to stop the follower in front of the leader.
* :class:`SafeController` — wraps any :class:`~flexfollow.controller.Controller`
  (the baselines): its own small leader estimate, the velocity filter (no
  go-around: a baseline's reference is its own), ``Command.safety`` and
  counters.

:class:`SafetyLayer` bundles filter, go-around and the set-point pipeline the
delay prediction needs; :class:`~flexfollow.Follower` and
:class:`SafeController` both use it. Numpy only (the core's rule).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from itertools import combinations
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks, compiled, defaults
from flexfollow.angles import wrap_pi
from flexfollow.controller import (
    Controller,
    FormationKeeper,
    LeaderInput,
    NeighbourAware,
    Reformable,
)
from flexfollow.geometry import MAX_COORDINATE, MAX_VELOCITY, within
from flexfollow.guidance import DEFAULT_STOPPED_SPEED, _neighbour_list
from flexfollow.parameters import Formation, Limits, VehicleResponse
from flexfollow.state import Command, LeaderMeasurement, SafetyAction, VehicleState

FloatArray = _checks.FloatArray

_TWO_PI = 2.0 * math.pi

_N_GRID = 120
"""Samples of the turn-rate check's time grid (hold + backup manoeuvre)."""

_GRID_INDEX = np.arange(_N_GRID) + 1.0
_GRID_INDEX.flags.writeable = False


def _numpy_trig_is_the_c_library_s() -> bool:
    """Whether numpy's float64 sin, cos, arctan2 and exp give the C library's numbers
    here, as Python's math module does (on 2000 seeded arguments): the compiled
    turn-rate check (``turn_margin``) calls the C library's, and is used only where
    that is what the Python check computes. A numpy that runs SIMD versions of its
    own (on some CPUs with AVX-512) differs in the last bit on a share of the
    arguments. (numpy's hypot is the C library's everywhere: it has no other.)"""
    x = np.random.default_rng(0).uniform(-60.0, 60.0, 2000)
    y = x[::-1].copy()
    xs, ys = x.tolist(), y.tolist()
    return bool(
        np.sin(x).tolist() == [math.sin(v) for v in xs]
        and np.cos(x).tolist() == [math.cos(v) for v in xs]
        and np.arctan2(y, x).tolist() == [math.atan2(b, a) for a, b in zip(xs, ys, strict=True)]
        and np.exp(-np.abs(x)).tolist() == [math.exp(-abs(v)) for v in xs]
    )


def _numpy_einsum_is_the_products_sum() -> bool:
    """Whether ``np.einsum("md,md->m", p, p)`` of (M, 2) rows is p₀·p₀ + p₁·p₁ here,
    two products and a sum each rounded (on seeded strided views, as
    :meth:`SafetyFilter._turning` makes them, of 2000 rows and of 1 to 9): the
    compiled first test of the turn-rate check (``turn_recoverable``) computes it
    so. A build whose einsum fused the multiply and the add, in its long loop or
    its short one, would differ in the last bit."""
    rng = np.random.default_rng(1)
    rows = rng.standard_normal((2045, 3)) * 10.0 ** rng.uniform(-4.0, 4.0, (2045, 1))
    start = 0
    for m in (2000, *range(1, 10)):  # the long loop and the short ones (M obstacles)
        p = rows[start : start + m, :2]
        start += m
        x, y = p[:, 0].tolist(), p[:, 1].tolist()
        got = np.einsum("md,md->m", p, p).tolist()
        if got != [a * a + b * b for a, b in zip(x, y, strict=True)]:
            return False
    return True


_TRIG_MATCHES: bool | None = None
"""Whether the compiled turn-rate check computes what the Python one does here
(:func:`_numpy_trig_is_the_c_library_s`; checked once, when first needed)."""

_EINSUM_MATCHES: bool | None = None
"""Whether the compiled first test computes the Python's squared distances here
(:func:`_numpy_einsum_is_the_products_sum`; checked once, when first needed)."""


def _turn_kernel(native: bool | None, name: str = "turn_margin") -> Any:
    """The compiled turn-rate check ``name`` where it gives the Python check's numbers:
    ``turn_margin`` (one set-point's worst margin) or ``turn_recoverable`` (the first
    test: its set-up too, which also needs numpy's einsum to be the products' sum)."""
    global _TRIG_MATCHES, _EINSUM_MATCHES
    kern = compiled.kernel(name, native)
    if kern is None:
        return None
    if _TRIG_MATCHES is None:
        _TRIG_MATCHES = _numpy_trig_is_the_c_library_s()
    if not _TRIG_MATCHES:
        return None
    if name == "turn_recoverable":
        if _EINSUM_MATCHES is None:
            _EINSUM_MATCHES = _numpy_einsum_is_the_products_sum()
        if not _EINSUM_MATCHES:
            return None
    return kern


def _vec3(a: object) -> bool:
    """A (3,) numpy array (what the compiled first test takes; others broadcast in
    the Python's arithmetic, which decides then)."""
    return isinstance(a, np.ndarray) and a.shape == (3,)


_NO_NEIGHBOURS = np.zeros((0, 3))
_NO_NEIGHBOURS.flags.writeable = False
Vec3 = tuple[float, float, float]
_TOL = 1e-9
"""Feasibility tolerance of the projections [m/s]."""

__all__ = [
    "GoAround",
    "LeaderTrack",
    "SafeController",
    "SafetyConfig",
    "SafetyFilter",
    "SafetyLayer",
    "project",
    "project_min_speed",
    "project_one",
]


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class SafetyConfig:
    """Parameters of the safety layer (docs/safety.md, "parameters").

    Attributes:
        radius: R_s [m], > 0: the keep-out radius around the leader and each
            neighbour; the true separation is meant never to fall below it.
        margin: [m], ≥ 0: added to R_s in the barrier, for measurement noise
            and the error of the constant-velocity obstacle prediction.
        decay: α [1/s], > 0: the barrier may shrink no faster than ḣ = −α h
            (larger: the follower may approach the keep-out faster).
        delay: τ_d [s], ≥ 0: the set-point transport delay; the relative
            position is predicted over it (from the set-points already sent).
        time_constant: τ [s], ≥ 0: the velocity response's time constant; the
            prediction continues over it at the predicted velocity.
        u_min: [m/s], ≥ 0: the slowest horizontal speed the vehicle holds
            (AUVs cannot stop): set-points are projected onto |ν_xy| ≥ u_min.
        turn_rate: [rad/s], > 0, or None: the vehicle's largest turn rate; with
            it the delay prediction and the backup check (docs/safety.md §4)
            model the turn. None: turns are fast.
        turn_radius: [m], > 0, or None: the smallest turning circle (a
            rudder-limited hull turns at most speed/turn_radius, so slowing
            down does not tighten its turn). Either limit alone, or both.
        turn_delay: [s], ≥ 0: how long the course holds after a new course is
            asked for before the turn begins (a heading reference filter).
        horizontal: measure the keep-out in the horizontal plane only (a
            vertical cylinder): robust to vertical navigation noise, but a
            follower could not then pass above or below the leader.
        go_around: shape flexfollow's reference around the leader (GoAround).
        clearance: [m], ≥ 0: the go-around starts when the straight path to the
            slot passes within R_s + margin + clearance of the leader.
        bow_length: [m], ≥ 0: length of the leader's bow line ahead of it that
            a path to the slot must not cross (0: no bow check).
        leader_timeout: [s], > 0: SafeController forgets a leader whose
            newest report is older than this (:data:`flexfollow.defaults.TIMEOUT`,
            when the controllers report the leader lost).
    """

    radius: float
    margin: float = 0.0
    decay: float = 1.0
    delay: float = 0.0
    time_constant: float = 0.0
    u_min: float = 0.0
    turn_rate: float | None = None
    turn_radius: float | None = None
    turn_delay: float = 0.0
    horizontal: bool = False
    go_around: bool = True
    clearance: float = 0.0
    bow_length: float = 0.0
    leader_timeout: float = defaults.TIMEOUT

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "radius", _checks.at_least("SafetyConfig.radius", self.radius, 0.0, strict=True))
        s(self, "margin", _checks.at_least("SafetyConfig.margin", self.margin, 0.0))
        s(self, "decay", _checks.at_least("SafetyConfig.decay", self.decay, 0.0, strict=True))
        s(self, "delay", _checks.at_least("SafetyConfig.delay", self.delay, 0.0))
        s(
            self,
            "time_constant",
            _checks.at_least("SafetyConfig.time_constant", self.time_constant, 0.0),
        )
        s(self, "u_min", _checks.at_least("SafetyConfig.u_min", self.u_min, 0.0))
        if self.turn_rate is not None:
            s(
                self,
                "turn_rate",
                _checks.at_least("SafetyConfig.turn_rate", self.turn_rate, 0.0, strict=True),
            )
        if self.turn_radius is not None:
            s(
                self,
                "turn_radius",
                _checks.at_least("SafetyConfig.turn_radius", self.turn_radius, 0.0, strict=True),
            )
        s(self, "turn_delay", _checks.at_least("SafetyConfig.turn_delay", self.turn_delay, 0.0))
        for name in ("horizontal", "go_around"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"SafetyConfig.{name} must be a bool, got {getattr(self, name)!r}")
        s(self, "clearance", _checks.at_least("SafetyConfig.clearance", self.clearance, 0.0))
        s(self, "bow_length", _checks.at_least("SafetyConfig.bow_length", self.bow_length, 0.0))
        s(
            self,
            "leader_timeout",
            _checks.at_least("SafetyConfig.leader_timeout", self.leader_timeout, 0.0, strict=True),
        )

    @property
    def turn_limited(self) -> bool:
        """Whether a turn-rate or turn-radius limit is given (the backup check runs)."""
        return self.turn_rate is not None or self.turn_radius is not None

    def rate_at(self, speed: float) -> float:
        """The largest turn rate [rad/s] at ``speed``: min(turn_rate, speed/turn_radius)."""
        w = math.inf if self.turn_rate is None else self.turn_rate
        if self.turn_radius is not None:
            w = min(w, max(speed, 1e-3) / self.turn_radius)
        return w

    @property
    def horizon(self) -> float:
        """T_h = τ_d + τ [s]: how far ahead the relative position is predicted."""
        return self.delay + self.time_constant

    @property
    def go_around_radius(self) -> float:
        """R_go = R_s + margin + clearance [m]."""
        return self.radius + self.margin + self.clearance

    @classmethod
    def for_formation(
        cls,
        formation: Formation,
        limits: Limits,
        response: VehicleResponse | None = None,
        *,
        turn_rate: float | None = None,
        turn_radius: float | None = None,
        turn_delay: float = 0.0,
        position_noise: float = 0.0,
    ) -> SafetyConfig:
        """Defaults scaled to the formation and the vehicle (docs/safety.md, "defaults").

        R_s = max(0.4 D, 1 m): below the slot by 0.6 D, so the barrier never acts
        in formation, and above the GNSS error and hull size for D ≥ 20 m;
        margin = max(0.5 m, 0.05 D) + 3√2 σ, σ = ``position_noise`` the 1-σ
        horizontal error per axis of each end's position (both ends noisy: the
        relative error per axis has σ√2, and 3σ√2 covers 99 % of its horizontal
        magnitude, a Rayleigh variable); clearance = 0.05 D (R_go = 0.5 D: the
        go-around's via circle hugs the barrier, so its detour is short; 0.6 D
        made the AUV, whose error while assembling reaches 0.5 D, go around in
        straight running); no bow line (the go-around takes the faster side,
        docs/safety.md §5);
        α = 1/(2 T_h) within [0.05, 1] 1/s with T_h = τ_d + τ
        (a delayed loop with α T_h ≤ 1/2 does not overshoot the barrier);
        u_min from ``limits``; a vertical-cylinder keep-out when the slot's
        horizontal distance D cos Φ is at least 2 R_s. A slow turner's turn
        rate, radius and delay come from ``response`` when not given here.
        """
        if not isinstance(formation, Formation):
            raise TypeError(f"formation must be a Formation, got {type(formation).__name__}")
        if not isinstance(limits, Limits):
            raise TypeError(f"limits must be a Limits, got {type(limits).__name__}")
        if response is not None and not isinstance(response, VehicleResponse):
            raise TypeError(f"response must be a VehicleResponse, got {response!r}")
        if response is not None and turn_rate is None and turn_radius is None:
            # a slow turner's limits travel with its response (the AUV's)
            turn_rate, turn_radius = response.turn_rate, response.turn_radius
            turn_delay = max(turn_delay, response.turn_delay)
        d = formation.distance
        sigma = _checks.at_least("SafetyConfig.for_formation: position_noise", position_noise, 0.0)
        radius = max(0.4 * d, 1.0)
        delay = 0.0 if response is None else response.command_delay
        tau = 0.0 if response is None else response.time_constant
        horizon = delay + tau
        decay = 1.0 if horizon <= 0.0 else min(1.0, max(0.05, 0.5 / horizon))
        horizontal = d * math.cos(formation.elevation) >= 2.0 * radius
        return cls(
            radius=radius,
            margin=max(0.5, 0.05 * d) + 3.0 * math.sqrt(2.0) * sigma,
            decay=decay,
            delay=delay,
            time_constant=tau,
            u_min=limits.u_min,
            turn_rate=turn_rate,
            turn_radius=turn_radius,
            turn_delay=turn_delay,
            horizontal=horizontal,
            clearance=0.05 * d,
        )


# --------------------------------------------------------------------------- projections


def project_one(
    nu: ArrayLike, normal: ArrayLike, bound: float, u_max: float
) -> tuple[FloatArray, bool]:
    """Closed-form projection of ν onto {x : n̂·x ≥ b, |x| ≤ u_max} (docs/safety.md eq. P1).

    With n̂ a unit vector: if n̂·ν ≥ b, the half-space projection is ν itself,
    else ν + (b − n̂·ν) n̂. If that is inside the ball it is the answer;
    otherwise the optimum lies on the sphere: the radial point u_max ν/|ν| if
    it satisfies the half-space, else the point of the sphere on the plane
    n̂·x = b nearest ν: x = b n̂ + √(u_max² − b²) unit(ν − (n̂·ν) n̂).
    The set is empty when b > u_max; the answer is then u_max n̂ (the least
    violation) and ``feasible`` is False.

    Returns:
        (x, feasible).
    """
    x = np.asarray(nu, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    b = float(bound)
    if b > u_max:
        return u_max * n, False
    s = float(n @ x)
    y = x if s >= b else x + (b - s) * n
    if float(y @ y) <= u_max * u_max:
        return y.copy(), True
    nx = math.sqrt(float(x @ x))
    if nx > 0.0:
        radial = x * (u_max / nx)
        if float(n @ radial) >= b - _TOL:
            return radial, True
    t = x - s * n
    nt = math.sqrt(float(t @ t))
    if nt < 1e-12:  # ν parallel to n̂: any tangent direction is as near
        t = _any_perpendicular(n)
        nt = 1.0
    return b * n + math.sqrt(max(u_max * u_max - b * b, 0.0)) * (t / nt), True


def project(
    nu: ArrayLike, normals: ArrayLike, bounds: ArrayLike, u_max: float
) -> tuple[FloatArray, bool]:
    """Exact projection of ν onto {x : A x ≥ b, |x| ≤ u_max} in 2 or 3 dimensions.

    The problem min ½|x − ν|² s.t. a_iᵀx ≥ b_i, |x| ≤ u_max is a convex QP with
    a unique minimiser. Its KKT point has an active set S (|S| ≤ dim) of
    half-spaces with the ball either inactive — then x is the projection of ν
    onto the affine set {a_iᵀx = b_i, i ∈ S} — or active — then x is the point of
    that affine set on the sphere nearest ν (the KKT multiplier of the ball is
    ≥ 0). Enumerating every S gives a finite list of candidates containing the
    minimiser; the feasible candidate nearest ν is it (docs/safety.md,
    "several constraints"). For the leader plus a few neighbours (M ≤ 6) that
    is at most a few dozen 3×3 solves.

    If the set is empty (an obstacle closing faster than u_max, or
    neighbours on every side) every bound is lowered by the same amount s, the
    smallest that makes the set non-empty (bisection to 1e-6 m/s), and the
    projection onto the relaxed set is returned with ``feasible`` False.

    Args:
        nu: (d,) the nominal set-point.
        normals: (M, d) unit constraint normals a_i.
        bounds: (M,) bounds b_i [m/s].
        u_max: radius of the speed ball [m/s], > 0.

    Returns:
        (x, feasible).
    """
    x0 = np.asarray(nu, dtype=np.float64)
    a = np.asarray(normals, dtype=np.float64).reshape(-1, x0.size)
    b = np.asarray(bounds, dtype=np.float64).reshape(-1)
    if a.shape[0] == 0:
        return _ball(x0, u_max), True
    best = _enumerate(x0, a, b, u_max)
    if best is not None:
        return best, True
    lo, hi = 0.0, float(np.max(b)) + u_max + 1.0  # at hi, x = 0 is feasible
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _enumerate(np.zeros_like(x0), a, b - mid, u_max) is None:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-6:
            break
    out = _enumerate(x0, a, b - hi, u_max)
    if out is None:
        # Rounding: every candidate of x0's enumeration missed the tolerance
        # (nearly parallel constraints on a tiny ball). The bisection's own
        # candidate at hi is feasible (found from 0), and at the first hi, where
        # no bisection step succeeded, so is x = 0 (every bound is below 0).
        out = _enumerate(np.zeros_like(x0), a, b - hi, u_max)
    return (np.zeros_like(x0) if out is None else out), False


def project_min_speed(
    nu: ArrayLike, normals: ArrayLike, bounds: ArrayLike, u_max: float, u_min: float
) -> tuple[FloatArray, bool]:
    """Projection onto {x ∈ ℝ² : A x ≥ b, u_min ≤ |x| ≤ u_max} (docs/safety.md eq. P3).

    The set is the convex set C = {A x ≥ b, |x| ≤ u_max} minus the open disk
    |x| < u_min. If the projection q of ν onto C has |q| ≥ u_min it is the
    answer. Otherwise a minimiser lies on the circle |x| = u_min (the segment
    from q to any point of the set crosses the circle inside C), so it is the
    radial point u_min ν/|ν| if it lies in C, else the nearest end point of the
    arcs the half-planes cut from the circle. An empty arc set (the obstacle
    leaves no direction at speed u_min) gives the convex answer pushed out to
    the circle, with ``feasible`` False.
    """
    x0 = np.asarray(nu, dtype=np.float64)
    a = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(bounds, dtype=np.float64).reshape(-1)
    q, ok = project(x0, a, b, u_max)
    nq = math.hypot(float(q[0]), float(q[1]))
    if nq >= u_min - _TOL or u_min <= 0.0:
        return q, ok
    cands: list[FloatArray] = []
    n0 = math.hypot(float(x0[0]), float(x0[1]))
    if n0 > 1e-12:
        cands.append(x0 * (u_min / n0))
    for ai, bi in zip(a, b, strict=True):
        # a·x = b on the circle |x| = u_min: x = b a + ±√(u_min² − b²) a⊥.
        if abs(bi) <= u_min:
            h = math.sqrt(u_min * u_min - bi * bi)
            perp = np.array([-ai[1], ai[0]])
            cands.append(bi * ai + h * perp)
            cands.append(bi * ai - h * perp)
    feas = [c for c in cands if bool(np.all(a @ c >= b - 1e-7))]
    if not feas:
        direction = q if nq > 1e-12 else (x0 if n0 > 1e-12 else np.array([1.0, 0.0]))
        return direction * (u_min / math.hypot(float(direction[0]), float(direction[1]))), False
    best = min(feas, key=lambda c: float((c - x0) @ (c - x0)))
    return best, ok


def _ball(x: FloatArray, r: float) -> FloatArray:
    n = math.sqrt(float(x @ x))
    return x * (r / n) if n > r else x.copy()


def _any_perpendicular(n: FloatArray) -> FloatArray:
    if n.size == 2:
        return np.array([-n[1], n[0]])
    e = np.zeros(3)
    e[int(np.argmin(np.abs(n)))] = 1.0
    p = e - float(n @ e) * n
    out: FloatArray = p / math.sqrt(float(p @ p))
    return out


def _enumerate(x0: FloatArray, a: FloatArray, b: FloatArray, r: float) -> FloatArray | None:
    """The feasible KKT candidate nearest x0, or None when the set is empty."""
    dim = x0.size
    m = a.shape[0]
    best: FloatArray | None = None
    best_d = math.inf

    def consider(c: FloatArray) -> None:
        nonlocal best, best_d
        if float(c @ c) > r * r * (1.0 + 1e-12) + 1e-12:
            return
        if m and bool(np.any(a @ c < b - 1e-9 * (1.0 + abs(r)))):
            return
        d = float((c - x0) @ (c - x0))
        if d < best_d:
            best, best_d = c, d

    consider(_ball(x0, r))  # S = ∅ (ball inactive or radial)
    for k in range(1, min(m, dim) + 1):
        for s in combinations(range(m), k):
            a_s = a[list(s)]
            b_s = b[list(s)]
            gram = a_s @ a_s.T
            if abs(float(np.linalg.det(gram))) < 1e-12:
                continue  # parallel constraints: covered by a smaller set
            lam = np.linalg.solve(gram, b_s - a_s @ x0)
            p = x0 + a_s.T @ lam  # projection onto the affine set
            consider(p)
            if k < dim:
                # Nearest point of {a_s x = b_s} ∩ sphere: c0 (nearest to 0) + radial offset.
                c0 = a_s.T @ np.linalg.solve(gram, b_s)
                rest = r * r - float(c0 @ c0)
                if rest < 0.0:
                    continue
                off = p - c0
                no = math.sqrt(float(off @ off))
                if dim - k == 1:
                    if no < 1e-12:
                        off = _null_direction(a_s, dim)
                        no = 1.0
                    u = off / no
                    consider(c0 + math.sqrt(rest) * u)
                    consider(c0 - math.sqrt(rest) * u)
                else:
                    u = off / no if no >= 1e-12 else _null_direction(a_s, dim)
                    consider(c0 + math.sqrt(rest) * u)
    return best


def _null_direction(a_s: FloatArray, dim: int) -> FloatArray:
    """A unit vector orthogonal to the rows of ``a_s``."""
    _, _, vt = np.linalg.svd(np.vstack([a_s, np.zeros((1, dim))]))
    out: FloatArray = vt[-1]
    return out


# --------------------------------------------------------------------------- filter


class SafetyFilter:
    """The velocity safety filter: ν ↦ the nearest ν that keeps every barrier (module doc).

    Args:
        config: the safety parameters.
        limits: u_max bounds the filtered ν; ``config.u_min`` (not
            ``limits.u_min``) sets the non-stopping constraint.
        planar: surface vehicle (ν_z = 0).

    Counters: ``calls``, ``filtered`` (ν changed), ``infeasible`` (the
    constraints had to be relaxed: the keep-out cannot be guaranteed).
    """

    HOLD = 1.0
    """[s] how long a set-point is held before the backup manoeuvre in the
    turn-rate check (a few control steps)."""

    def __init__(
        self,
        config: SafetyConfig,
        limits: Limits,
        *,
        planar: bool = False,
        native: bool | None = None,
    ) -> None:
        if not isinstance(config, SafetyConfig):
            raise TypeError(f"SafetyFilter: config must be a SafetyConfig, got {config!r}")
        if not isinstance(limits, Limits):
            raise TypeError(f"SafetyFilter: limits must be a Limits, got {limits!r}")
        # the turn-rate check's compiled step (None: in Python), docs/safety.md
        self._turn_margin = _turn_kernel(native) if config.turn_limited else None
        self._turn_recoverable = (
            _turn_kernel(native, "turn_recoverable") if config.turn_limited else None
        )
        self.config = config
        self.limits = limits
        self.planar = bool(planar)
        self.calls = 0
        self.filtered = 0
        self.infeasible = 0
        self._grids: dict[
            float, tuple[float, FloatArray, int, FloatArray, FloatArray, FloatArray, FloatArray]
        ] = {}

    def constraints(
        self,
        own_position: FloatArray,
        own_velocity: FloatArray,
        obstacles: FloatArray,
        obstacle_velocities: FloatArray,
        predicted: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The barrier constraints n̂_o·ν ≥ b_o (docs/safety.md eq. B2).

        p̃_o = r̂_f + v̂_f τ − (r_o + v_o (τ_d + τ)) with (r̂_f, v̂_f) the own state
        predicted to t + τ_d (``predicted``, or r_f + v_f τ_d and v_f);
        h_o = |p̃_o| − (R_s + margin); b_o = n̂_o·v_o − α h_o.

        Returns:
            (normals (M, 3), bounds (M,), h (M,)).
        """
        c = self.config
        if predicted is None:
            r_hat = own_position + own_velocity * c.delay
            v_hat = own_velocity
        else:
            r_hat, v_hat = predicted
        p = (r_hat + v_hat * c.time_constant) - (obstacles + obstacle_velocities * c.horizon)
        if c.horizontal:
            p = p * np.array([1.0, 1.0, 0.0])
        dist = np.sqrt(np.einsum("ij,ij->i", p, p))
        now = own_position - obstacles  # fallback direction: the present line of sight
        if c.horizontal:
            now = now * np.array([1.0, 1.0, 0.0])
        small = dist < 1e-6
        if np.any(small):
            p = np.where(small[:, None], now, p)
            p[np.sqrt(np.einsum("ij,ij->i", p, p)) < 1e-9] = (1.0, 0.0, 0.0)
        n = p / np.sqrt(np.einsum("ij,ij->i", p, p))[:, None]
        h = dist - (c.radius + c.margin)
        bounds = np.einsum("ij,ij->i", n, obstacle_velocities) - c.decay * h
        return n, bounds, h

    SINGLE_CANDIDATE = True
    """The turn-rate check tests the step's own set-point with a 1-D copy of its
    margin arithmetic (a third cheaper); False: with the candidate-grid version
    (the same numbers; the tests compare the two)."""

    CLEAR_SLACK = 1e-9
    """Relative slack of :meth:`_clear`: far above the few ulps by which its float
    arithmetic can differ from :meth:`constraints`' array arithmetic."""

    def _clear(
        self,
        x: FloatArray,
        own_position: FloatArray,
        own_velocity: FloatArray,
        obstacles: FloatArray,
        obstacle_velocities: FloatArray,
        predicted: tuple[FloatArray, FloatArray] | None,
    ) -> bool:
        """Whether ν = ``x`` meets every barrier (B2) by a clear margin: the test of
        :meth:`filter` on :meth:`constraints`, in floats, with a relative slack
        (:data:`CLEAR_SLACK`) so that it never says True where the array test would
        say False. False only means "decide with the arrays"; the filter's result is
        the same either way, found sooner (most steps are far from every barrier)."""
        c = self.config
        if predicted is None:
            rx, ry, rz = own_position.tolist()
            vx, vy, vz = own_velocity.tolist()
            rx, ry, rz = rx + vx * c.delay, ry + vy * c.delay, rz + vz * c.delay
        else:
            rx, ry, rz = predicted[0].tolist()
            vx, vy, vz = predicted[1].tolist()
        tc, th = c.time_constant, c.horizon
        ax, ay, az = rx + vx * tc, ry + vy * tc, rz + vz * tc
        nx, ny, nz = x.tolist()
        reach = c.radius + c.margin
        flat = c.horizontal
        for (ox, oy, oz), (wx, wy, wz) in zip(
            obstacles.tolist(), obstacle_velocities.tolist(), strict=True
        ):
            px, py = ax - (ox + wx * th), ay - (oy + wy * th)
            pz = az - (oz + wz * th)
            if flat:
                pz *= 0.0  # as p * (1, 1, 0): 0, or NaN for a non-finite height
            dist = math.sqrt(px * px + py * py + pz * pz)
            if not dist >= 1e-3:  # near the fallback direction (or not finite): arrays
                return False
            dot_x = (px * nx + py * ny + pz * nz) / dist
            dot_w = (px * wx + py * wy + pz * wz) / dist
            damp = c.decay * (dist - reach)
            gap = dot_x - (dot_w - damp)
            slack = self.CLEAR_SLACK * (abs(dot_x) + abs(dot_w) + abs(damp) + 1.0)
            if not gap > slack:
                return False
        return True

    def passthrough(self, nu: FloatArray) -> FloatArray:
        """ν as :meth:`filter` returns it when no barrier is active: planar ν_z = 0,
        clipped to u_max (the speed limit is not a safety action)."""
        x = np.array(nu, dtype=np.float64)
        if self.planar:
            x[2] = 0.0
        u_max = self.limits.u_max
        norm0 = math.hypot(*x.tolist())
        if norm0 > u_max:
            x *= u_max / norm0
        return x

    def filter(
        self,
        own_position: ArrayLike,
        own_velocity: ArrayLike,
        nu: ArrayLike,
        obstacles: ArrayLike,
        obstacle_velocities: ArrayLike | None = None,
        *,
        predicted: tuple[FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, SafetyAction]:
        """The safe set-point and whether the filter changed it.

        Args:
            own_position, own_velocity: (3,) the follower now [m, m/s].
            nu: (3,) the nominal set-point [m/s].
            obstacles: (M, 3) positions of the leader and neighbours [m].
            obstacle_velocities: (M, 3) their velocities [m/s] (None: at rest).
            predicted: the own (position, velocity) at t + τ_d predicted from the
                set-points already sent (:meth:`SafetyLayer.predict`), or None
                for a constant-velocity prediction.

        Returns:
            (ν_safe (3,), SafetyAction.FILTERED or NONE).
        """
        self.calls += 1
        r = np.asarray(own_position, dtype=np.float64)
        v = np.asarray(own_velocity, dtype=np.float64)
        x = np.asarray(nu, dtype=np.float64).copy()
        obs = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        vel = (
            np.zeros_like(obs)
            if obstacle_velocities is None
            else np.asarray(obstacle_velocities, dtype=np.float64).reshape(-1, 3)
        )
        if self.planar:
            x[2] = 0.0
        u_max = self.limits.u_max
        norm0 = math.hypot(*x.tolist())
        if norm0 > u_max:  # the speed limit is not a safety action
            x *= u_max / norm0
        if obs.shape[0] == 0:
            return x, SafetyAction.NONE
        u_min = self.config.u_min
        speed_h = math.hypot(float(x[0]), float(x[1]))
        fast = (u_min <= 0.0 or speed_h >= u_min) and self._clear(x, r, v, obs, vel, predicted)
        if fast:
            n = bounds = np.zeros(0)  # not needed: every barrier holds
        else:
            n, bounds, _ = self.constraints(r, v, obs, vel, predicted)
        if fast or (bool(np.all(n @ x >= bounds)) and (u_min <= 0.0 or speed_h >= u_min)):
            if not self.config.turn_limited:
                return x, SafetyAction.NONE
            out, ok = self._turning(x, x, r, v, obs, vel, predicted)
            if not ok:
                self.infeasible += 1
            # x itself back (recoverable): unchanged, as x is finite on this branch
            # (a NaN fails every barrier test above) the test below would say too
            if out is x or float(np.max(np.abs(out - x))) <= 1e-12:
                return x, SafetyAction.NONE
            self.filtered += 1
            return out, SafetyAction.FILTERED
        two_d = self.planar or self.config.horizontal
        if two_d:
            # Constraints on ν_xy; ν_z (0 when planar) keeps its value and its share of u_max.
            vz = float(x[2])
            r_xy = math.sqrt(max(u_max * u_max - vz * vz, 0.0))
            a2 = n[:, :2]
            norms = np.sqrt(np.einsum("ij,ij->i", a2, a2))
            keep = norms > 1e-9
            a2 = a2[keep] / norms[keep][:, None]
            b2 = (bounds[keep] - n[keep, 2] * vz) / norms[keep]
            if u_min > 0.0 and r_xy >= u_min:
                y, ok = project_min_speed(x[:2], a2, b2, r_xy, u_min)
            else:
                y, ok = project(x[:2], a2, b2, r_xy)
            out = np.array([y[0], y[1], vz])
        else:
            out, ok = project(x, n, bounds, u_max)
            if u_min > 0.0 and math.hypot(float(out[0]), float(out[1])) < u_min:
                vz = float(out[2])
                r_xy = math.sqrt(max(u_max * u_max - vz * vz, 0.0))
                a2 = n[:, :2]
                b2 = bounds - n[:, 2] * vz
                norms = np.sqrt(np.einsum("ij,ij->i", a2, a2))
                keep = norms > 1e-9
                if r_xy >= u_min:
                    y, ok2 = project_min_speed(
                        x[:2], a2[keep] / norms[keep][:, None], b2[keep] / norms[keep], r_xy, u_min
                    )
                    ok = ok and ok2
                    out = np.array([y[0], y[1], vz])
        if self.config.turn_limited:
            out, ok_turn = self._turning(x, out, r, v, obs, vel, predicted)
            ok = ok and ok_turn
        if not ok:
            self.infeasible += 1
        norm = math.hypot(*out.tolist())
        if norm > u_max:
            out = out * (u_max / norm)
        if float(np.max(np.abs(out - x))) <= 1e-12:
            return x, SafetyAction.NONE
        self.filtered += 1
        return out, SafetyAction.FILTERED

    def _time_grid(
        self, w_b: float
    ) -> tuple[float, FloatArray, int, FloatArray, FloatArray, FloatArray, FloatArray]:
        """The backup check's time grid for a backup turning at ``w_b`` [rad/s]:
        (step, t, number of hold samples, turning time in the hold, speed lag in
        the hold, turning time in the backup, speed lag in the backup). A pure
        function of the configuration and w_b, so kept per w_b."""
        got = self._grids.get(w_b)
        if got is not None:
            return got
        c = self.config
        tau, t_d = c.time_constant, c.turn_delay
        backup = min(math.pi / w_b, 120.0) + 3.0 * tau + t_d + 5.0
        step = (self.HOLD + backup) / _N_GRID
        t: FloatArray = np.multiply(_GRID_INDEX, step)  # (k + 1) step
        mid = t - 0.5 * step
        n_hold = int(np.count_nonzero(mid <= self.HOLD))
        m1 = mid[:n_hold]
        lag1: FloatArray = np.exp(-m1 / tau) if tau > 0.0 else np.zeros(n_hold)
        tb = mid[n_hold:] - n_hold * step
        lag2: FloatArray = np.exp(-tb / tau) if tau > 0.0 else (tb <= 0.0).astype(np.float64)
        m1_turn: FloatArray = np.maximum(m1 - t_d, 0.0)
        tb_turn: FloatArray = np.maximum(tb - t_d, 0.0)
        out = (step, t, n_hold, m1_turn, lag1, tb_turn, lag2)
        # w_b takes a few values on a planar vehicle (u_min, u_max); with a vertical
        # rate it varies from step to step, and the grid is rebuilt (not kept)
        if len(self._grids) < 64:
            for a in (t, m1_turn, lag1, tb_turn, lag2):
                a.flags.writeable = False  # shared by every later call
            self._grids[w_b] = out
        return out

    def _margin_one(
        self,
        out: FloatArray,
        chi0: float,
        s0: float,
        p0: FloatArray,
        vo: FloatArray,
        h_now: FloatArray,
        near: int,
        reach: float,
        u_b: float,
    ) -> float:
        """:meth:`_turning`'s ``margins`` of the one candidate ``out`` (the step's common
        case): the same element-wise arithmetic on 1-D arrays, without the candidate
        axis, each trigonometric function taken once per sample, and the
        obstacles' coordinates as floats (bit for bit the same numbers).

        Compiled where the build has it (``turn_margin`` in ``_native.c``, the same
        numbers; None from it means "in Python": a value not finite, another type)."""
        c = self.config
        w_b = c.rate_at(u_b)
        cx, cy = out[:2].tolist()
        kern = self._turn_margin
        if kern is not None:
            got: float | None = kern(
                cx, cy, chi0, s0, c.turn_rate, c.turn_radius, c.time_constant,
                c.turn_delay, self.HOLD, _N_GRID, p0, vo, h_now, near, reach, u_b, w_b,
            )  # fmt: skip
            if got is not None:
                return got
        spd = float(np.hypot(cx, cy))  # np.hypot, as margins(): math.hypot can differ
        chi_c = float(np.arctan2(np.array([cy]), np.array([cx]))[0]) if spd > 1e-9 else chi0
        w1 = math.inf if c.turn_rate is None else c.turn_rate
        if c.turn_radius is not None:
            w1 = min(w1, max(spd, 1e-3) / c.turn_radius)
        step, t, n_hold, m1_turn, lag1, tb_turn, lag2 = self._time_grid(w_b)
        n_t = t.shape[0]
        head = np.empty(n_t)
        speed_t = np.empty(n_t)
        d1 = (chi_c - chi0 + math.pi) % _TWO_PI - math.pi
        sign1 = 1.0 if d1 > 0.0 else (-1.0 if d1 < 0.0 else 0.0)
        head1 = head[:n_hold]
        np.multiply(sign1, np.minimum(w1 * m1_turn, abs(d1)), out=head1)
        head1 += chi0
        sp1 = speed_t[:n_hold]
        np.multiply(s0 - spd, lag1, out=sp1)
        sp1 += spd
        cos_h, sin_h = np.empty(n_t), np.empty(n_t)  # the hold's part now, the rest below
        np.cos(head1, out=cos_h[:n_hold])
        np.sin(head1, out=sin_h[:n_hold])
        if n_hold:
            chi_h, s_h = float(head1[-1]), float(sp1[-1])
            dx_h = step * float(np.add.reduce(sp1 * cos_h[:n_hold]))
            dy_h = step * float(np.add.reduce(sp1 * sin_h[:n_hold]))
        else:
            chi_h, s_h, dx_h, dy_h = chi0, s0, 0.0, 0.0
        hold_time = n_hold * step
        ay = float(p0[near, 1]) + dy_h - float(vo[near, 1]) * hold_time
        ax = float(p0[near, 0]) + dx_h - float(vo[near, 0]) * hold_time
        chi_away = float(np.arctan2(np.array([ay]), np.array([ax]))[0])
        d2 = (chi_away - chi_h + math.pi) % _TWO_PI - math.pi
        sign2 = 1.0 if d2 > 0.0 else (-1.0 if d2 < 0.0 else 0.0)
        head2 = head[n_hold:]
        np.multiply(sign2, np.minimum(w_b * tb_turn, abs(d2)), out=head2)
        head2 += chi_h
        sp2 = speed_t[n_hold:]
        np.multiply(s_h - u_b, lag2, out=sp2)
        sp2 += u_b
        np.cos(head2, out=cos_h[n_hold:])
        np.sin(head2, out=sin_h[n_hold:])
        speed_t *= step
        disp_x = np.cumsum(np.multiply(speed_t, cos_h, out=cos_h))
        disp_y = np.cumsum(np.multiply(speed_t, sin_h, out=sin_h))
        worst = []
        rows = zip(p0.tolist(), vo.tolist(), h_now.tolist(), strict=True)
        for (px, py), (wx, wy), h0 in rows:
            rx = px + disp_x - wx * t
            ry = py + disp_y - wy * t
            h = np.sqrt(rx * rx + ry * ry) - reach
            floor = h0 if not h0 > 0.0 else 0.0  # min(0, h now); NaN stays NaN
            worst.append(float(np.minimum.reduce(h - floor)))
        return worst[0] if len(worst) == 1 else float(np.minimum.reduce(worst))

    def _turning(
        self,
        nominal: FloatArray,
        out: FloatArray,
        own_position: FloatArray,
        own_velocity: FloatArray,
        obstacles: FloatArray,
        obstacle_velocities: FloatArray,
        predicted: tuple[FloatArray, FloatArray] | None,
    ) -> tuple[FloatArray, bool]:
        """Backup check for a vehicle with a turn-rate limit (docs/safety.md, eq. T1-T2).

        The vehicle turns towards a set-point's course at its largest turn rate ω(speed) =
        min(turn_rate, speed/turn_radius) while its speed settles with τ. A set-point is
        *recoverable* when, held for ``HOLD`` seconds after the delay and then followed by
        the backup manoeuvre — turn at ω towards the direction away from the nearest
        obstacle and run at full speed, for π/ω + 3τ + 5 s — the predicted relative
        trajectory (obstacles at constant velocity) keeps every barrier h ≥ min(0, h now).
        ``out`` (the projection) is kept if recoverable; otherwise the recoverable set-point
        nearest the nominal among the nominal, the backup itself and 36 courses × {u_min,
        nominal speed, u_max}; if none is, the one with the largest worst margin, flagged
        infeasible. Horizontal plane; ν_z is kept.
        """
        c = self.config
        vz = float(out[2])
        u_top = math.sqrt(max(self.limits.u_max**2 - vz * vz, 0.0))
        if predicted is None:
            r_hat = own_position + own_velocity * c.delay
            v_hat = own_velocity
        else:
            r_hat, v_hat = predicted
        tested = False  # whether the compiled first test said "not recoverable"
        kern = self._turn_recoverable
        if kern is not None and self.SINGLE_CANDIDATE and _vec3(r_hat) and _vec3(v_hat):
            cx, cy = out[:2].tolist()
            rx, ry, rz = r_hat.tolist()
            vx, vy = v_hat[:2].tolist()
            got = kern(
                cx, cy, rx, ry, vx, vy, obstacles, obstacle_velocities, c.delay,
                c.radius + c.margin, u_top, c.u_min, c.turn_rate, c.turn_radius,
                c.time_constant, c.turn_delay, self.HOLD, _N_GRID, rz,
            )  # fmt: skip
            if got is not None:  # margin_one(u_top) where >= 0, else margin_one(u_min)
                if got >= 0.0:
                    return out, True
                tested = True
        p0 = (r_hat - (obstacles + obstacle_velocities * c.delay))[:, :2]  # (M, 2) at t + τ_d
        vo = obstacle_velocities[:, :2]
        reach = c.radius + c.margin
        h_now = np.sqrt(np.einsum("md,md->m", p0, p0)) - reach
        s0 = math.hypot(float(v_hat[0]), float(v_hat[1]))
        chi0 = (
            math.atan2(float(v_hat[1]), float(v_hat[0]))
            if s0 > 1e-6
            else math.atan2(float(out[1]), float(out[0]))
        )
        near = int(np.argmin(h_now))
        away = p0[near] / max(float(np.hypot(*p0[near])), 1e-9)

        def margins(cand: FloatArray, u_b: float) -> FloatArray:
            """Worst barrier margin along each candidate's hold + backup trajectory."""
            w_b = c.rate_at(u_b)
            cx, cy = cand[:, 0], cand[:, 1]
            spd = np.hypot(cx, cy)
            chi_c = np.where(spd > 1e-9, np.arctan2(cy, cx), chi0)
            # Time grid: HOLD of the candidate, then the backup.
            w1 = np.full(spd.shape, math.inf if c.turn_rate is None else c.turn_rate)
            if c.turn_radius is not None:  # each candidate's turn rate at its speed
                w1 = np.minimum(w1, np.maximum(spd, 1e-3) / c.turn_radius)
            step, t, n_hold, m1_turn, lag1, tb_turn, lag2 = self._time_grid(w_b)
            # the hold: turn towards the candidate's course at w1, speed settling with τ
            # The turn to make, in [−π, π): written out rather than angles.wrap_pi
            # (−π, π], the package's primitive for every reported angle. Here it is
            # the backup check's arithmetic, and the two differ in the last bit
            # inside the interval (this form rounds x + π), so the primitive would
            # change the stored benchmark's numbers; margin_one repeats it exactly.
            d1 = np.remainder(chi_c - chi0 + math.pi, _TWO_PI) - math.pi
            head1 = chi0 + np.sign(d1)[:, None] * np.minimum(
                w1[:, None] * m1_turn[None, :], np.abs(d1)[:, None]
            )
            sp1 = spd[:, None] + (s0 - spd[:, None]) * lag1[None, :]
            if n_hold:
                chi_h, s_h = head1[:, -1], sp1[:, -1]
                dx_h = step * (sp1 * np.cos(head1)).sum(axis=1)
                dy_h = step * (sp1 * np.sin(head1)).sum(axis=1)
            else:
                chi_h, s_h = np.full(cand.shape[0], chi0), np.full(cand.shape[0], s0)
                dx_h = dy_h = np.zeros(cand.shape[0])
            # the backup: turn away from the nearest obstacle at w_b, run at u_b
            hold_time = n_hold * step
            chi_away = np.arctan2(
                p0[near, 1] + dy_h - vo[near, 1] * hold_time,
                p0[near, 0] + dx_h - vo[near, 0] * hold_time,
            )
            d2 = np.remainder(chi_away - chi_h + math.pi, _TWO_PI) - math.pi
            head2 = chi_h[:, None] + np.sign(d2)[:, None] * np.minimum(
                w_b * tb_turn[None, :], np.abs(d2)[:, None]
            )
            sp2 = u_b + (s_h[:, None] - u_b) * lag2[None, :]
            head = np.concatenate([head1, head2], axis=1)  # (K, N)
            speed_t = np.concatenate([sp1, sp2], axis=1) * step
            disp_x = np.cumsum(speed_t * np.cos(head), axis=1)
            disp_y = np.cumsum(speed_t * np.sin(head), axis=1)
            # relative position to each obstacle (M) at each time (N): (K, M, N)
            rx = p0[None, :, 0, None] + disp_x[:, None, :] - vo[None, :, 0, None] * t
            ry = p0[None, :, 1, None] + disp_y[:, None, :] - vo[None, :, 1, None] * t
            h = np.sqrt(rx * rx + ry * ry) - reach
            floor = np.minimum(0.0, h_now)[None, :, None]
            worst: FloatArray = (h - floor).min(axis=(1, 2))  # (K,)
            return worst

        def margin_one(u_b: float) -> float:
            return self._margin_one(out, chi0, s0, p0, vo, h_now, near, reach, u_b)

        def best_backup(cand: FloatArray) -> FloatArray:
            # recoverable if the backup at full speed or at the slowest speed is
            out: FloatArray = np.maximum(margins(cand, u_top), margins(cand, c.u_min))
            return out

        # recoverable if either backup is: the full-speed one decides most steps alone
        if self.SINGLE_CANDIDATE:
            if not tested and (margin_one(u_top) >= 0.0 or margin_one(c.u_min) >= 0.0):
                return out, True
        elif float(margins(out[:2][None, :], u_top)[0]) >= 0.0 or (
            float(margins(out[:2][None, :], c.u_min)[0]) >= 0.0
        ):
            return out, True
        s_nom = min(max(math.hypot(float(nominal[0]), float(nominal[1])), c.u_min), u_top)
        speeds = np.unique(np.array([c.u_min, s_nom, u_top]))
        courses = np.arange(36) * (_TWO_PI / 36.0)
        grid = speeds[:, None, None] * np.stack([np.cos(courses), np.sin(courses)], axis=1)
        cand = np.vstack([nominal[:2], u_top * away, grid.reshape(-1, 2)])  # (K, 2)
        worst = best_backup(cand)
        safe = worst >= 0.0
        if bool(np.any(safe)):
            gap = np.einsum("kd,kd->k", cand - nominal[:2], cand - nominal[:2])
            k = int(np.argmin(np.where(safe, gap, np.inf)))
            return np.array([cand[k, 0], cand[k, 1], vz]), True
        k = int(np.argmax(worst))
        return np.array([cand[k, 0], cand[k, 1], vz]), False


# --------------------------------------------------------------------------- go-around


class GoAround:
    """Reference shaper: the slot is reached round the keep-out, not through it.

    Each step (docs/safety.md, "go-around"), in the leader's horizontal course
    frame (x ahead, y starboard): if the straight segment from the follower's
    relative position q to the target slot 𝐃(D, Ψ, Φ) comes closer to the
    leader than q and passes within R_go of it (or, with ``bow_length`` > 0,
    crosses the bow line: the first ``bow_length`` metres ahead of the leader),
    the reference becomes an aim towards a via point V on the circle of radius
    R_v = 1.05 R_go: the tangent point from q advanced along the circle by
    β = min(π/2, 2 acos((R_s + margin)/R_v)), never past Ψ, and moved out
    along the ray q → V to at least ``reach`` from q. The straight run to V
    cuts inside the via circle (at most to R_v cos β from a point on it, less
    from farther out); the velocity filter keeps the follower outside
    R_s + margin. The side is the one a follower of speed u_max beside a
    leader at v_l covers sooner (:meth:`route_time`), or the stern when a bow
    line is set; it is kept until the straight segment q → 𝐃 is safe, which
    ends the manoeuvre, or the reference changes, which starts it afresh. A
    slot whose horizontal distance D cos Φ is inside R_v is not gone round (the
    filter alone guards it). ``activations`` counts manoeuvres.
    """

    VIA_FACTOR = 1.05
    """R_v / R_go: the via circle lies just outside the trigger radius."""

    def __init__(self, config: SafetyConfig, limits: Limits) -> None:
        self.config = config
        self.limits = limits
        self.activations = 0
        self.reset()

    def reset(self) -> None:
        self.active = False
        self._sense = 1.0
        self._left = 0.0
        self._target: tuple[float, float, float] | None = None
        self._course: float | None = None

    def _leader_course(self, v: FloatArray, course: float | None) -> float | None:
        if course is not None:
            self._course = course
        elif math.hypot(float(v[0]), float(v[1])) >= DEFAULT_STOPPED_SPEED:
            self._course = math.atan2(float(v[1]), float(v[0]))
        return self._course

    def crosses(self, q: FloatArray, slot: FloatArray) -> bool:
        """Whether the segment q → slot (leader frame, x ahead, y starboard) is unsafe."""
        qx, qy = (float(a) for a in q[:2])
        sx, sy = (float(a) for a in slot[:2])
        return self._crosses(qx, qy, sx, sy)

    def _crosses(self, qx: float, qy: float, sx: float, sy: float) -> bool:
        c = self.config
        r_go = c.go_around_radius
        dx, dy = sx - qx, sy - qy
        dd = dx * dx + dy * dy
        s = 0.0 if dd < 1e-12 else min(1.0, max(0.0, -(qx * dx + qy * dy) / dd))
        # s = 0: the straight path leads away from the leader from the start (a
        # follower pushed inside R_go on its own side): nothing to go round
        if s > 0.0 and math.hypot(qx + s * dx, qy + s * dy) < r_go:
            return True
        if c.bow_length > 0.0:
            tol = 0.05 * max(abs(sy), abs(qy), 1.0)
            if qy * sy < 0.0 and min(abs(qy), abs(sy)) > tol:
                u = qy / (qy - sy)  # where y = 0
                x_cross = qx + u * dx
                if 0.0 <= x_cross <= c.bow_length:
                    return True
        return False

    @staticmethod
    def route_time(
        q: FloatArray, slot: FloatArray, sense: float, radius: float, speed: float, u_max: float
    ) -> float:
        """Time [s] for a follower of top speed ``u_max`` beside a leader moving
        at ``speed`` along x to go from q to ``slot`` (leader frame) round the
        circle of ``radius`` in ``sense`` (+1: bearing increasing): tangent, arc
        (in 8 chords), tangent, each at the largest relative speed along it,
        −(d·v_l) + √((d·v_l)² + u_max² − |v_l|²), floored at 0.1 u_max."""
        floor = 0.1 * u_max
        spare = u_max * u_max - speed * speed

        def leg(a: FloatArray, b: FloatArray) -> float:
            d = b - a
            n = math.hypot(float(d[0]), float(d[1]))
            if n < 1e-9:
                return 0.0
            dv = speed * float(d[0]) / n
            rate = -dv + math.sqrt(max(dv * dv + spare, 0.0))
            return n / max(rate, floor)

        def polar(p: FloatArray) -> tuple[float, float]:
            return math.hypot(float(p[0]), float(p[1])), math.atan2(float(p[1]), float(p[0]))

        rho_q, psi_q = polar(q)
        rho_s, psi_s = polar(slot)
        a = psi_q + sense * math.acos(min(1.0, radius / max(rho_q, 1e-9)))
        b = psi_s - sense * math.acos(min(1.0, radius / max(rho_s, 1e-9)))
        arc = ((b - a) * sense) % _TWO_PI
        angles = [a + sense * arc * k / 8 for k in range(9)]
        pts = [q] + [radius * np.array([math.cos(x), math.sin(x)]) for x in angles] + [slot]
        return sum(leg(pts[i], pts[i + 1]) for i in range(len(pts) - 1))

    @staticmethod
    def stern_sense(psi_from: float, psi_to: float) -> float:
        """+1 (clockwise, bearing increasing) or −1: the way from ``psi_from`` to
        ``psi_to`` [rad] that passes the stern (bearing π), not the bow (0)."""
        a, b = psi_from % _TWO_PI, psi_to % _TWO_PI
        return 1.0 if a <= b else -1.0

    def aim(self, q: FloatArray, sense: float, left: float, reach: float = 0.0) -> FloatArray:
        """The aim (leader frame, horizontal) for the follower at q going round in
        ``sense`` with ``left`` [rad] of bearing still to go: the via point V on
        the circle R_v = 1.05 R_go, the tangent point from q advanced by
        β = min(π/2, 2 acos((R_s + margin)/R_v)) and never past the slot's
        bearing; moved out along the ray q → V to at least ``reach`` from q."""
        c = self.config
        r_v = self.VIA_FACTOR * c.go_around_radius
        rho = math.hypot(float(q[0]), float(q[1]))
        psi_q = math.atan2(float(q[1]), float(q[0]))
        inner = c.radius + c.margin
        advance = math.acos(min(1.0, r_v / rho)) if rho > 0.0 else 0.0
        advance += min(0.5 * math.pi, 2.0 * math.acos(min(1.0, inner / r_v)))
        psi_v = psi_q + sense * min(advance, left)
        via: FloatArray = r_v * np.array([math.cos(psi_v), math.sin(psi_v)])
        run = via - q
        n = math.hypot(float(run[0]), float(run[1]))
        if reach > 0.0 and 0.1 * r_v < n < reach:  # aim out along the ray q -> V
            via = q + run * (reach / n)
        return via

    def shape(
        self,
        t: float,
        own_position: FloatArray,
        leader_position: FloatArray,
        leader_velocity: FloatArray,
        formation: Formation,
        *,
        course: float | None = None,
        reach: float = 0.0,
    ) -> Formation:
        """The formation to steer to at ``t``: ``formation`` itself, or the aim's.

        ``course`` [rad]: the leader's course as the caller's law uses it (a
        held heading, docs/guidance-law.md G23); None: from ``leader_velocity``
        above 0.3 m/s, else the last one.
        ``reach`` [m]: the aim lies at least this far from the follower along
        the tangent, so a law whose look-ahead is longer than the way to the
        tangent point still steers along it; the Follower passes its
        Δ_E = k_0 + k_l, at most 2 D.
        """
        course = self._leader_course(leader_velocity, course)
        if course is None or not self.config.go_around:
            self.active = False
            return formation
        key = (formation.distance, formation.bearing, formation.elevation)
        if self.active and key != self._target:
            self.active = False  # a new reference: decide afresh
        ox, oy, _ = own_position.tolist()
        lx, ly, _ = leader_position.tolist()
        rx, ry = ox - lx, oy - ly
        cc, sc = math.cos(course), math.sin(course)
        qx, qy = cc * rx + sc * ry, -sc * rx + cc * ry
        dh = formation.distance * math.cos(formation.elevation)
        r_go = self.config.go_around_radius
        target = formation.bearing % _TWO_PI
        sx, sy = dh * math.cos(target), dh * math.sin(target)
        r_v = self.VIA_FACTOR * r_go
        if dh <= r_v or not self._crosses(qx, qy, sx, sy):
            self.active = False
            return formation
        q = np.array([qx, qy])
        slot = np.array([sx, sy])
        psi_q = math.atan2(float(q[1]), float(q[0])) % _TWO_PI
        if not self.active:
            self.active = True
            self.activations += 1
            self._target = key
            if self.config.bow_length > 0.0:
                self._sense = self.stern_sense(psi_q, target)
            else:
                speed = math.hypot(float(leader_velocity[0]), float(leader_velocity[1]))
                u = self.limits.u_max
                cw, ccw = (self.route_time(q, slot, k, r_v, speed, u) for k in (1.0, -1.0))
                self._sense = 1.0 if cw <= ccw else -1.0
            self._left = ((target - psi_q) * self._sense) % _TWO_PI
        left = ((target - psi_q) * self._sense) % _TWO_PI  # to go, in the travel sense
        if left > self._left + 0.5 * math.pi:  # wrapped: the follower is past Ψ
            left = 0.0
        self._left = left
        a = self.aim(q, self._sense, left, reach)
        h = math.hypot(float(a[0]), float(a[1]))
        z = formation.distance * math.sin(formation.elevation)  # the slot's height, kept
        return Formation(
            math.hypot(h, z),
            math.degrees(math.atan2(float(a[1]), float(a[0]))),
            math.degrees(math.atan2(z, h)),
        )


# --------------------------------------------------------------------------- layer


class SafetyLayer:
    """Filter + go-around + set-point pipeline: what a follower carries to be safe.

    :meth:`shape` (before the law) and :meth:`apply` (on the law's ν) are the
    two calls; :meth:`predict` gives the own state at t + τ_d from the
    set-points sent in the last τ_d through a first-order lag of time constant
    τ (exact for a kinematic vehicle, τ = 0).

    Counters: ``filtered`` and ``go_around`` (steps with that action),
    ``infeasible`` (steps where the keep-out could not be guaranteed).
    """

    def __init__(
        self,
        config: SafetyConfig,
        limits: Limits,
        *,
        planar: bool = False,
        native: bool | None = None,
    ) -> None:
        self.config = config
        self.filter = SafetyFilter(config, limits, planar=planar, native=native)
        # the prediction's compiled loop (None: in Python; docs/safety.md, "Compiled")
        self._predict_kernel = compiled.kernel("own_prediction", native)
        self.go_around_shaper = GoAround(config, limits)
        self.filtered = 0
        self.go_around = 0
        self.reset()

    @property
    def infeasible(self) -> int:
        return self.filter.infeasible

    def reset(self) -> None:
        self.go_around_shaper.reset()
        self._sent: deque[tuple[float, Vec3]] = deque()
        self._sent_speed: deque[float] = deque()  # |ν_j| of each entry of _sent
        self._nb_prev: tuple[float, FloatArray] | None = None

    def shape(
        self,
        t: float,
        own_position: FloatArray,
        leader_position: FloatArray | None,
        leader_velocity: FloatArray | None,
        formation: Formation,
        *,
        course: float | None = None,
        reach: float = 0.0,
    ) -> Formation:
        if leader_position is None or leader_velocity is None:
            self.go_around_shaper.reset()
            return formation
        return self.go_around_shaper.shape(
            t,
            own_position,
            leader_position,
            leader_velocity,
            formation,
            course=course,
            reach=reach,
        )

    def predict(
        self, t: float, position: FloatArray, velocity: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """(r̂, v̂) at t + τ_d: the sent set-points replayed through the lag."""
        c = self.config
        td, tau = c.delay, c.time_constant
        if td <= 0.0:
            return position.copy(), velocity.copy()
        rx, ry, rz = position.tolist()
        vx, vy, vz = velocity.tolist()
        kern = self._predict_kernel
        if kern is not None:  # the same numbers; None: a value the Python must handle
            got = kern(self._sent, t, td, tau, c.u_min, c.turn_rate, c.turn_radius,
                       rx, ry, rz, vx, vy, vz)  # fmt: skip
            if got is not None:
                gx, gy, gz, wx, wy, wz = got
                return np.array([gx, gy, gz]), np.array([wx, wy, wz])
        start = t
        sent = self._sent
        n = len(sent)
        turn = c.turn_limited
        # set-point j (sent at t_j) acts over [t_j + τ_d, t_{j+1} + τ_d]
        for j, (tj, nu) in enumerate(sent):
            t_next = sent[j + 1][0] if j + 1 < n else t
            lo = max(tj + td, start)
            hi = min(t_next + td, t + td)
            if hi <= lo:
                continue
            if lo > start:  # before the oldest known set-point acts: hold the velocity
                gap = lo - start
                rx, ry, rz = rx + vx * gap, ry + vy * gap, rz + vz * gap
            dur = hi - lo
            nx, ny, nz = nu
            if turn:
                rx, ry, rz, vx, vy, vz = self._turn_segment(rx, ry, rz, vx, vy, nu, dur)
            elif tau > 0.0:
                e = math.exp(-dur / tau)
                k = tau * (1.0 - e)
                rx += nx * dur + (vx - nx) * k
                ry += ny * dur + (vy - ny) * k
                rz += nz * dur + (vz - nz) * k
                vx, vy, vz = nx + (vx - nx) * e, ny + (vy - ny) * e, nz + (vz - nz) * e
            else:
                rx, ry, rz = rx + nx * dur, ry + ny * dur, rz + nz * dur
                vx, vy, vz = nx, ny, nz
            start = hi
        if start < t + td:
            gap = t + td - start
            rx, ry, rz = rx + vx * gap, ry + vy * gap, rz + vz * gap
        return np.array([rx, ry, rz]), np.array([vx, vy, vz])

    def _turn_segment(
        self, x: float, y: float, z: float, vx: float, vy: float, nu: Vec3, dur: float
    ) -> tuple[float, float, float, float, float, float]:
        """A set-point acting for ``dur`` on a vehicle that turns at most ω: the course
        turns towards ν's at ω, the horizontal speed (at least u_min) settles with τ,
        the vertical rate is taken at once (0.1 s sub-steps). Returns (r, v)."""
        c = self.config
        tau = c.time_constant
        nx, ny, nz = nu
        s_c = max(math.hypot(nx, ny), c.u_min)
        chi_c = math.atan2(ny, nx) if s_c > 1e-9 else None
        spd = math.hypot(vx, vy)
        chi = math.atan2(vy, vx) if spd > 1e-9 else (chi_c or 0.0)
        n = max(1, math.ceil(dur / 0.1))
        h = dur / n
        decay = math.exp(-h / tau) if tau > 0.0 else 0.0
        for _ in range(n):
            if chi_c is not None:
                w = c.rate_at(spd) * h
                chi += max(-w, min(w, wrap_pi(chi_c - chi)))
            spd = s_c + (spd - s_c) * decay
            x += spd * math.cos(chi) * h
            y += spd * math.sin(chi) * h
        return x, y, z + nz * dur, spd * math.cos(chi), spd * math.sin(chi), nz

    def _record(self, t: float, nu: FloatArray) -> None:
        sent = self._sent
        speeds = self._sent_speed
        x, y, z = nu.tolist()
        sent.append((t, (x, y, z)))
        speeds.append(math.sqrt(x * x + y * y + z * z))
        horizon = t - self.config.delay - 1e-9
        while len(sent) > 1 and sent[1][0] <= horizon:
            sent.popleft()
            speeds.popleft()

    def _far(
        self,
        own: VehicleState,
        nu: FloatArray,
        positions: Sequence[FloatArray],
        velocities: Sequence[FloatArray],
    ) -> bool:
        """Whether every barrier (B2) is inactive for the set-point ``nu`` (as the
        filter would use it: :meth:`SafetyFilter.passthrough`), so the filter
        would return it unchanged and need not run.

        The constraint n̂_o·ν ≥ n̂_o·v_o − α h_o holds whatever the direction n̂_o
        when |ν − v_o| ≤ α h_o. The predicted own state moves at most
        V = max(|v_f|, u_max, |ν_j|) over the replayed set-points ν_j (the lag
        only mixes them with v_f), so h_o ≥ |r_f − r_o| − (V + |v_o|) T_h − (R_s + margin).
        Never for a vehicle with a turn limit (its backup check always runs) or
        when ν is below the minimum speed (the filter would raise it).
        """
        c = self.config
        if c.turn_limited:
            return False
        nx, ny, nz = nu.tolist()
        if c.u_min > 0.0 and math.hypot(nx, ny) < c.u_min:
            return False
        rx, ry, rz = own.position.tolist()
        vx, vy, vz = own.velocity.tolist()
        horizon = c.horizon
        speed = max(math.sqrt(vx * vx + vy * vy + vz * vz), self.filter.limits.u_max)
        if self._sent_speed:  # with no obstacle ν is recorded unclipped
            speed = max(speed, max(self._sent_speed))
        keep = c.radius + c.margin
        flat = c.horizontal
        for pos, vel in zip(positions, velocities, strict=True):
            ox, oy, oz = pos.tolist()
            wx, wy, wz = vel.tolist()
            w = math.sqrt(wx * wx + wy * wy + wz * wz)
            dz = 0.0 if flat else rz - oz
            dist = math.sqrt((rx - ox) ** 2 + (ry - oy) ** 2 + dz * dz)
            h_low = dist - (speed + w) * horizon - keep
            rel = math.sqrt((nx - wx) ** 2 + (ny - wy) ** 2 + (nz - wz) ** 2)
            # slack of 1e-9 relative: the filter's own rounding cannot decide otherwise
            if not c.decay * h_low >= rel * (1.0 + 1e-9) + 1e-9:
                return False
        return True

    def _neighbour_velocities(self, t: float, nbs: FloatArray) -> FloatArray:
        prev = self._nb_prev
        self._nb_prev = (t, nbs.copy())
        if prev is None or prev[1].shape != nbs.shape or t <= prev[0]:
            return np.zeros_like(nbs)
        out: FloatArray = (nbs - prev[1]) / (t - prev[0])
        return out

    def apply(
        self,
        t: float,
        own: VehicleState,
        nu: FloatArray,
        leader_position: FloatArray | None,
        leader_velocity: FloatArray | None,
        neighbours: ArrayLike | Sequence[ArrayLike] = (),
    ) -> tuple[FloatArray, SafetyAction]:
        """Filter ν against the leader and the neighbours; record it for the prediction."""
        nbs = (
            _NO_NEIGHBOURS  # none (the default, or a Follower's validated empty list)
            if isinstance(neighbours, tuple | list) and not neighbours
            else np.asarray(neighbours, dtype=np.float64).reshape(-1, 3)
        )
        if leader_position is None:
            self.go_around_shaper.reset()  # no leader, no arc around it
        pos_list: list[FloatArray] = []
        vel_list: list[FloatArray] = []
        if leader_position is not None:
            pos_list.append(np.asarray(leader_position, dtype=np.float64))
            vel_list.append(
                np.zeros(3)
                if leader_velocity is None
                else np.asarray(leader_velocity, dtype=np.float64)
            )
        if nbs.shape[0]:
            ok = np.all(np.isfinite(nbs), axis=1)
            nbs_v = self._neighbour_velocities(t, nbs)
            pos_list.extend(nbs[ok])
            vel_list.extend(nbs_v[ok])
        nu = np.asarray(nu, dtype=np.float64)
        out = self.filter.passthrough(nu) if pos_list else nu
        if pos_list and self._far(own, out, pos_list, vel_list):
            self.filter.calls += 1
            self._record(t, out)
            if self.go_around_shaper.active:
                self.go_around += 1
                return out, SafetyAction.GO_AROUND
            return out, SafetyAction.NONE
        if pos_list:
            predicted = self.predict(t, own.position, own.velocity)
            out, action = self.filter.filter(
                own.position, own.velocity, nu, np.array(pos_list), np.array(vel_list),
                predicted=predicted,
            )  # fmt: skip
        else:
            out, action = nu.copy(), SafetyAction.NONE
        self._record(t, out)
        if action is SafetyAction.FILTERED:
            self.filtered += 1
        if self.go_around_shaper.active:
            self.go_around += 1
            action = SafetyAction.GO_AROUND
        return out, action


# --------------------------------------------------------------------------- wrapper


class LeaderTrack:
    """The wrapper's own leader estimate: the newest valid report, extrapolated.

    Reports with a non-finite number or one beyond the physical range
    (:data:`~flexfollow.geometry.MAX_COORDINATE`, ``MAX_VELOCITY``), an older
    stamp than the newest, or a stamp more than ``timeout`` ahead of the clock
    are ignored. A report without velocity takes the finite difference of the
    last two positions (the previous velocity is kept when that difference is
    beyond the range: two stamps a rounding error apart).
    """

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.reset()

    def reset(self) -> None:
        self._stamp: float | None = None
        self._pos = np.zeros(3)
        self._vel = np.zeros(3)

    def add(self, t: float, m: LeaderMeasurement) -> None:
        if not m.is_finite() or m.stamp > t + self.timeout:
            return
        if not within(m.position, MAX_COORDINATE):
            return
        if self._stamp is not None and m.stamp <= self._stamp:
            return
        if m.velocity is not None:
            vel = np.asarray(m.velocity, dtype=np.float64)
            if not within(vel, MAX_VELOCITY):
                return
        elif self._stamp is not None:
            with np.errstate(over="ignore"):
                vel = (m.position - self._pos) / (m.stamp - self._stamp)
            if not within(vel, MAX_VELOCITY):
                vel = self._vel
        else:
            vel = np.zeros(3)
        self._stamp, self._pos, self._vel = m.stamp, m.position.copy(), vel

    def state(self, t: float) -> tuple[FloatArray, FloatArray] | None:
        """(position, velocity) at ``t``, or None when unknown or older than the timeout."""
        if self._stamp is None or t - self._stamp > self.timeout:
            return None
        return self._pos + self._vel * (t - self._stamp), self._vel


class SafeController:
    """Any controller with the safety filter on its set-points (docs/safety.md, "wrapper").

    The wrapped controller computes its command as before; the wrapper keeps
    its own leader estimate (:class:`LeaderTrack`: it does not look inside the
    controller), projects the command's ν with :class:`SafetyFilter` against
    the leader and the neighbours it is given, and returns the command with
    ``safety`` set (the acceleration feed-forward is dropped when ν was
    changed: it belongs to the unfiltered ν). No go-around: the reference is
    the wrapped controller's own business.

    Args:
        controller: the controller to wrap.
        config: safety parameters (``go_around`` is ignored).
        limits: the speed limits the filtered ν respects.
        planar: surface vehicle.

    Attributes ``filtered``, ``infeasible`` count steps.

    The wrapper is :class:`~flexfollow.controller.Reformable` (has
    ``set_formation``, which a body's schedule needs) exactly when the wrapped
    controller is: constructing it around one returns a
    :class:`ReformableSafeController`, so ``Body(schedule=...)`` refuses a
    wrapper it could not reform when the body is built, not at the first change.
    A subclass of this class is what it is: derive from
    :class:`ReformableSafeController` for a reformable one.
    """

    accepts_neighbours = True

    def __new__(cls, *args: Any, **kwargs: Any) -> SafeController:
        # copy and pickle call cls.__new__(cls) with no arguments: the class is kept
        controller = args[0] if args else kwargs.get("controller")
        chosen = (
            ReformableSafeController
            if cls is SafeController and isinstance(controller, Reformable)
            else cls
        )
        return super().__new__(chosen)

    def __init__(
        self, controller: Controller, config: SafetyConfig, limits: Limits, *, planar: bool = False
    ) -> None:
        if not isinstance(controller, Controller):
            raise TypeError(f"SafeController: controller must be a Controller, got {controller!r}")
        if not isinstance(config, SafetyConfig):
            raise TypeError(f"SafeController: config must be a SafetyConfig, got {config!r}")
        if not isinstance(limits, Limits):
            raise TypeError(f"SafeController: limits must be a Limits, got {limits!r}")
        self.controller = controller
        self.config = replace(config, go_around=False)
        self.limits = limits
        self.planar = bool(planar)
        self.layer = SafetyLayer(self.config, limits, planar=self.planar)
        self.leader = LeaderTrack(config.leader_timeout)
        self.out_of_range_states = 0
        """Updates whose own state was beyond the physical range (answered with ν = 0)."""
        # a Protocol isinstance costs tens of µs: decided once, not every step
        self._neighbour_aware: NeighbourAware | None = (
            controller if isinstance(controller, NeighbourAware) else None
        )
        self._keeper: FormationKeeper | None = (
            controller if isinstance(controller, FormationKeeper) else None
        )

    @property
    def filtered(self) -> int:
        return self.layer.filtered

    @property
    def infeasible(self) -> int:
        return self.layer.infeasible

    @property
    def formation(self) -> Formation | None:
        """The wrapped controller's formation reference (None if it holds none:
        not a :class:`~flexfollow.controller.FormationKeeper`)."""
        return None if self._keeper is None else self._keeper.formation

    def update(
        self,
        t: float,
        own: VehicleState,
        leader: LeaderInput,
        *,
        neighbours: ArrayLike | Sequence[ArrayLike] = (),
    ) -> Command:
        aware = self._neighbour_aware
        nbs = _neighbour_list(neighbours)  # refused here, named, before any arithmetic
        if aware is not None:
            cmd = aware.update(t, own, leader, neighbours=neighbours)
        else:
            cmd = self.controller.update(t, own, leader)
        items: Sequence[LeaderMeasurement]
        if leader is None:
            items = ()
        elif isinstance(leader, LeaderMeasurement):
            items = (leader,)
        else:
            items = [m for m in leader if isinstance(m, LeaderMeasurement)]
        for m in items:
            self.leader.add(float(t), m)
        est = self.leader.state(float(t))
        lp, lv = (None, None) if est is None else est
        nu = np.asarray(cmd.velocity, dtype=np.float64)
        sent = nu.tolist()
        if not all(map(math.isfinite, sent)):
            nu = np.zeros(3)
        if not (within(own.position, MAX_COORDINATE) and within(own.velocity, MAX_VELOCITY)):
            # Own navigation beyond the physical range: no separation can be computed
            # from it, so nothing can be passed as safe. Stop, and count it.
            self.out_of_range_states += 1
            return Command.from_velocity(
                cmd.t, np.zeros(3), status=cmd.status, guidance=cmd.guidance,
                fallback_course=cmd.course, safety=SafetyAction.FILTERED,
            )  # fmt: skip
        out, action = self.layer.apply(float(t), own, nu, lp, lv, nbs)
        if action is SafetyAction.NONE and out.tolist() == sent:  # as np.array_equal
            return cmd
        acc = cmd.acceleration if action is SafetyAction.NONE else None
        return Command.from_velocity(
            cmd.t, out, status=cmd.status, guidance=cmd.guidance,
            fallback_course=cmd.course, acceleration=acc, safety=action,
        )  # fmt: skip


class ReformableSafeController(SafeController):
    """A :class:`SafeController` around a :class:`~flexfollow.controller.Reformable`
    controller (what ``SafeController(...)`` returns for one): it passes a
    schedule's reference changes on."""

    def __init__(
        self, controller: Controller, config: SafetyConfig, limits: Limits, *, planar: bool = False
    ) -> None:
        if not isinstance(controller, Reformable):
            raise TypeError(
                f"ReformableSafeController: the wrapped {type(controller).__name__} has no "
                "formation reference to change (flexfollow.controller.Reformable: "
                "set_formation); wrap it in a SafeController"
            )
        super().__init__(controller, config, limits, planar=planar)

    def set_formation(self, formation: Formation) -> None:
        """Pass a reference change to the wrapped controller."""
        cast(Reformable, self.controller).set_formation(formation)  # checked in __init__
