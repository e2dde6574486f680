"""*Research on Predictive-PID Composite Control for Quadrotor Drones*: the 10° pitch step, the
10° → 8° setpoint change at 5 s and a step disturbance at 5 s — PID vs MPC vs composite.

Two sources, said apart in the report:
* SITL flights: OFFBOARD SET_ATTITUDE_TARGET pitch 10° (then 8°), and 10° again with a
  0.05 N·m pitch torque step from the simulator (SIM_DIST_TY) 5 s in; flown once by the
  PX4-structured cascade (QS_CTRL 0) and three times by the paper's controller (QS_CTRL 1, whose
  attitude channels fly attitude targets themselves) in its PID-only, DMC-only and composite
  modes (QS_CP_MODE, set for the test segments only: takeoff and repositioning fly composite);
* the same tests in process (pitch_models: the linear channel and the full dynamics).
"""
from __future__ import annotations

import math

import numpy as np
import matplotlib.pyplot as plt

from autopilot.control.composite import MODE_COMPOSITE, MODE_MPC, MODE_PID
from gcs_scripts.flights import AttitudeTarget
from quadsitl.step_metrics import recovery, step_metrics

from . import pitch_models as pm
from .metrics import window
from .report import Section, fmt
from .runner import FlightSpec

NAME = "composite_pid"
ALIAS = "seed000"                # the old name, still accepted by --only
PAPER = "Research on Predictive-PID Composite Control for Quadrotor Drones"
TITLE = f"{PAPER} — pitch step: PID vs MPC vs composite"
STEP_DEG, CHANGE_DEG = 10.0, 8.0
TORQUE_DIST_NM = 0.05            # the "step disturbance of magnitude 1", as a torque (see text)
TAKEOFF_ALT_M = 10.0


def _step_s(quick: bool) -> float:
    return 2.0 if quick else 5.0     # the paper changes the setpoint at 5 s


# The SITL flights: (metrics key, row label, QS_CTRL, QS_CP_MODE during the tests or None).
SITL_FLIGHTS = (("cascade", "PX4-style cascade (PID)", 0, None),
                ("pid", "PID only", 1, MODE_PID),
                ("mpc", "MPC only", 1, MODE_MPC),
                ("composite", "composite", 1, MODE_COMPOSITE))


def _flight_name(key: str) -> str:
    return f"{NAME}_pitch_{key}"


def _script(step_s: float, cp_mode: int | None):
    def script(f):
        yaw = f.attitude_rpy_rad()[2]
        f.go_to(f.position_ned_m(), yaw, tol_m=0.5)

        def att(deg):
            rpy = (0.0, math.radians(deg), yaw)
            return AttitudeTarget(rpy, f.level_thrust(rpy))

        def test_mode(on: bool):
            if cp_mode is not None:
                f.set_param("QS_CP_MODE", cp_mode if on else MODE_COMPOSITE)
        a10, a8 = att(STEP_DEG), att(CHANGE_DEG)
        test_mode(True)
        seg = f.begin("step", step_s=step_s)
        f.fly(lambda t: a10 if t < step_s else a8, 2 * step_s)
        f.end(seg)
        test_mode(False)
        f.go_to(f.position_ned_m(), yaw, tol_m=1.0, max_s=20.0)
        # The torque step starts step_s into the next 10° hold, on the simulator's clock
        # (the same clock as the log's), and lasts to its end.
        f.v.set_sim_param("SIM_DIST_TY", TORQUE_DIST_NM)
        f.v.set_sim_param("SIM_DIST_DUR", step_s)
        test_mode(True)
        t_dist = f.t_s + 0.5 + step_s
        f.v.set_sim_param("SIM_DIST_T0", t_dist)
        f.hold(f.position_ned_m(), 0.5, yaw)
        seg = f.begin("disturbance", t_dist_s=t_dist, step_s=step_s)
        f.fly(lambda t: a10, 2 * step_s)
        f.end(seg)
        test_mode(False)
        f.go_to(f.position_ned_m(), yaw, tol_m=1.0, max_s=20.0)
    return script


def flight_specs(quick: bool):
    # SIM_DIST_T0 must be parked far in the future at start: 0 means "from t = 0".
    return [FlightSpec(_flight_name(key), _script(_step_s(quick), mode), controller=ctrl,
                       sim_params={"SIM_DIST_T0": 1e6},
                       takeoff_alt_m=5.0 if quick else TAKEOFF_ALT_M)
            for key, _, ctrl, mode in SITL_FLIGHTS]


