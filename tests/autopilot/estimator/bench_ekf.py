"""Cost of the EKF's steps on a synthetic hover (not a test; run it directly):

    .venv/bin/python tests/autopilot/estimator/bench_ekf.py

Each figure is the best of several repetitions, in µs per call.
"""
from __future__ import annotations

import copy
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np


def _load_flights():
    # The synthetic flights live in the test conftest (test modules cannot import it).
    path = Path(__file__).with_name("conftest.py")
    spec = importlib.util.spec_from_file_location("estimator_flights", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def best_us(fn, n: int, reps: int = 7, setup=lambda: None) -> float:
    """Best time per call of ``fn(n, state)`` over ``reps`` runs; ``setup()`` (untimed) makes
    the state each run starts from."""
    best = float("inf")
    for _ in range(reps):
        state = setup()
        t0 = time.perf_counter()
        fn(n, state)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def main() -> None:
    from autopilot.estimator import Ekf, GpsSample

    flights = _load_flights()
    fl = flights.make_flight(60.0, seed=3)
    dt = flights.IMU_DT_S
    ekf = Ekf()
    ekf.set_earth_field(flights.EARTH_FIELD_NED_GAUSS)
    flights.run_flight(ekf, fl, stop_tick=2500)  # aligned, GPS aided, converged
    assert ekf.status().converged

    def snapshot():
        e = copy.deepcopy(ekf)
        e._gps_queue.clear(), e._baro_queue.clear(), e._mag_queue.clear()
        return e

    # Prediction: output predictor + delayed EKF strapdown and covariance, nothing to fuse.
    def predict(n, e):
        for s in fl.imu[2500:2500 + n]:
            e.update_imu(s, dt)

    def baro_intake(n, e):
        for s in fl.baro[2500:2500 + n]:
            e.fuse_baro(s)

    # One full 250 Hz tick as the autopilot runs it, output() included.
    def full_tick(n, e):
        for k in range(2500, 2500 + n):
            e.update_imu(fl.imu[k], dt)
            e.fuse_baro(fl.baro[k])
            e.fuse_mag(fl.mag[k])
            g = fl.gps_at_tick.get(k)
            if g is not None:
                e.fuse_gps(g)
            e.output()

    e = snapshot()
    p0, q0, lin0 = e._cov.P.copy(), e._q.copy(), e._lin.copy()

    def fusion(method, item):
        def run(n, _):
            for _ in range(n):
                method(item)
                e._cov.P[...] = p0
                e._q = q0.copy()
                e._lin[:] = lin0
        return run

    from quadsitl.rotation import dcm_from_quat
    field = dcm_from_quat(q0).T @ flights.EARTH_FIELD_NED_GAUSS
    gps = GpsSample(0.0, lin0[3:6] + 0.1, lin0[0:3] + 0.01, 0.63, 0.67, 3, 12)
    restore = fusion(lambda _: None, None)

    rows = [
        ("update_imu: predict (output predictor + EKF)", best_us(predict, 2000, setup=snapshot)),
        ("fuse_baro: intake of one 250 Hz sample (average, queue)",
         best_us(baro_intake, 2000, setup=snapshot)),
        ("baro height fusion (one 20 ms average)",
         best_us(fusion(e._fuse_baro_now, (float(-lin0[5]), 5)), 2000) - best_us(restore, 2000)),
        ("magnetic heading fusion (one 20 ms average)",
         best_us(fusion(e._fuse_mag_now, (field, 5)), 2000) - best_us(restore, 2000)),
        ("GPS fusion (pos + vel, 6 measurements)",
         best_us(fusion(e._fuse_gps_now, gps), 2000) - best_us(restore, 2000)),
        ("output()", best_us(lambda n, _: [ekf.output() for _ in range(n)], 2000)),
        ("status()", best_us(lambda n, _: [ekf.status() for _ in range(n)], 2000)),
        ("full tick: IMU+baro+mag @250 Hz, GPS @10 Hz, output()",
         best_us(full_tick, 2500, 3, setup=snapshot)),
    ]
    for name, us in rows:
        print(f"{name:58s} {us:7.1f} µs")
    tick = rows[-1][1]
    print(f"{'EKF alone runs at':58s} {4000.0 / tick:7.0f} × real time")


if __name__ == "__main__":
    np.seterr(all="raise")
    main()
