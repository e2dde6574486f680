"""The loops ``gcs_scripts.tune`` knows: which parameters hold their P, I, D gains, how a probe
removes I and D, how a flight excites the loop and which response is scored.

Gains are handled in the parallel form the vehicle flies, ``Kp·e + Ki·∫e − Kd·ẏ``. The rate
loops have PX4's overall gain MC_*RATE_K in front of P, I and D, so their effective gains are
``K·P``, ``K·I``, ``K·D``; ``to_params`` picks the smallest K ≥ 1 that fits all three within the
parameters' bounds (K ≤ its maximum) and clamps what still does not fit, saying so.

Ku and Tu: the rate loops go unstable within their parameters' bounds, so their ultimate gain
is found as Ziegler–Nichols did, by raising P (``UltimateGainSearch``). The outer loops do not
(MPC_Z_VEL_P_ACC ≤ 15 and MC_ROLL_P ≤ 12 stay stable on this airframe), so theirs is found by
relay feedback (``RelayProbe``; the vehicle's QS_RLY_* relay in place of the P term).

Excitation and score (``Excitation``): the ultimate-gain probes are kicked by the simulator's
scheduled step torque/force (SIM_DIST_*, in simulated time, so it lands at the same simulated
instant whatever the wall clock does) for ``kick_s``. The tuning experiment of the rate loops
is a body-rate doublet of ±``step_value`` rad/s, ``step_s`` per step, flown in OFFBOARD, scored
on the rate tracking error over ``window_s`` after each step (kind "rate_doublet"); that of
the vertical velocity and attitude loops is a step force/torque of ``step_value`` for
``step_s`` in hover, scored by the deviation of ``signal`` from ``reference`` (the altitude
held before the step, the attitude setpoint the vehicle reports) over ``window_s``
(kind "disturbance").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.attitude_control import AttitudeControlParams
from autopilot.control.position_control import PositionControlParams
from autopilot.control.rate_control import RateControlParams
from gcs_scripts.tuning.zn import PidGains
from quadsitl.paramspec import param_table

_SPECS = {**param_table(RateControlParams), **param_table(AttitudeControlParams),
          **param_table(PositionControlParams)}


def bounds(name: str) -> tuple[float, float]:
    s = _SPECS[name]
    return (float(s.min), float(s.max))


def default(name: str) -> float:
    return float(_SPECS[name].default)


@dataclass(frozen=True)
class Excitation:
    dist_param: str          # SIM_DIST_TX / TY / FD
    kick_value: float        # probe: N·m or N
    kick_s: float
    step_value: float        # tuning experiment
    step_s: float
    window_s: float          # ITAE from the step's start over this long
    probe_signal: str        # what the ultimate-gain probe watches (rollspeed, ...)
    signal: str              # what ITAE scores (roll, pitch, alt)
    probe_window_s: float = 1.5
    noise_floor: float = 0.0
    runaway: float = math.inf  # |probe signal| beyond this: the probe diverged
    kick_seen: float = 0.0     # the probe signal must move this much within 0.2 s of the kick,
    #                            else the kick was lost (a busy machine drops datagrams)
    highpass_hz: float = 0.0   # probe signal high-passed at this (0: not), so a slower
    #                            outer-loop oscillation is not taken for this loop's
    reference: str = "pre"     # "pre": the signal's mean before the step; "roll_sp"/"pitch_sp":
    #                            the attitude setpoint the vehicle reports (ATTITUDE_TARGET)
    kind: str = "disturbance"  # the tuning experiment: "disturbance" (SIM_DIST_* step) or
    #                            "rate_doublet" (offboard body-rate steps)


@dataclass(frozen=True)
class RelayProbe:
    """Ku and Tu by relay feedback (autopilot/control/relay.py): the vehicle's relay of
    ``amplitude`` (the loop's output unit) in place of the P term, ``signal`` watched for
    ``record_s`` after ``settle_s``."""
    amp_param: str           # QS_RLY_*_AMP
    hyst_param: str          # QS_RLY_*_HYST
    amplitude: float
    hysteresis: float
    signal: str              # the loop's measured variable (its error's amplitude is Ku's a)
    settle_s: float = 1.0
    record_s: float = 4.0


@dataclass(frozen=True)
class Loop:
    name: str
    title: str
    p: str
    i: str | None
    d: str | None
    k: str | None            # overall gain in front of P, I, D (rate loops)
    excitation: Excitation
    zn_rule: str = "pid"     # default rule; a P-only loop has "p"
    probe_start: float = 20.0
    relay: RelayProbe | None = None   # Ku by relay feedback instead of raising P

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n in (self.p, self.i, self.d) if n is not None)

    @property
    def k_max(self) -> float:
        return bounds(self.k)[1] if self.k else 1.0

    def max_effective(self) -> PidGains:
        """The largest effective gains the parameters can express."""
        km = self.k_max
        g = [bounds(n)[1] * km if n else 0.0 for n in (self.p, self.i, self.d)]
        return PidGains(*g)

    def min_effective(self) -> PidGains:
        g = [bounds(n)[0] if n else 0.0 for n in (self.p, self.i, self.d)]
        return PidGains(*g)

    def probe_params(self, gain: float) -> dict[str, float]:
        """P only at ``gain`` (I and D at their minimum, normally 0)."""
        out = {}
        if self.i:
            out[self.i] = bounds(self.i)[0]
        if self.d:
            out[self.d] = bounds(self.d)[0]
        out.update(self.to_params(PidGains(gain, 0.0, 0.0), p_only=True)[0])
        return out

    def to_params(self, g: PidGains, p_only: bool = False) -> tuple[dict[str, float], list[str]]:
        """Parameter values that fly the effective gains ``g``, and notes on what was clamped."""
        notes = []
        want = {self.p: g.kp, self.i: g.ki, self.d: g.kd}
        want = {n: v for n, v in want.items() if n is not None and not (p_only and n != self.p)}
        k = 1.0
        if self.k:
            need = [v / bounds(n)[1] for n, v in want.items() if bounds(n)[1] > 0]
            k = min(max([1.0, *need]), self.k_max)
        out = {}
        for n, v in want.items():
            lo, hi = bounds(n)
            raw = v / k
            c = min(max(raw, lo), hi)
            if not math.isclose(c, raw, rel_tol=1e-9, abs_tol=1e-12):
                notes.append(f"{n} {raw:.6g} clamped to {c:g} (parameter bounds [{lo:g}, {hi:g}])")
            out[n] = c
        if self.k:
            out[self.k] = k
        return out, notes

    def effective(self, params: dict[str, float]) -> PidGains:
        k = params.get(self.k, 1.0) if self.k else 1.0
        return PidGains(*(k * params.get(n, 0.0) if n else 0.0 for n in (self.p, self.i, self.d)))

    def defaults(self) -> dict[str, float]:
        out = {n: default(n) for n in self.names}
        if self.k:
            out[self.k] = default(self.k)
        return out


# rate loops: probe = 0.1 N·m for 40 ms in hover; tuning = a 1 rad/s body-rate doublet in
# OFFBOARD (0.4 s per step), the rate tracking error scored over 0.3 s from each step
_RATE_EXC = dict(kick_value=0.1, kick_s=0.04, step_value=1.0, step_s=0.4, window_s=0.3,
                 probe_window_s=1.5, noise_floor=0.01, runaway=3.0, kind="rate_doublet",
                 highpass_hz=5.0, kick_seen=0.05)

LOOPS = {
    "rollrate": Loop("rollrate", "roll rate", "MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D",
                     "MC_ROLLRATE_K",
                     Excitation("SIM_DIST_TX", probe_signal="rollspeed", signal="rollspeed",
                                reference="rate_sp", **_RATE_EXC)),
    "pitchrate": Loop("pitchrate", "pitch rate", "MC_PITCHRATE_P", "MC_PITCHRATE_I",
                      "MC_PITCHRATE_D", "MC_PITCHRATE_K",
                      Excitation("SIM_DIST_TY", probe_signal="pitchspeed", signal="pitchspeed",
                                 reference="rate_sp", **_RATE_EXC)),
    "z": Loop("z", "vertical velocity", "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_VEL_D_ACC",
              None,
              Excitation("SIM_DIST_FD", kick_value=10.0, kick_s=0.1, step_value=6.0, step_s=1.5,
                         window_s=5.0, probe_signal="vz", signal="alt", probe_window_s=3.0,
                         noise_floor=0.01, runaway=5.0),
              probe_start=4.0,
              relay=RelayProbe("QS_RLY_Z_AMP", "QS_RLY_Z_HYST", 2.0, 0.01, "vz")),
    "roll": Loop("roll", "roll attitude", "MC_ROLL_P", None, None, None,
                 Excitation("SIM_DIST_TX", kick_value=0.2, kick_s=0.05, step_value=0.3,
                            step_s=1.0, window_s=3.0, probe_signal="roll", signal="roll",
                            probe_window_s=3.0, noise_floor=0.002, runaway=1.0,
                            reference="roll_sp"),
                 zn_rule="p", probe_start=3.0,
                 relay=RelayProbe("QS_RLY_ROLL_AMP", "QS_RLY_ATT_HYST", 0.5, 0.002, "roll")),
}


def parse_loops(text: str) -> list[Loop]:
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ValueError("no loop given")
    unknown = [n for n in names if n not in LOOPS]
    if unknown:
        raise ValueError(f"unknown loop(s) {', '.join(unknown)}; known: {', '.join(LOOPS)}")
    if len(set(names)) != len(names):
        raise ValueError("a loop is given twice")
    return [LOOPS[n] for n in names]


def search_box(loop: Loop, centre: PidGains, scale=(0.3, 2.0)) -> list[tuple[str, float, float]]:
    """The NMPC chapter's search area: each nonzero gain × [lo, hi] (default ×[0.3, 2]) about the ZN
    gains, clipped to what the parameters can express. Gains that are zero in ``centre`` (the
    rule has no such term) or whose loop has no such parameter are left out (fixed)."""
    lo_s, hi_s = scale
    if not 0 < lo_s < 1 < hi_s:
        raise ValueError("the box scale must satisfy 0 < lo < 1 < hi")
    mx, mn = loop.max_effective(), loop.min_effective()
    out = []
    for key, name, c, top, bottom in zip(("kp", "ki", "kd"), (loop.p, loop.i, loop.d),
                                         centre.as_tuple(), mx.as_tuple(), mn.as_tuple()):
        if name is None or c <= 0:
            continue
        lo, hi = max(c * lo_s, bottom), min(c * hi_s, top)
        if hi > lo:
            out.append((key, lo, hi))
    return out
