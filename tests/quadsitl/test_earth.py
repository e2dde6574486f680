"""ISA troposphere and the IGRF-2025 dipole field."""
from __future__ import annotations

import math

import pytest

from quadsitl.earth import (
    IGRF2025_G10_NT,
    IGRF2025_G11_NT,
    IGRF2025_H11_NT,
    ISA_TROPOPAUSE_PA,
    declination_rad,
    earth_field_ned_gauss,
    inclination_rad,
    isa_altitude_m,
    isa_pressure_pa,
    isa_temperature_k,
)

# --- ISA --------------------------------------------------------------------------------
# Exponent g0·M/(R·L) = 9.80665·0.0289644 / (8.31446·0.0065) = 5.255788.
# p(1000) = 101325 · (1 − 0.0065·1000/288.15)^5.255788 = 101325 · 0.977442^5.255788
#         = 89874.75 Pa. (Tables quoting 89874.6 use the older R = 8.31432.)
# p(11000) = 101325 · 0.751865^5.255788 = 22632.6 Pa (tables: 22632.1 with R = 8.31432).
# dp/dh at sea level = −ρ0·g0 = −1.2250 · 9.80665 = −12.013 Pa/m.


def test_sea_level() -> None:
    assert isa_pressure_pa(0.0) == 101325.0
    assert isa_temperature_k(0.0) == 288.15
    assert isa_altitude_m(101325.0) == 0.0


def test_one_kilometre() -> None:
    assert isa_temperature_k(1000.0) == pytest.approx(281.65, abs=1e-12)
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.75, abs=0.01)
    assert isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=0.3)


def test_tropopause() -> None:
    assert isa_temperature_k(11000.0) == pytest.approx(216.65, abs=1e-9)
    assert isa_pressure_pa(11000.0) == pytest.approx(22632.6, abs=0.1)
    assert ISA_TROPOPAUSE_PA == pytest.approx(isa_pressure_pa(11000.0), rel=1e-15)
    assert isa_altitude_m(ISA_TROPOPAUSE_PA) == pytest.approx(11000.0, abs=1e-8)


def test_sea_level_pressure_gradient_is_rho_g() -> None:
    dpdh = (isa_pressure_pa(0.5) - isa_pressure_pa(-0.5)) / 1.0
    assert dpdh == pytest.approx(-1.2250 * 9.80665, rel=2e-4)


def test_inverse_round_trip() -> None:
    for i in range(-100, 1101):
        alt_m = 10.0 * i           # −1000 m … 11000 m
        assert isa_altitude_m(isa_pressure_pa(alt_m)) == pytest.approx(alt_m, abs=1e-8)
    for p_pa in (105000.0, 101325.0, 95461.3, 50000.0, 30000.0, 22700.0):
        assert isa_pressure_pa(isa_altitude_m(p_pa)) == pytest.approx(p_pa, rel=1e-13)


def test_pressure_decreases_with_altitude() -> None:
    ps = [isa_pressure_pa(10.0 * i) for i in range(-50, 1101)]
    assert all(a > b for a, b in zip(ps, ps[1:]))


@pytest.mark.parametrize("alt_m", [11000.001, 20000.0, 50000.0])
def test_rejects_above_troposphere(alt_m) -> None:
    with pytest.raises(ValueError):
        isa_pressure_pa(alt_m)
    with pytest.raises(ValueError):
        isa_temperature_k(alt_m)


def test_nan_altitude_propagates() -> None:
    # The forward functions skip a NaN check to stay cheap; NaN in → NaN out (never a
    # plausible-looking finite number).
    assert math.isnan(isa_pressure_pa(math.nan))
    assert math.isnan(isa_temperature_k(math.nan))


@pytest.mark.parametrize("p_pa", [22632.0, 1000.0, 0.0, -5.0, math.nan])
def test_inverse_rejects_out_of_range_pressure(p_pa) -> None:
    with pytest.raises(ValueError):
        isa_altitude_m(p_pa)


# --- Dipole field ------------------------------------------------------------------------
G10, G11, H11 = IGRF2025_G10_NT, IGRF2025_G11_NT, IGRF2025_H11_NT
# Dipole strength B0 = sqrt(g10² + g11² + h11²) = 29733.37 nT = 0.2973337 G.
B0_GAUSS = math.sqrt(G10 ** 2 + G11 ** 2 + H11 ** 2) * 1e-5
# Northern geomagnetic pole (where the field points straight down): direction
# −(g11, h11, g10)/B0 in ECEF → lat = asin(29350/B0) = 80.789°, lon = atan2(−4545.5, 1410.3)
# = −72.763°.
POLE_LAT_DEG = math.degrees(math.asin(-G10 / math.sqrt(G10 ** 2 + G11 ** 2 + H11 ** 2)))
POLE_LON_DEG = math.degrees(math.atan2(-H11, -G11))
ZURICH = (47.3977, 8.5456, 488.0)


def _unit(lat_deg: float, lon_deg: float) -> tuple[float, float, float]:
    la, lo = math.radians(lat_deg), math.radians(lon_deg)
    return (math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la))


def test_pole_location() -> None:
    assert POLE_LAT_DEG == pytest.approx(80.789, abs=1e-3)
    assert POLE_LON_DEG == pytest.approx(-72.763, abs=1e-3)
    assert B0_GAUSS == pytest.approx(0.2973337, abs=1e-7)


