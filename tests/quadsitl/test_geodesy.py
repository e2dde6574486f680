"""WGS-84 geodesy: ECEF reference points, inverse accuracy, and local NED round trips."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from quadsitl.geodesy import (
    WGS84_A_M,
    WGS84_B_M,
    WGS84_E2,
    LocalTangentPlane,
    ecef_from_geodetic,
    geodetic_from_ecef,
)

# Hand-worked WGS-84 numbers used below (a = 6378137, f = 1/298.257223563):
#   b  = a (1 − f)                          = 6356752.314245 m
#   e² = f (2 − f)                          = 0.00669437999014
#   at φ = 45°, sin²φ = 1/2:
#   N  = a / sqrt(1 − e²/2)                 = 6388838.290121 m   (prime vertical)
#   M  = a (1 − e²) / (1 − e²/2)^1.5        = 6367381.815620 m   (meridian)
#   1 m north = 1/M rad                     = 8.998326e-6 deg   (≈ 89.98 degE7)
#   1 m east  = 1/(N cos φ) rad             = 1.2682817e-5 deg
N45_M = 6388838.290121
M45_M = 6367381.815620
SQRT_HALF = math.sqrt(0.5)


def test_derived_constants() -> None:
    assert WGS84_B_M == pytest.approx(6356752.314245, abs=1e-6)
    assert WGS84_E2 == pytest.approx(0.00669437999014, abs=1e-14)


@pytest.mark.parametrize(("lat_deg", "lon_deg", "alt_m", "expected_ecef_m"), [
    (0.0, 0.0, 0.0, (6378137.0, 0.0, 0.0)),
    (0.0, 90.0, 0.0, (0.0, 6378137.0, 0.0)),
    (0.0, 180.0, 0.0, (-6378137.0, 0.0, 0.0)),
    (0.0, -90.0, 0.0, (0.0, -6378137.0, 0.0)),
    (0.0, 0.0, 1000.0, (6379137.0, 0.0, 0.0)),
    (90.0, 0.0, 0.0, (0.0, 0.0, 6356752.314245)),
    (-90.0, 123.0, 0.0, (0.0, 0.0, -6356752.314245)),
    (90.0, 0.0, 500.0, (0.0, 0.0, 6357252.314245)),
    # x = N cos φ, z = N (1 − e²) sin φ at 45°.
    (45.0, 0.0, 0.0, (N45_M * SQRT_HALF, 0.0, N45_M * (1 - 0.00669437999014) * SQRT_HALF)),
    (45.0, 0.0, 0.0, (4517590.878849, 0.0, 4487348.408866)),
    (45.0, 0.0, 1000.0, (4518297.985630, 0.0, 4488055.515647)),
])
def test_ecef_reference_points(lat_deg, lon_deg, alt_m, expected_ecef_m) -> None:
    got = ecef_from_geodetic(math.radians(lat_deg), math.radians(lon_deg), alt_m)
    assert got == pytest.approx(expected_ecef_m, abs=1e-5)
    lat, lon, alt = geodetic_from_ecef(*expected_ecef_m)
    assert math.degrees(lat) == pytest.approx(lat_deg, abs=1e-11)
    assert alt == pytest.approx(alt_m, abs=1e-5)
    if abs(lat_deg) < 90.0:
        # Longitude is undefined at the poles; elsewhere compare modulo 360.
        assert math.remainder(math.degrees(lon) - lon_deg, 360.0) == pytest.approx(0.0, abs=1e-11)


def test_inverse_at_poles_and_below_surface() -> None:
    lat, _, alt = geodetic_from_ecef(0.0, 0.0, -(WGS84_B_M + 100.0))
    assert lat == -math.pi / 2
    assert alt == pytest.approx(100.0, abs=1e-9)
    lat, lon, alt = geodetic_from_ecef(WGS84_A_M - 2000.0, 0.0, 0.0)
    assert (lat, lon) == (0.0, 0.0)
    assert alt == pytest.approx(-2000.0, abs=1e-9)


def test_longitude_range_on_antimeridian() -> None:
    # atan2(−0.0, −a) is −π; the documented range is (−π, π].
    assert geodetic_from_ecef(-WGS84_A_M, -0.0, 0.0)[1] == math.pi
    ltp = LocalTangentPlane(0.0, 180.0, 0.0)
    assert ltp.geodetic_from_ned(1000.0, 0.0, 0.0)[1] == 180.0


@pytest.mark.parametrize(("alt_lo_m", "alt_hi_m"), [
    (-10_000.0, 0.0), (0.0, 12_000.0), (12_000.0, 1_000_000.0), (1e6, 3.6e7),
])
def test_inverse_accuracy_everywhere(alt_lo_m, alt_hi_m) -> None:
    rng = random.Random(42)
    for _ in range(2000):
        lat = math.asin(rng.uniform(-1.0, 1.0))
        lon = rng.uniform(-math.pi, math.pi)
        alt = rng.uniform(alt_lo_m, alt_hi_m)
        x, y, z = ecef_from_geodetic(lat, lon, alt)
        lat2, lon2, alt2 = geodetic_from_ecef(x, y, z)
        r_m = math.sqrt(x * x + y * y + z * z)
        # Brief requires < 0.1 mm; the iteration is actually at float round-off.
        assert abs(alt2 - alt) < 1e-7
        assert abs(lat2 - lat) * r_m < 1e-7
        assert abs(math.remainder(lon2 - lon, math.tau)) * math.hypot(x, y) < 1e-7


# --- Local tangent plane ------------------------------------------------------------

HOMES = [
    pytest.param((47.397742, 8.545594, 488.0), id="zurich"),
    pytest.param((0.0, 0.0, 0.0), id="equator-greenwich"),
    pytest.param((0.0, -78.5, 2800.0), id="equator-quito"),
    pytest.param((-33.8688, -70.6693, 570.0), id="santiago-neg-lat-lon"),
    pytest.param((64.1466, -21.9426, 0.0), id="reykjavik"),
    pytest.param((89.95, 30.0, 10.0), id="near-north-pole"),
    pytest.param((90.0, 0.0, 0.0), id="north-pole"),
    pytest.param((-89.99, -120.0, 2835.0), id="near-south-pole"),
    pytest.param((-16.9, 179.999, 5.0), id="antimeridian-west-side"),
    pytest.param((52.0, -180.0, -30.0), id="antimeridian-minus-180"),
    pytest.param((-31.95, 115.86, -400.0), id="below-ellipsoid"),
]

# Corners, axes and the centre of the ±10 km × ±10 km × ±1 km box, plus random points.
_GRID = [(n, e, d) for n in (-10_000.0, -2_500.0, 0.0, 7_000.0, 10_000.0)
         for e in (-10_000.0, 0.0, 3_300.0, 10_000.0)
         for d in (-1_000.0, 0.0, 1_000.0)]
_rng = random.Random(7)
_GRID += [(_rng.uniform(-1e4, 1e4), _rng.uniform(-1e4, 1e4), _rng.uniform(-1e3, 1e3))
          for _ in range(200)]


@pytest.mark.parametrize("home", HOMES)
def test_home_is_origin(home) -> None:
    ltp = LocalTangentPlane(*home)
    assert ltp.ned_from_geodetic(*home) == pytest.approx((0.0, 0.0, 0.0), abs=1e-8)
    lat, lon, alt = ltp.geodetic_from_ned(0.0, 0.0, 0.0)
    assert lat == pytest.approx(home[0], abs=1e-12)
    assert alt == pytest.approx(home[2], abs=1e-8)
    if abs(home[0]) < 90.0:
        assert math.remainder(lon - home[1], 360.0) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("home", HOMES)
def test_round_trip_ned_geodetic_ned(home) -> None:
    ltp = LocalTangentPlane(*home)
    worst_m = 0.0
    for ned in _GRID:
        lat, lon, alt = ltp.geodetic_from_ned(*ned)
        assert -90.0 <= lat <= 90.0
        assert -180.0 < lon <= 180.0
        back = ltp.ned_from_geodetic(lat, lon, alt)
        worst_m = max(worst_m, max(abs(a - b) for a, b in zip(back, ned)))
    assert worst_m < 1e-3          # the requirement
    assert worst_m < 1e-6          # what we actually achieve (float round-off in ECEF)


@pytest.mark.parametrize("home", HOMES)
def test_round_trip_geodetic_ned_geodetic(home) -> None:
    ltp = LocalTangentPlane(*home)
    for ned in _GRID[::5]:
        geo = ltp.geodetic_from_ned(*ned)
        geo2 = ltp.geodetic_from_ned(*ltp.ned_from_geodetic(*geo))
        # Compare as a distance in metres (longitude error shrinks with cos φ).
        x1 = ecef_from_geodetic(math.radians(geo[0]), math.radians(geo[1]), geo[2])
        x2 = ecef_from_geodetic(math.radians(geo2[0]), math.radians(geo2[1]), geo2[2])
        assert math.dist(x1, x2) < 1e-3
        assert geo2[2] == pytest.approx(geo[2], abs=1e-6)


def test_one_metre_north_and_east_at_45_deg() -> None:
    ltp = LocalTangentPlane(45.0, 10.0, 0.0)
    lat, lon, alt = ltp.geodetic_from_ned(1.0, 0.0, 0.0)
    # 1/M rad = 8.998326e-6 deg (the brief's "1e-7·8.99 deg" is this in degE7 units: 89.98).
    assert lat - 45.0 == pytest.approx(8.998326e-6, rel=1e-6)
    assert lat - 45.0 == pytest.approx(math.degrees(1.0 / M45_M), rel=1e-6)
    assert lon == pytest.approx(10.0, abs=1e-12)
    # Curvature lifts it by 1/(2M) = 0.08 µm, below the ~1 nm round-off of ECEF doubles.
    assert alt == pytest.approx(1.0 / (2 * M45_M), abs=1e-8)
    lat, lon, _ = ltp.geodetic_from_ned(0.0, 1.0, 0.0)
    assert lon - 10.0 == pytest.approx(1.2682817e-5, rel=1e-6)
    assert lon - 10.0 == pytest.approx(math.degrees(1.0 / (N45_M * SQRT_HALF)), rel=1e-6)
    assert ltp.ned_from_geodetic(45.0 + 8.998326e-6, 10.0, 0.0) == pytest.approx(
        (1.0, 0.0, 0.0), abs=1e-6)


def test_earth_curvature_drop_over_10_km() -> None:
    # A point 10 km straight ahead in the tangent plane is s²/(2M) ≈ 7.85 m above the
    # ellipsoid; conversely the ground 10 km north lies ~7.85 m "down" in NED.
    ltp = LocalTangentPlane(45.0, 0.0, 0.0)
    s = 10_000.0
    _, _, alt = ltp.geodetic_from_ned(s, 0.0, 0.0)
    assert alt == pytest.approx(s * s / (2 * M45_M), abs=0.01)       # 7.8525 m
    n, e, d = ltp.ned_from_geodetic(45.0 + math.degrees(s / M45_M), 0.0, 0.0)
    assert d == pytest.approx(s * s / (2 * M45_M), abs=0.01)
    assert n == pytest.approx(s, abs=0.1)
    assert e == pytest.approx(0.0, abs=1e-9)


def test_vertical_is_altitude() -> None:
    ltp = LocalTangentPlane(47.397742, 8.545594, 488.0)
    assert ltp.ned_from_geodetic(47.397742, 8.545594, 538.0) == pytest.approx(
        (0.0, 0.0, -50.0), abs=1e-8)
    lat, lon, alt = ltp.geodetic_from_ned(0.0, 0.0, -120.0)
    assert (lat, lon) == pytest.approx((47.397742, 8.545594), abs=1e-12)
    assert alt == pytest.approx(608.0, abs=1e-8)


def test_axes_at_equator_greenwich() -> None:
    # There N = +z_ecef, E = +y_ecef, D = −x_ecef.
    ltp = LocalTangentPlane(0.0, 0.0, 0.0)
    x0, y0, z0 = ltp.home_ecef_m
    assert (x0, y0, z0) == pytest.approx((WGS84_A_M, 0.0, 0.0))
    for ned, d_ecef in [((1, 0, 0), (0, 0, 1)), ((0, 1, 0), (0, 1, 0)), ((0, 0, 1), (-1, 0, 0))]:
        x, y, z = ltp.ecef_from_ned(*ned)
        assert (x - x0, y - y0, z - z0) == pytest.approx(d_ecef, abs=1e-9)
        np.testing.assert_allclose(ltp.dcm_ecef_from_ned @ np.array(ned, float), d_ecef,
                                   atol=1e-15)


@pytest.mark.parametrize("home", HOMES)
def test_dcm_is_rotation_and_matches_points(home) -> None:
    ltp = LocalTangentPlane(*home)
    r = ltp.dcm_ecef_from_ned
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0)
    ned = np.array([123.0, -456.0, 7.0])
    np.testing.assert_allclose(np.array(ltp.ecef_from_ned(*ned)) - ltp.home_ecef_m, r @ ned,
                               atol=1e-8)


def test_antimeridian_is_seamless() -> None:
    ltp = LocalTangentPlane(-16.9, 179.999, 5.0)
    # 5 km east of home is across the antimeridian and comes back wrapped.
    lat, lon, _ = ltp.geodetic_from_ned(0.0, 5000.0, 0.0)
    assert -180.0 < lon < -179.9
    # ±360° in the input longitude is the same place.
    a = ltp.ned_from_geodetic(lat, lon, 5.0)
    b = ltp.ned_from_geodetic(lat, lon + 360.0, 5.0)
    assert a == pytest.approx(b, abs=1e-6)
    assert a[1] == pytest.approx(5000.0, abs=0.01)
    # Homes at +180 and −180 define the same frame.
    p = LocalTangentPlane(10.0, 180.0, 0.0).ned_from_geodetic(10.01, -179.99, 0.0)
    q = LocalTangentPlane(10.0, -180.0, 0.0).ned_from_geodetic(10.01, -179.99, 0.0)
    assert p == pytest.approx(q, abs=1e-6)
    assert p[0] > 0.0 and p[1] > 0.0


def test_flying_over_the_pole() -> None:
    # Home 1.1 km from the pole on the 30° E meridian; 3 km north ends on the 210° E one.
    ltp = LocalTangentPlane(89.99, 30.0, 0.0)
    lat, lon, _ = ltp.geodetic_from_ned(3000.0, 0.0, 0.0)
    assert lon == pytest.approx(-150.0, abs=1e-6)
    assert 89.97 < lat < 89.99
    assert ltp.ned_from_geodetic(lat, lon, _) == pytest.approx((3000.0, 0.0, 0.0), abs=1e-6)


@pytest.mark.parametrize("bad", [(90.0001, 0.0, 0.0), (-91.0, 0.0, 0.0), (math.nan, 0.0, 0.0),
                                 (0.0, math.inf, 0.0), (0.0, 0.0, math.nan)])
def test_rejects_invalid_home(bad) -> None:
    with pytest.raises(ValueError):
        LocalTangentPlane(*bad)