PAPER_COLS = ("paper: overshoot", "paper: settling", "paper: ss error", "paper: robustness")


def _paper_cells(name: str):
    row = pm.PAPER_TABLE.get(name)
    if row is None:
        return ["—"] * 4
    return [f"~{row[0]:.0f} %", f"~{row[1]:.1f} s", row[2], row[3]]


def _step_cells(t, y_deg, sp, t0, y0):
    m = step_metrics(t, y_deg, sp, t0=t0, y0=y0)
    return m, [fmt(m.rise_time_s), fmt(m.overshoot_pct, ".1f"), fmt(m.settling_time_s),
               fmt(abs(m.steady_state_error), ".3f", "°")]


def _sitl_rows(rec, step_s: float) -> dict:
    """One SITL flight's step, setpoint-change and disturbance cells and metrics."""
    fd = rec.fd
    seg = rec.segment("step")
    tw, v = window(fd.truth_rpy_rad, seg.t0_s, seg.t0_s + step_s)
    y = np.degrees(v[:, 1])
    m1, c1 = _step_cells(tw, y, STEP_DEG, seg.t0_s, float(y[0]))
    tw2, v2 = window(fd.truth_rpy_rad, seg.t0_s + step_s, seg.t1_s)
    y2 = np.degrees(v2[:, 1])
    _, c2 = _step_cells(tw2, y2, CHANGE_DEG, seg.t0_s + step_s, STEP_DEG)
    dseg = rec.segment("disturbance")
    tw3, v3 = window(fd.truth_rpy_rad, dseg.t0_s, dseg.t1_s)
    y3 = np.degrees(v3[:, 1])
    t_dist = dseg.info["t_dist_s"]
    # The controller holds its EKF's pitch at 10°; the truth sits a few tenths off that (the
    # EKF's attitude error), so the torque's effect is measured from the level held before it.
    pre = y3[(tw3 < t_dist) & (tw3 >= t_dist - 0.5)]
    held_deg = float(np.mean(pre)) if len(pre) else math.nan
    r = recovery(tw3, y3, held_deg, t_dist, ref_size=STEP_DEG)
    pre_err = held_deg - STEP_DEG
    end_deg = float(np.mean(y3[tw3 > tw3[-1] - 1.0]))
    final_err = abs(STEP_DEG - end_deg)
    left_deg = end_deg - held_deg        # what the torque still holds off, in the last second
    return {"step": c1, "change": c2,
            "dist": [fmt(pre_err, ".3f", "°"), fmt(r.peak_deviation, ".3f", "°"),
                     fmt(r.recovery_time_s, ".2f"), fmt(left_deg, ".3f", "°")],
            "metrics": {"final_deg": float(np.mean(y[tw > tw[-1] - 1.0])),
                        "overshoot_pct": m1.overshoot_pct, "rise_s": m1.rise_time_s,
                        "change_final_deg": float(np.mean(y2[tw2 > tw2[-1] - 1.0])),
                        "dist_peak_deg": r.peak_deviation,
                        "dist_final_err_deg": final_err, "dist_left_deg": abs(left_deg)}}


