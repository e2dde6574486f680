"""Run targets under hypothesis for a number of examples or a time budget; count what was
tried and what crashed. A crash is recorded with hypothesis's shrunk example and the run goes
on with the next target, so one report lists them all."""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field

from hypothesis import HealthCheck, Phase, given, seed, settings

from fuzz.targets import Target


@dataclass
class Figure:
    target: str
    inputs: int = 0
    crashes: int = 0
    failures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)   # what the target saw (its ``after``)


def _round(target: Target, examples: int, round_seed: int, fig: Figure) -> None:
    @seed(round_seed)
    @settings(max_examples=examples, deadline=None, database=None, derandomize=False,
              suppress_health_check=list(HealthCheck), phases=(Phase.generate, Phase.shrink),
              report_multiple_bugs=False)
    @given(target.strategy())
    def prop(value):
        fig.inputs += 1
        target.check(value)

    try:
        prop()
    except Exception:  # noqa: BLE001 — whatever escaped the target is the finding
        fig.crashes += 1
        fig.failures.append(traceback.format_exc())


def run(targets: list[Target], examples: int = 100, seconds: float | None = None,
        first_seed: int = 0) -> list[Figure]:
    """Each target ``examples`` inputs a round; with ``seconds``, rounds of fresh seeds until
    the budget (shared evenly by the targets) is spent."""
    figures = []
    for target in targets:
        fig = Figure(target.name)
        end = None if seconds is None else time.monotonic() + seconds / len(targets)
        n = first_seed
        while True:
            _round(target, examples, n, fig)
            n += 1
            if end is None or time.monotonic() >= end:
                break
        try:   # the target's promise after all its inputs (a process still answering, say)
            fig.notes.extend(target.after())
        except Exception:  # noqa: BLE001 — a broken promise is a crash too
            fig.crashes += 1
            fig.failures.append(traceback.format_exc())
        figures.append(fig)
    return figures


def report(figures: list[Figure]) -> str:
    lines = []
    for f in figures:
        lines.append(f"fuzz {f.target:<14} inputs {f.inputs:>7}  crashes {f.crashes}")
        lines += [f"     {f.target:<14} {note}" for note in f.notes]
    lines.append(f"fuzz total: {sum(f.inputs for f in figures)} inputs tried, "
                 f"crashes = {sum(f.crashes for f in figures)}")
    for f in figures:
        for text in f.failures:
            lines.append(f"--- {f.target} crash:\n{text}")
    return "\n".join(lines)
