"""Relay feedback (Åström & Hägglund, 1984): a loop's ultimate gain and period, found without
making it unstable.

With a relay of amplitude d in place of a loop's P term, a loop whose phase reaches −180°
settles into a limit cycle at that frequency; the amplitude a of the error there gives the
ultimate gain Ku ≈ 4·d / (π·a) (the relay's describing function) and the cycle's period is Tu.
Ziegler–Nichols' own procedure — raise P until the oscillation is sustained — needs P to reach
Ku, which the parameter bounds of the outer loops do not allow on this airframe
(MPC_Z_VEL_P_ACC ≤ 15 and MC_ROLL_P ≤ 12 are stable: measured by gcs_scripts.tune); the relay
needs no gain at all, and PX4's bounds stay as they are.

The relay switches when the error crosses ±ε (QS_RLY_*_HYST), so sensor noise around zero does
not make it chatter; ε adds phase lag, so ε should be small against the cycle's amplitude. A
relay amplitude of 0 (the default) is off: the P term flies.
"""
from __future__ import annotations


class Relay:
    """±amplitude on the sign of the error, with hysteresis; state: the side it is on."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.side = 1.0

    def output(self, error: float, amplitude: float, hysteresis: float) -> float:
        if error > hysteresis:
            self.side = 1.0
        elif error < -hysteresis:
            self.side = -1.0
        return self.side * amplitude
