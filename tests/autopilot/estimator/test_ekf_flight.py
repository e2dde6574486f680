"""The EKF against synthetic flights with the simulator's noise models (see conftest.py):
accuracy, convergence, bias estimation, gating, invalid data, GPS latency, aiding loss."""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from autopilot.estimator import BaroSample, Ekf, EkfParams, GpsSample, ImuSample, MagSample
from quadsitl.rotation import euler_from_quat, quat_from_euler, quat_multiply

NAN = float("nan")


def new_ekf(tools, **params) -> Ekf:
    ekf = Ekf(EkfParams(**params))
    ekf.set_earth_field(tools.EARTH_FIELD_NED_GAUSS)
    return ekf


def horizontal_error_m(trace, flight, mask=slice(None)):
    err = trace.pos_ned_m[mask] - flight.pos_ned_m[mask]
    return np.hypot(err[:, 0], err[:, 1])


# ---------------------------------------------------------------- accuracy in hover

def test_hover_position_beats_gps_and_attitude_stays_within_a_degree(hover_flight, hover_run,
                                                                     flight_tools):
    ekf, trace = hover_run
    tools, fl = flight_tools, hover_flight
    aligned = np.isfinite(trace.pos_ned_m[:, 0])
    assert aligned[int(1.1 / tools.IMU_DT_S)], "ground alignment takes EKF2-style ~1 s"

    ekf_h = tools.rms(horizontal_error_m(trace, fl, aligned))
    gps_h = tools.rms(np.hypot(fl.gps_pos_error_m[:, 0], fl.gps_pos_error_m[:, 1]))
    ekf_v = tools.rms(trace.pos_ned_m[aligned, 2] - fl.pos_ned_m[aligned, 2])
    att = tools.attitude_error_rad(trace.q_wxyz[aligned], fl.q_wxyz[aligned])
    print(f"\nhover 60 s: horizontal RMS EKF {ekf_h:.3f} m vs GPS {gps_h:.3f} m, "
          f"vertical RMS {ekf_v:.3f} m, attitude RMS {math.degrees(tools.rms(att)):.3f}°")
    assert ekf_h < gps_h
    assert ekf_v < 0.3
    assert math.degrees(tools.rms(att)) < 1.0
    assert tools.rms(trace.vel_ned_mps[aligned] - fl.vel_ned_mps[aligned]) < 0.05

    st = ekf.status()
    assert st.converged and st.gps_aided and ekf.output().flags.converged
    c = st.counters
    assert c.gps_resets == 1  # the first fix, and never again
    assert c.gps_pos_rejected == c.gps_vel_rejected == c.baro_rejected == 0
    assert c.imu_invalid == c.gps_invalid == c.baro_invalid == c.mag_invalid == 0
    assert c.gps_fused > 580 and c.baro_fused > 2900 and c.mag_fused > 2900
    assert all(0.0 <= r < 1.0 for r in dataclasses.astuple(st.test_ratios))


def test_reported_uncertainty_is_consistent_with_the_errors(hover_flight, hover_run,
                                                            flight_tools):
    """The horizon covariance must neither hide the real error nor be uselessly large."""
    ekf, trace = hover_run
    out = ekf.output()
    vel_err = np.abs(trace.vel_ned_mps[-1] - hover_flight.vel_ned_mps[-1])
    assert np.all(vel_err < 4.0 * out.vel_std_ned_mps)
    assert np.all(out.att_std_ned_rad < math.radians(2.0))
    assert np.all(out.pos_std_ned_m < 1.0)
    assert out.gyro_bias_std_frd_radps.max() < 1e-3


# ---------------------------------------------------------------- convergence from 30°

@pytest.mark.parametrize("error_rpy_deg", [(30.0, 0.0, 0.0), (0.0, -30.0, 0.0), (0.0, 0.0, 30.0),
                                           (21.2, 21.2, 0.0)],
                         ids=["roll", "pitch", "yaw", "roll_and_pitch"])
