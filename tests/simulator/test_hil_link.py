"""The simulator process over real loopback UDP, with plain pymavlink playing the autopilot."""
from __future__ import annotations

import math
import random
import signal
import socket
import time

import pytest
from pymavlink import mavutil

from quadsitl.ports import instance_ports
from tests.conftest import free_instance
from tests.stack import simulator_args

pytestmark = pytest.mark.integration

ARMED_LOCKSTEP_MODE = 1 + 128


class FakeAutopilot:
    """Binds the autopilot's HIL port as PX4 does and answers sensors with actuator commands."""

    def __init__(self, instance: int):
        self.instance = instance
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{instance_ports(instance).sim}",
                                               source_system=1 + instance, source_component=1,
                                               dialect="common")
        self.last = {}

    def next_sensor(self, timeout_s: float = 10.0):
        """Receive until the next HIL_SENSOR, remembering the latest of every other type."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.5)
            if m is None:
                continue
            self.last[m.get_type()] = m
            if m.get_type() == "HIL_SENSOR":
                return m
        raise AssertionError("no HIL_SENSOR from the simulator")

    def answer(self, sensor, throttle: float, armed: bool = True, lockstep: bool = True):
        self.conn.mav.hil_actuator_controls_send(
            sensor.time_usec, [throttle] * 4 + [0.0] * 12,
            ARMED_LOCKSTEP_MODE if armed else 1, 1 if lockstep else 0)

    def fly(self, seconds: float, throttle: float, armed: bool = True):
        """Answer every sensor for ``seconds`` of simulated time; returns the sensor times."""
        times = []
        start = None
        self.sensors = []
        while True:
            s = self.next_sensor()
            self.sensors.append(s)
            times.append(s.time_usec)
            start = s.time_usec if start is None else start
            self.answer(s, throttle, armed)
            if s.time_usec - start >= seconds * 1e6:
                return times

    def altitude_m(self) -> float:
        return self.last["HIL_STATE_QUATERNION"].alt / 1000.0

    def close(self):
        self.conn.close()


@pytest.fixture
def sim(spawn):
    instance = free_instance()
    ap = FakeAutopilot(instance)
    proc = spawn(*simulator_args(instance, quiet=False))
    yield ap, proc
    ap.close()


@pytest.fixture
def control_link():
    opened = []

    def connect(instance: int):
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{instance_ports(instance).control}",
                                          source_system=255, source_component=190,
                                          dialect="common")
        opened.append(conn)
        return conn

    yield connect
    for conn in opened:
        conn.close()


def status_values(ap: FakeAutopilot, ctl, wanted: str, timeout_s: float = 10.0) -> dict:
    """Fly on with zero throttle until the control link has published ``wanted``."""
    values = {}
    deadline = time.monotonic() + timeout_s
    k = 0
    while time.monotonic() < deadline and wanted not in values:
        if k % 100 == 0:
            ctl.mav.heartbeat_send(6, 8, 0, 0, 0)  # makes us the control link's peer
        k += 1
        s = ap.next_sensor()
        ap.answer(s, 0.0)
        for m in iter(lambda: ctl.recv_match(type="NAMED_VALUE_FLOAT", blocking=False), None):
            values[m.name] = m.value
    return values


def test_sensors_arrive_at_250_hz_of_simulated_time_with_complete_fields(sim):
    ap, _ = sim
    times = ap.fly(2.0, 0.0, armed=False)
    diffs = {b - a for a, b in zip(times, times[1:])}
    assert diffs == {4000}
    # IMU in every sample; the compass at 100 Hz and the barometer at 50 Hz (SIM_MAG_RATE,
    # SIM_BARO_RATE), their fields repeated with the bits clear in between.
    second = [m for m in ap.sensors if times[0] < m.time_usec <= times[0] + 1_000_000]
    assert len(second) == 250 and all(m.fields_updated & 0x3F == 0x3F for m in second)
    assert sum(1 for m in second if m.fields_updated & 0x1C0 == 0x1C0) == 100
    assert sum(1 for m in second if m.fields_updated & 0x1A00 == 0x1A00) == 50
    assert {m.fields_updated for m in second} <= {0x3F, 0x3F | 0x1C0, 0x3F | 0x1A00, 0x1BFF}
    quiet = next(m for m in second if m.fields_updated == 0x3F)
    assert quiet.abs_pressure > 900.0 and abs(quiet.zmag) > 0.1   # the last values, not zeros
    s = ap.last["HIL_SENSOR"]
    assert s.fields_updated == 0x1BFF  # accel, gyro, mag, abs pressure, pressure alt, temp
    assert s.zacc == pytest.approx(-9.81, abs=0.2)
    assert abs(s.xacc) < 0.2 and abs(s.yacc) < 0.2
    assert 900.0 < s.abs_pressure < 1013.25  # hPa at 488 m
    gps = ap.last["HIL_GPS"]
    assert gps.fix_type == 3 and gps.satellites_visible >= 6
    assert gps.lat == pytest.approx(473977420, abs=200)  # within ~2 m of home
    bat = ap.last["BATTERY_STATUS"]
    assert bat.voltages[0] > 4000 and bat.battery_remaining == 100


def test_lockstep_holds_simulated_time_while_controls_are_withheld(sim):
    ap, _ = sim
    ap.fly(0.2, 0.0)
    held = ap.next_sensor()
    seen = [held.time_usec]
    deadline = time.monotonic() + 1.0  # withhold answers for a wall second
    while time.monotonic() < deadline:
        m = ap.conn.recv_match(type="HIL_SENSOR", blocking=True, timeout=0.3)
        if m is not None:
            seen.append(m.time_usec)
    assert len(seen) >= 3  # the simulator repeated its sensor message while waiting
    assert set(seen) == {held.time_usec}
    ap.answer(held, 0.0)
    assert ap.next_sensor().time_usec == held.time_usec + 4000


def test_full_throttle_lifts_the_vehicle_and_none_lets_it_fall_back(sim):
    ap, _ = sim
    ap.fly(0.5, 0.0)
    ground = ap.altitude_m()
    ap.fly(1.5, 1.0)
    top = ap.altitude_m()
    assert top - ground > 5.0  # thrust-to-weight 2: ~½·g·t² less lag and drag
    ap.fly(4.0, 0.0)
    assert ap.altitude_m() == pytest.approx(ground, abs=0.05)
    truth = ap.last["HIL_STATE_QUATERNION"]
    assert abs(truth.vz) < 5  # cm/s: at rest again


def test_disarmed_controls_do_not_spin_the_motors(sim):
    ap, _ = sim
    ap.fly(0.2, 0.0, armed=False)
    ground = ap.altitude_m()
    ap.fly(1.0, 1.0, armed=False)
    assert ap.altitude_m() == pytest.approx(ground, abs=0.01)


def test_set_message_interval_changes_the_ground_truth_rate(sim):
    ap, _ = sim
    first = ap.next_sensor()
    ap.conn.mav.command_long_send(1 + ap.instance, 51, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                  0, mavutil.mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000,
                                  0, 0, 0, 0, 0)
    ap.answer(first, 0.0)
    ack = None
    count = 0
    start = None
    while True:
        m = ap.conn.recv_match(blocking=True, timeout=5)
        assert m is not None
        t = m.get_type()
        if t == "COMMAND_ACK":
            ack = m
        elif t == "HIL_STATE_QUATERNION" and ack is not None:
            start = m.time_usec if start is None else start
            count += 1
            if m.time_usec - start >= 1e6:
                break
        elif t == "HIL_SENSOR":
            ap.answer(m, 0.0)
    assert ack.command == mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    assert count == pytest.approx(201, abs=2)  # 200 Hz over one simulated second, inclusive


def test_malformed_and_unexpected_datagrams_are_counted_and_ignored(sim, control_link):
    ap, _ = sim
    ap.fly(0.1, 0.0)
    (addr,) = ap.conn.clients  # where the simulator sends from
    good = ap.conn.mav.hil_actuator_controls_encode(0, [1.0] * 16, 129, 1).pack(ap.conn.mav)
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF  # bad CRC
    malformed = [b"\x00", b"hello world", b"\xfd\x09\x00\x00", bytes(range(256)) * 4,
                 b"\xfd" + b"\xff" * 300, bytes(corrupt), good[:-3]]
    rng = random.Random(5)
    for _ in range(200):  # fuzz: valid frames with random bytes flipped, random junk
        frame = bytearray(good) if rng.random() < 0.5 else bytearray(rng.randbytes(40))
        for _ in range(rng.randint(1, 4)):
            frame[rng.randrange(len(frame))] = rng.randrange(256)
        malformed.append(bytes(frame))
    for g in malformed:
        ap.conn.port.sendto(g, addr)
    ap.conn.mav.heartbeat_send(2, 12, 0, 0, 4)
    ap.conn.mav.command_long_send(1, 51, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # an arm command: ignored
    times = ap.fly(1.5, 0.0)
    assert {b - a for a, b in zip(times, times[1:])} == {4000}
    assert ap.altitude_m() < 488.2  # no fuzzed frame slipped through as full throttle
    values = status_values(ap, control_link(ap.instance), "BAD_DGRAM")
    assert values["BAD_DGRAM"] >= 7  # at least the hand-made ones; a fuzzed frame can be valid


def test_control_link_sets_fault_parameters_and_rejects_bad_values(sim, control_link):
    ap, _ = sim
    ap.fly(0.5, 0.0)
    ctl = control_link(ap.instance)
    ctl.mav.param_request_list_send(1 + ap.instance, 51)
    names = set()
    count = None
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and (count is None or len(names) < count):
        s = ap.next_sensor()
        ap.answer(s, 0.0)
        for m in iter(lambda: ctl.recv_match(type="PARAM_VALUE", blocking=False), None):
            names.add(m.param_id)
            count = m.param_count
    assert count is not None and len(names) == count and "SIM_GPS_DISABLE" in names

    def set_and_read(name, value):
        ctl.mav.param_set_send(1 + ap.instance, 51, name.encode(), value,
                               mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        deadline = time.monotonic() + 5
        texts = []
        while time.monotonic() < deadline:
            s = ap.next_sensor()
            ap.answer(s, 0.0)
            for m in iter(lambda: ctl.recv_match(blocking=False), None):
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                    return m.param_value, texts
        raise AssertionError(f"no PARAM_VALUE for {name}")

    value, _ = set_and_read("SIM_MOT1_EFF", 7.0)
    assert value == 1.0  # out of range: rejected, unchanged value reported
    value, _ = set_and_read("SIM_GPS_DISABLE", 1.0)
    assert value == 1.0
    ap.fly(0.5, 0.0)  # let the last fixes in flight drain
    ap.last.pop("HIL_GPS", None)
    ap.fly(2.0, 0.0)
    assert "HIL_GPS" not in ap.last
    set_and_read("SIM_GPS_DISABLE", 0.0)
    ap.fly(1.0, 0.0)
    assert "HIL_GPS" in ap.last


def test_touchdown_speed_is_recorded_and_published(sim, control_link):
    ap, _ = sim
    ap.fly(1.0, 1.0)
    ap.fly(4.0, 0.0)
    values = status_values(ap, control_link(ap.instance), "TD_CNT")
    # A ~10 m/s crash on spring-damper gear can hop once more: count ≥ 1, the worst is the first.
    assert values["TD_CNT"] >= 1.0
    assert 6.0 < values["TD_MAX"] < 15.0
    assert 0.0 < values["TD_VZ"] <= values["TD_MAX"]
    assert values["GND"] == 1.0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_stop_the_simulator_cleanly(sim, sig):
    ap, proc = sim
    ap.fly(0.2, 0.0)
    code, out = proc.stop(sig)
    assert code == 0
    assert "stopped at t=" in out and "Traceback" not in out


def test_udpin_mode_binds_and_answers_whoever_speaks_first(spawn):
    instance = free_instance()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = spawn(*simulator_args(instance, "--link", f"udpin:127.0.0.1:{port}", quiet=False))
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", dialect="common")
    proc.closers = [conn.close]
    sensor = None
    deadline = time.monotonic() + 10
    while sensor is None and time.monotonic() < deadline:
        conn.mav.heartbeat_send(2, 12, 0, 0, 3)  # the autopilot speaks first (jMAVSim style)
        sensor = conn.recv_match(type="HIL_SENSOR", blocking=True, timeout=0.3)
    assert sensor is not None
    conn.mav.hil_actuator_controls_send(sensor.time_usec, [0.0] * 16, 1, 1)
    nxt = conn.recv_match(type="HIL_SENSOR", blocking=True, timeout=5,
                          condition=f"HIL_SENSOR.time_usec > {sensor.time_usec}")
    conn.close()
    assert nxt is not None and nxt.time_usec == sensor.time_usec + 4000


def _scripted_flight(spawn, speed: str) -> list[tuple]:
    instance = free_instance()
    ap = FakeAutopilot(instance)
    spawn(*simulator_args(instance, speed=speed, seed=11, quiet=False))
    trace = []
    try:
        for _ in range(400):
            s = ap.next_sensor()
            t = s.time_usec * 1e-6
            trace.append((s.time_usec, s.xacc, s.zacc, s.xgyro, s.xmag, s.abs_pressure))
            ap.answer(s, 0.9 if 0.2 < t < 0.9 else 0.3 + 0.1 * math.sin(7 * t))
    finally:
        ap.close()
    return trace


@pytest.mark.slow
def test_same_seed_gives_the_same_flight_at_every_speed(spawn):
    assert _scripted_flight(spawn, "max") == _scripted_flight(spawn, "2")
