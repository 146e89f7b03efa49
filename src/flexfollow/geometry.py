"""Frames and rotations: paper eq. 2, the leader frame, NED ↔ ENU.

The library's world frame is NED (x north, y east, z down). ROS uses ENU
(x east, y north, z up); the helpers below convert vectors and headings.
Every function accepts a single (3,) vector or a stack (N, 3).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks, angles
from flexfollow.parameters import FrameKind

FloatArray = _checks.FloatArray

EPS = 1e-9
"""Norm below which a vector has no direction (docs/guidance-law.md, conventions)."""

MAX_COORDINATE = 1e9
"""|x| [m] per axis beyond which a position is refused: a local NED frame spans
at most Earth's circumference (4e7 m); beyond 1e9 m a float keeps no digit
of a metre's fraction, and the law's squares must stay finite."""

MAX_VELOCITY = 1e5
"""|v| [m/s] per axis beyond which a velocity is refused (far beyond any
vehicle; the law's products must stay finite)."""


def within(v: FloatArray, limit: float) -> bool:
    """All three entries of ``v`` within ±``limit`` (False for NaN): the physical-range
    test of a position (MAX_COORDINATE) or a velocity (MAX_VELOCITY), on floats."""
    x, y, z = v.tolist()
    return bool(-limit <= x <= limit and -limit <= y <= limit and -limit <= z <= limit)


NORTH = np.array([1.0, 0.0, 0.0])
DOWN = np.array([0.0, 0.0, 1.0])


def skew(a: ArrayLike) -> FloatArray:
    """The cross-product matrix [a]× with [a]× b = a × b."""
    x, y, z = _checks.vector3("skew: a", a)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotation_matrix(axis: ArrayLike, angle: float) -> FloatArray:
    """Angle-axis rotation, paper eq. 2 (Rodrigues' formula).

    ``R(u, θ) = cos θ I + sin θ [u]× + (1 − cos θ) u ⊗ u`` for a unit axis u;
    ``axis`` is normalised here and must not vanish. Positive θ turns
    counter-clockwise about ``axis`` (right-hand rule): about NED down, that
    is clockwise seen from above, so bearings rotate the way Ψ is measured.
    """
    ax = np.array(_checks.vector3("rotation_matrix: axis", axis))
    norm = float(np.linalg.norm(ax))
    if norm < EPS:
        raise ValueError(f"rotation_matrix: axis must not vanish, got {ax.tolist()!r}")
    u = ax / norm
    theta = _checks.finite("rotation_matrix: angle", angle)
    c, s = math.cos(theta), math.sin(theta)
    return c * np.eye(3) + s * skew(u) + (1.0 - c) * np.outer(u, u)


def unit(a: ArrayLike, fallback: ArrayLike) -> FloatArray:
    """``a/|a|`` row-wise, with ``fallback`` (broadcast) where ``|a| < 1e-9``."""
    arr = np.asarray(a, dtype=np.float64)
    norm = np.sqrt(np.einsum("...i,...i->...", arr, arr))[..., None]
    ok = norm >= EPS
    out: FloatArray = np.where(ok, arr / np.where(ok, norm, 1.0), fallback)
    return out


def leader_frame(
    direction: ArrayLike,
    kind: FrameKind | str = FrameKind.COURSE,
    last_forward: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The formation frame (x̂, ŷ, ẑ_f) from the leader direction t̂ (step 1).

    ``course``: x̂ = horizontal projection of t̂, normalised (a climbing leader
    does not tilt the formation); ``velocity``: x̂ = t̂. In both, ŷ = unit(ẑ × x̂)
    (horizontal, starboard) and ẑ_f = x̂ × ŷ. Where t̂ is vertical, x̂ is
    ``last_forward`` if given (its horizontal projection for ``course``),
    else north. Works row-wise on (N, 3) stacks.
    """
    k = _checks.choice("leader_frame: kind", kind, FrameKind)
    t = np.asarray(direction, dtype=np.float64)
    if last_forward is None:
        fallback = np.broadcast_to(NORTH, t.shape)
    else:
        fallback = np.broadcast_to(np.asarray(last_forward, dtype=np.float64), t.shape)
        if k is FrameKind.COURSE:
            fallback = unit(fallback * np.array([1.0, 1.0, 0.0]), NORTH)
        else:
            fallback = unit(fallback, NORTH)
    tx, ty, tz = t[..., 0], t[..., 1], t[..., 2]
    horiz = np.hypot(tx, ty)
    ok = horiz >= EPS
    if k is FrameKind.COURSE:
        h = np.where(ok, horiz, 1.0)
        xx, xy, xz = tx / h, ty / h, np.zeros_like(tx)
    else:
        n = np.sqrt(tx * tx + ty * ty + tz * tz)
        n = np.where(ok, n, 1.0)
        xx, xy, xz = tx / n, ty / n, tz / n
    xx = np.where(ok, xx, fallback[..., 0])
    xy = np.where(ok, xy, fallback[..., 1])
    xz = np.where(ok, xz, fallback[..., 2])
    hy = np.hypot(xx, xy)  # > 0: x̂ is never vertical here
    yx, yy = -xy / hy, xx / hy
    x_hat = np.stack([xx, xy, xz], axis=-1)
    y_hat = np.stack([yx, yy, np.zeros_like(yx)], axis=-1)
    z_hat = np.stack([-xz * yy, xz * yx, xx * yy - xy * yx], axis=-1)
    return x_hat, y_hat, z_hat


def formation_vector(
    distance: float,
    bearing: float,
    elevation: float,
    x_hat: ArrayLike,
    y_hat: ArrayLike,
    z_hat: ArrayLike,
) -> FloatArray:
    """𝐃 = D (cosΦ cosΨ x̂ + cosΦ sinΨ ŷ − sinΦ ẑ_f), angles in radians (step 2).

    This is eq. 1 read as spherical coordinates in the leader frame: equal to
    ``D R(ẑ_f × b̂, Φ) R(ẑ_f, Ψ) x̂`` with b̂ = R(ẑ_f, Ψ) x̂ (tests check it).
    """
    cp = math.cos(elevation)
    a = distance * cp * math.cos(bearing)
    b = distance * cp * math.sin(bearing)
    c = -distance * math.sin(elevation)
    return (
        a * np.asarray(x_hat, dtype=np.float64)
        + b * np.asarray(y_hat, dtype=np.float64)
        + c * np.asarray(z_hat, dtype=np.float64)
    )


def ned_to_enu(v: ArrayLike) -> FloatArray:
    """(north, east, down) → (east, north, up), row-wise."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"ned_to_enu: last axis must have length 3, got shape {a.shape}")
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def enu_to_ned(v: ArrayLike) -> FloatArray:
    """(east, north, up) → (north, east, down), row-wise (the same swap)."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"enu_to_ned: last axis must have length 3, got shape {a.shape}")
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def heading_to_enu_yaw(heading: float) -> float:
    """NED heading (clockwise from north) → ENU yaw (counter-clockwise from east), in (−π, π]."""
    return wrap_pi(math.pi / 2.0 - heading)


def enu_yaw_to_heading(yaw: float) -> float:
    """ENU yaw → NED heading in [0, 2π)."""
    return (math.pi / 2.0 - yaw) % (2.0 * math.pi)


def wrap_pi(angle: float) -> float:
    """Wrap an angle to (−π, π] (:func:`flexfollow.angles.wrap_pi`, the one primitive)."""
    return angles.wrap_pi(angle)
