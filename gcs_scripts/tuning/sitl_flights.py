"""The flights of a tuning run, each on its own isolated SITL vehicle (gcs_scripts.sitl).

Both kinds take off with the vehicle's own gains, hover, set the gains under test over the
parameter protocol (as a ground station tunes a real vehicle), raise the telemetry of the
watched signal to 250 Hz (one message per IMU sample), and then let the simulator apply a
scheduled step force/torque (SIM_DIST_T0/DUR and the loop's SIM_DIST_* in simulated time):

- ``probe_flight``: P only on the loop at one gain, a short kick, the response classified by
  ``oscillation.detect_oscillation`` (Ziegler–Nichols' ultimate-gain search);
- ``step_flight``: the candidate gains, a step disturbance of ``step_s``, the cost (ITAE or
  least squares) of the regulated signal over the loop's window, plus peak deviation and
  recovery time.

``conditions`` hold what makes a flight: the simulator's seed (sensor noise, turbulence), the
steady wind (N, E), the turbulence σ, the hover altitude and the simulated time of the step
(``step_at``, default 20 s; seeded noise and turbulence are then the same at the step in every
flight of the same conditions, whenever the take-off finished). A flight that does not complete
raises ``FlightError`` with the reason.
"""
from __future__ import annotations

import math
import time
from contextlib import contextmanager

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts import param_client
from gcs_scripts.link import LinkError
from gcs_scripts.sitl import SitlError, SitlVehicle
from gcs_scripts.tuning.cost import response_cost
from gcs_scripts.tuning.loops import Loop
from gcs_scripts.tuning.oscillation import detect_oscillation, highpass
from quadsitl.rotation import euler_from_quat
from quadsitl.step_metrics import recovery, step_metrics

FAST_INTERVAL_US = 4000          # 250 Hz: every IMU sample
STEP_AT_S = 20.0                 # simulated time of the step (later multiples of 10 s if the
#                                  take-off took longer): the same instant of the seeded noise
#                                  and turbulence in every flight of the same conditions
SET_GAINS_BEFORE_S = 1.5         # the gains under test are set this long before the step …
RAISE_P_BEFORE_S = 0.3           # … but a probe's kick comes this long after its P (and K)
#                                  are in force, before a gain beyond Ku reaches its limit cycle
MIN_SETTLE_S = 0.8               # a step comes at least this long after the gains are in force
PRE_S = 0.5                      # "pre" reference: the mean over this long before the step
FLIGHT_TIMEOUT_S = 90.0          # wall, each phase after take-off


class FlightError(Exception):
    """The flight did not complete. ``setup`` True: before the gains under test were set
    (the vehicle did not start or take off: nothing was learnt about the gains)."""

    def __init__(self, message: str, setup: bool = False):
        super().__init__(message)
        self.setup = setup


def _signal(name: str):
    if name in ("roll", "pitch", "rollspeed", "pitchspeed"):
        return "ATTITUDE", (lambda m, a=name: getattr(m, a))
    if name == "vz":
        return "LOCAL_POSITION_NED", (lambda m: m.vz)
    if name == "alt":
        return "LOCAL_POSITION_NED", (lambda m: -m.z)
    raise ValueError(f"unknown signal {name!r}")


def _reference(name: str):
    if name in ("roll_sp", "pitch_sp"):
        axis = 0 if name == "roll_sp" else 1
        return "ATTITUDE_TARGET", (lambda m: euler_from_quat(tuple(m.q))[axis])
    return None, None


def _sim_params(conditions: dict) -> dict:
    return {"SIM_DIST_T0": 1e6,
            "SIM_WIND_N": float(conditions.get("wind_n", 0.0)),
            "SIM_WIND_E": float(conditions.get("wind_e", 0.0)),
            "SIM_WIND_TURB": float(conditions.get("turb", 0.0))}


_PUMPED = frozenset({"HEARTBEAT", "SYS_STATUS", "COMMAND_ACK", "STATUSTEXT", "HOME_POSITION",
                     "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT"})


