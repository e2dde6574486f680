"""The compiled attitude → rate → mixer kernel against the Python classes it stands in for:
two cascades, one with the kernel, fed the same random sequences, must give the same statuses
(to rounding) at every sample (saturation both ways, landing, airmode, rotor failure, offboard
attitude, relay probe, non-finite inputs)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.control import (CascadedPid, CascadeGains, MixerParams, TrajectorySetpoint,
                               VehicleState)
from autopilot.control.attitude_control import AttitudeControlParams
from autopilot.control.cascade import AttitudeOverride
from quadsitl.rotation import quat_from_euler
from tests.compiler_gate import require_c_compiler


@pytest.fixture(autouse=True)
def _c_compiler():
    """No compiler: skip on a developer's machine, fail under CI (compiler_gate.py)."""
    require_c_compiler()


NAN = math.nan


def same(a, b) -> bool:
    """Equal field by field to rounding, NaN equal to NaN (statuses carry NaN setpoints).
    casadi folds a few expressions (x·(1/y) into x/y), so the last bits may differ: 1e-9
    relative, and 1e-7 absolute for the motor commands' square root of a thrust near zero
    (a float32 HIL_ACTUATOR_CONTROLS value resolves 6e-8)."""
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        if math.isnan(a):
            return isinstance(b, float) and math.isnan(b)
        return abs(a - b) <= 1e-7 + 1e-9 * abs(a)
    return a == b


def random_quat(rng, spread_rad):
    return tuple(quat_from_euler(*(rng.uniform(-spread_rad, spread_rad, 3))).tolist())


def run_pair(airframe, seed, steps=1500, gains=None, events=None):
    """Fly both cascades through ``steps`` random samples; the kernel's share of them."""
    rng = np.random.default_rng(seed)
    python = CascadedPid(airframe, gains)
    kernel = CascadedPid(airframe, gains, compiled=True)
    assert kernel.compiled and not python.compiled
    for k in range(steps):
        if events is not None:
            events(k, rng, (python, kernel))
        spread = rng.choice([0.05, 0.5, 3.0])
        state = VehicleState(tuple(rng.normal(0, 3, 3)), tuple(rng.normal(0, 2, 3)),
                             random_quat(rng, spread),
                             tuple(rng.normal(0, rng.choice([0.1, 2.0, 8.0]), 3)))
        sp = TrajectorySetpoint(pos_ned_m=tuple(rng.normal(0, rng.choice([0.5, 20.0]), 3)),
                                yaw_rad=float(rng.uniform(-3, 3)),
                                yaw_rate_radps=float(rng.choice([NAN, rng.normal(0, 1)])))
        dt = float(rng.choice([0.004, 0.004, 0.004, 0.002, 0.0]))
        landed = bool(rng.random() < 0.05)
        armed = bool(rng.random() < 0.97)
        a = python.update(state, sp, dt, landed=landed, armed=armed)
        b = kernel.update(state, sp, dt, landed=landed, armed=armed)
        assert same(a, b), f"sample {k}:\n{a}\n{b}"
    return kernel._kernel.runs / steps


def test_the_kernel_gives_the_python_cascades_statuses_sample_by_sample(airframe):
    share = run_pair(airframe, seed=1)
    assert share > 0.8     # it ran, not the fallback


def test_the_kernel_matches_with_saturation_airmode_and_a_failed_rotor(airframe):
    def events(k, rng, cascades):
        for c in cascades:
            if k == 300:
                c.mixer.params = MixerParams(airmode=1)
            if k == 700:
                c.set_failed_rotor(2)
            if k == 1100:
                c.set_failed_rotor(None)
    saturated = []

    def watch(k, rng, cascades):
        events(k, rng, cascades)
        st = cascades[1].status()
        if st is not None and any(st.mixer.sat_pos + st.mixer.sat_neg):
            saturated.append(k)
    assert run_pair(airframe, seed=2, events=watch) > 0.8
    assert len(saturated) > 100   # the desaturation paths were taken, not only the easy one


def test_the_kernel_matches_offboard_attitude_relay_and_bad_inputs(airframe):
    def events(k, rng, cascades):
        q_sp = random_quat(rng, 1.0)
        if k % 97 == 5:
            q_sp = (NAN, 0.0, 0.0, 0.0) if k % 2 else (0.0, 0.0, 0.0, 0.0)
        ov = None
        if 200 <= k < 500:
            ov = AttitudeOverride(q_sp, (NAN, NAN, float(rng.normal(0, 0.5))),
                                  float(rng.uniform(0, 40)))
        elif 500 <= k < 600:
            ov = AttitudeOverride((NAN,) * 4, tuple(rng.normal(0, 1, 3)), 10.0)
        for c in cascades:
            c.override = ov
            if k == 800:
                c.attitude.params = AttitudeControlParams(roll_relay_radps=0.5)
            if k == 900:
                c.attitude.params = AttitudeControlParams(yaw_p=4.0, yaw_weight=0.2)
    assert run_pair(airframe, seed=3, events=events) > 0.5


def test_the_kernel_matches_on_a_rate_loop_gain_change(airframe):
    from autopilot.control import RateControlParams
    gains = CascadeGains(rate=RateControlParams(rollrate_ff=0.3, yawrate_d=0.2,
                                                dgyro_cutoff_hz=0.0))

    def events(k, rng, cascades):
        if k == 600:
            for c in cascades:
                c.rate.params = RateControlParams(rollrate_p=35.0, pitchrate_i=80.0)
    assert run_pair(airframe, seed=4, gains=gains, events=events) > 0.8
