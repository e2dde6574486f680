"""*Quadrotor Controllers*, the thesis chapter comparing NMPC with cascaded PID: circle r = 5 m and
figure-eight x = 5 sin(0.5 t), y = 3.5 sin(t) tracking, 10° attitude disturbances while hovering,
the 6-state vs 12-state NMPC cost, and all of it with the simulator's sensor noise on and off.

Every test is a SITL flight in OFFBOARD: the paths as time-parameterised position + velocity +
acceleration setpoints, the disturbances as an attitude target of 10° (flown by the cascade's
attitude stage, see composite_pid) released to a position hold — the chapter perturbs the angle of
its simulated state; a real vehicle has to be put there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import matplotlib.pyplot as plt

from gcs_scripts.flights import circle_path, figure_eight_path

from .metrics import kick_recovery, lag_s, rms_ned, step_3axis, tracking, window
from .report import Section, fmt, gap_cell
from .runner import FlightSpec

NAME = "nmpc_vs_pid"
ALIAS = "seed002"                # the old name, still accepted by --only
PAPER = "Quadrotor Controllers"
TITLE = f"{PAPER} — NMPC vs cascaded PID: tracking, disturbances, cost, noise"
ALT_M = 5.0
HOLD = (0.0, 0.0, -ALT_M)
CIRCLE_OMEGA_RADPS = 0.5        # the chapter gives no speed: the figure-eight's 4π s period
KICKS = {"roll": (10.0, 0.0, 0.0), "pitch": (0.0, 10.0, 0.0), "yaw": (0.0, 0.0, 10.0),
         "all three": (10.0, 10.0, 10.0)}
STEP_NED_M = (1.0, 1.0, -1.0)   # 1 m north, east and up at once
# "Noise off": every white noise and random walk of the sensor models (the turn-on biases, the
# residue of calibration, stay). Default (noise on) is the simulator's defaults.
NOISE_OFF = {"SIM_GYR_NOISE": 0, "SIM_ACC_NOISE": 0, "SIM_MAG_NOISE": 0, "SIM_BARO_NOISE": 0,
             "SIM_GPS_NOISE": 0, "SIM_GPS_VNOISE": 0, "SIM_GPS_GM_SIG": 0, "SIM_BARO_RW": 0,
             "SIM_GYR_RW": 0, "SIM_ACC_RW": 0}
LABELS = {"pid": "cascaded PID", "nmpc12": "NMPC 12-state", "nmpc6": "NMPC 6-state"}


def _paths(laps: float):
    return {"circle": circle_path(5.0, CIRCLE_OMEGA_RADPS, laps, ALT_M,
                                  centre_ne_m=(-5.0, 0.0), name="circle"),
            "figure-eight": figure_eight_path(laps, ALT_M)}


def _script(laps, which_paths, kicks, step: bool, hold_s: float, recover_s: float):
    def script(f):
        f.go_to(HOLD, 0.0)
        for name, p in _paths(laps).items():
            if name in which_paths:
                f.fly_path(p, settle_s=1.0)
        if step:
            f.go_to(HOLD, 0.0)
            target = tuple(h + s for h, s in zip(HOLD, STEP_NED_M))
            seg = f.begin("step", start=HOLD, target=target)
            f.hold(target, hold_s, 0.0)
            f.end(seg)
        for k in kicks:
            f.go_to(HOLD, 0.0, tol_m=0.15, settle_s=2.0)
            f.attitude_kick(tuple(math.radians(a) for a in KICKS[k]), HOLD, 0.0,
                            recover_s=recover_s, name="kick " + k)
    return script


def _laps(quick: bool) -> float:
    return 0.5 if quick else 2.0


def _spec(name, ctrl, states, noise, quick, which=("circle", "figure-eight"),
          kicks=tuple(KICKS), step=True):
    laps = _laps(quick)
    hold_s = 4.0 if quick else 8.0
    # A kick's recovery is recorded for 8 s even when quick: with sensor noise the PID levels
    # in ≈ 3 s, and a 4 s record left no margin (it sometimes ended first: "not levelled"),
    # nor did 6 s on a loaded host, where the script held back stretches the kick.
    recover_s = 8.0
    params = {"QS_NMPC_STATES": states} if ctrl == 2 else {}
    return FlightSpec(name, _script(laps, which, kicks, step, hold_s, recover_s),
                      controller=ctrl,
                      params=params, sim_params={} if noise else dict(NOISE_OFF),
                      takeoff_alt_m=ALT_M)


def flight_specs(quick: bool):
    if quick:
        return [_spec(f"{NAME}_pid_noise", 0, 12, True, True, kicks=("all three",)),
                _spec(f"{NAME}_nmpc12_noise", 2, 12, True, True, kicks=("all three",)),
                _spec(f"{NAME}_nmpc6_noise", 2, 6, True, True, which=("figure-eight",),
                      kicks=()),
                _spec(f"{NAME}_nmpc12_quiet", 2, 12, False, True, which=("circle",),
                      kicks=("all three",), step=False)]
    return [_spec(f"{NAME}_pid_noise", 0, 12, True, False),
            _spec(f"{NAME}_nmpc12_noise", 2, 12, True, False),
            _spec(f"{NAME}_nmpc6_noise", 2, 6, True, False, kicks=()),
            _spec(f"{NAME}_pid_quiet", 0, 12, False, False),
            _spec(f"{NAME}_nmpc12_quiet", 2, 12, False, False)]


def _key(flight_name: str):
    """'nmpc_vs_pid_nmpc12_noise' → ('nmpc12', 'noise')."""
    ctrl, noise = flight_name.removeprefix(NAME + "_").split("_")
    return ctrl, noise


def _segment(rec, name):
    try:
        return rec.segment(name)
    except KeyError:
        return None


def _nmpc_share(fd, t0, t1) -> str:
    """Share of the window flown by the NMPC (it hands to the PID on a failed/slow solve)."""
    ch = fd.controllers
    if not ch:
        return "n/a"
    edges = [(t, c) for t, c in ch]
    total = nm = 0.0
    for (ta, c), tb in zip(edges, [t for t, _ in edges[1:]] + [math.inf]):
        a, b = max(ta, t0), min(tb, t1)
        if b > a:
            total += b - a
            nm += (b - a) if c == "nmpc" else 0.0
    return f"{100 * nm / total:.0f} %" if total else "n/a"


def _track(rec, pname, path, quick):
    s = _segment(rec, pname)
    if s is None:
        return None
    # Full runs fly two laps and measure the second (the first includes the start from hover).
    t_from = s.t0_s if quick else s.t0_s + 0.5 * path.duration_s
    fd = rec.fd
    tp, est = window(fd.pos_ned_m, t_from, s.t1_s)
    truth = fd.truth_pos_ned_m.at(tp)
    ref = path.sample(tp - s.t0_s)
    te, tr = tracking(est, ref, path.dense()), tracking(truth, ref, path.dense())
    lag = lag_s(tp, est[:, :2], lambda tt: path.sample(tt - s.t0_s)[:, :2])
    return Tracked(s, tp, est, truth, ref, te, tr, lag, rms_ned(est, truth))


@dataclass
class Tracked:
    seg: object
    t_s: np.ndarray
    est: np.ndarray               # EKF position (what the controller flies on)
    truth: np.ndarray
    ref: np.ndarray
    te: object                    # Tracking of the EKF position
    tr: object                    # Tracking of the ground truth
    lag_s: float
    ekf_rms_ned_m: tuple


PAPER_TRACK = {("pid", "circle"): "errors x 12 %, y 4 %, z 0.5 %",
              ("pid", "figure-eight"): "no overshoot; ~12 % error in x and y; z 0.5 %",
              ("nmpc12", "figure-eight"): "overshoot x 15.02 %; z steady error 0.3 m (0.3 %)",
              ("nmpc6", "figure-eight"): "6-state: responses delayed ≈ 1.33 s"}


def analyse(records, out_dir: str, quick: bool) -> Section:
    sec = Section(NAME, TITLE)
    sec.text(__doc__.split("\n\n", 1)[1])
    sec.text(f"""
