"""The holding stand (simulator/rig.py) on the simulator's own dynamics."""
from __future__ import annotations

import numpy as np
import pytest

from quadsitl.airframe import GRAVITY_MPS2, load_airframe
from quadsitl.rotation import dcm_from_quat, euler_from_quat
from simulator.dynamics import IU_CMD, IU_EFF, IU_FORCE, IU_TORQUE, Stepper
from simulator.params import SimParamStore
from simulator.rig import HoldingStand

AF = load_airframe()
DT = 0.004


def held(roll=0.2, pitch=0.2, yaw=0.2, release_s=1e6):
    store = SimParamStore()
    for name, v in (("SIM_RIG_REL", release_s), ("SIM_RIG_ALT", 1.0), ("SIM_RIG_ROLL", roll),
                    ("SIM_RIG_PITCH", pitch), ("SIM_RIG_YAW", yaw)):
        store.set(name, v)
    stand = HoldingStand(AF, store)
    s = Stepper(AF, DT, 4)
    s.u[IU_EFF] = 1.0
    stand.place(s.x)
    return s, stand


def run(s, stand, seconds, cmd=0.0):
    t = 0.0
    for _ in range(int(round(seconds / DT))):
        f, tq = stand.load(s.x) if stand.holding(t) else (np.zeros(3), np.zeros(3))
        s.u[IU_FORCE], s.u[IU_TORQUE] = f, tq
        s.u[IU_CMD] = cmd
        s.step()
        t += DT
    return t


def test_a_held_vehicle_stays_at_the_pose_and_its_imu_reads_a_vehicle_at_rest():
    s, stand = held()
    run(s, stand, 2.0)
    assert s.x[0:3] == pytest.approx([0.0, 0.0, -1.0], abs=0.005)
    assert euler_from_quat(s.x[6:10]) == pytest.approx((0.2, 0.2, 0.2), abs=0.005)
    assert np.abs(s.x[10:13]).max() < 1e-3
    # at rest the accelerometer reads gravity's reaction, −g along the body's "up", tilted
    expected = dcm_from_quat(s.x[6:10]).T @ np.array([0.0, 0.0, -GRAVITY_MPS2])
    assert s.specific_force_frd == pytest.approx(expected, abs=0.05)


def test_the_stand_takes_up_the_thrust_of_an_armed_vehicle():
    s, stand = held()
    run(s, stand, 1.0, cmd=0.9)                       # ≈ 1.6 m·g of thrust, held down
    assert abs(s.x[2] + 1.0) < 0.01
    assert abs(euler_from_quat(s.x[6:10])[1] - 0.2) < 0.03


def test_released_the_vehicle_falls_from_the_pose_with_the_imu_in_free_fall():
    s, stand = held(release_s=0.1)
    run(s, stand, 0.1)
    assert s.x[2] == pytest.approx(-1.0, abs=0.005)            # held up to the release
    run_from = 0.1
    t = run_from
    for _ in range(75):                                         # 0.3 s free
        assert not stand.holding(t)
        s.u[IU_FORCE], s.u[IU_TORQUE] = 0.0, 0.0
        s.step()
        t += DT
    assert s.x[2] + 1.0 == pytest.approx(0.5 * GRAVITY_MPS2 * 0.3 ** 2, rel=0.05)
    # the accelerometer reads only the air drag (≈ 0.6 m/s² at 3 m/s), not 1 g
    assert np.abs(s.specific_force_frd).max() < 1.0


def test_no_stand_by_default():
    stand = HoldingStand(AF, SimParamStore())
    assert not stand.holding(0.0)
