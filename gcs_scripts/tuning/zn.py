"""Ziegler–Nichols from the ultimate gain Ku and period Tu (the NMPC chapter, Table 5.2.2, after
Meshram & Kanojiya 2012), and the search for Ku by bracketing and bisection.

=====  ==========  ========  ========  ============  ==============
rule   Kp          Ti        Td        Ki = Kp/Ti    Kd = Kp·Td
=====  ==========  ========  ========  ============  ==============
P      0.5·Ku      —         —         —             —
PI     0.45·Ku     Tu/1.2    —         0.54·Ku/Tu    —
PD     0.8·Ku      —         Tu/8      —             0.1·Ku·Tu
PID    0.6·Ku      Tu/2      Tu/8      1.2·Ku/Tu     0.075·Ku·Tu
=====  ==========  ========  ========  ============  ==============

``UltimateGainSearch`` is the procedure the NMPC chapter describes — I = D = 0, raise P until the
oscillation is sustained — made finite: multiply the gain by ``factor`` from ``start`` until a
probe is unstable (sustained or growing) or the parameter's maximum was tried, then bisect
(geometrically) between the highest stable and the lowest unstable gain until their ratio is
below 1 + ``rel_tol`` or ``max_probes`` were flown. A probe classified "sustained" ends the
search at once. Ku is then the geometric mean of the bracket (the sustained gain itself if one
was found), Tu the period measured at the unstable probe nearest Ku (the stable side's if no
unstable probe oscillated).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcs_scripts.tuning.oscillation import DECAYING, SUSTAINED, Oscillation

RULES = ("p", "pi", "pd", "pid")


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float = 0.0
    kd: float = 0.0

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.kp, self.ki, self.kd)


def zn_gains(ku: float, tu: float, rule: str = "pid") -> PidGains:
    """The NMPC chapter's table: parallel-form gains (Ki = Kp/Ti, Kd = Kp·Td)."""
    if not (ku > 0 and tu > 0 and math.isfinite(ku) and math.isfinite(tu)):
        raise ValueError(f"Ku and Tu must be positive and finite, got {ku}, {tu}")
    if rule == "p":
        return PidGains(0.5 * ku)
    if rule == "pi":
        return PidGains(0.45 * ku, 0.54 * ku / tu)
    if rule == "pd":
        return PidGains(0.8 * ku, 0.0, 0.1 * ku * tu)
    if rule == "pid":
        return PidGains(0.6 * ku, 1.2 * ku / tu, 0.075 * ku * tu)
    raise ValueError(f"unknown Ziegler–Nichols rule {rule!r} (one of {', '.join(RULES)})")


@dataclass(frozen=True)
class Probe:
    gain: float
    oscillation: Oscillation


@dataclass(frozen=True)
class Ultimate:
    found: bool              # Ku bracketed below the parameter's maximum
    ku: float                # NaN if not found
    tu: float                # NaN if not found
    bracket: tuple           # (highest stable gain, lowest unstable gain); NaN where none
    probes: int
    reason: str = ""


@dataclass
class UltimateGainSearch:
    start: float
    max_gain: float
    factor: float = 2.0
    rel_tol: float = 0.05
    max_probes: int = 12
    probes: list = field(default_factory=list)

    def __post_init__(self):
        if not (0 < self.start <= self.max_gain) or self.factor <= 1 or self.rel_tol <= 0:
            raise ValueError("need 0 < start ≤ max_gain, factor > 1, rel_tol > 0")

    def record(self, gain: float, oscillation: Oscillation) -> None:
        self.probes.append(Probe(float(gain), oscillation))

    def _stable(self):
        return [p for p in self.probes if not p.oscillation.unstable]

    def _unstable(self):
        return [p for p in self.probes if p.oscillation.unstable]

    def next_gain(self) -> float | None:
        """The gain to fly next, or None when the search is over."""
        if not self.probes:
            return self.start
        if any(p.oscillation.kind == SUSTAINED for p in self.probes):
            return None
        if len(self.probes) >= self.max_probes:
            return None
        stable, unstable = self._stable(), self._unstable()
        if not unstable:
            hi = max(p.gain for p in stable)
            if hi >= self.max_gain:
                return None
            return min(hi * self.factor, self.max_gain)
        lo_u = min(p.gain for p in unstable)
        below = [p.gain for p in stable if p.gain < lo_u]
        if not below:                       # unstable from the start: go down
            return lo_u / self.factor
        hi_s = max(below)
        if lo_u / hi_s <= 1.0 + self.rel_tol:
            return None
        return math.sqrt(hi_s * lo_u)

    def result(self) -> Ultimate:
        n = len(self.probes)
        sustained = [p for p in self.probes if p.oscillation.kind == SUSTAINED]
        unstable = self._unstable()
        stable = self._stable()
        if not unstable:
            hi = max((p.gain for p in stable), default=math.nan)
            return Ultimate(False, math.nan, math.nan, (hi, math.nan), n,
                            f"no sustained oscillation up to gain {hi:g} "
                            f"(the parameter's maximum is {self.max_gain:g}): Ku is beyond it")
        lo_u = min(p.gain for p in unstable)
        below = [p.gain for p in stable if p.gain < lo_u]
        hi_s = max(below) if below else math.nan
        if sustained:
            ku = min(p.gain for p in sustained)
        elif below:
            ku = math.sqrt(hi_s * lo_u)
        else:
            return Ultimate(False, math.nan, math.nan, (hi_s, lo_u), n,
                            f"unstable already at the lowest gain tried ({lo_u:g})")
        periodic = [p for p in unstable if math.isfinite(p.oscillation.period_s)]
        if not periodic:
            periodic = [p for p in stable if p.oscillation.kind == DECAYING]
        if not periodic:
            return Ultimate(False, math.nan, math.nan, (hi_s, lo_u), n,
                            "no oscillation period could be measured")
        tu = min(periodic, key=lambda p: abs(math.log(p.gain / ku))).oscillation.period_s
        return Ultimate(True, ku, tu, (hi_s, lo_u), n)