def test_converges_from_a_30_degree_attitude_error_within_10_seconds(error_rpy_deg, flight_tools):
    tools = flight_tools
    fl = tools.make_flight(10.0, seed=4, still_s=0.5)
    q_err = quat_from_euler(*np.radians(error_rpy_deg))
    ekf = new_ekf(tools)
    ekf.reset(q_wxyz=quat_multiply(fl.q_wxyz[0], q_err), pos_ned_m=fl.pos_ned_m[0],
              vel_ned_mps=fl.vel_ned_mps[0], att_std_rad=math.radians(35.0))
    trace = tools.run_flight(ekf, fl, start_tick=1)
    err_deg = np.degrees(tools.attitude_error_rad(trace.q_wxyz, fl.q_wxyz[1:]))
    assert err_deg[0] == pytest.approx(30.0, abs=1.0)
    above = np.flatnonzero(err_deg >= 2.0)
    settled_s = fl.t_s[1:][above[-1]] if len(above) else 0.0
    print(f"\n30° {error_rpy_deg}: below 2° for good after {settled_s:.2f} s")
    assert settled_s < 10.0 - 2.0  # below 2° at the latest 8 s in, and stays there
    assert ekf.status().attitude_converged


def test_persistently_rejected_heading_resets_yaw_to_the_magnetometer(flight_tools):
    """Yaw 90° off but *claimed* accurate: every heading fails the gate, so after
    QS_EKF_HDG_RST_T the yaw is reset to the magnetometer rather than left wrong for ever."""
    tools = flight_tools
    fl = tools.make_flight(10.0, seed=5, still_s=0.5)
    ekf = new_ekf(tools)
    ekf.reset(q_wxyz=quat_multiply(quat_from_euler(0.0, 0.0, math.radians(90.0)), fl.q_wxyz[0]),
              pos_ned_m=fl.pos_ned_m[0], vel_ned_mps=fl.vel_ned_mps[0],
              att_std_rad=math.radians(1.0))
    trace = tools.run_flight(ekf, fl, start_tick=1)
    c = ekf.status().counters
    assert c.yaw_resets == 1 and c.mag_rejected > 200
    err_deg = np.degrees(tools.attitude_error_rad(trace.q_wxyz, fl.q_wxyz[1:]))
    t = fl.t_s[1:]
    assert err_deg[t < 5.0].min() > 60.0             # wrong until the 5 s timeout …
    # … a few degrees right after the reset: the heading was levelled with a tilt that went
    # wrong meanwhile (tan I ≈ 2 × its error) …
    assert err_deg[(t > 5.6) & (t < 6.0)].max() < 15.0
    # … and small again once tilt and biases, learnt while yaw was wrong, are relearnt.
    assert err_deg[-250:].max() < 3.5


# ---------------------------------------------------------------- bias estimation

def test_turn_on_biases_are_estimated(flight_tools):
    """Known turn-on biases (plus the random walk); yawing ±90° makes the horizontal
    accelerometer bias separable from tilt, which hover alone cannot do."""
    tools = flight_tools
    gb0, ab0 = (0.005, -0.004, 0.003), (0.05, -0.04, 0.05)
    fl = tools.make_flight(40.0, seed=1, gyro_bias0=gb0, accel_bias0=ab0,
                           yaw_sweep_rad=math.radians(90.0), yaw_sweep_period_s=20.0)
    ekf = new_ekf(tools)
    trace = tools.run_flight(ekf, fl)
    last = slice(-250, None)  # the last second
    gyro_err = np.abs(trace.gyro_bias_radps[last] - fl.gyro_bias_radps[last]).mean(axis=0)
    accel_err = np.abs(trace.accel_bias_mps2[last] - fl.accel_bias_mps2[last]).mean(axis=0)
    print(f"\nbias error after 40 s: gyro {gyro_err * 1e3} mrad/s, accel {accel_err} m/s²")
    # Started at zero, i.e. wrong by the whole turn-on bias.
    assert np.all(gyro_err < 0.15 * np.abs(gb0))
    assert np.all(accel_err < 0.4 * np.abs(ab0))
    assert np.all(gyro_err < 5e-4) and np.all(accel_err < 0.02)


# ---------------------------------------------------------------- gating and invalid data

def test_gps_outlier_is_rejected_counted_and_harmless(flight_tools):
    tools = flight_tools
    clean = tools.make_flight(20.0, seed=2)
    jumped = tools.make_flight(20.0, seed=2, gps_outliers={100: (50.0, -20.0, 0.0)})
    ekf_clean, ekf_jump = new_ekf(tools), new_ekf(tools)
    tr_clean = tools.run_flight(ekf_clean, clean)
    tr_jump = tools.run_flight(ekf_jump, jumped)
    c = ekf_jump.status().counters
    assert c.gps_pos_rejected == 1 and ekf_clean.status().counters.gps_pos_rejected == 0
    assert c.gps_resets == 1
    # Velocity and height of that fix were fine and fused; the position was not, so the
    # trajectory barely differs from the clean run.
    diff = np.abs(tr_jump.pos_ned_m - tr_clean.pos_ned_m)
    assert np.nanmax(diff) < 0.05
    assert ekf_jump.status().test_ratios.gps_pos_h < 1.0