def _pump(v: SitlVehicle, types: set):
    """SitlVehicle.pump for more message types (it keeps only its own set)."""
    v.control.poll()
    m = v.link.recv(_PUMPED | types, 0.01)
    if m is not None:
        v.last[m.get_type()] = m
    return m


def _record_until(v: SitlVehicle, streams: dict, t_end: float) -> dict:
    """Samples of each wanted message type up to simulated ``t_end``: {type: (ts, ys)}."""
    out = {k: ([], []) for k in streams}
    main = next(iter(streams))
    deadline = time.monotonic() + FLIGHT_TIMEOUT_S
    last_alive = 0.0
    while True:
        now = time.monotonic()
        if now > deadline:
            raise FlightError(f"no {main} up to {t_end:.2f} s within {FLIGHT_TIMEOUT_S} s")
        if now - last_alive > 0.5:
            v._check_alive()
            last_alive = now
        m = _pump(v, set(streams))
        if m is None:
            continue
        k = m.get_type()
        if k in streams:
            ts, ys = out[k]
            t = m.time_boot_ms * 1e-3
            if ts and t <= ts[-1]:
                continue
            ts.append(t)
            ys.append(float(streams[k](m)))
            if k == main and t >= t_end:
                return out


def _wait_sim(v: SitlVehicle, t_s: float) -> None:
    v.wait(lambda: v.sim_time_s() >= t_s, FLIGHT_TIMEOUT_S, f"simulated time {t_s:.1f} s")


def _set_gains(v: SitlVehicle, values: dict) -> float:
    """Set parameters, confirmed; the simulated time by which they were in force (the first
    ATTITUDE after the last confirmation, queued ones dropped: at full speed on a busy machine
    the round trips can take a long simulated time)."""
    for name, value in values.items():
        param_client.set_value(v.link, name, float(value))
    v.link.drain()
    m = v.link.recv("ATTITUDE", FLIGHT_TIMEOUT_S)
    if m is None:
        raise FlightError("no ATTITUDE after setting the gains", setup=True)
    return m.time_boot_ms * 1e-3


def _fast(v: SitlVehicle, streams) -> None:
    for k in streams:
        v.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                  getattr(mavlink2, f"MAVLINK_MSG_ID_{k}"), FAST_INTERVAL_US)


def _step_time(v: SitlVehicle, conditions: dict, after_s: float) -> float:
    """The step's simulated time: ``step_at`` (default 20 s), or 10 s later each time until it
    is ``after_s`` away from now."""
    t0 = float(conditions.get("step_at", STEP_AT_S))
    while v.sim_time_s() + after_s > t0:
        t0 += 10.0
    return t0


@contextmanager
def _hovering(conditions: dict, instance=None):
    """(a fresh vehicle hovering at the conditions' height, the simulated time of its step,
    ``SET_GAINS_BEFORE_S`` from now); link and vehicle failures raise FlightError, with
    ``setup`` until the hover was reached."""
    setup = True
    try:
        with SitlVehicle(sim_params=_sim_params(conditions), seed=int(conditions.get("seed", 0)),
                         instance=instance) as v:
            v.take_off(float(conditions.get("alt", 4.0)), settle_s=0.5)
            setup = False
            t0 = _step_time(v, conditions, SET_GAINS_BEFORE_S)
            _wait_sim(v, t0 - SET_GAINS_BEFORE_S)
            yield v, t0
    except (SitlError, LinkError, param_client.ParamError) as exc:
        raise FlightError(str(exc), setup) from None


