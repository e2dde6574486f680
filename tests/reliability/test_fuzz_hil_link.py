"""The simulator link fuzzed into a real autopilot process (fuzz.targets.HilLinkTarget):
HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION and BATTERY_STATUS with time_usec anywhere in the
u64 and backwards, NaN and infinite readings, the fix coming and going, GPS jumps. No crash:
every HIL_SENSOR answered, the process alive, and a ground station's heartbeat answered after.
The figure is printed (pytest -s or -rP shows it)."""
from __future__ import annotations

import pytest

from fuzz import harness, targets

EXAMPLES = 120    # a few seconds here; bounded well inside a minute on a host 5× slower


@pytest.mark.slow
@pytest.mark.integration
def test_hil_link_fuzz_finds_no_crash():
    [target] = targets.build(["hil_link"])
    try:
        [fig] = harness.run([target], EXAMPLES, first_seed=3)
    finally:
        target.close()
    text = harness.report([fig])
    print("\n" + text)
    assert fig.inputs >= EXAMPLES, text
    assert fig.crashes == 0, text
    assert fig.notes and "heartbeat answered" in fig.notes[0], text