def test_persistent_gps_jump_is_accepted_by_a_reset_after_the_timeout(flight_tools):
    """A receiver that jumps 50 m and stays there: rejected until EKF2_NOAID_TOUT (5 s), then
    the filter trusts GPS again by resetting to it, instead of dead-reckoning for ever."""
    tools = flight_tools
    offset = np.array([50.0, 0.0, 0.0])
    fl = tools.make_flight(20.0, seed=2, gps_outliers={k: offset for k in range(60, 400)})
    ekf = new_ekf(tools)
    trace = tools.run_flight(ekf, fl)
    c = ekf.status().counters
    assert c.gps_resets == 2
    assert 45 <= c.gps_pos_rejected <= 52   # ≈ 5 s of 10 Hz fixes
    k_reject = int(8.0 / tools.IMU_DT_S)    # fixes from 6.1 s are off; reset at ≈ 11.2 s
    assert abs(trace.pos_ned_m[k_reject, 0] - fl.pos_ned_m[k_reject, 0]) < 1.0
    assert abs(trace.pos_ned_m[-1, 0] - (fl.pos_ned_m[-1, 0] + 50.0)) < 1.5
    assert ekf.status().gps_aided


def test_non_finite_samples_are_rejected_without_corrupting_the_state(flight_tools):
    tools = flight_tools
    fl = tools.make_flight(20.0, seed=3)
    ekf_clean = new_ekf(tools)
    tr_clean = tools.run_flight(ekf_clean, fl)

    bad_ticks = set(range(1000, 5000, 97))   # ~40 of each kind, all after alignment

    def corrupt(k, kind, s):
        if k not in bad_ticks:
            return s
        if kind == "gps" and k % 2:
            return dataclasses.replace(s, satellites=NAN)
        if kind == "imu":
            return ImuSample(s.time_s, [NAN, 0.0, -9.8], s.gyro_frd_radps)
        if kind == "baro":
            return BaroSample(s.time_s, float("inf"))
        if kind == "mag":
            return MagSample(s.time_s, [0.2, NAN, 0.4])
        return GpsSample(s.time_s, s.pos_ned_m, [NAN, NAN, NAN], s.h_acc_m, s.v_acc_m, 3, 12)

    gps_bad = sum(1 for k in fl.gps_at_tick if k in bad_ticks)
    ekf = new_ekf(tools)
    trace = tools.run_flight(ekf, fl, corrupt=corrupt)
    c = ekf.status().counters
    assert c.imu_invalid == c.baro_invalid == c.mag_invalid == len(bad_ticks)
    assert c.gps_invalid == gps_bad
    st = ekf.status()
    assert np.isfinite(st.covariance_diag).all() and st.converged
    out = ekf.output()
    for v in (out.pos_ned_m, out.vel_ned_mps, out.q_wxyz, out.gyro_bias_frd_radps):
        assert np.isfinite(v).all()
    # Losing 1 % of the samples costs next to nothing.
    assert np.nanmax(horizontal_error_m(trace, fl)) < np.nanmax(horizontal_error_m(tr_clean,
                                                                                    fl)) + 0.1


def test_bad_time_steps_and_impossible_readings_are_rejected(flight_tools):
    ekf = new_ekf(flight_tools)
    ekf.reset(q_wxyz=[1.0, 0.0, 0.0, 0.0])
    still = ([0.0, 0.0, -9.80665], [0.0, 0.0, 0.0])
    ekf.update_imu(ImuSample(1.0, *still), 0.004)
    ekf.update_imu(ImuSample(1.0, *still), 0.004)     # time did not advance
    ekf.update_imu(ImuSample(0.9, *still), 0.004)     # time went backwards
    ekf.update_imu(ImuSample(1.004, *still), 0.0)     # zero step
    ekf.update_imu(ImuSample(1.008, *still), 5.0)     # absurd step
    ekf.update_imu(ImuSample(1.012, *still), NAN)
    ekf.update_imu(ImuSample(1.016, [0.0, 0.0, -9.8], [1e6, 0.0, 0.0]), 0.004)  # out of range
    assert ekf.status().counters.imu_invalid == 6
    assert ekf.output().time_s == 1.0


