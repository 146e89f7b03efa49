"""The follower guidance law (docs/guidance-law.md, steps 1-9).

:func:`guidance` is stateless: give it the follower and leader states and
the parameters, get the velocity reference ν and every intermediate the
plots and tests need. The stateful :class:`flexfollow.Follower` wraps it
with leader-state estimation, the last valid leader direction, the
equilibrium feed-forward and the lost-leader failsafe.

Two evaluation paths implement the same steps: a scalar path on Python
floats for one follower (a robot's 10-50 Hz loop, ≈ 10 µs a call) and a
vectorised numpy path for (N, 3) inputs (parameter sweeps, swarms). The
test suite checks that they agree row by row.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks, defaults
from flexfollow.avoidance import repulsion_batch, repulsion_one
from flexfollow.geometry import EPS, MAX_COORDINATE, MAX_VELOCITY, leader_frame, unit
from flexfollow.parameters import Formation, FrameKind, Gains, Limits, LookAhead, Repulsion

FloatArray = _checks.FloatArray

DEFAULT_STOPPED_SPEED = 0.3
"""v_lo [m/s]: leader speed below which the leader counts as stopped (step 1)."""


class Phase(IntEnum):
    """Which part of the manoeuvre the follower is in (step 9; logs only)."""

    APPROACH = 0
    """|l| ≥ k_0 + k_l: short look-ahead, pure-pursuit-like tail chase."""
    ASSEMBLY = 1
    """ε_f < |l| < k_0 + k_l: the look-ahead grows towards k_0 + k_l."""
    FORMATION = 2
    """|l| ≤ ε_f: in formation."""


class DirectionSource(IntEnum):
    """Where the leader direction t̂ came from (step 1)."""

    VELOCITY = 0
    """The leader's velocity (|v_l| ≥ v_lo)."""
    LAST = 1
    """The last valid direction (stopped leader, stateful follower)."""
    HEADING = 2
    """The leader's reported heading (stopped leader)."""
    DEFAULT = 3
    """North: nothing else was known."""


@dataclass(frozen=True)
class Guidance:
    """Output of :func:`guidance`, NED, SI.

    For a single follower, vectors have shape (3,), scalars are floats and
    ``direction_source`` / ``phase`` are enum members. For N followers,
    vectors are (N, 3), scalars (N,), and the two enums are int8 arrays of
    their values (compare with ``== Phase.FORMATION``).

    Attributes:
        velocity: ν, the velocity reference [m/s] (step 8, after repulsion).
        equilibrium: E = r_l + 𝐃 [m] (step 3).
        follow_point: F = E + Δ t̂ [m] (step 5).
        error: l = E − r_f [m] (eq. 4).
        lookahead: Δ [m] (step 4).
        direction: ĥ, unit commanded direction before repulsion (step 5).
        speed: u [m/s] after clamping to [u_min, u_max] (step 6).
        direction_source: where t̂ came from (step 1).
        phase: approach / assembly / formation (step 9).
        leader_direction: t̂ (step 1).
        forward: x̂, the formation frame's forward axis (step 1).
        formation_vector: 𝐃 [m] (step 2).
        avoidance: ν_oa [m/s] (step 8), zero without repulsion.
        slot_velocity: v_E [m/s], the feed-forward velocity used in step 6.
    """

    velocity: Any
    equilibrium: Any
    follow_point: Any
    error: Any
    lookahead: Any
    direction: Any
    speed: Any
    direction_source: Any
    phase: Any
    leader_direction: Any
    forward: Any
    formation_vector: Any
    avoidance: Any
    slot_velocity: Any = None


def formation_tolerance(formation: Formation) -> float:
    """ε_f default: max(1 m, 0.05 D) (step 9; :func:`flexfollow.defaults.formation_tolerance`)."""
    return defaults.formation_tolerance(formation.distance)


