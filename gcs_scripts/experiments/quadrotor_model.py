"""*Mechanical Modeling, Control and Simulation of a Quadrotor UAV* (hierarchical PID): hover to 1 m
from an initial attitude of (0.2, 0.2, 0.2) rad, and the square, cross, lemniscate and circle paths
in 3D vs the plan.

The paper's vehicle has no ground and starts in the air at that attitude. Ours starts on the
simulator's holding stand (simulator/rig.py, SIM_RIG_*): held still 1 m above the ground at
(0.2, 0.2, 0.2) rad, where the autopilot boots, aligns its EKF and arms, its motors idling. At
the release the stand lets go and the position setpoint is 1 m above the release point with
yaw 0 — the paper's "reach 1 m and level from 0.2 rad", from rest. The motors start from idle
at the release, so the vehicle first drops a little (their 30 ms lag), which the paper's ideal
actuators do not.
"""
from __future__ import annotations

import math

import numpy as np
import matplotlib.pyplot as plt

from gcs_scripts import paper_paths
from gcs_scripts.flights import (PathPoint, PositionTarget, circle_path, lemniscate_path,
                                 polyline_path)
from quadsitl.step_metrics import step_metrics

from .metrics import kick_recovery, rms_ned, tracking, window
from .report import Section, fmt, gap_cell
from .runner import FlightSpec

NAME = "quadrotor_model"
ALIAS = "seed001"                # the old name, still accepted by --only
PAPER = "Mechanical Modeling, Control and Simulation of a Quadrotor UAV"
TITLE = f"{PAPER} — hover from 0.2 rad, and path tracking in 3D"
START_RPY_RAD = (0.2, 0.2, 0.2)
CLIMB_M, STAND_ALT_M, PATH_ALT_M = 1.0, 1.0, 5.0
RELEASE_AFTER_S = 0.2          # idle on the stand this long in OFFBOARD, then let go


def paths(quick: bool):
    size = 3.0 if quick else 10.0
    speed = 2.5 if quick else 2.0
    lem_period = 8.0 if quick else 26.0           # ≈ 2 m/s along a = 10 m
    circ_omega = speed / size
    return [polyline_path(paper_paths.square(size), speed, PATH_ALT_M, "square"),
            polyline_path(paper_paths.cross(size), speed, PATH_ALT_M, "cross"),
            lemniscate_path(size, lem_period, PATH_ALT_M, "lemniscate"),
            circle_path(size, circ_omega, 1.0, PATH_ALT_M, name="circle")]


def _script(quick: bool):
    def script(f):
        here = f.position_ned_m()                      # on the stand
        target = (here[0], here[1], here[2] - CLIMB_M)
        t_release = f.t_s + RELEASE_AFTER_S
        f.v.set_sim_param("SIM_RIG_REL", t_release)
        f.fly(lambda t: PositionTarget(PathPoint(here), 0.0), RELEASE_AFTER_S,
              until=lambda: f.t_s >= t_release)
        seg = f.begin("hover", release_t_s=t_release, start_ned_m=here,
                      hold_pos_ned_m=target, yaw_sp_rad=0.0)
        f.hold(target, 4.0 if quick else 6.0, 0.0)
        f.end(seg)
        f.go_to((here[0], here[1], here[2] - PATH_ALT_M), 0.0, tol_m=0.3)
        for p in paths(quick):
            f.fly_path(p, settle_s=1.0)
    return script


def flight_specs(quick: bool):
    stand = {"SIM_RIG_REL": 1e6, "SIM_RIG_ALT": STAND_ALT_M, "SIM_RIG_ROLL": START_RPY_RAD[0],
             "SIM_RIG_PITCH": START_RPY_RAD[1], "SIM_RIG_YAW": START_RPY_RAD[2]}
    return [FlightSpec(NAME, _script(quick), controller=0, sim_params=stand,
                       takeoff_alt_m=None)]


