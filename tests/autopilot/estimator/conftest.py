"""Synthetic flights for the estimator tests: an analytic truth trajectory and sensor samples
drawn with quadsitl's default simulator noise models (seeded).

Sensor models (simulator/params.py defaults):
  IMU 250 Hz: gyro white σ 0.003 rad/s, turn-on bias U(±0.005) rad/s, bias RW 4e-5 rad/s²/√Hz;
              accel white σ 0.03 m/s², turn-on bias U(±0.05) m/s², bias RW 0.006 m/s³/√Hz.
  Mag 250 Hz: white σ 0.003 gauss per axis, Zurich field (0.216, 0.009, 0.424) gauss NED.
  Baro 250 Hz: white σ 0.1 m plus a random-walk drift 0.005 m/√s (SIM_BARO_RW).
  GPS 10 Hz, delivered 0.11 s late stamped with the delivery time: horizontal error first-order
              Gauss–Markov σ 0.4 m τ 60 s (started stationary) + white σ 0.2 m, vertical 1.5×;
              velocity white σ 0.05 m/s; h_acc/v_acc as the simulator reports them.

Truth: still for ``still_s`` (ground alignment), then small smooth random motion (sums of
sinusoids in position and Euler angles) faded in with a quintic smoothstep, so rates and
accelerations are exact derivatives and the IMU is consistent with the trajectory.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from autopilot.estimator import BaroSample, Ekf, GpsSample, ImuSample, MagSample
from quadsitl.rotation import quat_conjugate, quat_from_euler, quat_multiply, rotvec_from_quat

G = 9.80665
EARTH_FIELD_NED_GAUSS = np.array([0.216, 0.009, 0.424])
IMU_DT_S = 0.004
GPS_PERIOD_TICKS = 25          # 10 Hz
GPS_DELAY_S = 0.11


@dataclass
class Flight:
    t_s: np.ndarray                      # IMU tick times
    imu: list
    baro: list
    mag: list
    gps_at_tick: dict                    # tick index → GpsSample delivered at that tick
    pos_ned_m: np.ndarray                # truth at each tick
    vel_ned_mps: np.ndarray
    q_wxyz: np.ndarray
    gyro_bias_radps: np.ndarray          # truth bias at each tick
    accel_bias_mps2: np.ndarray
    gps_pos_error_m: np.ndarray          # GPS fix − truth at its time of validity, per fix
    gps_fix_time_s: np.ndarray           # validity time of each fix
    extras: dict = field(default_factory=dict)


def _smoothstep(t, t0, width):
    """Quintic smoothstep and its first two time derivatives."""
    x = np.clip((t - t0) / width, 0.0, 1.0)
    inside = (t > t0) & (t < t0 + width)
    e = 10 * x**3 - 15 * x**4 + 6 * x**5
    de = np.where(inside, (30 * x**2 - 60 * x**3 + 30 * x**4) / width, 0.0)
    dde = np.where(inside, (60 * x - 180 * x**2 + 120 * x**3) / width**2, 0.0)
    return e, de, dde


def _ramp_integral(t, t0, width):
    """∫ smoothstep dt from t0: the quintic's antiderivative inside the ramp, linear after."""
    x = np.clip((t - t0) / width, 0.0, 1.0)
    inside = width * (2.5 * x**4 - 3 * x**5 + x**6)
    return np.where(t < t0 + width, inside, width * 0.5 + (t - t0 - width))


def _random_sines(rng, t, amp, n_terms, f_lo, f_hi):
    """Sum of sinusoids with value, first and second derivative."""
    s = np.zeros_like(t)
    ds = np.zeros_like(t)
    dds = np.zeros_like(t)
    for _ in range(n_terms):
        a = amp / n_terms * rng.uniform(0.5, 1.5)
        w = 2 * math.pi * rng.uniform(f_lo, f_hi)
        ph = rng.uniform(0, 2 * math.pi)
        s += a * np.sin(w * t + ph)
        ds += a * w * np.cos(w * t + ph)
        dds += -a * w * w * np.sin(w * t + ph)
    return s, ds, dds


def _faded(rng, t, amp, still_s, n_terms=3, f_lo=0.03, f_hi=0.25):
    s, ds, dds = _random_sines(rng, t, amp, n_terms, f_lo, f_hi)
    e, de, dde = _smoothstep(t, still_s, 2.0)
    return e * s, de * s + e * ds, dde * s + 2 * de * ds + e * dds


