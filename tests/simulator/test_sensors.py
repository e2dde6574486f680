"""Sensor models: rest readings, noise statistics, latency, altitude consistency, faults."""
from __future__ import annotations

import math

import numpy as np
import pytest

from quadsitl.airframe import GRAVITY_MPS2
from quadsitl.earth import earth_field_ned_gauss, isa_pressure_pa
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.rotation import dcm_from_quat, quat_from_euler
from simulator.params import SimParamStore
from simulator.sensors.baro import Barometer
from simulator.sensors.gps import GpsReceiver
from simulator.sensors.imu import Imu
from simulator.sensors.mag import Magnetometer

HOME = (47.397742, 8.545594, 488.0)


def rng(seed=1):
    return np.random.default_rng(seed)


def test_accelerometer_at_rest_reads_minus_g_with_the_configured_noise():
    store = SimParamStore()
    store.set("SIM_ACC_BIAS", 0.0)
    store.set("SIM_ACC_RW", 0.0)
    imu = Imu(store, rng())
    samples = np.array([imu.sample([0.0, 0.0, -GRAVITY_MPS2], [0.0, 0.0, 0.0], 0.004)[0]
                        for _ in range(5000)])
    mean, std = samples.mean(axis=0), samples.std(axis=0)
    # Mean within 4σ/√N of truth; σ within 5 % of SIM_ACC_NOISE = 0.03 m/s².
    np.testing.assert_allclose(mean, [0.0, 0.0, -GRAVITY_MPS2], atol=4 * 0.03 / math.sqrt(5000))
    np.testing.assert_allclose(std, 0.03, rtol=0.05)


def test_gyro_turn_on_bias_is_bounded_and_constant_without_random_walk():
    store = SimParamStore()
    store.set("SIM_GYR_RW", 0.0)
    store.set("SIM_GYR_NOISE", 0.0)
    imu = Imu(store, rng(3))
    first = imu.sample([0, 0, -GRAVITY_MPS2], [0.1, -0.2, 0.3], 0.004)[1]
    for _ in range(1000):
        last = imu.sample([0, 0, -GRAVITY_MPS2], [0.1, -0.2, 0.3], 0.004)[1]
    np.testing.assert_allclose(first, last, atol=1e-15)
    bias = np.array(last) - [0.1, -0.2, 0.3]
    assert np.all(np.abs(bias) <= 0.005) and np.any(bias != 0.0)


def test_gyro_bias_random_walk_grows_with_the_square_root_of_time():
    store = SimParamStore()
    store.set("SIM_GYR_BIAS", 0.0)
    store.set("SIM_GYR_NOISE", 0.0)
    store.set("SIM_GYR_RW", 1e-3)
    finals = []
    for seed in range(200):
        imu = Imu(store, rng(seed))
        for _ in range(250):  # 1 s
            g = imu.sample([0, 0, 0], [0, 0, 0], 0.004)[1]
        finals.append(g[0])
    # σ after 1 s = density · √t = 1e-3 rad/s.
    assert np.std(finals) == pytest.approx(1e-3, rel=0.15)


def test_magnetometer_reads_the_earth_field_rotated_into_the_body():
    store = SimParamStore()
    store.set("SIM_MAG_NOISE", 0.0)
    store.set("SIM_MAG_BIAS", 0.0)
    field = earth_field_ned_gauss(*HOME)
    mag = Magnetometer(store, rng(), field)
    level = mag.sample(np.eye(3))
    np.testing.assert_allclose(level, field, atol=1e-12)
    # Yawed 90° right, the field's north component appears on the body's −y (left) axis.
    yawed = mag.sample(dcm_from_quat(quat_from_euler(0.0, 0.0, math.pi / 2)))
    np.testing.assert_allclose(yawed, [field[1], -field[0], field[2]], atol=1e-12)


def test_magnetometer_faults_stop_or_freeze_its_data():
    store = SimParamStore()
    mag = Magnetometer(store, rng(), earth_field_ned_gauss(*HOME))
    before = mag.sample(np.eye(3))
    store.set("SIM_MAG_FAIL", 2)
    rotated = dcm_from_quat(quat_from_euler(0.3, 0.2, 1.0))
    assert mag.sample(rotated) == before
    store.set("SIM_MAG_FAIL", 1)
    assert mag.sample(rotated) is None
    store.set("SIM_MAG_FAIL", 0)
    assert mag.sample(rotated) != before


def test_barometer_pressure_is_isa_at_the_true_altitude():
    store = SimParamStore()
    store.set("SIM_BARO_NOISE", 0.0)
    store.set("SIM_BARO_RW", 0.0)
    baro = Barometer(store, rng())
    pressure, alt, temp_c = baro.sample(1000.0, 0.004)
    assert pressure == pytest.approx(isa_pressure_pa(1000.0), rel=1e-12)
    assert pressure == pytest.approx(89874.6, abs=0.5)
    assert alt == pytest.approx(1000.0, abs=1e-6)
    assert temp_c == pytest.approx(281.65 - 273.15, abs=1e-9)


