"""Time from any origin: the autopilot's clock is boot-relative whatever the simulator stamps
(0, its boot, the Unix epoch, a restart's backward step, a forward jump), and lockstep answers
still echo the simulator's own time_usec."""
from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.hal import KIND_GNSS, KIND_IMU, KIND_RESTART, SensorRestart
from autopilot.hal.clock import (FORWARD_JUMP_US, KIND_CLOCK_JUMP, RESTART_BACKSTEP_US, TICK_US,
                                 ClockJump, SourceClock)
from autopilot.hal.mavlink_hil import MavlinkHil
from quadsitl.modes import FlightMode
from quadsitl.mavlink_udp import MavlinkUdp
from quadsitl.ports import instance_ports
from tests.conftest import free_instance
from tests.stack import MAV, Vehicle, autopilot_args, simulator_args

EPOCH_US = 1_798_000_000_000_000    # 2026-12-23 in µs since 1970: a PX4-HIL source's stamp
U64_MAX = 2**64 - 1
NAN = float("nan")


# ---- the clock conversion (pure) -------------------------------------------------------------
def test_an_epoch_source_starts_the_clock_at_zero_and_keeps_its_steps():
    c = SourceClock()
    assert c.convert(EPOCH_US) == (0, None)
    assert c.convert(EPOCH_US + TICK_US) == (TICK_US, None)
    assert c.convert(EPOCH_US + 2 * TICK_US) == (2 * TICK_US, None)
    assert c.source_us(2 * TICK_US) == EPOCH_US + 2 * TICK_US


def test_reordering_and_repeats_are_not_restarts():
    c = SourceClock()
    c.convert(EPOCH_US + 10 * TICK_US)
    assert c.convert(EPOCH_US + 10 * TICK_US) == (0, None)          # a resent sample
    assert c.convert(EPOCH_US + 8 * TICK_US) == (-2 * TICK_US, None)  # reordered: earlier
    assert c.time_us == 0                                          # the clock did not go back
    t, event = c.convert(EPOCH_US + 10 * TICK_US - RESTART_BACKSTEP_US)   # the edge: still one
    assert event is None and t == -RESTART_BACKSTEP_US


def test_a_backward_jump_is_a_restart_and_the_clock_continues():
    c = SourceClock()
    for k in range(3):
        c.convert(EPOCH_US + k * TICK_US)
    # a new simulator: from 0 again (more than a second back)
    t, event = c.convert(0)
    assert event == SensorRestart(3 * TICK_US, EPOCH_US + 2 * TICK_US)
    assert event.kind == KIND_RESTART and t == 3 * TICK_US
    assert c.convert(0) == (3 * TICK_US, None)                 # the same tick's other message
    assert c.convert(TICK_US) == (4 * TICK_US, None)           # and on from there
    assert c.source_us(4 * TICK_US) == TICK_US
    assert c.restarts == 1 and c.jumps == 0


def test_a_forward_jump_is_re_anchored_not_a_restart():
    c = SourceClock()
    c.convert(1000)
    c.convert(1000 + FORWARD_JUMP_US)                          # 10 s: the edge, still a step
    assert c.time_us == FORWARD_JUMP_US
    t, event = c.convert(EPOCH_US)
    assert event == ClockJump(FORWARD_JUMP_US + TICK_US, EPOCH_US - 1000 - FORWARD_JUMP_US)
    assert event.kind == KIND_CLOCK_JUMP and t == FORWARD_JUMP_US + TICK_US
    assert c.convert(EPOCH_US + TICK_US) == (FORWARD_JUMP_US + 2 * TICK_US, None)
    assert c.jumps == 1 and c.restarts == 0


def test_the_ends_of_the_u64():
    c = SourceClock()
    assert c.convert(U64_MAX - TICK_US) == (0, None)
    assert c.convert(U64_MAX) == (TICK_US, None)
    t, event = c.convert(0)                                   # a counter that wrapped
    assert event.kind == KIND_RESTART and t == 2 * TICK_US
    assert c.source_us(t) == 0


def test_gnss_and_truth_do_not_move_the_clock():
    c = SourceClock()
    c.convert(EPOCH_US)
    assert c.convert(EPOCH_US + 3 * TICK_US, reference=False) == (3 * TICK_US, None)
    assert c.time_us == 0


def test_without_boot_relative_the_source_time_is_kept():
    c = SourceClock(boot_relative=False)
    assert c.convert(12_345_678) == (12_345_678, None)
    t, event = c.convert(0)
    assert event.kind == KIND_RESTART and t == 12_345_678 + TICK_US


# ---- the HIL backend -----------------------------------------------------------------------
def _sensor(t_us: int):
    return mavlink2.MAVLink_hil_sensor_message(t_us, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0, 0.2, 0.0,
                                               0.4, 954.6, 0.0, 488.0, 20.0, 0x1FFF, 0)


def _gps(t_us: int, lat_e7: int = 473977420):
    return mavlink2.MAVLink_hil_gps_message(t_us, 3, lat_e7, 85455940, 488000, 80, 120, 0, 0,
                                            0, 0, 65535, 12, 0, 0)