Set-up: hover at {ALT_M:.0f} m (the chapter: 100 m), the circle r = 5 m at
{CIRCLE_OMEGA_RADPS} rad/s (the chapter gives no speed; this matches the figure-eight's 4π s
period, ≈ 2.5 m/s), the figure-eight x = 5 sin(0.5 t) north, y = 3.5 sin(t) east. Errors are
ground truth minus the reference at the same simulated instant (so the EKF's error is
included; its share is listed), {'one lap' if quick else 'the second of two laps'}. The
NMPC's wall-clock budget (QS_NMPC_BUDGET) is raised to 1 s so that a loaded host never hands
the flight to the PID (in lockstep a slow solve costs wall time only); the "NMPC share"
column checks who really flew.
""")
    recs = {_key(n): r for n, r in records.items() if n.startswith(NAME + "_")}
    paths = _paths(_laps(quick))

    # -- tracking --------------------------------------------------------------------------
    rows, tracked = [], {}
    for (ctrl, noise), rec in sorted(recs.items()):
        if noise != "noise":
            continue
        for pname, path in paths.items():
            got = _track(rec, pname, path, quick)
            if got is None:
                continue
            te, s = got.te, got.seg
            tracked[(ctrl, pname)] = got
            sec.metrics[f"{ctrl}_{pname}_rms_3d_m"] = te.rms_3d_m
            sec.metrics[f"{ctrl}_{pname}_truth_rms_3d_m"] = got.tr.rms_3d_m
            rows.append([LABELS[ctrl], pname,
                         " / ".join(fmt(v, ".2f") for v in te.rms_ned_m),
                         " / ".join(fmt(v, ".2f") for v in te.max_ned_m),
                         " / ".join(fmt(v, ".1f") for v in te.rms_pct_of_amplitude),
                         " / ".join(fmt(v, ".1f") for v in te.overshoot_pct),
                         fmt(got.lag_s, ".2f"), fmt(got.tr.rms_3d_m, ".2f"),
                         " / ".join(fmt(v, ".2f") for v in got.ekf_rms_ned_m),
                         _nmpc_share(rec.fd, s.t0_s, s.t1_s) if ctrl != "pid" else "—",
                         gap_cell(rec.max_setpoint_gap_s(s.t0_s, s.t1_s)),
                         PAPER_TRACK.get((ctrl, pname), "—")])
    sec.table("Tracking, sensor noise on (simulator defaults): the EKF's position against "
              "the reference, and the truth's",
              ["controller", "path", "RMS N/E/D m", "max N/E/D m", "RMS % of amplitude N/E",
               "overshoot N/E %", "lag s", "truth: RMS 3D m", "EKF error RMS N/E/D m",
               "NMPC share", "max setpoint gap s", "chapter"],
              rows,
              note="Errors are the EKF position (what the controller flies on; the chapter's "
                   "simulation has ideal state feedback) minus the reference at the same "
                   "instant; \"truth\" adds the EKF's own error. Overshoot: how far beyond "
                   "the reference's extreme, in % of its amplitude (north 5 m; east 5 m "
                   "circle, 3.5 m figure-eight). Lag: the time shift that best aligns the "
                   "horizontal response with the reference. The chapter's \"12 %\" and "
                   "\"15.02 %\" are read as per-axis error and overshoot relative to the "
                   "amplitude; the chapter does not define them. Max setpoint gap: the longest "
                   "simulated time the vehicle flew without a new setpoint (nominal 0.02 s); "
                   "at --speed max the simulation does not wait for the script, so when the "
                   "loaded host takes the CPU from it the vehicle chases a stale point and the "
                   "error grows — rows marked ⚠ (over 0.2 s) are affected.")
    if tracked:
        fig, axes = plt.subplots(1, 2, figsize=(11, 5))
        for ax, pname in zip(axes, paths):
            d = paths[pname].dense()
            ax.plot(d[:, 1], d[:, 0], "k--", lw=1, label="reference")
            for ctrl in ("pid", "nmpc12", "nmpc6"):
                if (ctrl, pname) in tracked:
                    g = tracked[(ctrl, pname)]
                    ax.plot(g.est[:, 1], g.est[:, 0], lw=1.2, label=LABELS[ctrl])
            ax.set_aspect("equal")
            ax.set_xlabel("east (m)")
            ax.set_ylabel("north (m)")
            ax.set_title(pname)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        sec.figure(fig, out_dir, "nmpc_vs_pid_tracking_xy.png",
                   "NMPC vs PID tracking seen from above: reference vs flown (EKF position), "
                   "noise on")
        fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        pname = "figure-eight"
        first = True
        for ctrl in ("pid", "nmpc12", "nmpc6"):
            if (ctrl, pname) not in tracked:
                continue
            g = tracked[(ctrl, pname)]
            tt, truth, ref = g.t_s - g.seg.t0_s, g.est, g.ref
            for k, ax in enumerate(axes):
                if first:
                    ax.plot(tt, -ref[:, k] if k == 2 else ref[:, k], "k--", lw=1,
                            label="reference")
                ax.plot(tt, -truth[:, k] if k == 2 else truth[:, k], lw=1.1, label=LABELS[ctrl])
            first = False
        for ax, n in zip(axes, ("north (m)", "east (m)", "up (m)")):
            ax.set_ylabel(n)
            ax.grid(True, alpha=0.3)
        axes[0].legend(fontsize=8, loc="upper right")
        axes[2].set_xlabel("time since the figure-eight started (s)")
        axes[0].set_title("Figure-eight per axis (EKF position, noise on)")
        sec.figure(fig, out_dir, "nmpc_vs_pid_figure_eight_axes.png",
                   "NMPC vs PID figure-eight per axis: PID, NMPC 12-state, NMPC 6-state")

    # -- disturbances ----------------------------------------------------------------------
    rows, kick_curves = [], {}
    for (ctrl, noise), rec in sorted(recs.items()):
        for kname in KICKS:
            s = _segment(rec, "kick " + kname)
            if s is None:
                continue
            t, rpy = window(rec.fd.truth_rpy_rad, s.t0_s, s.t1_s)
            kr = kick_recovery(t, rpy, rec.fd.pos_ned_m.at(t), (0.0, 0.0, 0.0), HOLD, s.t0_s)
            at_release = np.degrees(rpy[0])
            sec.metrics[f"{ctrl}_{noise}_kick_{kname.split()[0]}_level_s"] = kr.level_time_s
            # How long the kick's attitude was flown before the release: the script streams on
            # the wall clock, so a host that holds it back stretches the kick past max_kick_s.
            sec.metrics[f"{ctrl}_{noise}_kick_{kname.split()[0]}_held_s"] = (
                s.t0_s - s.info["kick_t0_s"])
            if noise == "noise":
                tk, vk = window(rec.fd.truth_rpy_rad, s.info["kick_t0_s"], s.t1_s)
                kick_curves[(ctrl, kname)] = (tk - s.t0_s, np.degrees(vk))
            rows.append([LABELS[ctrl], "on" if noise == "noise" else "off", kname,
                         ", ".join(f"{a:.1f}" for a in at_release),
                         fmt(kr.level_time_s, ".2f"), fmt(kr.pos_peak_m, ".2f"),
                         fmt(kr.pos_recovery_s, ".2f"), fmt(kr.alt_dev_m, ".2f"),
                         _nmpc_share(rec.fd, s.t0_s, s.t1_s) if ctrl != "pid" else "—"])
    sec.table("10° attitude disturbances while hovering (released at t = 0 to a position hold)",
              ["controller", "noise", "disturbance", "angles at release °", "level ±2° s",
               "max drift m", "back within 0.2 m s", "max height error m", "NMPC share"], rows,
              note="The chapter: the NMPC \"recovers its initial state of hovering\" (all three "
                   "angles: within 70 s, no vibration; single angles leave 1e-14-level "
                   "oscillations), the PID \"was able to recover quickly\" — no numbers to "
                   "compare. Angles are the truth; drift and height error the EKF position "
                   "(the controller's). Under the NMPC the cascade's attitude stage flies the "
                   "kick itself (the NMPC does not fly attitude targets); the NMPC takes over "
                   "at the release.")
    if kick_curves:
        names = [k for k in KICKS if any(kk == k for _, kk in kick_curves)]
        fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names) + 0.5),
                                 sharex=True, squeeze=False)
        for ax, kname in zip(axes[:, 0], names):
            for ctrl, ls in (("pid", "-"), ("nmpc12", "--")):
                if (ctrl, kname) not in kick_curves:
                    continue
                tk, vk = kick_curves[(ctrl, kname)]
                for k, (n, c) in enumerate(zip(("roll", "pitch", "yaw"), ("C0", "C1", "C2"))):
                    ax.plot(tk, vk[:, k], ls, color=c, lw=1.1, label=f"{LABELS[ctrl]} {n}")
            ax.axvline(0.0, color="k", lw=0.6)
            ax.set_ylabel("angle (°)")
            ax.set_title(f"10° disturbance: {kname}")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, ncol=2, loc="upper right")
        axes[-1, 0].set_xlabel("time since the release (s); before 0: the attitude target")
        sec.figure(fig, out_dir, "nmpc_vs_pid_disturbances.png",
                   "NMPC vs PID disturbances: attitude (truth), PID solid, NMPC dashed, noise on")

    # -- 6- vs 12-state cost ---------------------------------------------------------------
    rows, step_curves = [], {}
    for ctrl in ("pid", "nmpc12", "nmpc6"):
        rec = recs.get((ctrl, "noise"))
        if rec is None:
            continue
        got = _track(rec, "figure-eight", paths["figure-eight"], quick)
        s = _segment(rec, "step")
        st = None
        if s is not None:
            t, pos = window(rec.fd.pos_ned_m, s.t0_s, s.t1_s)
            st = step_3axis(t, pos, s.info["start"], s.info["target"], s.t0_s)
            step_curves[ctrl] = (t - s.t0_s, pos)
            for ax_name, m in st.items():
                sec.metrics[f"{ctrl}_step_{ax_name}_overshoot_pct"] = m.overshoot_pct
        rows.append([LABELS[ctrl], fmt(got.lag_s, ".2f") if got else "n/a",
                     fmt(got.te.rms_3d_m, ".2f") if got else "n/a",
                     *(fmt(st[a].overshoot_pct, ".1f") if st else "n/a" for a in ("N", "E", "up")),
                     *(fmt(st[a].rise_time_s, ".2f") if st else "n/a" for a in ("N", "E", "up")),
                     {"nmpc6": "delayed ≈ 1.33 s", "nmpc12": "overshoot z 19.32 %, y 4.67 %"}
                     .get(ctrl, "—")])
    sec.table("NMPC cost on 12 states (positions, angles and their rates) vs 6 (positions and "
              "angles only; QS_NMPC_STATES), PID for reference, noise on",
              ["controller", "figure-eight lag s", "figure-eight RMS 3D m", "step overshoot N %",
               "E %", "up %", "rise N s", "rise E s", "rise up s", "chapter"], rows,
              note="Step: 1 m north, east and up at once from the hover. The chapter's numbers "
                   "are for its (unspecified) reference on its 24 kg VTOL model.")
    if step_curves:
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharey=False)
        for k, (ax, n) in enumerate(zip(axes, ("north", "east", "up"))):
            for ctrl, (t, pos) in step_curves.items():
                y = -pos[:, 2] if k == 2 else pos[:, k]
                ax.plot(t, y, label=LABELS[ctrl])
            tgt = -(HOLD[2] + STEP_NED_M[2]) if k == 2 else HOLD[k] + STEP_NED_M[k]
            ax.axhline(tgt, color="k", ls="--", lw=0.8)
            ax.set_title(f"1 m step: {n}")
            ax.set_xlabel("time (s)")
            ax.grid(True, alpha=0.3)
        axes[0].set_ylabel("position (m, EKF)")
        axes[0].legend(fontsize=8)
        sec.figure(fig, out_dir, "nmpc_vs_pid_steps.png",
                   "NMPC vs PID position steps: PID, NMPC 12-state, NMPC 6-state (noise on)")

    # -- noise on vs off -------------------------------------------------------------------
    rows, noise_curves = [], {}
    for ctrl in ("pid", "nmpc12"):
        for noise in ("quiet", "noise"):
            rec = recs.get((ctrl, noise))
            if rec is None:
                continue
            cells = []
            for pname in paths:
                got = _track(rec, pname, paths[pname], quick)
                cells.append(f"{got.te.rms_3d_m:.2f} / {got.tr.rms_3d_m:.2f}" if got else "n/a")
                if got:
                    sec.metrics[f"{ctrl}_{noise}_{pname}_rms_3d_m"] = got.te.rms_3d_m
                    if pname == "circle":
                        noise_curves[(ctrl, noise)] = got
            s = _segment(rec, "kick all three")
            lvl = "n/a"
            if s is not None:
                t, rpy = window(rec.fd.truth_rpy_rad, s.t0_s, s.t1_s)
                kr = kick_recovery(t, rpy, rec.fd.pos_ned_m.at(t), (0, 0, 0), HOLD, s.t0_s)
                lvl = fmt(kr.level_time_s, ".2f")
            t_all = rec.fd.truth_pos_ned_m.t_s
            e = rec.fd.pos_ned_m.at(t_all) - rec.fd.truth_pos_ned_m.v
            est = np.sqrt(np.nanmean(e ** 2, axis=0))
            gaps = [rec.max_setpoint_gap_s(sg.t0_s, sg.t1_s)
                     for sg in (_segment(rec, p) for p in paths) if sg is not None]
            rows.append([LABELS[ctrl], "off" if noise == "quiet" else "on (default)", *cells,
                         lvl, " / ".join(f"{v:.2f}" for v in est),
                         gap_cell(max(gaps)) if gaps else "n/a",
                         "NMPC: \"enhanced robustness against noise\" (no numbers)"])
    sec.table("Sensor noise off vs on: the same flights (off = every SIM_*_NOISE, "
              "SIM_GPS_GM_SIG and random walk set to 0; on = the simulator's defaults)",
              ["controller", "sensor noise", "circle RMS 3D m (EKF / truth)",
               "figure-eight RMS 3D m (EKF / truth)",
               "all-three disturbance: level s", "EKF error RMS N/E/D m (whole flight)",
               "max setpoint gap s (paths)", "chapter"], rows,
              note="With noise off the EKF's error vanishes, so the truth's error equals the "
                   "EKF's: the difference between the two columns is what the sensor noise "
                   "costs. Controller-side errors barely change; where a noise-off row is "
                   "worse, check its setpoint gap (host load, see the tracking table).")
    if noise_curves:
        fig, ax = plt.subplots(figsize=(9, 4))
        for (ctrl, noise), g in sorted(noise_curves.items()):
            ax.plot(g.t_s - g.seg.t0_s, np.linalg.norm(g.truth - g.ref, axis=1),
                    ls="-" if noise == "noise" else "--",
                    label=f"{LABELS[ctrl]}, noise {'on' if noise == 'noise' else 'off'}")
        ax.set_xlabel("time since the circle started (s)")
        ax.set_ylabel("|truth − reference| (m)")
        ax.set_ylim(bottom=0.0)
        ax.set_title("Circle r = 5 m: tracking error with sensor noise on and off")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        sec.figure(fig, out_dir, "nmpc_vs_pid_noise.png",
                   "NMPC vs PID circle tracking error, sensor noise on (solid) vs off (dashed)")
    return sec