def test_poor_gps_fix_is_not_used(flight_tools):
    tools = flight_tools
    fl = tools.make_flight(5.0, seed=2)
    fl.gps_at_tick = {k: dataclasses.replace(g, fix_type=2) for k, g in fl.gps_at_tick.items()}
    ekf = new_ekf(tools)
    tools.run_flight(ekf, fl)
    st = ekf.status()
    assert st.counters.gps_fused == 0 and st.counters.gps_quality_rejected > 30
    assert not st.gps_aided and not st.converged and st.aligned


# ---------------------------------------------------------------- GPS latency

def test_delayed_fusion_horizon_removes_the_gps_latency_error(flight_tools):
    """Circling at 5 m/s, a 0.11 s-old fix is 0.55 m behind. Fused at its time of validity it
    is right; fused as if current (EKF2_GPS_DELAY = 0) it drags position, velocity and tilt."""
    tools = flight_tools
    fl = tools.make_flight(30.0, seed=1, circle_radius_m=10.0, circle_period_s=12.0)
    moving = fl.t_s > 6.0
    results = {}
    for delay_ms in (110.0, 0.0):
        ekf = new_ekf(tools, gps_delay_ms=delay_ms)
        trace = tools.run_flight(ekf, fl)
        results[delay_ms] = (
            tools.rms(horizontal_error_m(trace, fl, moving)),
            tools.rms(trace.vel_ned_mps[moving] - fl.vel_ned_mps[moving]),
            math.degrees(tools.rms(tools.attitude_error_rad(trace.q_wxyz[moving],
                                                            fl.q_wxyz[moving]))))
    print(f"\ncircle at 5 m/s (pos m, vel m/s, att °): delay-aware {results[110.0]}, "
          f"latency ignored {results[0.0]}")
    right, wrong = results[110.0], results[0.0]
    gps_h = tools.rms(np.hypot(fl.gps_pos_error_m[:, 0], fl.gps_pos_error_m[:, 1]))
    assert right[0] < gps_h and right[0] < 0.7 * wrong[0]
    assert right[1] < 0.05 and right[1] < 0.3 * wrong[1]
    assert right[2] < 1.0 and right[2] < 0.3 * wrong[2]


def test_a_long_gps_delay_is_handled_by_a_longer_horizon(flight_tools):
    """A 0.3 s receiver latency (PX4's EKF2_GPS_DELAY maximum): the IMU and output histories
    outgrow their initial size and the filter is as good as with the usual delay."""
    tools = flight_tools
    fl = tools.make_flight(20.0, seed=1, circle_radius_m=10.0, gps_delay_s=0.3)
    ekf = new_ekf(tools, gps_delay_ms=300.0)
    trace = tools.run_flight(ekf, fl)
    moving = fl.t_s > 6.0
    t_ekf, _, _ = ekf.ekf_state()
    assert fl.t_s[-1] - t_ekf == pytest.approx(0.3, abs=tools.IMU_DT_S)
    gps_h = tools.rms(np.hypot(fl.gps_pos_error_m[:, 0], fl.gps_pos_error_m[:, 1]))
    assert tools.rms(horizontal_error_m(trace, fl, moving)) < gps_h
    assert tools.rms(trace.vel_ned_mps[moving] - fl.vel_ned_mps[moving]) < 0.05
    # Only the fixes measured before alignment (at 1 s) but delivered after it are too old.
    assert ekf.status().counters.late == 3


def test_without_sensor_delays_the_ekf_runs_at_the_newest_sample(flight_tools):
    """Zero delays and one IMU sample per filter step: no horizon, measurements fused as they
    arrive, output = EKF state (with PX4's 10 ms steps the filter would end up to two samples
    short of the newest)."""
    tools = flight_tools
    fl = tools.make_flight(20.0, seed=1, circle_radius_m=10.0, gps_delay_s=0.0)
    ekf = new_ekf(tools, gps_delay_ms=0.0, predict_us=round(tools.IMU_DT_S * 1e6))
    trace = tools.run_flight(ekf, fl)
    t_ekf, q_ekf, lin = ekf.ekf_state()
    out = ekf.output()
    assert t_ekf == out.time_s
    np.testing.assert_array_equal(out.pos_ned_m, lin[3:6])
    np.testing.assert_array_equal(out.q_wxyz, q_ekf)
    moving = fl.t_s > 6.0
    gps_h = tools.rms(np.hypot(fl.gps_pos_error_m[:, 0], fl.gps_pos_error_m[:, 1]))
    assert tools.rms(horizontal_error_m(trace, fl, moving)) < gps_h
    assert tools.rms(trace.vel_ned_mps[moving] - fl.vel_ned_mps[moving]) < 0.05