def _sitl_figure(sec: Section, traces, step_s: float, out_dir: str) -> None:
    fig, axes = plt.subplots(2, 1, figsize=(9, 7))
    for ax, seg_name, title in ((axes[0], "step", f"10° step, 8° at {step_s:.0f} s"),
                                (axes[1], "disturbance",
                                 f"10° hold, {TORQUE_DIST_NM} N·m torque step")):
        for i, (label, rec) in enumerate(traces):
            s = rec.segment(seg_name)
            tt, vv = window(rec.fd.truth_rpy_rad, s.t0_s - 0.5, s.t1_s)
            if i == 0:
                ts, vs = rec.sent_attitude(s.t0_s - 0.5, s.t1_s)
                ax.step(ts - s.t0_s, np.degrees(vs[:, 1]), "k--", where="post", lw=1,
                        label="attitude target sent")
                if "t_dist_s" in s.info:
                    ax.axvline(s.info["t_dist_s"] - s.t0_s, color="r", lw=0.8,
                               label="torque step")
            ax.plot(tt - s.t0_s, np.degrees(vv[:, 1]), lw=1.2, label=label)
        ax.set_ylabel("pitch, truth (°)")
        ax.set_title(f"SITL flights: {title}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axes[1].set_xlabel("time since the segment began (s)")
    fig.tight_layout()
    sec.figure(fig, out_dir, "composite_pid_sitl_pitch.png",
               "The predictive-PID paper's pitch tests on the SITL vehicle, four controllers: "
               "pitch step, setpoint change and torque step")


def analyse(records, out_dir: str, quick: bool) -> Section:
    sec = Section(NAME, TITLE)
    step_s = _step_s(quick)
    seconds = 7.0 if quick else 10.0    # in process: the 5 s events need a record past 5.5 s
    sec.text(f"""
The paper steps the pitch channel to 10° and compares PID only, MPC (DMC) only and the
composite (PID for 1.5 s after a setpoint change and while |e| > 0.27, DMC otherwise); then
changes the setpoint 10° → 8° at t = 5 s, and injects "a step disturbance of magnitude 1" at
t = 5 s. Metrics are the NMPC chapter's definitions (quadsitl/step_metrics.py): rise to 90 %,
overshoot in % of the step, settling into ±2 % of the step for good, steady-state error as
the mean of the last second. The paper gives no units for the disturbance; its angles are in
degrees, so on the linear channel we apply 1° on the measured angle, and because a real
vehicle is disturbed by torques, {TORQUE_DIST_NM} N·m on the pitch torque everywhere.

**What is a SITL flight here and what is not.** Tables A and A' are SITL flights, one
vehicle each: the PX4-structured cascade (its attitude P loop and rate PID), and the paper's
controller (`QS_CTRL` 1), whose own pitch, roll and yaw channels fly the attitude targets, in
its three modes (`QS_CP_MODE` 1 PID only, 2 DMC only, 0 composite, set over MAVLink for the
test segments). The same controller code is also run in process on the linear channel
(table B) and on the simulator's full nonlinear dynamics without the UDP link (table C;
`bench/controllers.py` prints the same), where there is no sensor noise and no EKF.
""")
    # -- A: SITL flights ---------------------------------------------------------------------
    step_rows, dist_rows, traces = [], [], []
    for key, label, _, _ in SITL_FLIGHTS:
        rec = records.get(_flight_name(key))
        if rec is None:
            continue
        row = _sitl_rows(rec, step_s)
        sec.metrics.update({f"pitch_sitl_{key}_{k}": v for k, v in row["metrics"].items()})
        step_rows.append([label, "10° step", *row["step"], *_paper_cells(label)])
        step_rows.append([label, f"10° → 8° at {step_s:.0f} s", *row["change"],
                          "—", "—", "—", "—"])
        dist_rows.append([label, *row["dist"],
                          "recovers within 0.3 s" if label == "composite" else "—"])
        traces.append((label, rec))
    if traces:
        sec.table("A. SITL flights (lockstep, --speed max, EKF), 10° pitch step from hover "
                  "— ground-truth pitch",
                  ["controller", "test", "rise s", "overshoot %", "settle 2 % s", "|ss error|",
                   *PAPER_COLS], step_rows)
        sec.table(f"A'. SITL flights: {TORQUE_DIST_NM} N·m pitch torque step {step_s:.0f} s "
                  "into a 10° hold (SIM_DIST_TY)",
                  ["controller", "held before − 10°", "peak deviation from it",
                   "back within ±0.2° of it, s", "left at the end", "paper"], dist_rows,
                  note="\"Held before\" is the mean true pitch in the 0.5 s before the torque "
                       "step, minus the 10° target: the EKF's attitude error, which the "
                       "controller cannot see. Deviation, recovery and what is left in the "
                       "last second are measured from that level, so they are the torque's "
                       "effect alone.")
        _sitl_figure(sec, traces, step_s, out_dir)
    # -- B, C: in process ---------------------------------------------------------------------
    sp10, sp8 = math.radians(STEP_DEG), math.radians(CHANGE_DEG)
    curves = {}
    for label, runner, laws in (
            ("B. linear channel G(s) = 1/(I_y s² (τs+1)), in process",
             lambda law, fn, dist: pm.run_linear(law, seconds, fn, in_dist=dist)[:2],
             [(n, (lambda m=mode: pm.pitch_channel(m))) for n, mode in pm.MODES]),
            ("C. full nonlinear dynamics (simulator Stepper, 250 Hz), in process",
             lambda law, fn, dist: pm.run_sim_pitch(law, seconds, fn, torque_dist=dist)[:2],
             list(pm.SIM_LAWS))):
        rows, drows = [], []
        for name, make in laws:
            t, y = runner(make(), lambda tt: sp10, 0.0)
            m, cells = _step_cells(t, np.degrees(y), STEP_DEG, 0.0, 0.0)
            curves[(label[0], name)] = (t, np.degrees(y))
            t2, y2 = runner(make(), lambda tt: sp10 if tt < 5.0 else sp8, 0.0)
            _, cells2 = _step_cells(t2, np.degrees(y2), CHANGE_DEG, 5.0, STEP_DEG) \
                if t2[-1] > 5.5 else (None, ["n/a"] * 4)
            t3, y3 = runner(make(), lambda tt: sp10, TORQUE_DIST_NM)
            r = recovery(t3, np.degrees(y3), STEP_DEG, 5.0, ref_size=STEP_DEG) \
                if t3[-1] > 5.5 else None
            rows.append([name, *cells, *_paper_cells(name)])
            drows.append([name, cells2[1], cells2[2],
                          fmt(r.peak_deviation, ".3f", "°") if r else "n/a",
                          fmt(r.recovery_time_s, ".3f") if r else "n/a",
                          "within 0.3 s" if name == "composite" else "—"])
            key = label[0] + "_" + name.split()[0].lower()
            sec.metrics[f"{key}_overshoot_pct"] = m.overshoot_pct
        sec.table(label + ": 10° pitch step",
                  ["controller", "rise s", "overshoot %", "settle 2 % s", "|ss error|",
                   *PAPER_COLS], rows)
        sec.table(label + f": 10° → 8° at 5 s, and {TORQUE_DIST_NM} N·m torque step at 5 s",
                  ["controller", "8° overshoot %", "8° settle s", "torque: peak dev",
                   "torque: recovery (±0.2°) s", "paper: recovery"], drows)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, key, title in ((axes[0], "B", "linear channel"), (axes[1], "C", "full dynamics")):
        for (k, name), (t, y) in curves.items():
            if k == key:
                # The composite is the PID for 1.5 s after the step: dashed, so both show.
                ax.plot(t, y, "--" if name == "composite" else "-", label=name,
                        lw=2.2 if name == "PID only" else 1.3)
        ax.axhline(STEP_DEG, color="k", ls="--", lw=0.8)
        ax.set_xlim(0, 1.5)
        ax.set_title(f"10° pitch step, in process: {title}")
        ax.set_xlabel("time (s)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("pitch (°)")
    sec.figure(fig, out_dir, "composite_pid_inprocess_steps.png",
               "Predictive-PID pitch step in process: PID only, MPC only, composite (first 1.5 s; "
               "the composite is the PID until 1.5 s, so their curves coincide)")
    sec.text("""
**Ours vs the paper.** Shape agrees, numbers do not. As in the paper, the composite keeps the
PID's fast rise and overshoot (it *is* the PID for the first 1.5 s) and the MPC's zero
steady-state error, and it rejects the torque step like the MPC, where the PID alone keeps
an offset (its integrator, as the incremental PID is tuned here, is slow). Our settling
times are tenths of a second, the paper's ~3 s: its controllers run on its own model with an
MPC sample interval of 1.0 s, ours at 250 Hz on a 1.5 kg, 450 mm quad with τ = 0.03 s
motors. Our MPC-only response overshoots ~1 %, not the paper's ~18 %: our DMC uses the
channel's exact step response at 250 Hz; we do not know what made the paper's overshoot
(its model, weights and 1 s sample time are all different). With the paper's own pitch
gains (1.2/0.5/0.1) on our channel the PID overshoots far more (`bench/controllers.py`, row
"PID, paper gains"): the gains do not transfer between airframes. The SITL flight adds what
the paper's simulation lacks — sensor noise through the EKF, motor lag, an open-loop height
under an attitude target — so steady-state errors are the noise floor, not zero. In SITL as in
the paper, the torque step is where the three differ (table A'): the PID alone keeps an offset
(its I term is slow); the DMC and the composite (which is the DMC once |e| < 0.27°) deviate
least and are back first; the PX4-style cascade, whose rate integrator has to take the torque
up, deviates most.
""")
    return sec