def _fly(loop: Loop, params: dict, conditions: dict, signal: str, reference: str,
         value: float, duration_s: float, record_s: float, instance=None, late: tuple = ()):
    """Fly, set ``params``, step, record. With ``late`` (a probe) those parameters are set
    last and the kick is scheduled ``RAISE_P_BEFORE_S`` after they were confirmed in force;
    otherwise the step comes at the first ``_step_time`` at least ``MIN_SETTLE_S`` after the
    gains were in force."""
    msg_type, get = _signal(signal)
    ref_type, ref_get = _reference(reference)
    streams = {msg_type: get}
    if ref_type:
        streams[ref_type] = ref_get
    with _hovering(conditions, instance) as (v, t0):
        t_set = _set_gains(v, {n: x for n, x in params.items() if n not in late})
        _fast(v, streams)
        if late:
            t_set = _set_gains(v, {n: params[n] for n in late})
            t0 = round(t_set + RAISE_P_BEFORE_S, 3)
        else:
            while t_set + MIN_SETTLE_S > t0:
                t0 += 10.0
        # T0 last: until it is set the far-future T0 of the start keeps the step off;
        # each twice (one-way datagrams, idempotent)
        for name, x in (("SIM_DIST_DUR", duration_s), (loop.excitation.dist_param, value),
                        ("SIM_DIST_T0", t0)):
            v.set_sim_param(name, x)
            v.set_sim_param(name, x)
        rec = _record_until(v, streams, t0 + record_s)
    t, y = (np.asarray(a) for a in rec[msg_type])
    need = t0 + duration_s if late else t0 - 0.05     # a probe is analysed after its kick
    if len(t) < 2 or t[0] > need:
        raise FlightError(f"the record starts at {t[0] if len(t) else math.nan:.3f} s, after "
                          f"{need:.3f} s (machine too busy)", setup=True)
    r = None
    if ref_type:
        tr, yr = (np.asarray(a) for a in rec[ref_type])
        if len(tr) < 2:
            raise FlightError(f"no {ref_type} received")
        r = np.interp(t, tr, yr)
    return t, y, r, t0


def probe_flight(loop: Loop, gain: float, conditions: dict, instance=None) -> dict:
    e = loop.excitation
    params = loop.probe_params(gain)
    late = tuple(n for n in (loop.p, loop.k) if n)
    t, y, _, t0 = _fly(loop, params, conditions, e.probe_signal, "pre", e.kick_value, e.kick_s,
                       e.kick_s + e.probe_window_s, instance, late)
    before = (t >= t0 - 0.1) & (t < t0)
    after = (t >= t0) & (t < t0 + 0.2)
    if e.kick_seen > 0 and before.any() and after.any():
        moved = float(np.max(np.abs(y[after] - np.mean(y[before]))))
        if moved < e.kick_seen:
            raise FlightError(f"the kick at {t0:.3f} s moved {e.probe_signal} by {moved:.3g} "
                              f"only (< {e.kick_seen:g}): lost?", setup=True)
    sel = t >= t0 + e.kick_s + 0.02
    t, y = t[sel], y[sel]
    if e.highpass_hz > 0 and float(np.max(np.abs(y))) <= e.runaway:
        y = highpass(t, y, e.highpass_hz)
    osc = detect_oscillation(t, y, noise_floor=e.noise_floor, limit=e.runaway)
    return {"gain": gain, "params": params, "kind": osc.kind, "period_s": osc.period_s,
            "growth_rate_per_s": osc.growth_rate_per_s, "ratio_per_period": osc.ratio_per_period,
            "amplitude": osc.amplitude, "half_cycles": osc.half_cycles, "t0": t0}


