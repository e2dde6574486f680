"""NAV_LOITER_TURNS geometry: circle a centre ``turns`` times at a radius, clockwise (seen
from above) for a positive MAVLink radius, counter-clockwise for a negative one.

The orbit is a wanted velocity for the jerk-limited setpoint (autopilot/jerk_limited.py): the
tangential speed is the cruise speed or less, so the centripetal acceleration v²/R stays at
half of MPC_ACC_HOR (the other half corrects the radius and height), plus a proportional pull
back onto the circle. The swept angle is counted from the setpoint's own motion, so the
item ends after exactly the turns flown (PX4's multicopter loiters where it is for this item;
the MAVLink definition asks for the turns, and so do we). Pure: positions in, velocity out.
"""
from __future__ import annotations

import math

RADIAL_GAIN_PER_S = 1.0      # m/s of pull per metre off the circle
VERTICAL_GAIN_PER_S = 1.0
CENTRIPETAL_SHARE = 0.5      # share of the acceleration limit the circling itself may use


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Orbit:
    def __init__(self, centre_ned_m, radius_m: float, clockwise: bool, turns: float,
                 speed_mps: float, acc_mps2: float):
        self.centre_ned_m = tuple(float(v) for v in centre_ned_m)
        self.radius_m = max(float(radius_m), 0.1)
        self.sign = 1.0 if clockwise else -1.0    # + : bearing increasing (N → E → S)
        self.goal_rad = 2.0 * math.pi * max(float(turns), 0.0)
        self.speed_mps = min(speed_mps, math.sqrt(CENTRIPETAL_SHARE * acc_mps2 * self.radius_m))
        self.swept_rad = 0.0
        self._bearing: float | None = None

    def entry_point(self, from_ned_m) -> tuple[float, float, float]:
        """Where to join the circle coming from ``from_ned_m``: the nearest point of it (due
        north of the centre when starting over the centre)."""
        c = self.centre_ned_m
        dn, de = from_ned_m[0] - c[0], from_ned_m[1] - c[1]
        h = math.hypot(dn, de)
        un, ue = (dn / h, de / h) if h > 1e-6 else (1.0, 0.0)
        return (c[0] + self.radius_m * un, c[1] + self.radius_m * ue, c[2])

    def bearing_rad(self, pos_ned_m) -> float:
        c = self.centre_ned_m
        return math.atan2(pos_ned_m[1] - c[1], pos_ned_m[0] - c[0])

    @property
    def done(self) -> bool:
        return self.swept_rad >= self.goal_rad

    def track(self, pos_ned_m) -> None:
        """Count the angle swept (in the orbit's direction) since the last call."""
        b = self.bearing_rad(pos_ned_m)
        if self._bearing is not None:
            self.swept_rad += self.sign * _wrap_pi(b - self._bearing)
        self._bearing = b

    def velocity(self, pos_ned_m) -> tuple[float, float, float]:
        """The wanted velocity at ``pos``: along the circle in its direction, pulled onto it."""
        c = self.centre_ned_m
        dn, de = pos_ned_m[0] - c[0], pos_ned_m[1] - c[1]
        rho = math.hypot(dn, de)
        un, ue = (dn / rho, de / rho) if rho > 1e-6 else (1.0, 0.0)
        tn, te = -self.sign * ue, self.sign * un
        pull = RADIAL_GAIN_PER_S * (self.radius_m - rho)
        pull = max(-self.speed_mps, min(self.speed_mps, pull))
        vz = VERTICAL_GAIN_PER_S * (c[2] - pos_ned_m[2])
        return (self.speed_mps * tn + pull * un, self.speed_mps * te + pull * ue, vz)
