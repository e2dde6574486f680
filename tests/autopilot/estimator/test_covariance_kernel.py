"""The compiled covariance prediction and scalar Kalman update against numpy's, step by step."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.estimator.covariance import ErrorCovariance
from autopilot.estimator.fastquat import dcm_rows, normalized
from autopilot.estimator.state import N_ERR
from tests.compiler_gate import require_c_compiler


@pytest.fixture(autouse=True)
def _c_compiler():
    """No compiler: skip on a developer's machine, fail under CI (compiler_gate.py)."""
    require_c_compiler()


SIGMAS = (0.015, 0.35, 1e-3, 3e-3, 1e-3)


def test_the_compiled_prediction_gives_numpys_covariance_over_a_long_random_run():
    rng = np.random.default_rng(7)
    numpy_cov, c_cov = ErrorCovariance(*SIGMAS), ErrorCovariance(*SIGMAS, compiled=True)
    assert c_cov.compiled and not numpy_cov.compiled
    a = rng.normal(size=(N_ERR, N_ERR))
    start = a @ a.T + np.eye(N_ERR)
    for cov in (numpy_cov, c_cov):
        cov.P[...] = start
    for k in range(500):
        dcm = dcm_rows(normalized(rng.normal(size=4)))
        force = tuple(rng.normal(0.0, 5.0, 3))
        dt = float(rng.choice([0.004, 0.008, 0.012]))
        for cov in (numpy_cov, c_cov):
            cov.predict(dcm, force, dt)
        if k % 50 == 0:   # a fusion between (P less than exactly symmetric after it)
            h = rng.normal(size=N_ERR)
            for cov in (numpy_cov, c_cov):
                cov.fuse_scalar(h, 0.1, 1.0, 1e6)
        scale = np.abs(numpy_cov.P).max()
        assert np.abs(c_cov.P - numpy_cov.P).max() <= 1e-12 * scale, k
    assert np.array_equal(c_cov.P, c_cov.P.T)            # symmetric as it comes out
    assert not np.array_equal(c_cov.P, start)


def test_the_compiled_scalar_update_gives_numpys_ratio_correction_and_covariance():
    rng = np.random.default_rng(8)
    numpy_cov, c_cov = ErrorCovariance(*SIGMAS), ErrorCovariance(*SIGMAS, compiled=True)
    a = rng.normal(size=(N_ERR, N_ERR))
    for cov in (numpy_cov, c_cov):
        cov.P[...] = a @ a.T + np.eye(N_ERR)
    accepted = rejected = 0
    for k in range(300):
        h = np.zeros(N_ERR)
        h[rng.choice(N_ERR, size=int(rng.integers(1, 4)), replace=False)] = rng.normal(size=1)
        innov, r_var, gate = float(rng.normal(0, 3)), float(rng.uniform(0.01, 2)), 3.0
        (r1, dx1), (r2, dx2) = (cov.fuse_scalar(h, innov, r_var, gate)
                                for cov in (numpy_cov, c_cov))
        assert r2 == pytest.approx(r1, rel=1e-12)
        assert (dx1 is None) == (dx2 is None)
        if dx1 is None:
            rejected += 1
        else:
            accepted += 1
            assert np.abs(dx2 - dx1).max() <= 1e-12 * np.abs(dx1).max()
        scale = np.abs(numpy_cov.P).max()
        assert np.abs(c_cov.P - numpy_cov.P).max() <= 1e-11 * scale, k
    assert accepted > 50 and rejected > 20      # both outcomes, P kept on a rejection
    assert c_cov.fuse_scalar(np.zeros(N_ERR), 1.0, -1.0, 3.0) == (math.inf, None)   # S ≤ 0
