"""Parameters of the vehicle logic (takeoff, landing, arming), with PX4's names and meanings."""
from __future__ import annotations

from dataclasses import dataclass

from quadsitl.paramspec import param


@dataclass(frozen=True)
class NavigationParams:
    takeoff_alt_m: float = param("MIS_TAKEOFF_ALT", 2.5, 0.0, 80.0, "m",
                                 "takeoff altitude above home when the command gives none")
    takeoff_speed_mps: float = param("MPC_TKO_SPEED", 1.5, 0.6, 5.0, "m/s", "takeoff climb rate")
    land_speed_mps: float = param("MPC_LAND_SPEED", 0.7, 0.3, 3.0, "m/s",
                                  "descent rate in the last phase of landing")
    takeoff_acceptance_m: float = param("QS_TKO_ACC_RAD", 0.3, 0.05, 2.0, "m",
                                        "takeoff is done within this height of its target")
    cruise_speed_mps: float = param("MPC_XY_CRUISE", 5.0, 0.5, 20.0, "m/s",
                                    "horizontal speed in missions, return and reposition")
    auto_up_mps: float = param("MPC_Z_V_AUTO_UP", 3.0, 0.5, 8.0, "m/s",
                               "climb rate in automatic modes")
    auto_down_mps: float = param("MPC_Z_V_AUTO_DN", 1.5, 0.5, 4.0, "m/s",
                                 "descent rate in automatic modes")
    acc_hor_mps2: float = param("MPC_ACC_HOR", 3.0, 0.5, 15.0, "m/s²",
                                "horizontal acceleration and braking of automatic setpoints")
    jerk_auto_mps3: float = param("MPC_JERK_AUTO", 4.0, 1.0, 80.0, "m/s³",
                                  "jerk limit of the smooth mission setpoints")
    yaw_rate_auto_degps: float = param("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, "deg/s",
                                       "yaw rate of the heading setpoint in automatic modes")
    yaw_mode: int = param("MPC_YAW_MODE", 0, 0, 3, "",
                          "mission heading when an item gives none: 0 towards the waypoint, "
                          "1 towards home, 2 away from home, 3 along the trajectory",
                          is_int=True)
    yaw_error_deg: float = param("MIS_YAW_ERR", 12.0, 1.0, 90.0, "deg",
                                 "a heading asked by a mission item is reached this close")
    yaw_timeout_s: float = param("MIS_YAW_TMT", 10.0, -1.0, 120.0, "s",
                                 "go on without the asked heading after this long, "
                                 "0 = never wait, −1 = always wait")
    loiter_radius_m: float = param("NAV_LOITER_RAD", 5.0, 0.5, 1000.0, "m",
                                   "NAV_LOITER_TURNS radius when the item gives 0 or NaN "
                                   "(PX4's 80 m default is a fixed-wing's)")
    acceptance_radius_m: float = param("NAV_ACC_RAD", 2.0, 0.05, 200.0, "m",
                                       "a waypoint is reached within this horizontal distance")
    alt_acceptance_m: float = param("NAV_MC_ALT_RAD", 0.8, 0.05, 10.0, "m",
                                    "a waypoint is reached within this height of it")
    rtl_return_alt_m: float = param("RTL_RETURN_ALT", 60.0, 0.0, 150.0, "m",
                                    "return-to-launch climbs to at least this height above home")
    rtl_descend_alt_m: float = param("RTL_DESCEND_ALT", 30.0, 2.0, 100.0, "m",
                                     "return-to-launch descends to this height before landing")


@dataclass(frozen=True)
class CommanderParams:
    disarm_land_s: float = param("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s",
                                 "auto-disarm this long after landing, −1 = never")
    disarm_preflight_s: float = param("COM_DISARM_PRFLT", 10.0, -1.0, 60.0, "s",
                                      "auto-disarm if armed this long without taking off, "
                                      "−1 = never")
    use_ground_truth: int = param("QS_EST_TRUTH", 0, 0, 1, "",
                                  "1 = fly on the simulator's ground truth instead of the EKF",
                                  is_int=True)


@dataclass(frozen=True)
class LandDetectorParams:
    z_vel_max_mps: float = param("LNDMC_Z_VEL_MAX", 0.25, 0.1, 2.0, "m/s",
                                 "vertical speed below which the vehicle may be landed")
    xy_vel_max_mps: float = param("LNDMC_XY_VEL_MAX", 1.0, 0.2, 5.0, "m/s",
                                  "horizontal speed below which the vehicle may be landed")
    rot_max_radps: float = param("LNDMC_ROT_MAX", 0.35, 0.05, 3.0, "rad/s",
                                 "body rate below which the vehicle may be landed")
    low_thrust_frac: float = param("QS_LND_THR_FRAC", 0.75, 0.1, 0.95, "",
                                   "thrust below this × hover thrust counts as resting on the "
                                   "ground")
    low_thrust_level: float = param("LNDMC_LOW_T_THR", 0.3, 0.0, 0.9, "norm",
                                    "without a descent commanded, thrust below MPC_THR_MIN + "
                                    "this × (hover − MPC_THR_MIN) counts as ground contact")
    trigger_s: float = param("LNDMC_TRIG_TIME", 0.7, 0.1, 5.0, "s",
                             "how long the landed conditions must hold")


@dataclass(frozen=True)
class TelemetryParams:
    """The node's telemetry streams (autopilot.mavlink.streams)."""
    api_wall_cap: float = param("QS_TLM_API_WCAP", 4.0, 0.0, 1000.0, "",
                                "API link default streams: at most this × their rate per wall "
                                "second at high speed factors (0 = no cap)")
