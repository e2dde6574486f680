"""Cheap per-tick Gaussian draws: numpy generates blocks, the hot loop reads Python floats."""
from __future__ import annotations

import math

import numpy as np


class GaussianRows:
    """Rows of ``width`` independent N(0, 1) draws, generated 1024 rows at a time."""

    def __init__(self, rng: np.random.Generator, width: int, rows: int = 1024):
        self._rng = rng
        self._width = width
        self._rows = rows
        self._block: list[list[float]] = []
        self._i = rows

    def row(self) -> list[float]:
        if self._i >= self._rows:
            self._block = self._rng.standard_normal((self._rows, self._width)).tolist()
            self._i = 0
        r = self._block[self._i]
        self._i += 1
        return r


def gauss_markov_step(value: float, sigma: float, tau_s: float, dt_s: float, n: float) -> float:
    """Exact discretisation of a first-order Gauss–Markov process with stationary σ."""
    a = math.exp(-dt_s / tau_s)
    return a * value + sigma * math.sqrt(1.0 - a * a) * n


def uniform_bias(rng: np.random.Generator, bound: float, n: int) -> list[float]:
    return rng.uniform(-bound, bound, n).tolist()
