"""WGS-84 geodetic ↔ local NED (flexfollow.geodesy)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.geodesy import (
    WGS84_A,
    WGS84_B,
    WGS84_E2,
    ecef_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_ned,
    ned_to_geodetic,
)

REF = (60.0, 10.0, 25.0)


def test_wgs84_constants_match_tr8350() -> None:
    # NIMA TR8350.2 Table 3.3: b = 6356752.3142 m, e² = 6.69437999014e-3.
    assert WGS84_A == 6378137.0
    assert pytest.approx(6356752.3142, abs=1e-4) == WGS84_B
    assert pytest.approx(6.69437999014e-3, rel=1e-11) == WGS84_E2


def test_ecef_round_trip_worldwide() -> None:
    rng = np.random.default_rng(7)
    lat = rng.uniform(-90.0, 90.0, 5000)
    lon = rng.uniform(-180.0, 180.0, 5000)
    alt = rng.uniform(-1000.0, 20000.0, 5000)
    back_lat, back_lon, back_alt = ecef_to_geodetic(geodetic_to_ecef(lat, lon, alt))
    # 1e-9 deg of latitude is 0.1 mm.
    assert np.max(np.abs(back_lat - lat)) < 1e-9
    dlon = (back_lon - lon + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(dlon * np.cos(np.radians(lat)))) < 1e-9
    assert np.max(np.abs(back_alt - alt)) < 1e-4


def test_ecef_known_points() -> None:
    np.testing.assert_allclose(geodetic_to_ecef(0.0, 0.0, 0.0), [WGS84_A, 0.0, 0.0])
    np.testing.assert_allclose(
        geodetic_to_ecef(0.0, 90.0, 100.0), [0.0, WGS84_A + 100.0, 0.0], atol=1e-6
    )
    pole = geodetic_to_ecef(90.0, 0.0, 0.0)
    assert pole[2] == pytest.approx(6356752.3142, abs=1e-3)


def test_ned_round_trip_within_10_km_below_a_millimetre() -> None:
    rng = np.random.default_rng(3)
    ned = rng.uniform(-10_000.0, 10_000.0, size=(2000, 3))
    ned[:, 2] = rng.uniform(-500.0, 500.0, 2000)
    lat, lon, alt = ned_to_geodetic(ned, REF)
    back = geodetic_to_ned(lat, lon, alt, REF)
    assert back.shape == ned.shape
    assert np.max(np.linalg.norm(back - ned, axis=1)) < 1e-3


def test_reference_point_maps_to_origin() -> None:
    np.testing.assert_allclose(geodetic_to_ned(*REF, REF), np.zeros(3), atol=1e-8)


def test_one_degree_of_latitude_near_60n() -> None:
    # Published WGS-84 length of a degree at 60°: latitude 111 412 m,
    # longitude 55 800 m (e.g. the "Length of a degree" table of the
    # Wikipedia article "Latitude", rounded to metres).
    h = 5e-4  # symmetric ±0.0005° so the first-order variation of M cancels
    north = geodetic_to_ned(60.0 + h, 10.0, 25.0, REF) - geodetic_to_ned(60.0 - h, 10.0, 25.0, REF)
    east = geodetic_to_ned(60.0, 10.0 + h, 25.0, REF) - geodetic_to_ned(60.0, 10.0 - h, 25.0, REF)
    deg_lat = north[0] / (2 * h)
    deg_lon = east[1] / (2 * h)
    assert deg_lat == pytest.approx(111_412.0, abs=1.0)
    assert deg_lon == pytest.approx(55_800.0, abs=1.0)
    assert abs(north[1]) < 1e-6 and abs(east[0]) < 1e-6
    # And against the meridian / prime-vertical radii at the reference height.
    phi = math.radians(60.0)
    w = math.sqrt(1.0 - WGS84_E2 * math.sin(phi) ** 2)
    m = WGS84_A * (1.0 - WGS84_E2) / w**3 + 25.0
    n = WGS84_A / w + 25.0
    assert deg_lat == pytest.approx(m * math.pi / 180.0, abs=1e-3)
    assert deg_lon == pytest.approx(n * math.cos(phi) * math.pi / 180.0, abs=1e-3)


def test_north_is_x_and_east_is_y() -> None:
    n = geodetic_to_ned(60.01, 10.0, 25.0, REF)
    e = geodetic_to_ned(60.0, 10.01, 25.0, REF)
    assert n[0] > 1000.0 and abs(n[1]) < 1e-6
    assert e[1] > 500.0 and abs(e[0]) < 1.0  # the parallel curves slightly north


def test_altitude_up_is_minus_z() -> None:
    up = geodetic_to_ned(REF[0], REF[1], REF[2] + 12.5, REF)
    np.testing.assert_allclose(up, [0.0, 0.0, -12.5], atol=1e-8)
    _, _, alt = ned_to_geodetic(np.array([0.0, 0.0, 40.0]), REF)
    assert float(alt) == pytest.approx(REF[2] - 40.0, abs=1e-6)


def test_exact_not_flat_earth() -> None:
    # A point on the reference ellipsoid height 10 km north lies below the tangent plane.
    lat, lon, alt = ned_to_geodetic(np.array([10_000.0, 0.0, 0.0]), REF)
    assert float(alt) - REF[2] == pytest.approx(10_000.0**2 / (2 * 6.38e6), rel=0.01)
    surface = geodetic_to_ned(float(lat), float(lon), REF[2], REF)
    assert surface[2] > 7.0


def test_vectorised_shapes_and_broadcasting() -> None:
    out = geodetic_to_ned(np.array([[60.0, 60.1], [60.2, 60.3]]), 10.0, 25.0, REF)
    assert out.shape == (2, 2, 3)
    lat, lon, alt = ned_to_geodetic(np.zeros((4, 3)), REF)
    assert lat.shape == lon.shape == alt.shape == (4,)


def test_bad_reference_and_latitude_are_refused() -> None:
    with pytest.raises(ValueError, match=r"reference latitude.*95"):
        geodetic_to_ned(60.0, 10.0, 0.0, (95.0, 0.0))
    with pytest.raises(ValueError, match="reference"):
        geodetic_to_ned(60.0, 10.0, 0.0, (60.0,))
    with pytest.raises(ValueError, match=r"latitude.*91"):
        geodetic_to_ecef(91.0, 0.0, 0.0)
