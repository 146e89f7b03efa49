"""WGS-84 geodetic coordinates ↔ local NED, exact (through ECEF), vectorised.

A local NED frame is the tangent frame at a reference point (lat₀, lon₀,
alt₀): x north, y east, z down along the ellipsoid normal. Conversions go
through Earth-centred, Earth-fixed (ECEF) Cartesian coordinates, so they are
exact at any distance (no flat-earth approximation): a point on the sea
surface 10 km from the reference has z ≈ +7.8 m, because the tangent plane
rises above the curved surface.

Constants: WGS-84 defining parameters a = 6 378 137 m and
1/f = 298.257 223 563 (NIMA TR8350.2, 3rd ed., 2000, Table 3.1); derived
b = a(1 − f) and e² = f(2 − f) (TR8350.2 Table 3.3).

ECEF → geodetic uses Heikkinen's closed form (Heikkinen 1982, "Geschlossene
Formeln zur Berechnung räumlicher geodätischer Koordinaten aus rechtwinkligen
Koordinaten", Z. Vermess. 107; as given by Zhu 1994, IEEE TAES 30(3)),
which is exact (no iteration; round trips agree to ~1e-8 m from −5 km to
1000 km height), with the height taken from the exact relation
h = p cos φ + z sin φ − a²/N. Angles are degrees at the interface (``lat``, ``lon``), metres
elsewhere; ``alt`` is height above the ellipsoid (positive up, so
``alt − alt₀ = −z`` at the reference point).

Two local frames are offered:

* **tangent plane** (:func:`geodetic_to_ned`): exact Cartesian NED about the
  reference. Straight lines stay straight, but the plane leaves the curved
  surface: a point on the sea 100 km away lies ≈ 785 m *below* the plane
  (z ≈ d²/2R), so a surface track converted this way dives.
* **local level** (:func:`geodetic_to_local_level`), used for recorded
  tracks: north and east are the tangent-plane components, and down is the
  height difference, z = alt₀ − alt. A point at the reference height is at
  z = 0 at any distance, so a surface track stays on the surface (z = 0)
  and a depth or altitude is kept as such. The price is a small horizontal
  distortion: the horizontal coordinates are the projection onto the
  tangent plane, shorter than the distance along the surface by about
  d³/(6R²) (≈ 4 m at 100 km, 0.004 %; 32 m at 200 km), and a straight
  course bends by the same order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks

FloatArray = _checks.FloatArray

WGS84_A = 6378137.0
"""Semi-major axis a [m] (NIMA TR8350.2 Table 3.1)."""
WGS84_F = 1.0 / 298.257223563
"""Flattening f (NIMA TR8350.2 Table 3.1)."""
WGS84_B = WGS84_A * (1.0 - WGS84_F)
"""Semi-minor axis b = a(1 − f) ≈ 6 356 752.3142 m (TR8350.2 Table 3.3)."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared e² = f(2 − f) ≈ 6.694 379 990 14e-3 (Table 3.3)."""
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)
"""Second eccentricity squared e′² = e²/(1 − e²)."""


def as_reference(reference: Sequence[float]) -> tuple[float, float, float]:
    """Validate a reference point (lat°, lon°[, alt m]) into three floats (alt default 0)."""
    try:
        n = len(reference)
    except TypeError:
        raise TypeError(
            f"reference must be (lat_deg, lon_deg[, alt_m]), got {reference!r}"
        ) from None
    if n not in (2, 3):
        raise ValueError(f"reference must be (lat_deg, lon_deg[, alt_m]), got {reference!r}")
    lat = _checks.between("reference latitude [deg]", reference[0], -90.0, 90.0)
    lon = _checks.finite("reference longitude [deg]", reference[1])
    alt = _checks.finite("reference altitude [m]", reference[2]) if n == 3 else 0.0
    return lat, lon, alt


def _rotation_ecef_to_ned(lat_deg: float, lon_deg: float) -> FloatArray:
    """R such that ned = R @ (ecef − ecef_ref) (Farrell 2008, eq. 2.32)."""
    phi = math.radians(lat_deg)
    lam = math.radians(lon_deg)
    sp, cp = math.sin(phi), math.cos(phi)
    sl, cl = math.sin(lam), math.cos(lam)
    return np.array(
        [
            [-sp * cl, -sp * sl, cp],
            [-sl, cl, 0.0],
            [-cp * cl, -cp * sl, -sp],
        ]
    )