def analyse(records, out_dir: str, quick: bool) -> Section:
    sec = Section(NAME, TITLE)
    sec.text(__doc__.split("\n\n", 1)[1])
    rec = records.get(NAME)
    if rec is None:
        return sec
    fd = rec.fd
    seg = rec.segment("hover")
    hold = seg.info["hold_pos_ned_m"]
    t, rpy = window(fd.truth_rpy_rad, seg.t0_s, seg.t1_s)
    pos = fd.truth_pos_ned_m.at(t)
    kr = kick_recovery(t, rpy, fd.pos_ned_m.at(t), (0.0, 0.0, seg.info["yaw_sp_rad"]), hold,
                       seg.t0_s)
    # Heights above the release point. The EKF's is what the position loop holds; the
    # truth differs by the estimator's error.
    z0_est = float(seg.info["start_ned_m"][2])
    est_climb = -(fd.pos_ned_m.at(t)[:, 2] - z0_est)
    climb = -(pos[:, 2] - float(pos[0, 2]))
    m = step_metrics(t, est_climb, CLIMB_M, t0=seg.t0_s, y0=float(est_climb[0]),
                     band=0.05 / CLIMB_M)
    reach = np.nonzero(est_climb >= CLIMB_M - 0.05)[0]
    t_reach = float(t[reach[0]] - seg.t0_s) if len(reach) else math.nan
    tilt = np.degrees(np.abs(rpy[:, :2])).max(axis=1)
    lv = np.nonzero(tilt < 1.0)[0]
    t_level_first = float(t[lv[0]] - seg.t0_s) if len(lv) else math.nan
    start_rpy = np.degrees(rpy[0])
    sec.metrics.update(hover_time_to_1m_s=t_reach, hover_level_s=kr.level_time_s,
                       hover_final_alt_m=float(climb[-1]), hover_drop_m=float(-climb.min()))
    sec.table("Hover: released from the stand at the attitude below, position setpoint 1 m "
              "above the release point, yaw 0 (PID cascade, SITL flight)",
              ["quantity", "ours", "paper"],
              [["attitude at release (roll, pitch, yaw)",
                ", ".join(f"{a:.1f}°" for a in start_rpy), "(11.5°, 11.5°, 11.5°) = 0.2 rad"],
               ["drop before the motors catch it (truth)", fmt(float(-climb.min()), ".3f", " m"),
                "— (ideal actuators)"],
               ["time to reach 1 m − 5 cm (EKF height)", fmt(t_reach, ".2f", " s"),
                "< 1 s (from its initial state)"],
               ["time to settle within ±5 cm of 1 m (EKF height)",
                fmt(m.settling_time_s, ".2f", " s"), "—"],
               ["height overshoot", fmt(m.overshoot_pct, ".1f", " %"), "—"],
               ["true climb at the end (EKF error included)", fmt(float(climb[-1]), ".2f", " m"),
                "1 m"],
               ["roll and pitch first within 1°", fmt(t_level_first, ".2f", " s"),
                "\"maintained to zero rapidly\""],
               ["all angles within 2° of (0, 0, 0) for good", fmt(kr.level_time_s, ".2f", " s"),
                "—"],
               ["largest horizontal drift from the hold point", fmt(kr.pos_peak_m, ".2f", " m"),
                "—"]],
              note="The yaw has to turn back 11.5° at the yaw rate limit and is the last angle "
                   "to settle.")
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    tt, vv = window(fd.truth_rpy_rad, seg.t0_s - 0.5, seg.t1_s)
    for k, n in enumerate(("roll", "pitch", "yaw")):
        axes[0].plot(tt - seg.t0_s, np.degrees(vv[:, k]), label=n)
    axes[0].axvspan(-0.5, 0.0, color="0.85", label="on the stand")
    axes[0].set_ylabel("angle (°, truth)")
    axes[0].grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    ta, va = window(fd.truth_pos_ned_m, seg.t0_s - 0.5, seg.t1_s)
    te, ve = window(fd.pos_ned_m, seg.t0_s - 0.5, seg.t1_s)
    axes[1].plot(ta - seg.t0_s, -(va[:, 2] - float(pos[0, 2])), label="climb (truth)")
    axes[1].plot(te - seg.t0_s, -(ve[:, 2] - z0_est), label="climb (EKF)", alpha=0.7)
    axes[1].axhline(CLIMB_M, color="k", ls="--", lw=0.8, label="setpoint +1 m")
    axes[1].set_ylabel("height above the release point (m)")
    axes[1].set_xlabel("time since the release (s)")
    axes[1].grid(True, alpha=0.3)
    axes[1].legend(fontsize=8)
    axes[0].set_title("Hover: released at (0.2, 0.2, 0.2) rad, level 1 m higher")
    sec.figure(fig, out_dir, "quadrotor_model_hover.png",
               "The quadrotor modelling paper's hover test on the SITL vehicle")

    rows = []
    fig = plt.figure(figsize=(11, 9))
    for i, p in enumerate(paths(quick)):
        s = rec.segment(p.name)
        tp, truth = window(fd.truth_pos_ned_m, s.t0_s, s.t1_s)
        ref = p.sample(tp - s.t0_s)
        est = fd.pos_ned_m.at(tp)
        te = tracking(est, ref, p.dense())
        tr = tracking(truth, ref, p.dense())
        sec.metrics[f"{p.name}_cross_track_rms_m"] = te.cross_track_rms_m
        sec.metrics[f"{p.name}_truth_cross_track_rms_m"] = tr.cross_track_rms_m
        rows.append([p.name, fmt(p.duration_s, ".0f", " s"),
                     f"{te.cross_track_rms_m:.2f} / {tr.cross_track_rms_m:.2f}",
                     f"{te.cross_track_max_m:.2f} / {tr.cross_track_max_m:.2f}",
                     f"{te.rms_3d_m:.2f} / {tr.rms_3d_m:.2f}",
                     ", ".join(fmt(v, ".2f") for v in rms_ned(est, truth)),
                     gap_cell(rec.max_setpoint_gap_s(s.t0_s, s.t1_s)),
                     "\"follows accurately the planned path\" (figure only)"])
        ax = fig.add_subplot(2, 2, i + 1, projection="3d")
        d = p.dense()
        ax.plot(d[:, 1], d[:, 0], -d[:, 2], "k--", lw=1, label="plan")
        ax.plot(truth[:, 1], truth[:, 0], -truth[:, 2], lw=1.4, label="flown (truth)")
        ax.plot(est[:, 1], est[:, 0], -est[:, 2], lw=0.9, alpha=0.8, label="flown (EKF)")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_zlabel("up (m)")
        z0 = PATH_ALT_M
        ax.set_zlim(z0 - 1.5, z0 + 1.5)
        ax.set_title(f"{p.name}: RMS cross-track {te.cross_track_rms_m:.2f} m (EKF), "
                     f"{tr.cross_track_rms_m:.2f} m (truth)", fontsize=9)
        ax.legend(fontsize=7)
    sec.figure(fig, out_dir, "quadrotor_model_paths_3d.png",
               "The quadrotor modelling paper's paths in 3D: plan vs flown (ground truth), "
               "PID cascade, OFFBOARD")
    size = 3 if quick else 10
    sec.table(f"Paths at {PATH_ALT_M:.0f} m, {size} m size, streamed as OFFBOARD position + "
              "velocity + acceleration setpoints (time-parameterised); each cell EKF / truth",
              ["path", "duration", "cross-track RMS m", "cross-track max m",
               "time-error RMS m", "EKF error RMS N, E, D m", "max setpoint gap s",
               "paper"],
              rows,
              note="Cross-track: distance to the planned curve whatever the timing; time "
                   "error: distance to where the reference is at that instant (includes the "
                   "lag). EKF: the position the controller flies on, comparable with the "
                   "paper's ideal sensors; truth: where the vehicle really was, off by the "
                   "EKF's error (GPS and barometer), which no controller can see. The paper "
                   "gives only figures, no numbers, and no sizes (10 m here, as "
                   "mission_files/quadrotor_model_*). Max setpoint gap: the longest simulated time "
                   "without a new setpoint (nominal 0.02 s; ⚠ over 0.2 s: the loaded host held "
                   "the script back while the simulation ran on, and the error shows it).")
    return sec