def test_hil_backend_is_boot_relative_and_answers_with_the_simulators_own_time():
    sim = MavlinkUdp("udpin", "127.0.0.1", 0, 1, 51)
    hal = MavlinkHil(MavlinkUdp("udpout", "127.0.0.1", sim.sock.getsockname()[1], 1, 1),
                     boot_relative=True)
    sent = []
    hal.link.tap = lambda direction, data: sent.append(data)
    try:
        # one batch: an epoch source's two ticks, then a new simulator from 0 (GPS first)
        readings = hal.decode([_gps(EPOCH_US), _sensor(EPOCH_US), _sensor(EPOCH_US + TICK_US),
                               _gps(0), _sensor(0)])
        kinds = [r.kind for r in readings]
        assert kinds == [KIND_GNSS, KIND_IMU, KIND_IMU, KIND_RESTART, KIND_GNSS, KIND_IMU]
        frames = [r for r in readings if r.kind == KIND_IMU]
        assert [f.time_us for f in frames] == [0, TICK_US, 2 * TICK_US]
        assert frames[0].mag().time_s == 0.0 and frames[1].baro().time_s == TICK_US * 1e-6
        for f in frames:      # the node answers each, in order
            hal.write_actuators(f.time_us, [0.0] * 4, False)
        parser = mavlink2.MAVLink(None)
        echoed = [parser.decode(bytearray(d)).time_usec for d in sent]
        assert echoed == [EPOCH_US, EPOCH_US + TICK_US, 0]
        # a fix no receiver makes (lat −214°) is refused and counted, not passed on
        assert hal.decode([_gps(TICK_US, lat_e7=-2**31)]) == []
        assert hal.link.counters.bad_values == 1
    finally:
        hal.close()
        sim.close()


# ---- a whole vehicle on a simulator stamping from the Unix epoch -----------------------------
@pytest.mark.integration
@pytest.mark.slow
def test_a_simulator_on_unix_epoch_time_flies_takeoff_and_landing(spawn):
    i = free_instance()
    ap = spawn(*autopilot_args(i))
    spawn(*simulator_args(i, "--time-origin-us", str(EPOCH_US)))
    v = Vehicle(i)
    try:
        v.take_off(5.0, settle_s=2.0)
        assert v.truth_alt_m() == pytest.approx(5.0, abs=0.3)
        assert v.command(MAV.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN) \
            == MAV.MAV_RESULT_ACCEPTED
        v.wait(lambda: v.custom_mode == FlightMode.LAND.custom_mode, 30, "LAND mode")
        v.wait(lambda: not v.armed, 180, "auto-disarm after landing")
        assert abs(v.truth_alt_m()) < 0.05
        assert ap.popen.poll() is None, "the autopilot died"
        # Boot-relative: the autopilot's clock is the simulator's simulated time (its first
        # sample was sim t = 0), not 1.8e12 ms. Order bounds it from above: a message stamped
        # t left after the simulator's sample of t did, so the simulator's own clock (its
        # control link) reaches every stamp received so far.
        stamped = [m for m in v.log if m.get_type() in ("ATTITUDE", "NAMED_VALUE_FLOAT")]
        last_ms = max(m.time_boot_ms for m in stamped)
        v.wait(lambda: v.sim_time_s() * 1e3 >= last_ms, 60,
               f"the simulator's clock to reach the autopilot's stamp {last_ms} ms")
    finally:
        v.close()
    rc, out = ap.stop()
    att = [m.time_boot_ms for m in stamped if m.get_type() == "ATTITUDE"]
    assert att == sorted(att) and 0 <= att[0]
    assert att[-1] > 10_000                        # a flight's worth of simulated time
    nvf = [m for m in stamped if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert nvf, "the controller report (NAMED_VALUE_FLOAT: the old crash) never came"
    assert all(0 <= m.time_boot_ms <= last_ms for m in nvf)
    # nothing re-anchored, restarted, clamped or skipped on the way
    assert not [t for t in v.texts if "out of range" in t or "clock" in t.lower()
                or "New simulator" in t], v.texts
    for bad in ("out of range", "Traceback", "struct.error", "went back", "jumped"):
        assert bad not in out, out[-3000:]


# ---- the simulator's --time-origin-us --------------------------------------------------------
@pytest.mark.integration
def test_simulator_offsets_every_hil_time_and_keeps_lockstep_on_the_echo(spawn):
    """An origin three ticks before the u64's end: every time_usec is origin + simulated time
    (wrapping as a counter), and only an answer echoing the present tick's moves it on."""
    import select
    import time

    i = free_instance()
    ap = MavlinkUdp("udpin", "127.0.0.1", instance_ports(i).sim, 1 + i, 1)
    origin = 2**64 - 3 * TICK_US
    spawn(*simulator_args(i, "--time-origin-us", str(origin)))

    def next_tick(timeout_s: float = 30.0) -> dict:
        """The timed messages up to the next HIL_SENSOR: type → time_usec."""
        got: dict = {}
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            select.select([ap.sock], [], [], 0.5)
            for m in ap.receive():
                if hasattr(m, "time_usec"):
                    got.setdefault(m.get_type(), set()).add(m.time_usec)
                if m.get_type() == "HIL_SENSOR":
                    return got
        raise AssertionError("no HIL_SENSOR from the simulator")

    def answer(time_usec: int) -> None:
        ap.send(mavlink2.MAVLink_hil_actuator_controls_message(time_usec, [0.0] * 16, 1, 1))

    try:
        first = next_tick(60.0)
        assert first == {"HIL_STATE_QUATERNION": {origin}, "HIL_SENSOR": {origin}}, first
        answer(origin)
        assert next_tick()["HIL_SENSOR"] == {origin + TICK_US}
        answer(origin)                      # stale: the tick before; nothing moves
        assert next_tick()["HIL_SENSOR"] == {origin + TICK_US}   # the resend of the same
        now, types = origin + TICK_US, set(first)
        for k in range(2, 40):              # … across the wrap, until the GPS delivers (0.11 s)
            answer(now)
            tick = next_tick()
            want = (origin + k * TICK_US) % 2**64
            # every message of a tick carries the tick's time (HIL_GPS its delivery's)
            assert all(times == {want} for times in tick.values()), (k, tick)
            types |= set(tick)
            now = want
        assert now == (39 - 3) * TICK_US and "HIL_GPS" in types   # wrapped at k = 3
    finally:
        ap.close()