def geodetic_to_ecef(lat_deg: ArrayLike, lon_deg: ArrayLike, alt: ArrayLike) -> FloatArray:
    """Geodetic (lat°, lon°, alt m) → ECEF [m], shape ``broadcast(...) + (3,)``.

    X = (N + h) cos φ cos λ, Y = (N + h) cos φ sin λ, Z = (N(1 − e²) + h) sin φ
    with the prime-vertical radius N = a / √(1 − e² sin² φ) (TR8350.2 eq. 4-14).
    """
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    h = np.asarray(alt, dtype=np.float64)
    if np.any(np.abs(lat) > 90.0):
        bad = lat[np.abs(lat) > 90.0].ravel()[0]
        raise ValueError(f"latitude must lie in [-90, 90] deg, got {float(bad)!r}")
    phi = np.radians(lat)
    lam = np.radians(lon)
    sp = np.sin(phi)
    cp = np.cos(phi)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sp * sp)
    x = (n + h) * cp * np.cos(lam)
    y = (n + h) * cp * np.sin(lam)
    z = (n * (1.0 - WGS84_E2) + h) * sp
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def ecef_to_geodetic(ecef: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ECEF [m] (..., 3) → (lat°, lon°, alt m), each of shape (...).

    Heikkinen's closed form (see the module docstring).
    Undefined only within a few kilometres of the Earth's centre.
    """
    xyz = np.asarray(ecef, dtype=np.float64)
    if xyz.shape[-1:] != (3,):
        raise ValueError(f"ecef must have shape (..., 3), got shape {xyz.shape}")
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    a, b, e2, ep2 = WGS84_A, WGS84_B, WGS84_E2, WGS84_EP2
    p2 = x * x + y * y
    p = np.sqrt(p2)
    z2 = z * z
    f54 = 54.0 * b * b * z2
    g = p2 + (1.0 - e2) * z2 - e2 * (a * a - b * b)
    c = e2 * e2 * f54 * p2 / (g * g * g)
    s = np.cbrt(1.0 + c + np.sqrt(c * c + 2.0 * c))
    k = s + 1.0 + 1.0 / s
    big_p = f54 / (3.0 * k * k * g * g)
    q = np.sqrt(1.0 + 2.0 * e2 * e2 * big_p)
    r0 = -big_p * e2 * p / (1.0 + q) + np.sqrt(
        np.maximum(
            0.5 * a * a * (1.0 + 1.0 / q)
            - big_p * (1.0 - e2) * z2 / (q * (1.0 + q))
            - 0.5 * big_p * p2,
            0.0,
        )
    )
    pe = p - e2 * r0
    v = np.sqrt(pe * pe + (1.0 - e2) * z2)
    z0 = b * b * z / (a * v)
    phi = np.arctan2(z + ep2 * z0, p)
    sp, cp = np.sin(phi), np.cos(phi)
    n = a / np.sqrt(1.0 - e2 * sp * sp)
    # h = p cos φ + z sin φ − a²/N: exact, and well conditioned at all latitudes.
    h = p * cp + z * sp - a * a / n
    lam = np.arctan2(y, x)
    return np.degrees(phi), np.degrees(lam), h


def geodetic_to_ned(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt: ArrayLike, reference: Sequence[float]
) -> FloatArray:
    """Geodetic points → local NED [m] about ``reference`` = (lat°, lon°[, alt m]).

    Returns shape ``broadcast(lat, lon, alt) + (3,)``; ``alt`` above the
    reference altitude gives negative z.
    """
    lat0, lon0, alt0 = as_reference(reference)
    ref = geodetic_to_ecef(lat0, lon0, alt0)
    rot = _rotation_ecef_to_ned(lat0, lon0)
    d = geodetic_to_ecef(lat_deg, lon_deg, alt) - ref
    out: FloatArray = d @ rot.T
    return out


def ned_to_geodetic(
    ned: ArrayLike, reference: Sequence[float]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Local NED [m] (..., 3) about ``reference`` → (lat°, lon°, alt m), each (...)."""
    arr = np.asarray(ned, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"ned must have shape (..., 3), got shape {arr.shape}")
    lat0, lon0, alt0 = as_reference(reference)
    ref = geodetic_to_ecef(lat0, lon0, alt0)
    rot = _rotation_ecef_to_ned(lat0, lon0)
    return ecef_to_geodetic(arr @ rot + ref)


def geodetic_to_local_level(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt: ArrayLike, reference: Sequence[float]
) -> FloatArray:
    """Geodetic points → local-level NED [m] about ``reference`` (module docstring).

    (x, y) = the north and east components of :func:`geodetic_to_ned`;
    z = alt₀ − alt (height below the reference height, exact at any distance).
    """
    _, _, alt0 = as_reference(reference)
    ned = geodetic_to_ned(lat_deg, lon_deg, alt, reference)
    h = np.broadcast_to(np.asarray(alt, dtype=np.float64), ned.shape[:-1])
    ned[..., 2] = alt0 - h
    return ned


def local_level_to_geodetic(
    ned: ArrayLike, reference: Sequence[float], *, iterations: int = 8
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Inverse of :func:`geodetic_to_local_level`: (..., 3) → (lat°, lon°, alt m).

    alt = alt₀ − z. The tangent-plane depth z_t of the point with that height
    above (x, y) is found by the fixed-point iteration
    z_t ← z_t + (h(x, y, z_t) − alt) (the plane's down axis is within d/R rad
    of the local normal, so each step shrinks the height error by a factor
    ≈ (d/R)²/2: 8 steps reach ≈ 1e-9 m at 1000 km).
    """
    arr = np.asarray(ned, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"ned must have shape (..., 3), got shape {arr.shape}")
    _, _, alt0 = as_reference(reference)
    target = alt0 - arr[..., 2]
    tangent = arr.copy()
    for _ in range(iterations):
        _, _, h = ned_to_geodetic(tangent, reference)
        tangent[..., 2] += h - target
    lat, lon, _ = ned_to_geodetic(tangent, reference)
    return lat, lon, target