def test_parameter_changes_apply_without_losing_the_state(flight_tools):
    tools = flight_tools
    fl = tools.make_flight(12.0, seed=2)
    ekf = new_ekf(tools)
    tools.run_flight(ekf, fl, stop_tick=1500)
    before = ekf.output()
    assert ekf.status().counters.gps_vel_rejected == 0
    ekf.set_params(dataclasses.replace(ekf.params, gps_vel_gate=1.0, gps_vel_noise_mps=0.01))
    after = ekf.output()
    np.testing.assert_array_equal(before.covariance_diag, after.covariance_diag)
    np.testing.assert_array_equal(before.pos_ned_m, after.pos_ned_m)
    tools.run_flight(ekf, fl, start_tick=1500)
    assert ekf.status().counters.gps_vel_rejected > 10   # the 1σ gate on a 10× too small noise


# ---------------------------------------------------------------- aiding loss

def test_gps_loss_drops_the_aided_flag_and_the_return_resets(flight_tools):
    tools = flight_tools
    fl = tools.make_flight(25.0, seed=6)
    outage = (8.0, 16.0)
    fl.gps_at_tick = {k: g for k, g in fl.gps_at_tick.items()
                      if not outage[0] <= g.time_s < outage[1]}
    ekf = new_ekf(tools)
    aided = []
    for k0 in range(0, len(fl.t_s), 250):
        tools.run_flight(ekf, fl, start_tick=k0, stop_tick=min(k0 + 250, len(fl.t_s)))
        aided.append((fl.t_s[min(k0 + 249, len(fl.t_s) - 1)], ekf.status().gps_aided,
                      ekf.status().converged))
    by_time = {round(t): (a, c) for t, a, c in aided}
    assert by_time[7] == (True, True)
    assert by_time[12][0]                     # within EKF2_NOAID_TOUT: still aided
    assert by_time[14] == (False, False)      # beyond it: dead reckoning, not converged
    assert by_time[24][0] and ekf.status().counters.gps_resets == 2
    err = ekf.output().pos_ned_m - fl.pos_ned_m[-1]
    assert math.hypot(err[0], err[1]) < 1.5
    # Attitude stayed usable through the outage thanks to the fake position hold.
    r, p, _ = euler_from_quat(ekf.output().q_wxyz)
    r_t, p_t, _ = euler_from_quat(fl.q_wxyz[-1])
    assert abs(r - r_t) < math.radians(2.0) and abs(p - p_t) < math.radians(2.0)


# ---------------------------------------------------------------- cost

# The yardstick of the cost test: a step of a bare Python loop in a function, 15 ns on this
# project's fast host (best of five runs of 200,000), where the budget is 100 µs: so about
# 6,700 steps on any host, a slower one or one with a busy core slowing both alike.
FAST_HOST_LOOP_STEP_S, BUDGET_S = 15e-9, 100e-6


def _loop_step_s(steps: int = 200_000) -> float:
    t0 = time.thread_time()
    for _ in range(steps):
        pass
    return (time.thread_time() - t0) / steps


def test_prediction_step_is_cheap_enough_for_20x_real_time(hover_flight, flight_tools):
    """update_imu (output predictor + delayed EKF prediction) must stay well below 100 µs on
    the fast host: measured in steps of a bare Python loop timed alongside (best of five
    each), not in microseconds of whatever host runs the test, and both in this thread's
    CPU time, which a busy core beside does not stretch as it does wall time."""
    fl = hover_flight
    ekf = new_ekf(flight_tools)
    flight_tools.run_flight(ekf, fl, stop_tick=2500)
    samples = fl.imu[2500:7500]
    best, step = math.inf, math.inf
    for rep in range(5):
        step = min(step, _loop_step_s())
        chunk = samples[rep * 1000:(rep + 1) * 1000]
        t0 = time.thread_time()
        for s in chunk:
            ekf.update_imu(s, flight_tools.IMU_DT_S)
        best = min(best, (time.thread_time() - t0) / len(chunk))
    steps = best / step
    print(f"\nupdate_imu without fusion: {best * 1e6:.1f} µs = {steps:.0f} loop steps of "
          f"{step * 1e9:.1f} ns (budget {BUDGET_S / FAST_HOST_LOOP_STEP_S:.0f})")
    assert steps < BUDGET_S / FAST_HOST_LOOP_STEP_S, (best, step)