def guidance(
    follower_position: ArrayLike,
    leader_position: ArrayLike,
    leader_velocity: ArrayLike,
    formation: Formation,
    gains: Gains,
    limits: Limits,
    *,
    planar: bool = False,
    frame: FrameKind | str = FrameKind.COURSE,
    repulsion: Repulsion | None = None,
    leader_heading: ArrayLike | None = None,
    neighbours: ArrayLike | Sequence[ArrayLike] = (),
    last_direction: ArrayLike | None = None,
    last_forward: ArrayLike | None = None,
    equilibrium_velocity: ArrayLike | None = None,
    stopped_speed: float = DEFAULT_STOPPED_SPEED,
    tolerance: float | None = None,
    lookahead: LookAhead | str = LookAhead.LEADER,
    integral_offset: ArrayLike | None = None,
    turn_rate: ArrayLike | None = None,
    intercept: bool = False,
    hold_direction: bool = False,
    hold_pursuit: bool = True,
) -> Guidance:
    """Evaluate the guidance law (docs/guidance-law.md steps 1-9).

    Args:
        follower_position: r_f, (3,) or (N, 3) NED [m].
        leader_position: r_l, (3,) or (N, 3) [m].
        leader_velocity: v_l, (3,) or (N, 3) [m/s].
        formation, gains, limits: D/Ψ/Φ, k_0/k_l/k_p/k_s, u_min/u_max.
        planar: zero every vector's z before use (surface vehicles).
        frame: ``"course"`` (default) or ``"velocity"`` leader frame.
        repulsion: paper eq. 14 (or the bounded form); None for none.
        leader_heading: ψ_l [rad] used for t̂ when the leader is stopped
            (scalar, or (N,) in a batched call).
        neighbours: other vehicles to repel from besides the leader, (M, 3)
            (shared by all rows) or (N, M, 3); ignored without ``repulsion``.
        last_direction: the last valid t̂ (stateful callers), used first when
            the leader is stopped; any length (it is normalised) within
            ±MAX_VELOCITY per axis.
        last_forward: the last valid x̂, used when t̂ is vertical (the same range).
        equilibrium_velocity: v_E for step 6 (default v_l; the stateful
            follower passes v_l + d𝐃/dt for ``feedforward="equilibrium"``).
        stopped_speed: v_lo [m/s] > 0.
        tolerance: ε_f [m] for the formation phase (default max(1, 0.05 D)).
        lookahead: ``"leader"`` (F = E + Δ t̂, the paper) or ``"slot"``
            (F = E + Δ unit(v_E), the slot's own direction of motion, G7s;
            the same as ``"leader"`` when v_E = v_l).
        integral_offset: c [m], (3,) or (N, 3): the cross-track integral
            state; steps 5-6 use l + c instead of l (G16). None: 0.
        turn_rate: ω_l [rad/s] about NED down (positive to starboard), scalar
            or (N,): adds ω_l ẑ × 𝐃 to v_E (G9s, the slot's velocity in a
            turn). None: nothing added.
        intercept: with ``lookahead="slot"``, Δ is at least |v_E| T, T the
            time to intercept E at u_max (G22): far from E the follower
            steers a collision course to the moving slot instead of chasing it.
        hold_direction: treat the leader as stopped for t̂ and the look-ahead
            direction whatever its speed (the stateful follower's restart
            hysteresis, G23): t̂ comes from ``last_direction`` (or the heading).
        hold_pursuit: with ``hold_direction``, scale Δ by clamp(v_l·t̂ / v_lo,
            0, 1) instead of |v_l|/v_lo: a leader creeping backwards gets no
            look-ahead ahead of it and the follower pursues E (vehicles that
            can move any way); False keeps |v_l|/v_lo, so a follower that
            steers its heading keeps its bow along t̂ while it waits.

    Returns:
        :class:`Guidance`.

    Raises:
        ValueError / TypeError naming the argument for non-finite numbers,
        wrong shapes or wrong parameter types.
    """
    if not isinstance(formation, Formation):
        raise TypeError(f"formation must be a Formation, got {type(formation).__name__}")
    if not isinstance(gains, Gains):
        raise TypeError(f"gains must be a Gains, got {type(gains).__name__}")
    if not isinstance(limits, Limits):
        raise TypeError(f"limits must be a Limits, got {type(limits).__name__}")
    if repulsion is not None and not isinstance(repulsion, Repulsion):
        raise TypeError(f"repulsion must be a Repulsion or None, got {type(repulsion).__name__}")
    kind = _checks.choice("frame", frame, FrameKind)
    v_lo = _checks.at_least("stopped_speed", stopped_speed, 0.0, strict=True)
    eps_f = (
        formation_tolerance(formation)
        if tolerance is None
        else _checks.at_least("tolerance", tolerance, 0.0)
    )
    along_slot = _checks.choice("lookahead", lookahead, LookAhead) is LookAhead.SLOT
    batched = any(
        np.ndim(a) == 2
        for a in (follower_position, leader_position, leader_velocity, integral_offset)
        if a is not None
    )
    if not batched:
        return _guidance_one(
            _in_range("follower_position", follower_position, MAX_COORDINATE),
            _in_range("leader_position", leader_position, MAX_COORDINATE),
            _in_range("leader_velocity", leader_velocity, MAX_VELOCITY),
            formation,
            gains,
            limits,
            planar=bool(planar),
            velocity_frame=kind is FrameKind.VELOCITY,
            repulsion=repulsion,
            leader_heading=(
                None if leader_heading is None else _checks.finite("leader_heading", leader_heading)
            ),
            neighbours=_neighbour_list(neighbours),
            last_direction=(
                None
                if last_direction is None
                else _in_range("last_direction", last_direction, MAX_VELOCITY)
            ),
            last_forward=(
                None
                if last_forward is None
                else _in_range("last_forward", last_forward, MAX_VELOCITY)
            ),
            equilibrium_velocity=(
                None
                if equilibrium_velocity is None
                else _in_range("equilibrium_velocity", equilibrium_velocity, MAX_VELOCITY)
            ),
            v_lo=v_lo,
            eps_f=eps_f,
            along_slot=along_slot,
            integral_offset=(
                None
                if integral_offset is None
                else _in_range("integral_offset", integral_offset, MAX_COORDINATE)
            ),
            turn_rate=None if turn_rate is None else _turn_rate(turn_rate),
            intercept=bool(intercept) and along_slot,
            hold_direction=bool(hold_direction),
            hold_pursuit=bool(hold_pursuit),
        )
    return _guidance_batch(
        _batch_in_range("follower_position", follower_position, MAX_COORDINATE),
        _batch_in_range("leader_position", leader_position, MAX_COORDINATE),
        _batch_in_range("leader_velocity", leader_velocity, MAX_VELOCITY),
        formation,
        gains,
        limits,
        planar=bool(planar),
        kind=kind,
        repulsion=repulsion,
        leader_heading=leader_heading,
        neighbours=neighbours,
        last_direction=last_direction,
        last_forward=last_forward,
        equilibrium_velocity=equilibrium_velocity,
        v_lo=v_lo,
        eps_f=eps_f,
        along_slot=along_slot,
        integral_offset=integral_offset,
        turn_rate=turn_rate,
        intercept=bool(intercept) and along_slot,
        hold_direction=bool(hold_direction),
        hold_pursuit=bool(hold_pursuit),
    )