def relay_flight(loop: Loop, conditions: dict, instance=None) -> dict:
    """Hover, put the vehicle's relay in place of the loop's P term, and measure the limit
    cycle of the loop's signal: Ku = 4·d / (π·a), Tu its period (relay.py)."""
    r = loop.relay
    params = {n: v for n, v in loop.probe_params(1.0).items() if n not in (loop.p, loop.k)}
    params.update({r.hyst_param: r.hysteresis, r.amp_param: r.amplitude})   # I, D as a probe's
    t, y, _, t0 = _fly(loop, params, conditions, r.signal, "pre", 0.0, 0.004,
                       r.settle_s + r.record_s, instance, late=(r.amp_param,))
    sel = t >= t0 + r.settle_s
    t, y = t[sel], y[sel]
    if len(t) < 50:
        raise FlightError(f"{len(t)} samples of {r.signal} in the relay's record")
    # A relay's cycle is bounded by the relay itself: its envelope is judged over the whole
    # record, not over the first ten half-cycles a probe's growth is fitted on (over ten, the
    # sensor noise alone spread ρ over 0.93–1.07 in six z flights, and once past 1 + tol).
    osc = detect_oscillation(t, y, noise_floor=loop.excitation.noise_floor,
                             fit_half_cycles=len(t))
    a, b = np.polyfit(t - t[0], y, 1)
    amp = math.sqrt(2.0) * float(np.std(y - (a * (t - t[0]) + b)))   # of a sinusoid
    ku = 4.0 * r.amplitude / (math.pi * amp) if amp > 0 else math.nan
    return {"method": "relay", "relay_amplitude": r.amplitude, "kind": osc.kind,
            "period_s": osc.period_s, "amplitude": amp, "half_cycles": osc.half_cycles,
            "ku": ku, "t0": t0, "samples": int(len(t))}


def step_flight(loop: Loop, params: dict, conditions: dict, cost: str = "itae",
                instance=None) -> dict:
    e = loop.excitation
    t, y, r, t0 = _fly(loop, params, conditions, e.signal, e.reference, e.step_value, e.step_s,
                       e.window_s + 0.05, instance)
    if r is None:
        pre = (t >= t0 - PRE_S) & (t < t0)
        r = np.full_like(y, float(np.mean(y[pre])) if pre.any() else float(y[0]))
    err = y - r
    costs = {k: response_cost(t, err, 0.0, t0, e.window_s, k) for k in ("itae", "lsq")}
    sel = t <= t0 + e.window_s
    peak = float(np.max(np.abs(err[sel & (t >= t0)])))
    rec = recovery(t[sel], err[sel], 0.0, t0, ref_size=max(peak, 1e-9), band=0.1)
    return {"cost": costs[cost], "itae": costs["itae"], "lsq": costs["lsq"],
            "peak_deviation": peak, "recovery_s": rec.recovery_time_s, "t0": t0,
            "samples": int((sel & (t >= t0)).sum())}


OFFBOARD_MAIN_MODE = 6                 # PX4 custom main mode OFFBOARD
RATES_ONLY_MASK = 0b1100_0000          # ATTITUDE_TARGET: attitude and thrust ignored (thrust
#                                        kept at the hover value the position loop had)
SEND_EVERY_S = 0.005                   # wall time between setpoints within a phase


