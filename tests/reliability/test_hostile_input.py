"""Hostile input against the real processes over loopback UDP: every kind is refused and
counted where an operator sees it (NAMED_VALUE_INT RX_*, SYS_STATUS.errors_comm, the flight
log), nothing is obeyed, the vehicle keeps answering, and a 10,000-datagram flood during a
hover moves neither the vehicle nor its loop, nor stops it answering."""
from __future__ import annotations

import glob
import math
import random
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as MAV

from autopilot.mavlink.link_health import NAMES
from quadsitl.flightlog.reader import read_log
from quadsitl.ports import instance_ports
from tests.reliability import hostile
from tests.conftest import free_instance
from tests.stack import Vehicle, autopilot_args, simulator_args

pytestmark = pytest.mark.integration


def rx_values(v: Vehicle) -> dict[str, int]:
    """The latest NAMED_VALUE_INT of each RX_* name the vehicle sent."""
    out = {}
    for m in v.log:
        if m.get_type() == "NAMED_VALUE_INT" and m.name.startswith("RX_"):
            out[m.name] = m.value
    return out


def send_all(datagrams, ports) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i, (_, data) in enumerate(datagrams):
            s.sendto(data, ("127.0.0.1", ports[i % len(ports)]))


def test_each_kind_is_refused_counted_and_not_obeyed(spawn):
    v = Vehicle.start(spawn)
    try:
        v.wait(lambda: "SYS_STATUS" in v.last, 30, "SYS_STATUS")
        per_kind = 5
        mav, rng = hostile.packer(), random.Random(5)
        datagrams = [(k, hostile.KINDS[k][0](mav, rng, v.sysid))
                     for k in hostile.KINDS for _ in range(per_kind)]
        send_all(datagrams, [instance_ports(v.instance).gcs])
        want: dict[str, int] = {}
        for _, counter in hostile.KINDS.values():
            want[NAMES[counter]] = want.get(NAMES[counter], 0) + per_kind
        v.wait(lambda: all(rx_values(v).get(n) == c for n, c in want.items()), 30,
               f"RX_* counts {want}")
        got = rx_values(v)
        assert got == {**dict.fromkeys(got, 0), **want}, got   # nothing counted twice
        total = sum(want.values())
        v.wait(lambda: v.last["SYS_STATUS"].errors_comm >= total, 30, "SYS_STATUS.errors_comm")
        assert v.last["SYS_STATUS"].drop_rate_comm >= 0
        # The infinite reposition was answered DENIED, the NaN set left the value alone, the
        # NAV_LAND for another vehicle got no answer at all, and the vehicle still answers.
        acks = [m for m in v.log if m.get_type() == "COMMAND_ACK"]
        assert {a.command: a.result for a in acks} == {
            MAV.MAV_CMD_DO_REPOSITION: MAV.MAV_RESULT_DENIED}
        assert v.set_param("MPC_XY_CRUISE", 6.0) == pytest.approx(6.0)
        assert not v.armed
        # Found by the fuzzer: an interval asked for a message id beyond MESSAGE_INTERVAL's
        # uint16 once failed to pack its answer.
        assert v.command(MAV.MAV_CMD_GET_MESSAGE_INTERVAL, 65536.0) == MAV.MAV_RESULT_DENIED
    finally:
        v.close()


def test_simulator_survives_hostile_control_link(spawn):
    """The simulator's control port takes the framing faults (the autopilot's own link to it
    is lockstep-private), counts them in its BAD_DGRAM status and goes on simulating."""
    v = Vehicle.start(spawn)
    try:
        v.wait(lambda: "BAD_DGRAM" in v.sim_values, 30, "the simulator's status")
        t0 = v.sim_time_s()
        datagrams = [d for d in hostile.mixed(400, v.sysid) if d[0] in hostile.FRAMING]
        send_all(datagrams, [instance_ports(v.instance).control])
        v.wait(lambda: v.sim_values.get("BAD_DGRAM", 0) >= len(datagrams), 30, "BAD_DGRAM")
        assert v.set_sim_param("SIM_TRUTH_RATE", 20.0) == pytest.approx(20.0)
        v.wait(lambda: v.sim_time_s() > t0 + 2.0, 30, "simulated time going on")
    finally:
        v.close()


class Sprayer(threading.Thread):
    """Sends the hostile datagrams at a fixed wall rate, alternating the GCS and API ports."""

    def __init__(self, datagrams, ports, rate_hz: float):
        super().__init__(daemon=True)
        self.datagrams, self.ports, self.period_s = datagrams, ports, 1.0 / rate_hz
        self.sent = 0

    def run(self) -> None:
        start = time.monotonic()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i, (_, data) in enumerate(self.datagrams):
                delay = start + i * self.period_s - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                s.sendto(data, ("127.0.0.1", self.ports[i % len(self.ports)]))
                self.sent += 1


def _now(v: Vehicle) -> tuple[float, float]:
    """(wall, simulated) time with nothing left unread: a truth backlog in our socket (this
    process descheduled on a loaded machine) would otherwise read as the simulator's delay."""
    while True:
        n = len(v.truth)
        v.pump()
        if len(v.truth) == n:
            return time.monotonic(), v.sim_time_s()


def _rate(v: Vehicle, seconds: float) -> tuple[float, list]:
    """(simulated seconds per wall second, truth samples) over ``seconds`` of wall time."""
    v.wait(lambda: v.truth, 30, "truth")
    wall0, sim0 = _now(v)
    first = len(v.truth)
    while time.monotonic() < wall0 + seconds:
        v.pump()
    wall1, sim1 = _now(v)
    return (sim1 - sim0) / (wall1 - wall0), v.truth[first:]


