"""Motor efficiency from the IMU: the wrench the rotors deliver against what they were told."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.mixer import effectiveness_matrix
from autopilot.flight.motor_monitor import MotorMonitor
from quadsitl.airframe import load_airframe

DT_S = 0.004


def fly(monitor: MotorMonitor, af, eff, seconds: float, cmd=None, in_air=True, noise=0.0,
        seed=0):
    """A rigid body fed by rotors of efficiency ``eff`` under commands ``cmd`` (hover by
    default, settled motors): the IMU's specific force and the body rates of Euler's
    equation, integrated forward (the monitor differences them backward: a first-order
    match, hence the tolerances)."""
    rng = np.random.default_rng(seed)
    b = effectiveness_matrix(af)
    t_max = af.max_rotor_thrust_n
    cmd = cmd if cmd is not None else (math.sqrt(af.body.mass_kg * 9.80665 / 4 / t_max),) * 4
    thrust = np.array(eff) * t_max * np.array(cmd) ** 2
    f, tx, ty, tz = b @ thrust
    j = np.array([af.body.inertia_xx_kgm2, af.body.inertia_yy_kgm2, af.body.inertia_zz_kgm2])
    w = np.zeros(3)
    for _ in range(int(round(seconds / DT_S))):
        w = w + (np.array([tx, ty, tz]) - np.cross(w, j * w)) / j * DT_S   # Euler's equation
        gyro = w + rng.normal(0.0, noise, 3)
        monitor.update(cmd, (0.0, 0.0, -f / af.body.mass_kg), tuple(gyro), in_air, DT_S)
    return monitor.efficiency


@pytest.fixture
def af():
    return load_airframe("quad_x_450")


def test_healthy_rotors_read_one_and_a_half_power_rotor_reads_one_half(af):
    m = MotorMonitor(af)
    assert fly(m, af, (1, 1, 1, 1), 3.0) == pytest.approx((1, 1, 1, 1), abs=1e-3)
    m = MotorMonitor(af)
    assert fly(m, af, (1, 0.5, 1, 1), 3.0) == pytest.approx((1, 0.5, 1, 1), abs=1e-2)


def test_gyro_noise_is_filtered_out(af):
    m = MotorMonitor(af)
    eff = fly(m, af, (1, 1, 0.5, 1), 4.0, noise=0.003)   # the default gyro noise
    assert eff == pytest.approx((1, 1, 0.5, 1), abs=0.08)


def test_nothing_is_judged_on_the_ground_or_before_settling(af):
    m = MotorMonitor(af, settle_s=2.0)
    assert all(math.isnan(e) for e in fly(m, af, (0, 0, 0, 0), 5.0, in_air=False))
    assert all(math.isnan(e) for e in fly(m, af, (0, 1, 1, 1), 1.5))
    assert fly(m, af, (0, 1, 1, 1), 2.0)[0] == pytest.approx(0.0, abs=0.02)


def test_a_rotor_commanded_almost_nothing_is_not_judged(af):
    m = MotorMonitor(af)
    eff = fly(m, af, (1, 1, 1, 1), 3.0, cmd=(0.2, 0.6, 0.6, 0.6))
    assert math.isnan(eff[0]) and not any(math.isnan(e) for e in eff[1:])