@pytest.mark.parametrize("lon_deg", [-180.0, -120.0, -72.763, -30.0, 0.0, 45.0, 107.237, 170.0])
def test_vertical_vanishes_on_geomagnetic_equator(lon_deg) -> None:
    # Z ∝ g10 sin φ + (g11 cos λ + h11 sin λ) cos φ = 0  ⇒  tan φ = −(g11 cos λ + h11 sin λ)/g10.
    lo = math.radians(lon_deg)
    lat_deg = math.degrees(math.atan(-(G11 * math.cos(lo) + H11 * math.sin(lo)) / G10))
    n, e, d = earth_field_ned_gauss(lat_deg, lon_deg, 0.0)
    assert d == pytest.approx(0.0, abs=1e-15)
    assert math.hypot(n, e) == pytest.approx(B0_GAUSS, rel=1e-12)   # |B| = B0 there
    assert n > 0.0                                                  # horizontal, northward
    assert inclination_rad((n, e, d)) == pytest.approx(0.0, abs=1e-12)


def test_pole_is_twice_equator() -> None:
    n, e, d = earth_field_ned_gauss(POLE_LAT_DEG, POLE_LON_DEG, 0.0)
    assert math.hypot(n, e) == pytest.approx(0.0, abs=1e-12)
    assert d == pytest.approx(2.0 * B0_GAUSS, rel=1e-12)           # 0.5947 G, straight down
    n, e, d = earth_field_ned_gauss(-POLE_LAT_DEG, POLE_LON_DEG + 180.0, 0.0)
    assert d == pytest.approx(-2.0 * B0_GAUSS, rel=1e-12)          # straight up in the south
    # Geographic pole vs geographic equator: roughly 2× too (the dipole is tilted 9.2°).
    pole = math.hypot(*earth_field_ned_gauss(90.0, 0.0, 0.0))
    equator = math.hypot(*earth_field_ned_gauss(0.0, 0.0, 0.0))
    assert pole / equator == pytest.approx(2.0, rel=0.03)


def test_zurich() -> None:
    field = earth_field_ned_gauss(*ZURICH)
    n, e, d = field
    decl = math.degrees(declination_rad(field))
    incl = math.degrees(inclination_rad(field))
    total = math.sqrt(n * n + e * e + d * d)
    assert -15.0 < decl < 15.0 and n > 0.0
    assert 55.0 < incl < 75.0 and d > 0.0
    assert 0.4 < total < 0.6
    # Hand-worked with dipole geometry (independent of the harmonic formulas):
    # * the horizontal field points along the great circle to the geomagnetic pole, so the
    #   declination is the initial bearing Zurich → (80.789° N, 72.763° W) = −13.67°;
    la1, lo1 = math.radians(ZURICH[0]), math.radians(ZURICH[1])
    la2, lo2 = math.radians(POLE_LAT_DEG), math.radians(POLE_LON_DEG)
    bearing = math.atan2(math.sin(lo2 - lo1) * math.cos(la2),
                         math.cos(la1) * math.sin(la2)
                         - math.sin(la1) * math.cos(la2) * math.cos(lo2 - lo1))
    assert decl == pytest.approx(math.degrees(bearing), abs=1e-9)
    assert decl == pytest.approx(-13.67, abs=0.01)
    # * with magnetic latitude λm = asin(site · pole): tan I = 2 tan λm and
    #   |B| = B0 (a/r)³ sqrt(1 + 3 sin² λm).
    s_m = sum(a * b for a, b in zip(_unit(*ZURICH[:2]), _unit(POLE_LAT_DEG, POLE_LON_DEG)))
    lam_m = math.asin(s_m)
    assert incl == pytest.approx(math.degrees(math.atan(2.0 * math.tan(lam_m))), abs=1e-9)
    ratio3 = (6371200.0 / (6371200.0 + ZURICH[2])) ** 3
    assert total == pytest.approx(B0_GAUSS * ratio3 * math.sqrt(1 + 3 * s_m * s_m), rel=1e-12)
    assert incl == pytest.approx(65.75, abs=0.01)
    assert total == pytest.approx(0.4845, abs=1e-4)


def test_southern_hemisphere_points_up() -> None:
    field = earth_field_ned_gauss(-33.8688, 151.2093, 50.0)      # Sydney
    assert field[2] < 0.0
    assert math.degrees(inclination_rad(field)) < -50.0


def test_inverse_cube_altitude_dependence() -> None:
    a = 6371200.0
    f0 = earth_field_ned_gauss(10.0, 20.0, 0.0)
    for alt_m in (100.0, 10_000.0, a):                          # at alt = a: (1/2)³ = 1/8
        f = earth_field_ned_gauss(10.0, 20.0, alt_m)
        k = (a / (a + alt_m)) ** 3
        assert f == pytest.approx(tuple(k * c for c in f0), rel=1e-12)
    assert math.hypot(*earth_field_ned_gauss(10.0, 20.0, a)) == pytest.approx(
        math.hypot(*f0) / 8.0, rel=1e-12)


def test_longitude_periodic() -> None:
    assert earth_field_ned_gauss(30.0, -170.0, 0.0) == pytest.approx(
        earth_field_ned_gauss(30.0, 190.0, 0.0), abs=1e-15)


def test_angle_helpers_signs() -> None:
    assert declination_rad((1.0, 1.0, 0.0)) == pytest.approx(math.pi / 4)    # east of north
    assert declination_rad((1.0, -1.0, 0.0)) == pytest.approx(-math.pi / 4)  # west of north
    assert declination_rad((0.0, 1.0, 5.0)) == pytest.approx(math.pi / 2)
    assert inclination_rad((1.0, 0.0, 1.0)) == pytest.approx(math.pi / 4)    # dipping down
    assert inclination_rad((0.0, -1.0, -1.0)) == pytest.approx(-math.pi / 4)  # pointing up
    assert inclination_rad((0.0, 0.0, 0.3)) == pytest.approx(math.pi / 2)
