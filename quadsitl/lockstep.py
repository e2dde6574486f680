"""One lockstep tick of a simulator node and an autopilot node stepped in one process, over
their real loopback links: what the two main loops do between them, in their order. For
tests and the fuzz harness that must drive both tick by tick."""
from __future__ import annotations


def step_pair(sim, ap) -> None:
    """Sensors out, the autopilot's answer, physics (one 4 ms tick)."""
    sim._send_sensors()
    ap._handle_sim(ap.sim.receive())
    if not sim._handle(sim.hil.receive()):
        raise AssertionError("the autopilot did not answer the sensor message")
    sim._advance()