Vec = tuple[float, float, float]

MAX_TURN_RATE = 100.0
"""|ω| [rad/s] beyond which a turn rate is refused (16 turns a second)."""


def _turn_rate(value: Any) -> float:
    w = _checks.finite("turn_rate", value)
    if abs(w) > MAX_TURN_RATE:
        raise ValueError(
            f"turn_rate must lie within ±{MAX_TURN_RATE:g} rad/s (no vehicle turns faster), "
            f"got {value!r}"
        )
    return w


def _in_range(where: str, value: ArrayLike, limit: float) -> Vec:
    """A finite (3,) vector whose entries lie within ±``limit`` (see MAX_COORDINATE)."""
    a, b, c = _checks.vector3(where, value)
    if not (abs(a) <= limit and abs(b) <= limit and abs(c) <= limit):
        raise ValueError(
            f"{where} must lie within ±{limit:g} per axis (a physical range that keeps "
            f"the law's arithmetic finite), got {[a, b, c]!r}"
        )
    return a, b, c


def _batch_in_range(where: str, value: ArrayLike, limit: float) -> FloatArray:
    arr = _checks.vector(where, value, batch=True)
    if not np.all(np.abs(arr) <= limit):
        raise ValueError(
            f"{where} must lie within ±{limit:g} per axis (a physical range that keeps "
            f"the law's arithmetic finite), got a maximum of {float(np.max(np.abs(arr))):g}"
        )
    return arr


