"""The EKF on the simulator's real sensor models, flying: errors against ground truth.

Both nodes run in this process (tests/cosim.py) so every tick can compare the estimate with
the truth; they still talk over their loopback UDP links."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadsitl.rotation import quat_from_euler, quat_multiply
from tests.cosim import LockstepPair

pytestmark = pytest.mark.slow


@pytest.fixture
def pair_factory():
    made = []

    def make(**kwargs) -> LockstepPair:
        p = LockstepPair(**kwargs)
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


@pytest.mark.parametrize("seed", [0, 4])
def test_sixty_second_hover_estimate_beats_gps_and_holds_height_and_attitude(pair_factory, seed):
    p = pair_factory(seed=seed)
    p.run(10.0)
    p.arm_and_take_off(5.0)
    p.run(15.0)
    fix_errors = []
    measure = p.sim.gps._measure

    def recording_measure(time_us, pos_ned_m, vel_ned_mps):
        fix = measure(time_us, pos_ned_m, vel_ned_mps)
        n, e, _ = p.sim.ltp.ned_from_geodetic(fix.lat_deg, fix.lon_deg, fix.alt_amsl_m)
        fix_errors.append(math.hypot(n - pos_ned_m[0], e - pos_ned_m[1]))
        return fix

    p.sim.gps._measure = recording_measure  # observe the receiver, change nothing
    horizontal, vertical, attitude = [], [], []

    def sample():
        est = p.ap.stack.ekf.output()
        truth = p.truth_in_autopilot_frame()
        horizontal.append(math.hypot(est.pos_ned_m[0] - truth[0], est.pos_ned_m[1] - truth[1]))
        vertical.append(-est.pos_ned_m[2] - p.true_height_change_m())
        attitude.append(float(np.linalg.norm(p.attitude_error_rad())))

    p.run(60.0, each=sample)

    def rms(v):
        return math.sqrt(float(np.mean(np.square(v))))

    assert len(fix_errors) == pytest.approx(600, abs=2)
    assert rms(horizontal) < rms(fix_errors), (rms(horizontal), rms(fix_errors))
    assert rms(vertical) < 0.3
    assert math.degrees(rms(attitude)) < 1.0


@pytest.mark.parametrize("axis", ["roll", "pitch", "yaw"])
def test_estimate_recovers_from_a_thirty_degree_attitude_error_within_ten_seconds(pair_factory,
                                                                                   axis):
    # Fly on ground truth so the wrong estimate cannot upset the vehicle while it recovers.
    p = pair_factory(seed=3, ap_params={"QS_EST_TRUTH": 1})
    p.run(10.0)
    p.arm_and_take_off(5.0)
    p.run(15.0)
    est = p.ap.stack.ekf.output()
    error = {"roll": (0.5236, 0, 0), "pitch": (0, 0.5236, 0), "yaw": (0, 0, 0.5236)}[axis]
    q_wrong = quat_multiply(quat_from_euler(*error), p.sim.stepper.x[6:10])
    p.ap.stack.ekf.reset(q_wxyz=q_wrong, pos_ned_m=est.pos_ned_m, vel_ned_mps=est.vel_ned_mps,
                   att_std_rad=0.5236)
    assert math.degrees(np.linalg.norm(p.attitude_error_rad())) == pytest.approx(30, abs=1.5)
    errors = []
    p.run(12.0, each=lambda: errors.append(math.degrees(np.linalg.norm(p.attitude_error_rad()))))
    converged_at = next(k for k in range(len(errors)) if max(errors[k:]) < 2.0) * 0.004
    assert converged_at < 10.0


def test_the_filter_step_and_the_outer_loop_share_no_tick_and_the_filter_keeps_up(pair_factory):
    """The node spreads its work after the answer: an EKF step due on an outer-loop tick
    waits one tick. It must still keep its pace (no backlog at the fusion horizon)."""
    p = pair_factory()
    p.run(12.0)                      # aligned and converged
    p.arm_and_take_off(5.0)
    stack, ekf = p.ap.stack, p.ap.stack.ekf
    steps, outer, both = [0], [0], [0]
    step, loop = ekf._ekf_step, stack._outer_loop

    def counted_step(*a):
        steps[0] += 1
        ran_this_tick.append("ekf")
        return step(*a)

    def counted_loop(*a):
        outer[0] += 1
        ran_this_tick.append("outer")
        return loop(*a)

    ekf._ekf_step, stack._outer_loop = counted_step, counted_loop
    ran_this_tick: list[str] = []

    def each():
        if len(set(ran_this_tick)) == 2:
            both[0] += 1
        ran_this_tick.clear()
    p.run(10.0, each)
    assert outer[0] == 1250 and both[0] == 0
    assert 830 <= steps[0] <= 835      # 2,500 samples in steps of 3
    assert len(ekf._imu_fifo) <= ekf._horizon_s / 0.004 + 4
