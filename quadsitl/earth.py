"""Earth environment models: ISA atmosphere (troposphere) and a dipole geomagnetic field.

Both the simulator (to synthesise barometer and magnetometer readings) and the autopilot
(to turn pressure into altitude and to know which way magnetic north is) use these same
functions, so any model error cancels between them; what matters is that they are
smooth, cheap and physically plausible, not that they match a real survey.

Plain ``math`` on floats throughout: the barometer model runs at 250 Hz of simulated time
at ≥ 20× real time.
"""
from __future__ import annotations

import math

# --- ISA, troposphere (ICAO Doc 7488 / ISO 2533) ---------------------------------------
ISA_P0_PA = 101325.0                 # sea-level pressure
ISA_T0_K = 288.15                    # sea-level temperature
ISA_LAPSE_K_PER_M = 0.0065           # temperature lapse rate (T falls with height)
ISA_G0_M_S2 = 9.80665                # standard gravity
ISA_M_KG_PER_MOL = 0.0289644         # molar mass of dry air
ISA_R_J_PER_MOL_K = 8.31446          # universal gas constant
ISA_TROPOPAUSE_M = 11000.0           # top of the layer where the constant lapse rate holds

# Barometric-formula exponent g0·M / (R·L) ≈ 5.25588, and its inverse.
_ISA_EXP = ISA_G0_M_S2 * ISA_M_KG_PER_MOL / (ISA_R_J_PER_MOL_K * ISA_LAPSE_K_PER_M)
_ISA_INV_EXP = 1.0 / _ISA_EXP
_ISA_L_OVER_T0 = ISA_LAPSE_K_PER_M / ISA_T0_K
_ISA_T0_OVER_L = ISA_T0_K / ISA_LAPSE_K_PER_M
ISA_TROPOPAUSE_PA = ISA_P0_PA * (1.0 - _ISA_L_OVER_T0 * ISA_TROPOPAUSE_M) ** _ISA_EXP  # ≈ 22632 Pa


def isa_temperature_k(alt_m: float) -> float:
    """ISA temperature at geopotential altitude alt_m (troposphere, alt_m ≤ 11 km)."""
    if alt_m > ISA_TROPOPAUSE_M:
        raise ValueError(f"ISA troposphere model only valid up to 11 km, got {alt_m!r} m")
    return ISA_T0_K - ISA_LAPSE_K_PER_M * alt_m


def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure at geopotential altitude alt_m (troposphere, alt_m ≤ 11 km).

    p = p0 · (1 − L·h/T0)^(g0·M/(R·L)). Below sea level the same law is simply
    continued (the ISA tables do the same down to −610 m; it stays smooth far deeper).
    We do not distinguish geopotential from geometric height: the difference is
    h²/R_earth ≈ 0.16 m at 1 km, and it cancels because the autopilot inverts this same
    function.
    """
    if alt_m > ISA_TROPOPAUSE_M:
        raise ValueError(f"ISA troposphere model only valid up to 11 km, got {alt_m!r} m")
    return ISA_P0_PA * (1.0 - _ISA_L_OVER_T0 * alt_m) ** _ISA_EXP


def isa_altitude_m(pressure_pa: float) -> float:
    """Inverse of :func:`isa_pressure_pa`: pressure altitude for a static pressure.

    Raises ValueError for pressures below the tropopause pressure (≈ 22632 Pa, i.e.
    above 11 km) or non-positive pressures, rather than silently extrapolating.
    """
    if not pressure_pa >= ISA_TROPOPAUSE_PA:
        raise ValueError(
            f"pressure {pressure_pa!r} Pa is below the ISA tropopause pressure "
            f"{ISA_TROPOPAUSE_PA:.1f} Pa (troposphere model only)")
    return _ISA_T0_OVER_L * (1.0 - (pressure_pa / ISA_P0_PA) ** _ISA_INV_EXP)


# --- Geomagnetic field: IGRF-14 (epoch 2025.0), degree 1 only -------------------------------
# A degree-1 spherical-harmonic model is a tilted dipole centred on Earth's centre: its
# horizontal component points along the great circle to the geomagnetic pole (80.79° N,
# 72.76° W). It is deliberately crude: compared with the WMM/full IGRF it is off by a
# few degrees of declination in many places and by more where the non-dipole field is
# strong (Zurich: dipole −13.7°, WMM ≈ +3°; worse near the poles and over the South
# Atlantic anomaly), and by ~10–20 % in intensity. That is fine here because the
# simulator and the autopilot both use this exact model, so the autopilot's declination
# correction matches the simulated sensor. Do not compare its output with a real compass.
IGRF_REF_RADIUS_M = 6371200.0        # IGRF "magnetic reference spherical radius"
IGRF2025_G10_NT = -29350.0
IGRF2025_G11_NT = -1410.3
IGRF2025_H11_NT = 4545.5
_NT_TO_GAUSS = 1e-5                  # 1 G = 1e-4 T = 1e5 nT
_DEG = math.pi / 180.0


def earth_field_ned_gauss(lat_deg: float, lon_deg: float, alt_m: float
                          ) -> tuple[float, float, float]:
    """Geomagnetic field (north, east, down) in gauss at a geodetic point, dipole model.

    From the degree-1 potential V = a (a/r)² [g10 cos θ + (g11 cos λ + h11 sin λ) sin θ]
    (θ colatitude, λ longitude, Schmidt semi-normalised P10 = cos θ, P11 = sin θ) and
    B = −∇V:
        X (north) = (a/r)³ [−g10 sin θ + (g11 cos λ + h11 sin λ) cos θ]
        Y (east)  = (a/r)³ [ g11 sin λ − h11 cos λ]
        Z (down)  = −2 (a/r)³ [g10 cos θ + (g11 cos λ + h11 sin λ) sin θ]

    Simplifications, all far below the dipole's own error versus the real field:
      * the geodetic latitude is used as the geocentric one (the difference is ≤ 0.19°,
        which tilts the north/down components by the same angle);
      * r = a + alt_m, i.e. a spherical Earth of the IGRF reference radius, keeping the
        physical 1/r³ fall-off with altitude (ignoring the ellipsoid changes |B| by
        ≤ 0.7 % at the poles, ≤ 0.4 % at the equator).
    """
    lat = lat_deg * _DEG
    lon = lon_deg * _DEG
    slat = math.sin(lat)           # = cos θ
    clat = math.cos(lat)           # = sin θ
    slon = math.sin(lon)
    clon = math.cos(lon)
    ratio = IGRF_REF_RADIUS_M / (IGRF_REF_RADIUS_M + alt_m)
    scale = ratio * ratio * ratio * _NT_TO_GAUSS
    g_eq = IGRF2025_G11_NT * clon + IGRF2025_H11_NT * slon
    return (scale * (-IGRF2025_G10_NT * clat + g_eq * slat),
            scale * (IGRF2025_G11_NT * slon - IGRF2025_H11_NT * clon),
            -2.0 * scale * (IGRF2025_G10_NT * slat + g_eq * clat))


def declination_rad(field_ned) -> float:
    """Magnetic declination: angle from true north to the horizontal field, east positive."""
    return math.atan2(field_ned[1], field_ned[0])


def inclination_rad(field_ned) -> float:
    """Magnetic inclination (dip): angle of the field below the horizontal, down positive."""
    return math.atan2(field_ned[2], math.hypot(field_ned[0], field_ned[1]))