def _neighbour_list(neighbours: ArrayLike | Sequence[ArrayLike]) -> list[Vec]:
    if isinstance(neighbours, tuple) and not neighbours:  # the default: none, at once
        return []
    arr = np.asarray(neighbours, dtype=np.float64)
    if arr.size == 0:
        return []
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"neighbours must have shape (M, 3), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"neighbours must be finite, got {arr.tolist()!r}")
    if np.any(np.abs(arr) > MAX_COORDINATE):
        raise ValueError(
            f"neighbours must lie within ±{MAX_COORDINATE:g} m per axis "
            f"(flexfollow.geometry.MAX_COORDINATE), got {arr.tolist()!r}"
        )
    return [(float(a), float(b), float(c)) for a, b, c in arr.tolist()]


def _guidance_one(
    rf: Vec,
    rl: Vec,
    vl: Vec,
    formation: Formation,
    gains: Gains,
    limits: Limits,
    *,
    planar: bool,
    velocity_frame: bool,
    repulsion: Repulsion | None,
    leader_heading: float | None,
    neighbours: list[Vec],
    last_direction: Vec | None,
    last_forward: Vec | None,
    equilibrium_velocity: Vec | None,
    v_lo: float,
    eps_f: float,
    along_slot: bool = False,
    integral_offset: Vec | None = None,
    turn_rate: float | None = None,
    intercept: bool = False,
    hold_direction: bool = False,
    hold_pursuit: bool = True,
) -> Guidance:
    """Steps 1-9 for one follower, on Python floats."""
    sqrt = math.sqrt
    rfx, rfy, rfz = rf
    rlx, rly, rlz = rl
    vlx, vly, vlz = vl
    if planar:
        rfz = rlz = vlz = 0.0
        neighbours = [(a, b, 0.0) for a, b, _ in neighbours]

    # Step 1: leader direction t̂ and formation frame.
    speed_l = sqrt(vlx * vlx + vly * vly + vlz * vlz)
    tx = ty = tz = 0.0
    source = DirectionSource.DEFAULT
    if speed_l >= v_lo and speed_l >= EPS and not hold_direction:
        tx, ty, tz = vlx / speed_l, vly / speed_l, vlz / speed_l
        source = DirectionSource.VELOCITY
    else:
        if last_direction is not None:
            lx, ly, lz = last_direction
            if planar:
                lz = 0.0
            n = sqrt(lx * lx + ly * ly + lz * lz)
            if n >= EPS:
                tx, ty, tz = lx / n, ly / n, lz / n
                source = DirectionSource.LAST
        if source is DirectionSource.DEFAULT:
            if leader_heading is not None:
                tx, ty, tz = math.cos(leader_heading), math.sin(leader_heading), 0.0
                source = DirectionSource.HEADING
            else:
                tx, ty, tz = 1.0, 0.0, 0.0
    horiz = math.hypot(tx, ty)
    if horiz >= EPS:
        if velocity_frame:
            xx, xy, xz = tx, ty, tz
        else:
            xx, xy, xz = tx / horiz, ty / horiz, 0.0
    elif last_forward is not None and math.hypot(last_forward[0], last_forward[1]) >= EPS:
        xx, xy, xz = last_forward
        if not velocity_frame:
            xz = 0.0
        n = sqrt(xx * xx + xy * xy + xz * xz)
        xx, xy, xz = xx / n, xy / n, xz / n
    else:
        xx, xy, xz = 1.0, 0.0, 0.0
    hy = math.hypot(xx, xy)
    yx, yy = -xy / hy, xx / hy  # ŷ = unit(ẑ × x̂), horizontal
    zx, zy, zz = -xz * yy, xz * yx, xx * yy - xy * yx  # ẑ_f = x̂ × ŷ (ŷ_z = 0)

    # Step 2: formation vector 𝐃.
    dist = formation.distance
    psi, phi = formation.bearing, formation.elevation
    cphi = math.cos(phi)
    a = dist * cphi * math.cos(psi)
    b = dist * cphi * math.sin(psi)
    c = -dist * math.sin(phi)
    fdx = a * xx + b * yx + c * zx
    fdy = a * xy + b * yy + c * zy
    fdz = a * xz + c * zz
    if planar:
        fdz = 0.0

    # Step 3: equilibrium and error.
    ex, ey, ez = rlx + fdx, rly + fdy, rlz + fdz
    lx_, ly_, lz_ = ex - rfx, ey - rfy, ez - rfz
    l_norm = sqrt(lx_ * lx_ + ly_ * ly_ + lz_ * lz_)

    # Step 4: look-ahead distance.
    k0, kl = gains.k0, gains.kl
    delta = k0
    if kl > 0.0:
        ratio = l_norm / kl  # inf for subnormal k_l, where the term is 0 anyway
        if ratio < 40.0:  # exp(-1600) underflows to 0; skip the overflowing square
            delta += kl * math.exp(-ratio * ratio)
    if hold_direction and hold_pursuit:  # (G23): only the motion along the held t̂
        along = vlx * tx + vly * ty + vlz * tz
        delta *= min(max(along / v_lo, 0.0), 1.0)
    elif speed_l < v_lo:
        delta *= speed_l / v_lo

    # Step 6 input: the feed-forward velocity v_E (G9).
    if equilibrium_velocity is None:
        vex, vey, vez = vlx, vly, vlz
    else:
        vex, vey, vez = equilibrium_velocity
        if planar:
            vez = 0.0
    if turn_rate is not None:  # (G9s): + ω ẑ × 𝐃
        vex, vey = vex - turn_rate * fdy, vey + turn_rate * fdx

    # Step 5: follow-point and direction (G7; G7s along the slot's path).
    sx, sy, sz = tx, ty, tz
    if along_slot and not hold_direction:
        ve_norm = sqrt(vex * vex + vey * vey + vez * vez)
        if ve_norm >= v_lo and ve_norm >= EPS:
            sx, sy, sz = vex / ve_norm, vey / ve_norm, vez / ve_norm
            if intercept:  # (G22): |l + v_E T| = u_max T
                u2, vv = limits.u_max * limits.u_max, ve_norm * ve_norm
                if u2 > vv:
                    lv = lx_ * vex + ly_ * vey + lz_ * vez
                    t_int = (lv + sqrt(lv * lv + (u2 - vv) * l_norm * l_norm)) / (u2 - vv)
                    delta = max(delta, ve_norm * t_int)
    ax_, ay_, az_ = lx_, ly_, lz_
    if integral_offset is not None:  # (G16): the integral shifts the aim
        cx, cy, cz = integral_offset
        if planar:
            cz = 0.0
        ax_, ay_, az_ = lx_ + cx, ly_ + cy, lz_ + cz
    wx, wy, wz = ax_ + delta * sx, ay_ + delta * sy, az_ + delta * sz
    w_norm = sqrt(wx * wx + wy * wy + wz * wz)
    if w_norm >= EPS:
        hx, hy_, hz = wx / w_norm, wy / w_norm, wz / w_norm
    else:
        hx, hy_, hz = sx, sy, sz

    # Step 6: speed.
    u_max = limits.u_max
    e = ax_ * hx + ay_ * hy_ + az_ * hz
    u = vex * hx + vey * hy_ + vez * hz + gains.kp * u_max * e / sqrt(e * e + gains.ks * gains.ks)
    u = min(max(u, limits.u_min), u_max)

    # Steps 7-8: velocity reference and repulsion.
    nux, nuy, nuz = u * hx, u * hy_, u * hz
    oax = oay = oaz = 0.0
    if repulsion is not None and repulsion.strength > 0.0:
        oax, oay, oaz = repulsion_one((rlx - rfx, rly - rfy, rlz - rfz), repulsion)
        for nx, ny, nz in neighbours:
            px, py, pz = repulsion_one((nx - rfx, ny - rfy, nz - rfz), repulsion)
            oax, oay, oaz = oax + px, oay + py, oaz + pz
        if planar:
            oaz = 0.0
        nux, nuy, nuz = nux + oax, nuy + oay, nuz + oaz
        nu_norm = sqrt(nux * nux + nuy * nuy + nuz * nuz)
        if nu_norm > u_max:
            s = u_max / nu_norm
            nux, nuy, nuz = nux * s, nuy * s, nuz * s

    # Step 9: phase.
    if l_norm <= eps_f:
        phase = Phase.FORMATION
    elif l_norm < k0 + kl:
        phase = Phase.ASSEMBLY
    else:
        phase = Phase.APPROACH

    # one (10, 3) block whose rows are the vectors: one allocation, not ten
    rows = np.array(
        [
            nux, nuy, nuz,
            ex, ey, ez,
            ex + delta * sx, ey + delta * sy, ez + delta * sz,
            lx_, ly_, lz_,
            hx, hy_, hz,
            tx, ty, tz,
            xx, xy, xz,
            fdx, fdy, fdz,
            oax, oay, oaz,
            vex, vey, vez,
        ]
    ).reshape(10, 3)  # fmt: skip
    return _checks.unchecked(  # every field: Guidance(...) without its __init__
        Guidance,
        velocity=rows[0],
        equilibrium=rows[1],
        follow_point=rows[2],
        error=rows[3],
        lookahead=delta,
        direction=rows[4],
        speed=u,
        direction_source=source,
        phase=phase,
        leader_direction=rows[5],
        forward=rows[6],
        formation_vector=rows[7],
        avoidance=rows[8],
        slot_velocity=rows[9],
    )


