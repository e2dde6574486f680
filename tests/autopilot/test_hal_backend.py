"""A driver backend that is not MAVLink flies the unchanged flight stack (issue #9 item 3).

ScriptedHal stands in for a serial IMU + GPS + power module and PWM output: it hands the node
autopilot.hal's dataclasses and records the motor commands. Nothing else is swapped."""
from __future__ import annotations

import gc
import math
import threading
import time
from collections import deque

import pytest

from autopilot.estimator import MagSample
from autopilot.hal import BaroReading, BatteryReading, GnssFix, Hal, ImuFrame
from quadsitl.modes import FlightMode
from autopilot.flight.stack import IDLE_COMMAND
from autopilot.node import ApConfig, AutopilotNode
from quadsitl.earth import earth_field_ned_gauss
from tests.conftest import free_instance

HOME = (47.397742, 8.545594, 488.0)
FIELD = earth_field_ned_gauss(*HOME)


class ScriptedHal(Hal):
    """Readings queued by the test; writes recorded. No file descriptor: polled."""

    def __init__(self):
        self.pending: deque = deque()
        self.written: list[tuple[int, tuple, bool]] = []
        self.closed = False

    def readable(self) -> bool:
        return bool(self.pending)

    def receive(self, max_reads: int = 1_000_000) -> list:
        out = []
        while self.pending and len(out) < max_reads:
            out.append(self.pending.popleft())
        return out

    def write_actuators(self, time_us, motor_cmd, armed) -> None:
        self.written.append((time_us, tuple(motor_cmd), armed))

    def close(self) -> None:
        self.closed = True

    def queue_tick(self, k: int) -> int:
        """Tick k of a vehicle at rest at HOME: IMU, mag and baro at 250 Hz, a 3D fix at
        10 Hz and the power module at 5 Hz (the order a tick's readings come in)."""
        t_us = 4000 * (k + 1)
        t_s = t_us * 1e-6
        if k % 25 == 0:
            self.pending.append(GnssFix(t_us, 3, HOME[0], HOME[1], HOME[2], (0.0, 0.0, 0.0),
                                        0.5, 0.8, 0.0, math.nan, 12))
        if k % 50 == 0:
            self.pending.append(BatteryReading(t_us, 16.0, 1.0, 0.9))
        self.pending.append(ImuFrame(t_us, (0.0, 0.0, -9.80665), (0.0, 0.0, 0.0),
                                     MagSample(t_s, FIELD),
                                     BaroReading(t_s, HOME[2], 95_461.0, 20.0)))
        return t_us


@pytest.fixture
def node():
    hal = ScriptedHal()
    n = AutopilotNode(ApConfig(instance=free_instance()), hal=hal)
    yield n
    n.gcs.close()
    n.api.close()


def test_every_imu_sample_is_answered_once_with_its_time(node):
    hal = node.hal
    assert node.sim is None                 # no MAVLink link on this hardware
    stamps = []
    for k in range(100):
        stamps.append(hal.queue_tick(k))
        node._receive_sensors()
    assert [w[0] for w in hal.written] == stamps
    assert all(w[1] == (0.0,) * 4 and w[2] is False for w in hal.written)   # disarmed
    assert len(node.timing_rows()) >= 9 and node.ticks == 100
    # a repeated sample (the source re-sends while it waits) is answered again, not re-run
    hal.pending.append(ImuFrame(stamps[-1], (0.0, 0.0, -9.80665), (0.0, 0.0, 0.0)))
    node._receive_sensors()
    assert hal.written[-1][0] == stamps[-1] and node.ticks == 100


def test_the_stack_aligns_arms_and_commands_motors_on_a_non_mavlink_backend(node):
    hal = node.hal
    for k in range(250 * 20):
        hal.queue_tick(k)
        node._receive_sensors()
    h = node.stack.commander.health
    assert (h.gyro_ok, h.accel_ok, h.mag_ok, h.baro_ok, h.gps_ok) == (True,) * 5
    assert h.estimator_ok and h.position_ok and node.stack.home is not None
    assert node.stack.battery == (16.0, 1.0, 90)
    assert node.stack.commander.arm(node.stack.land_detector.landed).result == 0
    for k in range(250 * 20, 250 * 21):
        hal.queue_tick(k)
        node._receive_sensors()
    assert hal.written[-1][1:] == ((IDLE_COMMAND,) * 4, True)   # armed on the ground: idle
    assert node.stack.takeoff(math.nan).result == 0
    assert node.stack.commander.mode == FlightMode.TAKEOFF
    for k in range(250 * 21, 250 * 22):
        hal.queue_tick(k)
        node._receive_sensors()
    cmd = hal.written[-1][1]
    assert hal.written[-1][2] and min(cmd) > IDLE_COMMAND   # the controllers ask to climb


def test_the_main_loop_polls_a_backend_without_a_file_descriptor(node):
    hal = node.hal
    assert hal.fileno() is None
    loop = threading.Thread(target=node.run, daemon=True)
    loop.start()
    try:
        for k in range(50):
            hal.queue_tick(k)
            deadline = time.monotonic() + 5.0
            while len(hal.written) <= k and time.monotonic() < deadline:
                time.sleep(0.0005)
        assert len(hal.written) == 50
    finally:
        node.stop_requested = True
        loop.join(5.0)
        gc.unfreeze()   # run() froze the collector's view of this whole test process
    assert not loop.is_alive() and hal.closed
