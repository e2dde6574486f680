"""The predictive-PID paper's pitch channel without the SITL link: the linear channel and the full
dynamics.

Moved here from bench/controllers.py (which imports it) so the experiments report and the bench
print the same numbers from the same code.

* The linear channel G(s) = 1/(I_y·s²·(τs+1)) (I_y, τ from the airframe file; input the pitch
  torque in N·m, autopilot/control/channel_models.py), stepped exactly at the 250 Hz IMU rate,
  flown by the composite's pitch channel in PID-only, DMC-only ("MPC") or composite mode.
* The simulator's full nonlinear dynamics (simulator/dynamics.py ``Stepper``, in process, no
  UDP), the vehicle airborne at 10 m: the composite's attitude/altitude controller in each mode,
  and the PX4-structured cascade's attitude + rate loops for reference.

These isolate the controller from what a SITL flight adds (sensor noise, the EKF, the link):
the same comparison flown for real is composite_pid.py's SITL flights.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from autopilot.control.attitude_control import AttitudeControl
from autopilot.control.channel_models import ChannelModel, LinearChannelPlant
from autopilot.control.composite import (MODE_COMPOSITE, MODE_MPC, MODE_PID,
                                         CompositeAttitudeAltitude, CompositeParams,
                                         make_channel)
from autopilot.control.dmc import DmcParams
from autopilot.control.mixer import Mixer
from autopilot.control.rate_control import RateControl
from quadsitl.airframe import GRAVITY_MPS2, load_airframe
from quadsitl.rotation import euler_from_quat, quat_from_euler
from simulator.dynamics import IU_TORQUE, Stepper

DT = 0.004                      # the IMU period the autopilot's inner loops run at
AF = load_airframe()
DEG = math.pi / 180.0
MODES = (("PID only", MODE_PID), ("MPC only", MODE_MPC), ("composite", MODE_COMPOSITE))
# The paper's table (pitch channel, 10° step): overshoot %, settling time s, steady-state error,
# robustness to disturbances.
PAPER_CLAIMS = {"PID only": "~5 %, ~3.0 s, small error", "MPC only": "~18 %, ~3.0 s, nearly zero",
            "composite": "~5 %, ~2.8 s, zero"}
PAPER_TABLE = {"PID only": (5.0, 3.0, "small error", "moderate"),
                  "MPC only": (18.0, 3.0, "nearly zero", "high"),
                  "composite": (5.0, 2.8, "zero", "high")}


# -- linear channel --------------------------------------------------------------------------
def pitch_channel(mode, kp=None, ki=None, kd=None, **kw):
    cp = replace(CompositeParams(mode=mode), **kw)
    return make_channel(ChannelModel.for_airframe(AF, "pitch"), cp.rp_kp if kp is None else kp,
                        cp.rp_ki if ki is None else ki, cp.rp_kd if kd is None else kd, cp.rp_r,
                        DmcParams(), cp, math.radians(cp.e_att_deg),
                        math.radians(cp.spj_att_deg), -cp.rp_umax, cp.rp_umax)


def run_linear(ctrl, seconds, sp_fn, out_dist=0.0, in_dist=0.0, t_dist=5.0):
    """(t_s, pitch_rad) of the linear channel; disturbances from ``t_dist`` on: ``out_dist``
    rad added to the measured angle, ``in_dist`` N·m to the torque."""
    plant = LinearChannelPlant(ChannelModel.for_airframe(AF, "pitch"))
    n = int(round(seconds / DT))
    ys = np.empty(n)
    for k in range(n):
        t = k * DT
        if t >= t_dist:
            plant.output_disturbance, plant.input_disturbance = out_dist, in_dist
        u = ctrl.update(sp_fn(t), plant.y, plant.ydot, DT)
        plant.step(u, DT)
        ys[k] = plant.y
    return DT * np.arange(1, n + 1), ys


# -- full simulator --------------------------------------------------------------------------
def airborne_stepper():
    s = Stepper(AF, DT, 4)
    s.x[:] = 0.0
    s.x[2] = -10.0
    s.x[6] = 1.0
    s.x[13:17] = AF.hover_speed_radps
    s.u[13:17] = 1.0
    return s


class CascadeAttitude:
    """#3's attitude + rate loops with hover thrust (tilt compensated), for reference."""

    def __init__(self):
        self.att, self.rate, self.mix = AttitudeControl(), RateControl(), Mixer(AF)

    def __call__(self, x, q_sp):
        a = self.att.update(tuple(x[6:10]), q_sp)
        ms = self.mix.status()
        r = self.rate.update(tuple(x[10:13]), a.rates_sp_frd_radps, DT, False, ms.sat_pos,
                             ms.sat_neg)
        acc = r.ang_acc_sp_frd_radps2
        roll, pitch, _ = euler_from_quat(x[6:10])
        thrust = AF.body.mass_kg * GRAVITY_MPS2 / max(0.5, math.cos(roll) * math.cos(pitch))
        return self.mix.update(thrust, tuple(i * v for i, v in zip(AF.inertia_diag_kgm2, acc)))


class CompositeAttitude:
    def __init__(self, mode):
        self.c = CompositeAttitudeAltitude(AF, CompositeParams(mode=mode))
        self.mix = Mixer(AF)

    def __call__(self, x, q_sp):
        ms = self.mix.status()
        st = self.c.update(tuple(x[6:10]), tuple(x[10:13]), q_sp, 10.0, -x[2], -x[5], DT,
                           False, math.nan, ms.sat_pos, ms.sat_neg, ms.thrust_sat_hi,
                           ms.thrust_sat_lo)
        return self.mix.update(st.thrust_sp_n, st.torque_sp_frd_nm)


SIM_LAWS = tuple((name, (lambda m=mode: CompositeAttitude(m))) for name, mode in MODES) + (
    ("cascade att+rate (#3)", CascadeAttitude),)


def run_sim_pitch(law, seconds, sp_fn, torque_dist=0.0, t_dist=5.0):
    """(t_s, pitch_rad, mean s per update) on the full dynamics; a pitch torque step of
    ``torque_dist`` N·m from ``t_dist`` on."""
    s = airborne_stepper()
    n = int(round(seconds / DT))
    ys = np.empty(n)
    q_cache = {}
    cost = 0.0
    for k in range(n):
        t = k * DT
        if t >= t_dist:
            s.u[IU_TORQUE] = (0.0, torque_dist, 0.0)
        sp = sp_fn(t)
        if sp not in q_cache:
            q_cache[sp] = tuple(quat_from_euler(0.0, sp, 0.0))
        t0 = time.perf_counter()
        m = law(s.x, q_cache[sp])
        cost += time.perf_counter() - t0
        s.u[0:4] = m.motor_cmd
        s.step()
        ys[k] = euler_from_quat(s.x[6:10])[1]
    return DT * np.arange(1, n + 1), ys, cost / n
