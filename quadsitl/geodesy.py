"""WGS-84 geodesy: geodetic ↔ ECEF ↔ local NED, exact on the ellipsoid.

The simulator integrates the vehicle in a flat local NED frame anchored at home, while
MAVLink speaks latitude/longitude/altitude. Everything that crosses that boundary (GPS
fixes, HOME_POSITION, mission items, GLOBAL_POSITION_INT) goes through
:class:`LocalTangentPlane`, so the simulator and the autopilot agree to well under a
millimetre anywhere on Earth, including at the poles and across the antimeridian. We
go through ECEF rather than a flat-Earth approximation on purpose: a flat-Earth
projection is off by ~8 m of height at 10 km (Earth curvature) and its error depends on
latitude, which would show up as a spurious GPS-vs-simulator bias in long missions.

Altitudes: MAVLink ``alt`` fields are AMSL (above the geoid). This module treats the
geoid as coinciding with the WGS-84 ellipsoid, i.e. **AMSL == ellipsoidal height**.
That is a constant offset of up to ~±100 m at a given place, which cancels exactly
because both sides of the link use this same convention; only the absolute numbers in
logs differ from a real GPS by the local geoid undulation.

Conventions:
  * functions on raw ECEF / geodetic values take and return radians and metres;
  * :class:`LocalTangentPlane` takes and returns degrees, because degrees are the real
    interface there (MAVLink ``lat``/``lon`` are degE7);
  * longitudes come back in (-180°, 180°]; latitudes in [-90°, 90°].

Everything is plain ``math`` on Python floats: these run per GPS sample and per MAVLink
position message at ≥ 20× real time, and scalar ``math`` is several times faster than
building small numpy arrays.
"""
from __future__ import annotations

import math

import numpy as np

# --- WGS-84 defining constants (NIMA TR8350.2) -----------------------------------------
WGS84_A_M = 6378137.0                      # semi-major axis (equatorial radius)
WGS84_F = 1.0 / 298.257223563              # flattening
# Derived constants.
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)    # semi-minor axis (polar radius), 6356752.314245 m
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)       # first eccentricity squared
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)    # second eccentricity squared

_A = WGS84_A_M
_B = WGS84_B_M
_E2 = WGS84_E2
_ONE_MINUS_F = 1.0 - WGS84_F
_ONE_MINUS_E2 = 1.0 - WGS84_E2
_E2_A = WGS84_E2 * WGS84_A_M
_EP2_B = WGS84_EP2 * WGS84_B_M
_DEG = math.pi / 180.0
_RAD = 180.0 / math.pi


def ecef_from_geodetic(lat_rad: float, lon_rad: float, alt_m: float) -> tuple[float, float, float]:
    """ECEF (x, y, z) in metres of a geodetic point (alt_m above the WGS-84 ellipsoid)."""
    slat = math.sin(lat_rad)
    clat = math.cos(lat_rad)
    # Prime-vertical radius of curvature N(φ).
    n_m = _A / math.sqrt(1.0 - _E2 * slat * slat)
    r_xy = (n_m + alt_m) * clat
    return (r_xy * math.cos(lon_rad),
            r_xy * math.sin(lon_rad),
            (n_m * _ONE_MINUS_E2 + alt_m) * slat)


def _geodetic_from_ecef_sc(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float, float]:
    """(sin φ, cos φ, lon_rad, alt_m) of an ECEF point; shared by the public wrappers.

    Bowring's method iterated twice. Bowring's formula converges roughly cubically in the
    parametric latitude β; one pass is already ~0.1 mm on the surface but degrades with
    altitude; after two passes the error is at float round-off (a few nm, tested from
    10 km underground up to geostationary altitude).
    The iteration is written on (cos, sin) pairs instead of angles so that it costs only
    square roots, no trigonometry; the single atan2 for latitude is left to the caller.
    Valid for any point more than ~50 km from Earth's centre (inside that, the normal to
    the ellipsoid is not unique — irrelevant for a drone).
    """
    p_m = math.hypot(x_m, y_m)
    # Initial parametric latitude: tan β = a z / (b p).
    u = _ONE_MINUS_F * p_m
    v = z_m
    for _ in range(2):
        h = math.hypot(u, v)
        cb = u / h
        sb = v / h
        # tan φ = (z + e'² b sin³β) / (p − e² a cos³β); only the direction matters, so
        # the pair is left un-normalised.
        u_phi = p_m - _E2_A * cb * cb * cb
        v_phi = z_m + _EP2_B * sb * sb * sb
        # Next β from tan β = (1 − f) tan φ.
        u = u_phi
        v = _ONE_MINUS_F * v_phi
    h = math.hypot(u_phi, v_phi)
    clat = u_phi / h
    slat = v_phi / h
    # Height along the normal; this form stays well conditioned at the poles
    # (unlike p / cos φ − N) and at the equator (unlike z / sin φ − N(1 − e²)).
    alt_m = p_m * clat + z_m * slat - _A * math.sqrt(1.0 - _E2 * slat * slat)
    return slat, clat, math.atan2(y_m, x_m), alt_m


