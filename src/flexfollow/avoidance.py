"""Collision avoidance: the artificial potential field added to ν (paper eq. 14).

The follower acts as if pushed away by a repulsive charge at each
neighbour's position. With ``d`` the vector from the follower to the
neighbour (for the leader, ``d = r_l − r_f``, paper eq. 3):

* ``paper``   (eq. 14): ``ν_oa = −(C/|d|²) d̂``, optionally cut off beyond R;
* ``bounded`` (**[beyond]** the paper): ``ν_oa = −C (1/|d|² − 1/R²) d̂`` for
  |d| < R, zero beyond, so the push vanishes continuously at R and leaves no
  standing offset in a formation wider than R. Like Khatib's (1986) FIRAS
  field it has a finite reach R and vanishes at it; unlike FIRAS
  (η(1/ρ − 1/ρ₀)/ρ²) it keeps the paper's 1/d² fall-off inside R.

The minus sign makes ν_oa point from the neighbour to the follower (a
classic bug flips it; tests/test_avoidance.py checks the direction).
A neighbour at the follower's own position (|d| < 1e-9) has no direction
and contributes nothing. Terms of several neighbours add.
"""

from __future__ import annotations

import math

import numpy as np

from flexfollow import _checks
from flexfollow.parameters import Repulsion, RepulsionKind

FloatArray = _checks.FloatArray

_EPS = 1e-9


def repulsion_one(
    d: tuple[float, float, float], repulsion: Repulsion
) -> tuple[float, float, float]:
    """ν_oa for one neighbour, ``d`` = neighbour − follower [m]; returns m/s."""
    dx, dy, dz = d
    r2 = dx * dx + dy * dy + dz * dz
    r = math.sqrt(r2)
    if r < _EPS:
        return 0.0, 0.0, 0.0
    radius = repulsion.radius
    if radius is not None and r >= radius:
        return 0.0, 0.0, 0.0
    mag = repulsion.strength / r2
    if repulsion.kind is RepulsionKind.BOUNDED:
        assert radius is not None  # guaranteed by Repulsion
        mag -= repulsion.strength / (radius * radius)
    s = -mag / r
    return s * dx, s * dy, s * dz


def repulsion_batch(d: FloatArray, repulsion: Repulsion) -> FloatArray:
    """ν_oa row-wise for (K, 3) vectors neighbour − follower."""
    r2 = np.einsum("ij,ij->i", d, d)
    r = np.sqrt(r2)
    active = r >= _EPS
    radius = repulsion.radius
    if radius is not None:
        active &= r < radius
    safe_r2 = np.where(active, r2, 1.0)
    mag = repulsion.strength / safe_r2
    if repulsion.kind is RepulsionKind.BOUNDED:
        assert radius is not None
        mag = mag - repulsion.strength / (radius * radius)
    s = np.where(active, -mag / np.sqrt(safe_r2), 0.0)
    return s[:, None] * d


def repulsion(d: FloatArray, repulsion: Repulsion) -> FloatArray:
    """ν_oa for a (3,) or (K, 3) array of neighbour − follower vectors."""
    arr = _checks.vector("repulsion: d", d, batch=True)
    if arr.ndim == 1:
        return np.array(repulsion_one((float(arr[0]), float(arr[1]), float(arr[2])), repulsion))
    return repulsion_batch(arr, repulsion)
