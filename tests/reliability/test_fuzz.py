"""The brief CI run of the fuzz harness (``python -m fuzz --seconds N`` is the long one): every
target, a fixed number of inputs, no crash. The figure is printed (pytest -s or -rP shows it)."""
from __future__ import annotations

import pytest

from fuzz import harness, targets

CI_EXAMPLES = {"datagram": 400, "vehicle": 150, "mission_file": 200, "mission_store": 200,
               "param_files": 200, "airframe": 150, "hil_link": 100}


@pytest.mark.slow
def test_fuzz_brief_run_finds_no_crash():
    built = targets.build()
    try:
        figures = [harness.run([t], CI_EXAMPLES[t.name], first_seed=1)[0] for t in built]
    finally:
        for t in built:
            t.close()
    text = harness.report(figures)
    print("\n" + text)
    assert {f.target for f in figures} == set(targets.NAMES)
    assert all(f.inputs >= CI_EXAMPLES[f.target] for f in figures), text
    assert sum(f.crashes for f in figures) == 0, text


def test_harness_reports_a_crash():
    """The harness counts what escapes a target (else crashes = 0 would prove nothing)."""
    from hypothesis import strategies as st

    def check(n):
        if n > 50:
            raise ZeroDivisionError(n)
    fig, = harness.run([targets.Target("demo", lambda: st.integers(0, 100), check)], 200)
    assert fig.crashes == 1 and "ZeroDivisionError" in fig.failures[0]
    assert "crashes = 1" in harness.report([fig])
