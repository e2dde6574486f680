"""Simulator and autopilot nodes stepped in one process, in lockstep, over their real loopback
UDP links: for tests that must compare the autopilot's internals with the simulator's truth
tick by tick. Nothing is replaced; the scheduling of the two main loops is all that differs
from the two-process run."""
from __future__ import annotations

import numpy as np

from autopilot.node import ApConfig, AutopilotNode
from quadsitl.lockstep import step_pair
from quadsitl.rotation import quat_conjugate, quat_multiply, rotvec_from_quat
from simulator.node import SimConfig, SimulatorNode
from tests.conftest import free_instance


class LockstepPair:
    def __init__(self, seed: int = 0, sim_params: dict | None = None,
                 ap_params: dict | None = None):
        i = free_instance()
        self.sim = SimulatorNode(SimConfig(instance=i, speed=None, seed=seed,
                                           params=sim_params or {}))
        self.ap = AutopilotNode(ApConfig(instance=i, params=ap_params or {}))
        self.start_pos_ned_m = self.sim.stepper.x[0:3].copy()

    def close(self) -> None:
        for link in (self.sim.hil, self.sim.control.link, self.ap.sim, self.ap.gcs, self.ap.api):
            link.close()

    def tick(self) -> None:
        """One 4 ms step: sensors out, the autopilot's answer, physics."""
        step_pair(self.sim, self.ap)

    def run(self, seconds: float, each=None) -> None:
        for _ in range(int(round(seconds * 250))):
            self.tick()
            if each is not None:
                each()

    def arm_and_take_off(self, altitude_m: float) -> None:
        ap = self.ap
        ap.store.set("MIS_TAKEOFF_ALT", altitude_m)
        assert ap.stack.commander.arm(ap.stack.land_detector.landed).result == 0
        ap.stack.set_home_here()
        assert ap.stack.takeoff(float("nan")).result == 0

    # ---- truth in the autopilot's frames -----------------------------------------------
    def truth_in_autopilot_frame(self) -> np.ndarray:
        """True centre-of-mass position in the autopilot's local NED frame (its origin)."""
        x = self.sim.stepper.x
        lat, lon, alt = self.sim.ltp.geodetic_from_ned(*x[0:3])
        return np.array(self.ap.stack.ltp.ned_from_geodetic(lat, lon, alt))

    def true_height_change_m(self) -> float:
        """How far the centre of mass is above where it rested at start (the EKF's z = 0)."""
        return float(self.start_pos_ned_m[2] - self.sim.stepper.x[2])

    def attitude_error_rad(self) -> np.ndarray:
        """Rotation vector from the true attitude to the estimate."""
        dq = quat_multiply(quat_conjugate(self.sim.stepper.x[6:10]),
                           self.ap.stack.ekf.output().q_wxyz)
        return rotvec_from_quat(dq)
