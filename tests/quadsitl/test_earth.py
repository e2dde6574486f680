"""ISA troposphere and the World Magnetic Model 2025 field."""
from __future__ import annotations

import math

import pytest

from quadsitl.earth import (
    ISA_TROPOPAUSE_PA,
    WMM_DECIMAL_YEAR,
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


# --- World Magnetic Model 2025 ------------------------------------------------------------
# Rows of NOAA NCEI's official WMM2025_TestValues.txt (shipped with the WMM2025
# coefficients): decimal year, height above the WGS84 ellipsoid (km), geodetic latitude,
# longitude (°), then X, Y, Z (north, east, down) and F in nT. They span the life span,
# both hemispheres, the equator and the north pole's blackout zone.
WMM2025_TEST_VALUES = [
    (2025.0, 28, 89, -121, -255.388723, -1482.460628, 56194.288771, 56214.419888),
    (2025.0, 65, 43, 93, 24299.852822, 210.517066, 50037.923998, 55626.621348),
    (2025.0, 51, -33, 109, 21737.778822, -2090.274098, -52710.003920, 57054.752538),
    (2025.0, 18, 0, 21, 29274.811882, 659.800118, -14316.722540, 32594.761714),
    (2025.5, 63, 26, 81, 34802.613433, 308.431881, 30332.056989, 46166.554053),
    (2025.5, 6, -36, -137, 23781.930678, 8786.698927, -32577.518648, 41280.516301),
    (2027.5, 0, -13, -59, 21365.849306, -6732.560620, -6112.313520, 23220.406233),
    (2029.5, 77, -18, 138, 31751.497580, 2472.257962, -34817.395113, 47186.021876),
]


@pytest.mark.parametrize("year,h_km,lat,lon,x_nt,y_nt,z_nt,f_nt", WMM2025_TEST_VALUES)
def test_matches_noaa_wmm2025_test_values(year, h_km, lat, lon, x_nt, y_nt, z_nt, f_nt):
    n, e, d = earth_field_ned_gauss(lat, lon, h_km * 1000.0, decimal_year=year)
    # The file gives 6 decimals of nT; the port agrees to < 0.001 nT = 1e-8 G.
    assert (n, e, d) == pytest.approx((x_nt * 1e-5, y_nt * 1e-5, z_nt * 1e-5), abs=1e-8)
    assert math.sqrt(n * n + e * e + d * d) == pytest.approx(f_nt * 1e-5, abs=1e-8)


# Places, at the default epoch 2026.0: declination east positive, inclination, total
# intensity, rounded from WMM2025 — in line with the figures NOAA's calculator publishes
# (Zurich ≈ +3.3…3.5°, 0.48 G; Boulder ≈ +7.5…8°; Sydney ≈ +12.8°; London ≈ +1°), and
# the dipole model failed them all (Zurich −13.7°). Tolerance ±0.5° of angle (about the
# WMM's own 1σ declination error there), 3 % of intensity. The exact check is the one
# above, against NOAA's own test values.
PLACES = [
    # name,            lat,      lon,       alt_m,  decl°, incl°, F gauss
    ("Zurich",         47.3977,   8.5456,   488.0,   3.5,  63.5, 0.484),
    ("Boulder CO",     40.015,  -105.27,   1655.0,   7.7,  66.1, 0.512),
    ("Sydney",        -33.8688,  151.2093,   50.0,  12.8, -64.4, 0.570),
    ("London",         51.5074,   -0.1278,   11.0,   1.1,  66.5, 0.491),
]


@pytest.mark.parametrize("name,lat,lon,alt_m,decl_deg,incl_deg,total_gauss", PLACES)
def test_real_world_places(name, lat, lon, alt_m, decl_deg, incl_deg, total_gauss) -> None:
    field = earth_field_ned_gauss(lat, lon, alt_m)
    assert math.degrees(declination_rad(field)) == pytest.approx(decl_deg, abs=0.5), name
    assert math.degrees(inclination_rad(field)) == pytest.approx(incl_deg, abs=0.5), name
    assert math.hypot(*field) == pytest.approx(total_gauss, rel=0.03), name


def test_zurich_is_east_not_the_dipole_west() -> None:
    # The old degree-1 (tilted dipole) model gave −13.7° here; the real field is ≈ +3.5°.
    field = earth_field_ned_gauss(47.37, 8.54, 408.0)
    decl = math.degrees(declination_rad(field))
    assert 3.0 < decl < 4.0
    assert field[0] > 0.0 and field[1] > 0.0 and field[2] > 0.0     # north, east, down
    assert math.hypot(*field) == pytest.approx(0.48, rel=0.02)


def test_default_epoch_is_2026() -> None:
    assert WMM_DECIMAL_YEAR == 2026.0
    here = (47.3977, 8.5456, 488.0)
    assert earth_field_ned_gauss(*here) == earth_field_ned_gauss(*here, decimal_year=2026.0)
    # Secular variation: Zurich's declination grows by roughly +0.2°/yr in 2025–2030.
    d_2025 = math.degrees(declination_rad(earth_field_ned_gauss(*here, decimal_year=2025.0)))
    d_2030 = math.degrees(declination_rad(earth_field_ned_gauss(*here, decimal_year=2030.0)))
    assert 0.1 < (d_2030 - d_2025) / 5.0 < 0.3


@pytest.mark.parametrize("year", [2024.99, 2030.01, 2040.0, math.nan])
def test_rejects_dates_outside_the_model_life_span(year) -> None:
    with pytest.raises(ValueError, match="WMM2025"):
        earth_field_ned_gauss(47.0, 8.0, 0.0, decimal_year=year)


def test_hemispheres_and_dip_poles() -> None:
    assert earth_field_ned_gauss(-33.8688, 151.2093, 50.0)[2] < 0.0    # points up, south
    assert earth_field_ned_gauss(47.0, 8.0, 0.0)[2] > 0.0              # down, north
    # NOAA's WMM2025 dip poles at 2025.0 (where the field is vertical): 85.762° N 139.298° E
    # and 63.851° S 135.078° E.
    north = earth_field_ned_gauss(85.762, 139.298, 0.0, decimal_year=2025.0)
    south = earth_field_ned_gauss(-63.851, 135.078, 0.0, decimal_year=2025.0)
    assert math.degrees(inclination_rad(north)) > 89.9
    assert math.degrees(inclination_rad(south)) < -89.9
    # Near the geographic north pole it is almost vertical too (blackout zone, H < 2000 nT).
    assert math.degrees(inclination_rad(earth_field_ned_gauss(89.0, -121.0, 28e3))) > 88.0
    # The geographic poles themselves (a special case of the recursion) stay finite.
    for lat in (90.0, -90.0):
        assert all(math.isfinite(c) for c in earth_field_ned_gauss(lat, 0.0, 0.0))


def test_altitude_dependence_is_roughly_inverse_cube() -> None:
    # Dominated by the dipole (∝ r⁻³); the higher degrees fall faster (∝ r⁻⁽ⁿ⁺²⁾), so the
    # total falls a little faster than (a/r)³ — within a few % at 100 km.
    a = 6371200.0
    f0 = math.hypot(*earth_field_ned_gauss(10.0, 20.0, 0.0))
    f100 = math.hypot(*earth_field_ned_gauss(10.0, 20.0, 100_000.0))
    assert f100 / f0 == pytest.approx((a / (a + 100_000.0)) ** 3, rel=0.03)
    assert f100 < f0
    # A drone's climb of 100 m changes the field by ~5e-5: negligible, but monotonic.
    assert math.hypot(*earth_field_ned_gauss(10.0, 20.0, 100.0)) < f0


def test_longitude_periodic() -> None:
    assert earth_field_ned_gauss(30.0, -170.0, 0.0) == pytest.approx(
        earth_field_ned_gauss(30.0, 190.0, 0.0), abs=1e-12)


def test_thread_safe() -> None:
    # GeoMag.calculate keeps scratch state on the model; the module serialises calls.
    import concurrent.futures
    points = [(lat, lon, 0.0) for lat in (-60.0, -20.0, 10.0, 47.0, 70.0)
              for lon in (-150.0, -30.0, 8.0, 120.0)]
    expected = [earth_field_ned_gauss(*p) for p in points]
    with concurrent.futures.ThreadPoolExecutor(8) as pool:
        got = list(pool.map(lambda p: earth_field_ned_gauss(*p), points * 5))
    assert got == expected * 5


def test_missing_pygeomag_fails_at_import_with_a_clear_message() -> None:
    import subprocess
    import sys
    # sys.modules[name] = None is how Python spells "not importable" (find_spec → None).
    code = ("import sys\n"
            "sys.modules['pygeomag'] = None\n"
            "try:\n"
            "    import quadsitl.earth\n"
            "except ImportError as exc:\n"
            "    print(exc)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    assert "needs the 'pygeomag' package" in out and "pip install" in out


def test_angle_helpers_signs() -> None:
    assert declination_rad((1.0, 1.0, 0.0)) == pytest.approx(math.pi / 4)    # east of north
    assert declination_rad((1.0, -1.0, 0.0)) == pytest.approx(-math.pi / 4)  # west of north
    assert declination_rad((0.0, 1.0, 5.0)) == pytest.approx(math.pi / 2)
    assert inclination_rad((1.0, 0.0, 1.0)) == pytest.approx(math.pi / 4)    # dipping down
    assert inclination_rad((0.0, -1.0, -1.0)) == pytest.approx(-math.pi / 4)  # pointing up
    assert inclination_rad((0.0, 0.0, 0.3)) == pytest.approx(math.pi / 2)
