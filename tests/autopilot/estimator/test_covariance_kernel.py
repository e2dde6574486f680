"""The compiled covariance prediction against numpy's, step by step, and the filter with it."""
from __future__ import annotations

import numpy as np
import pytest

from autopilot.estimator.covariance import ErrorCovariance
from autopilot.estimator.fastquat import dcm_rows, normalized
from autopilot.estimator.state import N_ERR
from quadsitl.compiled_kernel import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler: no kernel to test")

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