def _is_probe(m) -> bool:
    """An answer to our reads (the flood's NaN sets are of MPC_XY_CRUISE: not this one)."""
    return m.get_type() == "PARAM_VALUE" and m.param_id == "NAV_ACC_RAD"


def _watch_flood(v: Vehicle, sprayer: Sprayer) -> dict:
    """Watch the vehicle while ``sprayer`` runs, asking it for a parameter once a wall second
    on the GCS link (where half the flood goes). Returns the simulated seconds per wall second,
    the truth samples, the simulated seconds it lasted, the vehicle's heartbeats, and how many
    questions were asked and answered before the flood ended."""
    v.wait(lambda: v.truth, 30, "truth")
    wall0, sim0 = _now(v)
    first, mark = len(v.truth), len(v.log)
    asked, next_ask = 0, wall0
    while sprayer.is_alive():
        if time.monotonic() >= next_ask:
            next_ask += 1.0
            asked += 1
            v.gcs.mav.param_request_read_send(v.sysid, 1, b"NAV_ACC_RAD", -1)
        v.pump()
    answered = sum(map(_is_probe, v.log[mark:]))
    wall1, sim1 = _now(v)
    beats = sum(1 for m in v.log[mark:] if m.get_type() == "HEARTBEAT"
                and m.get_srcSystem() == v.sysid)
    return dict(rate=(sim1 - sim0) / (wall1 - wall0), truth=v.truth[first:], sim_s=sim1 - sim0,
                beats=beats, asked=asked, answered=answered, mark=mark)


@pytest.mark.slow
def test_hover_holds_under_10000_hostile_datagrams(spawn, tmp_path):
    """At --speed 1 the simulator paces 250 Hz ticks at wall time and waits (lockstep) for
    each answer, so the flood (a wall rate: 1000 datagrams/s, ten times a busy ground
    station's ≈ 100/s, half to the GCS port, half to the API port, every kind mixed) lands on
    a loop running at its real pace. What must hold: the hover (ground truth, simulated), the
    loop going on (simulated time advancing at much the pace it had just before the flood, on
    this host, whatever its speed and load: a host too slow to keep --speed 1 at all keeps its
    own pace; a pace above 1 after a stall is the pacer catching up), and the vehicle going on
    answering: its heartbeat once a simulated second, parameter reads within the flood."""
    i = free_instance()
    ap = spawn(*autopilot_args(i, "--log-dir", str(tmp_path), "--log-split", "run"))
    spawn(*simulator_args(i, "--param", "SIM_TRUTH_RATE=50", speed="1"))
    v = Vehicle(i)
    n = 10_000
    try:
        v.take_off(3.0, settle_s=1.0)
        base_rate, before = _rate(v, 2.0)
        ref = [sum(s[k] for s in before) / len(before) for k in (1, 2, 3)]
        ports = instance_ports(i)
        sprayer = Sprayer(hostile.mixed(n, v.sysid), [ports.gcs, ports.api], 1000.0)
        sprayer.start()
        flood = _watch_flood(v, sprayer)
        sprayer.join(30)
        assert sprayer.sent == n
        flood_rate, during = flood["rate"], flood["truth"]
        worst = max(math.dist(ref, s[1:]) for s in during)
        print(f"\nhover error under flood: max {worst:.3f} m; loop rate {250 * flood_rate:.1f} Hz "
              f"during, {250 * base_rate:.1f} Hz before (sim/wall {flood_rate:.4f} vs "
              f"{base_rate:.4f}); {flood['sim_s']:.1f} simulated s, {flood['beats']} heartbeats, "
              f"{flood['answered']}/{flood['asked']} reads answered within the flood")
        assert worst < 0.5
        # The loop goes on at a good part of the pace it had just before, on this host as it
        # is now. The flood costs the autopilot 3-8 % of a core on an idle host; on one whose
        # cores are all taken (other tests beside it) that share comes out of the loop's pace:
        # measured 0.79-0.99 of the pace before on a loaded host, 0.47 with every core busy.
        # A bound of 0.3 holds there; a loop that stops is caught here and by the heartbeats.
        assert flood_rate > 0.3 * base_rate, (flood_rate, base_rate)
        # Its heartbeat went on: one a simulated second (measured all of them on a quiet host,
        # 4 in 5.8 s beside a busy core on a loaded one; a starved loop sent 1 in 3.2 s).
        assert flood["beats"] >= max(2.0, flood["sim_s"] / 2), flood
        # Parameter reads went on being answered through the flood, and every one was.
        assert flood["asked"] >= 5 and flood["answered"] >= flood["asked"] // 2, flood
        v.wait(lambda: sum(map(_is_probe, v.log[flood["mark"]:])) >= flood["asked"], 30,
               "an answer to every parameter read")
        # Everything counted: the per-category values add up to what was sent.
        v.wait(lambda: sum(rx_values(v).values()) >= n, 30, "the flood's RX_* counts")
        assert sum(rx_values(v).values()) == n
        hb = v.last["HEARTBEAT"]
        assert v.armed and (hb.custom_mode >> 16) & 0xFF == 4 and hb.custom_mode >> 24 == 3
    finally:
        v.close()
    code, out = ap.stop()
    assert code == 0, out
    (path,) = glob.glob(str(tmp_path / "*.mcap"))
    events = [e for _, e in read_log(path).decoded("/events") if e["kind"] == "link_rejections"]
    assert events and sum(events[-1][k] for k in NAMES) == n
