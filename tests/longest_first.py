"""The suite's files in the order that finishes soonest on several workers: longest first.

``make test`` hands whole files to its workers (pytest-xdist ``--dist loadfile``), each to the
next worker free, in collection order. xdist's own order is by number of tests, which puts the
few long flights (the experiments, the tuning run, the campaign: minutes each) last, and one
worker flies them alone while the others have finished. Longest first (the classic rule for
scheduling jobs on identical machines) leaves only short files for the end.

The lengths come from ``tests/file_seconds.json``: every file's total test time in one run of
the suite, written by ``make test PYTEST_ARGS="--record-file-seconds tests/file_seconds.json"``.
A file not in it (new since) counts by its tests' markers. The table decides an order only:
a stale one costs balance, never a result.
"""
from __future__ import annotations

import json
import os
from collections import defaultdict

TABLE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "file_seconds.json")
# Seconds a test of an unlisted file is assumed to take, by its markers.
GUESS_S = {"slow": 10.0, "integration": 2.0, None: 0.05}


def load_table(path: str = TABLE) -> dict[str, float]:
    try:
        with open(path, encoding="utf-8") as f:
            table = json.load(f)
    except (OSError, ValueError):
        return {}
    if not isinstance(table, dict):
        return {}
    return {str(k): float(v) for k, v in table.items() if isinstance(v, (int, float))}


def file_of(nodeid: str) -> str:
    return nodeid.split("::", 1)[0]


def guess_s(item) -> float:
    for mark in ("slow", "integration"):
        if item.get_closest_marker(mark) is not None:
            return GUESS_S[mark]
    return GUESS_S[None]


def order(items: list, table: dict[str, float]) -> list:
    """``items`` regrouped by file, the longest file first; within a file, as collected."""
    guessed: dict[str, float] = defaultdict(float)
    for item in items:
        guessed[file_of(item.nodeid)] += guess_s(item)

    def rank(item):
        f = file_of(item.nodeid)
        return -table.get(f, guessed[f]), f

    return sorted(items, key=rank)       # stable: a file's tests keep their order


class FileSeconds:
    """Sums each file's setup, call and teardown times as reports arrive (the xdist
    controller sees every worker's) and writes them at the end of the session."""

    def __init__(self, path: str):
        self.path = path
        self.seconds: dict[str, float] = defaultdict(float)

    def add(self, report) -> None:
        self.seconds[file_of(report.nodeid)] += float(getattr(report, "duration", 0.0))

    def write(self) -> None:
        rows = {f: round(s, 1) for f, s in sorted(self.seconds.items())}
        with open(self.path, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=1)
            f.write("\n")