def geodetic_from_ecef(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """(lat_rad, lon_rad in (−π, π], alt_m above the ellipsoid) of an ECEF point.

    Accurate to float round-off (a few nanometres), far inside the 0.1 mm requirement.
    """
    slat, clat, lon_rad, alt_m = _geodetic_from_ecef_sc(x_m, y_m, z_m)
    if lon_rad <= -math.pi:
        # atan2(−0.0, x<0) is −π; keep the documented half-open range (−π, π].
        lon_rad = math.pi
    return math.atan2(slat, clat), lon_rad, alt_m


class LocalTangentPlane:
    """NED frame tangent to the WGS-84 ellipsoid at a home point, with exact conversions.

    The origin is the home point itself (so ``ned_from_geodetic(home) == (0, 0, 0)``):
    north/east are along the local meridian/parallel, down is along the ellipsoid normal.
    ``home_alt_m`` is taken as given (MAVLink AMSL), see the module note about the geoid.

    All conversions are rigid transforms through ECEF; the home ECEF position and the
    ECEF↔NED rotation are precomputed, so a call costs one forward or one inverse
    geodetic conversion plus nine multiply-adds.
    """

    __slots__ = ("home_lat_deg", "home_lon_deg", "home_alt_m", "home_ecef_m",
                 "dcm_ecef_from_ned", "_x0", "_y0", "_z0",
                 "_r00", "_r01", "_r02", "_r10", "_r11", "_r12", "_r20", "_r21", "_r22")

    def __init__(self, home_lat_deg: float, home_lon_deg: float, home_alt_m: float) -> None:
        if not -90.0 <= home_lat_deg <= 90.0:
            raise ValueError(f"home latitude {home_lat_deg!r} deg outside [-90, 90]")
        if not math.isfinite(home_lon_deg) or not math.isfinite(home_alt_m):
            raise ValueError("home longitude and altitude must be finite")
        self.home_lat_deg = float(home_lat_deg)
        self.home_lon_deg = float(home_lon_deg)
        self.home_alt_m = float(home_alt_m)
        lat = self.home_lat_deg * _DEG
        lon = self.home_lon_deg * _DEG
        self._x0, self._y0, self._z0 = ecef_from_geodetic(lat, lon, self.home_alt_m)
        self.home_ecef_m = (self._x0, self._y0, self._z0)
        sl, cl = math.sin(lat), math.cos(lat)
        so, co = math.sin(lon), math.cos(lon)
        # Rows = N, E, D unit vectors expressed in ECEF (R_ned_from_ecef).
        self._r00, self._r01, self._r02 = -sl * co, -sl * so, cl
        self._r10, self._r11, self._r12 = -so, co, 0.0
        self._r20, self._r21, self._r22 = -cl * co, -cl * so, -sl
        # For rotating vectors (velocities, accelerations) rather than points.
        self.dcm_ecef_from_ned = np.array([
            [self._r00, self._r10, self._r20],
            [self._r01, self._r11, self._r21],
            [self._r02, self._r12, self._r22],
        ])

    def __repr__(self) -> str:
        return (f"LocalTangentPlane(home_lat_deg={self.home_lat_deg!r}, "
                f"home_lon_deg={self.home_lon_deg!r}, home_alt_m={self.home_alt_m!r})")

    def ned_from_ecef(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """NED position (m) relative to home of an ECEF point."""
        dx = x_m - self._x0
        dy = y_m - self._y0
        dz = z_m - self._z0
        return (self._r00 * dx + self._r01 * dy + self._r02 * dz,
                self._r10 * dx + self._r11 * dy,
                self._r20 * dx + self._r21 * dy + self._r22 * dz)

    def ecef_from_ned(self, n_m: float, e_m: float, d_m: float) -> tuple[float, float, float]:
        """ECEF point (m) of a NED position relative to home."""
        # Transpose of R_ned_from_ecef.
        return (self._x0 + self._r00 * n_m + self._r10 * e_m + self._r20 * d_m,
                self._y0 + self._r01 * n_m + self._r11 * e_m + self._r21 * d_m,
                self._z0 + self._r02 * n_m + self._r22 * d_m)

    def ned_from_geodetic(self, lat_deg: float, lon_deg: float, alt_m: float
                          ) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) relative to home of a geodetic point (AMSL == ellipsoid)."""
        x, y, z = ecef_from_geodetic(lat_deg * _DEG, lon_deg * _DEG, alt_m)
        return self.ned_from_ecef(x, y, z)

    def geodetic_from_ned(self, n_m: float, e_m: float, d_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg in (-180, 180], alt_m) of a NED position relative to home."""
        x, y, z = self.ecef_from_ned(n_m, e_m, d_m)
        slat, clat, lon_rad, alt_m = _geodetic_from_ecef_sc(x, y, z)
        lon_deg = lon_rad * _RAD
        if lon_deg <= -180.0:
            # On the antimeridian atan2 can land on −π (or round to −180°); MAVLink and
            # our callers expect the half-open range (−180, 180].
            lon_deg = 180.0
        return math.atan2(slat, clat) * _RAD, lon_deg, alt_m
