"""Earth environment models: ISA atmosphere (troposphere) and the World Magnetic Model.

Both the simulator (to synthesise barometer and magnetometer readings) and the autopilot
(to turn pressure into altitude and to know which way magnetic north is) use these same
functions. The ISA is the standard atmosphere, whose error cancels between the two (a
real barometer is calibrated against it too). The geomagnetic field is the real one, the
World Magnetic Model 2025 (via pygeomag), so the autopilot's declination correction also
matches a real compass, and the simulated magnetometer reads what a real one would at
that place (Zurich: declination ≈ +3.5°, inclination ≈ 63.5°, 0.48 G in 2026).

Plain ``math`` on floats throughout: the barometer model runs at 250 Hz of simulated time
at ≥ 20× real time. The field model is evaluated once per home; pygeomag is imported on
first use, so importing this module stays cheap (but fails at once, clearly, if pygeomag
is not installed).
"""
from __future__ import annotations

import _thread
import importlib.util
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


# --- Geomagnetic field: World Magnetic Model 2025 (pygeomag) ----------------------------
# NOAA/BGS's WMM2025, degree and order 12, evaluated by pygeomag (a pure-Python port of
# NOAA's reference C code that ships the coefficient tables, so nothing is fetched at run
# time). Its declination is within ~0.3–0.5° of a real compass away from local crustal
# anomalies and the magnetic poles (the WMM2025 error model: 1σ ≈ 0.26° ⊕ 5417 nT / H).
WMM_DECIMAL_YEAR = 2026.0            # the fixed epoch used when none is given (see below)
WMM_VALID_YEARS = (2025.0, 2030.0)   # WMM2025's life span
_NT_TO_GAUSS = 1e-5                  # 1 G = 1e-4 T = 1e5 nT
_PYGEOMAG_MISSING = (
    "quadsitl.earth needs the 'pygeomag' package (the World Magnetic Model 2025 behind "
    "earth_field_ned_gauss); it is a dependency of quadsitl: install the project "
    "(pip install -e .) or just pip install 'pygeomag>=1.1'")

# Fail at import, not at the first GPS fix: the autopilot asks for the field only once it
# has a home, in the middle of a run. find_spec does not import anything (pygeomag pulls
# in typing and datetime, ~10 ms), so the real import stays lazy, in _wmm().
if importlib.util.find_spec("pygeomag") is None:
    raise ImportError(_PYGEOMAG_MISSING, name="pygeomag")

_wmm_model = None
# GeoMag.calculate keeps scratch arrays on the instance (the Legendre table), so two
# threads must not evaluate the shared model at the same time. (_thread's lock is
# threading.Lock itself, without importing threading: ~1 ms of import time.)
_wmm_lock = _thread.allocate_lock()


def _wmm():
    """The WMM2025 model object, built on first use (coefficients from pygeomag's tables).

    Call with ``_wmm_lock`` held."""
    global _wmm_model
    if _wmm_model is None:
        try:
            from pygeomag import GeoMag
            from pygeomag.wmm.wmm_2025 import WMM_2025
        except ImportError as exc:      # installed but broken, or too old (no WMM2025)
            raise ImportError(_PYGEOMAG_MISSING, name="pygeomag") from exc
        # Pinned to WMM2025 explicitly rather than pygeomag's default file, so a later
        # pygeomag whose default is WMM2030 does not silently change the field.
        _wmm_model = GeoMag(coefficients_data=WMM_2025)
    return _wmm_model


def earth_field_ned_gauss(lat_deg: float, lon_deg: float, alt_m: float,
                          decimal_year: float = WMM_DECIMAL_YEAR
                          ) -> tuple[float, float, float]:
    """Geomagnetic field (north, east, down) in gauss at a geodetic point: WMM2025.

    The World Magnetic Model 2025 (NOAA NCEI / BGS; spherical harmonics to degree 12 with
    a linear secular variation), so the simulated magnetometer and the autopilot's
    declination correction both match the real world: the same code would fly on real
    compass data. Declination is east positive, inclination down positive, as
    :func:`declination_rad` / :func:`inclination_rad` read them.

    ``decimal_year`` is a *fixed* epoch, :data:`WMM_DECIMAL_YEAR` (2026.0) unless given:
    in SITL the autopilot has no calendar (simulated time starts at zero), and the
    simulator and the autopilot must agree on the field, so both use the default. The
    field drifts by ~0.1–0.2°/yr of declination, far below the magnetometer's noise
    budget. WMM2025 is valid for 2025.0–2030.0; outside that a ValueError is raised
    rather than extrapolating the secular variation.

    ``alt_m`` is taken as height above the WGS84 ellipsoid, as the WMM wants; passing the
    height above mean sea level instead (what GPS fixes carry) shifts the point by the
    geoid undulation (≤ ~100 m), which changes the field by < 0.01 %. WMM is specified
    from −1 km to 850 km; outside that the same expansion is evaluated (it stays a valid
    potential-field continuation above ground). Longitude may be given in any turn
    (−170° = 190°).

    Costs ~0.3 ms a call (pure Python) plus ~15 ms once for the import and the model's
    set-up: meant for once per home, not per sensor sample.
    """
    lo, hi = WMM_VALID_YEARS
    if not lo <= decimal_year <= hi:
        raise ValueError(f"WMM2025 is valid for {lo}–{hi}, got decimal_year {decimal_year!r}")
    with _wmm_lock:
        r = _wmm().calculate(glat=lat_deg, glon=lon_deg, alt=alt_m * 1e-3, time=decimal_year)
    return (r.x * _NT_TO_GAUSS, r.y * _NT_TO_GAUSS, r.z * _NT_TO_GAUSS)


def declination_rad(field_ned) -> float:
    """Magnetic declination: angle from true north to the horizontal field, east positive."""
    return math.atan2(field_ned[1], field_ned[0])


def inclination_rad(field_ned) -> float:
    """Magnetic inclination (dip): angle of the field below the horizontal, down positive."""
    return math.atan2(field_ned[2], math.hypot(field_ned[0], field_ned[1]))
