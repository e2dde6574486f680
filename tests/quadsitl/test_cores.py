"""quadsitl.cores: lockstep pairs share a core only when they outnumber the cores."""
from __future__ import annotations

import os

from quadsitl import cores


def _on_cpus(monkeypatch, cpus):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(cpus))


def test_vehicles_whose_processes_fit_the_cores_are_not_pinned(monkeypatch):
    _on_cpus(monkeypatch, range(8))
    assert cores.fleet_cores(1) == [None]
    assert cores.fleet_cores(4) == [None] * 4


def test_more_processes_than_cores_puts_each_pair_on_one_core_in_turn(monkeypatch):
    _on_cpus(monkeypatch, [3, 1])         # the CPUs this process may use, not 0..n-1
    assert cores.fleet_cores(2) == [1, 3]
    assert cores.fleet_cores(5) == [1, 3, 1, 3, 1]


def test_a_single_vehicle_is_never_pinned_even_on_one_core(monkeypatch):
    _on_cpus(monkeypatch, [0])
    assert cores.fleet_cores(1) == [None]


def test_parallel_flights_are_pinned_only_when_their_processes_outnumber_the_cores(monkeypatch):
    _on_cpus(monkeypatch, [0, 1, 2, 3])
    assert [cores.pin_pairs(n) for n in (1, 2, 3, 8)] == [False, False, True, True]