def _dcm_batch(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    r = np.empty((len(roll), 3, 3))
    r[:, 0, 0] = cp * cy
    r[:, 0, 1] = sr * sp * cy - cr * sy
    r[:, 0, 2] = cr * sp * cy + sr * sy
    r[:, 1, 0] = cp * sy
    r[:, 1, 1] = sr * sp * sy + cr * cy
    r[:, 1, 2] = cr * sp * sy - sr * cy
    r[:, 2, 0] = -sp
    r[:, 2, 1] = sr * cp
    r[:, 2, 2] = cr * cp
    return r


def make_flight(duration_s: float = 60.0, seed: int = 1, *, still_s: float = 3.0,
                pos_amp_m: float = 0.5, att_amp_rad: float = math.radians(3.0),
                yaw0_rad: float = math.radians(30.0), yaw_sweep_rad: float = 0.0,
                yaw_sweep_period_s: float = 20.0, height_m: float = 5.0,
                gps_outliers: dict | None = None, mag_bias_gauss=(0.0, 0.0, 0.0),
                noise: float = 1.0, biases: float = 1.0, gyro_bias0=None, accel_bias0=None,
                circle_radius_m: float = 0.0, circle_period_s: float = 12.0,
                gps_delay_s: float = GPS_DELAY_S) -> Flight:
    """``gps_outliers`` maps a GPS fix number to an NED offset added to that fix; ``noise`` and
    ``biases`` scale every white-noise and every bias/drift term (0 gives perfect sensors);
    ``gyro_bias0``/``accel_bias0`` fix the turn-on biases instead of drawing them;
    ``circle_radius_m`` adds a horizontal circle (fast flight, for latency effects)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s / IMU_DT_S))
    t = np.arange(1, n + 1) * IMU_DT_S

    pos = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    acc = np.zeros((n, 3))
    for i in range(3):
        amp = pos_amp_m * (0.5 if i == 2 else 1.0)
        pos[:, i], vel[:, i], acc[:, i] = _faded(rng, t, amp, still_s)
    pos[:, 2] -= height_m
    if circle_radius_m:
        # The angular rate ramps in with a smoothstep, so speed (not radius) fades in.
        e, de, _ = _smoothstep(t, still_s, 3.0)
        w = 2 * math.pi / circle_period_s
        phase = w * _ramp_integral(t, still_s, 3.0)
        dphase = w * e
        ddphase = w * de
        r = circle_radius_m
        pos[:, 0] += r * (np.cos(phase) - 1.0)
        pos[:, 1] += r * np.sin(phase)
        vel[:, 0] += -r * np.sin(phase) * dphase
        vel[:, 1] += r * np.cos(phase) * dphase
        acc[:, 0] += -r * (np.cos(phase) * dphase ** 2 + np.sin(phase) * ddphase)
        acc[:, 1] += r * (-np.sin(phase) * dphase ** 2 + np.cos(phase) * ddphase)

    roll, droll, _ = _faded(rng, t, att_amp_rad, still_s, f_hi=0.4)
    pitch, dpitch, _ = _faded(rng, t, att_amp_rad, still_s, f_hi=0.4)
    yaw, dyaw, _ = _faded(rng, t, att_amp_rad, still_s, f_hi=0.2)
    yaw = yaw + yaw0_rad
    if yaw_sweep_rad:
        e, de, _ = _smoothstep(t, still_s, 2.0)
        w = 2 * math.pi / yaw_sweep_period_s
        yaw = yaw + e * yaw_sweep_rad * np.sin(w * (t - still_s))
        dyaw = dyaw + de * yaw_sweep_rad * np.sin(w * (t - still_s)) \
            + e * yaw_sweep_rad * w * np.cos(w * (t - still_s))
    # Body rates from 3-2-1 Euler rates.
    rates = np.stack([
        droll - dyaw * np.sin(pitch),
        dpitch * np.cos(roll) + dyaw * np.sin(roll) * np.cos(pitch),
        -dpitch * np.sin(roll) + dyaw * np.cos(roll) * np.cos(pitch),
    ], axis=1)
    dcm = _dcm_batch(roll, pitch, yaw)
    q = np.array([quat_from_euler(r, p, y) for r, p, y in zip(roll, pitch, yaw)])

    # Specific force: what the accelerometer measures, R ᵀ (a − g).
    force_frd = np.einsum("nji,nj->ni", dcm, acc - np.array([0.0, 0.0, G]))
    field_frd = np.einsum("nji,j->ni", dcm, EARTH_FIELD_NED_GAUSS) + np.asarray(mag_bias_gauss)

    sq = math.sqrt(IMU_DT_S)
    nz, bs = noise, biases
    gb0 = rng.uniform(-0.005, 0.005, 3) if gyro_bias0 is None else np.asarray(gyro_bias0)
    ab0 = rng.uniform(-0.05, 0.05, 3) if accel_bias0 is None else np.asarray(accel_bias0)
    gyro_bias = bs * (gb0 + np.cumsum(4e-5 * sq * rng.standard_normal((n, 3)), axis=0))
    accel_bias = bs * (ab0 + np.cumsum(0.006 * sq * rng.standard_normal((n, 3)), axis=0))
    gyro = rates + gyro_bias + nz * 0.003 * rng.standard_normal((n, 3))
    accel = force_frd + accel_bias + nz * 0.03 * rng.standard_normal((n, 3))
    mag = field_frd + nz * 0.003 * rng.standard_normal((n, 3))
    baro_walk = bs * np.cumsum(0.005 * sq * rng.standard_normal(n))
    baro = -pos[:, 2] + baro_walk + nz * 0.1 * rng.standard_normal(n)

    # GPS: measured at every 25th tick, delivered at the first tick ≥ 0.11 s later.
    gm_sigma, gm_tau, white, vf = 0.4 * bs, 60.0, 0.2 * nz, 1.5
    sig = np.array([gm_sigma, gm_sigma, gm_sigma * vf])
    gm = sig * rng.standard_normal(3)
    a = math.exp(-GPS_PERIOD_TICKS * IMU_DT_S / gm_tau)
    h_acc = math.hypot(0.4, 0.2) * math.sqrt(2.0)   # reported as the simulator does
    v_acc = math.hypot(0.4, 0.2) * vf
    delay_ticks = math.ceil(gps_delay_s / IMU_DT_S - 1e-9)
    gps_at_tick, errors, fix_times = {}, [], []
    outliers = gps_outliers or {}
    for fix_no, k in enumerate(range(GPS_PERIOD_TICKS - 1, n, GPS_PERIOD_TICKS)):
        if fix_no:
            gm = a * gm + sig * math.sqrt(1 - a * a) * rng.standard_normal(3)
        err = gm + white * np.array([1.0, 1.0, vf]) * rng.standard_normal(3)
        err = err + np.asarray(outliers.get(fix_no, (0.0, 0.0, 0.0)))
        v_err = nz * 0.05 * rng.standard_normal(3)
        k_del = k + delay_ticks
        if k_del >= n:
            break
        gps_at_tick[k_del] = GpsSample(t[k_del], pos[k] + err, vel[k] + v_err, h_acc, v_acc, 3, 12)
        errors.append(err)
        fix_times.append(t[k])

    imu = [ImuSample(t[k], accel[k], gyro[k]) for k in range(n)]
    baro_s = [BaroSample(t[k], baro[k]) for k in range(n)]
    mag_s = [MagSample(t[k], mag[k]) for k in range(n)]
    return Flight(t, imu, baro_s, mag_s, gps_at_tick, pos, vel, q, gyro_bias, accel_bias,
                  np.array(errors), np.array(fix_times))


@dataclass
class Trace:
    """EKF output at every tick of a flight (NaN before alignment)."""
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    q_wxyz: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray


def run_flight(ekf: Ekf, flight: Flight, start_tick: int = 0, stop_tick: int | None = None,
               corrupt=None) -> Trace:
    """Feed the flight to the EKF tick by tick (IMU, baro, mag, then any GPS delivered).
    ``corrupt(k, kind, sample)`` may replace a sample (fault injection)."""
    n = len(flight.t_s) if stop_tick is None else stop_tick
    m = n - start_tick
    trace = Trace(*(np.full((m, w), np.nan) for w in (3, 3, 4, 3, 3)))
    for j, k in enumerate(range(start_tick, n)):
        imu, baro, mag, gps = flight.imu[k], flight.baro[k], flight.mag[k], \
            flight.gps_at_tick.get(k)
        if corrupt is not None:
            imu, baro, mag = (corrupt(k, "imu", imu), corrupt(k, "baro", baro),
                              corrupt(k, "mag", mag))
            gps = corrupt(k, "gps", gps) if gps is not None else None
        ekf.update_imu(imu, IMU_DT_S)
        ekf.fuse_baro(baro)
        ekf.fuse_mag(mag)
        if gps is not None:
            ekf.fuse_gps(gps)
        out = ekf.output()
        if out.flags.aligned:
            trace.pos_ned_m[j] = out.pos_ned_m
            trace.vel_ned_mps[j] = out.vel_ned_mps
            trace.q_wxyz[j] = out.q_wxyz
            trace.gyro_bias_radps[j] = out.gyro_bias_frd_radps
            trace.accel_bias_mps2[j] = out.accel_bias_frd_mps2
    return trace


def attitude_error_rad(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Angle of the rotation between estimated and true attitude, per row."""
    out = np.full(len(q_est), np.nan)
    for i, (a, b) in enumerate(zip(q_est, q_true)):
        if np.isfinite(a).all():
            out[i] = np.linalg.norm(rotvec_from_quat(quat_multiply(quat_conjugate(a), b)))
    return out


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(np.asarray(x) ** 2)))


@pytest.fixture(scope="session")
def hover_flight() -> Flight:
    """The 60 s hover shared by the accuracy tests (generated once)."""
    return make_flight(60.0, seed=7)


@pytest.fixture(scope="session")
def hover_run(hover_flight):
    ekf = Ekf()
    ekf.set_earth_field(EARTH_FIELD_NED_GAUSS)
    trace = run_flight(ekf, hover_flight)
    return ekf, trace


@pytest.fixture
def flight_tools():
    """The helpers above, for test modules (which cannot import conftest)."""
    class Tools:
        pass
    tools = Tools()
    for name, obj in (("make_flight", make_flight), ("run_flight", run_flight),
                      ("attitude_error_rad", attitude_error_rad), ("rms", rms),
                      ("EARTH_FIELD_NED_GAUSS", EARTH_FIELD_NED_GAUSS), ("IMU_DT_S", IMU_DT_S),
                      ("G", G)):
        setattr(tools, name, obj)
    return tools