def test_barometer_drift_fault_adds_the_configured_rate():
    store = SimParamStore()
    store.set("SIM_BARO_NOISE", 0.0)
    store.set("SIM_BARO_RW", 0.0)
    store.set("SIM_BARO_DRIFT", 0.5)
    baro = Barometer(store, rng())
    for _ in range(2500):  # 10 s
        _, alt, _ = baro.sample(500.0, 0.004)
    assert alt == pytest.approx(505.0, abs=1e-6)


def _run_gps(store, seconds, pos_fn, vel=(0.0, 0.0, 0.0), seed=1):
    ltp = LocalTangentPlane(*HOME)
    gps = GpsReceiver(store, rng(seed), ltp)
    fixes = []
    for k in range(int(seconds * 250)):
        t_us = k * 4000
        fix = gps.update(t_us, pos_fn(t_us * 1e-6), vel)
        if fix is not None:
            fixes.append((t_us, fix, ltp.ned_from_geodetic(fix.lat_deg, fix.lon_deg,
                                                           fix.alt_amsl_m)))
    return fixes


def test_gps_delivers_at_its_rate_with_its_latency():
    store = SimParamStore()
    for name in ("SIM_GPS_GM_SIG", "SIM_GPS_NOISE", "SIM_GPS_VNOISE"):
        store.set(name, 0.0)
    speed = 2.0  # m/s north
    fixes = _run_gps(store, 5.0, lambda t: (speed * t, 0.0, -10.0), vel=(speed, 0.0, 0.0))
    times = np.array([t for t, _, _ in fixes]) * 1e-6
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)  # 10 Hz
    assert times[0] == pytest.approx(0.108, abs=0.004)  # 110 ms, on the 4 ms tick grid
    for t, fix, ned in fixes:
        measured_at = round((t * 1e-6 - 0.11) / 0.1) * 0.1
        assert ned[0] == pytest.approx(speed * measured_at, abs=1e-4)
        assert ned[2] == pytest.approx(-10.0, abs=1e-4)
        assert fix.fix_type == 3 and fix.satellites == 12


def test_gps_horizontal_error_has_the_configured_spread():
    store = SimParamStore()
    fixes = _run_gps(store, 600.0, lambda t: (0.0, 0.0, 0.0), seed=7)
    north = np.array([ned[0] for _, _, ned in fixes])
    # Stationary σ = √(0.4² + 0.2²) = 0.447 m; a 600 s record of a τ = 300 s process spreads
    # the estimate, so allow a wide band around it.
    assert 0.2 < north.std() < 0.7
    # The correlated part dominates: consecutive errors are strongly correlated.
    assert np.corrcoef(north[:-1], north[1:])[0, 1] > 0.6


def test_gps_and_barometer_agree_on_altitude():
    store = SimParamStore()
    baro = Barometer(store, rng(2))
    fixes = _run_gps(store, 20.0, lambda t: (0.0, 0.0, -30.0))
    gps_alt = np.mean([fix.alt_amsl_m for _, fix, _ in fixes])
    baro_alt = np.mean([baro.sample(HOME[2] + 30.0, 0.004)[1] for _ in range(5000)])
    assert baro_alt == pytest.approx(HOME[2] + 30.0, abs=0.1)
    assert gps_alt == pytest.approx(baro_alt, abs=2.0)  # within the GPS vertical error


def test_gps_disable_fault_silences_the_receiver_and_recovery_resumes_it():
    store = SimParamStore()
    ltp = LocalTangentPlane(*HOME)
    gps = GpsReceiver(store, rng(), ltp)
    got = []
    for k in range(2500):
        if k == 500:
            store.set("SIM_GPS_DISABLE", 1)
        if k == 1500:
            store.set("SIM_GPS_DISABLE", 0)
        if gps.update(k * 4000, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is not None:
            got.append(k * 0.004)
    got = np.array(got)
    assert not np.any((got > 2.0) & (got < 6.0))
    assert np.sum(got < 2.0) >= 18 and np.sum(got > 6.2) >= 30


def test_each_sensor_stream_is_independent_of_the_others_faults():
    def gyro_trace(mag_fail: int):
        store = SimParamStore()
        store.set("SIM_MAG_FAIL", mag_fail)
        seeds = np.random.SeedSequence(42).spawn(2)
        imu = Imu(store, np.random.default_rng(seeds[0]))
        mag = Magnetometer(store, np.random.default_rng(seeds[1]), (0.2, 0.0, 0.4))
        out = []
        for _ in range(100):
            mag.sample(np.eye(3))
            out.append(imu.sample([0, 0, -9.8], [0, 0, 0], 0.004)[1])
        return out
    assert gyro_trace(0) == gyro_trace(1)