def rate_step_flight(loop: Loop, params: dict, conditions: dict, cost: str = "itae",
                     instance=None) -> dict:
    """A body-rate doublet in OFFBOARD (SET_ATTITUDE_TARGET, rates only, as MAVSDK's
    set_attitude_rate): 0 → +r for ``step_s``, → −r for ``step_s`` (back to level), → 0 for
    ``step_s``. The cost is the sum over the three steps of the cost of the rate tracking error
    (the rate setpoint the vehicle reports in ATTITUDE_TARGET minus the measured rate), each
    from the instant the vehicle took the new setpoint over ``window_s``."""
    e = loop.excitation
    axis = 0 if e.signal == "rollspeed" else 1
    r, w = e.step_value, e.step_s
    got = {"ATTITUDE": (lambda m: (m.rollspeed, m.pitchspeed)[axis]),
           "ATTITUDE_TARGET": (lambda m: (m.body_roll_rate, m.body_pitch_rate)[axis])}
    with _hovering(conditions, instance) as (v, t0):
        t_set = _set_gains(v, params)
        while t_set + MIN_SETTLE_S > t0:
            t0 += 10.0
        _fast(v, got)

        def send(rate: float) -> None:
            rates = [0.0, 0.0, 0.0]
            rates[axis] = rate
            v.link.mav.set_attitude_target_send(0, v.sysid, 1, RATES_ONLY_MASK,
                                                [1.0, 0.0, 0.0, 0.0], *rates, math.nan)
        for _ in range(3):
            send(0.0)
        if v.command(mavlink2.MAV_CMD_DO_SET_MODE,
                     mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD_MAIN_MODE, 0) != 0:
            raise FlightError("OFFBOARD refused", setup=True)
        phases = [(t0, r), (t0 + w, -r), (t0 + 2 * w, 0.0)]
        end = t0 + 3 * w
        out = {k: ([], []) for k in got}
        current, sent_at = 0.0, 0.0
        deadline = time.monotonic() + FLIGHT_TIMEOUT_S
        t_sim = 0.0
        while t_sim < end:
            if time.monotonic() > deadline:
                raise FlightError(f"the doublet did not finish within {FLIGHT_TIMEOUT_S} s")
            want = 0.0
            for start, rate in phases:
                if t_sim >= start:
                    want = rate
            now = time.monotonic()
            if want != current or now - sent_at >= SEND_EVERY_S:
                send(want)
                current, sent_at = want, now
            m = _pump(v, set(got))
            if m is None or m.get_type() not in got:
                continue
            ts, ys = out[m.get_type()]
            t = m.time_boot_ms * 1e-3
            if ts and t <= ts[-1]:
                continue
            ts.append(t)
            ys.append(float(got[m.get_type()](m)))
            if m.get_type() == "ATTITUDE":
                t_sim = t
        v._check_alive()
    return score_rate_doublet(out["ATTITUDE"], out["ATTITUDE_TARGET"], r, e.window_s, cost)


def score_rate_doublet(measured, setpoint, r: float, window_s: float, cost: str) -> dict:
    """Costs of a doublet from (times, values) of the measured rate and its setpoint."""
    tm, ym = (np.asarray(a, dtype=float) for a in measured)
    ts, ysp = (np.asarray(a, dtype=float) for a in setpoint)
    if len(ts) < 10 or len(tm) < 10:
        raise FlightError("too few rate samples")
    level = np.round(ysp / r * 2) / 2          # −1, 0, +1 (half-way values rounded)
    jumps = [i for i in range(1, len(level)) if level[i] != level[i - 1]]
    starts = [(ts[i], ysp[i]) for i in jumps]
    # (a busy machine can make the ground station late: then nothing was learnt, fly again)
    if len(starts) != 3:
        raise FlightError(f"expected 3 rate steps in ATTITUDE_TARGET, found {len(starts)}",
                          setup=True)
    ends = [t for t, _ in starts[1:]] + [float(tm[-1])]
    if any(b - a < window_s for (a, _), b in zip(starts, ends)):
        raise FlightError(f"a step shorter than the {window_s:g} s scored: "
                          f"{[round(t, 3) for t, _ in starts]} … {tm[-1]:.3f}", setup=True)
    # a step setpoint is piecewise constant: take the value at or before each sample
    idx = np.clip(np.searchsorted(ts, tm, side="right") - 1, 0, len(ts) - 1)
    sp_at = ysp[idx]
    err = sp_at - ym
    totals = {"itae": 0.0, "lsq": 0.0}
    for t_k, _ in starts:
        for k in totals:
            totals[k] += response_cost(tm, err, 0.0, t_k, window_s, k)
    t1 = starts[0][0]
    sel = (tm >= t1) & (tm <= t1 + window_s)
    m = step_metrics(tm[sel], ym[sel], r, t1, y0=0.0, band=0.05, tail_s=0.1)
    return {"cost": totals[cost], "itae": totals["itae"], "lsq": totals["lsq"],
            "overshoot_pct": m.overshoot_pct, "rise_time_s": m.rise_time_s,
            "settling_time_s": m.settling_time_s, "t0": float(t1),
            "steps_at": [float(t) for t, _ in starts], "samples": int(len(tm))}


def is_finite_cost(rec: dict) -> bool:
    return "cost" in rec and rec["cost"] is not None and math.isfinite(rec["cost"])