def _rows(where: str, value: ArrayLike, n: int, limit: float | None = None) -> FloatArray:
    """A finite (3,) or (N, 3) array broadcast to (N, 3), within ±``limit`` if given."""
    if limit is None:
        arr = _checks.vector(where, value, batch=True)
    else:
        arr = _batch_in_range(where, value, limit)
    if arr.ndim == 2 and arr.shape[0] != n:
        raise ValueError(f"{where} must have {n} rows like the other inputs, got {arr.shape[0]}")
    return np.broadcast_to(arr, (n, 3))


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    out: FloatArray = np.einsum("ij,ij->i", a, b)
    return out


def _guidance_batch(
    rf: FloatArray,
    rl: FloatArray,
    vl: FloatArray,
    formation: Formation,
    gains: Gains,
    limits: Limits,
    *,
    planar: bool,
    kind: FrameKind,
    repulsion: Repulsion | None,
    leader_heading: ArrayLike | None,
    neighbours: ArrayLike | Sequence[ArrayLike],
    last_direction: ArrayLike | None,
    last_forward: ArrayLike | None,
    equilibrium_velocity: ArrayLike | None,
    v_lo: float,
    eps_f: float,
    along_slot: bool = False,
    integral_offset: ArrayLike | None = None,
    turn_rate: ArrayLike | None = None,
    intercept: bool = False,
    hold_direction: bool = False,
    hold_pursuit: bool = True,
) -> Guidance:
    """Steps 1-9 for N followers at once, vectorised over rows."""
    offset = (
        None
        if integral_offset is None
        else _batch_in_range("integral_offset", integral_offset, MAX_COORDINATE)
    )
    n = max(
        a.shape[0] if a.ndim == 2 else 1
        for a in (rf, rl, vl) + (() if offset is None else (offset,))
    )
    rf = _rows("follower_position", rf, n)
    rl = _rows("leader_position", rl, n)
    vl = _rows("leader_velocity", vl, n)
    if planar:
        flat = np.array([1.0, 1.0, 0.0])
        rf, rl, vl = rf * flat, rl * flat, vl * flat

    # Step 1.
    speed_l = np.sqrt(_dot(vl, vl))
    moving = (speed_l >= v_lo) & (speed_l >= EPS) & (not hold_direction)
    source = np.full(n, DirectionSource.DEFAULT, dtype=np.int8)
    t_hat = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (n, 3)).copy()
    if leader_heading is not None:
        h = np.asarray(leader_heading, dtype=np.float64)
        if h.shape not in ((), (1,), (n,)):
            raise ValueError(
                f"leader_heading must be a scalar or have shape ({n},) like the other "
                f"inputs, got shape {h.shape}"
            )
        h = np.broadcast_to(h, (n,))
        if not np.all(np.isfinite(h)):
            raise ValueError(f"leader_heading must be finite, got {h.tolist()!r}")
        t_hat = np.stack([np.cos(h), np.sin(h), np.zeros(n)], axis=1)
        source[:] = DirectionSource.HEADING
    if last_direction is not None:
        last = _rows("last_direction", last_direction, n, MAX_VELOCITY)
        if planar:
            last = last * np.array([1.0, 1.0, 0.0])
        last_norm = np.sqrt(_dot(last, last))
        have = last_norm >= EPS
        t_hat = np.where(have[:, None], last / np.where(have, last_norm, 1.0)[:, None], t_hat)
        source[have] = DirectionSource.LAST
    t_hat = np.where(moving[:, None], vl / np.where(moving, speed_l, 1.0)[:, None], t_hat)
    source[moving] = DirectionSource.VELOCITY
    fwd_fallback = None
    if last_forward is not None:
        lf = _rows("last_forward", last_forward, n, MAX_VELOCITY)
        lf_ok = np.hypot(lf[:, 0], lf[:, 1]) >= EPS
        fwd_fallback = np.where(lf_ok[:, None], unit(lf, np.array([1.0, 0.0, 0.0])), [1.0, 0, 0])
    x_hat, y_hat, z_hat = leader_frame(t_hat, kind, fwd_fallback)

    # Step 2.
    dist = formation.distance
    psi, phi = formation.bearing, formation.elevation
    cphi = math.cos(phi)
    d_vec = (
        (dist * cphi * math.cos(psi)) * x_hat
        + (dist * cphi * math.sin(psi)) * y_hat
        + (-dist * math.sin(phi)) * z_hat
    )
    if planar:
        d_vec[:, 2] = 0.0

    # Step 3.
    eq = rl + d_vec
    err = eq - rf
    l_norm = np.sqrt(_dot(err, err))

    # Step 4.
    k0, kl = gains.k0, gains.kl
    if kl > 0.0:
        with np.errstate(over="ignore"):  # subnormal k_l: the ratio is inf, the term 0
            ratio = np.minimum(l_norm / kl, 40.0)
        delta = k0 + kl * np.exp(-ratio * ratio)
    else:
        delta = np.full(n, k0)
    if hold_direction and hold_pursuit:  # (G23): only the motion along the held t̂
        delta = delta * np.clip(_dot(vl, t_hat) / v_lo, 0.0, 1.0)
    else:
        delta = np.where(speed_l >= v_lo, delta, delta * (speed_l / v_lo))

    # Step 6 input.
    if equilibrium_velocity is None:
        v_e = vl
    else:
        v_e = _rows("equilibrium_velocity", equilibrium_velocity, n)
        if not np.all(np.abs(v_e) <= MAX_VELOCITY):
            _batch_in_range("equilibrium_velocity", v_e, MAX_VELOCITY)
        if planar:
            v_e = v_e * np.array([1.0, 1.0, 0.0])
    if turn_rate is not None:
        w_arr = np.asarray(turn_rate, dtype=np.float64)
        if w_arr.shape not in ((), (1,), (n,)):
            raise ValueError(
                f"turn_rate must be a scalar or have shape ({n},) like the other inputs, "
                f"got shape {w_arr.shape}"
            )
        if not np.all(np.isfinite(w_arr)) or not np.all(np.abs(w_arr) <= MAX_TURN_RATE):
            raise ValueError(
                f"turn_rate must be finite and within ±{MAX_TURN_RATE:g} rad/s, "
                f"got {w_arr.tolist()!r}"
            )
        w_b = np.broadcast_to(w_arr, (n,))
        v_e = v_e + np.stack([-w_b * d_vec[:, 1], w_b * d_vec[:, 0], np.zeros(n)], axis=1)

    # Step 5.
    p_hat = t_hat
    if along_slot and not hold_direction:
        ve_norm = np.sqrt(_dot(v_e, v_e))
        ok = (ve_norm >= v_lo) & (ve_norm >= EPS)
        p_hat = np.where(ok[:, None], v_e / np.where(ok, ve_norm, 1.0)[:, None], t_hat)
        if intercept:
            u2, vv = limits.u_max * limits.u_max, ve_norm * ve_norm
            lv = _dot(err, v_e)
            can = ok & (u2 > vv)
            den = np.where(can, u2 - vv, 1.0)
            t_int = (lv + np.sqrt(lv * lv + np.where(can, u2 - vv, 0.0) * l_norm * l_norm)) / den
            delta = np.where(can, np.maximum(delta, ve_norm * t_int), delta)
    aim = err
    if offset is not None:
        c = _rows("integral_offset", offset, n)
        if planar:
            c = c * np.array([1.0, 1.0, 0.0])
        aim = err + c
    w = aim + delta[:, None] * p_hat
    h_hat = unit(w, p_hat)

    # Step 6.
    u_max = limits.u_max
    e = _dot(aim, h_hat)
    u = _dot(v_e, h_hat) + gains.kp * u_max * e / np.sqrt(e * e + gains.ks * gains.ks)
    u = np.clip(u, limits.u_min, u_max)

    # Steps 7-8.
    nu = u[:, None] * h_hat
    avoid = np.zeros((n, 3))
    if repulsion is not None and repulsion.strength > 0.0:
        avoid = repulsion_batch(rl - rf, repulsion)
        nb = np.asarray(neighbours, dtype=np.float64)
        if nb.size:
            if not np.all(np.isfinite(nb)):
                raise ValueError(f"neighbours must be finite, got {nb.tolist()!r}")
            if nb.ndim == 1:
                nb = nb.reshape(1, 3)
            if nb.ndim == 2:
                nb = np.broadcast_to(nb, (n, *nb.shape))
            if nb.ndim != 3 or nb.shape[0] != n or nb.shape[2] != 3:
                raise ValueError(f"neighbours must have shape (M, 3) or (N, M, 3), got {nb.shape}")
            if planar:
                nb = nb * np.array([1.0, 1.0, 0.0])
            rel = nb - rf[:, None, :]
            avoid = avoid + repulsion_batch(rel.reshape(-1, 3), repulsion).reshape(rel.shape).sum(
                axis=1
            )
        if planar:
            avoid[:, 2] = 0.0
        nu = nu + avoid
        nu_norm = np.sqrt(_dot(nu, nu))
        scale = np.where(nu_norm > u_max, u_max / np.where(nu_norm > 0.0, nu_norm, 1.0), 1.0)
        nu = nu * scale[:, None]

    # Step 9.
    phase = np.where(
        l_norm <= eps_f,
        Phase.FORMATION,
        np.where(l_norm < k0 + kl, Phase.ASSEMBLY, Phase.APPROACH),
    ).astype(np.int8)

    return Guidance(
        velocity=nu,
        equilibrium=eq,
        follow_point=eq + delta[:, None] * p_hat,
        error=err,
        lookahead=delta,
        direction=h_hat,
        speed=u,
        direction_source=source,
        phase=phase,
        leader_direction=t_hat,
        forward=x_hat,
        formation_vector=d_vec,
        avoidance=avoid,
        slot_velocity=np.array(v_e, dtype=np.float64),
    )
